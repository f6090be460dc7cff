"""Resampling between a rig's pixel size and the model's (e.g. a 40× rig on a 20× model).

The network was trained at one pixel size (µm/px, in its metadata). An image taken at another
pixel size is resized to the model's scale (contacts scaled with it, heights unchanged), the
model runs there, and its height map is resized back to the original grid. Used by the engine
and by ``celldepth-train evaluate`` alike, so both resample the same way.

Pixel centres are at integer coordinates, so a coordinate maps as
``x' = (x + 0.5) · W' / W − 0.5`` (the convention of ``cv2.resize``).
"""

from __future__ import annotations

import cv2
import numpy as np

RELATIVE_TOLERANCE = 1e-3  # pixel sizes closer than this are treated as equal


def scale_factor(pixel_size_um: float, model_pixel_size_um: float) -> float:
    """Model pixels per image pixel along each axis (< 1: the image is downsampled)."""
    if pixel_size_um <= 0 or model_pixel_size_um <= 0:
        raise ValueError(
            f"pixel sizes must be positive, got {pixel_size_um} and {model_pixel_size_um}"
        )
    factor = pixel_size_um / model_pixel_size_um
    return 1.0 if abs(factor - 1.0) < RELATIVE_TOLERANCE else factor


def scaled_shape(shape: tuple[int, int], factor: float) -> tuple[int, int]:
    """(H, W) of the resampled grid: each side rounded, at least 1 pixel."""
    h, w = shape
    return max(1, round(h * factor)), max(1, round(w * factor))


def model_shape(
    shape: tuple[int, int], pixel_size_um: float, model_pixel_size_um: float
) -> tuple[int, int]:
    """(H', W') an image of ``shape`` (H, W) at ``pixel_size_um`` has at the model's pixel size.

    Pure arithmetic (no image needed), so a caller can refuse an oversize request before
    :func:`to_model_scale` allocates the resampled frame.
    """
    h, w = int(shape[0]), int(shape[1])
    factor = scale_factor(pixel_size_um, model_pixel_size_um)
    return (h, w) if factor == 1.0 else scaled_shape((h, w), factor)


def scale_points(
    points: np.ndarray, shape: tuple[int, int], new_shape: tuple[int, int]
) -> np.ndarray:
    """Contacts (N, 3) x, y (px), height (µm) on ``shape`` -> the same on ``new_shape``.

    Heights are unchanged; coordinates are clipped into the new grid.
    """
    (h, w), (nh, nw) = shape, new_shape
    out = np.array(points, dtype=np.float64, copy=True).reshape(-1, 3)
    out[:, 0] = np.clip((out[:, 0] + 0.5) * nw / w - 0.5, 0.0, nw - 1)
    out[:, 1] = np.clip((out[:, 1] + 0.5) * nh / h - 0.5, 0.0, nh - 1)
    return out


def to_model_scale(
    image: np.ndarray, points: np.ndarray, pixel_size_um: float, model_pixel_size_um: float
) -> tuple[np.ndarray, np.ndarray]:
    """Image (H, W[, C]) and contacts (N, 3) resampled to the model's pixel size.

    Downsampling uses area averaging, upsampling bilinear interpolation; the dtype is kept.
    Returns the inputs unchanged when the pixel sizes agree.
    """
    factor = scale_factor(pixel_size_um, model_pixel_size_um)
    if factor == 1.0:
        return image, np.asarray(points, dtype=np.float64).reshape(-1, 3)
    shape = (int(image.shape[0]), int(image.shape[1]))
    nh, nw = scaled_shape(shape, factor)
    interp = cv2.INTER_AREA if factor < 1.0 else cv2.INTER_LINEAR
    resized = cv2.resize(image, (nw, nh), interpolation=interp)
    return resized, scale_points(points, shape, (nh, nw))


def from_model_scale(depth: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Height map float32 (h, w) µm on the model's grid -> float32 ``shape`` (H, W) µm."""
    d = np.asarray(depth, dtype=np.float32)
    if d.shape == tuple(shape):
        return d
    return cv2.resize(d, (int(shape[1]), int(shape[0])), interpolation=cv2.INTER_LINEAR)
