"""Training samples from a contacts-only dataset (weak supervision).

:class:`ContactSamples` wraps a :class:`celldepth.core.dataset.Dataset` and calls only its
``image()`` and ``contacts()``: dense ``depth/`` is never read here. Per sample:

1. appearance randomization and photometric jitter of the raw grey image (tone, relief,
   band-pass, illumination: celldepth.training.data.appearance; gain, gamma, noise, polarity,
   blur; image in [0, 1]) and, when
   ``scale_range`` is not (1, 1), a random rescale of the frame and its contact coordinates
   (cells look larger or smaller and contacts denser or sparser per pixel, as on a rig with
   another objective or other cells; heights in µm are unchanged);
2. random split of the contacts into input (70 %) and held-out (30 %), then the input set
   subsampled to a uniform random count in [count_min, count_max] (capped by availability);
3. network inputs from the *input* set by ``celldepth.core.preprocess.network_inputs`` on the
   full frame (the one preprocessing definition shared with serving);
4. a random crop and one of the 8 flips/rotations, applied to maps and contact coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from celldepth.core import preprocess, rescale
from celldepth.training.data import appearance, split
from celldepth.training.data.union import SceneSource

MAP_KEYS = ("image", "sparse", "weight", "fill")


@dataclass(frozen=True)
class SampleSpec:
    """How samples are drawn (see TrainConfig for the meaning of each field)."""

    crop: int = 256
    count_min: int = 30
    count_max: int = 400
    heldout_fraction: float = 0.3
    use_local: bool = True
    use_global: bool = True
    jitter_gain: float = 0.15
    jitter_gamma: float = 0.2
    jitter_noise: float = 0.01
    jitter_invert: float = 0.5
    jitter_blur: float = 0.0
    jitter_tone: float = 0.0
    jitter_relief: float = 0.0
    jitter_bandpass: float = 0.0
    jitter_illum: float = 0.0
    scale_range: tuple[float, float] = (1.0, 1.0)
    pixel_size_um: float = 0.293
    tip_diameter_um: float = 0.5


def split_contacts(
    points: np.ndarray,
    heldout_fraction: float,
    count_range: tuple[int, int],
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Random input / held-out split of ``points`` (N, 3) -> (input (n, 3), held (m, 3)).

    The held-out set is round(N·fraction) points (celldepth.training.data.split.holdout); the input
    set
    is the rest subsampled to a uniform random count in ``count_range`` (capped by
    availability, at least 3).
    """
    held, rest = split.holdout(points, heldout_fraction, rng)
    lo, hi = count_range
    return split.input_subset(rest, int(rng.integers(lo, hi + 1))), held


def jitter_image(gray: np.ndarray, spec: SampleSpec, rng: np.random.Generator) -> np.ndarray:
    """Photometric jitter of a grey image (H, W) float32 in [0, 1]: gain, gamma, noise, and
    (with probability ``jitter_invert``) inverted polarity, since the contrast sign depends on
    the focus side in bright field and differs again in phase contrast; with probability 1/2
    a Gaussian blur of sigma up to ``jitter_blur`` px (other optics, focus and objectives);
    before them, the appearance randomization of celldepth.training.data.appearance (tone,
    relief, band-pass, illumination; ``jitter_tone`` … ``jitter_illum``)."""
    look = appearance.AppearanceSpec(
        spec.jitter_tone, spec.jitter_relief, spec.jitter_bandpass, spec.jitter_illum
    )
    if look.active:
        gray = appearance.randomize(np.clip(gray, 0.0, 1.0).astype(np.float32), look, rng)
    if spec.jitter_blur > 0 and rng.random() < 0.5:
        sigma_px = float(rng.uniform(0.3, max(spec.jitter_blur, 0.3)))
        gray = cv2.GaussianBlur(gray, (0, 0), sigma_px)
    gain = 1.0 + rng.uniform(-spec.jitter_gain, spec.jitter_gain)
    gamma = float(np.exp(rng.uniform(-spec.jitter_gamma, spec.jitter_gamma)))
    sigma = rng.uniform(0.0, spec.jitter_noise)
    out = np.clip(gray, 0.0, 1.0) ** gamma * gain
    out = out + rng.normal(0.0, sigma, size=gray.shape)
    if rng.random() < spec.jitter_invert:
        out = 1.0 - out
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def rescale_frame(
    gray: np.ndarray, points: np.ndarray, scale: float, min_side: int
) -> tuple[np.ndarray, np.ndarray]:
    """Resize a grey frame (H, W) float32 by ``scale`` (at least to ``min_side`` pixels on its
    short side) and map contact points (N, 3) x, y (px), h (µm) onto the new grid.

    Points move as in :func:`celldepth.core.rescale.scale_points` (pixel centres at integers),
    with area averaging when shrinking, bilinear when enlarging. Heights are not changed.
    """
    h, w = gray.shape
    scale = max(scale, min_side / min(h, w))
    nw, nh = max(round(w * scale), min_side), max(round(h * scale), min_side)
    interp = cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR
    out = cv2.resize(gray, (nw, nh), interpolation=interp)
    return out.astype(np.float32), rescale.scale_points(points, (h, w), (nh, nw))


def dihedral(arr: np.ndarray, k: int) -> np.ndarray:
    """Apply dihedral transform ``k`` in 0..7 to the last two axes of ``arr`` (square)."""
    if k & 4:
        arr = np.swapaxes(arr, -1, -2)
    if k & 1:
        arr = arr[..., :, ::-1]
    if k & 2:
        arr = arr[..., ::-1, :]
    return np.ascontiguousarray(arr)


def dihedral_points(points: np.ndarray, k: int, size: int) -> np.ndarray:
    """The same transform as :func:`dihedral` for points (N, 3) x, y, h in a size×size crop."""
    p = points.copy()
    if k & 4:
        p[:, [0, 1]] = p[:, [1, 0]]
    if k & 1:
        p[:, 0] = size - 1 - p[:, 0]
    if k & 2:
        p[:, 1] = size - 1 - p[:, 1]
    return p


def crop_points(points: np.ndarray, y0: int, x0: int, h: int, w: int) -> np.ndarray:
    """Points inside the crop window [x0, x0+w) × [y0, y0+h), shifted to crop coordinates."""
    p = points.copy()
    p[:, 0] -= x0
    p[:, 1] -= y0
    keep = (p[:, 0] >= 0) & (p[:, 0] <= w - 1) & (p[:, 1] >= 0) & (p[:, 1] <= h - 1)
    return p[keep]


class ContactSamples(TorchDataset[dict[str, torch.Tensor]]):
    """Random training samples; deterministic given (seed, epoch, index).

    ``dataset``: a celldepth.core.dataset.Dataset (only ``image()``/``contacts()`` are called);
    ``names``: the scenes to draw from; ``length``: samples per epoch (default len(names)).
    Each item: "image", "sparse", "weight", "fill" float32 (1, c, c) and "input_points" /
    "held_points" float32 (K, 3) in crop pixels and µm; padded and masked by :func:`collate`.
    """

    def __init__(
        self,
        dataset: SceneSource,
        names: list[str],
        spec: SampleSpec,
        seed: int = 0,
        length: int | None = None,
        augment: bool = True,
    ) -> None:
        self.dataset = dataset
        self.names = list(names)
        self.spec = spec
        self.seed = seed
        self.length = length or len(self.names)
        self.augment = augment
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.seed, self.epoch, index])
        name = self.names[index % len(self.names)]
        gray = preprocess.to_gray(self.dataset.image(name))
        points = np.asarray(self.dataset.contacts(name).points, dtype=np.float64)
        s = self.spec
        if self.augment:
            gray = jitter_image(gray, s, rng)
            lo, hi = s.scale_range
            if (lo, hi) != (1.0, 1.0):
                scale = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
                gray, points = rescale_frame(gray, points, scale, s.crop)
        given, held = split_contacts(points, s.heldout_fraction, (s.count_min, s.count_max), rng)
        inputs = preprocess.network_inputs(
            gray, given, s.tip_diameter_um, s.pixel_size_um, s.use_local, s.use_global
        )
        return self._crop_and_turn(inputs, given, held, rng)

    def _crop_and_turn(
        self,
        inputs: dict[str, np.ndarray],
        given: np.ndarray,
        held: np.ndarray,
        rng: np.random.Generator,
    ) -> dict[str, torch.Tensor]:
        h, w = inputs["image"].shape[-2:]
        c = min(self.spec.crop, h // 32 * 32, w // 32 * 32)
        y0, x0 = int(rng.integers(0, h - c + 1)), int(rng.integers(0, w - c + 1))
        k = int(rng.integers(0, 8)) if self.augment else 0
        out: dict[str, torch.Tensor] = {}
        for key in MAP_KEYS:
            arr = np.asarray(inputs[key], dtype=np.float32).reshape(h, w)[y0 : y0 + c, x0 : x0 + c]
            out[key] = torch.from_numpy(dihedral(arr, k)[None])
        for key, pts in (("input_points", given), ("held_points", held)):
            p = dihedral_points(crop_points(pts, y0, x0, c, c), k, c)
            out[key] = torch.from_numpy(p.astype(np.float32).reshape(-1, 3))
        return out


def collate(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack maps; pad point lists to the batch maximum with "…_mask" (B, K) bool."""
    batch = {key: torch.stack([it[key] for it in items]) for key in MAP_KEYS}
    for key in ("input_points", "held_points"):
        k = max(1, max(int(it[key].shape[0]) for it in items))
        pts = torch.zeros(len(items), k, 3)
        mask = torch.zeros(len(items), k, dtype=torch.bool)
        for i, it in enumerate(items):
            n = int(it[key].shape[0])
            pts[i, :n] = it[key]
            mask[i, :n] = True
        batch[key] = pts
        batch[key.replace("points", "mask")] = mask
    return batch


def validation_items(
    dataset: SceneSource, names: list[str], counts: list[int], spec: SampleSpec, seed: int
) -> list[dict[str, Any]]:
    """Fixed full-frame validation items: per scene one seeded held-out split
    (celldepth.training.data.split.holdout), per count the input set's first ``count`` points. Maps
    padded to multiples of 32 (preprocess.pad_inputs).

    Each item: "name", "count", "inputs" (padded dict of (1, 1, H', W')), "shape" (H, W),
    "input_points" (n, 3), "held_points" (m, 3).
    """
    items: list[dict[str, Any]] = []
    for j, name in enumerate(names):
        rng = np.random.default_rng([seed, 7919, j])
        gray = preprocess.to_gray(dataset.image(name))
        points = np.asarray(dataset.contacts(name).points, dtype=np.float64)
        held, rest = split.holdout(points, spec.heldout_fraction, rng)
        for count in counts:
            given = split.input_subset(rest, count)
            inputs = preprocess.network_inputs(
                gray,
                given,
                spec.tip_diameter_um,
                spec.pixel_size_um,
                spec.use_local,
                spec.use_global,
            )
            padded, shape = preprocess.pad_inputs(inputs)
            items.append(
                {
                    "name": name,
                    "count": count,
                    "inputs": padded,
                    "shape": shape,
                    "input_points": given,
                    "held_points": held,
                }
            )
    return items
