"""The gRPC cases: the same hostile images, contacts and field values as protobuf messages, plus
metadata, deadlines, undecodable bytes and over-size messages.

A case is (method, request message or raw bytes, allowed status codes, field that an
INVALID_ARGUMENT's BadRequest must name; None where no field is at fault).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import grpc

from celldepth.api.grpc.build import load
from tests.hostile import docs, media

pb2, _ = load()
OK, BAD = grpc.StatusCode.OK, grpc.StatusCode.INVALID_ARGUMENT
PNG = media.IMAGES["png ok"][0]
LONG = "z" * 10_000
AUTH = ("authorization", "Bearer {token}")  # the server's token is filled in when sent


@dataclass(frozen=True)
class GrpcCase:
    rpc: str  # Complete | Plan | GetModel, or a full method path
    request: Any  # a message, or bytes sent as they are
    codes: tuple[grpc.StatusCode, ...]
    field: str | None
    metadata: tuple[tuple[str, str], ...] | None = None  # None: (AUTH,)
    timeout: float | None = 120.0


def contact_msgs(objs: list[dict[str, Any]]) -> list[Any]:
    return [pb2.Contact(**obj) for obj in objs]


def complete(
    codes: Any, fld: str | None, image: bytes = PNG, objs: Any = None, **kw: Any
) -> GrpcCase:
    """A Complete call: structured contacts (default: good ones), method delaunay unless given."""
    if "contacts_text" not in kw:
        kw["contacts"] = contact_msgs(docs.good() if objs is None else objs)
    kw.setdefault("method", "delaunay")
    codes = codes if isinstance(codes, tuple) else (codes,)
    return GrpcCase("Complete", pb2.CompleteRequest(image=image, **kw), codes, fld)


def plan(codes: Any, fld: str | None, image: bytes = PNG, **kw: Any) -> GrpcCase:
    codes = codes if isinstance(codes, tuple) else (codes,)
    return GrpcCase("Plan", pb2.PlanRequest(image=image, **kw), codes, fld)


def _network_at(
    codes: Any, fld: str | None, shape: tuple[int, int], pixel_size_um: float
) -> GrpcCase:
    """A network Complete (no TTA) on a smooth image of ``shape`` (rows, cols) at a pixel size."""
    image = media.encode(media.smooth(shape))
    return complete(
        codes,
        fld,
        image,
        docs.good(shape),
        method="network",
        pixel_size_um=pixel_size_um,
        tta="none",
    )


def _media_and_contacts() -> dict[str, GrpcCase]:
    out: dict[str, GrpcCase] = {}
    for name, (data, shape, status) in media.IMAGES.items():
        ok = status == 200
        out[f"image: {name}"] = complete(
            OK if ok else BAD, None if ok else "image", data, docs.good(shape)
        )
        if name.startswith(("jpeg", "bmp")) and not ok:
            out[f"plan image: {name}"] = plan(BAD, "image", data)
    for name, (objs, status, fld, protobuf_ok) in docs.OBJECTS.items():
        code = OK if status == 200 else BAD
        if protobuf_ok:
            out[f"contacts: {name}"] = complete(code, fld, objs=objs)
        out[f"contacts text json: {name}"] = complete(code, fld, contacts_text=json.dumps(objs))
    for name, (text, status, fld) in docs.TEXTS.items():
        if isinstance(text, str) and text.strip():
            out[f"contacts text: {name}"] = complete(
                OK if status == 200 else BAD, fld, contacts_text=text
            )
    out["contacts absent"] = complete(BAD, "contacts", objs=[])
    return out


def _fields() -> dict[str, GrpcCase]:
    out: dict[str, GrpcCase] = {}
    for px in (-1.0, 0.0, 0.0099, 10.01, 1e308, math.nan, math.inf, -math.inf):
        out[f"complete pixel_size_um={px}"] = complete(BAD, "pixel_size_um", pixel_size_um=px)
        out[f"plan pixel_size_um={px}"] = plan(BAD, "pixel_size_um", pixel_size_um=px)
    for method in ("magic", "délaunay", LONG, "\x00", "network; drop"):
        out[f"method={method[:20]!r}"] = complete(BAD, "method", method=method)
    for tta in ("bogus", LONG, "d4 d4"):
        out[f"tta={tta[:20]!r}"] = complete(BAD, "tta", method="network", tta=tta)
    for count in (20_001, 2**32 - 1):
        out[f"count={count}"] = plan(BAD, "count", count=count)
    for seed in (-1, -(2**63)):
        out[f"seed={seed}"] = plan(BAD, "seed", seed=seed)
    for strategy in ("random-walk", "REGIONS", LONG, "régions", "\x00"):
        out[f"strategy={strategy[:20]!r}"] = plan(BAD, "strategy", strategy=strategy)
    for tip in (0.0, -1.0, 50.01, math.nan, math.inf):
        out[f"tip_diameter_um={tip}"] = plan(BAD, "tip_diameter_um", tip_diameter_um=tip)
    ok = {
        "complete default method (network)": complete(OK, None, method=""),
        "complete NETWORK d4": complete(OK, None, method="NETWORK", tta="D4"),
        "complete pixel 0.01 edge": complete(
            (OK, BAD), "pixel_size_um", method="network", pixel_size_um=0.01, tta="none"
        ),
        "complete 64x64 at 10 um/px": _network_at(BAD, "pixel_size_um", (64, 64), 10.0),
        "plan seed 2^63-1": plan(OK, None, seed=2**63 - 1),
        "plan count 1": plan(OK, None, count=1),
        "plan tip 50": plan(OK, None, tip_diameter_um=50.0),
        "plan strategy ellipse5": plan(OK, None, strategy="ellipse5"),
        "plan empty image": plan(BAD, "image", b""),
        "complete empty request": GrpcCase("Complete", pb2.CompleteRequest(), (BAD,), None),
        "plan empty request": GrpcCase("Plan", pb2.PlanRequest(), (BAD,), "image"),
        "get model": GrpcCase("GetModel", pb2.GetModelRequest(), (OK,), None),
        "2048x2048 at 0.01 um/px": _network_at(OK, None, (2048, 2048), 0.01),
        "256x256 at 10 um/px": _network_at(BAD, "pixel_size_um", (256, 256), 10.0),
    }
    return {**out, **ok}


def _envelope() -> dict[str, GrpcCase]:
    good = pb2.CompleteRequest(image=PNG, contacts=contact_msgs(docs.good()), method="delaunay")
    raw = good.SerializeToString()
    auth = AUTH
    unauth = grpc.StatusCode.UNAUTHENTICATED

    def meta(codes: Any, fld: str | None, *pairs: tuple[str, str]) -> GrpcCase:
        return GrpcCase(
            "Complete", good, codes if isinstance(codes, tuple) else (codes,), fld, pairs
        )

    garbage = {
        "random bytes": bytes(range(256)) * 4,
        "all ff": b"\xff" * 64,
        "truncated message": raw[: len(raw) // 2],
        "huge length prefix": b"\x0a\xff\xff\xff\xff\x0f",
        "wrong wire type": b"\x08\x01\x12\x03abc",
        "invalid utf-8 in a string": b"\x2a\x03\xff\xfe\xfd",
    }
    out = {
        f"garbage to Complete: {k}": GrpcCase("Complete", v, (BAD,), None)
        for k, v in garbage.items()
    }
    out |= {f"garbage to Plan: {k}": GrpcCase("Plan", v, (BAD,), None) for k, v in garbage.items()}
    plan_bytes = pb2.PlanRequest(image=PNG, count=5, seed=1).SerializeToString()
    out["a PlanRequest to Complete"] = GrpcCase("Complete", plan_bytes, (BAD,), None)
    # protobuf keeps fields of another wire type as unknown fields: a valid PlanRequest
    out["a CompleteRequest to Plan"] = GrpcCase("Plan", raw, (OK,), None)
    out |= {
        "no token": meta(unauth, None),
        "wrong token": meta(unauth, None, ("authorization", "Bearer wrong")),
        "basic auth": meta(unauth, None, ("authorization", "Basic dXNlcjpwdw==")),
        "4k token": meta(unauth, None, ("authorization", "Bearer " + LONG[:4000])),
        "x-request-id 4k": meta(OK, None, auth, ("x-request-id", LONG[:4000])),
        "metadata over 16 KiB": meta(
            grpc.StatusCode.RESOURCE_EXHAUSTED, None, auth, ("x-pad", "p" * 20_000)
        ),
        "x-request-id spaces": meta(OK, None, auth, ("x-request-id", "a b c")),
        "request_id field 10k": GrpcCase(
            "Complete",
            pb2.CompleteRequest(
                image=PNG, contacts=contact_msgs(docs.good()), method="delaunay", request_id=LONG
            ),
            (OK, BAD),
            "request_id",
        ),
        "request_id field unicode": GrpcCase(
            "Complete",
            pb2.CompleteRequest(
                image=PNG, contacts=contact_msgs(docs.good()), method="delaunay", request_id="é🧫"
            ),
            (OK, BAD),
            "request_id",
        ),
        "no deadline complete": GrpcCase("Complete", good, (OK,), None, timeout=None),
        "no deadline plan": GrpcCase("Plan", pb2.PlanRequest(image=PNG), (OK,), None, timeout=None),
        "message over the limit": GrpcCase(
            "Complete",
            pb2.CompleteRequest(image=b"\0" * (25 * 1024 * 1024)),
            (grpc.StatusCode.RESOURCE_EXHAUSTED,),
            None,
        ),
        "unknown method": GrpcCase(
            "/celldepth.v1.DepthCompletion/Nope", raw, (grpc.StatusCode.UNIMPLEMENTED,), None
        ),
        "unknown service": GrpcCase(
            "/celldepth.v9.Nothing/Complete", raw, (grpc.StatusCode.UNIMPLEMENTED,), None
        ),
    }
    return out


def grpc_cases() -> dict[str, GrpcCase]:
    return {**_media_and_contacts(), **_fields(), **_envelope()}
