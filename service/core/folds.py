"""Spatially blocked folds of one request's contacts, for the self-check (celldepth.core.selfcheck).

The contacts are split into ``k`` folds; each fold is held out once, the map is made from the
other folds and scored at the held-out contacts. A held-out contact must not sit beside a kept
one while the pixels the map is judged on sit far from theirs, or the folds would claim a
better map than there is. So the contacts are grouped into square blocks of a grid, and a whole
block goes to one fold:

1. ``d_pix``: the mean distance (px) of the frame's pixels to their nearest contact, from the
   caller's distance map (:func:`nearest_contact`).
2. For a block side ``s`` = 1, 2, 4, … px (the grid shifted by a seeded offset): the occupied
   cells are the blocks; the blocks, in a seeded random order, go one by one to the fold that
   holds the fewest contacts so far; ``d_i`` is the distance (px) from contact ``i`` to the
   nearest contact of another fold (the nearest one its fold's map was made from).
3. The smallest ``s`` with ``mean(d_i) >= d_pix`` is used. Sides that leave fewer than ``k``
   blocks are not tried; if no side meets the rule, the largest tried is used.

Contacts spread over the frame (on a planned grid, uniform, random) meet the rule at ``s = 1``,
where each contact is a block of its own: with a fifth of them removed, a held-out contact's
nearest kept contact is farther than a pixel's nearest contact already (measured in
docs/uncertainty.md, "The self-check"). Clustered contacts (a cell probed densely) need larger
blocks, which hold a whole cluster out together.

The seed comes from the contacts and the frame size (:func:`request_seed`), so a request
always gets the same folds. Shapes: points (N, 3) float64 x, y (px), height (µm).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

MAX_BLOCK_STEPS = 16  # block sides 1 .. 2**15 px: beyond any frame the service accepts


@dataclass(frozen=True)
class Folds:
    """fold: (N,) int64 in [0, k), every contact in exactly one fold; block: (N,) int64, the
    contact's block (the units a fold holds out whole, and those the interval resamples);
    block_px: the block side used (px); held_distance_px: (N,) float64, each contact's distance
    to the nearest contact of another fold; pixel_distance_px: the frame's mean distance of a
    pixel to its nearest contact."""

    fold: np.ndarray
    block: np.ndarray
    k: int
    block_px: int
    held_distance_px: np.ndarray
    pixel_distance_px: float

    def held(self, f: int) -> np.ndarray:
        """(N,) bool: the contacts fold ``f`` holds out."""
        return np.asarray(self.fold == f)


def nearest_contact(points: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(index, distance) of every pixel of an (H, W) frame: int64 (H, W), the row of
    ``points`` (N, >= 2) x, y px nearest to it, and float32 (H, W) px, the distance to it.

    Contacts are taken at their rounded pixel (clipped into the frame); distances are OpenCV's
    5×5 chamfer approximation of the Euclidean one (within 2 %). Contacts sharing a pixel:
    the pixel names the last of them.
    """
    h, w = shape
    xi = np.clip(np.rint(points[:, 0]).astype(np.int64), 0, w - 1)
    yi = np.clip(np.rint(points[:, 1]).astype(np.int64), 0, h - 1)
    free = np.full(shape, 255, np.uint8)
    free[yi, xi] = 0
    distance, found = cv2.distanceTransformWithLabels(
        free, cv2.DIST_L2, cv2.DIST_MASK_5, labelType=cv2.DIST_LABEL_PIXEL
    )
    labels = np.asarray(found, np.int64)
    lut = np.zeros(int(labels.max()) + 1, np.int64)
    lut[labels[yi, xi]] = np.arange(len(xi))
    return lut[labels], np.asarray(distance, np.float32)


def request_seed(points: np.ndarray, shape: tuple[int, int]) -> int:
    """A 63-bit seed from the contacts (x, y, height as float64) and the frame (H, W)."""
    digest = hashlib.blake2b(digest_size=8)
    digest.update(np.asarray(shape, np.int64).tobytes())
    digest.update(np.ascontiguousarray(points, np.float64).tobytes())
    return int.from_bytes(digest.digest(), "little") >> 1


def _blocks(xy: np.ndarray, side: int, rng: np.random.Generator) -> np.ndarray:
    """(N,) block ids of contacts ``xy`` (N, 2) px on a grid of ``side`` px with a seeded
    whole-pixel offset; contacts on one (rounded) pixel always share a block."""
    offset = rng.integers(0, side, size=2)
    cells = (np.rint(xy).astype(np.int64) + offset) // side
    _, ids = np.unique(cells, axis=0, return_inverse=True)
    return np.asarray(ids, np.int64).reshape(-1)


def _assign(block: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """(N,) fold of each contact: blocks in a random order, each to the emptiest fold."""
    n_blocks = int(block.max()) + 1
    sizes = np.bincount(block, minlength=n_blocks)
    order = rng.permutation(n_blocks)
    fold_of_block = np.empty(n_blocks, np.int64)
    if np.all(sizes == 1):  # the greedy rule reduces to dealing the blocks out in turn
        fold_of_block[order] = np.arange(n_blocks) % k
    else:
        counts = np.zeros(k, np.int64)
        for b in order:
            f = int(np.argmin(counts))
            fold_of_block[b] = f
            counts[f] += sizes[b]
    return fold_of_block[block]


def held_distances(xy: np.ndarray, fold: np.ndarray, k: int) -> np.ndarray:
    """(N,) float64 px: each contact's distance to the nearest contact of another fold."""
    out = np.empty(len(xy), np.float64)
    for f in range(k):
        held = fold == f
        out[held] = cKDTree(xy[~held]).query(xy[held], k=1)[0]
    return out


def split(points: np.ndarray, pixel_distance: np.ndarray, k: int, seed: int) -> Folds:
    """The blocked folds of the module doc.

    points: (N, 3) float64 x, y px; pixel_distance: (H, W) float px, every pixel's distance to
    its nearest contact, on the same grid; k >= 2; seed: e.g. :func:`request_seed`. ValueError
    if the contacts lie on fewer than k distinct pixels.
    """
    xy = np.asarray(points, np.float64)[:, :2]
    if k < 2 or len(xy) < k:
        raise ValueError(f"need k >= 2 folds and at least k contacts, got k={k}, N={len(xy)}")
    # every block (one rounded pixel at side 1) goes to one fold: k of them are needed
    d_pix = float(np.mean(pixel_distance, dtype=np.float64))
    chosen: Folds | None = None
    for step in range(MAX_BLOCK_STEPS):
        side = 2**step
        rng = np.random.default_rng([seed, side])
        block = _blocks(xy, side, rng)
        if int(block.max()) + 1 < k:
            break
        fold = _assign(block, k, rng)
        dist = held_distances(xy, fold, k)
        chosen = Folds(fold, block, k, side, dist, d_pix)
        if float(dist.mean()) >= d_pix:
            break
    if chosen is None:
        raise ValueError(f"contacts on fewer than k={k} distinct pixels")
    return chosen
