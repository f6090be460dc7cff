"""Engine: methods, network path with a tiny ONNX model, resampling, admission, model checks."""

from __future__ import annotations

import threading
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from celldepth.admission import Admission
from celldepth.core import baselines, preprocess, rescale, residual
from celldepth.core.dataset import DEFAULT_PIXEL_SIZE_UM
from celldepth.core.errors import InvalidInput, ModelError, NotReady, Overloaded
from celldepth.engine import CompleteRequest, Engine, PlanRequest
from tests.service.conftest import (
    CONTACTS,
    cell_scene,
    contacts_json,
    make_image,
    make_settings,
    png,
    write_tiny_model,
)


def test_delaunay_matches_core_fill(engine_factory: Callable[..., Engine]) -> None:
    engine = engine_factory()
    image = make_image()
    result = engine.complete(
        CompleteRequest(png(image), contacts_json(), method="delaunay"), engine.model
    )
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in CONTACTS])
    expected = baselines.fill(
        "delaunay", pts, image.shape, image, pixel_size_um=DEFAULT_PIXEL_SIZE_UM
    )
    assert result.depth.dtype == np.float32 and result.depth.shape == image.shape
    np.testing.assert_allclose(result.depth, expected, atol=1e-5)
    assert result.contacts_used == 4 and result.method == "delaunay"
    assert {"decode", "validate", "fill"} <= set(result.timings_ms)


def test_ellipse_segments_cells_at_the_request_pixel_size(
    engine_factory: Callable[..., Engine],
) -> None:
    """The same pixels are smaller cells at 0.15 µm/px than at 0.6 µm/px: each answer is the
    core fill at the request's own scale, so the two differ."""
    engine = engine_factory()
    image, items = cell_scene()
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in items])
    maps = {}
    for px in (0.15, 0.6):
        req = CompleteRequest(png(image), contacts_json(items), method="ellipse", pixel_size_um=px)
        result = engine.complete(req, engine.model)
        expected = baselines.fill("ellipse", pts, image.shape, image, pixel_size_um=px)
        np.testing.assert_allclose(result.depth, expected, atol=1e-6)
        assert result.pixel_size_um == px
        maps[px] = result.depth
    assert not np.allclose(maps[0.15], maps[0.6])


def test_network_without_model_is_not_ready(engine_factory: Callable[..., Engine]) -> None:
    engine = engine_factory()
    assert engine.model.methods() == ["auto", *baselines.FILLS]
    request = CompleteRequest(png(make_image()), contacts_json(), method="network")
    with pytest.raises(NotReady, match="no network model"):
        engine.complete(request, engine.model)
    answer = engine.complete(CompleteRequest(png(make_image()), contacts_json()), engine.model)
    assert answer.method == "delaunay"  # auto without the network: the fills, Delaunay first


def test_network_runs_the_model_on_padded_inputs(
    engine_factory: Callable[..., Engine], tiny_model: Path
) -> None:
    engine = engine_factory(model=tiny_model)
    assert engine.model.network_available and engine.model.card is not None
    assert engine.model.card.name == "tiny-test" and engine.model.card.pad_multiple == 32
    image = make_image()
    result = engine.complete(
        CompleteRequest(png(image), contacts_json(), pixel_size_um=0.293), engine.model
    )
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in CONTACTS])
    x = preprocess.network_inputs(image, pts, 0.5, 0.293)
    expected = np.maximum(x["fill"] + x["weight"] * (x["sparse"] - x["fill"]), 0)[0, 0]
    np.testing.assert_allclose(result.depth, expected, atol=1e-4)
    assert result.model["name"] == "tiny-test" and len(result.model["sha256"]) == 64
    assert {"augment", "infer", "restore"} <= set(result.timings_ms)


def test_network_applies_the_models_residual_correction(
    engine_factory: Callable[..., Engine], tmp_path: Path
) -> None:
    params = {"ring_inner_px": 2.0, "ring_outer_px": 4.0, "sigma_px": 3.0, "clip_um": 0.5}
    plain = engine_factory(model=write_tiny_model(tmp_path / "plain.onnx"))
    post = engine_factory(
        model=write_tiny_model(
            tmp_path / "post.onnx", extra_meta={"postprocess": {"residual_correction": params}}
        )
    )
    assert plain.model.card is not None and plain.model.card.residual is None
    assert post.model.card is not None
    assert post.model.card.residual == residual.ResidualCorrection(**params)
    image = make_image()
    req = CompleteRequest(png(image), contacts_json(), pixel_size_um=0.293)
    before, after = plain.complete(req, plain.model), post.complete(req, post.model)
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in CONTACTS])
    x = preprocess.network_inputs(image, pts, 0.5, 0.293)
    expected = residual.correct(
        before.depth, pts, x["sparse"], x["weight"], post.model.card.residual
    )
    np.testing.assert_allclose(after.depth, expected, atol=1e-5)
    assert "correct" in after.timings_ms and "correct" not in before.timings_ms


def test_malformed_postprocess_metadata_fails_at_load(tmp_path: Path) -> None:
    bad = {"postprocess": {"residual_correction": {"sigma_px": -1}}}
    path = write_tiny_model(tmp_path / "bad.onnx", extra_meta=bad)
    engine = Engine(make_settings(model=path))
    with pytest.raises(ModelError, match=r"postprocess.*sigma_px"):
        engine.load()


def test_other_pixel_size_resamples_and_returns_input_grid(
    engine_factory: Callable[..., Engine], tiny_model: Path
) -> None:
    engine = engine_factory(model=tiny_model)
    image = make_image(96, 128)
    items = [{**c, "x": c["x"] * 2, "y": c["y"] * 2} for c in CONTACTS]
    result = engine.complete(
        CompleteRequest(png(image), contacts_json(items), pixel_size_um=0.1465), engine.model
    )
    assert result.depth.shape == (96, 128)
    assert result.pixel_size_um == pytest.approx(0.1465)
    assert float(result.depth.min()) >= 0.0 and float(result.depth.max()) <= 4.0 + 1e-3


def test_oversize_at_the_model_scale_is_refused_before_resampling(
    engine_factory: Callable[..., Engine], tiny_model: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A 48×64 PNG at 10 µm/px is 1638×2184 px at the model's 0.293 µm/px: refused naming
    pixel_size_um, and no resampled frame is ever allocated."""
    engine = engine_factory(model=tiny_model, max_pixels=1_000_000)

    def no_resize(*args: object, **kwargs: object) -> None:
        raise AssertionError("the image was resampled before the size check")

    monkeypatch.setattr(rescale.cv2, "resize", no_resize)
    tracemalloc.start()
    try:
        with pytest.raises(InvalidInput) as info:
            engine.complete(CompleteRequest(png(make_image()), contacts_json(), 10.0), engine.model)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    (error,) = info.value.errors
    assert error.field == "pixel_size_um" and "2184x1638" in error.reason
    assert peak < 1_000_000  # bytes: the 1638×2184 uint8 frame alone would be 3.6 MB


@pytest.mark.parametrize("method", ["magic", "network2"])
def test_unknown_method_names_the_field(engine_factory: Callable[..., Engine], method: str) -> None:
    engine = engine_factory()
    req = CompleteRequest(png(make_image()), contacts_json(), method=method)
    with pytest.raises(InvalidInput) as info:
        engine.complete(req, engine.model)
    assert info.value.errors[0].field == "method"


@pytest.mark.parametrize("field", ["method", "tta", "strategy", "pixel_size_um"])
def test_errors_quote_at_most_40_characters_of_a_value(
    engine_factory: Callable[..., Engine], field: str
) -> None:
    engine = engine_factory()
    long = "x" * 5000
    with pytest.raises(InvalidInput) as info:
        if field == "strategy":
            engine.plan(PlanRequest(png(make_image()), 5, long), engine.model)
        elif field == "pixel_size_um":
            engine.complete(CompleteRequest(png(make_image()), contacts_json(), long), engine.model)  # type: ignore[arg-type]
        else:
            engine.complete(
                CompleteRequest(png(make_image()), contacts_json(), **{field: long}), engine.model
            )
    assert info.value.errors[0].field == field
    assert len(str(info.value)) < 200 and long[:40] not in str(info.value)


@pytest.mark.parametrize("px", [0.0, -1.0, float("nan"), 1e6])
def test_bad_pixel_size(engine_factory: Callable[..., Engine], px: float) -> None:
    engine = engine_factory()
    with pytest.raises(InvalidInput) as info:
        engine.complete(
            CompleteRequest(png(make_image()), contacts_json(), px, "delaunay"), engine.model
        )
    assert info.value.errors[0].field == "pixel_size_um"


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("count", 10**5000),  # an int Python cannot even print
        ("count", 2.5),
        ("count", True),
        ("seed", -1),
        ("seed", 2**63),
        ("seed", 1.5),
        ("pixel_size_um", 10**400),  # beyond float range
        ("pixel_size_um", True),
        ("tip_diameter_um", float("nan")),
        ("tip_diameter_um", -(10**5000)),
        ("tip_diameter_um", 0.0),
    ],
    ids=lambda v: str(v)[:12] if not isinstance(v, int) or abs(v) < 10**20 else "huge",
)
def test_plan_numbers_are_checked_for_every_caller(
    engine_factory: Callable[..., Engine], field: str, value: object
) -> None:
    """The engine's own checks: an in-process caller gets the transports' field errors."""
    req = PlanRequest(png(make_image()), 5, "uniform")
    setattr(req, field, value)
    engine = engine_factory()
    with pytest.raises(InvalidInput) as info:
        engine.plan(req, engine.model)
    assert info.value.errors[0].field == field and len(str(info.value)) < 200


def test_plan_returns_targets_inside_the_image(engine_factory: Callable[..., Engine]) -> None:
    engine = engine_factory()
    result = engine.plan(PlanRequest(png(make_image(96, 128)), 20, "uniform"), engine.model)
    assert 0 < len(result.targets) <= 20
    assert all(0 <= t.x < 128 and 0 <= t.y < 96 for t in result.targets)
    with pytest.raises(InvalidInput):
        engine.plan(PlanRequest(png(make_image()), 20, "spiral"), engine.model)


def test_submit_refuses_before_warm_up_and_when_full() -> None:
    engine = Engine(make_settings(queue_size=1))
    with pytest.raises(NotReady):
        engine.submit(lambda _req, _model: 1, None)
    engine.warm_up()
    gate = threading.Event()
    first = engine.submit(lambda timeout, _model: gate.wait(timeout), 10)
    with pytest.raises(Overloaded) as info:
        engine.submit(lambda _req, _model: 1, None)
    assert info.value.retry_after_s == pytest.approx(1.0)
    gate.set()
    assert first.result(5) is True
    assert engine.shutdown(5.0)
    with pytest.raises(NotReady):
        engine.submit(lambda _req, _model: 1, None)


def test_admission_close_and_wait_idle() -> None:
    gate = Admission(2)
    a, b = gate.try_acquire(), gate.try_acquire()
    with pytest.raises(Overloaded):
        gate.try_acquire()
    a.release()
    a.release()  # idempotent
    assert gate.inflight == 1
    gate.close()
    with pytest.raises(NotReady):
        gate.try_acquire()
    assert not gate.wait_idle(0.01)
    b.release()
    assert gate.wait_idle(0.01)


def test_model_without_fill_input_is_refused(tmp_path: Path) -> None:
    path = write_tiny_model(tmp_path / "bad.onnx", drop_input="fill")
    engine = Engine(make_settings(model=path))
    with pytest.raises(ModelError, match="fill"):
        engine.load()


def test_not_an_onnx_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "junk.onnx"
    path.write_bytes(b"not onnx at all")
    with pytest.raises(ModelError, match="cannot load"):
        Engine(make_settings(model=path)).load()


def test_model_with_wrong_output_shape_fails_warm_up(tmp_path: Path) -> None:
    path = write_tiny_model(tmp_path / "t.onnx", transpose=True)
    engine = Engine(make_settings(model=path))
    engine.load()
    with pytest.raises(ModelError, match="warm-up"):
        engine.warm_up()
    assert not engine.ready


def test_the_served_model_is_passed_explicitly() -> None:
    """complete and plan take the request's model as an argument; no thread-local state
    decides which model a request uses."""
    import inspect

    from celldepth import served

    for fn in (Engine.complete, Engine.plan):
        params = list(inspect.signature(fn).parameters)
        assert params[1:] == ["req", "model"], (fn.__name__, params)
    assert "threading.local" not in inspect.getsource(served)
