"""The network pipeline (celldepth.runtime.predictor): stages, size check, raw/finish split."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from celldepth.core import contacts, rescale, residual
from celldepth.core.errors import InvalidInput
from celldepth.engine import CompleteRequest, Engine
from celldepth.runtime.predictor import Predictor
from tests.service.conftest import CONTACTS, contacts_json, make_image, png, write_tiny_model

POINTS = np.array([[c["x"], c["y"], c["height_um"]] for c in CONTACTS])
CORRECTION = {"ring_inner_px": 2, "ring_outer_px": 4, "sigma_px": 8, "clip_um": 1}


def test_every_stage_is_timed_and_the_engine_reports_them(
    tiny_model: Path, tmp_path: Path, engine_factory: Callable[..., Engine]
) -> None:
    image = make_image()
    cset = contacts.validate(POINTS, image.shape)
    t: dict[str, float] = {}
    depth = Predictor.open(tiny_model, 1).predict(image, cset, 0.2, timings=t)
    assert depth.shape == image.shape and depth.dtype == np.float32
    assert set(t) == {"rescale", "augment", "infer", "restore"} and min(t.values()) >= 0
    post = write_tiny_model(
        tmp_path / "post.onnx", extra_meta={"postprocess": {"residual_correction": CORRECTION}}
    )
    engine = engine_factory(model=post)
    result = engine.complete(CompleteRequest(png(image), contacts_json()), engine.model)
    stages = {"decode", "validate", "rescale", "augment", "infer", "correct", "restore"}
    assert stages <= set(result.timings_ms)


def test_raw_then_finish_is_predict(tmp_path: Path) -> None:
    path = write_tiny_model(
        tmp_path / "post.onnx", extra_meta={"postprocess": {"residual_correction": CORRECTION}}
    )
    predictor = Predictor.open(path, 1)
    assert predictor.residual == residual.from_params(CORRECTION)
    image = make_image(60, 80)
    cset = contacts.validate(POINTS, image.shape)
    raw = predictor.predict_raw(image, cset, 0.35)
    assert raw.depth.shape == rescale.model_shape((60, 80), 0.35, 0.293) == (72, 96)
    assert raw.shape == (60, 80)
    served = predictor.predict(image, cset, 0.35)
    np.testing.assert_array_equal(predictor.finish(raw, predictor.residual), served)
    plain = predictor.finish(raw, None)
    assert float(np.abs(plain - served).max()) > 1e-4  # the correction did something


def test_size_check_is_at_the_model_scale(tiny_model: Path) -> None:
    predictor = Predictor.open(tiny_model, 1)
    h, w = rescale.model_shape((48, 64), 0.1465, 0.293)
    assert (h, w) == (24, 32)
    predictor.check_size((48, 64), 0.1465, max_pixels=h * w)  # exactly at the limit: fine
    with pytest.raises(InvalidInput) as info:
        predictor.check_size((48, 64), 0.1465, max_pixels=h * w - 1)
    assert info.value.errors[0].field == "pixel_size_um"
    assert "32x24 at the model's pixel size" in info.value.errors[0].reason
