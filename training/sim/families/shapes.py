"""Drawing primitives for the families: curved centrelines, strips, tubes, layering.

Coordinates are canvas pixels (x = column, y = row) unless a name says µm.
"""

from __future__ import annotations

import cv2
import numpy as np

from celldepth.training.sim.families.base import window

SUBPIXEL_BITS = 4  # cv2 fixed-point drawing: 1/16 px


def centreline(
    start: tuple[float, float],
    angle: float,
    length_px: float,
    curvature_per_px: float,
    wiggle: float,
    rng: np.random.Generator,
    step_px: float = 2.0,
) -> np.ndarray:
    """A smooth curved path (N, 2) float64 x, y px from ``start`` along ``angle`` (rad).

    The heading turns by ``curvature_per_px`` per pixel plus a persistent random wiggle
    (``wiggle`` rad per √px, low-pass filtered), i.e. a worm-like chain.
    """
    n = max(2, int(np.ceil(length_px / step_px)) + 1)
    turn = rng.normal(0.0, wiggle * np.sqrt(step_px), n)
    turn = np.convolve(turn, np.ones(5) / 5.0, mode="same")
    heading = angle + curvature_per_px * step_px * np.arange(n) + np.cumsum(turn)
    steps = np.stack([np.cos(heading), np.sin(heading)], axis=1) * step_px
    steps[0] = 0.0
    return np.asarray(start, np.float64)[None, :] + np.cumsum(steps, axis=0)


def normals(line: np.ndarray) -> np.ndarray:
    """Unit left normals (N, 2) of a polyline (N, 2)."""
    tang = np.gradient(line, axis=0)
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-9)
    return np.stack([-tang[:, 1], tang[:, 0]], axis=1)


def strip_polygon(line: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Outline (2N, 2) px of a strip around ``line`` with half-widths ``left``/``right`` (px)."""
    nrm = normals(line)
    return np.concatenate([line + nrm * left[:, None], (line - nrm * right[:, None])[::-1]])


def bbox_window(
    shape: tuple[int, int], points: np.ndarray, pad: float
) -> tuple[slice, slice] | None:
    """Canvas window covering ``points`` (K, 2) px plus ``pad`` px, None if off canvas."""
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    return window(shape, (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, float(max(hi - lo)) / 2)


def fill_polygon(
    shape: tuple[int, int], poly: np.ndarray, win: tuple[slice, slice] | None = None
) -> tuple[np.ndarray, tuple[slice, slice]] | None:
    """Rasterize a polygon (K, 2) px: (bool mask over the window, the canvas window).

    ``win`` None: the polygon's own bounding window."""
    win = win or bbox_window(shape, poly, 2.0)
    if win is None:
        return None
    ys, xs = win
    mask = np.zeros((ys.stop - ys.start, xs.stop - xs.start), np.uint8)
    pts = np.round((poly - [xs.start, ys.start]) * (1 << SUBPIXEL_BITS)).astype(np.int32)
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    return mask.astype(bool), win


def _tube_piece(
    line: np.ndarray, radius_px: np.ndarray, value: np.ndarray, win: tuple[slice, slice]
) -> np.ndarray | None:
    """:func:`tube_profile` of one piece of centreline over ``win`` (float32), None if empty."""
    ys, xs = win
    hh, ww = ys.stop - ys.start, xs.stop - xs.start
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    t = np.concatenate([[0.0], np.cumsum(seg)])
    ts = np.linspace(0.0, t[-1], max(2, int(t[-1] / 0.5) + 2))  # samples ≤ 0.5 px apart
    ix = np.round(np.interp(ts, t, line[:, 0]) - xs.start).astype(int)
    iy = np.round(np.interp(ts, t, line[:, 1]) - ys.start).astype(int)
    ok = (ix >= 0) & (ix < ww) & (iy >= 0) & (iy < hh)
    if not ok.any():
        return None
    rmap = np.zeros((hh, ww), np.float32)
    vmap = np.zeros((hh, ww), np.float32)
    np.maximum.at(rmap, (iy[ok], ix[ok]), np.interp(ts, t, radius_px)[ok].astype(np.float32))
    np.maximum.at(vmap, (iy[ok], ix[ok]), np.interp(ts, t, value)[ok].astype(np.float32))
    zero = rmap > 0
    d_raw, lab_raw = cv2.distanceTransformWithLabels(
        (~zero).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    d, lab = np.asarray(d_raw, np.float32), np.asarray(lab_raw, np.intp)
    r = rmap[zero][lab - 1]  # labels number the zero pixels in row-major order
    prof = np.sqrt(np.clip(1.0 - (d / np.maximum(r, 0.5)) ** 2, 0.0, 1.0))
    return (prof * vmap[zero][lab - 1]).astype(np.float32)


def tube_profile(
    shape: tuple[int, int],
    line: np.ndarray,
    radius_px: np.ndarray,
    win: tuple[slice, slice] | None = None,
    value: np.ndarray | None = None,
    piece: int = 48,
) -> tuple[np.ndarray, tuple[slice, slice]] | None:
    """Height (float32 over a window) of a tube along ``line`` (N, 2) px whose radius (N,) px
    and peak ``value`` (N,) (default 1) vary along it: v·√(1 − (d/r)²), d the distance to the
    nearest centreline pixel, r and v there. Returns (height, canvas window) or None off
    canvas; ``win`` None: the tube's own bounding window. Long lines are done in pieces of
    ``piece`` points (the upper envelope of the pieces), so the work grows with the length.
    """
    pad = float(radius_px.max()) + 2.0
    win = win or bbox_window(shape, line, pad)
    if win is None:
        return None
    value = np.ones(len(line)) if value is None else value
    out = np.zeros((win[0].stop - win[0].start, win[1].stop - win[1].start), np.float32)
    found = False
    for i in range(0, max(len(line) - 1, 1), piece):
        sl = slice(i, min(i + piece + 1, len(line)))
        sub = bbox_window(shape, line[sl], pad)
        if sub is None:
            continue
        y0, y1 = max(sub[0].start, win[0].start), min(sub[0].stop, win[0].stop)
        x0, x1 = max(sub[1].start, win[1].start), min(sub[1].stop, win[1].stop)
        if y0 >= y1 or x0 >= x1:
            continue
        prof = _tube_piece(line[sl], radius_px[sl], value[sl], (slice(y0, y1), slice(x0, x1)))
        if prof is None:
            continue
        dst = out[y0 - win[0].start : y1 - win[0].start, x0 - win[1].start : x1 - win[1].start]
        np.maximum(dst, prof, out=dst)
        found = True
    return (out, win) if found else None
