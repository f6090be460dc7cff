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
optics see no wrap-around) and cropped. Image formation lives in :mod:`training.sim.render`.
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

from training.sim import render
from training.sim.cell_layout import (
    CONFLUENT_AREA_UM2,
    Cell,
    draw_cells,
    label_cells,
    remove_fragments,
    seed_layout,
    smooth_noise,
)

__all__ = ["CONFLUENT_AREA_UM2", "Scene", "SceneConfig", "simulate_scene", "smooth_noise"]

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
    h_n, h_e = _per_cell(n, rng, 0.5, 1.5), _per_cell(n, rng, 0.1, 0.3)
    gamma = _per_cell(n, rng, 0.6, 1.4)
    b_nb = np.maximum(h_n - _per_cell(n, rng, 0.3, 1.0), 0.1)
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
    Returns (height, rho, owner): ρ and owner of :func:`nucleus_rho` (the renderer needs them).
    """
    n = len(cells)
    h, maps = _lamella(labels, nuclei, n, px, rng)
    rho, own, d_edge, h_n = maps["rho"], maps["own"], maps["d_edge"], maps["h_n"]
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
    return h.astype(np.float32), rho, maps["owner"]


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
    seeds = seed_layout((cfg.height, cfg.width), px, cfg.confluence, shape, m, rng)
    cells = draw_cells(seeds, cfg.spread_area_um2, cfg.mitotic_fraction, rng)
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
