"""Classical dense fills of sparse contacts: the baselines the network is compared with.

Every fill takes ``points`` (N,3) float (x px, y px, height µm), ``shape`` (H, W), an
optional ``image`` and the image's ``pixel_size_um`` (µm/px, keyword) and returns float32
(H, W) µm. ``ellipse`` and ``edge-aware`` need the image. Only ``ellipse`` reads the pixel
size (it segments cells, whose size is in µm); the others work in pixels and ignore it.
Definitions:

- ``nearest``: every pixel takes the height of the Euclidean-nearest contact, contacts taken
  at their rounded pixel (exact distance transform; contacts sharing a pixel are averaged;
  ties between equidistant contacts are broken by scipy's scan order).
- ``delaunay``: :func:`celldepth.core.augment.global_fill` (the paper's global augmentation).
- ``bilinear``: the paper's "bilinear interpolation of the sparse depth", made precise as a
  least-squares *bilinear spline*: a regular grid of ``nx × ny`` nodes spanning the pixel
  centres (corner nodes on the corner pixels, ``nx·ny ≈ min(N/2, 4096)``, ``nx/ny ≈ W/H``,
  at least 2×2)
  carries node heights ``c``; the surface is the bilinear interpolation of the nodes,
  ``S(x,y) = Σ c_ij·hat_i(x)·hat_j(y)``. ``c`` minimizes
  ``Σ_k (S(x_k,y_k) − z_k)² + λ·(N/M)·(‖Dxx c‖² + 2‖Dxy c‖² + ‖Dyy c‖²)`` with the second and
  mixed node differences (a discrete thin-plate energy; M nodes, λ = ``BILINEAR_LAMBDA`` =
  0.05): the data term fits the contacts, the curvature term fills nodes without contacts
  and damps noise. A plane is reproduced exactly, from any ≥ 3 non-colinear contacts
  (bilinear elements contain planes and every difference above vanishes on one).
- ``ellipse``: Liu et al.'s five-point ellipse fitting. Cells are segmented in the image
  (:func:`celldepth.core.segment.segment_cells`), one ellipse is fitted per cell
  (``cv2.fitEllipse`` on its contour). The dome height ``h`` of a cell is the median height
  of the contacts within ``max(3 px, 0.15·b)`` of its five points (centre and the four
  semi-axis midpoints; ``b`` = semi-minor axis); if there are none, the median of all contacts
  inside the ellipse; if none, the nearest contact to its centre. The substrate level ``z0``
  is the median of the contacts outside every ellipse (0 µm if there are none). The height
  field is ``z0 + (h − z0)·max(0, 1 − r⁸)`` with ``r`` the normalized elliptical radius (1 on
  the ellipse): a flat-topped dome, nearly constant per cell as the paper shows; where
  ellipses overlap the higher dome wins; outside all ellipses ``z0``. Needs the image.
- ``edge-aware``: :func:`celldepth.core.edge_fill.fill`, a weighted least-squares fill on a
  node grid whose smoothness links are cut by the image's edges (first- and second-order
  terms; the contacts exact). Needs the image.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from scipy import ndimage as ndi
from scipy import sparse
from scipy.sparse.linalg import spsolve

from celldepth.core import augment, edge_fill
from celldepth.core.ellipses import Ellipse, cell_ellipses
from celldepth.core.errors import FieldError, InvalidInput
from celldepth.core.segment import segment_cells

BILINEAR_LAMBDA = 0.05
BILINEAR_MAX_NODES = 4096  # 64×64-ish; beyond, the fill is no longer a coarse baseline
DOME_POWER = 8


class Fill(Protocol):
    """A dense fill (module doc): float32 (H, W) µm from points, shape, image, pixel size."""

    def __call__(
        self,
        points: np.ndarray,
        shape: tuple[int, int],
        image: np.ndarray | None = None,
        *,
        pixel_size_um: float,
    ) -> np.ndarray: ...


def _points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
        reason = f"need an (N,3) array of x, y, height_um with N ≥ 1, got shape {pts.shape}"
        raise InvalidInput(f"contacts: {reason}", [FieldError("contacts", reason)])
    return pts[np.isfinite(pts).all(axis=1)]


def _image(image: np.ndarray | None, shape: tuple[int, int], why: str) -> np.ndarray:
    """``image`` of a fill that needs one (``why`` says what for); InvalidInput naming the
    image when it is absent or its (H, W) is not ``shape``."""
    if image is None:
        reason = f"{why}; none was given"
        raise InvalidInput(f"image: {reason}", [FieldError("image", reason)])
    if tuple(image.shape[:2]) != tuple(shape):
        reason = f"image is {image.shape[:2]}, depth grid is {tuple(shape)}"
        raise InvalidInput(f"image: {reason}", [FieldError("image", reason)])
    return image


def nearest_fill(
    points: np.ndarray,
    shape: tuple[int, int],
    image: np.ndarray | None = None,
    *,
    pixel_size_um: float | None = None,
) -> np.ndarray:
    """Height of the nearest contact at every pixel; float32 (H,W) µm.

    Exact Euclidean distance transform (``scipy.ndimage.distance_transform_edt``) to the
    contacts' pixels (x, y rounded, clipped into the image); contacts sharing a pixel give
    it their mean height.
    """
    pts = _points(points)
    h, w = shape
    xi = np.clip(np.rint(pts[:, 0]), 0, w - 1).astype(np.int64)
    yi = np.clip(np.rint(pts[:, 1]), 0, h - 1).astype(np.int64)
    flat = yi * w + xi
    total = np.bincount(flat, weights=pts[:, 2], minlength=h * w)
    count = np.bincount(flat, minlength=h * w)
    seeds = (count > 0).reshape(h, w)
    value = np.divide(total, np.maximum(count, 1)).reshape(h, w)
    _, (iy, ix) = ndi.distance_transform_edt(~seeds, return_distances=True, return_indices=True)
    return np.asarray(value[iy, ix], np.float32)


def delaunay_fill(
    points: np.ndarray,
    shape: tuple[int, int],
    image: np.ndarray | None = None,
    *,
    pixel_size_um: float | None = None,
) -> np.ndarray:
    """The paper's global augmentation (Delaunay + barycentric); float32 (H,W) µm."""
    return np.asarray(augment.global_fill(_points(points), shape), np.float32)


def _hat(coord: np.ndarray, n: int, length: int) -> tuple[np.ndarray, np.ndarray]:
    """Left node index and fraction of ``coord`` on n nodes at i·(length-1)/(n-1)."""
    step = max(length - 1, 1) / (n - 1)
    t = np.clip(np.asarray(coord, np.float64) / step, 0, n - 1)
    i0 = np.minimum(np.floor(t).astype(np.int64), n - 2)
    return i0, t - i0


def _hat_weights(coord: np.ndarray, n: int, length: int) -> sparse.csr_matrix:
    """(len(coord), n) sparse linear-interpolation weights of the nodes."""
    i0, f = _hat(coord, n, length)
    rows = np.repeat(np.arange(i0.size), 2)
    cols = np.column_stack([i0, i0 + 1]).ravel()
    vals = np.column_stack([1 - f, f]).ravel()
    return sparse.csr_matrix((vals, (rows, cols)), shape=(i0.size, n))


def _design(pts: np.ndarray, nx: int, ny: int, shape: tuple[int, int]) -> sparse.csr_matrix:
    """(N, nx·ny) bilinear weights of each contact on the row-major node grid."""
    ix, fx = _hat(pts[:, 0], nx, shape[1])
    iy, fy = _hat(pts[:, 1], ny, shape[0])
    rows, cols, vals = [], [], []
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            rows.append(np.arange(len(pts)))
            cols.append((iy + dy) * nx + ix + dx)
            vals.append(wy * wx)
    coo = (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols)))
    return sparse.csr_matrix(coo, shape=(len(pts), nx * ny))


def _second_diff(n: int) -> sparse.csr_matrix:
    if n < 3:
        return sparse.csr_matrix((0, n))
    return sparse.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(n - 2, n), format="csr")


def _first_diff(n: int) -> sparse.csr_matrix:
    return sparse.diags([-1.0, 1.0], [0, 1], shape=(n - 1, n), format="csr")


def bilinear_grid(n_points: int, shape: tuple[int, int]) -> tuple[int, int]:
    """Node counts (nx, ny) of the bilinear spline for ``n_points`` contacts."""
    h, w = shape
    m = min(max(n_points / 2.0, 4.0), BILINEAR_MAX_NODES)
    nx = max(2, min(w, round(np.sqrt(m * w / h))))
    ny = max(2, min(h, round(np.sqrt(m * h / w))))
    return nx, ny


def bilinear_fill(
    points: np.ndarray,
    shape: tuple[int, int],
    image: np.ndarray | None = None,
    *,
    pixel_size_um: float | None = None,
) -> np.ndarray:
    """Least-squares bilinear spline through the contacts (module doc); float32 (H,W) µm."""
    pts = _points(points)
    h, w = shape
    nx, ny = bilinear_grid(len(pts), shape)
    a = _design(pts, nx, ny, shape)
    d2x = sparse.kron(sparse.eye(ny), _second_diff(nx))
    d2y = sparse.kron(_second_diff(ny), sparse.eye(nx))
    dxy = sparse.kron(_first_diff(ny), _first_diff(nx)) * np.sqrt(2.0)
    reg = sparse.vstack([d2x, d2y, dxy])
    lam = BILINEAR_LAMBDA * len(pts) / (nx * ny)
    lhs = (a.T @ a + lam * (reg.T @ reg) + 1e-9 * sparse.eye(nx * ny)).tocsc()
    nodes = np.asarray(spsolve(lhs, a.T @ pts[:, 2])).reshape(ny, nx)
    gx = _hat_weights(np.arange(w, dtype=np.float64), nx, w)
    gy = _hat_weights(np.arange(h, dtype=np.float64), ny, h)
    return np.asarray(gy @ (gx @ nodes.T).T, np.float32)


def _dome_height(ell: Ellipse, pts: np.ndarray, r: np.ndarray) -> float:
    five = ell.five_points()
    near = np.hypot(pts[:, None, 0] - five[None, :, 0], pts[:, None, 1] - five[None, :, 1])
    close = near.min(axis=1) <= max(3.0, 0.15 * ell.b)
    if close.any():
        return float(np.median(pts[close, 2]))
    if (r < 1).any():
        return float(np.median(pts[r < 1, 2]))
    k = int(np.argmin(np.hypot(pts[:, 0] - ell.cx, pts[:, 1] - ell.cy)))
    return float(pts[k, 2])


def ellipse_fill(
    points: np.ndarray,
    shape: tuple[int, int],
    image: np.ndarray | None = None,
    *,
    pixel_size_um: float,
) -> np.ndarray:
    """Five-point ellipse fitting (module doc); float32 (H,W) µm. Needs ``image``, whose cells
    are segmented at ``pixel_size_um`` (µm/px)."""
    image = _image(image, shape, "the ellipse method segments cells in the image")
    pts = _points(points)
    ellipses = cell_ellipses(segment_cells(image, pixel_size_um=pixel_size_um))
    radii = [ell.radius(pts[:, 0], pts[:, 1]) for ell in ellipses]
    outside = np.ones(len(pts), bool)
    for r in radii:
        outside &= r >= 1
    z0 = float(np.median(pts[outside, 2])) if outside.any() else 0.0
    out = np.full(shape, z0, np.float32)
    for ell, r in zip(ellipses, radii, strict=True):
        _paint_dome(out, ell, _dome_height(ell, pts, r), z0)
    return out


def _paint_dome(out: np.ndarray, ell: Ellipse, height: float, z0: float) -> None:
    """Raise ``out`` (in place) to the flat-topped dome of one ellipse."""
    h, w = out.shape
    reach = max(ell.a, ell.b) + 1
    x0, x1 = max(0, int(ell.cx - reach)), min(w, int(ell.cx + reach) + 2)
    y0, y1 = max(0, int(ell.cy - reach)), min(h, int(ell.cy + reach) + 2)
    if x0 >= x1 or y0 >= y1:
        return
    ys, xs = np.mgrid[y0:y1, x0:x1]
    r = ell.radius(xs, ys)
    dome = z0 + (height - z0) * np.clip(1 - r**DOME_POWER, 0, None)
    inside = r < 1
    win = out[y0:y1, x0:x1]
    win[inside] = np.maximum(win[inside], dome[inside]) if height >= z0 else dome[inside]


def edge_aware_fill(
    points: np.ndarray,
    shape: tuple[int, int],
    image: np.ndarray | None = None,
    *,
    pixel_size_um: float | None = None,
) -> np.ndarray:
    """The edge-aware fill (:mod:`celldepth.core.edge_fill`); float32 (H,W) µm. Needs
    ``image``, whose edges it follows (in pixels: the pixel size is not read)."""
    image = _image(image, shape, "the edge-aware method follows the image's edges")
    return edge_fill.fill(_points(points), shape, image)


# The classical methods, in the order the service lists them (celldepth.engine_inputs.METHODS).
FILLS: dict[str, Fill] = {
    "delaunay": delaunay_fill,
    "nearest": nearest_fill,
    "bilinear": bilinear_fill,
    "ellipse": ellipse_fill,
    "edge-aware": edge_aware_fill,
}


def fill(
    method: str,
    points: np.ndarray,
    shape: tuple[int, int],
    image: np.ndarray | None = None,
    *,
    pixel_size_um: float,
) -> np.ndarray:
    """Dense float32 (H,W) µm fill by ``method`` (a key of FILLS) of an image of
    ``pixel_size_um`` (µm/px); InvalidInput("method") for an unknown method."""
    if method not in FILLS:
        reason = f"unknown method {method!r}; valid: {', '.join(FILLS)}"
        raise InvalidInput(f"method: {reason}", [FieldError("method", reason)])
    grid = (int(shape[0]), int(shape[1]))
    return np.asarray(FILLS[method](points, grid, image, pixel_size_um=pixel_size_um), np.float32)
