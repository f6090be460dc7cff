"""Pydantic shapes of the REST answers and JSON requests (also the OpenAPI components)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    SkipValidation,
    WithJsonSchema,
)

from celldepth.core import selfcheck, symmetry, uncertainty
from celldepth.core.fields import RANGES, integral
from celldepth.engine_inputs import METHODS, STRATEGIES


def one_of(names: Iterable[str]) -> WithJsonSchema:
    """The JSON Schema of a name field: a string, one of ``names`` (a registry's; the engine
    checks the value, as for the other transports)."""
    return WithJsonSchema({"enum": list(names), "type": "string"})


Method = Annotated[str, one_of(METHODS)]
Strategy = Annotated[str, one_of(STRATEGIES)]  # next: needs contacts + network
TTA = Annotated[str, one_of(symmetry.MODES)]
NOT_ONE: dict[str, Any] = {"not": {"const": 1}}  # folds: 0 or 2-10 (one fold holds all out)
FOLDS_DOC = (
    "self-check folds: the contacts are split into this many spatially blocked folds, each held "
    "out once (0: no self-check, the answer as without one); 1 is refused; default 5"
)


class FieldErrorOut(BaseModel):
    """One problem with one input field (RFC 9457 extension member)."""

    field: str = Field(examples=["contacts.height_um"])
    index: int | None = Field(None, description="position in a list field (contact, CSV row)")
    reason: str = Field(examples=["is NaN"])


class Problem(BaseModel):
    """RFC 9457 problem details, served as application/problem+json."""

    type: str = Field(examples=["urn:celldepth:problem:invalid-input"])
    title: str
    status: int
    detail: str
    instance: str = Field(examples=["urn:celldepth:request:3f2a…"])
    request_id: str
    errors: list[FieldErrorOut] = Field(default_factory=list)


class ModelRef(BaseModel):
    """Which model answered (name "none" when no network model is loaded)."""

    name: str
    version: str
    sha256: str


Integer = Annotated[int, BeforeValidator(integral)]
"""An integer field: JSON Schema's integer (300.0 counts), strict otherwise (no true, no "300")."""


def _exact_top(high: float, integer: bool) -> bool:
    """Whether ``maximum: high`` says what it means. JSON Schema validators compare numbers as
    doubles, so an integer bound a double cannot hold (seed's 2**63 - 1) would let 2**63 pass;
    such a bound is given as ``exclusiveMaximum: high + 1`` instead."""
    return not integer or float(high) == high


def integer_bounds(name: str) -> dict[str, int]:
    """JSON Schema bounds of an integer field of RANGES (a multipart form field's schema)."""
    low, high, _, integer = RANGES[name]
    top = {"maximum": high} if _exact_top(high, integer) else {"exclusiveMaximum": high + 1}
    return {"minimum": int(low), **{k: int(v) for k, v in top.items()}}


def _bounds(name: str, **extra: Any) -> Any:
    """Field() bounds of an integer field of RANGES, for an optional integer (the bounds sit
    inside the optional, before the integral check, so the schema states them)."""
    low, high, _, _ = RANGES[name]
    return Field(ge=int(low), le=int(high), json_schema_extra=extra or None)


def _ranged(name: str, default: float | None, **kwargs: Any) -> Any:
    """Field() of a number field bounded by the one table celldepth.core.fields.RANGES."""
    low, high, exclusive, integer = RANGES[name]
    top = {"le": high} if _exact_top(high, integer) else {"lt": high + 1}
    kwargs.update({**top, ("gt" if exclusive else "ge"): low})
    if not integer:
        kwargs["allow_inf_nan"] = False
    return Field(default, **kwargs)


class ContactIn(BaseModel):
    """One measured contact: pixel position (x = column, y = row) and height in µm.

    x, y, height_um: JSON numbers; kind: case-insensitive, absent/null/blank = unknown."""

    x: float
    y: float
    height_um: float
    kind: Literal["cell", "substrate", "unknown"] = "unknown"


# The JSON request models check types and ranges strictly (numbers must be JSON numbers, not
# true or "12": the rule of multipart and gRPC, celldepth.core.fields). Fields marked
# SkipValidation keep their documented schema but are checked by the core and the engine, as
# for the other transports: contacts (celldepth.core.contacts.from_objects), method, tta and
# strategy (the engine; celldepth.core.fields.name bounds their length first).
class CompleteJSONRequest(BaseModel):
    """application/json form of POST /v1/complete."""

    model_config = ConfigDict(strict=True)

    image_b64: str = Field(
        description="the encoded image file (PNG, TIFF, JPEG, BMP), base64 (RFC 4648; line "
        "breaks and spaces, as in RFC 2045 MIME wrapping, are ignored)"
    )
    contacts: SkipValidation[list[ContactIn] | str] = Field(
        description="a list of contacts, or the JSON/CSV text of one"
    )
    pixel_size_um: float | None = _ranged(
        "pixel_size_um", None, description="µm per pixel; default: the model's"
    )
    method: SkipValidation[Method | None] = Field(
        None, description="default: auto (chosen per request from its held-out contacts)"
    )
    tta: SkipValidation[TTA | None] = Field(
        None,
        description="test-time flip ensemble of method=network (1/2/4/8 passes); "
        "default: the server's (GET /v1/model default_tta)",
    )
    folds: Annotated[int, _bounds("folds", **NOT_ONE), BeforeValidator(integral)] | None = Field(
        None, description=FOLDS_DOC
    )


class WarningOut(BaseModel):
    """A likely mistake in a valid request (the map is still sent): celldepth.core.warnings."""

    code: str = Field(examples=["contacts_look_like_um", "contacts_clustered"])
    message: str


class SelfCheckOut(BaseModel):
    """How an answer checked itself against its own contacts (docs/uncertainty.md)."""

    status: str = Field(
        json_schema_extra={"enum": list(selfcheck.STATUSES)},
        description="measured; withheld (a warning doubts the input: the numbers are left out); "
        "skipped (too few contacts, warning self_check_skipped); off (folds=0)",
    )
    reason: str | None = Field(None, description="the warning code when withheld or skipped")
    folds: int = Field(0, description="folds the contacts were split into")
    contacts_scored: int = Field(0, description="contacts held out and scored (all of them)")
    block_px: int = Field(0, description="side (px) of the blocks the folds hold out whole")
    distance_factor: float | None = Field(
        None,
        description="mean(d_pix^0.5) / mean(d_contact^0.5): carries the held-out contacts' "
        "error to the pixels' distances from their nearest contact",
    )
    raw_mae_um: float | None = Field(
        None, description="plain mean |error| at the held-out contacts (µm)"
    )
    candidates: dict[str, float] = Field(
        default_factory=dict,
        description="held-out MAE (µm) of each method compared (method=auto), or of the method",
    )
    chosen_by: Literal["auto", "request"] = Field(
        "request", description="auto: method=auto chose the answer's method"
    )
    sigma_scale: float | None = Field(
        None, description="split-conformal factor applied to σ (90 % level); null without σ"
    )


class CompleteResponse(BaseModel):
    """Dense height map: ``depth_b64`` is little-endian float32, row-major, height × width, µm."""

    width: int
    height: int
    units: Literal["um"] = "um"
    dtype: Literal["float32"] = "float32"
    depth_b64: str
    model: ModelRef
    method: str
    pixel_size_um: float
    contacts_used: int
    contacts_merged: int
    request_id: str
    timings_ms: dict[str, float] = Field(description="engine time per stage, milliseconds")
    tta: str = Field("none", description="the test-time ensemble that ran")
    warnings: list[WarningOut] = Field(
        default_factory=list,
        description="likely mistakes in the request; also in X-Warnings (codes) and "
        "X-Warning-Messages",
    )
    uncertainty_b64: str | None = Field(
        None,
        description="per-pixel uncertainty σ (µm), the Laplace scale of the error (E|error| = "
        "σ), laid out as depth_b64, rescaled per request by the self-check "
        "(self_check.sigma_scale); null for classical methods",
    )
    uncertainty_source: str = Field(
        "none",
        json_schema_extra={"enum": list(uncertainty.SOURCES)},
        description="where σ came from: the network's head, the ensemble-spread fallback, or none",
    )
    expected_mae_um: float | None = Field(
        None,
        description="the expected MAE of this map, µm: heldout_mae_um when measured, else the "
        "mean of σ over the frame; null without either and when a warning doubts the input "
        "(contacts_look_like_um: σ and the contacts cannot see that mistake)",
    )
    heldout_mae_um: float | None = Field(
        None,
        description="this map's MAE (µm) measured on its own contacts: each fold of them held "
        "out, the map made from the rest and scored there, carried to the frame's pixels' "
        "distances from their nearest contact; null when self_check.status is not measured",
    )
    heldout_mae_ci_um: list[float] | None = Field(
        None,
        min_length=2,
        max_length=2,
        description="95 % interval [low, high] of heldout_mae_um (µm), bootstrap over the folds' "
        "blocks; null with it",
    )
    self_check: SelfCheckOut = Field(description="how the answer checked itself")


NEXT_NEEDS_CONTACTS: dict[str, Any] = {
    "if": {"properties": {"strategy": {"const": "next"}}, "required": ["strategy"]},
    "then": {"required": ["contacts"]},
}
"""JSON Schema of a plan request (JSON or multipart): strategy next requires contacts."""


class PlanJSONRequest(BaseModel):
    """application/json form of POST /v1/plan."""

    model_config = ConfigDict(strict=True, json_schema_extra=NEXT_NEEDS_CONTACTS)

    image_b64: str
    count: Integer = _ranged("count", 300)
    strategy: SkipValidation[Strategy] = "regions"
    seed: Integer = _ranged("seed", 0)
    pixel_size_um: float | None = _ranged("pixel_size_um", None)
    tip_diameter_um: float | None = _ranged("tip_diameter_um", None)
    contacts: SkipValidation[list[ContactIn] | str | None] = Field(
        None, description="strategy next: the contacts taken so far (as for /v1/complete)"
    )


class TargetOut(BaseModel):
    """Where to place one contact (integer pixel, x = column, y = row) and its region id."""

    x: int
    y: int
    region: int


class PlanResponse(BaseModel):
    targets: list[TargetOut]
    count: int
    strategy: str
    request_id: str
    timings_ms: dict[str, float]
    expected_mae_um: float | None = Field(
        None, description="strategy next: expected MAE (µm) of the map from the contacts so far"
    )


class HeadlineMetric(BaseModel):
    """Dense MAE of method=network against true depth on one of the card's test sets."""

    test_set: str = Field(examples=["main"])
    contacts: int = Field(description="contacts given per scene", examples=[300])
    mae_um: float = Field(description="mean absolute error, µm", examples=[0.192])
    mae_vs_delaunay: float | None = Field(
        None, description="network MAE / method=delaunay MAE on the same scenes", examples=[0.47]
    )


class ModelSummaryOut(BaseModel):
    """GET /v1/model: which model answers, at what scale, with which methods and how well."""

    name: str
    version: str
    sha256: str
    pixel_size_um: float = Field(description="the model's (the default) pixel size, µm per pixel")
    tip_diameter_um: float
    methods: list[str]
    default_method: str
    network_available: bool
    default_tta: str = Field(
        "none", description="test-time ensemble of method=network when a request names none"
    )
    headline_metrics: list[HeadlineMetric] = Field(
        default_factory=list, description="from the card's test metrics (empty if it has none)"
    )


class ModelCardOut(ModelSummaryOut):
    """GET /v1/model?full=true and GET /v1/model/card: the summary plus the whole model card."""

    pad_multiple: int
    inputs: list[str]
    outputs: list[str]
    metrics: dict[str, Any]
    metadata: dict[str, Any]


class Health(BaseModel):
    status: Literal["ok", "ready"]
    network_available: bool | None = None
    methods: list[str] | None = None
