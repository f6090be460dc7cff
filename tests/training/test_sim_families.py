"""Scene families: each one's heights in its documented ranges, substrate exactly 0."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest
from scipy import ndimage

from celldepth.training.sim.families import FAMILIES
from celldepth.training.sim.simulate import Scene, SceneConfig, simulate_scene

# 320×240 at 0.586 µm/px: the rig's 20× field (187.5 × 140.6 µm) at a quarter of the cost.
FIELD: dict[str, Any] = {"width": 320, "height": 240, "pixel_size_um": 0.586}
PX = FIELD["pixel_size_um"]


def _scenes(family: str, n: int = 4, **kw: Any) -> list[Scene]:
    return [
        simulate_scene(
            SceneConfig(family=family, confluence=0.35 + 0.6 * i / max(n - 1, 1), **FIELD, **kw),
            np.random.default_rng(100 + i),
        )
        for i in range(n)
    ]


def _tops(sc: Scene, kind: str, interior: bool = True, nucleus: bool = False) -> np.ndarray:
    """Peak height (µm) of each cell of ``kind``; ``interior``: only cells that do not touch
    the frame edge; ``nucleus``: only cells whose nucleus shows (≥ 20 px)."""
    lab = sc.labels
    edge = set(np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]])).tolist())
    with_nucleus = set(np.flatnonzero(np.bincount(lab[sc.nucleus], minlength=1) >= 20).tolist())
    ids = [
        i
        for i in range(1, int(lab.max()) + 1)
        if sc.kinds[i - 1] == kind
        and not (interior and i in edge)
        and (not nucleus or i in with_nucleus)
    ]
    if not ids:
        return np.zeros(0)
    return np.asarray(ndimage.maximum(sc.height, lab, ids), np.float64)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_substrate_zero_cells_positive_labels_dense(family: str) -> None:
    for sc in _scenes(family, n=2):
        assert sc.height.dtype == np.float32 and sc.labels.dtype == np.int32
        assert (sc.height[sc.labels == 0] == 0).all()
        assert (sc.height[sc.labels > 0] > 0).all()
        assert set(np.unique(sc.labels)) - {0} == set(range(1, int(sc.labels.max()) + 1))
        assert len(sc.kinds) == int(sc.labels.max())
        assert sc.params["family"] == family and sc.n_cells >= 1


def test_fibroblasts_low_and_elongated() -> None:
    scenes = _scenes("fibroblast")
    tops = np.concatenate([_tops(sc, "spread", nucleus=True) for sc in scenes])
    assert len(tops) >= 8
    assert np.mean((tops >= 1.0) & (tops <= 3.5)) > 0.85, tops  # 1–3 µm over the nucleus
    assert tops.max() < 4.5
    rounded = np.concatenate([_tops(sc, "rounded") for sc in scenes])
    assert all(6.5 <= t <= 11.5 for t in rounded)
    elong = []
    for sc in scenes:
        for i in range(1, int(sc.labels.max()) + 1):
            ys, xs = np.nonzero(sc.labels == i)
            if sc.kinds[i - 1] == "spread" and len(xs) > 400:
                ev = np.linalg.eigvalsh(np.cov(np.stack([xs, ys])))
                elong.append(np.sqrt(ev[1] / max(ev[0], 1e-9)))
    assert np.median(elong) > 2.0  # spindles and fans, not discs


def test_epithelial_flat_tops_steep_sides() -> None:
    scenes = _scenes("epithelial", n=3, mitotic_fraction=0.0)
    medians, spreads, slopes = [], [], []
    for sc in scenes:
        cell = (sc.labels > 0).astype(np.uint8)
        d_sub = cv2.distanceTransform(np.pad(cell, 1, mode="edge"), cv2.DIST_L2, 5)[1:-1, 1:-1]
        top = d_sub * PX > 6.0  # well inside an island
        for i in np.unique(sc.labels[top]):
            vals = sc.height[top & (sc.labels == i)]
            if len(vals) > 50:
                medians.append(np.median(vals))
                spreads.append(np.percentile(vals, 90) - np.percentile(vals, 10))
        gy, gx = np.gradient(sc.height.astype(np.float64), PX)
        rim = (cell > 0) & (d_sub * PX < 1.5)
        slopes.append(np.median(np.hypot(gx, gy)[rim]) if rim.any() else np.nan)
    medians_a = np.array(medians)
    assert len(medians_a) >= 40
    assert np.mean((medians_a >= 4.0) & (medians_a <= 8.0)) > 0.95
    assert np.median(spreads) < 0.6  # flat tops (apical bulge ≤ 0.5 µm)
    assert np.nanmedian(slopes) > 1.0  # steep sides: > 45° at the island edge


def test_neurons_tall_somas_thin_neurites() -> None:
    scenes = _scenes("neuron", mitotic_fraction=0.0)
    somas, neurite = [], []
    for sc in scenes:
        tall = (sc.height > 2.0).astype(np.uint8)
        far = cv2.distanceTransform(1 - tall, cv2.DIST_L2, 5) * PX > 4.0
        neurite.append(sc.height[far & (sc.labels > 0)])
        somas.append(_tops(sc, "soma", interior=False, nucleus=True))
    tops = np.concatenate(somas)
    thin = np.concatenate(neurite)
    assert len(tops) >= 8
    assert np.mean((tops >= 3.5) & (tops <= 10.0)) > 0.9  # somas 4–9 µm (+ a neurite on top)
    assert len(thin) > 500
    assert 0.1 <= np.median(thin) <= 0.8  # neurites ~0.5 µm high
    assert np.percentile(thin, 99) < 2.0


def test_rounded_clusters_pile_up() -> None:
    scenes = _scenes("rounded")
    tops = np.concatenate([_tops(sc, "rounded") for sc in scenes])
    assert len(tops) >= 20
    assert np.median(tops) > 4.0 and tops.max() <= 30.0
    assert max(sc.params["max_height_um"] for sc in scenes) > 12.0  # stacked layers
    assert sum(sc.params["n_dividing"] for sc in scenes) >= 1


def test_families_differ_in_height_statistics() -> None:
    """Independent designs: the families' height distributions are not one family jittered."""
    stats = {}
    for family in FAMILIES:
        cells = np.concatenate([sc.height[sc.labels > 0] for sc in _scenes(family, n=2)])
        stats[family] = np.percentile(cells, [50, 95])
    assert stats["epithelial"][0] > 3.0 > stats["hela"][0]
    assert stats["fibroblast"][1] < stats["hela"][1]
    assert stats["neuron"][0] < 1.0 < stats["neuron"][1]
    assert stats["rounded"][1] > stats["hela"][1]
