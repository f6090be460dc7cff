"""The bundled model is the product: its identity, metadata, graph and a golden output.

- the sha256 of service/models/celldepth-default.onnx is its card's (NAME.json) and the
  engine's;
- its metadata has the keys and values celldepth.runtime.card and training/export/onnx.py
  document, consistent with the card;
- its graph has the NSPN unrolled: no Loop/Scan/If, and ``nspn_iterations + 1``
  GatherElements (training/modeling/nspn.py: ``NSPN.coefficients`` samples the confidence
  once, ``propagate`` gathers once per step, the last re-injection gathers nothing);
- the Predictor (celldepth.runtime.predictor: the engine's pipeline with the model's test-time
  ensemble and correction) reproduces committed numbers on a fixed seeded scene, at the
  model's pixel size and resampled, within GOLDEN_TOL_UM.

After an intentional change of the model or the pipeline, regenerate the golden file with

    python -m tests.service.test_shipped_model --update-golden

and commit tests/service/golden/celldepth-default.json with the change.
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from celldepth.core import contacts, preprocess, residual, symmetry
from celldepth.runtime.card import decode_metadata
from celldepth.runtime.predictor import Predictor
from celldepth.settings import BUNDLED_MODEL

GOLDEN = Path(__file__).parent / "golden" / "celldepth-default.json"
GOLDEN_TOL_UM = 1e-4
GOLDEN_SEED = 20240
GOLDEN_SHAPE = (96, 128)
GOLDEN_CONTACTS = 150
GOLDEN_PIXEL_SIZES = {"model_scale": 0.293, "resampled": 0.2}
BLOCK = 8  # the golden map: means over BLOCK × BLOCK pixels
CARD = BUNDLED_MODEL.with_suffix(".json")


def golden_scene() -> tuple[np.ndarray, np.ndarray]:
    """A seeded synthetic frame: uint8 (96, 128) image of four dome cells, and 150 contacts
    (N, 3) x, y (px), height (µm) on them with 0.05 µm noise."""
    rng = np.random.default_rng(GOLDEN_SEED)
    h, w = GOLDEN_SHAPE
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    height = np.zeros(GOLDEN_SHAPE)
    for _ in range(4):
        cy, cx, r = rng.uniform(12, h - 12), rng.uniform(12, w - 12), rng.uniform(10, 22)
        dome = rng.uniform(2, 8) * np.sqrt(
            np.clip(1 - ((yy - cy) ** 2 + (xx - cx) ** 2) / r**2, 0, 1)
        )
        height = np.maximum(height, dome)
    gy, gx = np.gradient(height)
    image = np.clip(110 + 30 * gx - 20 * gy + rng.normal(0, 4, GOLDEN_SHAPE), 0, 255)
    xs, ys = rng.uniform(0, w - 1, GOLDEN_CONTACTS), rng.uniform(0, h - 1, GOLDEN_CONTACTS)
    z = height[np.rint(ys).astype(int), np.rint(xs).astype(int)]
    z = np.clip(z + rng.normal(0, 0.05, GOLDEN_CONTACTS), 0, None)
    return image.astype(np.uint8), np.column_stack([xs, ys, z])


def summarize(depth: np.ndarray) -> dict[str, Any]:
    """Statistics (µm) and BLOCK × BLOCK means of a float32 (H, W) µm map, rounded to 1e-6."""
    h, w = depth.shape
    blocks = depth.reshape(h // BLOCK, BLOCK, w // BLOCK, BLOCK).mean(axis=(1, 3))
    stats = {
        "mean": depth.mean(),
        "std": depth.std(),
        "min": depth.min(),
        "max": depth.max(),
        **{f"p{q}": np.percentile(depth, q) for q in (5, 50, 95)},
    }
    return {
        "stats": {k: round(float(v), 6) for k, v in stats.items()},
        "blocks": np.round(blocks.astype(np.float64), 6).tolist(),
    }


def golden_outputs() -> dict[str, Any]:
    """What the golden file holds: the model's sha256 and, per pixel size, summarize(map)."""
    predictor = Predictor.open(BUNDLED_MODEL, threads=1)
    image, points = golden_scene()
    cset = contacts.validate(points, image.shape)
    cases = {
        name: {"pixel_size_um": px, **summarize(predictor.predict(image, cset, px))}
        for name, px in GOLDEN_PIXEL_SIZES.items()
    }
    return {
        "model_sha256": predictor.card.sha256,
        "tta": predictor.tta,
        "scene": {"seed": GOLDEN_SEED, "shape": list(GOLDEN_SHAPE), "contacts": GOLDEN_CONTACTS},
        "tolerance_um": GOLDEN_TOL_UM,
        "cases": cases,
        "command": "python -m tests.service.test_shipped_model --update-golden",
    }


@pytest.fixture(scope="module")
def onnx_model() -> Any:
    onnx = pytest.importorskip("onnx")
    return onnx.load(str(BUNDLED_MODEL))


@pytest.fixture(scope="module")
def meta(onnx_model: Any) -> dict[str, Any]:
    return decode_metadata({p.key: p.value for p in onnx_model.metadata_props})


def test_the_files_sha256_is_the_cards_and_the_engines() -> None:
    from celldepth.engine import Engine
    from tests.service.conftest import make_settings

    digest = hashlib.sha256(BUNDLED_MODEL.read_bytes()).hexdigest()
    card = json.loads(CARD.read_text())
    assert card["sha256"] == digest and card["file"] == BUNDLED_MODEL.name
    engine = Engine(make_settings(model=BUNDLED_MODEL))
    engine.load()
    assert engine.model.card is not None and engine.model.card.sha256 == digest
    assert engine.model.ref() == {
        "name": card["name"],
        "version": card["version"],
        "sha256": digest,
    }


def test_metadata_is_as_documented(meta: dict[str, Any]) -> None:
    card = json.loads(CARD.read_text())
    for key in ("name", "version", "pixel_size_um", "tip_diameter_um", "pad_multiple", "tta"):
        assert meta[key] == card[key], key
    assert meta["name"] == "celldepth-default"
    assert meta["pixel_size_um"] == pytest.approx(0.293) and meta["tip_diameter_um"] == 0.5
    assert meta["pad_multiple"] == 32 and meta["opset"] >= 19
    assert meta["inputs"] == ["image", "sparse", "weight", "fill"] and meta["output"] == "depth"
    # the function by its module path at export (the package was named service then): the
    # version string is what must match the code that serves it
    assert meta["normalization"]["function"].endswith("core.preprocess.normalize_image")
    assert meta["normalization"]["version"] == preprocess.NORMALIZATION
    assert meta["nspn_iterations"] == meta["model_config"]["nspn_iterations"] > 0
    assert meta["model_config"] == card["model_config"]
    assert meta["use_local"] is True and meta["use_global"] is True
    assert symmetry.from_metadata(meta) == meta["tta"] in symmetry.MODES
    # the correction (or none) is the card's, and a σ output comes with its calibration
    assert meta.get("postprocess") == card.get("postprocess")
    assert residual.from_metadata(meta) == residual.from_metadata(card)
    if "uncertainty" in meta.get("outputs", []):
        calibration = meta["uncertainty"]
        assert calibration["source"] == "head" and calibration["scale"] > 0
        assert calibration["fitted_on"]["truth"].startswith("held-out contact")


def test_the_weights_ship_beside_the_graph_and_load(meta: dict[str, Any]) -> None:
    """NAME.pt (weights only, ≤ 5 MB) is the file whose sha256 the ONNX metadata names; it
    loads with ``weights_only=True`` into the network its model_config describes."""
    pytest.importorskip("torch")
    from celldepth.training.export.weights import load_weights
    from celldepth.training.modeling.build import build_from_config

    weights = BUNDLED_MODEL.with_suffix(".pt")
    assert weights.stat().st_size <= 5 * 1024 * 1024
    assert hashlib.sha256(weights.read_bytes()).hexdigest() == meta["weights_sha256"]
    state, model_config = load_weights(weights)
    assert model_config == meta["model_config"]
    net, _ = build_from_config(model_config)
    net.load_state_dict(state)  # strict: every tensor present, none extra


def test_the_nspn_is_unrolled_one_gather_per_step(onnx_model: Any, meta: dict[str, Any]) -> None:
    ops = Counter(n.op_type for n in onnx_model.graph.node)
    assert not {"Loop", "Scan", "If"} & set(ops)
    assert ops["GatherElements"] == meta["nspn_iterations"] + 1
    assert ops["DeformConv"] == 2  # one deformable residual block per encoder
    assert [i.name for i in onnx_model.graph.input] == meta["inputs"]
    assert [o.name for o in onnx_model.graph.output] == meta.get("outputs", [meta["output"]])


def test_golden_output() -> None:
    golden = json.loads(GOLDEN.read_text())
    got = golden_outputs()
    assert got["model_sha256"] == golden["model_sha256"], (
        "the bundled model changed: regenerate the golden file (module docstring)"
    )
    assert got["tta"] == golden["tta"] and got["scene"] == golden["scene"]
    for name, want in golden["cases"].items():
        have = got["cases"][name]
        for key, value in want["stats"].items():
            assert have["stats"][key] == pytest.approx(value, abs=GOLDEN_TOL_UM), (name, key)
        diff = np.abs(np.asarray(have["blocks"]) - np.asarray(want["blocks"]))
        assert float(diff.max()) <= GOLDEN_TOL_UM, name
    # the scene is not trivial: a wrong pipeline step would move these numbers
    stats = golden["cases"]["model_scale"]["stats"]
    assert stats["max"] - stats["min"] > 2.0


def main(argv: list[str]) -> int:
    if argv != ["--update-golden"]:
        print(__doc__, file=sys.stderr)
        return 2
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(golden_outputs(), indent=1)
    # one line per innermost list (a row of block means)
    text = re.sub(r"\[\n\s+([^\[\]{}]*?)\n\s*\]", lambda m: f"[{' '.join(m[1].split())}]", text)
    GOLDEN.write_text(text + "\n")
    print(f"wrote {GOLDEN}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
