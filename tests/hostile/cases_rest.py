"""The REST cases: every hostile image, contact document and text, field value, content type,
Accept header, body shape and header, each a distinct request with the answer it must get.

A case is (request, allowed HTTP statuses, field that must be named in ``errors`` when the answer
is a 4xx; None where no field is at fault, e.g. an unknown route).
"""

from __future__ import annotations

import base64
import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from tests.hostile import docs, media

COMPLETE, PLAN = "/v1/complete", "/v1/plan"
PNG = media.IMAGES["png ok"][0]
B64 = base64.b64encode(PNG).decode()
CONTACTS = json.dumps(docs.good()).encode()
LONG = "z" * 10_000
HUGE = "1" * 5000  # digits past Python's 4300-digit int() limit


@dataclass(frozen=True)
class RestCase:
    path: str
    status: tuple[int, ...]
    field: str | None
    verb: str = "POST"
    files: dict[str, Any] | None = None
    data: dict[str, str] | None = None
    content: bytes | None = None
    headers: dict[str, Any] = dataclasses.field(default_factory=dict)
    auth: bool = True


def _s(status: int | tuple[int, ...]) -> tuple[int, ...]:
    return status if isinstance(status, tuple) else (status,)


def mp(
    path: str,
    status: Any,
    fld: str | None,
    image: bytes = PNG,
    contacts: bytes | None = CONTACTS,
    **data: str,
) -> RestCase:
    """Multipart POST: image (and, for /v1/complete, contacts) as file parts, fields as data."""
    files: dict[str, Any] = {"image": ("dish.png", image, "application/octet-stream")}
    if path == COMPLETE and contacts is not None:
        files["contacts"] = ("contacts.json", contacts, "application/json")
    fields = {"method": "delaunay", **data} if path == COMPLETE else data
    return RestCase(
        path, _s(status), fld, files=files, data={k: v for k, v in fields.items() if v is not None}
    )


def js(path: str, status: Any, fld: str | None, body: Any = None, **extra: Any) -> RestCase:
    """JSON POST of ``body`` (default: a good request of that endpoint, updated with extra)."""
    if body is None:
        body = (
            {"image_b64": B64, "contacts": docs.good(), "method": "delaunay"}
            if path == COMPLETE
            else {"image_b64": B64}
        )
        body.update(extra)
    raw = body if isinstance(body, bytes) else json.dumps(body).encode()
    return RestCase(
        path, _s(status), fld, content=raw, headers={"Content-Type": "application/json"}
    )


def _images() -> dict[str, RestCase]:
    out: dict[str, RestCase] = {}
    for name, (data, shape, status) in media.IMAGES.items():
        contacts = json.dumps(docs.good(shape)).encode()
        fld = None if status == 200 else "image"
        out[f"image multipart: {name}"] = mp(COMPLETE, status, fld, data, contacts)
        if len(data) < 200_000:
            b64 = base64.b64encode(data).decode()
            out[f"image json: {name}"] = js(
                COMPLETE, status, fld, image_b64=b64, contacts=docs.good(shape)
            )
        if name.startswith(("png", "tiff")) and status != 200 and len(data) < 200_000:
            out[f"plan image: {name}"] = mp(PLAN, status, "image", data)
    return out


def _contacts() -> dict[str, RestCase]:
    out: dict[str, RestCase] = {}
    for name, (objs, status, fld, _) in docs.OBJECTS.items():
        out[f"contacts multipart: {name}"] = mp(
            COMPLETE, status, fld, contacts=json.dumps(objs).encode()
        )
        out[f"contacts json list: {name}"] = js(COMPLETE, status, fld, contacts=objs)
    for name, (text, status, fld) in docs.TEXTS.items():
        raw = text if isinstance(text, bytes) else text.encode()
        out[f"contacts text multipart: {name}"] = mp(COMPLETE, status, fld, contacts=raw)
        if isinstance(text, str):
            out[f"contacts text json: {name}"] = js(COMPLETE, status, fld, contacts=text)
    return out


def _numbers() -> dict[str, RestCase]:
    """Every number and name field, out of range or of the wrong type, in both body types."""
    out: dict[str, RestCase] = {}
    form = {
        (COMPLETE, "pixel_size_um"): [
            "-1",
            "0",
            "0.0099",
            "10.01",
            "1e308",
            "nan",
            "inf",
            "abc",
            "1,5",
            "0x1",
            "\u0661",
        ],
        (COMPLETE, "method"): ["magic", "délaunay", LONG, "\x00", "network; drop"],
        (COMPLETE, "tta"): ["bogus", LONG],
        (PLAN, "count"): ["0", "-1", "20001", "2.5", "x", "1e5", "99999999999999999999", HUGE],
        (PLAN, "seed"): ["-1", str(2**63), str(2**64), "1.5", "x", "-0x1", "-" + HUGE, "8" * 400],
        (PLAN, "strategy"): ["random-walk", "REGIONS", LONG, "régions"],
        (PLAN, "tip_diameter_um"): ["0", "-1", "50.01", "nan", "inf", "abc", HUGE, "1e400"],
        (PLAN, "pixel_size_um"): ["0.001", "11", "-0", HUGE],
    }
    for (path, name), values in form.items():
        for value in values:
            extra: dict[str, Any] = {"method": "network"} if name == "tta" else {}
            out[f"{path} form {name}={value[:20]!r}"] = mp(
                path, 422, name, **{name: value, **extra}
            )
    typed: dict[tuple[str, str], list[Any]] = {
        (COMPLETE, "pixel_size_um"): [True, "0.3", [], {}, -1, 0, 11, 1e400],
        (COMPLETE, "method"): [5, [], {"m": 1}, LONG, "magic"],
        (COMPLETE, "tta"): [1, LONG],
        (COMPLETE, "image_b64"): [123, None, [], True],
        (COMPLETE, "contacts"): [5, {}, None, True],
        (PLAN, "count"): [True, "300", 2.5, -1, 0, 20001, 1e400, None],
        (PLAN, "seed"): [-1, "0", True, 2**64, 1.5],
        (PLAN, "strategy"): [5, [], LONG, "random-walk"],
        (PLAN, "tip_diameter_um"): ["1", 0, -1, 51, False],
        (PLAN, "image_b64"): [0, {}],
    }
    for (path, name), values in typed.items():
        for value in values:
            extra = {"method": "network"} if name == "tta" else {}
            out[f"{path} json {name}={json.dumps(value)[:20]}"] = js(
                path, 422, name, **{name: value, **extra}
            )
    for path, name in ((PLAN, "count"), (PLAN, "seed"), (PLAN, "tip_diameter_um")):
        for literal in (HUGE, "-" + HUGE, "1e400", "NaN", "-Infinity"):
            raw = json.dumps({"image_b64": B64, name: 0}).replace(": 0}", f": {literal}}}")
            out[f"{path} json {name}={literal[:12]} literal"] = js(path, 422, name, raw.encode())
    ok = {
        "form pixel_size_um blank": mp(COMPLETE, 200, None, pixel_size_um=""),
        "form method padded": mp(COMPLETE, 200, None, method=" delaunay "),
        "form method upper-case network": mp(COMPLETE, 200, None, method="NETWORK"),
        "form tta D4": mp(COMPLETE, 200, None, method="network", tta="D4"),
        "form count 1": mp(PLAN, 200, None, count="1"),
        "form seed 2^63-1": mp(PLAN, 200, None, seed=str(2**63 - 1)),
        "form tip 50": mp(PLAN, 200, None, tip_diameter_um="50"),
        "form strategy uniform": mp(PLAN, 200, None, strategy="uniform"),
        "json pixel_size_um integer": js(COMPLETE, 200, None, pixel_size_um=1),
        "json count 5": js(PLAN, 200, None, count=5),
        "json strategy ellipse5": js(PLAN, 200, None, strategy="ellipse5"),
        "json unknown huge field": js(COMPLETE, 200, None, comment="c" * 1_000_000),
        "json unknown 500-deep field": js(
            COMPLETE, 200, None, deep=json.loads("[" * 500 + "]" * 500)
        ),
    }
    return {**out, **ok}


def _amplification() -> dict[str, RestCase]:
    """Small images at extreme pixel sizes, and the max_pixels edge (network method)."""
    big = media.encode(media.smooth((2048, 2048)))

    def net(name: str, shape: tuple[int, int], px: str, status: Any) -> tuple[str, RestCase]:
        image = media.encode(media.smooth(shape))
        contacts = json.dumps(docs.good(shape)).encode()
        return name, mp(
            COMPLETE,
            status,
            "pixel_size_um",
            image,
            contacts,
            method="network",
            pixel_size_um=px,
            tta="none",
        )

    cases = dict(
        [
            net("64x64 at 10 um/px", (64, 64), "10", 422),
            net("256x256 at 10 um/px", (256, 256), "10", 422),
            net("64x48 at 0.01 um/px", (48, 64), "0.01", (200, 422)),
            net("64x48 at 10 um/px, just under max_pixels", (48, 64), "10", 200),
            net("2048x2048 at 0.01 um/px", (2048, 2048), "0.01", 200),
            net("2048x2048 at 0.5 um/px", (2048, 2048), "0.5", 422),
        ]
    )
    cases["2048x2048 plan"] = mp(PLAN, 200, None, big, count="300")
    return cases


def rest_cases() -> dict[str, RestCase]:
    return {**_images(), **_contacts(), **_numbers(), **_amplification()}
