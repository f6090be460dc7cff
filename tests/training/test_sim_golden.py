"""Golden output of the simulator: any change needs a new ``GENERATOR_VERSION``.

One small scene (160×120) per scene family × contrast mode, each at its own pixel size,
camera bit depth, contact strategy (the service planner's included) and contact model,
through the same functions as ``celldepth-train simulate``. Their sha256 digests (height
map rounded to 1e-4 µm, image bytes, contacts CSV with readings rounded to 1e-4 µm) and the
planner's fingerprint are stored in ``sim_golden.json`` with the generator version they
belong to. The test fails when the output differs and the version did not change, and when
the version changed but the goldens were not regenerated. After a deliberate change, bump
``GENERATOR_VERSION`` in ``training/sim/__init__.py`` and regenerate:

    python -m tests.training.test_sim_golden --update

Digests are taken after rounding, but a different numpy/OpenCV build or CPU can still move
a value across a rounding boundary; the failure message then says whether the coarse
statistics (also stored) agree, i.e. whether the difference is at rounding level only.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from celldepth.core.dataset import format_contacts_csv
from celldepth.training.sim import GENERATOR_VERSION, contact_plans, contacts_sim, sample, simulate
from celldepth.training.sim.camera import BIT_DEPTHS

GOLDEN = Path(__file__).with_name("sim_golden.json")
PIXEL_SIZES = (0.6, 0.293, 0.15)
REGENERATE = "python -m tests.training.test_sim_golden --update"


def golden_settings(index: int, family: str, contrast: str) -> dict[str, Any]:
    """The simulate settings of golden scene ``index`` (every choice a list of one)."""
    strategies = contact_plans.CONTACT_STRATEGIES
    models = contacts_sim.CONTACT_MODELS
    return {
        "seed": 20240,
        "contacts": 60,
        "family": [family],
        "contrast": [contrast],
        "pixel_size": [PIXEL_SIZES[index % len(PIXEL_SIZES)]],
        "bit_depth": [BIT_DEPTHS[(index // 2) % len(BIT_DEPTHS)]],
        "contact_strategy": [strategies[index % len(strategies)]],
        "contact_model": [models[index % len(models)]],
        "defocus_sign": "mixed",
        "confluence": [0.5, 0.9],
        "width": 160,
        "height": 120,
        "tip_diameter": 0.5,
        "z_step": 0.1,
        "mitotic_fraction": 0.04,
    }


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def scene_digest(index: int, family: str, contrast: str) -> dict[str, Any]:
    """Digests and coarse statistics of golden scene ``index``."""
    settings = golden_settings(index, family, contrast)
    rng = np.random.default_rng([settings["seed"], index])
    cfg = sample.scene_config(settings, rng)
    scene = simulate.simulate_scene(cfg, rng)
    points, kinds, strategy, model = sample.contacts(scene, cfg, settings, rng)
    heights = np.round(scene.height.astype(np.float64) * 1e4).astype("<i8")
    rounded = np.column_stack([points[:, :2], np.round(points[:, 2], 4)])
    csv = format_contacts_csv(rounded, kinds).encode()
    image = scene.image.astype(scene.image.dtype.newbyteorder("<"))
    return {
        "settings": f"{cfg.pixel_size_um} um/px, {cfg.bit_depth} bit, {strategy}, {model}",
        "height": _sha(heights.tobytes()),
        "image": _sha(str(image.dtype).encode() + image.tobytes()),
        "contacts": _sha(csv),
        "coarse": {
            "mean_height_um": round(float(scene.height.mean()), 3),
            "mean_image": round(float(scene.image.mean()), 1),
            "n_contacts": len(kinds),
        },
    }


def compute() -> dict[str, Any]:
    """The golden record of the code as it is."""
    scenes = {}
    index = 0
    for family in simulate.FAMILIES:
        for contrast in simulate.CONTRASTS:
            scenes[f"{family}/{contrast}"] = scene_digest(index, family, contrast)
            index += 1
    return {
        "generator_version": GENERATOR_VERSION,
        "planner_fingerprint": contact_plans.planner_fingerprint(),
        "scenes": scenes,
    }


def _explain(stored: dict[str, Any], current: dict[str, Any]) -> str:
    lines = []
    if stored.get("planner_fingerprint") != current["planner_fingerprint"]:
        lines.append("the service planner's output changed (planner fingerprint)")
    for key, now in current["scenes"].items():
        was = stored.get("scenes", {}).get(key)
        if was is None:
            lines.append(f"{key}: new scene")
            continue
        parts = [p for p in ("height", "image", "contacts") if was[p] != now[p]]
        if parts:
            level = "coarse statistics agree" if was["coarse"] == now["coarse"] else "coarse differ"
            lines.append(f"{key}: {', '.join(parts)} changed ({level})")
    lines += [f"{k}: scene gone" for k in stored.get("scenes", {}) if k not in current["scenes"]]
    return "\n".join(lines)


@pytest.fixture(scope="module")
def current() -> dict[str, Any]:
    return compute()


def test_goldens_belong_to_this_generator_version() -> None:
    stored = json.loads(GOLDEN.read_text())
    assert stored["generator_version"] == GENERATOR_VERSION, (
        f"GENERATOR_VERSION is {GENERATOR_VERSION!r} but the goldens belong to "
        f"{stored['generator_version']!r}: regenerate them with `{REGENERATE}`"
    )


def test_output_unchanged_or_version_bumped(current: dict[str, Any]) -> None:
    stored = json.loads(GOLDEN.read_text())
    if stored["generator_version"] != GENERATOR_VERSION:
        pytest.skip("goldens of another version (see the version test)")
    diff = _explain(stored, current)
    assert not diff, (
        f"the simulator's output changed but GENERATOR_VERSION ({GENERATOR_VERSION!r}) did "
        f"not: bump it in training/sim/__init__.py and regenerate the goldens with "
        f"`{REGENERATE}`. If only coarse statistics agree, the cause may be another "
        f"numpy/OpenCV build or CPU.\n{diff}"
    )


def test_goldens_cover_every_family_contrast_and_strategy(current: dict[str, Any]) -> None:
    keys = set(current["scenes"])
    assert keys == {f"{f}/{c}" for f in simulate.FAMILIES for c in simulate.CONTRASTS}
    used = " ".join(s["settings"] for s in current["scenes"].values())
    for name in (*contact_plans.CONTACT_STRATEGIES, *contacts_sim.CONTACT_MODELS):
        assert name in used
    assert all(s["coarse"]["n_contacts"] >= 20 for s in current["scenes"].values())


def test_regeneration_is_deterministic(current: dict[str, Any]) -> None:
    again = scene_digest(0, next(iter(simulate.FAMILIES)), next(iter(simulate.CONTRASTS)))
    assert again == next(iter(current["scenes"].values()))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="simulator goldens")
    parser.add_argument("--update", action="store_true", help=f"rewrite {GOLDEN.name}")
    args = parser.parse_args(argv)
    record = compute()
    if args.update:
        GOLDEN.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
        print(f"wrote {GOLDEN} for {GENERATOR_VERSION}")
        return 0
    stored = json.loads(GOLDEN.read_text())
    print(_explain(stored, record) or "goldens match")
    return 0


if __name__ == "__main__":
    sys.exit(main())
