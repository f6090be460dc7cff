"""MDCK/Caco-2-like epithelial islands: cobblestones with flat tops and steep sides.

Islands (``rig-facts.md``, other lines): blobs of radius 30–150 µm with noisy outlines are
added until they cover ``confluence`` × (0.8–1.1) of the frame (one sheet near
confluence). Cells are the Voronoi cells of a jittered hexagonal lattice (spacing 9–16 µm
per scene, jitter 20–35 %, warped by a smooth displacement field), cut by the island
outline, so neighbours share straight borders. Height: a per-cell flat top at 4–7.5 µm (a
smooth field across the sheet, ±5 % per cell) reached over 1.5–4 µm from the island edge
as 1 − (1 − t)^k, k 2–4 (steep sides); an apical bulge of 0.1–0.5 µm rising within
1–2 µm of each cell–cell border (shallow grooves at the junctions); a central nucleus
(≈ 40–60 % of the cell's inscribed radius) bulging a further 0–0.3 µm. A
``mitotic_fraction`` of the cells round up to 8–14 µm. Substrate is exactly 0.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from celldepth.training.sim.cell_layout import smooth_noise
from celldepth.training.sim.families.base import (
    Canvas,
    Geometry,
    cap_profile,
    count_rounded,
    edge_distances,
    ellipse_q,
    per_cell,
    window,
)
from celldepth.training.sim.families.optical import cell_opl


def islands(canvas: Canvas, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Island mask bool (H, W) covering ≈ the target fraction of the frame; the target."""
    px, shape = canvas.px, canvas.shape
    target = float(np.clip(canvas.confluence * rng.uniform(0.8, 1.1), 0.05, 1.0))
    wobble = smooth_noise(shape, 12.0 / px, rng)
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float32)
    mask = np.zeros(shape, bool)
    x0, y0, x1, y1 = canvas.frame_box()
    frame = (slice(y0, y1), slice(x0, x1))
    for _ in range(60):
        if mask[frame].mean() >= target:
            break
        r = rng.uniform(30.0, 150.0) / px
        cx, cy = rng.uniform(-0.1, 1.1) * shape[1], rng.uniform(-0.1, 1.1) * shape[0]
        q = np.hypot(xx - np.float32(cx), yy - np.float32(cy)) / np.float32(r)
        mask |= q + 0.2 * wobble < 1.0
    return mask, target


def lattice(canvas: Canvas, spacing_um: float, rng: np.random.Generator) -> np.ndarray:
    """Jittered, warped hexagonal lattice points (K, 2) x, y px covering the canvas."""
    px, (h, w) = canvas.px, canvas.shape
    d = spacing_um / px
    ang = rng.uniform(0, np.pi / 3)
    reach = np.hypot(h, w) / 2 + 2 * d
    i, j = np.meshgrid(np.arange(-reach / d, reach / d + 1), np.arange(-reach / d, reach / d + 1))
    u = (i + 0.5 * (j % 2)) * d
    v = j * d * np.sqrt(3) / 2
    pts = np.stack([u.ravel(), v.ravel()], 1)
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    pts = pts @ rot.T + [w / 2, h / 2]
    pts += rng.normal(0, rng.uniform(0.2, 0.35) * d / 2, pts.shape)
    warp = [smooth_noise((h // 8 + 1, w // 8 + 1), 40.0 / px / 8, rng) for _ in range(2)]
    ok = (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)
    pts = pts[ok]
    g = (pts // 8).astype(int)
    pts += 0.4 * d * np.stack([warp[0][g[:, 1], g[:, 0]], warp[1][g[:, 1], g[:, 0]]], 1)
    return pts[(pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)]


def voronoi(shape: tuple[int, int], pts: np.ndarray) -> np.ndarray:
    """Label (int32 (H, W)) of the nearest point, 1..K in the order of ``pts``."""
    seeds = np.ones(shape, np.uint8)
    ix, iy = pts[:, 0].astype(int), pts[:, 1].astype(int)
    order = np.zeros(shape, np.int32)
    order[iy, ix] = np.arange(1, len(pts) + 1)
    seeds[iy, ix] = 0
    _, lab = cv2.distanceTransformWithLabels(seeds, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    return order[seeds == 0][lab - 1]  # labels number the zero pixels in row-major order


def _tops(canvas: Canvas, pts: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Flat-top height per label (float32 (n+1,) µm): a smooth field ±5 % per cell, 4–7.5."""
    h, w = canvas.shape
    base = rng.uniform(4.5, 7.0)
    field = smooth_noise((h // 8 + 1, w // 8 + 1), 50.0 / canvas.px / 8, rng)
    g = (pts // 8).astype(int)
    tops = np.zeros(n + 1, np.float32)
    tops[1:] = base + 0.5 * field[g[:, 1], g[:, 0]]
    tops[1:] *= rng.normal(1.0, 0.05, n)
    return np.clip(tops, 4.0, 7.5)


def _nuclei(
    labels: np.ndarray, d_nb: np.ndarray, px: float, rng: np.random.Generator
) -> np.ndarray:
    """Central nuclei rows (label, cx, cy px, a, b µm, θ) at each cell's pole of inaccessibility."""
    n = int(labels.max())
    idx = np.arange(1, n + 1)
    inner = np.asarray(ndimage.maximum(d_nb, labels, idx))
    poles = ndimage.maximum_position(d_nb, labels, idx)
    rows = []
    for lab, r_in, (py, pxl) in zip(idx, inner, poles, strict=True):
        if r_in < 2.5:
            continue
        a = r_in * rng.uniform(0.45, 0.65)
        rows.append([lab, pxl, py, a, a * rng.uniform(0.75, 0.95), rng.uniform(0, np.pi)])
    return np.asarray(rows, np.float64).reshape(-1, 6)


def _nucleus_q(nuclei: np.ndarray, labels: np.ndarray, px: float) -> np.ndarray:
    """Normalized elliptic radius (float32 (H, W)) to the own cell's nucleus; 9 elsewhere."""
    q = np.full(labels.shape, 9.0, np.float32)
    for lab, cx, cy, a, b, th in nuclei:
        win = window(labels.shape, cx, cy, 1.6 * a / px)
        if win is None:
            continue
        dx = (np.arange(win[1].start, win[1].stop)[None, :] - cx) * px
        dy = (np.arange(win[0].start, win[0].stop)[:, None] - cy) * px
        c, s = np.cos(th), np.sin(th)
        qq = np.sqrt(((c * dx + s * dy) / a) ** 2 + ((-s * dx + c * dy) / b) ** 2)
        mine = labels[win] == int(lab)
        q[win] = np.where(mine, np.minimum(q[win], qq), q[win])
    return q


def _sheet_height(
    labels: np.ndarray, pts: np.ndarray, canvas: Canvas, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(height float (H, W) µm, nuclei rows, nucleus q (H, W), edge width µm) of the sheet."""
    px, n = canvas.px, len(pts)
    d_sub, d_nb = edge_distances(labels, px)
    tops = _tops(canvas, pts, n, rng)
    k, w_e = per_cell(n, rng, 2.0, 4.0), float(rng.uniform(1.5, 4.0))
    t = np.minimum(d_sub / np.float32(w_e), 1.0)
    h = tops[labels] * (1.0 - (1.0 - t) ** k[labels])
    bulge = per_cell(n, rng, 0.1, 0.5)[labels] * (1.0 - np.exp(-d_nb / rng.uniform(1.0, 2.0)))
    h = h + bulge * t
    nuclei = _nuclei(labels, d_nb, px, rng)
    q = _nucleus_q(nuclei, labels, px)
    h = h + per_cell(n, rng, 0.0, 0.3)[labels] * cap_profile(q / 1.2, 1.0) * t
    return h, nuclei, q, w_e


def _round_up(
    h: np.ndarray, labels: np.ndarray, pts: np.ndarray, canvas: Canvas, rng: np.random.Generator
) -> np.ndarray:
    """Round up a ``mitotic_fraction`` of the sheet's cells (caps 8–14 µm), in place;
    returns which labels (bool (n+1,))."""
    px, n = canvas.px, len(pts)
    rounded = np.zeros(n + 1, bool)
    ix = np.clip(pts.astype(int), 0, [labels.shape[1] - 1, labels.shape[0] - 1])
    in_sheet = labels[ix[:, 1], ix[:, 0]] == np.arange(1, n + 1)
    rounded[1:] = (rng.random(n) < canvas.mitotic_fraction) & in_sheet
    for lab in np.flatnonzero(rounded):
        cx, cy = float(pts[lab - 1, 0]), float(pts[lab - 1, 1])
        r = rng.uniform(6.0, 9.0)
        win = window(canvas.shape, cx, cy, r / px + 1)
        if win is None:
            continue
        cap = rng.uniform(8.0, 14.0) * cap_profile(ellipse_q(win, cx, cy, r, r, 0.0, px), 0.5)
        h[win] = np.where(cap > h[win], cap, h[win])
        labels[win] = np.where(cap > 0, lab, labels[win])
    return rounded


def build(canvas: Canvas, rng: np.random.Generator) -> Geometry:
    """Epithelial islands on ``canvas`` (see the module docstring)."""
    px = canvas.px
    mask, target = islands(canvas, rng)
    spacing = rng.uniform(9.0, 16.0)
    pts = lattice(canvas, spacing, rng)
    labels = np.where(mask, voronoi(canvas.shape, pts), 0).astype(np.int32)
    h, nuclei, q, w_e = _sheet_height(labels, pts, canvas, rng)
    rounded = _round_up(h, labels, pts, canvas, rng)
    h = np.where(labels > 0, np.maximum(h, 0.05), 0.0).astype(np.float32)
    nuc_soft = np.clip((1.15 - q) / 0.3, 0.0, 1.0)
    weight = np.where(labels > 0, 0.06 + 0.1 * np.exp(-np.maximum(q - 1.0, 0.0) * 2.0), 0.0)
    opl, absorb, _ = cell_opl(
        h, labels, nuc_soft, nuclei, weight, px, canvas.dn_cytoplasm, rng, (1, 4)
    )
    kinds = ["rounded" if r else "epithelial" for r in rounded[1:]]
    params = {
        "n_seeds": len(pts),
        "n_mitotic": count_rounded(kinds),
        "island_target": target,
        "cell_spacing_um": spacing,
        "edge_width_um": w_e,
    }
    nucleus = (q < 1.0) & (labels > 0)
    return Geometry(h, labels, opl, absorb, nucleus, pts, kinds, params)
