"""The paper's ``regions`` planner: ORB similarity groups of 4×4 sub-regions share a budget.

1. Image → 8-bit ORB input: illumination flattened and divided by the pixel-noise σ
   (:func:`celldepth.core.segment.flatten_illumination`), blurred (σ = 1 px), scaled to 4 grey
   levels per σ around 128, so FAST's threshold (20 grey levels) means "5 noise σ" on every
   camera and bare substrate yields almost no keypoints.
2. The image is cut into 16 equal sub-regions (4×4). ``cv2.ORB`` (≤ 150 keypoints,
   patch 15 px) detects and describes keypoints in each (mask per region).
3. Dissimilarity of regions i, j: brute-force Hamming matching with cross-check
   (``cv2.BFMatcher(NORM_HAMMING, crossCheck=True)``); ``D = mean of the 10 smallest match
   distances / 256`` (0 = identical descriptors, 1 = all 256 bits differ). Two regions with
   fewer than ``MIN_KEYPOINTS`` keypoints each are both "bare" and alike (D = 0); a bare
   and a textured region, or fewer than 5 matches, give D = 1.
4. Groups: average-linkage agglomerative clustering of D cut at ``GROUP_THRESHOLD`` = 0.18
   (≈ 46 differing bits; textured-cell regions of one scene match at 0.14–0.20, different
   textures above 0.2 on our synthetic scenes).
5. Budget: ``SUBSTRATE_FRACTION`` (20 %) of the count goes to substrate anchors (bare dish
   per :func:`celldepth.core.segment.foreground_mask`; all of it when < 2 % of the image is
   cells, none when > 98 % is), spread over the whole image. The rest (the cell budget) is
   split: every region with cell pixels keeps a floor of ``FLOOR_SHARE`` (25 %) of the cell
   budget / 16; the remainder goes to groups in proportion to
   ``A / sqrt(m) × (0.5 + 0.5 × mean keypoints of its regions / mean over all regions with
   cells)`` (A = the group's cell area, m = its regions with cells): m look-alike regions
   share one budget that grows like √m instead of m, and richer texture gets more. A group's
   share is placed once over the union of its regions' cells, so look-alike regions are not
   each sampled in full.
6. Placement: farthest-point sampling (:mod:`celldepth.core.sampling`) with the planner's
   minimum spacing, stage after stage (anchors, floors, group shares), each stage repelled by
   all earlier targets; any shortfall (a pool too small) is placed anywhere in the image.
   Farthest-point sampling favours the rims of its pools, i.e. cell edges, which pins the
   height step for any interpolating fill. Weighting candidates by image structure, keeping
   them off cell rims, or letting pool edges repel were all tried and made the Delaunay fill
   worse on simulated scenes (VISION report, 2026-12-13), so candidates are unweighted.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import squareform

from celldepth.core import sampling
from celldepth.core.segment import flatten_illumination, foreground_mask, to_gray

GRID = 4
MIN_KEYPOINTS = 10
K_BEST = 10
GROUP_THRESHOLD = 0.18
SUBSTRATE_FRACTION = 0.2
FLOOR_SHARE = 0.25
ORB_MARGIN = 56


def orb_input(gray: np.ndarray, pixel_size_um: float) -> np.ndarray:
    """Grey float (H,W) → uint8 (H,W) at 4 grey levels per pixel-noise σ around 128."""
    flat = cv2.GaussianBlur(flatten_illumination(gray, pixel_size_um), (0, 0), 1.0)
    return np.clip(np.round(128 + 4 * flat), 0, 255).astype(np.uint8)


def region_bounds(shape: tuple[int, int]) -> list[tuple[int, int, int, int]]:
    """(y0, y1, x0, x1) of the 16 sub-regions, row-major; they tile the image exactly."""
    h, w = shape
    ys = [h * i // GRID for i in range(GRID + 1)]
    xs = [w * i // GRID for i in range(GRID + 1)]
    return [(ys[r], ys[r + 1], xs[c], xs[c + 1]) for r in range(GRID) for c in range(GRID)]


def region_features(u8: np.ndarray) -> tuple[list[np.ndarray | None], np.ndarray]:
    """ORB descriptors (n_r,32) uint8 per region (None if none) and keypoint counts (16,)."""
    orb = cv2.ORB.create(nfeatures=150, edgeThreshold=15, patchSize=15, fastThreshold=20)
    descs: list[np.ndarray | None] = []
    counts = np.zeros(GRID * GRID, np.int64)
    h, w = u8.shape
    for r, (y0, y1, x0, x1) in enumerate(region_bounds((h, w))):
        # Crop with a margin (ORB's border at all 8 pyramid levels is ≤ 15·1.2⁷ ≈ 54 px)
        # so each call works on one region's neighbourhood, not the whole frame.
        cy0, cy1 = max(0, y0 - ORB_MARGIN), min(h, y1 + ORB_MARGIN)
        cx0, cx1 = max(0, x0 - ORB_MARGIN), min(w, x1 + ORB_MARGIN)
        mask = np.zeros((cy1 - cy0, cx1 - cx0), np.uint8)
        mask[y0 - cy0 : y1 - cy0, x0 - cx0 : x1 - cx0] = 255
        kps, des = orb.detectAndCompute(np.ascontiguousarray(u8[cy0:cy1, cx0:cx1]), mask)
        descs.append(des)
        counts[r] = len(kps) if des is not None else 0
    return descs, counts


def dissimilarity(descs: list[np.ndarray | None], counts: np.ndarray) -> np.ndarray:
    """Symmetric (16,16) float64 dissimilarity in [0,1] (see module doc, step 3)."""
    n = len(descs)
    bare = counts < MIN_KEYPOINTS
    dis = np.zeros((n, n))
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    for i in range(n):
        for j in range(i + 1, n):
            if bare[i] and bare[j]:
                d = 0.0
            elif bare[i] or bare[j]:
                d = 1.0
            else:
                di, dj = descs[i], descs[j]
                assert di is not None and dj is not None  # not bare
                dist = sorted(m.distance for m in bf.match(di, dj))
                d = float(np.mean(dist[:K_BEST])) / 256.0 if len(dist) >= 5 else 1.0
            dis[i, j] = dis[j, i] = d
    return dis


def group_regions(dis: np.ndarray, threshold: float = GROUP_THRESHOLD) -> np.ndarray:
    """Average-linkage groups of a (16,16) dissimilarity cut at ``threshold``: int64 (16,) ids."""
    tree = linkage(squareform(dis, checks=False), method="average")
    ids = fcluster(tree, t=threshold, criterion="distance")
    _, dense = np.unique(ids, return_inverse=True)
    return dense.astype(np.int64)


def largest_remainder(total: int, weights: np.ndarray) -> np.ndarray:
    """Integers ≥ 0 proportional to ``weights`` summing to ``total`` (0 where weight is 0)."""
    w = np.clip(np.asarray(weights, np.float64), 0, None)
    if total <= 0 or w.sum() <= 0:
        return np.zeros(w.size, np.int64)
    raw = w / w.sum() * total
    out = np.floor(raw).astype(np.int64)
    order = np.argsort(-(raw - out), kind="stable")
    out[order[: total - int(out.sum())]] += 1
    return out


def allocate(
    cell_budget: int, groups: np.ndarray, counts: np.ndarray, cell_area: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-region floors (16,) and per-group shares (G,) of the cell budget (step 5).

    ``cell_area``: (16,) foreground pixels per region. Group weight =
    ``A / sqrt(m) × (0.5 + 0.5 × mean keypoints of members / mean keypoints of all regions
    with cells)``, A = the group's cell area, m = its member regions with cells.
    """
    has_cells = cell_area > 0
    floors = np.where(has_cells, int(FLOOR_SHARE * cell_budget / (GRID * GRID)), 0)
    mean_kp = max(float(counts[has_cells].mean()) if has_cells.any() else 0.0, 1.0)
    weight = np.zeros(int(groups.max()) + 1)
    for g in range(weight.size):
        member = (groups == g) & has_cells
        if member.any():
            texture = 0.5 + 0.5 * float(counts[member].mean()) / mean_kp
            weight[g] = float(cell_area[member].sum()) / np.sqrt(member.sum()) * texture
    return floors.astype(np.int64), largest_remainder(cell_budget - int(floors.sum()), weight)


class _Placer:
    """Accumulates targets across stages so every stage keeps the spacing to all others."""

    def __init__(self, shape: tuple[int, int], spacing: int, rng: np.random.Generator) -> None:
        self.shape, self.spacing, self.rng = shape, spacing, rng
        self.points = np.zeros((0, 2), np.int64)

    def add(
        self, pool: np.ndarray, k: int, window: tuple[int, int, int, int] | None = None
    ) -> None:
        """Spread ``k`` more targets over the bool (H,W) ``pool`` (fewer if it is full),
        only within ``window`` = (y0, y1, x0, x1) if given."""
        y0, y1, x0, x1 = window or (0, self.shape[0], 0, self.shape[1])
        sub = pool[y0:y1, x0:x1]
        area = int(np.count_nonzero(sub))
        if k <= 0 or area == 0:
            return
        limit = min(sampling.MAX_CANDIDATES, max(1500, 30 * k))
        cands = sampling.candidates(sub, limit, self.rng) + np.array([x0, y0])
        w = np.ones(len(cands))
        cap = 1.5 * float(np.sqrt(area / k))
        new = sampling.spread(cands, w, k, self.spacing, self.points, max(cap, self.spacing))
        self.points = np.concatenate([self.points, new])


def _union(shape: tuple[int, int], bounds: list[tuple[int, int, int, int]]) -> np.ndarray:
    mask = np.zeros(shape, bool)
    for y0, y1, x0, x1 in bounds:
        mask[y0:y1, x0:x1] = True
    return mask


def plan_regions(
    image: np.ndarray, count: int, spacing: int, pixel_size_um: float, rng: np.random.Generator
) -> np.ndarray:
    """Targets of the ``regions`` strategy: int64 (K,2) x, y, K = count unless the image is full."""
    gray = to_gray(image)
    shape = (gray.shape[0], gray.shape[1])
    descs, counts = region_features(orb_input(gray, pixel_size_um))
    groups = group_regions(dissimilarity(descs, counts))
    fg = foreground_mask(image, pixel_size_um=pixel_size_um)
    fg_frac = float(fg.mean())
    n_sub = (
        count if fg_frac < 0.02 else (0 if fg_frac > 0.98 else round(SUBSTRATE_FRACTION * count))
    )
    placer = _Placer(shape, spacing, rng)
    placer.add(~fg, n_sub)
    bounds = region_bounds(shape)
    cell_area = np.array([fg[y0:y1, x0:x1].sum() for y0, y1, x0, x1 in bounds])
    floors, shares = allocate(count - n_sub, groups, counts, cell_area)
    for r in range(GRID * GRID):
        placer.add(fg, int(floors[r]), bounds[r])
    for g, share in enumerate(shares):
        members = [b for b, gid in zip(bounds, groups, strict=True) if gid == g]
        placer.add(fg & _union(shape, members), int(share))
    placer.add(np.ones(shape, bool), count - len(placer.points))
    return placer.points
