"""Engine: the test-time symmetry ensemble (model metadata ``tta``, setting ``tta``).

A tiny ONNX model that is *not* mirror-symmetric (each pixel takes its right neighbour's fill)
makes every pass differ, so a wrong inverse transform or a missing pass changes the answer.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from celldepth.core import preprocess
from celldepth.core.errors import ModelError
from celldepth.engine import CompleteRequest, Engine
from tests.service.conftest import CONTACTS, contacts_json, make_image, make_settings, png

H, W = 64, 96  # multiples of 32: no padding, so the expected maps need no pad rule


def write_shift_model(path: Path, tta: str | None) -> Path:
    """depth = fill shifted one column left (pixel j reads fill[j + 1], 0 past the edge)."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    inputs = [
        helper.make_tensor_value_info(n, TensorProto.FLOAT, [1, 1, "H", "W"])
        for n in ("image", "sparse", "weight", "fill")
    ]
    output = helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, 1, "H", "W"])
    kernel = np.zeros((1, 1, 3, 3), np.float32)
    kernel[0, 0, 1, 2] = 1.0
    nodes = [helper.make_node("Conv", ["fill", "k"], ["depth"], pads=[1, 1, 1, 1])]
    graph = helper.make_graph(
        nodes, "shift", inputs, [output], [numpy_helper.from_array(kernel, "k")]
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    meta = {"name": "shift", "version": "0", "pixel_size_um": 0.293, "tip_diameter_um": 0.5}
    if tta is not None:
        meta["tta"] = tta
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, json.dumps(value)
    onnx.save(model, str(path))
    return path


def _fill(image: np.ndarray) -> np.ndarray:
    pts = np.array([[c["x"], c["y"], c["height_um"]] for c in CONTACTS])
    return preprocess.network_inputs(image, pts, 0.5, 0.293)["fill"][0, 0].astype(np.float64)


def _neighbour(fill: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """fill[i + dy, j + dx], 0 outside the frame."""
    out = np.zeros_like(fill)
    h, w = fill.shape
    ys, xs = slice(max(0, -dy), min(h, h - dy)), slice(max(0, -dx), min(w, w - dx))
    yt, xt = slice(max(0, dy), min(h, h + dy)), slice(max(0, dx), min(w, w + dx))
    out[ys, xs] = fill[yt, xt]
    return out


def _expected(fill: np.ndarray, mode: str) -> np.ndarray:
    right, left = _neighbour(fill, 0, 1), _neighbour(fill, 0, -1)
    if mode == "none":
        return right
    if mode in ("hflip", "flip4"):  # up-down flips leave a horizontal shift as it is
        return (right + left) / 2
    down, up = _neighbour(fill, 1, 0), _neighbour(fill, -1, 0)
    return (right + left + down + up) / 4  # d4: transposed passes shift along the columns


@pytest.mark.parametrize("mode", ["none", "hflip", "flip4", "d4"])
def test_engine_averages_the_models_symmetry_passes(
    engine_factory: Callable[..., Engine], tmp_path: Path, mode: str
) -> None:
    engine = engine_factory(model=write_shift_model(tmp_path / "m.onnx", mode))
    assert (
        engine.model.card is not None and engine.model.card.tta == mode and engine.model.tta == mode
    )
    image = make_image(H, W)
    result = engine.complete(
        CompleteRequest(png(image), contacts_json(), pixel_size_um=0.293), engine.model
    )
    np.testing.assert_allclose(result.depth, _expected(_fill(image), mode), atol=1e-4)


def test_setting_overrides_the_models_mode(
    engine_factory: Callable[..., Engine], tmp_path: Path
) -> None:
    path = write_shift_model(tmp_path / "m.onnx", "flip4")
    engine = engine_factory(model=path, tta="none")
    assert (
        engine.model.card is not None
        and engine.model.card.tta == "flip4"
        and engine.model.tta == "none"
    )
    image = make_image(H, W)
    result = engine.complete(
        CompleteRequest(png(image), contacts_json(), pixel_size_um=0.293), engine.model
    )
    np.testing.assert_allclose(result.depth, _expected(_fill(image), "none"), atol=1e-4)


def test_model_without_tta_runs_one_pass(tmp_path: Path) -> None:
    engine = Engine(make_settings(model=write_shift_model(tmp_path / "m.onnx", None)))
    engine.load()
    assert (
        engine.model.card is not None
        and engine.model.card.tta == "none"
        and engine.model.tta == "none"
    )


def test_unknown_tta_metadata_fails_at_load(tmp_path: Path) -> None:
    engine = Engine(make_settings(model=write_shift_model(tmp_path / "m.onnx", "rot45")))
    with pytest.raises(ModelError, match=r"'tta'.*rot45"):
        engine.load()


def test_unknown_tta_setting_is_refused() -> None:
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="tta"):
        make_settings(tta="rot45")


def test_request_chooses_the_ensemble_over_both_transports(
    live_factory: Callable[..., Any], tmp_path: Path
) -> None:
    from celldepth.client import DepthClient, InvalidInput

    live = live_factory(model=write_shift_model(tmp_path / "m.onnx", "flip4"))
    image = make_image(H, W)
    fill = _fill(image)
    for client in (
        DepthClient(live.http_url, transport="rest"),
        DepthClient(live.grpc_target, transport="grpc"),
    ):
        with client:
            client.wait_until_ready(10)
            assert client.model()["default_tta"] == "flip4"
            default = client.complete(image, CONTACTS, pixel_size_um=0.293)
            assert default.tta == "flip4"
            np.testing.assert_allclose(default.depth, _expected(fill, "flip4"), atol=1e-4)
            for mode in ("none", "d4"):
                got = client.complete(image, CONTACTS, pixel_size_um=0.293, tta=mode)
                assert got.tta == mode
                np.testing.assert_allclose(got.depth, _expected(fill, mode), atol=1e-4)
            classical = client.complete(image, CONTACTS, method="delaunay", tta="d4")
            assert classical.tta == "none"  # the ensemble is the network's only
            with pytest.raises(InvalidInput) as err:
                client.complete(image, CONTACTS, tta="rot45")
            assert [e.field for e in err.value.errors] == ["tta"]
    assert live.engine.ready  # bad input left the server up


def test_rest_json_body_tta_is_validated(rest: Callable[..., Any], tmp_path: Path) -> None:
    import base64

    client = rest(model=write_shift_model(tmp_path / "m.onnx", None))
    body = {
        "image_b64": base64.b64encode(png(make_image(H, W))).decode(),
        "contacts": CONTACTS,
        "tta": "hflip",
    }
    ok = client.post("/v1/complete", json=body, headers={"Accept": "application/json"})
    assert ok.status_code == 200 and ok.json()["tta"] == "hflip"
    assert ok.headers["X-TTA"] == "hflip"
    bad = client.post("/v1/complete", json={**body, "tta": "rot45"})
    assert bad.status_code == 422
    assert any("tta" in str(e.get("field", "")) for e in bad.json()["errors"])
    assert client.get("/v1/model").json()["default_tta"] == "none"
