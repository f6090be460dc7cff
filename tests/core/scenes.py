"""Synthetic test scenes for the vision tests: textured elliptical blobs on a noisy dish.

Independent of the simulator (training/sim/simulate.py) on purpose: these fixtures test the
classical code paths, with a known label map and a known height field.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class Scene:
    image: np.ndarray  # uint8 (H,W)
    labels: np.ndarray  # int32 (H,W), 0 = substrate
    height: np.ndarray  # float32 (H,W) µm, flat-topped domes
    cells: list[tuple[float, float, float, float, float]]  # cx, cy, a, b, angle (deg)


def make_scene(
    shape: tuple[int, int] = (240, 320),
    n_cells: int = 6,
    seed: int = 0,
    radius: tuple[float, float] = (22.0, 38.0),
    dark: bool = False,
    gap: int = 25,
) -> Scene:
    """Textured ellipses ``gap`` px apart or more (``dark``: phase-contrast-like, with halo)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    labels = np.zeros(shape, np.int32)
    height = np.zeros(shape, np.float32)
    cells: list[tuple[float, float, float, float, float]] = []
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    for _ in range(200 * n_cells):
        if len(cells) == n_cells:
            break
        a, b = sorted(rng.uniform(*radius, 2), reverse=True)
        cx, cy = rng.uniform(a + 4, w - a - 4), rng.uniform(a + 4, h - a - 4)
        ang = float(rng.uniform(0, 180))
        blob = np.zeros(shape, np.uint8)
        cv2.ellipse(blob, ((cx, cy), (2 * a, 2 * b), ang), 1, -1)
        grown = cv2.dilate(blob, np.ones((2 * gap + 1, 2 * gap + 1), np.uint8))
        if (labels[grown > 0] > 0).any():
            continue
        cells.append((float(cx), float(cy), float(a), float(b), ang))
        labels[blob > 0] = len(cells)
        t = np.deg2rad(ang)
        p = ((xx - cx) * np.cos(t) + (yy - cy) * np.sin(t)) / a
        q = (-(xx - cx) * np.sin(t) + (yy - cy) * np.cos(t)) / b
        r2 = p * p + q * q
        dome = rng.uniform(2.0, 6.0) * np.clip(1 - r2**4, 0, None)
        height = np.maximum(height, np.where(blob > 0, dome, 0).astype(np.float32))
    grain = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), 1.5)
    inside = labels > 0
    edge = cv2.morphologyEx(inside.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3)))
    img = np.full(shape, 150.0, np.float32)
    img += np.where(inside, 40.0 * grain, 0) + (-35.0 if dark else 30.0) * edge
    if dark:
        img -= 25.0 * inside
    img += rng.normal(0, 2.0, shape).astype(np.float32)
    img *= 1 - 0.1 * ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    image = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return Scene(image, labels, height, cells)
