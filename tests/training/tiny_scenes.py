"""Tiny synthetic datasets for the training tests: a few dome-shaped 'cells' whose outline
shows in the image, written in the on-disk dataset format (with depth/ for evaluation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from celldepth.core.dataset import DatasetMeta, write_meta, write_sample


def make_scene(
    rng: np.random.Generator, shape: tuple[int, int], n_cells: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """(image uint8 (H, W), height float32 (H, W) µm): Gaussian domes with dark rims."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    height = np.zeros(shape, np.float32)
    image = np.full(shape, 140.0, np.float32)
    for _ in range(n_cells):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        r = rng.uniform(6, 14)
        d2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / r**2
        height = np.maximum(height, rng.uniform(2.0, 5.0) * np.clip(1.0 - d2, 0.0, None))
        image -= 60.0 * np.exp(-((np.sqrt(d2) - 1.0) ** 2) / 0.02)
    image += rng.normal(0, 2.0, shape)
    return np.clip(image, 0, 255).astype(np.uint8), height


def write_dataset(
    root: Path, count: int, seed: int, shape: tuple[int, int] = (64, 64), contacts: int = 120
) -> Path:
    """Write ``count`` tiny scenes (contacts = true height at random pixels) under ``root``."""
    rng = np.random.default_rng(seed)
    write_meta(
        root,
        DatasetMeta(
            pixel_size_um=0.293, tip_diameter_um=0.5, modality="tiny", source=f"tests seed {seed}"
        ),
    )
    for i in range(count):
        image, height = make_scene(rng, shape)
        idx = rng.choice(shape[0] * shape[1], size=contacts, replace=False)
        ys, xs = np.divmod(idx, shape[1])
        points = np.stack([xs, ys, height[ys, xs]], axis=1).astype(np.float64)
        kinds = ["cell" if z > 0 else "substrate" for z in points[:, 2]]
        write_sample(root, f"s{i:03d}", image, points, kinds, depth=height)
    return root
