"""Compiled scanline fill of a triangulation and its outside strips (the fast global fill).

The same partition and half-open rule as :mod:`celldepth.core.raster` (triangles, one outward
strip per hull edge, one wedge per hull vertex, each planar in height; rows
``ceil(y_min) <= r < ceil(y_max)``, columns ``ceil(x_left) <= c < ceil(x_right)``, every
edge evaluated from its canonical lower endpoint so that two polygons sharing it see
bit-identical crossings), written as one compiled pass that stores each pixel's plane
value directly: no span lists, sorting or prefix sums. If a triangle is degenerate or a
pixel is left unclaimed (a floating-point corner case), :func:`fill_triangulation` says so
and the caller takes the exact vectorized path instead.
"""

from __future__ import annotations

import math

import numpy as np

from celldepth.core.jit import njit

DEGENERATE_AREA = 1e-9  # px²: triangles thinner than this get no pixels (exact fallback)


@njit
def _scan(
    out: np.ndarray,
    h: int,
    w: int,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    x2: float,
    y2: float,
    a: float,
    b: float,
    c: float,
) -> None:
    """Write z = a·x + b·y + c into the pixel centres of triangle (x0, y0, …, y2) of the
    flat (h·w,) float32 image ``out``."""
    if y1 < y0 or (y1 == y0 and x1 < x0):  # sort by (y, x): top, middle, bottom
        x0, y0, x1, y1 = x1, y1, x0, y0
    if y2 < y1 or (y2 == y1 and x2 < x1):
        x1, y1, x2, y2 = x2, y2, x1, y1
    if y1 < y0 or (y1 == y0 and x1 < x0):
        x0, y0, x1, y1 = x1, y1, x0, y0
    s02 = (x2 - x0) / (y2 - y0)
    s01 = (x1 - x0) / (y1 - y0)
    s12 = (x2 - x1) / (y2 - y1)
    mid_left = x1 < x0 + (y1 - y0) * s02
    r0 = min(max(math.ceil(y0), 0), h)
    r1 = min(max(math.ceil(y1), 0), h)
    r2 = min(max(math.ceil(y2), 0), h)
    for r in range(r0, r2):
        long_x = x0 + (r - y0) * s02
        short_x = x0 + (r - y0) * s01 if r < r1 else x1 + (r - y1) * s12
        left, right = (short_x, long_x) if mid_left else (long_x, short_x)
        c0 = min(max(math.ceil(left), 0), w)
        c1 = min(max(math.ceil(right), 0), w)
        base = b * r + c
        # unsigned offsets into the flat buffer: no negative-index wraparound, so the loop
        # vectorizes (row views would cost a reference count per span)
        off = np.uint64(r * w)
        for col in range(np.uint64(c0), np.uint64(c1)):
            out[off + col] = np.float32(a * np.float64(col) + base)


@njit
def _fill(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    simplices: np.ndarray,
    hull: np.ndarray,
    out: np.ndarray,
    reach: float,
) -> bool:
    h, w = out.shape
    flat = out.reshape(-1)
    for t in range(simplices.shape[0]):
        i, j, k = simplices[t, 0], simplices[t, 1], simplices[t, 2]
        ux, uy = x[j] - x[i], y[j] - y[i]
        vx, vy = x[k] - x[i], y[k] - y[i]
        det = ux * vy - vx * uy
        if not abs(det) > 2 * DEGENERATE_AREA:
            return False
        dz1, dz2 = z[j] - z[i], z[k] - z[i]
        a = (dz1 * vy - dz2 * uy) / det
        b = (ux * dz2 - vx * dz1) / det
        _scan(flat, h, w, x[i], y[i], x[j], y[j], x[k], y[k], a, b, z[i] - a * x[i] - b * y[i])
    m = hull.size
    nx, ny = np.empty(m), np.empty(m)
    for e in range(m):  # outward unit normal of hull edge e (hull counter-clockwise)
        p, q = hull[e], hull[(e + 1) % m]
        dx, dy = x[q] - x[p], y[q] - y[p]
        length = math.sqrt(dx * dx + dy * dy)
        nx[e], ny[e] = dy / length, -dx / length
    for e in range(m):
        p, q = hull[e], hull[(e + 1) % m]
        dx, dy = x[q] - x[p], y[q] - y[p]
        fpx, fpy = x[p] + reach * nx[e], y[p] + reach * ny[e]
        fqx, fqy = x[q] + reach * nx[e], y[q] + reach * ny[e]
        s = (z[q] - z[p]) / (dx * dx + dy * dy)  # strip: linear along the edge
        a, b = s * dx, s * dy
        c = z[p] - s * (dx * x[p] + dy * y[p])
        _scan(flat, h, w, x[p], y[p], x[q], y[q], fqx, fqy, a, b, c)
        _scan(flat, h, w, x[p], y[p], fqx, fqy, fpx, fpy, a, b, c)
        f = (e + 1) % m  # wedge at q between this edge's normal and the next one's
        fnx, fny = x[q] + reach * nx[f], y[q] + reach * ny[f]
        cx, cy = x[q] + reach * (nx[e] + nx[f]), y[q] + reach * (ny[e] + ny[f])
        _scan(flat, h, w, x[q], y[q], fqx, fqy, cx, cy, 0.0, 0.0, z[q])
        _scan(flat, h, w, x[q], y[q], cx, cy, fnx, fny, 0.0, 0.0, z[q])
    return True


def fill_triangulation(
    xy: np.ndarray, z: np.ndarray, simplices: np.ndarray, hull: np.ndarray, shape: tuple[int, int]
) -> np.ndarray | None:
    """Piecewise-planar fill float32 (H, W) of a triangulation of (N, 2) points ``xy`` with
    heights ``z`` (N,) µm: simplices (T, 3) and hull (M,) vertex ids counter-clockwise (x
    right, y up; as ``celldepth.core.raster._hull_cycle``). None when a triangle is degenerate
    or a pixel was left unclaimed (NaN)."""
    h, w = shape
    x = np.ascontiguousarray(xy[:, 0], dtype=np.float64)
    y = np.ascontiguousarray(xy[:, 1], dtype=np.float64)
    # strips and wedges reach this far out; a wedge at a hull corner turning by more than
    # ~150 degrees may not cover the whole frame, which the NaN check then catches
    reach = 4.0 * (h + w + float(max(np.ptp(x), np.ptp(y))))
    out = np.full((h, w), np.nan, np.float32)
    ok = _fill(
        x,
        y,
        np.ascontiguousarray(z, dtype=np.float64),
        np.ascontiguousarray(simplices, dtype=np.int64),
        np.ascontiguousarray(hull, dtype=np.int64),
        out,
        reach,
    )
    return out if ok and not np.isnan(out).any() else None
