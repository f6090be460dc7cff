"""Cell layout for the synthetic rig: seeds, outlines and the competition for space.

Seeds are dart-thrown (≥ 16 µm apart) on a padded canvas, clustered into colonies by a
smooth density field at low confluence. Each cell's weighted distance is
``d_i(x) = |x - c_i|_ellipse / r_i(angle) + wobble``, with ``r_i`` a radial profile of
harmonics and protrusions and the wobble from shared smooth noise fields; a pixel belongs
to the cell of smallest ``d_i`` if that is below 1, so neighbours abut along irregular
borders in confluent areas and substrate remains between sparse cells. Rounded (mitotic)
cells are painted last, with a small retraction gap.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

CONFLUENT_AREA_UM2 = 750.0  # area per cell in a confluent HeLa monolayer (1.36e5 cells/cm²)


@dataclass
class Cell:
    """Drawn parameters of one cell (µm and radians; centre in canvas pixels)."""

    cx: float
    cy: float
    a: float  # semi-axes of the nominal outline (µm)
    b: float
    theta: float
    harmonics: np.ndarray  # (K, 2): amplitude, phase of harmonics k = 2..K+1
    protrusions: np.ndarray  # (P, 3): angle, width (rad), amplitude
    noise_mix: np.ndarray  # (3,) weights of the shared boundary noise fields
    mitotic: bool = False


def smooth_noise(shape: tuple[int, int], sigma_px: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian-filtered white noise, float32 (H, W), zero mean, unit std."""
    step = max(1, int(sigma_px / 3))  # low-pass noise is drawn on a coarser grid, then resized
    small = (max(2, shape[0] // step + 2), max(2, shape[1] // step + 2))
    white = rng.standard_normal(small).astype(np.float32)
    s = max(sigma_px / step, 0.3)
    noise = cv2.GaussianBlur(white, (0, 0), s, borderType=cv2.BORDER_REFLECT)
    if step > 1:
        noise = cv2.resize(noise, (small[1] * step, small[0] * step), interpolation=cv2.INTER_CUBIC)
    noise = noise[: shape[0], : shape[1]]
    return ((noise - noise.mean()) / (noise.std() + 1e-8)).astype(np.float32)


def place_seeds(
    n: int,
    box: tuple[int, int, int, int],
    min_dist_px: float,
    density: np.ndarray,
    rng: np.random.Generator,
    existing: np.ndarray | None = None,
    exclude: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """Add up to ``n`` seeds inside ``box`` (x0, y0, x1, y1 px) by dart throwing.

    Candidates are accepted with probability ``density`` (values in [0, 1] on an 8-px grid
    of the canvas) and kept ``min_dist_px`` from every seed. Returns all seeds (K, 2) x, y
    px, ``existing`` first. Candidates inside the ``exclude`` box are dropped.
    """
    x0, y0, x1, y1 = box
    cand = rng.random((60 * n + 200, 2)) * np.array([x1 - x0, y1 - y0]) + np.array([x0, y0])
    grid = np.minimum((cand // 8).astype(int), np.array(density.shape[::-1]) - 1)
    ok = rng.random(len(cand)) < density[grid[:, 1], grid[:, 0]]
    if exclude is not None:
        ex0, ey0, ex1, ey1 = exclude
        ok &= ~((cand[:, 0] >= ex0) & (cand[:, 0] < ex1) & (cand[:, 1] >= ey0) & (cand[:, 1] < ey1))
    cand = cand[ok]
    seeds = [] if existing is None else list(existing)
    start = len(seeds)
    for p in cand:
        if len(seeds) - start >= n:
            break
        if seeds and np.min(np.hypot(*(np.asarray(seeds) - p).T)) < min_dist_px:
            continue
        seeds.append(p)
    return np.asarray(seeds, dtype=np.float64).reshape(-1, 2)


def seed_layout(
    frame_hw: tuple[int, int],
    px: float,
    confluence: float,
    shape: tuple[int, int],
    margin: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Cell centres (K, 2) x, y px on the padded canvas (``shape``): frame first, then margin.

    About ``confluence · frame area / 750 µm²`` (± 15 %) seeds fall in the ``frame_hw``
    frame, offset by ``margin`` px; lower confluence gathers them more into colonies (a
    smooth density field), leaving gaps.
    """
    fh, fw = frame_hw
    frame_cells = fh * fw * px * px / CONFLUENT_AREA_UM2
    conf = min(confluence, 1.0)
    n_frame = round(min(confluence * rng.uniform(0.85, 1.15), max(1.0, confluence)) * frame_cells)
    n_all = round(n_frame * shape[0] * shape[1] / (fh * fw))
    clump = 1.2 * (1.0 - conf) + 0.2
    density = np.exp(clump * smooth_noise((shape[0] // 8 + 1, shape[1] // 8 + 1), 40 / px / 8, rng))
    density /= density.max()
    frame = (margin, margin, margin + fw, margin + fh)
    seeds = place_seeds(max(n_frame, 1), frame, 16.0 / px, density, rng)
    return place_seeds(
        n_all - len(seeds), (0, 0, shape[1], shape[0]), 16.0 / px, density, rng, seeds, frame
    )


def draw_cells(
    seeds: np.ndarray,
    spread_area_um2: tuple[float, float],
    mitotic_fraction: float,
    rng: np.random.Generator,
) -> list[Cell]:
    """Per-seed outline parameters: spread area (µm², uniform in ``spread_area_um2``),
    elongation 1–2.2, harmonics, 0–3 protrusions; a ``mitotic_fraction`` are rounded."""
    cells = []
    lo, hi = spread_area_um2
    for cx, cy in seeds:
        if rng.random() < mitotic_fraction:
            r = rng.uniform(8.0, 11.0)
            harm = np.stack([rng.normal(0, 0.02, 3), rng.uniform(0, 2 * np.pi, 3)], axis=1)
            cells.append(Cell(cx, cy, r, r, 0.0, harm, np.zeros((0, 3)), np.zeros(3), True))
            continue
        radius = np.sqrt(rng.uniform(lo, hi) / np.pi)
        elong = rng.uniform(1.0, 2.2)
        k = np.arange(2, 8)
        harm = np.stack([rng.normal(0, 0.13 / k**0.7), rng.uniform(0, 2 * np.pi, k.size)], axis=1)
        n_prot = rng.integers(0, 4)
        prot = np.stack(
            [
                rng.uniform(0, 2 * np.pi, n_prot),
                rng.uniform(0.12, 0.4, n_prot),
                rng.uniform(0.15, 0.6, n_prot),
            ],
            axis=1,
        )
        cells.append(
            Cell(
                cx,
                cy,
                radius * np.sqrt(elong),
                radius / np.sqrt(elong),
                rng.uniform(0, np.pi),
                harm,
                prot,
                rng.normal(0, 1, 3),
            )
        )
    return cells


def _radial_table(cell: Cell, bins: int = 720) -> np.ndarray:
    """Outline radius factor r(angle) ≥ 0.4 (harmonics + protrusions), float32 (bins,)."""
    ang = np.linspace(-np.pi, np.pi, bins, endpoint=False)
    r = np.ones(bins)
    for i, (amp, phase) in enumerate(cell.harmonics):
        r += amp * np.cos((i + 2) * ang + phase)
    for a0, width, amp in cell.protrusions:
        da = np.angle(np.exp(1j * (ang - a0)))
        r += amp * np.exp(-((da / width) ** 2))
    return np.maximum(r, 0.4).astype(np.float32)


def _cell_distance(
    cell: Cell, win: tuple[slice, slice], px: float, noise: list[np.ndarray]
) -> np.ndarray:
    """Weighted distance d(x) of ``cell`` over the canvas window ``win``; d < 1 inside."""
    ys = np.arange(win[0].start, win[0].stop, dtype=np.float32)
    xs = np.arange(win[1].start, win[1].stop, dtype=np.float32)
    dx = (xs[None, :] - np.float32(cell.cx)) * np.float32(px)
    dy = (ys[:, None] - np.float32(cell.cy)) * np.float32(px)
    c, s = np.float32(np.cos(cell.theta)), np.float32(np.sin(cell.theta))
    u = (c * dx + s * dy) / np.float32(cell.a)
    v = (-s * dx + c * dy) / np.float32(cell.b)
    table = _radial_table(cell)
    idx = ((np.arctan2(v, u) + np.float32(np.pi)) * np.float32(table.size / (2 * np.pi))).astype(
        np.int32
    )
    d = np.sqrt(u * u + v * v) / table[np.clip(idx, 0, table.size - 1)]
    m = cell.noise_mix.astype(np.float32)
    wob = m[0] * noise[0][win] + m[1] * noise[1][win] + m[2] * noise[2][win]
    return d + np.float32(0.05) * wob * np.minimum(d, np.float32(1.2))


def label_cells(
    cells: list[Cell], shape: tuple[int, int], px: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Competition of cells for pixels: label = argmin_i d_i where d_i < 1.

    Returns (labels int32 (H, W) with 0 = substrate and i+1 = cells[i], dmin float32 (H, W)).
    Rounded cells are painted last and push neighbours back by a small retraction gap.
    """
    h, w = shape
    noise = [
        smooth_noise(shape, 3.0 / px, rng) + 0.25 * smooth_noise(shape, 0.8 / px, rng)
        for _ in range(3)
    ]
    best = np.full(shape, 1.0, np.float32)
    labels = np.zeros(shape, np.int32)
    order = sorted(range(len(cells)), key=lambda i: cells[i].mitotic)
    for i in order:
        cell = cells[i]
        reach = max(cell.a, cell.b) * (2.0 if not cell.mitotic else 1.3) / px
        x0, x1 = max(0, int(cell.cx - reach)), min(w, int(cell.cx + reach) + 1)
        y0, y1 = max(0, int(cell.cy - reach)), min(h, int(cell.cy + reach) + 1)
        if x0 >= x1 or y0 >= y1:
            continue
        sub = (slice(y0, y1), slice(x0, x1))
        d = _cell_distance(cell, sub, px, noise)
        if cell.mitotic:
            gap = 1.0 + rng.uniform(0.0, 2.0) / cell.a
            labels[sub][(d < gap) & (labels[sub] > 0)] = 0
            win = d < 1.0
        else:
            win = d < best[sub]
        best[sub][win] = d[win]
        labels[sub][win] = i + 1
    return labels, best


def remove_fragments(labels: np.ndarray, px: float, min_area_um2: float = 150.0) -> np.ndarray:
    """Cells whose area is below ``min_area_um2`` become substrate (int32 (H, W), in place)."""
    areas = np.bincount(labels.ravel()) * px * px
    small = np.flatnonzero(areas < min_area_um2)
    small = small[small > 0]
    if small.size:
        labels[np.isin(labels, small)] = 0
    return labels
