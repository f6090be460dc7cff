"""Rounded cells and piled-up clusters: mitotic, loosely attached or aggregating cells.

Outside the spread-cell height range on purpose (``rig-facts.md``: rounded mitotic cells
are much taller). Clusters of 1–12 cells: caps of footprint radius 5–10 µm and height
0.7–1.2 × the radius (4–12 µm), profile (1 − q²)^p, p 0.4–0.7 (near-spherical); a cluster
grows as a random walk, each new cell 0.8–1.5 radii from a previous one. Per cluster the
cells lie side by side ("max": the surface is the upper envelope) or pile up ("sum":
30–60 % of them lie on the others, adding 3–8 µm each), so clumps reach 10–25 µm. A fifth
of the single cells are dividing pairs (two daughter caps and a 1–2 µm bridge). Cells carry
0–4 blebs (radius 1–3 µm, 0.5–2 µm high) on their surface; half of the cells (interphase)
show a central nucleus. With probability 0.5 the clusters sit on a sparse HeLa-like
monolayer (confluence 0.1–0.5; heights add). ``confluence`` 1 ≈ one cell per 400 µm².
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from celldepth.training.sim.families import hela
from celldepth.training.sim.families.base import Canvas, Geometry, cap_profile, ellipse_q, window
from celldepth.training.sim.families.layers import Layers

AREA_PER_CELL_UM2 = 400.0


def _cluster(
    centre: np.ndarray, size: int, px: float, rng: np.random.Generator
) -> list[tuple[np.ndarray, float, float, bool]]:
    """Cells of one cluster: (centre px, radius µm, height µm, on top) each."""
    r = rng.uniform(5.0, 10.0)
    cells = [(centre, r, r * rng.uniform(0.7, 1.2), False)]
    pile = size > 2 and rng.random() < 0.5
    top_share = rng.uniform(0.3, 0.6)
    for _ in range(size - 1):
        prev = cells[int(rng.integers(len(cells)))]
        r = rng.uniform(5.0, 10.0)
        on_top = pile and rng.random() < top_share
        dist = (0.3 if on_top else rng.uniform(0.8, 1.5)) * (prev[1] + r) / px
        ang = rng.uniform(0, 2 * np.pi)
        c = prev[0] + dist * np.array([np.cos(ang), np.sin(ang)])
        height = rng.uniform(3.0, 8.0) if on_top else r * rng.uniform(0.7, 1.2)
        cells.append((c, r, height, on_top))
    return cells


def _cap(
    shape: tuple[int, int],
    c: np.ndarray,
    r: float,
    height: float,
    px: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, tuple[slice, slice]] | None:
    """A rounded cell with blebs: (height µm float32, canvas window)."""
    win = window(shape, float(c[0]), float(c[1]), 1.3 * r / px + 2)
    if win is None:
        return None
    e, th = rng.uniform(1.0, 1.25), rng.uniform(0, np.pi)
    q = ellipse_q(win, float(c[0]), float(c[1]), r * np.sqrt(e), r / np.sqrt(e), th, px)
    h = height * cap_profile(q, rng.uniform(0.4, 0.7))
    for _ in range(int(rng.integers(0, 5))):
        a = rng.uniform(0, 2 * np.pi)
        bx, by = c + rng.uniform(0.5, 1.0) * r / px * np.array([np.cos(a), np.sin(a)])
        rb = rng.uniform(1.0, 3.0)
        h = h + rng.uniform(0.5, 2.0) * cap_profile(ellipse_q(win, bx, by, rb, rb, 0.0, px), 0.5)
    return h.astype(np.float32), win


def _pair(
    c: np.ndarray, r: float, height: float, px: float, rng: np.random.Generator
) -> list[tuple[np.ndarray, float, float]]:
    """A dividing pair: two daughter caps touching, plus a thin bridge cap between them."""
    a = rng.uniform(0, 2 * np.pi)
    u = np.array([np.cos(a), np.sin(a)])
    rd = r * rng.uniform(0.7, 0.85)
    off = rd * rng.uniform(0.9, 1.1) / px * u
    bridge = (c, rng.uniform(1.0, 2.0), rng.uniform(1.0, 2.0))
    return [(c - off, rd, height * 0.9), (c + off, rd, height * 0.9), bridge]


def _base(canvas: Canvas, rng: np.random.Generator) -> Geometry | None:
    """A sparse HeLa-like monolayer under the clusters (probability 0.5), else None."""
    if rng.random() >= 0.5:
        return None
    return hela.build(replace(canvas, confluence=float(rng.uniform(0.1, 0.5))), rng)


def _clusters(
    canvas: Canvas, rng: np.random.Generator
) -> tuple[list[tuple[np.ndarray, float, float, bool]], int]:
    """All cells of all clusters (see :func:`_cluster`) and the number of clusters."""
    px, (fh, fw), shape = canvas.px, canvas.frame, canvas.shape
    n_frame = canvas.confluence * rng.uniform(0.85, 1.15) * fh * fw * px * px / AREA_PER_CELL_UM2
    n_want = max(1, round(n_frame * shape[0] * shape[1] / (fh * fw)))
    cells: list[tuple[np.ndarray, float, float, bool]] = []
    n_clusters = 0
    while len(cells) < n_want:
        size = int(min(rng.geometric(0.3), 12))
        cells += _cluster(rng.random(2) * [shape[1], shape[0]], size, px, rng)
        n_clusters += 1
    return cells, n_clusters


def _draw(
    layers: Layers,
    label: int,
    cell: tuple[np.ndarray, float, float, bool],
    px: float,
    rng: np.random.Generator,
) -> bool:
    """Draw one cell (or a dividing pair); returns whether it was a pair."""
    c, r, height, on_top = cell
    shape = (layers.height.shape[0], layers.height.shape[1])
    pair = not on_top and rng.random() < 0.2
    parts = _pair(c, r, height, px, rng) if pair else [(c, r, height)]
    interphase = not pair and rng.random() < 0.5
    mode = "sum" if on_top else "max"
    for pc, pr, ph in parts:
        cap = _cap(shape, pc, pr, ph, px, rng)
        if cap is None:
            continue
        patch, win = cap
        if interphase:
            nuc = (float(pc[0]), float(pc[1]), pr * 0.6, pr * 0.55, rng.uniform(0, np.pi))
            layers.add(label, patch, win, mode, ellipse_q(win, *nuc, px), nuc)
        else:
            layers.add(label, patch, win, mode)
    return pair


def build(canvas: Canvas, rng: np.random.Generator) -> Geometry:
    """Rounded cells and clusters on ``canvas`` (see the module docstring)."""
    px = canvas.px
    base = _base(canvas, rng)
    cells, n_clusters = _clusters(canvas, rng)
    layers = Layers(canvas.shape, len(cells), canvas.dn_cytoplasm, rng)
    n_pairs = sum(_draw(layers, i + 1, cell, px, rng) for i, cell in enumerate(cells))
    params = {
        "n_seeds": len(cells),
        "n_mitotic": len(cells),
        "n_clusters": n_clusters,
        "n_dividing": n_pairs,
        "monolayer": base is not None,
    }
    centres = np.asarray([c[0] for c in cells])
    geo = layers.geometry(centres, ["rounded"] * len(cells), px, rng, params, (1, 4))
    return geo if base is None else _stack(base, geo)


def _stack(base: Geometry, top: Geometry) -> Geometry:
    """Clusters lying on a monolayer: heights and optical paths add; labels of the top win."""
    n0 = len(base.kinds)
    over = top.labels > 0
    return Geometry(
        height=(base.height + top.height).astype(np.float32),
        labels=np.where(over, top.labels + n0, base.labels).astype(np.int32),
        opl=(base.opl + top.opl).astype(np.float32),
        absorb=(base.absorb + top.absorb).astype(np.float32),
        nucleus=np.where(over, top.nucleus, base.nucleus),
        centres=np.concatenate([base.centres, top.centres]),
        kinds=base.kinds + top.kinds,
        params={**top.params, "n_monolayer": n0},
    )
