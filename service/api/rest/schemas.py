"""Pydantic shapes of the REST answers and JSON requests (also the OpenAPI components)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

Method = Literal["network", "delaunay", "nearest", "bilinear", "ellipse"]
Strategy = Literal["regions", "uniform", "ellipse5"]
TTA = Literal["none", "hflip", "flip4", "d4"]  # service.core.symmetry.MODES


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


class ContactIn(BaseModel):
    """One measured contact: pixel position (x = column, y = row) and height in µm."""

    x: float
    y: float
    height_um: float
    kind: Literal["cell", "substrate", "unknown"] = "unknown"


class CompleteJSONRequest(BaseModel):
    """application/json form of POST /v1/complete."""

    image_b64: str = Field(description="the encoded image file (PNG, TIFF, JPEG, BMP), base64")
    contacts: list[ContactIn] | str = Field(
        description="a list of contacts, or the JSON/CSV text of one"
    )
    pixel_size_um: float | None = Field(
        None, ge=0.01, le=10.0, description="µm per pixel; default: the model's"
    )
    method: Method | None = Field(None, description="default: network")
    tta: TTA | None = Field(
        None,
        description="test-time flip ensemble of method=network (1/2/4/8 passes); "
        "default: the server's (GET /v1/model default_tta)",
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


class PlanJSONRequest(BaseModel):
    """application/json form of POST /v1/plan."""

    image_b64: str
    count: int = Field(300, ge=1, le=20_000)
    strategy: Strategy = "regions"
    seed: int = Field(0, ge=0, le=2**63 - 1)
    pixel_size_um: float | None = Field(None, ge=0.01, le=10.0)
    tip_diameter_um: float | None = Field(None, gt=0.0, le=50.0)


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


class ModelCardOut(BaseModel):
    """GET /v1/model: the loaded model and the methods this server answers."""

    name: str
    version: str
    sha256: str
    pixel_size_um: float
    tip_diameter_um: float
    pad_multiple: int
    inputs: list[str]
    outputs: list[str]
    metrics: dict[str, Any]
    metadata: dict[str, Any]
    methods: list[str]
    default_method: str
    network_available: bool
    default_tta: str = Field(
        "none", description="test-time ensemble of method=network when a request names none"
    )


class Health(BaseModel):
    status: Literal["ok", "ready"]
    network_available: bool | None = None
    methods: list[str] | None = None
