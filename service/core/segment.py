"""Classical cell segmentation of unstained bright-field / phase-contrast images (opencv + scipy).

Used by the ``ellipse`` baseline and the ``ellipse5`` / ``regions`` planners. It is a
texture detector, not a trained model: unstained cells are nearly transparent, but they
are *textured* (granules, nucleoli, edges, halos) while the dish substrate is flat.

Pipeline of :func:`segment_cells` on a grey image:

1. flatten illumination: subtract a wide Gaussian blur (σ = 25 µm) and divide by the
   robust (MAD) noise level, so vignetting, gradients and 8/16-bit scale do not matter;
2. texture = local standard deviation (σ = 1.5 µm window) plus Sobel gradient magnitude,
   of the lightly denoised image, smoothed (σ = 1.5 µm);
3. Otsu threshold on log-texture → foreground, rejected as a whole (no cells) when the
   median texture above the threshold is under ``MIN_TEXTURE_RATIO`` × the one below (pure
   noise gives ~1.25); morphological close (1 µm), hole filling, open (1 µm), erosion by
   1 µm (the texture window's widening), components under ``min_area_um2`` (150 µm²) dropped;
4. touching cells split from distance-transform seeds (maxima of the smoothed distance map
   at least 6 µm deep and 12 µm apart; one seed per component without one): each pixel joins
   the seed ``k`` of its component minimizing ``|p - c_k| - r_k`` (an additively weighted
   Voronoi partition; ``r_k`` = the seed's inscribed radius, so two touching discs are cut at
   their tangent point). A watershed proper was not used: scipy's ``watershed_ift`` does not
   flood a distance map correctly and opencv's floods colour differences.

Known weaknesses: a cell with very little texture (a flat, thin lamella) is partly
missed; debris larger than ``min_area_um2`` is taken as a cell; a confluent sheet with
faint borders is split by shape only, so boundaries follow the distance ridge, not the
true membrane.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage as ndi

__all__ = ["Ellipse", "cell_ellipses", "foreground_mask", "segment_cells", "to_gray"]

MIN_TEXTURE_RATIO = 1.6  # median texture, cells over substrate, below which "no cells"


def to_gray(image: np.ndarray) -> np.ndarray:
    """Any (H,W) or (H,W,3|4) uint8/uint16/float image → float32 (H,W), native scale."""
    img = np.asarray(image)
    if img.ndim == 3:
        img = img[..., :3].astype(np.float32).mean(axis=2) if img.shape[2] >= 3 else img[..., 0]
    return np.asarray(img, dtype=np.float32)


def flatten_illumination(gray: np.ndarray, px_um: float) -> np.ndarray:
    sigma = max(3.0, 25.0 / px_um)
    # Blur a downsampled copy: a σ≈85 px Gaussian at full size is slow and needlessly exact.
    small = cv2.resize(gray, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
    back = cv2.GaussianBlur(small, (0, 0), sigma / 4.0, borderType=cv2.BORDER_REFLECT)
    back = cv2.resize(back, (gray.shape[1], gray.shape[0]), interpolation=cv2.INTER_LINEAR)
    flat = gray - back
    mad = float(np.median(np.abs(flat - np.median(flat)))) * 1.4826
    return flat / max(mad, 1e-6)


def _texture(flat: np.ndarray, px_um: float) -> np.ndarray:
    s = max(1.0, 1.0 / px_um)
    den = cv2.GaussianBlur(flat, (0, 0), 1.0)
    mean = cv2.GaussianBlur(den, (0, 0), s)
    var = cv2.GaussianBlur(den * den, (0, 0), s) - mean * mean
    gx = cv2.Sobel(den, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(den, cv2.CV_32F, 0, 1, ksize=3)
    tex = np.sqrt(np.maximum(var, 0)) + 0.25 * cv2.magnitude(gx, gy)
    return cv2.GaussianBlur(tex, (0, 0), s / 2)


def _disk(radius_px: float) -> np.ndarray:
    r = max(1, round(radius_px))
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def foreground_mask(
    image: np.ndarray, pixel_size_um: float = 0.293, min_area_um2: float = 150.0
) -> np.ndarray:
    """Cell foreground of a grey or colour image: bool (H,W), True = cell, False = substrate."""
    gray = to_gray(image)
    tex = _texture(flatten_illumination(gray, pixel_size_um), pixel_size_um)
    logt = np.log1p(np.maximum(tex, 0))
    lo, hi = float(logt.min()), float(logt.max())
    if hi - lo < 1e-6:
        return np.zeros(gray.shape, bool)
    u8 = np.round((logt - lo) / (hi - lo) * 255).astype(np.uint8)
    thr, _ = cv2.threshold(u8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    mask = (u8 > thr).astype(np.uint8)
    if not 0 < mask.sum() < mask.size:
        return np.zeros(gray.shape, bool)
    # Otsu always splits; pure noise splits with a texture ratio of ~1.25, cells give > 2.
    ratio = float(np.median(tex[mask > 0])) / max(float(np.median(tex[mask == 0])), 1e-9)
    if ratio < MIN_TEXTURE_RATIO:
        return np.zeros(gray.shape, bool)
    k = _disk(1.0 / pixel_size_um)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k)
    mask = ndi.binary_fill_holes(mask).astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
    # The texture window widens every cell by about its radius: take it back.
    mask = cv2.erode(mask, _disk(1.0 / pixel_size_um))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    min_px = min_area_um2 / pixel_size_um**2
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_px
    return np.asarray(keep[lab])


def _markers(dist: np.ndarray, comp: np.ndarray, px_um: float) -> np.ndarray:
    """Seeds (K,4) float64 columns x, y, radius px, component id: maxima of the smoothed
    distance map at least 6 µm deep and 12 µm apart, plus one seed for every component
    without such a maximum (at its deepest pixel)."""
    smooth = cv2.GaussianBlur(dist, (0, 0), max(1.0, 2.0 / px_um))
    size = 2 * round(6.0 / px_um) + 1
    peaks = (smooth >= ndi.maximum_filter(smooth, size=size)) & (smooth >= 6.0 / px_um)
    n, lab = cv2.connectedComponents(peaks.astype(np.uint8), connectivity=8)
    seeds = []
    for k in range(1, n):
        ys, xs = np.nonzero(lab == k)
        seeds.append((xs.mean(), ys.mean(), float(dist[ys, xs].max()), comp[ys[0], xs[0]]))
    n_cc = int(comp.max())
    missing = set(range(1, n_cc + 1)) - {int(s[3]) for s in seeds}
    for c in sorted(missing):
        d = np.where(comp == c, dist, -1.0)
        y, x = np.unravel_index(int(np.argmax(d)), d.shape)
        seeds.append((float(x), float(y), float(dist[y, x]), c))
    return np.asarray(seeds, np.float64).reshape(-1, 4)


def _split(mask: np.ndarray, dist: np.ndarray, px_um: float) -> np.ndarray:
    """Split touching cells: each foreground pixel p goes to the seed k of its own component
    that minimizes |p - c_k| - r_k (additively weighted Voronoi: two touching discs are
    separated at their tangent point). int32 (H,W), 0 = substrate, 1..K = seeds."""
    _, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    seeds = _markers(dist, comp, px_um)
    ys, xs = np.nonzero(mask)
    pc = comp[ys, xs]
    best = np.full(xs.size, np.inf, np.float32)
    arg = np.zeros(xs.size, np.int32)
    for k, (sx, sy, r, c) in enumerate(seeds, start=1):
        d = np.hypot(xs - np.float32(sx), ys - np.float32(sy)) - np.float32(r)
        d = np.where(pc == int(c), d, np.inf).astype(np.float32)
        better = d < best
        best[better], arg[better] = d[better], k
    labels = np.zeros(mask.shape, np.int32)
    labels[ys, xs] = arg
    return labels


def segment_cells(
    image: np.ndarray, pixel_size_um: float = 0.293, min_area_um2: float = 150.0
) -> np.ndarray:
    """Label map of cells: int32 (H,W), 0 = substrate, 1..n = cells (largest first)."""
    mask = foreground_mask(image, pixel_size_um, min_area_um2)
    if not mask.any():
        return np.zeros(mask.shape, np.int32)
    dist = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    labels = _split(mask, dist, pixel_size_um)
    return _relabel_by_area(labels, min_area_um2 / pixel_size_um**2 / 4)


def _relabel_by_area(labels: np.ndarray, min_px: float) -> np.ndarray:
    areas = np.bincount(labels.ravel())
    areas[0] = 0
    order = [lab for lab in np.argsort(-areas, kind="stable") if areas[lab] >= max(min_px, 1)]
    lut = np.zeros(areas.size, np.int32)
    lut[np.asarray(order, np.int64)] = np.arange(1, len(order) + 1, dtype=np.int32)
    return lut[labels]


@dataclass(frozen=True)
class Ellipse:
    """An ellipse fitted to one cell, in pixels. ``angle`` (radians) is the direction of
    semi-axis ``a`` measured from +x towards +y; ``b`` lies along angle + 90°."""

    label: int
    cx: float
    cy: float
    a: float
    b: float
    angle: float
    area_px: int

    def five_points(self) -> np.ndarray:
        """Centre and the 4 semi-axis midpoints, float64 (5,2) columns x, y."""
        ux, uy = np.cos(self.angle), np.sin(self.angle)
        du = np.array([ux, uy]) * self.a / 2.0
        dv = np.array([-uy, ux]) * self.b / 2.0
        c = np.array([self.cx, self.cy])
        return np.stack([c, c + du, c - du, c + dv, c - dv])

    def radius(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Normalized elliptical radius (1 on the ellipse) at pixels ``x``, ``y``; float32."""
        dx, dy = np.asarray(x, np.float32) - self.cx, np.asarray(y, np.float32) - self.cy
        ux, uy = np.float32(np.cos(self.angle)), np.float32(np.sin(self.angle))
        p = (dx * ux + dy * uy) / np.float32(max(self.a, 1e-3))
        q = (-dx * uy + dy * ux) / np.float32(max(self.b, 1e-3))
        return np.asarray(np.sqrt(p * p + q * q), np.float32)


def cell_ellipses(labels: np.ndarray) -> list[Ellipse]:
    """One ellipse per labelled cell (``cv2.fitEllipse`` on its outer contour), in label order.

    Cells whose contour has fewer than 5 points get a circle of equal area.
    """
    out: list[Ellipse] = []
    objects = ndi.find_objects(labels)
    for lab, sl in enumerate(objects, start=1):
        if sl is None:
            continue
        crop = (labels[sl] == lab).astype(np.uint8)
        area = int(crop.sum())
        contours, _ = cv2.findContours(crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        contour = max(contours, key=len)
        oy, ox = sl[0].start, sl[1].start
        if len(contour) >= 5:
            (cx, cy), (w, h), ang = cv2.fitEllipse(contour)
            a, b, theta = w / 2.0, h / 2.0, np.deg2rad(ang)
        else:
            ys, xs = np.nonzero(crop)
            cx, cy, a, theta = xs.mean(), ys.mean(), np.sqrt(area / np.pi), 0.0
            b = a
        out.append(Ellipse(lab, float(cx + ox), float(cy + oy), float(a), float(b), theta, area))
    return out
