"""The one definition of input preprocessing, shared by training and serving.

* :func:`to_gray` — any grey/RGB(A) uint8/uint16/float image -> float32 (H, W) in [0, 1].
* :func:`normalize_image` — flat-field correction and robust standardization, so that the
  network sees the same statistics for bright-field and phase-contrast images, for any
  bit depth, exposure or vignetting.
* :func:`network_inputs` — the four ONNX inputs ``image, sparse, weight, fill``.
* :func:`pad_inputs` / :func:`crop` — pad H, W up to multiples of :data:`PAD_MULTIPLE`
  (the network downsamples by 32) and crop the output back.
"""

from __future__ import annotations

import numpy as np

from celldepth.core.augment import global_fill, local_spread
from celldepth.core.errors import FieldError, InvalidInput

PAD_MULTIPLE = 32
CLIP_SIGMA = 8.0
"""Normalized intensities are clipped to ±CLIP_SIGMA robust standard deviations."""
BACKGROUND_BLOCK_PX = 16
"""Block size of the coarse median image that the background surface is fitted to."""
NORMALIZATION = "gray[0,1] / robust quadratic background fit; (x - median) / (1.4826 MAD), clip ±8"
"""One-line description stored in the model metadata (``normalization``)."""
_RGB_WEIGHTS = np.array([0.299, 0.587, 0.114], dtype=np.float32)  # ITU-R BT.601 luma
INPUT_NAMES = ("image", "sparse", "weight", "fill")


def _bad_image(reason: str) -> InvalidInput:
    return InvalidInput(f"image: {reason}", [FieldError("image", reason)])


def to_gray(image: np.ndarray) -> np.ndarray:
    """Grey float32 (H, W) in [0, 1] from (H, W), (H, W, 1), (H, W, 3) RGB or (H, W, 4) RGBA.

    uint8 is divided by 255 and uint16 by 65535 (a 12-bit image in uint16 stays dark; the
    normalization below removes the scale). Other integer types and floats are used as
    they are when already in [0, 1], else min-max scaled; NaN/inf become the median of the
    finite values. RGB is converted with BT.601 luma weights; alpha is ignored.
    """
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (1, 3, 4):
        img = img[..., 0] if img.shape[2] == 1 else img[..., :3]
    elif img.ndim != 2:
        raise _bad_image(f"expected (H, W) grey or (H, W, 3|4) colour, got shape {img.shape}")
    if img.shape[0] < 1 or img.shape[1] < 1:
        raise _bad_image(f"empty image of shape {img.shape}")
    if img.dtype == np.uint8:
        grey = img.astype(np.float32) * np.float32(1 / 255)
    elif img.dtype == np.uint16:
        grey = img.astype(np.float32) * np.float32(1 / 65535)
    elif img.dtype.kind in "biuf":
        grey = _scale_float(img.astype(np.float64))
    else:
        raise _bad_image(f"unsupported pixel type {img.dtype}")
    if grey.ndim == 3:
        grey = grey @ _RGB_WEIGHTS
    return np.ascontiguousarray(grey, dtype=np.float32)


def _scale_float(img: np.ndarray) -> np.ndarray:
    finite = np.isfinite(img)
    if not finite.all():
        img = np.where(finite, img, np.median(img[finite]) if finite.any() else 0.0)
    lo, hi = float(img.min()), float(img.max())
    if lo >= 0.0 and hi <= 1.0:
        return img.astype(np.float32)
    return ((img - lo) / (hi - lo if hi > lo else 1.0)).astype(np.float32)


def _block_medians(grey: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Medians of ~BACKGROUND_BLOCK_PX blocks (every 4th pixel) and block centres in [-0.5, 0.5]."""
    h, w = grey.shape
    step = 4 if min(h, w) >= 4 * BACKGROUND_BLOCK_PX else 1
    sub = grey[step // 2 :: step, step // 2 :: step]
    k = max(BACKGROUND_BLOCK_PX // step, 1)
    bh, bw = max(sub.shape[0] // k, 1), max(sub.shape[1] // k, 1)
    ky, kx = sub.shape[0] // bh, sub.shape[1] // bw
    blocks = sub[: bh * ky, : bw * kx].reshape(bh, ky, bw, kx).transpose(0, 2, 1, 3)
    med = np.median(blocks.reshape(bh, bw, ky * kx), axis=2)
    cy = ((np.arange(bh) + 0.5) * ky * step) / h - 0.5
    cx = ((np.arange(bw) + 0.5) * kx * step) / w - 0.5
    return med, cy, cx


def _background(grey: np.ndarray) -> np.ndarray:
    """Smooth illumination estimate (H, W): a quadratic surface robustly fitted to block medians.

    Vignetting ``I0·(1 - a r²)`` and linear illumination gradients are quadratic, while
    cells (tens of µm) are not, so a 6-term surface captures the former and not the latter.
    Two refits drop blocks whose residual is over 3 robust sigmas (cells, debris, dust).
    """
    h, w = grey.shape
    med, cy, cx = _block_medians(grey)
    yy, xx = np.meshgrid(cy, cx, indexing="ij")
    design = np.stack([np.ones_like(xx), xx, yy, xx * xx, xx * yy, yy * yy], -1).reshape(-1, 6)
    target = med.ravel().astype(np.float64)
    keep = np.ones(target.size, dtype=bool)
    coef = np.zeros(6)
    coef[0] = float(np.median(target))
    for _ in range(3):
        if keep.sum() < 12:
            break
        a = design[keep]
        try:
            coef = np.linalg.solve(a.T @ a, a.T @ target[keep])
        except np.linalg.LinAlgError:
            break
        resid = target - design @ coef
        mad = np.median(np.abs(resid[keep] - np.median(resid[keep])))
        keep = np.abs(resid) <= 3.0 * 1.4826 * mad + 1e-12
    y = (np.arange(h, dtype=np.float32) + 0.5) / h - 0.5
    x = (np.arange(w, dtype=np.float32) + 0.5) / w - 0.5
    c = coef.astype(np.float32)
    rows = c[0] + c[2] * y + c[5] * y * y
    return rows[:, None] + (c[1] + c[4] * y)[:, None] * x[None, :] + (c[3] * x * x)[None, :]


def normalize_image(image: np.ndarray) -> np.ndarray:
    """Normalized grey image, float32 (H, W), robust z-scores clipped to ±:data:`CLIP_SIGMA`.

    1. :func:`to_gray` (any dtype/channels -> [0, 1]).
    2. Flat-field: divide by :func:`_background` (floored at 5 % of its median) to remove
       vignetting and illumination gradients (multiplicative, as in bright field and phase
       contrast alike); a background of ~0 (dark image) leaves the image unchanged.
    3. ``(x - median) / (1.4826 · MAD)``, median and MAD over a regular grid of ~16 000
       pixels (every ``H // 128``-th row and ``W // 128``-th column), clipped to ±8. A
       constant image becomes all zeros. Same function for training and serving.
    """
    grey = to_gray(image)
    bg = _background(grey)
    step = (max(grey.shape[0] // 128, 1), max(grey.shape[1] // 128, 1))
    level = float(np.median(bg[:: step[0], :: step[1]]))
    if level > 1e-6:
        grey = grey / np.maximum(bg, np.float32(0.05 * level))
    sample = grey[:: step[0], :: step[1]]
    centre = float(np.median(sample))
    mad = float(np.median(np.abs(sample - centre)))
    scale = 1.4826 * mad
    if scale <= 1e-12:
        scale = float(np.std(sample)) or 1.0
    out = (grey - np.float32(centre)) * np.float32(1.0 / scale)
    return np.clip(out, -CLIP_SIGMA, CLIP_SIGMA).astype(np.float32, copy=False)


def network_inputs(
    image: np.ndarray,
    points: np.ndarray,
    tip_diameter_um: float,
    pixel_size_um: float,
    use_local: bool = True,
    use_global: bool = True,
    normalized: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The ONNX inputs, in order ``image, sparse, weight, fill``, each float32 (1, 1, H, W).

    image: :func:`normalize_image` (``normalized``: that of ``image``, computed before);
    sparse/weight: :func:`local_spread` (µm, [0, 1]) or, with ``use_local=False``
    (ablation), each contact on its nearest pixel only with weight 1; fill:
    :func:`global_fill` (µm) or zeros with ``use_global=False`` (ablation).
    """
    norm = normalize_image(image) if normalized is None else normalized
    shape = (int(norm.shape[0]), int(norm.shape[1]))
    sparse, weight, fill = contact_inputs(
        points, shape, tip_diameter_um, pixel_size_um, use_local, use_global
    )
    arrays = {"image": norm, "sparse": sparse, "weight": weight, "fill": fill}
    return {k: np.ascontiguousarray(arrays[k][None, None], dtype=np.float32) for k in INPUT_NAMES}


def contact_inputs(
    points: np.ndarray,
    shape: tuple[int, int],
    tip_diameter_um: float,
    pixel_size_um: float,
    use_local: bool = True,
    use_global: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The contacts' three inputs of :func:`network_inputs` (sparse µm, weight [0, 1], fill µm),
    each float32 (H, W) for ``shape``; the flags as there."""
    sparse, weight = local_spread_inputs(points, shape, tip_diameter_um, pixel_size_um, use_local)
    fill = global_fill(points, shape) if use_global else np.zeros(shape, np.float32)
    return sparse, weight, fill


def local_spread_inputs(
    points: np.ndarray,
    shape: tuple[int, int],
    tip_diameter_um: float,
    pixel_size_um: float,
    use_local: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``sparse, weight`` inputs of :func:`network_inputs`: :func:`local_spread`, or with
    ``use_local=False`` each contact on its own pixel only (a vanishing tip)."""
    if use_local:
        return local_spread(
            points, shape, tip_diameter_um=tip_diameter_um, pixel_size_um=pixel_size_um
        )
    return local_spread(points, shape, tip_diameter_um=1e-6, pixel_size_um=1.0)


_PAD_MODES = {"image": "reflect", "sparse": "zero", "weight": "zero", "fill": "edge"}


def pad_inputs(
    inputs: dict[str, np.ndarray], multiple: int = PAD_MULTIPLE
) -> tuple[dict[str, np.ndarray], tuple[int, int]]:
    """Pad each (..., H, W) array at the bottom and right so H, W become multiples of ``multiple``.

    image: mirror reflection (without repeating the edge; replicate when the image is too
    small to reflect); sparse and weight: zeros (no fake contacts); fill and any other
    key: replicate the edge. Returns the padded dict (same keys and order) and (H, W).
    """
    first = next(iter(inputs.values()))
    h, w = int(first.shape[-2]), int(first.shape[-1])
    ph, pw = (-h) % multiple, (-w) % multiple
    out: dict[str, np.ndarray] = {}
    for name, arr in inputs.items():
        if arr.shape[-2:] != (h, w):
            raise ValueError(f"{name}: shape {arr.shape} does not end with {(h, w)}")
        pad = [(0, 0)] * (arr.ndim - 2) + [(0, ph), (0, pw)]
        mode = _PAD_MODES.get(name, "edge")
        if mode == "reflect" and (ph >= h or pw >= w):
            mode = "edge"
        if ph == 0 and pw == 0:
            out[name] = arr
        elif mode == "zero":
            out[name] = np.pad(arr, pad, mode="constant")
        else:
            out[name] = np.pad(arr, pad, mode=mode)  # type: ignore[call-overload]
    return out, (h, w)


def crop(arr: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The top-left (H, W) of an (..., H', W') array (undoes :func:`pad_inputs`)."""
    h, w = size
    return arr[..., :h, :w]
