"""REST cases about the HTTP envelope: content types, Accept, body shapes and limits, multipart
structure, base64, deep JSON, headers, authentication, routes."""

from __future__ import annotations

import base64
from typing import Any

from tests.hostile.cases_rest import B64, COMPLETE, CONTACTS, LONG, PLAN, PNG, RestCase, js, mp
from tests.hostile.docs import good

MULTIPART_HEAD = (
    b'--b\r\nContent-Disposition: form-data; name="method"\r\n\r\ndelaunay\r\n--b\r\n'
    b'Content-Disposition: form-data; name="image"; filename="a.png"\r\n\r\n'
)


def raw(
    path: str, status: int, fld: str | None, content: bytes, ctype: str | None, **headers: str
) -> RestCase:
    hdrs = {**headers, **({"Content-Type": ctype} if ctype is not None else {})}
    return RestCase(path, (status,), fld, content=content, headers=hdrs)


def _content_types() -> dict[str, RestCase]:
    body = b'{"image_b64": "' + B64.encode() + b'"}'
    out = {}
    for path in (COMPLETE, PLAN):
        for ctype in (
            "text/plain",
            "application/xml",
            "application/x-www-form-urlencoded",
            "multipart/mixed; boundary=b",
            "image/png",
            "application/octet-stream",
            "application/json-seq",
            "text/json",
        ):
            out[f"{path} content-type {ctype}"] = raw(path, 415, "Content-Type", body, ctype)
        out[f"{path} no content-type"] = raw(path, 415, "Content-Type", body, None)
        out[f"{path} multipart without boundary"] = raw(
            path, 400, "body", body, "multipart/form-data"
        )
        out[f"{path} json body as multipart"] = raw(
            path, 400, "body", body, "multipart/form-data; boundary=b"
        )
        out[f"{path} multipart body as json"] = raw(
            path, 400, "body", MULTIPART_HEAD + PNG, "application/json"
        )
        out[f"{path} json not utf-8"] = raw(
            path, 400, "body", b'{"image_b64": "\xff\xfe"}', "application/json"
        )
        out[f"{path} json empty body"] = raw(path, 400, "body", b"", "application/json")
        for depth in (1000, 10_000, 100_000):
            deep = b"[" * depth + b"]" * depth
            out[f"{path} json {depth}-deep array"] = raw(
                path, 400, "body", deep, "application/json"
            )
        deep_obj = b'{"a":' * 5000 + b"1" + b"}" * 5000
        out[f"{path} json 5000-deep object"] = raw(path, 400, "body", deep_obj, "application/json")
        for body_json, name in (
            (b"[]", "array"),
            (b'"text"', "string"),
            (b"null", "null"),
            (b"42", "number"),
        ):
            out[f"{path} json top-level {name}"] = raw(
                path, 422, "body", body_json, "application/json"
            )
    ok_body = js(COMPLETE, 200, None).content
    assert ok_body is not None
    out["json with charset"] = raw(COMPLETE, 200, None, ok_body, "application/json; charset=utf-8")
    out["json upper-case media type"] = raw(COMPLETE, 200, None, ok_body, "APPLICATION/JSON")
    return out


def _accept() -> dict[str, RestCase]:
    out = {}
    bad = [
        "text/html",
        "image/gif",
        "application/xml;q=1, */*;q=0",
        "???",
        "a" * 10_000,
        "application/json;q=0",
        "image/webp, text/*",
    ]
    for accept in bad:
        case = mp(COMPLETE, 406, "Accept")
        out[f"accept {accept[:30]!r}"] = RestCase(
            case.path,
            (406,),
            "Accept",
            files=case.files,
            data=case.data,
            headers={"Accept": accept},
        )
    for accept in [
        "*/*",
        "image/*",
        "application/x-npy",
        "image/tiff;q=0.5, image/png;q=0.9",
        "application/*",
        "text/html, */*;q=0.1",
    ]:
        case = mp(COMPLETE, 200, None)
        out[f"accept ok {accept!r}"] = RestCase(
            case.path, (200,), None, files=case.files, data=case.data, headers={"Accept": accept}
        )
    return out


def _multipart() -> dict[str, RestCase]:
    ctype = "multipart/form-data; boundary=b"
    files_many = {f"f{i}": (f"f{i}", b"x") for i in range(9)}
    return {
        "multipart truncated in the image": raw(
            COMPLETE, 400, "body", MULTIPART_HEAD + PNG[:300], ctype
        ),
        "multipart without closing delimiter": raw(
            COMPLETE, 400, "body", MULTIPART_HEAD + PNG + b"\r\n--b\r\n", ctype
        ),
        "multipart garbage": raw(COMPLETE, 400, "body", b"\x00\xff" * 500, ctype),
        "multipart boundary mismatch": raw(
            COMPLETE,
            400,
            "body",
            MULTIPART_HEAD.replace(b"--b", b"--c") + PNG + b"\r\n--c--\r\n",
            ctype,
        ),
        "multipart only closing delimiter": raw(COMPLETE, 422, "image", b"--b--\r\n", ctype),
        "multipart image missing": RestCase(
            COMPLETE,
            (422,),
            "image",
            files={"contacts": ("c", CONTACTS)},
            data={"method": "delaunay"},
        ),
        "multipart contacts missing": mp(COMPLETE, 422, "contacts", contacts=None),
        "multipart plan image missing": RestCase(
            PLAN, (422,), "image", files={"x": ("x", b"1")}, data={"count": "3"}
        ),
        "multipart image as text field": RestCase(
            COMPLETE,
            (422,),
            "image",
            files={"contacts": ("c", CONTACTS)},
            data={"image": "not a file", "method": "delaunay"},
        ),
        "multipart pixel size as a file": RestCase(
            COMPLETE,
            (422,),
            "pixel_size_um",
            files={
                "image": ("i", PNG),
                "contacts": ("c", CONTACTS),
                "pixel_size_um": ("p", b"0.3"),
            },
            data={"method": "delaunay"},
        ),
        "multipart 9 files": RestCase(
            COMPLETE, (400,), "body", files={**files_many, "image": ("i", PNG)}
        ),
        "multipart 33 fields": RestCase(
            COMPLETE,
            (400,),
            "body",
            files={"image": ("i", PNG), "contacts": ("c", CONTACTS)},
            data={f"k{i}": "v" for i in range(33)},
        ),
        "multipart 10k filename": RestCase(  # python-multipart refuses header lines that long
            COMPLETE,
            (200, 400),
            "body",
            files={"image": (LONG, PNG), "contacts": ("../../etc/passwd", CONTACTS)},
            data={"method": "delaunay"},
        ),
        "multipart contacts as text field": RestCase(
            COMPLETE,
            (200,),
            None,
            files={"image": ("i", PNG)},
            data={"contacts": CONTACTS.decode(), "method": "delaunay"},
        ),
        "body over the limit (declared)": raw(
            COMPLETE, 413, "Content-Length", b"\0" * (9 * 1024 * 1024), ctype
        ),
        "json image over the limit": js(
            COMPLETE, 413, "Content-Length", image_b64="A" * (9 * 1024 * 1024)
        ),
    }


def _base64() -> dict[str, RestCase]:
    mime = base64.encodebytes(PNG).decode()
    return {
        "b64 mime wrapped": js(COMPLETE, 200, None, image_b64=mime),
        "b64 mime crlf": js(COMPLETE, 200, None, image_b64=mime.replace("\n", "\r\n")),
        "b64 spaces and tabs": js(COMPLETE, 200, None, image_b64=" \t".join([B64[:50], B64[50:]])),
        "b64 stars": js(COMPLETE, 400, "image_b64", image_b64="***"),
        "b64 bad padding": js(COMPLETE, 400, "image_b64", image_b64=B64[:-1]),
        "b64 data uri": js(COMPLETE, 400, "image_b64", image_b64="data:image/png;base64," + B64),
        "b64 url-safe alphabet": js(
            COMPLETE, 400, "image_b64", image_b64=B64.replace("+", "-").replace("/", "_") + "-_"
        ),
        "b64 unicode": js(COMPLETE, 400, "image_b64", image_b64=B64[:40] + "é" + B64[40:]),
        "b64 unicode spaces": js(
            COMPLETE, 400, "image_b64", image_b64=B64[:40] + "\u2003" + B64[40:]
        ),
        "b64 empty": js(COMPLETE, 400, "image", image_b64=""),
        "b64 1 MB of A": js(COMPLETE, 415, "image", image_b64="A" * 1_000_000),
        "b64 plan stars": js(PLAN, 400, "image_b64", image_b64="***"),
    }


def _headers_routes() -> dict[str, RestCase]:
    ok = mp(COMPLETE, 200, None)

    def with_headers(status: int, fld: str | None, auth: bool = True, **headers: Any) -> RestCase:
        headers = {k.replace("_", "-"): v for k, v in headers.items()}
        return RestCase(
            COMPLETE, (status,), fld, files=ok.files, data=ok.data, headers=headers, auth=auth
        )

    return {
        "no token": with_headers(401, "Authorization", auth=False),
        "wrong token": with_headers(401, "Authorization", auth=False, Authorization="Bearer wrong"),
        "basic auth": with_headers(
            401, "Authorization", auth=False, Authorization="Basic dXNlcjpwdw=="
        ),
        "10k token": with_headers(401, "Authorization", auth=False, Authorization="Bearer " + LONG),
        "bearer without token": with_headers(
            401, "Authorization", auth=False, Authorization="Bearer"
        ),
        "request id 10k": with_headers(200, None, X_Request_ID=LONG),
        "request id unicode bytes": with_headers(200, None, X_Request_ID="é🧫".encode()),
        "request id with spaces": with_headers(200, None, X_Request_ID="a b c"),
        "request id ok": with_headers(200, None, X_Request_ID="rig-3.run:7_a"),
        "huge custom header": with_headers(200, None, X_Whatever="h" * 6000),
        "GET /v1/complete": RestCase(COMPLETE, (405,), None, verb="GET"),
        "PUT /v1/plan": RestCase(PLAN, (405,), None, verb="PUT", content=b"{}"),
        "DELETE /v1/model": RestCase("/v1/model", (405,), None, verb="DELETE"),
        "POST unknown route": RestCase("/v1/nope", (404,), None, content=b"{}"),
        "GET path traversal": RestCase("/v1/../../etc/passwd", (404,), None, verb="GET"),
        "GET /v1/model?full=maybe": RestCase("/v1/model?full=maybe", (422,), "full", verb="GET"),
        "json plan good": js(
            PLAN,
            200,
            None,
            count=10,
            seed=3,
            strategy="regions",
            tip_diameter_um=0.5,
            pixel_size_um=0.3,
        ),
        "json complete good": js(COMPLETE, 200, None, contacts=good()),
    }


def http_cases() -> dict[str, RestCase]:
    return {**_content_types(), **_accept(), **_multipart(), **_base64(), **_headers_routes()}
