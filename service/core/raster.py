"""Piecewise-planar fill of a Delaunay triangulation by scanline rasterization.

Used by :func:`celldepth.core.augment.global_fill` through :func:`fill_points`, which tries
the compiled path (:mod:`celldepth.core.delaunay_jit`, :mod:`celldepth.core.raster_jit`) first;
this module's vectorized rasterizer is its exact fallback. The plane is partitioned into convex
polygons: the Delaunay triangles, one outward strip per hull edge (bounded by the edge's
outward normals at its two ends) and one wedge per hull vertex (between the normals of
its two edges). On each polygon the fill is one plane ``z = a·x + b·y + c``: barycentric
interpolation in a triangle; the linear interpolation along the edge, constant along the
normal, in a strip; the vertex height in a wedge. That is exactly "the value at the
nearest point of the hull boundary" outside the hull.

Every pixel centre (integer x, y) is given to exactly one polygon by a half-open
scanline rule (rows ``ymin <= r < ymax``, columns ``ceil(x_left) <= c < ceil(x_right)``,
shared edges evaluated bit-identically from canonically ordered endpoints), so adjacent
polygons neither overlap nor leave gaps. Vectorized fast path (all polygons as triangles): the
row spans, sorted in raster order, must tile the grid exactly; each image row is then
the prefix sum of per-pixel increments (plane slope inside a span, the jump between
planes at a span start), computed with ``cv2.integral`` in row blocks. If the spans do
not tile (floating-point corner cases, degenerate slivers), a label-map path recomputes
every pixel claimed by no polygon or by two exactly (barycentric / nearest boundary).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import Delaunay

from celldepth.core.delaunay_jit import triangulate
from celldepth.core.raster_jit import DEGENERATE_AREA, fill_triangulation

_ID_BIAS = float(1 << 24)  # label encoding in the diff map: count * 2**24 + (id + 1)
_BLOCK_PIXELS = 1 << 15  # pixels per rendered block (per-pixel passes stay in cache)


def _spans(polys: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """Row spans of convex polygons (P, K, 2): (polygon id, row, first col, end col)."""
    h, w = shape
    x, y = polys[..., 0], polys[..., 1]
    r0 = np.clip(np.ceil(y.min(axis=1)), 0, h).astype(np.int64)
    r1 = np.clip(np.ceil(y.max(axis=1)), 0, h).astype(np.int64)
    n = np.maximum(r1 - r0, 0)
    pid = np.repeat(np.arange(polys.shape[0]), n)
    rows = np.arange(pid.size) - np.repeat(np.cumsum(n) - n, n) + np.repeat(r0, n)
    # Edges with canonical endpoint order (lower y first, then lower x), so an edge shared
    # by two polygons yields bit-identical crossings in both.
    xa, ya = x, y
    xb, yb = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    swap = (yb < ya) | ((yb == ya) & (xb < xa))
    xa, xb = np.where(swap, xb, xa), np.where(swap, xa, xb)
    ya, yb = np.where(swap, yb, ya), np.where(swap, ya, yb)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = (xb - xa) / (yb - ya)
    r = rows[:, None].astype(np.float64)
    xa_r, ya_r, yb_r, slope_r = xa[pid], ya[pid], yb[pid], slope[pid]
    active = (ya_r <= r) & (r < yb_r)
    with np.errstate(invalid="ignore"):  # inactive horizontal edges: 0 * inf
        cross = xa_r + (r - ya_r) * slope_r
    left = np.where(active, cross, np.inf).min(axis=1)
    right = np.where(active, cross, -np.inf).max(axis=1)
    c0 = np.clip(np.ceil(left), 0, w)
    c1 = np.clip(np.ceil(right), 0, w)
    keep = c1 > c0
    return pid[keep], rows[keep], c0[keep].astype(np.int64), c1[keep].astype(np.int64)


def label_map(polys: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) int64 map of the polygon owning each pixel centre; -1 where none or several."""
    h, w = shape
    pid, rows, c0, c1 = _spans(polys, shape)
    code = pid.astype(np.float64) + 1.0 + _ID_BIAS
    size = h * (w + 1)
    diff = np.bincount(rows * (w + 1) + c0, weights=code, minlength=size)
    diff -= np.bincount(rows * (w + 1) + c1, weights=code, minlength=size)
    acc = np.cumsum(diff.reshape(h, w + 1)[:, :w], axis=1)
    lab = (acc - (_ID_BIAS + 1.0)).astype(np.int64)
    lab[(acc <= _ID_BIAS) | (acc >= 2 * _ID_BIAS)] = -1
    return lab


def _hull_cycle(tri: Delaunay) -> np.ndarray:
    """Boundary vertices of the triangulation (M,), counter-clockwise (interior on the left).

    The boundary is convex (collinear hull points included), so sorting its vertices by
    angle around an interior point orders them.
    """
    s, k = np.nonzero(tri.neighbors == -1)
    simp = tri.simplices
    verts = np.unique(np.concatenate([simp[s, (k + 1) % 3], simp[s, (k + 2) % 3]]))
    p = tri.points[verts] - tri.points.mean(axis=0)  # strictly inside the hull
    return verts[np.argsort(np.arctan2(p[:, 1], p[:, 0]), kind="stable")]


def _outside_polygons(
    xy: np.ndarray, z: np.ndarray, cycle: np.ndarray, reach: float
) -> tuple[np.ndarray, np.ndarray]:
    """Strips (one per hull edge) and wedges (one per hull vertex) with their planes.

    Returns polygons (2M, 4, 2) and planes (2M, 3) of (a, b, c).
    """
    p, q = xy[cycle], xy[np.roll(cycle, -1)]
    zp, zq = z[cycle], z[np.roll(cycle, -1)]
    d = q - p
    length2 = (d**2).sum(axis=1)
    normal = np.stack([d[:, 1], -d[:, 0]], axis=1) / np.sqrt(length2)[:, None]
    # Interior is to the left of p->q (counter-clockwise cycle), so (dy, -dx) points out.
    far_p, far_q = p + reach * normal, q + reach * normal
    strips = np.stack([p, q, far_q, far_p], axis=1)
    slope = (zq - zp) / length2
    strip_planes = np.stack(
        [slope * d[:, 0], slope * d[:, 1], zp - slope * (d * p).sum(axis=1)], axis=1
    )
    # Wedge at q_i (= p_{i+1}) between normal_i and normal_{i+1}.
    far_next = np.roll(far_p, -1, axis=0)
    corner = q + reach * (normal + np.roll(normal, -1, axis=0))
    wedges = np.stack([q, far_q, corner, far_next], axis=1)
    wedge_planes = np.stack([np.zeros_like(zq), np.zeros_like(zq), zq], axis=1)
    return np.concatenate([strips, wedges]), np.concatenate([strip_planes, wedge_planes])


def _triangle_planes(xy: np.ndarray, z: np.ndarray, simp: np.ndarray) -> np.ndarray:
    """(T, 3) plane coefficients (a, b, c) of each triangle; NaN for degenerate ones."""
    p0, p1, p2 = xy[simp[:, 0]], xy[simp[:, 1]], xy[simp[:, 2]]
    z0, z1, z2 = z[simp[:, 0]], z[simp[:, 1]], z[simp[:, 2]]
    u, v = p1 - p0, p2 - p0
    det = u[:, 0] * v[:, 1] - v[:, 0] * u[:, 1]
    ok = np.abs(det) > 2 * DEGENERATE_AREA
    det = np.where(ok, det, 1.0)
    a = ((z1 - z0) * v[:, 1] - (z2 - z0) * u[:, 1]) / det
    b = (u[:, 0] * (z2 - z0) - v[:, 0] * (z1 - z0)) / det
    c = z0 - a * p0[:, 0] - b * p0[:, 1]
    planes = np.stack([a, b, c], axis=1)
    planes[~ok] = np.nan
    return planes


def exact_fill(tri: Delaunay, z: np.ndarray, cycle: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Reference values at (K, 2) query points: barycentric inside, nearest hull point outside."""
    xy = tri.points
    out = np.empty(query.shape[0])
    simplex = tri.find_simplex(query)
    inside = simplex >= 0
    if inside.any():
        trans = tri.transform[simplex[inside]]
        bary2 = np.einsum("kij,kj->ki", trans[:, :2], query[inside] - trans[:, 2])
        bary = np.concatenate([bary2, 1.0 - bary2.sum(axis=1, keepdims=True)], axis=1)
        out[inside] = (bary * z[tri.simplices[simplex[inside]]]).sum(axis=1)
    if (~inside).any():
        qo = query[~inside]
        p, q = xy[cycle], xy[np.roll(cycle, -1)]
        d = q - p
        t = ((qo[:, None, :] - p[None]) * d[None]).sum(axis=2) / (d**2).sum(axis=1)[None]
        t = np.clip(t, 0.0, 1.0)
        near = p[None] + t[..., None] * d[None]
        best = np.argmin(((qo[:, None, :] - near) ** 2).sum(axis=2), axis=1)
        tb = t[np.arange(qo.shape[0]), best]
        out[~inside] = z[cycle][best] * (1 - tb) + z[np.roll(cycle, -1)][best] * tb
    return out


def _as_triangles(quads: np.ndarray) -> np.ndarray:
    """Split convex quads (Q, 4, 2) into triangles (2Q, 3, 2) along the 0-2 diagonal."""
    return np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])


def _triangle_spans(tris: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """Row spans of triangles (P, 3, 2), unsorted, possibly empty: (triangle id, row, c0, c1).

    Rows and columns are float64 integers; the span covers columns c0 <= c < c1.

    Each triangle is split at its middle vertex (by (y, x) order) into an upper and a lower
    part, each between a left and a right edge. Every edge is evaluated from its canonical
    lower endpoint as x(r) = x_lo + (r - y_lo)·s (s computed once from that order), so the
    two triangles sharing an edge see bit-identical crossings and the spans tile each row.
    """
    h, w = shape
    order = _sort3(tris[..., 0], tris[..., 1])
    x = np.take_along_axis(tris[..., 0], order, axis=1).T
    y = np.take_along_axis(tris[..., 1], order, axis=1).T
    with np.errstate(divide="ignore", invalid="ignore"):
        s02, s01, s12 = ((x[j] - x[i]) / (y[j] - y[i]) for i, j in ((0, 2), (0, 1), (1, 2)))
        mid_left = np.tile(x[1] < x[0] + (y[1] - y[0]) * s02, 2)
    rr = np.clip(np.ceil(y), 0, h).astype(np.int64)  # (3, P) first row at/after each vertex
    # Parts: upper rows [rr0, rr1) between edges 02 and 01; lower [rr1, rr2) between 02, 12.
    # An edge is (x_lo, y_lo, slope dx/dy); the middle vertex's side says which is left.
    long_edge = np.stack([np.tile(x[0], 2), np.tile(y[0], 2), np.tile(s02, 2)])
    short_edge = np.stack([np.r_[x[0], x[1]], np.r_[y[0], y[1]], np.r_[s01, s12]])
    left = np.where(mid_left, short_edge, long_edge)
    right = np.where(mid_left, long_edge, short_edge)
    lo = np.r_[rr[0], rr[1]]
    n = np.maximum(np.r_[rr[1], rr[2]] - lo, 0)
    part = np.repeat(np.arange(lo.size), n)
    rows = np.arange(part.size) - np.repeat(np.cumsum(n) - n - lo, n)
    r = rows.astype(np.float64)
    gl, gr = np.repeat(left, n, axis=1), np.repeat(right, n, axis=1)
    c0 = np.ceil(gl[0] + (r - gl[1]) * gl[2])  # exactly x_lo on the vertex's own row
    c1 = np.ceil(gr[0] + (r - gr[1]) * gr[2])
    np.clip(c0, 0, w, out=c0)
    np.clip(c1, 0, w, out=c1)
    return part % tris.shape[0], r, c0, c1


def _sort3(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Per-row argsort (P, 3) of three points by (y, x)."""
    idx = np.tile(np.arange(3), (x.shape[0], 1))
    rows = np.arange(x.shape[0])
    for i, j in ((0, 1), (1, 2), (0, 1)):
        yi, yj = y[rows, idx[:, i]], y[rows, idx[:, j]]
        xi, xj = x[rows, idx[:, i]], x[rows, idx[:, j]]
        swap = (yj < yi) | ((yj == yi) & (xj < xi))
        idx[swap, i], idx[swap, j] = idx[swap, j], idx[swap, i].copy()
    return idx


def _sorted_spans(tris: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, ...] | None:
    """Non-empty spans in raster order (tid, row, col0, flat start, length), or None unless
    they tile the grid exactly."""
    h, w = shape
    tid, rows, col0, col1 = _triangle_spans(tris, shape)
    if rows.size == 0 or rows.size >= 1 << 24:
        return None
    start = (rows * w + col0).astype(np.int64)
    full = col1 > col0
    key = np.where(full, (start << 24) | np.arange(start.size), np.iinfo(np.int64).max)
    order = np.sort(key)[: np.count_nonzero(full)] & ((1 << 24) - 1)
    start = start[order]
    length = (col1[order] - col0[order]).astype(np.int64)
    end = start + length
    if start[0] != 0 or end[-1] != h * w or (start[1:] != end[:-1]).any():
        return None
    return tid[order], rows[order], col0[order], start, length


def _render(tris: np.ndarray, planes: np.ndarray, shape: tuple[int, int]) -> np.ndarray | None:
    """Piecewise-planar image float32 (H, W), or None when the spans do not tile the grid.

    With spans in raster order tiling the grid exactly once, each row of the image is the
    prefix sum of per-pixel increments: the plane's x-slope inside a span and, at a span
    start, the jump from the previous pixel (from 0 at a row start).
    """
    h, w = shape
    spans = _sorted_spans(tris, shape)
    if spans is None:
        return None
    tid, rows, col0, start, length = spans
    a, b, c = planes[:, 0][tid], planes[:, 1][tid], planes[:, 2][tid]
    first = a * col0 + (b * rows + c)
    prev_last = np.empty_like(first)
    prev_last[0] = 0.0
    prev_last[1:] = (first + a * (length - 1))[:-1]
    prev_last[col0 == 0] = 0.0
    jump = first - prev_last
    out = np.empty((h, w), np.float32)
    step = max(1, _BLOCK_PIXELS // w)  # row blocks keep the per-pixel passes in cache
    bounds = np.searchsorted(start, np.minimum(np.arange(0, h + step, step), h) * w)
    for r0, s0, s1 in zip(range(0, h, step), bounds[:-1], bounds[1:], strict=False):
        n_rows = min(step, h - r0)
        diff = np.repeat(a[s0:s1], length[s0:s1])
        diff[start[s0:s1] - r0 * w] = jump[s0:s1]
        # Integral image = column sums of row prefix sums; consecutive rows differ by
        # exactly one row's prefix sum, i.e. one image row.
        acc = cv2.integral(diff.reshape(n_rows, w), sdepth=cv2.CV_64F)
        out[r0 : r0 + n_rows] = cv2.subtract(acc[1:, 1:], acc[:-1, 1:], dtype=cv2.CV_32F)
    return out


def fill_points(xy: np.ndarray, z: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The fill float32 (H, W) of (N >= 3, 2) non-colinear points ``xy`` with heights (N,).

    Fast path: the compiled triangulation and scanline pass (exact ties on integer
    coordinates broken by symbolic perturbation, see ``delaunay_jit``). The compiled
    triangulation declines uncertain inputs (near-cocircular neighbours with inexact
    coordinates, duplicates, points exactly on the hull while it grows): then qhull
    triangulates, as LinearNDInterpolator does, and the compiled pass still renders; where
    that declines too (degenerate triangles, an unclaimed pixel), the vectorized rasterizer
    below with its exact recomputation does.
    """
    found = triangulate(xy)
    if found is not None:
        out = fill_triangulation(xy, z, found[0], found[1], shape)
        if out is not None:
            return out
    tri = Delaunay(xy)  # raises QhullError for colinear input
    if tri.simplices.shape[0] == 0:
        raise ValueError("no triangles: the points are colinear")
    out = fill_triangulation(xy, z, tri.simplices, _hull_cycle(tri), shape)
    return out if out is not None else fill_planes(tri, z, shape)


def fill_planes(tri: Delaunay, z: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Rasterized piecewise-planar fill, float32 (H, W) (see the module docstring)."""
    h, w = shape
    xy = tri.points
    cycle = _hull_cycle(tri)
    reach = 1e3 * (h + w + float(np.ptp(xy, axis=0).max()))
    out_polys, out_planes = _outside_polygons(xy, z, cycle, reach)
    tri_planes = _triangle_planes(xy, z, tri.simplices)
    if not np.isnan(tri_planes).any():
        tris = np.concatenate([xy[tri.simplices], _as_triangles(out_polys)])
        planes = np.concatenate([tri_planes, out_planes, out_planes])
        fast = _render(tris, planes, shape)
        if fast is not None:
            return fast
    return _fill_robust(tri, z, shape, cycle, out_polys, out_planes, tri_planes)


def _fill_robust(
    tri: Delaunay,
    z: np.ndarray,
    shape: tuple[int, int],
    cycle: np.ndarray,
    out_polys: np.ndarray,
    out_planes: np.ndarray,
    tri_planes: np.ndarray,
) -> np.ndarray:
    """Label-map fill with an exact recomputation of unclaimed/ambiguous pixels."""
    h, w = shape
    xy = tri.points
    tri_polys = xy[tri.simplices]
    tri_polys = np.concatenate([tri_polys, tri_polys[:, 2:3]], axis=1)  # as quads
    polys = np.concatenate([tri_polys, out_polys])
    planes = np.concatenate([tri_planes, out_planes])
    lab = label_map(polys, shape)
    bad = lab < 0
    lab[bad] = 0
    bad |= np.isnan(planes[lab, 0])
    xs = np.arange(w, dtype=np.float64)
    ys = np.arange(h, dtype=np.float64)[:, None]
    fill = planes[lab, 0] * xs + planes[lab, 1] * ys + planes[lab, 2]
    if bad.any():
        rr, cc = np.nonzero(bad)
        query = np.stack([cc, rr], axis=1).astype(np.float64)
        fill[rr, cc] = exact_fill(tri, z, cycle, query)
    return fill.astype(np.float32)
