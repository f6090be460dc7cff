"""NIH-3T3-like fibroblasts: spread, elongated, polarized cells (``rig-facts.md``, other lines).

Each cell is a strip around a curved centreline (a worm-like chain 50–150 µm long) whose
half-width runs from a thin tail (0.3–1 µm, 1–3 µm further in) through the body at the
nucleus (5–9 µm) to a fan-shaped lamellipodium (8–25 µm, rounded front); a third are
bipolar, with a second, smaller fan at the back. Edges are irregular (±12 % noise on each
side) and 0–3 retraction fibres (0.3–0.8 µm radius, 5–25 µm long, 0.15–0.4 µm high) trail
from the tail. The nucleus is an ellipse of 14–24 × 8–12 µm along the axis, 35–55 % of the
way from the tail. Height: a lamella of 0.1–0.25 µm at the edge rising over 1–3 µm to a
body of 0.4–0.9 µm that fades 8–20 µm away from the nucleus, so lamellipodia and tails stay
thin; a dome over the nucleus peaking at 1–3 µm; ruffles of 0.03–0.15 µm near the edge.
Orientations follow a smooth nematic field, more aligned when confluent. Cells may overlap:
per scene either the upper envelope ("max") or stacked layers ("sum", a lamella lying on a
neighbour). ``confluence`` 1 ≈ one cell per 2200 µm² (≈ 4.5×10⁴ cells/cm², typical); a
``mitotic_fraction`` of cells are rounded (radius 7–10 µm, 7–11 µm tall).
"""

from __future__ import annotations

import cv2
import numpy as np

from celldepth.training.sim.cell_layout import place_seeds, smooth_noise
from celldepth.training.sim.families.base import (
    Canvas,
    Geometry,
    cap_patch,
    cap_profile,
    count_rounded,
    ellipse_q,
    window,
)
from celldepth.training.sim.families.layers import Layers
from celldepth.training.sim.families.shapes import (
    bbox_window,
    centreline,
    fill_polygon,
    strip_polygon,
    tube_profile,
)

CONFLUENT_AREA_UM2 = 2200.0
EXTEND_UM = 75.0  # cells centred up to this far outside the canvas still reach into it


def _smooth1d(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing (edge-replicated) of a 1-D float array."""
    if sigma <= 0.5:
        return x
    k = np.exp(-0.5 * (np.arange(-int(3 * sigma), int(3 * sigma) + 1) / sigma) ** 2)
    pad = len(k) // 2
    return np.convolve(np.pad(x, pad, mode="edge"), k / k.sum(), mode="valid")


def _half_widths(n: int, length: float, s_nuc: float, rng: np.random.Generator) -> np.ndarray:
    """Half-width (µm, (n,)) along a cell from tail (index 0) to front (n−1)."""
    s = np.linspace(0.0, 1.0, n)
    body, fan = rng.uniform(5.0, 9.0), rng.uniform(8.0, 25.0)
    back = rng.uniform(5.0, 14.0) if rng.random() < 1 / 3 else rng.uniform(1.0, 3.0)
    knots = [0.0, max(s_nuc - 0.22, 0.05), s_nuc, s_nuc + 0.6 * (1.0 - s_nuc), 1.0]
    vals = [rng.uniform(0.3, 1.0), back, body, fan, fan]
    w = _smooth1d(np.interp(s, knots, vals), 3.0 / (length / n))
    cap = min(fan / length, 0.45)  # rounded front of radius ≈ the fan's half-width
    front = np.clip((s - (1.0 - cap)) / cap, 0.0, 1.0)
    w = w * np.sqrt(1.0 - front**2)
    tail = np.clip(1.0 - s / 0.03, 0.0, 1.0)
    return np.maximum(w * np.sqrt(1.0 - tail**2), 0.3)


def _edges(w: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Left/right half-widths with independent ±12 % smooth irregularity."""
    n = len(w)
    out = []
    for _ in range(2):
        noise = _smooth1d(rng.standard_normal(n), max(n / 25.0, 1.0))
        noise /= noise.std() + 1e-9
        out.append(w * np.clip(1.0 + 0.12 * noise, 0.6, 1.4))
    return out[0], out[1]


def _fibres(line: np.ndarray, px: float, rng: np.random.Generator) -> list[np.ndarray]:
    """0–3 retraction fibres (centrelines (N, 2) px) trailing from the tail ``line[0]``."""
    heading = float(np.arctan2(*(line[0] - line[min(3, len(line) - 1)])[::-1]))
    return [
        centreline(
            tuple(line[0]),
            heading + rng.normal(0, 0.4),
            rng.uniform(5.0, 25.0) / px,
            0.0,
            0.05,
            rng,
        )
        for _ in range(int(rng.integers(0, 4)))
    ]


def _nucleus(
    line: np.ndarray, left: np.ndarray, right: np.ndarray, s_nuc: float, rng: np.random.Generator
) -> tuple[float, float, float, float, float]:
    """Nucleus (cx, cy px, a, b µm, θ) on the centreline at ``s_nuc``, along the axis and
    at least 1.5 µm inside the outline."""
    k = int(s_nuc * (len(line) - 1))
    tang = line[min(k + 1, len(line) - 1)] - line[max(k - 1, 0)]
    b = max(min(rng.uniform(4.0, 6.0), float(min(left[k], right[k])) - 1.5), 2.5)
    theta = float(np.arctan2(tang[1], tang[0]))
    return (float(line[k, 0]), float(line[k, 1]), float(rng.uniform(7.0, 12.0)), b, theta)


def _spread_cell(
    canvas: Canvas, centre: np.ndarray, angle: float, rng: np.random.Generator
) -> tuple[np.ndarray, tuple[slice, slice], tuple[float, float, float, float, float]] | None:
    """One spread fibroblast: (height patch µm float32, canvas window, nucleus
    (cx, cy px, a, b µm, θ)), or None when it misses the canvas."""
    px = canvas.px
    length = rng.uniform(50.0, 150.0)
    s_nuc = rng.uniform(0.35, 0.55)
    back = np.array([np.cos(angle), np.sin(angle)]) * s_nuc * length / px
    line = centreline(
        (float(centre[0] - back[0]), float(centre[1] - back[1])),
        angle,
        length / px,
        rng.normal(0, 0.004) * px,
        0.02,
        rng,
    )
    w = _half_widths(len(line), length, s_nuc, rng)
    left, right = _edges(w, rng)
    poly = strip_polygon(line, left / px, right / px)
    fibres = _fibres(line, px, rng)
    win = bbox_window(canvas.shape, np.concatenate([poly, *fibres]), 2.0 / px + 2.0)
    filled = fill_polygon(canvas.shape, poly, win) if win is not None else None
    if filled is None:
        return None
    mask, win = filled
    nuc = _nucleus(line, left, right, s_nuc, rng)
    h = _cell_height(mask, win, nuc, px, rng)
    for fibre in fibres:
        radius = np.linspace(rng.uniform(0.3, 0.8), 0.2, len(fibre)) / px
        tube = tube_profile(canvas.shape, fibre, radius, win)
        if tube is not None:
            np.maximum(h, tube[0] * np.float32(rng.uniform(0.15, 0.4)), out=h)
    return h, win, nuc


def _cell_height(
    mask: np.ndarray,
    win: tuple[slice, slice],
    nuc: tuple[float, float, float, float, float],
    px: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Height (µm, float32 over ``win``) of a fibroblast outline ``mask`` (see module doc)."""
    d_edge = cv2.distanceTransform(np.pad(mask.astype(np.uint8), 1), cv2.DIST_L2, 5)[1:-1, 1:-1]
    d_edge = d_edge * np.float32(px)
    q = ellipse_q(win, *nuc, px)
    r_n = np.maximum(q - 1.0, 0.0) * nuc[3]  # ≈ µm outside the nucleus
    h_e, h_b = rng.uniform(0.1, 0.25), rng.uniform(0.4, 0.9)
    body = np.exp(-((r_n / rng.uniform(8.0, 20.0)) ** 2))
    h = h_e + (h_b - h_e) * (1.0 - np.exp(-d_edge / rng.uniform(1.0, 3.0))) * body
    peak = rng.uniform(1.0, 3.0)
    dome = cap_profile(q / rng.uniform(1.1, 1.4), rng.uniform(0.6, 1.2))
    h = h + max(peak - h_b, 0.2) * dome * np.minimum(1.0, d_edge / 1.5)
    ruffle = np.abs(smooth_noise(mask.shape, 0.5 / px, rng)) * rng.uniform(0.03, 0.15)
    return np.where(mask, h + ruffle * np.exp(-d_edge / 2.0), 0.0).astype(np.float32)


def _rounded_cell(
    canvas: Canvas, centre: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, tuple[slice, slice]] | None:
    """A rounded (mitotic) cell: a cap of radius 7–10 µm, 7–11 µm tall; no nucleus drawn."""
    cx, cy = float(centre[0]), float(centre[1])
    r = rng.uniform(7.0, 10.0)
    win = window(canvas.shape, cx, cy, r / canvas.px + 2)
    if win is None:
        return None
    cell = (cx, cy, r, r * rng.uniform(0.9, 1.0), rng.uniform(0, np.pi))
    return cap_patch(win, cell, canvas.px, rng.uniform(7.0, 11.0)), win


def _layout(canvas: Canvas, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres (K, 2) px (may lie off the canvas) and orientations (K,) rad."""
    px, (fh, fw) = canvas.px, canvas.frame
    ext = EXTEND_UM / px
    h, w = canvas.shape[0] + 2 * ext, canvas.shape[1] + 2 * ext
    n_frame = canvas.confluence * rng.uniform(0.85, 1.15) * fh * fw * px * px / CONFLUENT_AREA_UM2
    n = max(1, round(n_frame * h * w / (fh * fw)))
    seeds = place_seeds(n, (0, 0, int(w), int(h)), 12.0 / px, np.ones((1, 1)), rng) - ext
    field = smooth_noise((int(h) // 8 + 1, int(w) // 8 + 1), 60.0 / px / 8, rng)
    order = 0.25 + 0.9 * (1.0 - min(canvas.confluence, 1.0))
    g = np.clip(((seeds + ext) // 8).astype(int), 0, np.array(field.shape[::-1]) - 1)
    theta = rng.uniform(0, np.pi) + order * field[g[:, 1], g[:, 0]] + rng.normal(0, 0.3, len(seeds))
    flip = np.where(rng.random(len(seeds)) < 0.5, np.pi, 0.0)  # polarity: front either way
    return seeds, theta + flip


def build(canvas: Canvas, rng: np.random.Generator) -> Geometry:
    """NIH-3T3-like fibroblasts on ``canvas`` (see the module docstring)."""
    px = canvas.px
    seeds, theta = _layout(canvas, rng)
    mode = "sum" if rng.random() < 0.5 else "max"
    rounded = rng.random(len(seeds)) < canvas.mitotic_fraction
    layers = Layers(canvas.shape, len(seeds), canvas.dn_cytoplasm, rng)
    for i in np.argsort(rounded, kind="stable"):  # rounded cells last, on top
        if rounded[i]:
            cell = _rounded_cell(canvas, seeds[i], rng)
            if cell is not None:
                layers.add(int(i) + 1, cell[0], cell[1], "max")
            continue
        spread = _spread_cell(canvas, seeds[i], theta[i], rng)
        if spread is not None:
            patch, win, nuc = spread
            q = ellipse_q(win, *nuc, px)
            layers.add(int(i) + 1, patch, win, mode, q, nuc)
    kinds = ["rounded" if r else "spread" for r in rounded]
    params = {"n_seeds": len(seeds), "n_mitotic": count_rounded(kinds), "layering": mode}
    return layers.geometry(seeds, kinds, px, rng, params, nucleoli_count=(1, 5))
