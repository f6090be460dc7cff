"""The engine on a real exported CellDepthNet (tiny, random weights): metadata, padding, run."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from celldepth.engine import CompleteRequest, Engine
from tests.service.conftest import contacts_json, make_image, make_settings, png

pytestmark = pytest.mark.slow


def test_engine_runs_an_exported_random_model(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    export = pytest.importorskip("celldepth.training.export.onnx")
    from celldepth.training.modeling.model import ModelConfig, build_model

    torch.manual_seed(0)
    cfg = ModelConfig(width=8, nspn_iterations=1, deform_impl="onnx")
    net = build_model(cfg).eval()
    props = export.metadata({"train_config": {}}, asdict(cfg), "random-test", "0.0.0", 19)
    model = export.attach_metadata(export.to_onnx_bytes(net), props)
    path = tmp_path / "random.onnx"
    path.write_bytes(model.SerializeToString())
    engine = Engine(make_settings(model=path))
    engine.load()
    engine.warm_up()
    assert engine.model.card is not None and engine.model.card.name == "random-test"
    result = engine.complete(
        CompleteRequest(png(make_image(50, 70)), contacts_json()), engine.model
    )
    assert result.depth.shape == (50, 70) and result.depth.dtype == np.float32
    assert np.isfinite(result.depth).all() and float(result.depth.min()) >= 0.0
    engine.shutdown(5)
