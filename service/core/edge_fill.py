"""The edge-aware fill: sparse contacts interpolated smoothly inside image regions, with
height free to change across image edges (a weighted least-squares, Levin-style fill).

Model. Cell heights are smooth domes that fall to the dish at cell borders, and those
borders are edges of the image; a contact says most about pixels it is not separated from
by an edge. The height is solved on a node grid every ``grid_px`` pixels (node ``(r, c)`` at
pixel ``(x, y) = (c·grid_px, r·grid_px)``; ``ceil((H−1)/grid_px)+1`` rows, likewise columns),
the nodes linked to their 4 neighbours (an image so large that this makes more than
:data:`MAX_NODES` nodes gets the finest coarser grid that does not). Each link gets an
affinity from the image (:func:`affinities`):

    g = |∇(G_s ∗ normalize_image(image))|     (z-score per px, Gaussian σ s = edge_sigma_px)
    m_ij = max of g over the (grid_px+1)² pixels of the square the link crosses
    w_ij = floor + (1 − floor)·exp(−m_ij / edge_scale)            (1 = same region, ~0 = edge)

and the node heights u (µm) minimize

    E(u) = Σ_k (B_k·u − z_k)²                                          data: the contacts
         + membrane · Σ_links w_ij·(u_i − u_j)²                        first order
         + bending  · Σ_i (u_i − Σ_j w_ij·u_j / Σ_j w_ij)²             second order

where B_k are contact k's bilinear weights on its four nodes and z_k its height. The
first-order term fills each region towards the heights of its own contacts; the second-order
one (the squared random-walk Laplacian of the weighted graph) keeps domes round instead of
flattening them; both vanish across edges, so two sides of a cell border do not average.
On a flat image every w_ij is 1 and the fill is a smooth (membrane + thin-plate) interpolant.
``floor`` keeps every region linked to its neighbours, so one without contacts takes theirs
and the system (SPD as soon as there is one contact) has one solution. It is solved by a
banded Cholesky factorization (LAPACK, through scipy), the nodes are resampled bilinearly to
every pixel, and the contacts are made exact at their pixels by adding the Delaunay fill of
what the map misses there (:func:`celldepth.core.augment.global_fill` of the residuals).

Parameters (:data:`PARAMS`): grid_px 4, edge_sigma_px 2.0, edge_scale 0.08, floor 1e-4,
membrane 0.75, bending 0.15, chosen on development scenes only, by the mean over 50 and 300
given contacts of the held-out MAE (never dense depth, never a test set)::

    celldepth-train simulate --out data/dev-edge --count 16 --seed 61 --contacts 450 \\
        --contact-strategy regions uniform --family hela fibroblast epithelial rounded \\
        --contrast brightfield phase hoffman
    python benchmarks/edge_fill.py data/dev-edge --sweep

(grid_px: 4 is the finest spacing within :data:`MAX_NODES` at 640×480, and coarser ones score
worse; docs/evaluation.md, "The edge-aware baseline", has the figures).

Shapes: points (N, 3) float x, y (px), height (µm); image (H, W) or (H, W, C) of any dtype;
output float32 (H, W) µm. Works in pixels: the pixel size is not read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy import sparse
from scipy.linalg import solveh_banded

from celldepth.core import preprocess  # a module: preprocess may import this one
from celldepth.core.augment import global_fill
from celldepth.core.errors import FieldError, InvalidInput
from celldepth.core.metrics import sample_bilinear


@dataclass(frozen=True)
class EdgeFillParams:
    """The fill's parameters (module doc): node spacing (px), edge Gaussian σ (px), affinity
    scale (normalized-image z-score per px), affinity floor, and the first- and second-order
    smoothness weights (per link / per node, against 1 per contact)."""

    grid_px: int = 4
    edge_sigma_px: float = 2.0
    edge_scale: float = 0.08
    floor: float = 1e-4
    membrane: float = 0.75
    bending: float = 0.15


PARAMS = EdgeFillParams()
MAX_NODES = 20_000  # a 640×480 image at 4 px; bounds the solve's time and memory


def grid_step(shape: tuple[int, int], grid_px: int) -> int:
    """The node spacing (px) for an (H, W) image: ``grid_px``, or the smallest coarser
    spacing that keeps the grid within :data:`MAX_NODES` nodes."""
    step = max(int(grid_px), 1)
    while math.prod(node_grid(shape, step)) > MAX_NODES:
        step += 1
    return step


def node_grid(shape: tuple[int, int], grid_px: int) -> tuple[int, int]:
    """(rows, columns) of nodes every ``grid_px`` px covering an (H, W) image (≥ 2 each)."""
    h, w = shape
    return max(2, math.ceil((h - 1) / grid_px) + 1), max(2, math.ceil((w - 1) / grid_px) + 1)


def edge_strength(norm: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gradient magnitude of the Gaussian-smoothed (σ ``sigma_px``) normalized image ``norm``
    float32 (H, W): float32 (H, W), z-score per px."""
    smooth = cv2.GaussianBlur(norm, (0, 0), sigma_px, borderType=cv2.BORDER_REPLICATE)
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    return np.asarray(np.hypot(gx, gy) / 8.0, np.float32)  # a 3×3 Sobel sums 8 differences


def affinities(norm: np.ndarray, params: EdgeFillParams) -> tuple[np.ndarray, np.ndarray]:
    """Link affinities (module doc) of a normalized image ``norm`` float32 (H, W): horizontal
    (rows, cols − 1) and vertical (rows − 1, cols) float64 arrays in [floor, 1]. A link's
    edge strength is the largest over the (grid_px+1)² pixels of the square it crosses."""
    h, w = norm.shape
    s = params.grid_px
    ny, nx = node_grid((h, w), s)
    box = np.ones((s + 1, s + 1), np.uint8)  # anchor (0, 0): the max over [y, y+s]×[x, x+s]
    peak = cv2.dilate(edge_strength(norm, params.edge_sigma_px), box, anchor=(0, 0))
    start_r, start_c = (
        np.minimum(np.arange(ny - 1) * s, h - 1),
        np.minimum(np.arange(nx - 1) * s, w - 1),
    )
    side_r = np.clip(np.arange(ny) * s - s // 2, 0, h - 1)
    side_c = np.clip(np.arange(nx) * s - s // 2, 0, w - 1)
    strength = (peak[np.ix_(side_r, start_c)], peak[np.ix_(start_r, side_c)])
    f = params.floor
    wh, wv = (f + (1 - f) * np.exp(-m.astype(np.float64) / params.edge_scale) for m in strength)
    return wh, wv


def _graph(wh: np.ndarray, wv: np.ndarray) -> sparse.csr_matrix:
    """The (n, n) symmetric weighted adjacency of the node grid (row-major nodes)."""
    ny, nx = wv.shape[0] + 1, wh.shape[1] + 1
    idx = np.arange(ny * nx).reshape(ny, nx)
    i = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    j = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    wgt = np.concatenate([wh.ravel(), wv.ravel()])
    coo = (np.r_[wgt, wgt], (np.r_[i, j], np.r_[j, i]))
    return sparse.csr_matrix(coo, shape=(ny * nx, ny * nx))


def _design(pts: np.ndarray, s: int, ny: int, nx: int) -> sparse.csr_matrix:
    """(N, n) bilinear weights of each contact on its four nodes."""
    x = np.clip(pts[:, 0] / s, 0, nx - 1)
    y = np.clip(pts[:, 1] / s, 0, ny - 1)
    x0 = np.minimum(np.floor(x).astype(np.int64), nx - 2)
    y0 = np.minimum(np.floor(y).astype(np.int64), ny - 2)
    fx, fy = x - x0, y - y0
    rows = np.tile(np.arange(len(pts)), 4)
    cols = np.concatenate([(y0 + dy) * nx + x0 + dx for dy in (0, 1) for dx in (0, 1)])
    vals = np.concatenate([wy * wx for wy in (1 - fy, fy) for wx in (1 - fx, fx)])
    return sparse.csr_matrix((vals, (rows, cols)), shape=(len(pts), ny * nx))


def solve_nodes(
    pts: np.ndarray, wh: np.ndarray, wv: np.ndarray, params: EdgeFillParams
) -> np.ndarray:
    """Node heights (rows, cols) float64 µm minimizing E (module doc) for contacts ``pts``
    (N ≥ 1, 3) and the link affinities of :func:`affinities`."""
    ny, nx = wv.shape[0] + 1, wh.shape[1] + 1
    adj = _graph(wh, wv)
    deg = np.asarray(adj.sum(axis=1)).ravel()
    walk = sparse.identity(ny * nx, format="csr") - sparse.diags(1.0 / deg) @ adj
    data = _design(pts, params.grid_px, ny, nx)
    lhs = (
        data.T @ data
        + params.membrane * (sparse.diags(deg) - adj)
        + params.bending * (walk.T @ walk)
    )
    return _solve_banded(lhs.tocoo(), data.T @ pts[:, 2], ny, nx).reshape(ny, nx)


def _solve_banded(lhs: sparse.coo_matrix, rhs: np.ndarray, ny: int, nx: int) -> np.ndarray:
    """x of the SPD system ``lhs`` x = ``rhs`` over row-major nodes, by a banded Cholesky
    (LAPACK) with the nodes numbered along the shorter grid side (half-bandwidth 2·min(ny, nx):
    the second-order term reaches two links)."""
    order = np.arange(ny * nx).reshape(ny, nx)
    if nx > ny:  # number down the columns: a narrower band
        order = order.T
    rank = np.empty(ny * nx, np.int64)
    rank[order.ravel()] = np.arange(ny * nx)
    i, j = rank[lhs.row], rank[lhs.col]
    upper = j >= i
    band = int((j - i)[upper].max())
    ab = np.zeros((band + 1, ny * nx))
    ab[band - (j - i)[upper], j[upper]] = lhs.data[upper]  # canonical: no duplicate entries
    x = solveh_banded(ab, rhs[order.ravel()], check_finite=False)
    out = np.empty(ny * nx)
    out[order.ravel()] = x
    return out


def _upsample(nodes: np.ndarray, shape: tuple[int, int], s: int) -> np.ndarray:
    """Bilinear resampling of node heights (rows, cols) to every pixel: float32 (H, W)."""
    h, w = shape
    map_x = np.broadcast_to(np.arange(w, dtype=np.float32) / s, (h, w))
    map_y = np.broadcast_to((np.arange(h, dtype=np.float32) / s)[:, None], (h, w))
    src = nodes.astype(np.float32)
    return cv2.remap(src, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def fill(
    points: np.ndarray,
    shape: tuple[int, int],
    image: np.ndarray,
    params: EdgeFillParams = PARAMS,
) -> np.ndarray:
    """The edge-aware fill (module doc) of ``points`` (N, 3) x, y (px), height (µm) over the
    (H, W) grid of ``image`` (H, W) or (H, W, C), any dtype: float32 (H, W) µm, equal to the
    contacts at their pixels. Non-finite rows are ignored; InvalidInput when none is left or
    the image's size is not ``shape``."""
    return fill_normalized(points, shape, preprocess.normalize_image(image), params)


def fill_normalized(
    points: np.ndarray,
    shape: tuple[int, int],
    norm: np.ndarray,
    params: EdgeFillParams = PARAMS,
) -> np.ndarray:
    """:func:`fill` of an image already normalized (``norm`` float32 (H, W), from
    celldepth.core.preprocess.normalize_image): ``global_fill(points, shape)``'s signature
    plus the image, so that the network's ``fill`` input can be this fill (network_inputs has
    ``norm`` at hand). float32 (H, W) µm."""
    h, w = int(shape[0]), int(shape[1])
    if tuple(norm.shape[:2]) != (h, w):
        reason = f"image is {norm.shape[:2]}, depth grid is {(h, w)}"
        raise InvalidInput(f"image: {reason}", [FieldError("image", reason)])
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        reason = "need at least one finite contact"
        raise InvalidInput(f"points: {reason}", [FieldError("points", reason)])
    params = replace(params, grid_px=grid_step((h, w), params.grid_px))
    wh, wv = affinities(np.asarray(norm, np.float32), params)
    out = _upsample(solve_nodes(pts, wh, wv, params), (h, w), params.grid_px)
    miss = pts[:, 2] - sample_bilinear(out, pts[:, :2])
    out = out + global_fill(np.column_stack([pts[:, :2], miss]), (h, w))
    return np.asarray(out, np.float32)
