"""Plain data of the SDK and conversions of user inputs (no server-side imports).

:class:`DepthResult` is the one place the SDK reads an answer of either transport
(``from_rest``, ``from_grpc``) and writes it back as the REST JSON (``to_rest``).
"""

from __future__ import annotations

import base64
import dataclasses
import io
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from celldepth.core.depthio import decode_f32, encode_f32_b64
from celldepth.core.selfcheck import SelfCheck
from celldepth.core.warnings import RequestWarning

if TYPE_CHECKING:
    from celldepth.api.grpc._gen import celldepth_pb2

ImageIn = np.ndarray | bytes | str | Path
ContactsIn = np.ndarray | bytes | str | Path | Iterable[Any]


@dataclass(kw_only=True)
class DepthResult:
    """depth: float32 (H, W) height map in µm, on the input image's pixel grid.

    pixel_size_um: the pixel size the server used (µm per pixel: yours, or the model's default
    when you sent none); warnings: likely mistakes in the request (``code``, ``message``; codes in
    celldepth.core.warnings), empty when it looks right; uncertainty: float32 (H, W) µm, the
    per-pixel Laplace scale σ of the error (E|error| = σ; ±0.69σ holds half the errors, ±2.3σ
    nine in ten) or None (classical methods); uncertainty_source: "head", "ensemble-spread" or
    "none"; heldout_mae_um: the map's MAE (µm) measured on its own contacts (each fold held out,
    the map made from the rest and scored there; docs/uncertainty.md) and heldout_mae_ci_um its
    95 % interval (low, high), both None unless ``self_check.status == "measured"``;
    self_check: how the answer checked itself (folds, candidates' held-out MAE, whether
    method=auto chose the method, the σ scale); expected_mae_um: the map's expected MAE,
    heldout_mae_um when measured, else the mean of σ (None without either, and when a warning
    doubts the input, ``w.doubts_input``: σ and the contacts cannot see that mistake).
    """

    depth: np.ndarray
    model: dict[str, str]
    request_id: str
    method: str
    contacts_used: int
    contacts_merged: int
    pixel_size_um: float
    timings_ms: dict[str, float] = field(default_factory=dict)
    tta: str = "none"  # the test-time ensemble the server ran
    warnings: list[RequestWarning] = field(default_factory=list)
    uncertainty: np.ndarray | None = None
    uncertainty_source: str = "none"
    expected_mae_um: float | None = None
    heldout_mae_um: float | None = None
    heldout_mae_ci_um: tuple[float, float] | None = None
    self_check: SelfCheck = field(default_factory=lambda: SelfCheck("off"))

    @classmethod
    def from_rest(cls, body: Mapping[str, Any]) -> DepthResult:
        """The JSON answer of /v1/complete (absent optional keys take the defaults)."""
        shape = (body["height"], body["width"])
        unc = body.get("uncertainty_b64")
        mae, held = body.get("expected_mae_um"), body.get("heldout_mae_um")
        ci = body.get("heldout_mae_ci_um")
        return cls(
            depth=decode_f32(base64.b64decode(body["depth_b64"]), *shape),
            model=dict(body["model"]),
            request_id=body["request_id"],
            method=body["method"],
            contacts_used=int(body["contacts_used"]),
            contacts_merged=int(body["contacts_merged"]),
            pixel_size_um=float(body["pixel_size_um"]),
            timings_ms=dict(body.get("timings_ms", {})),
            tta=str(body.get("tta", "none")),
            warnings=[
                RequestWarning(str(w.get("code", "")), str(w.get("message", "")))
                for w in body.get("warnings") or []
                if isinstance(w, dict)
            ],
            uncertainty=decode_f32(base64.b64decode(unc), *shape) if unc else None,
            uncertainty_source=str(body.get("uncertainty_source", "none")),
            expected_mae_um=None if mae is None else float(mae),
            heldout_mae_um=None if held is None else float(held),
            heldout_mae_ci_um=None if not ci else (float(ci[0]), float(ci[1])),
            self_check=_self_check(body.get("self_check")),
        )

    @classmethod
    def from_grpc(cls, r: celldepth_pb2.CompleteResponse) -> DepthResult:
        """A celldepth.v1.CompleteResponse message (empty strings read as the defaults)."""
        from google.protobuf.json_format import MessageToDict

        return cls(
            depth=decode_f32(r.depth, r.height, r.width),
            model={"name": r.model.name, "version": r.model.version, "sha256": r.model.sha256},
            request_id=r.request_id,
            method=r.method,
            contacts_used=r.contacts_used,
            contacts_merged=r.contacts_merged,
            pixel_size_um=r.pixel_size_um,
            timings_ms=dict(r.timings_ms),
            tta=r.tta or "none",
            warnings=[RequestWarning(w.code, w.message) for w in r.warnings],
            uncertainty=decode_f32(r.uncertainty, r.height, r.width) if r.uncertainty else None,
            uncertainty_source=r.uncertainty_source or "none",
            expected_mae_um=r.expected_mae_um if r.HasField("expected_mae_um") else None,
            heldout_mae_um=r.heldout_mae_um if r.HasField("heldout_mae_um") else None,
            heldout_mae_ci_um=(
                (r.heldout_mae_ci_um[0], r.heldout_mae_ci_um[1])
                if len(r.heldout_mae_ci_um) == 2
                else None
            ),
            self_check=_self_check(MessageToDict(r.self_check, preserving_proto_field_name=True)),
        )

    def to_rest(self) -> dict[str, Any]:
        """The JSON answer of /v1/complete this result reads back from (its keys in order)."""
        h, w = self.depth.shape
        return {
            "width": w,
            "height": h,
            "units": "um",
            "dtype": "float32",
            "depth_b64": encode_f32_b64(self.depth),
            "model": dict(self.model),
            "method": self.method,
            "pixel_size_um": self.pixel_size_um,
            "contacts_used": self.contacts_used,
            "contacts_merged": self.contacts_merged,
            "request_id": self.request_id,
            "timings_ms": dict(self.timings_ms),
            "tta": self.tta,
            "warnings": [{"code": w.code, "message": w.message} for w in self.warnings],
            "uncertainty_b64": (
                None if self.uncertainty is None else encode_f32_b64(self.uncertainty)
            ),
            "uncertainty_source": self.uncertainty_source,
            "expected_mae_um": self.expected_mae_um,
            "heldout_mae_um": self.heldout_mae_um,
            "heldout_mae_ci_um": (
                None if self.heldout_mae_ci_um is None else list(self.heldout_mae_ci_um)
            ),
            "self_check": dataclasses.asdict(self.self_check),
        }


def _self_check(data: object) -> SelfCheck:
    """The self_check object of an answer (REST JSON, or a gRPC SelfCheck as a dict); a server
    without one reads as status "off"."""
    if not isinstance(data, Mapping) or not data.get("status"):
        return SelfCheck("off")

    def number(key: str) -> float | None:
        value = data.get(key)
        return None if value is None else float(value)

    return SelfCheck(
        status=str(data["status"]),
        reason=str(data["reason"]) if data.get("reason") else None,
        folds=int(data.get("folds", 0)),
        contacts_scored=int(data.get("contacts_scored", 0)),
        block_px=int(data.get("block_px", 0)),
        distance_factor=number("distance_factor"),
        raw_mae_um=number("raw_mae_um"),
        candidates={str(k): float(v) for k, v in (data.get("candidates") or {}).items()},
        chosen_by=str(data.get("chosen_by") or "request"),
        sigma_scale=number("sigma_scale"),
    )


@dataclass(frozen=True)
class Target:
    """A planned contact position: integer pixel (x = column, y = row) and its region id."""

    x: int
    y: int
    region: int


def image_bytes(image: ImageIn) -> bytes:
    """Encoded image file bytes: a path is read, bytes pass through, an array becomes a TIFF.

    Arrays: (H, W) or (H, W, 3|4) uint8/uint16 (RGB order).
    """
    if isinstance(image, bytes | bytearray | memoryview):
        return bytes(image)
    if isinstance(image, str | Path):
        return Path(image).read_bytes()
    arr = np.asarray(image)
    if arr.dtype not in (np.uint8, np.uint16) or arr.ndim not in (2, 3):
        raise ValueError(
            f"image array must be (H,W[,C]) uint8 or uint16, got {arr.dtype} {arr.shape}"
        )
    import tifffile

    out = io.BytesIO()
    photometric = "rgb" if arr.ndim == 3 and arr.shape[2] in (3, 4) else "minisblack"
    tifffile.imwrite(out, arr, photometric=photometric)
    return out.getvalue()


def _contact(item: object, index: int) -> dict[str, Any]:
    if isinstance(item, Mapping):
        out = {k: item[k] for k in ("x", "y", "height_um") if k in item}
        if "kind" in item:
            out["kind"] = item["kind"]
        return out
    if isinstance(item, Sequence) and not isinstance(item, str | bytes) and len(item) in (3, 4):
        out = {"x": float(item[0]), "y": float(item[1]), "height_um": float(item[2])}
        if len(item) == 4:
            out["kind"] = str(item[3])
        return out
    raise ValueError(f"contact {index}: expected a dict or an (x, y, height_um[, kind]) tuple")


def contacts_payload(contacts: ContactsIn) -> tuple[bytes, list[dict[str, Any]] | None]:
    """(JSON or CSV bytes to send, the parsed list when the caller gave structured contacts).

    A path is read as-is (JSON or CSV file), bytes are JSON/CSV text, an (N, 3) array or a
    sequence of dicts / tuples becomes a JSON array of {"x","y","height_um"[,"kind"]}.
    """
    if isinstance(contacts, bytes | bytearray):
        return bytes(contacts), None
    if isinstance(contacts, str | Path):
        return Path(contacts).read_bytes(), None
    if isinstance(contacts, np.ndarray):
        arr = np.asarray(contacts, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ValueError(f"contacts array must be (N, 3) x, y, height_um; got {arr.shape}")
        items = [{"x": x, "y": y, "height_um": h} for x, y, h in arr.tolist()]
    else:
        items = [_contact(c, i) for i, c in enumerate(contacts)]
    return json.dumps(items).encode(), items
