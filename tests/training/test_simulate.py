"""Synthetic scenes: geometry per rig-facts (substrate 0, nucleus peaks, counts) and images."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
import pytest

from celldepth.training.sim.simulate import Scene, SceneConfig, simulate_scene

# A 320×240 frame at 0.586 µm/px covers the same 187.5 × 140.6 µm field as 640×480 at
# 0.293 µm/px (so cell counts match the rig's) at a quarter of the cost.
FIELD: dict[str, Any] = {"width": 320, "height": 240, "pixel_size_um": 0.586}


def _scene(seed: int, **kw: Any) -> Scene:
    cfg = SceneConfig(**{**FIELD, **kw})
    return simulate_scene(cfg, np.random.default_rng(seed))


@pytest.fixture(scope="module")
def scenes() -> list[Scene]:
    return [
        _scene(s, confluence=c, modality=m)
        for s, (c, m) in enumerate([(0.3, "brightfield"), (0.65, "phase"), (1.0, "brightfield")])
    ]


def test_types_and_substrate_zero(scenes: list[Scene]) -> None:
    for sc in scenes:
        assert sc.image.dtype == np.uint8 and sc.image.shape == (240, 320)
        assert sc.height.dtype == np.float32 and sc.labels.dtype == np.int32
        assert (sc.height[sc.labels == 0] == 0).all()
        assert (sc.height[sc.labels > 0] > 0).all()
        assert set(np.unique(sc.labels)) == set(range(int(sc.labels.max()) + 1))


def test_counts_follow_confluence(scenes: list[Scene]) -> None:
    sparse, mid, dense = (sc.n_cells for sc in scenes)
    assert 7 <= sparse <= 14
    assert 17 <= mid <= 28
    assert 28 <= dense <= 38
    assert scenes[0].params["coverage"] < 0.75 < scenes[2].params["coverage"]


def test_cell_heights_per_rig_facts(scenes: list[Scene]) -> None:
    """Interior (not edge-cut, not mitotic) cells peak at 3–7 µm over the nucleus."""
    peaks, tall = [], []
    for sc in scenes:
        lab = sc.labels
        edge = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
        for i in range(1, int(lab.max()) + 1):
            top = float(sc.height[lab == i].max())
            if top > 7.5:
                tall.append(top)
            elif i not in edge:
                peaks.append(top)
    peaks_a = np.array(peaks)
    assert len(peaks_a) >= 25
    assert np.mean((peaks_a >= 2.9) & (peaks_a <= 7.25)) > 0.9
    assert all(8.0 <= t <= 12.3 for t in tall)


def test_lamella_thin_at_free_edges(scenes: list[Scene]) -> None:
    sc = scenes[0]
    cell = sc.labels > 0
    free_edge = cell & ~np.roll(cell, 1, axis=1)  # cell pixel whose left neighbour is substrate
    free_edge[:, 0] = False
    assert 0.03 <= float(np.median(sc.height[free_edge])) <= 0.4


def test_deterministic_from_seed() -> None:
    a, b = _scene(5, confluence=0.5), _scene(5, confluence=0.5)
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.height, b.height)
    assert not np.array_equal(a.image, _scene(6, confluence=0.5).image)


def test_phase_contrast_dark_cells_bright_halo() -> None:
    import cv2

    sc = _scene(3, confluence=0.3, modality="phase")
    img = sc.image.astype(np.float64)
    cell = (sc.labels > 0).astype(np.uint8)
    dist_out = cv2.distanceTransform(1 - cell, cv2.DIST_L2, 5) * 0.586  # µm from the cells
    halo = img[(dist_out > 0) & (dist_out < 3)]
    far = img[dist_out > 12]
    assert np.median(img[sc.nucleus]) < np.median(far) - 5  # thick regions dark
    assert np.median(halo) > np.median(far) + 1  # bright halo around cells


def test_brightfield_background_and_contrast(scenes: list[Scene]) -> None:
    sc = scenes[0]
    bg = sc.image[sc.labels == 0].astype(np.float64)
    assert 90 <= np.median(bg) <= 215  # 40–80 % of full well, 12 → 8 bit
    cells = sc.image[sc.labels > 0].astype(np.float64)
    spread = np.percentile(cells, 99) - np.percentile(cells, 1)
    assert 0.04 * np.median(bg) < spread < 0.8 * np.median(bg)


def test_pixel_size_scales_cells() -> None:
    a = _scene(7, confluence=0.8, pixel_size_um=0.586)
    b = _scene(7, confluence=0.8, pixel_size_um=0.293)  # same frame in px, a quarter of the area
    area_a = np.mean(np.bincount(a.labels.ravel())[1:])
    area_b = np.mean(np.bincount(b.labels.ravel())[1:])
    assert area_b > 2.0 * area_a
    assert b.n_cells < a.n_cells


def test_bad_config() -> None:
    with pytest.raises(ValueError, match="modality"):
        SceneConfig(modality="fluorescence")
    with pytest.raises(ValueError, match="confluence"):
        SceneConfig(confluence=3.0)
    with pytest.raises(ValueError, match="family"):
        SceneConfig(family="yeast")


def _cli_args(out: object, workers: int) -> argparse.Namespace:
    from celldepth.training.sim import cli as simulate_cli

    parser = argparse.ArgumentParser()
    simulate_cli.add_arguments(parser)
    return parser.parse_args(
        [
            "--out",
            str(out),
            "--count",
            "2",
            "--seed",
            "9",
            "--contacts",
            "40",
            "--strategy",
            "uniform",
            "--width",
            "96",
            "--height",
            "64",
            "--workers",
            str(workers),
            "--modality",
            "mixed",
        ]
    )


def test_cli_writes_readable_dataset_independent_of_workers(tmp_path: object) -> None:
    from pathlib import Path

    from celldepth.core.dataset import Dataset
    from celldepth.training.eval import show
    from celldepth.training.sim import cli as simulate_cli

    root = Path(str(tmp_path))
    assert simulate_cli.run(_cli_args(root / "a", 1)) == 0
    assert simulate_cli.run(_cli_args(root / "b", 2)) == 0
    a, b = Dataset(root / "a"), Dataset(root / "b")
    assert a.names == b.names == ["scene_0000", "scene_0001"]
    assert a.meta.source == "synthetic" and a.meta.modality == "mixed"
    assert a.meta.extra["generator_settings"]["seed"] == 9
    for name in a.names:
        np.testing.assert_array_equal(a.image(name), b.image(name))
        np.testing.assert_array_equal(a.contacts(name).points, b.contacts(name).points)
        depth = a.depth(name)
        assert depth is not None and depth.shape == (64, 96)
        assert len(a.contacts(name)) >= 30
    assert simulate_cli.run(_cli_args(root / "a", 1)) == 2  # refuses to overwrite
    show.draw(a, "scene_0000", root / "fig.png")
    assert (root / "fig.png").stat().st_size > 10_000


def _parse(argv: list[str]) -> argparse.Namespace:
    from celldepth.training.sim import cli as simulate_cli

    parser = argparse.ArgumentParser()
    simulate_cli.add_arguments(parser)
    return parser.parse_args(argv)


def _broad_args(out: object, workers: int) -> argparse.Namespace:
    return _parse(
        [
            *("--out", str(out), "--count", "4", "--seed", "3", "--contacts", "30"),
            *("--width", "96", "--height", "72", "--workers", str(workers)),
            *("--family", "mixed", "--contrast", "mixed", "--bit-depth", "8", "16"),
            *("--pixel-size", "0.15", "0.6", "--contact-strategy", "random", "clusters"),
            *("--contact-model", "mixed"),
        ]
    )


def test_cli_broad_settings_recorded_and_independent_of_workers(tmp_path: object) -> None:
    import json
    from pathlib import Path

    from celldepth.core.dataset import Dataset
    from celldepth.training.sim import GENERATOR_VERSION, contact_plans
    from celldepth.training.sim import cli as simulate_cli

    root = Path(str(tmp_path))
    assert simulate_cli.run(_broad_args(root / "a", 1)) == 0
    assert simulate_cli.run(_broad_args(root / "b", 2)) == 0
    a, b = Dataset(root / "a"), Dataset(root / "b")
    for name in a.names:
        np.testing.assert_array_equal(a.image(name), b.image(name))
        np.testing.assert_array_equal(a.depth(name), b.depth(name))
        np.testing.assert_array_equal(a.contacts(name).points, b.contacts(name).points)
    extra = a.meta.extra
    assert extra["generator"] == GENERATOR_VERSION
    assert extra["planner"]["fingerprint"] == contact_plans.planner_fingerprint()
    assert extra["pixel_size_um_range"] == [0.15, 0.6] and a.meta.modality == "mixed"
    rows = [json.loads(line) for line in (root / "a" / "scenes.jsonl").read_text().splitlines()]
    assert (root / "a" / "scenes.jsonl").read_bytes() == (root / "b" / "scenes.jsonl").read_bytes()
    for row, name in zip(rows, a.names, strict=True):
        image = a.image(name)
        assert image.dtype == (np.uint8 if row["bit_depth"] == 8 else np.uint16)
        assert 0.15 <= row["pixel_size_um"] <= 0.6
        assert row["contact_strategy"] in ("random", "clusters")
        assert row["contact_model"] in ("tip_max", "tip_mean", "point")
        assert row["family"] in extra["generator_settings"]["family"]
        for key in ("contrast", "objective", "na", "focus_tilt_um", "full_well_e"):
            assert key in row, key
    assert len({r["family"] for r in rows} | {r["modality"] for r in rows}) >= 4


def test_cli_legacy_flags_map_onto_the_new_ones() -> None:
    from celldepth.training.sim import cli as simulate_cli
    from celldepth.training.sim.config import settings

    base = ["--out", "x", "--count", "1", "--seed", "0"]

    def resolved(argv: list[str]) -> dict[str, Any]:
        return settings(simulate_cli.config_from_args(_parse(argv)))

    s = resolved([*base, "--modality", "mixed", "--strategy", "uniform"])
    assert s["contrast"] == ["brightfield", "phase"] and s["contact_strategy"] == ["uniform"]
    s = resolved([*base, "--family", "mixed", "--contrast", "dic"])
    assert len(s["family"]) >= 3 and s["contrast"] == ["dic"] and s["modality"] == "dic"
    for flag, value in (
        ("--family", "yeast"),
        ("--contrast", "fluorescence"),
        ("--bit-depth", "10"),
        ("--contact-model", "soft"),
    ):
        with pytest.raises(SystemExit, match=flag):
            resolved([*base, flag, value])
    with pytest.raises(SystemExit, match="--pixel-size"):
        resolved([*base, "--pixel-size", "0.1", "0.2", "0.3"])
