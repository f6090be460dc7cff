"""Every field of an engine result reaches each wire (celldepth.api.wire: the REST JSON, the
answers' headers, the gRPC message) and comes back in the SDK (celldepth.client.types.DepthResult).
The checks run over ``dataclasses.fields``, so a field added to CompleteResult or PlanResult
without its mapping fails here (first in the sample tables, then on the wire)."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np
import pytest

from celldepth.api import wire
from celldepth.api.grpc.build import load
from celldepth.api.rest.origin import EXPOSED
from celldepth.api.rest.schemas import CompleteResponse, PlanResponse
from celldepth.client.rest import warnings_from_headers
from celldepth.client.types import DepthResult
from celldepth.core.planner import Target
from celldepth.core.selfcheck import SelfCheck
from celldepth.core.warnings import RequestWarning
from celldepth.engine_types import CompleteResult, PlanResult

pb2, _ = load()
DEPTH = (np.arange(12, dtype=np.float32).reshape(3, 4) - 2.5) / 8
# one value per field, none its default; floats exact in float32 and at 2 decimals
SAMPLE: dict[str, Any] = {
    "depth": DEPTH,
    "method": "nearest",
    "contacts_used": 7,
    "contacts_merged": 2,
    "pixel_size_um": 0.1465,
    "model": {"name": "tiny", "version": "1.2.3", "sha256": "ab" * 32},
    "request_id": "rig-3.run:7_a",
    "timings_ms": {"decode": 1.25, "fill": 3.5},
    "tta": "flip4",
    "warnings": [
        RequestWarning("contacts_clustered", "all contacts within 5%, of the frame (µm)"),
        RequestWarning("pixel_size_default", "pixel_size_um not given"),
    ],
    "uncertainty": np.abs(DEPTH) + 0.125,
    "uncertainty_source": "ensemble-spread",
    "expected_mae_um": 0.25,
    "heldout_mae_um": 0.375,
    "heldout_mae_ci_um": (0.3125, 0.4375),
    "self_check": SelfCheck(
        "measured", None, 5, 7, 2, 0.75, 0.5, {"network": 0.375, "nearest": 0.625}, "auto", 1.25
    ),
}
# field -> (header, its value read back), or None: the field travels in the body only
HEADER_OF: dict[str, tuple[str, Any] | None] = {
    "depth": ("X-Depth-Shape", lambda v: tuple(int(n) for n in v.split(","))),
    "method": ("X-Method", str),
    "contacts_used": ("X-Contacts-Used", int),
    "contacts_merged": None,
    "pixel_size_um": ("X-Pixel-Size-Um", float),
    "model": ("X-Model-Version", lambda v: {**SAMPLE["model"], "version": v}),
    "request_id": None,  # X-Request-ID: every answer's, set by the request middleware
    "timings_ms": ("Server-Timing", lambda v: _server_timing(v)),
    "tta": ("X-TTA", str),
    "warnings": ("X-Warning-Messages", lambda v: warnings_from_headers({"x-warning-messages": v})),
    "uncertainty": None,  # binary answers: in the application/x-npz body
    "uncertainty_source": ("X-Uncertainty-Source", str),
    "expected_mae_um": ("X-Expected-MAE-Um", float),
    "heldout_mae_um": ("X-Heldout-MAE-Um", float),
    "heldout_mae_ci_um": ("X-Heldout-MAE-CI-Um", lambda v: tuple(map(float, v.split(",")))),
    # in the body; its status and candidates also in X-Self-Check, X-Heldout-Candidates
    # (tests/service/test_self_check_api.py)
    "self_check": None,
}
PLAN_SAMPLE: dict[str, Any] = {
    "targets": [Target(3, 4, 1), Target(10, 2, 0)],
    "strategy": "next",
    "request_id": "plan-1",
    "timings_ms": {"plan": 2.5},
    "expected_mae_um": 0.5,
}
NAMES = [f.name for f in dataclasses.fields(CompleteResult)]


def _server_timing(value: str) -> dict[str, float]:
    parts = (p.strip().split(";dur=") for p in value.split(","))
    return {name: float(ms) for name, ms in parts}


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        arrays = isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
        return arrays and a.dtype == b.dtype and np.array_equal(a, b)
    return bool(a == b)


def result(**changes: Any) -> CompleteResult:
    return CompleteResult(**{**SAMPLE, **changes})


@pytest.mark.parametrize(("cls", "sample"), [(CompleteResult, SAMPLE), (PlanResult, PLAN_SAMPLE)])
def test_the_samples_set_every_field_off_its_default(cls: type, sample: dict[str, Any]) -> None:
    assert list(sample) == [f.name for f in dataclasses.fields(cls)]
    for f in dataclasses.fields(cls):
        assert not _same(sample[f.name], _default(f)), f.name
    with pytest.raises(TypeError):
        cls(*sample.values())  # keywords only


def test_the_sdk_result_has_the_engine_results_fields() -> None:
    assert {f.name for f in dataclasses.fields(DepthResult)} == set(NAMES)
    positional: Any = DepthResult
    with pytest.raises(TypeError):
        positional(*SAMPLE.values())


def test_every_field_reaches_the_json_and_comes_back_in_the_sdk() -> None:
    body = json.loads(json.dumps(wire.complete_to_rest(result())))
    assert list(body) == list(CompleteResponse.model_fields)
    for name in NAMES:
        assert name in body or f"{name}_b64" in body, name
    back = DepthResult.from_rest(body)
    for name in NAMES:
        assert _same(getattr(back, name), SAMPLE[name]), name
    assert back.to_rest() == body  # the SDK writes the REST answer back as it came


def test_every_field_reaches_the_grpc_message_and_comes_back_in_the_sdk() -> None:
    sent = wire.complete_to_grpc(result(), pb2).SerializeToString()
    msg = pb2.CompleteResponse.FromString(sent)
    assert set(NAMES) <= {f.name for f, _ in msg.ListFields()}
    back = DepthResult.from_grpc(msg)
    for name in NAMES:
        assert _same(getattr(back, name), SAMPLE[name]), name


def test_the_headers_carry_every_field_they_can() -> None:
    assert list(HEADER_OF) == NAMES
    headers = wire.complete_headers(result())
    assert list(headers) == list(wire.HEADERS)  # all of them, with warnings and σ
    for name, entry in HEADER_OF.items():
        if entry is not None:
            header, read = entry
            value = read(headers[header])
            want = SAMPLE[name].shape if name == "depth" else SAMPLE[name]
            assert _same(value, want), name
    assert headers["X-Warnings"] == "contacts_clustered, pixel_size_default"
    exposed = {h.strip() for h in EXPOSED.decode().split(",")}
    assert set(headers) | {"X-Request-ID", "Retry-After"} == exposed


def test_absent_values_stay_absent_on_every_wire() -> None:
    r = result(
        warnings=[],
        uncertainty=None,
        uncertainty_source="none",
        expected_mae_um=None,
        heldout_mae_um=None,
        heldout_mae_ci_um=None,
        self_check=SelfCheck("off"),
    )
    headers = wire.complete_headers(r)
    absent = {"X-Warnings", "X-Warning-Messages", "X-Expected-MAE-Um", "X-Heldout-MAE-Um"}
    assert not (absent | {"X-Heldout-MAE-CI-Um", "X-Heldout-Candidates"}) & set(headers)
    assert headers["X-Self-Check"] == "off"
    body = wire.complete_to_rest(r)
    assert body["uncertainty_b64"] is None and body["expected_mae_um"] is None
    assert body["heldout_mae_um"] is None and body["heldout_mae_ci_um"] is None
    msg = pb2.CompleteResponse.FromString(wire.complete_to_grpc(r, pb2).SerializeToString())
    assert msg.uncertainty == b"" and not msg.HasField("expected_mae_um")
    assert not msg.HasField("heldout_mae_um") and list(msg.heldout_mae_ci_um) == []
    for back in (DepthResult.from_rest(body), DepthResult.from_grpc(msg)):
        assert back.uncertainty is None and back.expected_mae_um is None and back.warnings == []
        assert back.uncertainty_source == "none"
        assert back.heldout_mae_um is None and back.heldout_mae_ci_um is None
        assert back.self_check == SelfCheck("off")


def test_every_plan_field_reaches_the_json_and_the_grpc_message() -> None:
    r = PlanResult(**PLAN_SAMPLE)
    names = [f.name for f in dataclasses.fields(PlanResult)]
    body = wire.plan_to_rest(r).model_dump()
    assert list(body) == list(PlanResponse.model_fields) and body["count"] == 2
    msg = pb2.PlanResponse.FromString(wire.plan_to_grpc(r, pb2).SerializeToString())
    assert set(names) <= {f.name for f, _ in msg.ListFields()}
    targets = [{"x": t.x, "y": t.y, "region": t.region} for t in PLAN_SAMPLE["targets"]]
    assert body["targets"] == targets
    assert [{"x": t.x, "y": t.y, "region": t.region} for t in msg.targets] == targets
    for name in names[1:]:
        assert _same(body[name], PLAN_SAMPLE[name]), name
        value = getattr(msg, name)
        assert _same(dict(value) if name == "timings_ms" else value, PLAN_SAMPLE[name]), name
