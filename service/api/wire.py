"""Engine results on the wire: the one map of celldepth.engine_types' CompleteResult and
PlanResult to the REST JSON body (celldepth.api.rest.schemas), the headers of every /v1/complete
answer and the gRPC messages (celldepth.v1.CompleteResponse, PlanResponse). The REST routes and
the gRPC servicer only call these; the SDK reads them back in one place too
(celldepth.client.types.DepthResult.from_rest / from_grpc).

Maps travel as little-endian float32, row-major (H, W) µm: raw bytes in gRPC, base64 in JSON.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from types import ModuleType
from typing import TYPE_CHECKING, Any, Final

from celldepth.api.rest.schemas import (
    CompleteResponse,
    ModelRef,
    PlanResponse,
    SelfCheckOut,
    TargetOut,
    WarningOut,
)
from celldepth.core.depthio import encode_f32, encode_f32_b64
from celldepth.core.selfcheck import STATUSES, SelfCheck
from celldepth.core.warnings import to_header
from celldepth.engine_types import CompleteResult, PlanResult

if TYPE_CHECKING:
    from celldepth.api.grpc._gen import celldepth_pb2

UNITS: Final = "um"
DTYPE: Final = "float32"


def _rounded(timings_ms: dict[str, float]) -> dict[str, float]:
    """Stage times for JSON, to the microsecond."""
    return {k: round(v, 3) for k, v in timings_ms.items()}


# -- POST /v1/complete ---------------------------------------------------------------------
def complete_to_rest(r: CompleteResult) -> dict[str, Any]:
    """The JSON body of a /v1/complete answer (schemas.CompleteResponse, dumped)."""
    h, w = r.depth.shape
    return CompleteResponse(
        width=w,
        height=h,
        units=UNITS,
        dtype=DTYPE,
        depth_b64=encode_f32_b64(r.depth),
        model=ModelRef(**r.model),
        method=r.method,
        pixel_size_um=r.pixel_size_um,
        contacts_used=r.contacts_used,
        contacts_merged=r.contacts_merged,
        request_id=r.request_id,
        timings_ms=_rounded(r.timings_ms),
        tta=r.tta,
        warnings=[WarningOut(code=w.code, message=w.message) for w in r.warnings],
        uncertainty_b64=None if r.uncertainty is None else encode_f32_b64(r.uncertainty),
        uncertainty_source=r.uncertainty_source,
        expected_mae_um=r.expected_mae_um,
        heldout_mae_um=r.heldout_mae_um,
        heldout_mae_ci_um=None if r.heldout_mae_ci_um is None else list(r.heldout_mae_ci_um),
        self_check=SelfCheckOut(**asdict(r.self_check)),
    ).model_dump()


def _number(value: float | None) -> str | None:
    return None if value is None else f"{value:.6g}"


def _interval(r: CompleteResult) -> str | None:
    ci = r.heldout_mae_ci_um
    return None if ci is None else f"{ci[0]:.6g},{ci[1]:.6g}"


def _candidates(r: CompleteResult) -> str | None:
    pairs = r.self_check.candidates.items()
    return ", ".join(f"{name}={mae:.6g}" for name, mae in pairs) if pairs else None


HEADERS: dict[str, Callable[[CompleteResult], str | None]] = {
    "Server-Timing": lambda r: ", ".join(f"{k};dur={v:.2f}" for k, v in r.timings_ms.items()),
    "X-Method": lambda r: r.method,
    "X-Model-Version": lambda r: r.model["version"],  # the model this request was pinned to
    "X-Contacts-Used": lambda r: str(r.contacts_used),
    "X-Depth-Shape": lambda r: "{},{}".format(*r.depth.shape),
    "X-TTA": lambda r: r.tta,
    "X-Pixel-Size-Um": lambda r: repr(float(r.pixel_size_um)),
    "X-Warnings": lambda r: ", ".join(w.code for w in r.warnings) if r.warnings else None,
    "X-Warning-Messages": lambda r: to_header(r.warnings) if r.warnings else None,
    "X-Uncertainty-Source": lambda r: r.uncertainty_source,
    "X-Expected-MAE-Um": lambda r: _number(r.expected_mae_um),
    "X-Heldout-MAE-Um": lambda r: _number(r.heldout_mae_um),
    "X-Heldout-MAE-CI-Um": _interval,
    "X-Heldout-Candidates": _candidates,
    "X-Self-Check": lambda r: r.self_check.status,
}
"""The headers of every /v1/complete answer (binary and JSON): name -> its value (None: the
header is left out). CORS exposes them all (celldepth.api.rest.origin)."""

HEADER_DOCS: dict[str, dict[str, Any]] = {
    "X-Pixel-Size-Um": {
        "description": "the pixel size used, µm per pixel (the request's or the model's)",
        "schema": {"type": "string", "examples": ["0.293"]},
    },
    "X-Warnings": {
        "description": "comma-separated warning codes (as the JSON answer's warnings); absent "
        "when there are none",
        "schema": {"type": "string", "examples": ["contacts_look_like_um, pixel_size_default"]},
    },
    "X-Warning-Messages": {
        "description": "the warnings themselves, for answers without JSON: code=message per "
        "warning, joined by ', ', each message percent-encoded UTF-8 ('%', ',' and all but "
        "printable ASCII as %XX; decode with urllib.parse.unquote or decodeURIComponent); "
        "absent when there are none",
        "schema": {
            "type": "string",
            "examples": [
                "pixel_size_default=pixel_size_um not given: the default 0.293 %C2%B5m/px"
            ],
        },
    },
    "X-Expected-MAE-Um": {
        "description": "expected_mae_um, µm; absent without it (no self-check and no σ) and "
        "when a warning doubts the input (contacts_look_like_um)",
        "schema": {"type": "string", "examples": ["0.213"]},
    },
    "X-Heldout-MAE-Um": {
        "description": "heldout_mae_um, µm: the map's error measured on its own held-out "
        "contacts; absent unless the self-check measured it (X-Self-Check: measured)",
        "schema": {"type": "string", "examples": ["0.231"]},
    },
    "X-Heldout-MAE-CI-Um": {
        "description": "heldout_mae_ci_um: its 95 % interval, low,high in µm; absent with it",
        "schema": {"type": "string", "examples": ["0.198,0.268"]},
    },
    "X-Heldout-Candidates": {
        "description": "self_check.candidates: method=held-out MAE (µm) of each method compared, "
        "joined by ', '; absent unless measured",
        "schema": {"type": "string", "examples": ["network=0.231, delaunay=0.342"]},
    },
    "X-Self-Check": {
        "description": "self_check.status: measured, withheld, skipped or off",
        "schema": {"type": "string", "enum": list(STATUSES)},
    },
}
"""The OpenAPI description of those of :data:`HEADERS` a client reads the answer's facts from."""


def complete_headers(r: CompleteResult) -> dict[str, str]:
    """The :data:`HEADERS` of ``r`` that have a value."""
    values = {name: value_of(r) for name, value_of in HEADERS.items()}
    return {name: value for name, value in values.items() if value is not None}


def complete_to_grpc(r: CompleteResult, pb2: ModuleType) -> celldepth_pb2.CompleteResponse:
    """``r`` as a celldepth.v1.CompleteResponse (``pb2``: the generated module,
    celldepth.api.grpc.build.load())."""
    h, w = r.depth.shape
    return pb2.CompleteResponse(
        width=w,
        height=h,
        units=UNITS,
        dtype=DTYPE,
        depth=encode_f32(r.depth),
        model=pb2.ModelRef(**r.model),
        method=r.method,
        pixel_size_um=r.pixel_size_um,
        contacts_used=r.contacts_used,
        contacts_merged=r.contacts_merged,
        request_id=r.request_id,
        timings_ms=r.timings_ms,
        tta=r.tta,
        warnings=[pb2.Warning(code=w.code, message=w.message) for w in r.warnings],
        uncertainty=b"" if r.uncertainty is None else encode_f32(r.uncertainty),
        uncertainty_source=r.uncertainty_source,
        expected_mae_um=r.expected_mae_um,
        heldout_mae_um=r.heldout_mae_um,
        heldout_mae_ci_um=[] if r.heldout_mae_ci_um is None else list(r.heldout_mae_ci_um),
        self_check=_self_check_to_grpc(r.self_check, pb2),
    )


def _self_check_to_grpc(c: SelfCheck, pb2: ModuleType) -> celldepth_pb2.SelfCheck:
    msg = pb2.SelfCheck(
        status=c.status,
        reason=c.reason or "",
        folds=c.folds,
        contacts_scored=c.contacts_scored,
        block_px=c.block_px,
        candidates=c.candidates,
        chosen_by=c.chosen_by,
    )
    for name in ("distance_factor", "raw_mae_um", "sigma_scale"):
        value = getattr(c, name)
        if value is not None:
            setattr(msg, name, value)
    return msg


# -- POST /v1/plan -------------------------------------------------------------------------
def plan_to_rest(r: PlanResult) -> PlanResponse:
    """The JSON answer of /v1/plan (integer pixel targets)."""
    targets = [TargetOut(x=int(t.x), y=int(t.y), region=int(t.region)) for t in r.targets]
    return PlanResponse(
        targets=targets,
        count=len(targets),
        strategy=r.strategy,
        request_id=r.request_id,
        timings_ms=_rounded(r.timings_ms),
        expected_mae_um=r.expected_mae_um,
    )


def plan_to_grpc(r: PlanResult, pb2: ModuleType) -> celldepth_pb2.PlanResponse:
    """``r`` as a celldepth.v1.PlanResponse (``pb2`` as for :func:`complete_to_grpc`)."""
    return pb2.PlanResponse(
        targets=[pb2.Target(x=int(t.x), y=int(t.y), region=int(t.region)) for t in r.targets],
        strategy=r.strategy,
        request_id=r.request_id,
        timings_ms=r.timings_ms,
        expected_mae_um=r.expected_mae_um,
    )
