"""HeLa-like monolayer (``rig-facts.md``, "Cells"): the rig's reference family.

Layout (:mod:`celldepth.training.sim.cell_layout`): jittered, clustered seeds compete for space
through
a weighted distance with a noise-perturbed radial profile, so outlines are irregular and
neighbours abut in confluent areas while gaps of substrate remain in sparse ones;
``n ≈ confluence · frame area / 750 µm²``. Each cell gets an off-centre nucleus (an ellipse
of 12–20 µm) under a dome (peak 3–7 µm) on a lamella that thins from 0.5–1.5 µm near the
nucleus to 0.1–0.3 µm at a free edge, with 0.3–1 µm valleys at cell–cell borders and
0.05–0.2 µm ruffles. A few cells are rounded (mitotic): small, circular, 8–12 µm tall.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from celldepth.training.sim.cell_layout import (
    Cell,
    draw_cells,
    label_cells,
    remove_fragments,
    seed_layout,
    smooth_noise,
)
from celldepth.training.sim.families.base import (
    Canvas,
    Geometry,
    count_rounded,
    edge_distances,
    per_cell,
)
from celldepth.training.sim.families.optical import cell_opl

SPREAD_AREA_UM2 = (1000.0, 3000.0)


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


def _lamella(
    labels: np.ndarray, nuclei: np.ndarray, n: int, px: float, rng: np.random.Generator
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Lamella height float32 (H, W) µm and the maps the dome needs.

    t = d_edge / (d_edge + d_nucleus) runs from 0 at the cell edge to 1 at the nucleus.
    Towards free substrate the lamella thins as h_e + (h_n − h_e)·t^γ (h_n 0.5–1.5 µm,
    h_e 0.1–0.3 µm); towards a neighbour it dips into a valley 0.3–1 µm below h_n, rising
    fast (1 − (1 − t)³). The two blend by which edge is nearer (tanh over 2 µm).
    """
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
    h_n, h_e = per_cell(n, rng, 0.5, 1.5), per_cell(n, rng, 0.1, 0.3)
    gamma = per_cell(n, rng, 0.6, 1.4)
    b_nb = np.maximum(h_n - per_cell(n, rng, 0.3, 1.0), 0.1)
    b_nb_map = cv2.GaussianBlur(b_nb[labels], (0, 0), 2.0 / px)
    f_nb = 0.5 * (1.0 + np.tanh((d_sub - d_nb) / 2.0))
    free = h_e[labels] + (h_n - h_e)[labels] * t ** gamma[labels]
    crowded = b_nb_map + (h_n[labels] - b_nb_map) * (1.0 - (1.0 - t) ** 3)
    maps = {"rho": rho, "owner": owner, "own": own, "d_edge": d_edge, "h_n": h_n}
    return (1.0 - f_nb) * free + f_nb * crowded, maps


def height_map(
    labels: np.ndarray,
    cells: list[Cell],
    dmin: np.ndarray,
    nuclei: np.ndarray,
    px: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True height float32 (H, W) µm from the labelled outlines and the nuclei.

    Lamella (:func:`_lamella`) + nucleus dome (peak N(5, 0.9) clipped to 3–7 µm, base
    1.15–1.45 × the nucleus, profile (1 − (ρ/s)²)^p) + ruffles (0.05–0.2 µm, mostly within
    3 µm of the edge); rounded cells are caps 8–12 µm tall. Substrate is exactly 0.
    Returns (height, rho, owner): ρ and owner of :func:`nucleus_rho`.
    """
    n = len(cells)
    h, maps = _lamella(labels, nuclei, n, px, rng)
    rho, own, d_edge, h_n = maps["rho"], maps["own"], maps["d_edge"], maps["h_n"]
    peak = np.zeros(n + 1, np.float32)
    peak[1:] = np.clip(rng.normal(5.0, 0.9, n), 3.0, 7.0)
    spread, power = per_cell(n, rng, 1.15, 1.45), per_cell(n, rng, 0.8, 1.5)
    u = np.clip(1.0 - (rho / np.maximum(spread[labels], 1e-3)) ** 2, 0.0, 1.0)
    dome = (peak - h_n)[labels] * u ** power[labels] * np.minimum(1.0, d_edge / 3.0)
    h = h + np.where(own, dome, 0.0)
    ruffle = smooth_noise(labels.shape, 0.6 / px, rng) * per_cell(n, rng, 0.05, 0.2)[labels]
    h = h + ruffle * (0.1 + 0.9 * np.exp(-d_edge / 3.0))
    h = np.where(labels > 0, np.maximum(h, 0.03), 0.0)
    mito = np.zeros(n + 1, bool)
    mito[1:] = [c.mitotic for c in cells]
    tall = per_cell(n, rng, 8.0, 12.0)
    h = np.where(mito[labels], tall[labels] * np.sqrt(np.clip(1.0 - dmin**2, 0.0, 1.0)) + 0.05, h)
    h[labels == 0] = 0.0
    return h.astype(np.float32), rho, maps["owner"]


def build(canvas: Canvas, rng: np.random.Generator) -> Geometry:
    """A HeLa-like monolayer on ``canvas`` (see the module docstring)."""
    px = canvas.px
    seeds = seed_layout(canvas.frame, px, canvas.confluence, canvas.shape, canvas.margin, rng)
    spread = canvas.spread_area_um2 or SPREAD_AREA_UM2
    cells = draw_cells(seeds, spread, canvas.mitotic_fraction, rng)
    labels, dmin = label_cells(cells, canvas.shape, px, rng)
    labels = remove_fragments(labels, px)
    d_sub, d_nb = edge_distances(labels, px)
    nuclei = place_nuclei(labels, np.minimum(d_sub, d_nb), cells, px, rng)
    height, rho, owner = height_map(labels, cells, dmin, nuclei, px, rng)
    own = (owner == labels) & (labels > 0)
    nuc_soft = np.where(own, np.clip((1.15 - rho) / 0.3, 0.0, 1.0), 0.0)  # soft envelope
    weight = np.where(own, np.where(rho < 1, 0.15, np.exp(-(rho - 1) * 1.5)), 0.08)
    opl, absorb, _ = cell_opl(
        height, labels, nuc_soft, nuclei, weight, px, canvas.dn_cytoplasm, rng
    )
    kinds = ["rounded" if c.mitotic else "spread" for c in cells]
    return Geometry(
        height=height,
        labels=labels,
        opl=opl,
        absorb=absorb,
        nucleus=own & (rho < 1.0),
        centres=seeds,
        kinds=kinds,
        params={"n_seeds": len(seeds), "n_mitotic": count_rounded(kinds)},
    )
