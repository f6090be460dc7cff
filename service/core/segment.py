"""Classical cell segmentation of unstained bright-field / phase-contrast images (opencv + scipy).

Used by the ``ellipse`` baseline and the ``ellipse5`` / ``regions`` planners (ellipse fitting
per cell: :mod:`celldepth.core.ellipses`). It is a
texture detector, not a trained model: unstained cells are nearly transparent, but they
are *textured* (granules, nucleoli, edges, halos) while the dish substrate is flat.

Pipeline of :func:`segment_cells` on a grey image (lengths scale with ``pixel_size_um``):

1. flatten illumination: subtract a wide Gaussian background (σ = 25 µm) and divide by the
   pixel-noise σ (Immerkær's estimator), so vignetting, gradients, gain and 8/16-bit scale
   do not matter;
2. texture ratio = local RMS (Gaussian window σ = 2 µm, and a fine one of 0.75 µm) of a
   difference-of-Gaussians band (σ 1 px − σ 3 px, which cancels any smooth illumination
   gradient exactly) of the flattened image, divided by the same statistic of pure unit
   white noise: ≈ 1 on bare substrate whatever the camera;
3. foreground = coarse ratio > ``TEXTURE_THRESHOLD`` (1.4) AND fine ratio > 1.4 (closed by
   2 µm; it trims the coarse window's bleed past high-contrast cell edges); close (1 µm),
   fill holes, open (1 µm), erode by ``ERODE_UM`` (1.5 µm: the fine window still bleeds ~2σ),
   drop components under ``min_area_um2`` (150 µm²). An image of
   bare substrate or pure noise gives no foreground (no Otsu: it always splits);
4. touching cells are split from seeds, per connected component: prominent texture maxima
   (smoothed over 3 µm, 12 µm apart, above 2 × the component's median: nuclei with their
   nucleoli) when the component has at least two, else maxima of the smoothed distance
   transform (≥ 6 µm deep, 12 µm apart; a chain of separable blobs). Each pixel joins the
   seed ``k`` of its component minimizing ``|p − c_k| − r_k`` (additively weighted Voronoi;
   ``r_k`` = a distance seed's inscribed radius, 0 for texture seeds). A watershed proper was
   not used: scipy's ``watershed_ift`` does not flood a distance map correctly and opencv's
   floods colour differences.

Measured (see the VISION report): foreground IoU 0.87–0.99 on the project's simulated
bright-field/phase scenes, but only ~30–60 % of their cells recovered individually
(IoU > 0.5): in a confluent sheet borders are faint and the split follows seeds, not
membranes. Debris larger than ``min_area_um2`` is taken as a cell; a very flat, untextured
lamella is partly missed.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
from scipy import ndimage as ndi

__all__ = ["foreground_mask", "noise_sigma", "segment_cells", "texture_ratio", "to_gray"]

TEXTURE_WINDOW_UM = 2.0  # σ of the local-variance window
TEXTURE_THRESHOLD = 1.4  # cell = texture above 1.4 × that of pure camera noise
FINE_WINDOW_UM = 0.75  # σ of the boundary-trimming window
ERODE_UM = 1.5
WORK_PIXELS = 2_000_000  # larger frames are segmented downscaled
BAND_PX = 3.0  # outer σ of the difference-of-Gaussians texture band


def to_gray(image: np.ndarray) -> np.ndarray:
    """Any (H,W) or (H,W,3|4) uint8/uint16/float image → float32 (H,W), native scale."""
    img = np.asarray(image)
    if img.ndim == 3:
        img = img[..., :3].astype(np.float32).mean(axis=2) if img.shape[2] >= 3 else img[..., 0]
    return np.asarray(img, dtype=np.float32)


def noise_sigma(gray: np.ndarray) -> float:
    """Pixel noise σ of a grey image (Immerkær 1996: mean |Laplacian-difference| response),
    in the image's units; insensitive to smooth structure. At least 0.3 (8-bit quantization)."""
    g = np.asarray(gray, np.float32)
    lap = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    resp = cv2.filter2D(g, -1, lap, borderType=cv2.BORDER_REFLECT)[1:-1, 1:-1]
    sigma = float(np.sqrt(np.pi / 2) * np.abs(resp).mean() / 6) if resp.size else 0.0
    return max(sigma, 0.3)


def flatten_illumination(gray: np.ndarray, px_um: float) -> np.ndarray:
    """Grey (H,W) minus a wide Gaussian background (σ = 25 µm), in units of pixel noise σ."""
    sigma = max(3.0, 25.0 / px_um)
    # Blur a downsampled copy: a σ≈85 px Gaussian at full size is slow and needlessly exact.
    small = cv2.resize(gray, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
    back = cv2.GaussianBlur(small, (0, 0), sigma / 4.0, borderType=cv2.BORDER_REFLECT)
    back = cv2.resize(back, (gray.shape[1], gray.shape[0]), interpolation=cv2.INTER_LINEAR)
    return np.asarray((gray - back) / noise_sigma(gray), np.float32)


def _local_std(flat: np.ndarray, window_px: float) -> np.ndarray:
    """Local RMS (Gaussian window) of a difference-of-Gaussians band (σ 1 px − σ BAND px):
    the band removes any smooth gradient exactly, so only fine texture counts."""
    band = cv2.GaussianBlur(flat, (0, 0), 1.0) - cv2.GaussianBlur(flat, (0, 0), BAND_PX)
    return np.sqrt(cv2.GaussianBlur(band * band, (0, 0), window_px))


@lru_cache(maxsize=16)
def _noise_texture(window_px: float) -> float:
    """Median texture of unit-σ white noise for this window (seeded, so a constant)."""
    noise = np.random.default_rng(12345).normal(0, 1, (256, 256)).astype(np.float32)
    return float(np.median(_local_std(noise, window_px)))


def texture_ratio(
    image: np.ndarray, *, pixel_size_um: float, windows_um: tuple[float, ...] = (2.0,)
) -> list[np.ndarray]:
    """Local texture / that of pure camera noise, one float32 (H,W) map per window;
    ≈1 on bare substrate. ``pixel_size_um``: the image's pixel size (µm/px).

    Texture = local standard deviation (Gaussian window σ = each of ``windows_um``) of the
    illumination-flattened, noise-normalized, lightly blurred (σ = 1 px) image.
    """
    flat = flatten_illumination(to_gray(image), pixel_size_um)
    out = []
    for w_um in windows_um:
        window = round(max(1.0, w_um / pixel_size_um), 2)
        out.append(np.asarray(_local_std(flat, window) / _noise_texture(window), np.float32))
    return out


def _disk(radius_px: float) -> np.ndarray:
    r = max(1, round(radius_px))
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def foreground_mask(
    image: np.ndarray, *, pixel_size_um: float, min_area_um2: float = 150.0
) -> np.ndarray:
    """Cell foreground of a grey or colour image: bool (H,W), True = cell, False = substrate.
    ``pixel_size_um``: the image's pixel size (µm/px); smaller blobs than ``min_area_um2``
    (µm²) are dropped."""
    gray, px, shape = _working_copy(image, pixel_size_um)
    ratios = texture_ratio(gray, pixel_size_um=px, windows_um=(TEXTURE_WINDOW_UM, FINE_WINDOW_UM))
    mask = _mask_from_ratio(ratios, px, min_area_um2)
    return _full_size(mask.astype(np.uint8), shape).astype(bool)


def _working_copy(image: np.ndarray, px_um: float) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Grey image, its pixel size and the original shape; frames over ``WORK_PIXELS`` are
    segmented at a reduced scale (area-averaged), which keeps time and memory bounded."""
    gray = to_gray(image)
    shape = (int(gray.shape[0]), int(gray.shape[1]))
    scale = min(1.0, float(np.sqrt(WORK_PIXELS / max(shape[0] * shape[1], 1))))
    if scale >= 1.0:
        return gray, px_um, shape
    small = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return small, px_um * shape[1] / small.shape[1], shape


def _full_size(arr: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    if arr.shape[:2] == shape:
        return arr
    return cv2.resize(arr, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)


def _mask_from_ratio(
    ratios: list[np.ndarray], pixel_size_um: float, min_area_um2: float
) -> np.ndarray:
    """Coarse-window texture finds cells; the fine window trims the coarse window's bleed
    past high-contrast cell edges (closed by 2 µm so thin lamellae stay whole)."""
    coarse = (ratios[0] > TEXTURE_THRESHOLD).astype(np.uint8)
    fine_raw = (ratios[1] > TEXTURE_THRESHOLD).astype(np.uint8)
    fine = np.asarray(cv2.morphologyEx(fine_raw, cv2.MORPH_CLOSE, _disk(2.0 / pixel_size_um)))
    k = _disk(1.0 / pixel_size_um)
    closed = cv2.morphologyEx(np.minimum(coarse, fine), cv2.MORPH_CLOSE, k)
    filled = np.asarray(ndi.binary_fill_holes(closed), np.uint8)
    opened = cv2.morphologyEx(filled, cv2.MORPH_OPEN, k)
    # Even the fine window bleeds ~2σ past a strong edge: take part of it back.
    mask = np.asarray(cv2.erode(opened, _disk(ERODE_UM / pixel_size_um)), np.uint8)
    n, lab_raw, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    lab = np.asarray(lab_raw, np.intp)
    min_px = min_area_um2 / pixel_size_um**2
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_px
    return np.asarray(keep[lab])


def _distance_seeds(dist: np.ndarray, comp: np.ndarray, px_um: float) -> np.ndarray:
    """Seeds (K,4) float64 columns x, y, radius px, component id: maxima of the smoothed
    distance map at least 6 µm deep and 12 µm apart, plus one seed for every component
    without such a maximum (at its deepest pixel)."""
    smooth = cv2.GaussianBlur(dist, (0, 0), max(1.0, 2.0 / px_um))
    size = 2 * round(6.0 / px_um) + 1
    peaks = (smooth >= ndi.maximum_filter(smooth, size=size)) & (smooth >= 6.0 / px_um)
    seeds = [(x, y, float(dist[round(y), round(x)]), c) for x, y, c in _peak_centres(peaks, comp)]
    missing = set(range(1, int(comp.max()) + 1)) - {int(s[3]) for s in seeds}
    for c in sorted(missing):
        d = np.where(comp == c, dist, -1.0)
        y, x = np.unravel_index(int(np.argmax(d)), d.shape)
        seeds.append((float(x), float(y), float(dist[y, x]), c))
    return np.asarray(seeds, np.float64).reshape(-1, 4)


def _peak_centres(peaks: np.ndarray, comp: np.ndarray) -> list[tuple[float, float, int]]:
    n, lab = cv2.connectedComponents(peaks.astype(np.uint8), connectivity=8)
    out = []
    for k in range(1, n):
        ys, xs = np.nonzero(lab == k)
        out.append((float(xs.mean()), float(ys.mean()), int(comp[ys[0], xs[0]])))
    return out


def _texture_seeds(ratio: np.ndarray, comp: np.ndarray, px_um: float) -> np.ndarray:
    """Seeds (K,4) (radius 0) at prominent texture maxima: nuclei with their nucleoli are the
    most textured part of a cell. Maxima of the texture ratio smoothed over 3 µm, 12 µm apart,
    above 2 × the median of their component."""
    smooth = cv2.GaussianBlur(ratio, (0, 0), 3.0 / px_um)
    size = 2 * round(12.0 / px_um) + 1
    medians = np.zeros(int(comp.max()) + 1, np.float32)
    medians[1:] = ndi.median(smooth, comp, index=np.arange(1, comp.max() + 1))
    peaks = (smooth >= ndi.maximum_filter(smooth, size=size)) & (comp > 0)
    peaks &= smooth > 2.0 * medians[comp]
    seeds = [(x, y, 0.0, c) for x, y, c in _peak_centres(peaks, comp)]
    return np.asarray(seeds, np.float64).reshape(-1, 4)


def _seeds(mask: np.ndarray, comp: np.ndarray, ratio: np.ndarray, px_um: float) -> np.ndarray:
    """Per component: texture seeds when it has at least two (a sheet of nucleated cells),
    else distance-transform seeds (a chain of separable blobs)."""
    dist = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    by_distance = _distance_seeds(dist, comp, px_um)
    by_texture = _texture_seeds(ratio, comp, px_um)
    chosen = []
    for c in range(1, int(comp.max()) + 1):
        tex = by_texture[by_texture[:, 3] == c]
        chosen.append(tex if len(tex) >= 2 else by_distance[by_distance[:, 3] == c])
    return np.concatenate(chosen) if chosen else np.zeros((0, 4))


def _split(mask: np.ndarray, ratio: np.ndarray, px_um: float) -> np.ndarray:
    """Split touching cells: each foreground pixel p goes to the seed k of its own component
    that minimizes |p - c_k| - r_k (additively weighted Voronoi: two touching discs are
    separated at their tangent point). int32 (H,W), 0 = substrate, 1..K = seeds."""
    _, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    seeds = _seeds(mask, comp, ratio, px_um)
    labels = np.zeros(mask.shape, np.int32)
    ids = np.arange(1, len(seeds) + 1, dtype=np.int32)
    for c, box in enumerate(ndi.find_objects(comp), start=1):
        if box is None:
            continue
        mine = seeds[:, 3] == c
        ys, xs = np.nonzero(comp[box] == c)
        ys, xs = (ys + box[0].start).astype(np.float32), (xs + box[1].start).astype(np.float32)
        best = np.full(xs.size, np.inf, np.float32)
        arg = np.zeros(xs.size, np.int32)
        for k, (sx, sy, r, _) in zip(ids[mine], seeds[mine], strict=True):
            d = np.hypot(xs - np.float32(sx), ys - np.float32(sy)) - np.float32(r)
            better = d < best
            best[better], arg[better] = d[better], k
        labels[ys.astype(np.int64), xs.astype(np.int64)] = arg
    return labels


def segment_cells(
    image: np.ndarray, *, pixel_size_um: float, min_area_um2: float = 150.0
) -> np.ndarray:
    """Label map of cells: int32 (H,W), 0 = substrate, 1..n = cells (largest first).
    ``pixel_size_um``: the image's pixel size (µm/px), which sets every length of the
    pipeline; cells smaller than ``min_area_um2`` (µm²) are dropped."""
    gray, px, shape = _working_copy(image, pixel_size_um)
    ratios = texture_ratio(gray, pixel_size_um=px, windows_um=(TEXTURE_WINDOW_UM, FINE_WINDOW_UM))
    mask = _mask_from_ratio(ratios, px, min_area_um2)
    if not mask.any():
        return np.zeros(shape, np.int32)
    labels = _relabel_by_area(_split(mask, ratios[0], px), min_area_um2 / px**2 / 4)
    return np.asarray(_full_size(labels, shape), np.int32)


def _relabel_by_area(labels: np.ndarray, min_px: float) -> np.ndarray:
    areas = np.bincount(labels.ravel())
    areas[0] = 0
    order = [lab for lab in np.argsort(-areas, kind="stable") if areas[lab] >= max(min_px, 1)]
    lut = np.zeros(areas.size, np.int32)
    lut[np.asarray(order, np.int64)] = np.arange(1, len(order) + 1, dtype=np.int32)
    return lut[labels]
