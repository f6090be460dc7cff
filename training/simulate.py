"""Synthetic rig, part 1: HeLa-like monolayer scenes with a true height map (µm).

Geometry follows ``rig-facts.md``: jittered, clustered seeds compete for space through a
weighted distance ``d_i(x) = |x - c_i|_ellipse / r_i(angle)`` with a noise-perturbed radial
profile (harmonics + protrusions) and shared smooth noise fields, so outlines are irregular
and neighbours abut in confluent areas while gaps of substrate remain in sparse ones. Each
cell gets an off-centre nucleus (an ellipse of 12–20 µm) under a dome (peak 3–7 µm) on a
lamella that thins from 0.5–1.5 µm near the nucleus to 0.1–0.3 µm at a free edge, with
0.3–1 µm valleys at cell–cell borders and 0.05–0.2 µm ruffles. A few cells are rounded
(mitotic): small, circular and 8–12 µm tall. The substrate is exactly 0 µm.

Scenes are built on a canvas with a margin around the frame (cells cross the frame edge,
optics see no wrap-around) and cropped. Image formation lives in :mod:`training.render`.
Confluence is the cell density relative to a confluent HeLa monolayer (≈ 750 µm² per cell):
``n ≈ confluence · frame area / 750 µm²``, i.e. 10–35 cells for 30–100 % at 640×480 and
0.293 µm/px; the covered area fraction is an outcome (``params["coverage"]``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np
from scipy import ndimage

from training import render

CONFLUENT_AREA_UM2 = 750.0  # area per cell in a confluent HeLa monolayer (1.36e5 cells/cm²)
MODALITIES = ("brightfield", "phase")


@dataclass
class SceneConfig:
    """What to simulate. Sizes in pixels, lengths in µm; ``confluence`` in [0.1, 1]."""

    height: int = 480
    width: int = 640
    pixel_size_um: float = 0.293
    modality: str = "brightfield"
    confluence: float = 0.7
    spread_area_um2: tuple[float, float] = (1000.0, 3000.0)
    mitotic_fraction: float = 0.04
    margin_um: float = 20.0
    render: render.RenderConfig = field(default_factory=render.RenderConfig)

    def __post_init__(self) -> None:
        if self.modality not in MODALITIES:
            raise ValueError(f"modality: must be one of {MODALITIES}, got {self.modality!r}")
        if not 0.05 <= self.confluence <= 1.2:
            raise ValueError(f"confluence: must be in [0.05, 1.2], got {self.confluence}")
        if self.height < 16 or self.width < 16 or self.pixel_size_um <= 0:
            raise ValueError("height/width must be >= 16 px and pixel_size_um > 0")


@dataclass
class Scene:
    """One simulated frame.

    ``image`` uint8 (H, W); ``height`` float32 (H, W) µm (0 on substrate); ``labels`` int32
    (H, W), 0 = substrate, 1..n = every cell visible in the frame (also those cut by its edge);
    ``n_cells`` counts the cells whose centre lies inside the frame (what a biologist counts);
    ``params`` what was drawn (``n_visible`` = number of labels); ``nucleus`` bool (H, W)
    marks nuclei.
    """

    image: np.ndarray
    height: np.ndarray
    labels: np.ndarray
    modality: str
    n_cells: int
    params: dict[str, Any] = field(default_factory=dict)
    nucleus: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))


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
    cfg: SceneConfig, shape: tuple[int, int], margin: int, rng: np.random.Generator
) -> np.ndarray:
    """Cell centres (K, 2) x, y px on the padded canvas: frame first, then the margin.

    About ``confluence · frame area / 750 µm²`` (± 15 %) seeds fall in the frame; lower
    confluence gathers them more into colonies (a smooth density field), leaving gaps.
    """
    px = cfg.pixel_size_um
    frame_cells = cfg.height * cfg.width * px * px / CONFLUENT_AREA_UM2
    conf = min(cfg.confluence, 1.0)
    n_frame = round(
        min(cfg.confluence * rng.uniform(0.85, 1.15), max(1.0, cfg.confluence)) * frame_cells
    )
    n_all = round(n_frame * shape[0] * shape[1] / (cfg.height * cfg.width))
    clump = 1.2 * (1.0 - conf) + 0.2
    density = np.exp(clump * smooth_noise((shape[0] // 8 + 1, shape[1] // 8 + 1), 40 / px / 8, rng))
    density /= density.max()
    frame = (margin, margin, margin + cfg.width, margin + cfg.height)
    seeds = place_seeds(max(n_frame, 1), frame, 16.0 / px, density, rng)
    return place_seeds(
        n_all - len(seeds), (0, 0, shape[1], shape[0]), 16.0 / px, density, rng, seeds, frame
    )


def draw_cells(seeds: np.ndarray, cfg: SceneConfig, rng: np.random.Generator) -> list[Cell]:
    """Per-seed outline parameters: spread area, elongation, harmonics, protrusions, mitosis."""
    cells = []
    lo, hi = cfg.spread_area_um2
    for cx, cy in seeds:
        if rng.random() < cfg.mitotic_fraction:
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


def edge_distances(labels: np.ndarray, px: float) -> tuple[np.ndarray, np.ndarray]:
    """Distances (µm, float32 (H, W)) from each cell pixel to free substrate and to a neighbour.

    A neighbour border is a cell pixel 4-adjacent to a pixel of another cell.
    """
    lab = np.pad(labels, 1, mode="edge")
    centre = lab[1:-1, 1:-1]
    border = np.zeros(labels.shape, bool)
    for nb in (lab[:-2, 1:-1], lab[2:, 1:-1], lab[1:-1, :-2], lab[1:-1, 2:]):
        border |= (nb != centre) & (nb > 0) & (centre > 0)
    d_sub = cv2.distanceTransform((labels > 0).astype(np.uint8), cv2.DIST_L2, 5)
    d_nb = cv2.distanceTransform((~border).astype(np.uint8), cv2.DIST_L2, 5)
    return d_sub * np.float32(px), d_nb * np.float32(px)


def place_nuclei(
    labels: np.ndarray, d_edge: np.ndarray, cells: list[Cell], px: float, rng: np.random.Generator
) -> np.ndarray:
    """One off-centre elliptic nucleus per (non-mitotic, large enough) cell.

    Returns (M, 6) rows: label, cx, cy (px), semi-axes a, b (µm), angle (rad). The nucleus is
    kept inside the cell's largest inscribed circle, shifted off its centre.
    """
    n = int(labels.max())
    if n == 0:
        return np.zeros((0, 6))
    idx = np.arange(1, n + 1)
    inner = ndimage.maximum(d_edge, labels, idx)
    poles = ndimage.maximum_position(d_edge, labels, idx)
    rows = []
    for lab, r_in, (py, pxl) in zip(idx, inner, poles, strict=True):
        if r_in < 5.0 or cells[lab - 1].mitotic:
            continue
        a = rng.uniform(6.0, 10.0)
        b = a * rng.uniform(0.6, 0.9)
        scale = min(1.0, (r_in - 1.5) / a)
        a, b = a * scale, b * scale
        shift = rng.uniform(0.0, 0.7) * max(0.0, r_in - 1.5 - a) / px
        ang = rng.uniform(0, 2 * np.pi)
        theta = cells[lab - 1].theta + rng.normal(0, 0.4)
        rows.append([lab, pxl + shift * np.cos(ang), py + shift * np.sin(ang), a, b, theta])
    return np.asarray(rows, dtype=np.float64).reshape(-1, 6)


def nucleus_rho(
    nuclei: np.ndarray, shape: tuple[int, int], px: float, reach: float
) -> tuple[np.ndarray, np.ndarray]:
    """Normalized elliptic radius ρ (float32 (H, W)) to the nearest nucleus; ρ < 1 inside.

    Computed within ``reach`` × the major semi-axis of each nucleus; elsewhere ``reach``.
    Also returns the owning cell label of that nucleus (int32 (H, W), 0 = none).
    """
    h, w = shape
    rho = np.full(shape, reach, np.float32)
    owner = np.zeros(shape, np.int32)
    for lab, cx, cy, a, b, theta in nuclei:
        r = reach * a / px
        x0, x1 = max(0, int(cx - r)), min(w, int(cx + r) + 1)
        y0, y1 = max(0, int(cy - r)), min(h, int(cy + r) + 1)
        if x0 >= x1 or y0 >= y1:
            continue
        dx = (np.arange(x0, x1)[None, :] - cx) * px
        dy = (np.arange(y0, y1)[:, None] - cy) * px
        c, s = np.cos(theta), np.sin(theta)
        q = np.sqrt(((c * dx + s * dy) / a) ** 2 + ((-s * dx + c * dy) / b) ** 2)
        closer = q < rho[y0:y1, x0:x1]
        rho[y0:y1, x0:x1][closer] = q[closer]
        owner[y0:y1, x0:x1][closer] = int(lab)
    return rho, owner


def _per_cell(n: int, rng: np.random.Generator, lo: float, hi: float) -> np.ndarray:
    """float32 (n+1,) lookup table indexed by label, uniform in [lo, hi], entry 0 unused."""
    out = np.zeros(n + 1, np.float32)
    out[1:] = rng.uniform(lo, hi, n)
    return out


def height_map(
    labels: np.ndarray,
    cells: list[Cell],
    dmin: np.ndarray,
    nuclei: np.ndarray,
    px: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True height float32 (H, W) µm from the labelled outlines and the nuclei.

    Returns (height, rho, owner): ρ and owner of :func:`nucleus_rho` (the renderer needs them).
    """
    n = len(cells)
    d_sub, d_nb = edge_distances(labels, px)
    d_edge = np.minimum(d_sub, d_nb)
    rho, owner = nucleus_rho(nuclei, labels.shape, px, reach=1.6)
    own = (owner == labels) & (labels > 0)
    in_nuc = own & (rho < 1.0)
    d_nuc = cv2.distanceTransform((~in_nuc).astype(np.uint8), cv2.DIST_L2, 5) * np.float32(px)
    inner = np.zeros(n + 1, np.float32)
    inner[1 : int(labels.max()) + 1] = ndimage.maximum(
        d_edge, labels, np.arange(1, labels.max() + 1)
    )
    has_nuc = np.zeros(n + 1, bool)
    has_nuc[nuclei[:, 0].astype(int)] = True
    t = np.where(
        has_nuc[labels],
        d_edge / (d_edge + d_nuc + 1e-6),
        np.clip(d_edge / np.maximum(inner[labels], 1e-3), 0, 1),
    )
    h_n, h_e = _per_cell(n, rng, 0.5, 1.5), _per_cell(n, rng, 0.1, 0.3)
    gamma = _per_cell(n, rng, 0.6, 1.4)
    b_nb = np.maximum(h_n - _per_cell(n, rng, 0.3, 1.0), 0.1)
    b_nb_map = cv2.GaussianBlur(b_nb[labels], (0, 0), 2.0 / px)
    f_nb = 0.5 * (1.0 + np.tanh((d_sub - d_nb) / 2.0))
    free = h_e[labels] + (h_n - h_e)[labels] * t ** gamma[labels]
    crowded = b_nb_map + (h_n[labels] - b_nb_map) * (1.0 - (1.0 - t) ** 3)
    h = (1.0 - f_nb) * free + f_nb * crowded
    peak = np.zeros(n + 1, np.float32)
    peak[1:] = np.clip(rng.normal(5.0, 0.9, n), 3.0, 7.0)
    spread, power = _per_cell(n, rng, 1.15, 1.45), _per_cell(n, rng, 0.8, 1.5)
    u = np.clip(1.0 - (rho / np.maximum(spread[labels], 1e-3)) ** 2, 0.0, 1.0)
    dome = (peak - h_n)[labels] * u ** power[labels] * np.minimum(1.0, d_edge / 3.0)
    h = h + np.where(own, dome, 0.0)
    ruffle = smooth_noise(labels.shape, 0.6 / px, rng) * _per_cell(n, rng, 0.05, 0.2)[labels]
    h = h + ruffle * (0.1 + 0.9 * np.exp(-d_edge / 3.0))
    h = np.where(labels > 0, np.maximum(h, 0.03), 0.0)
    mito = np.zeros(n + 1, bool)
    mito[1:] = [c.mitotic for c in cells]
    tall = _per_cell(n, rng, 8.0, 12.0)
    h = np.where(mito[labels], tall[labels] * np.sqrt(np.clip(1.0 - dmin**2, 0.0, 1.0)) + 0.05, h)
    h[labels == 0] = 0.0
    return h.astype(np.float32), rho, owner


def _relabel(labels: np.ndarray) -> tuple[np.ndarray, int]:
    """Consecutive labels 1..n (0 kept for substrate), int32; returns (labels, n)."""
    uniq, inv = np.unique(labels, return_inverse=True)
    if uniq[0] != 0:
        inv = inv + 1
    return inv.reshape(labels.shape).astype(np.int32), int(np.count_nonzero(uniq))


def simulate_scene(cfg: SceneConfig, rng: np.random.Generator) -> Scene:
    """Simulate one frame: geometry on a padded canvas, optics and camera, crop to H × W."""
    px = cfg.pixel_size_um
    m = round(cfg.margin_um / px)
    shape = (cfg.height + 2 * m, cfg.width + 2 * m)
    seeds = seed_layout(cfg, shape, m, rng)
    cells = draw_cells(seeds, cfg, rng)
    labels, dmin = label_cells(cells, shape, px, rng)
    labels = remove_fragments(labels, px)
    d_sub, d_nb = edge_distances(labels, px)
    nuclei = place_nuclei(labels, np.minimum(d_sub, d_nb), cells, px, rng)
    height, rho, owner = height_map(labels, cells, dmin, nuclei, px, rng)
    crop = (slice(m, m + cfg.height), slice(m, m + cfg.width))
    image, rparams = render.render_scene(
        height, labels, rho, owner, nuclei, cfg.modality, px, crop, cfg.render, rng
    )
    lab, n_visible = _relabel(labels[crop])
    present = np.zeros(len(cells) + 1, bool)
    present[np.unique(labels[crop])] = True
    inside = (seeds[:, 0] >= m) & (seeds[:, 0] < m + cfg.width)
    inside &= (seeds[:, 1] >= m) & (seeds[:, 1] < m + cfg.height)
    n_cells = int(np.count_nonzero(inside & present[1:]))
    h = np.ascontiguousarray(height[crop])
    params: dict[str, Any] = {
        "confluence": cfg.confluence,
        "n_seeds": len(seeds),
        "n_visible": n_visible,
        "n_mitotic": int(sum(c.mitotic for c in cells)),
        "coverage": float(np.mean(lab > 0)),
        "max_height_um": float(h.max()),
        **rparams,
    }
    nucleus = ((owner == labels) & (labels > 0) & (rho < 1.0))[crop]
    return Scene(
        image=image,
        height=h,
        labels=lab,
        modality=cfg.modality,
        n_cells=n_cells,
        params=params,
        nucleus=np.ascontiguousarray(nucleus),
    )


def config_dict(cfg: SceneConfig) -> dict[str, Any]:
    """JSON-ready dict of a SceneConfig (for dataset.json)."""
    return asdict(cfg)
