"""Hostile contacts, for an image of media.SHAPE (48 × 64 px): documents (lists of objects, sent
as JSON) and texts (JSON or CSV, sent as they are).

``OBJECTS``: name -> (list of contact objects, HTTP status, field named, whether every value is
one a protobuf Contact can carry). ``TEXTS``: name -> (text, HTTP status, field named).
"""

from __future__ import annotations

import json
import math
from typing import Any

H, W = 48, 64


def good(shape: tuple[int, int] = (H, W)) -> list[dict[str, Any]]:
    """Four contacts spanning an (H, W) image: corners and centre, heights 0.5-2 µm."""
    h, w = shape
    points = [(1, 1), (w - 2, 1), (1, h - 2), (w // 2, h // 2)]
    return [
        {"x": float(x), "y": float(y), "height_um": 0.5 + i * 0.5}
        for i, (x, y) in enumerate(points)
    ]


def _with(index: int, **change: Any) -> list[dict[str, Any]]:
    docs = good()
    docs[index] = {**docs[index], **change}
    return docs


def _without(index: int, key: str) -> list[dict[str, Any]]:
    docs = good()
    docs[index] = {k: v for k, v in docs[index].items() if k != key}
    return docs


def _grid(n: int) -> list[dict[str, Any]]:
    return [{"x": float(i % W), "y": float((i // W) % H), "height_um": 1.0} for i in range(n)]


NAN, INF = math.nan, math.inf
OBJECTS: dict[str, tuple[list[Any], int, str | None, bool]] = {
    "ok": (good(), 200, None, True),
    "nan height": (_with(3, height_um=NAN), 422, "contacts.height_um", True),
    "inf x": (_with(1, x=INF), 422, "contacts.x", True),
    "-inf y": (_with(2, y=-INF), 422, "contacts.y", True),
    "negative x": (_with(0, x=-5.0), 422, "contacts.x", True),
    "x beyond width": (_with(1, x=W + 5.0), 422, "contacts.x", True),
    "y beyond height": (_with(2, y=H + 0.6), 422, "contacts.y", True),
    "x on the edge": (_with(1, x=W - 0.5), 200, None, True),
    "x just past the edge": (_with(1, x=W - 0.49), 422, "contacts.x", True),
    "height 1000": (_with(3, height_um=1000.0), 422, "contacts.height_um", True),
    "height -5": (_with(0, height_um=-5.0), 422, "contacts.height_um", True),
    "height -1 and 50": (
        _with(0, height_um=-1.0)[:3] + _with(3, height_um=50.0)[3:],
        200,
        None,
        True,
    ),
    "x 1e308": (_with(1, x=1e308), 422, "contacts.x", True),
    "duplicates": (good() + good()[:2], 200, None, True),
    "all at one pixel": ([good()[0]] * 4, 422, "contacts", True),
    "colinear": (
        [{"x": float(i * 5), "y": float(i * 3), "height_um": 1.0} for i in range(6)],
        422,
        "contacts",
        True,
    ),
    "two contacts": (good()[:2], 422, "contacts", True),
    "no contacts": ([], 422, "contacts", True),
    "20000 contacts": (_grid(20_000), 200, None, True),
    "20001 contacts": (_grid(20_001), 413, "contacts", True),
    "1000 bad contacts": (
        [{"x": -1.0, "y": 1.0, "height_um": 1.0}] * 1000,
        422,
        "contacts.x",
        True,
    ),
    "kind CELL": (_with(3, kind="CELL"), 200, None, True),
    "kind blank": (_with(3, kind=""), 200, None, True),
    "kind padded": (_with(3, kind="  substrate "), 200, None, True),
    "kind nucleus": (_with(3, kind="nucleus"), 422, "contacts.kind", True),
    "kind 10k chars": (_with(3, kind="k" * 10_000), 422, "contacts.kind", True),
    "kind unicode": (_with(3, kind="célula"), 422, "contacts.kind", True),
    "kind NUL": (_with(3, kind="cell\x00"), 422, "contacts.kind", True),
    "kind emoji": (_with(3, kind="🧫"), 422, "contacts.kind", True),
    # values no protobuf Contact can carry (gRPC sends these as contacts_text)
    "x string": (_with(1, x="abc"), 422, "contacts.x", False),
    "x numeric string": (_with(1, x="12"), 422, "contacts.x", False),
    "x true": (_with(1, x=True), 422, "contacts.x", False),
    "x false": (_with(1, x=False), 422, "contacts.x", False),
    "x null": (_with(1, x=None), 422, "contacts.x", False),
    "x list": (_with(1, x=[1.0]), 422, "contacts.x", False),
    "x object": (_with(1, x={"v": 1}), 422, "contacts.x", False),
    "missing y": (_without(2, "y"), 422, "contacts.y", False),
    "missing height": (_without(0, "height_um"), 422, "contacts.height_um", False),
    "kind 123": (_with(3, kind=123), 422, "contacts.kind", False),
    "kind true": (_with(3, kind=True), 422, "contacts.kind", False),
    "kind null": (_with(3, kind=None), 200, None, False),
    "extra fields": ([{**c, "note": "n" * 1000, "z": 5} for c in good()], 200, None, False),
    "item is a number": ([*good(), 5], 400, "contacts", False),
    "item is a list": ([*good(), [1, 2, 3]], 400, "contacts", False),
    "item is a string": ([*good(), "x,y,height_um"], 400, "contacts", False),
    "nested lists": ([[[[[good()[0]]]]]], 400, "contacts", False),
}

CSV = "x,y,height_um\n" + "".join(f"{c['x']},{c['y']},{c['height_um']}\n" for c in good())
JSON = json.dumps(good())
TEXTS: dict[str, tuple[str | bytes, int, str | None]] = {
    "csv": (CSV, 200, None),
    "csv bom": ("\ufeff" + CSV, 200, None),
    "csv crlf": (CSV.replace("\n", "\r\n"), 200, None),
    "csv bom crlf": ("\ufeff" + CSV.replace("\n", "\r\n"), 200, None),
    "csv kind column": (
        "x,y,height_um,kind\n1,1,0.5,cell\n62,1,1,SUBSTRATE\n1,46,1.5,\n32,24,2,unknown\n",
        200,
        None,
    ),
    "csv extra column": (
        "x,y,height_um,note\n" + "".join(f"{r},n\n" for r in CSV.splitlines()[1:]),
        200,
        None,
    ),
    "csv reordered": ("height_um,y,x\n0.5,1,1\n1,1,62\n1.5,46,1\n2,24,32\n", 200, None),
    "csv comments and blanks": ("# rig 3\n\n" + CSV + "\n# end\n\n", 200, None),
    "csv upper-case header": (CSV.replace("x,y,height_um", "X, Y , HEIGHT_UM"), 200, None),
    "csv bad header": ("a,b,c\n1,2,3\n4,5,6\n7,8,9\n", 400, "contacts"),
    "csv without header": (CSV.split("\n", 1)[1], 200, None),
    "csv without header, kind": ("1,1,0.5,cell\n62,1,1,SUBSTRATE\n1,46,1.5,\n32,24,2\n", 200, None),
    "csv without header, numeric 4th": ("1,1,0.5,7\n62,1,1,8\n1,46,1.5,9\n32,24,2,10\n", 200, None),
    "csv without header, 5 columns": ("1,1,0.5,1,1\n62,1,1,1,1\n1,46,1.5,1,1\n", 400, "contacts"),
    "csv without header, bad kind": (
        "1,1,0.5,cell\n62,1,1,glass\n1,46,1.5,\n",
        422,
        "contacts.kind",
    ),
    "csv 5000-digit cell": (CSV + "1" * 5000 + ",2,3\n", 422, "contacts.x"),
    "csv no height column": ("x,y\n1,2\n3,4\n5,9\n", 400, "contacts"),
    "csv repeated column": ("x,x,y,height_um\n1,1,2,3\n", 400, "contacts"),
    "csv too many cells": (CSV + "1,2,3,cell,extra\n", 400, "contacts"),
    "csv too few cells": (CSV + "1,2\n", 400, "contacts"),
    "csv text cell": (CSV + "one,2,3\n", 422, "contacts.x"),
    "csv nan cell": (CSV + "nan,2,3\n", 422, "contacts.x"),
    "csv inf cell": (CSV + "1,inf,3\n", 422, "contacts.y"),
    "csv underscore number": (CSV + "1_0,2,3\n", 422, "contacts.x"),
    "csv unbalanced quote": ('x,y,height_um\n1,2,"3\n', 400, "contacts"),
    "csv semicolons": (CSV.replace(",", ";"), 400, "contacts"),
    "csv tabs": (CSV.replace(",", "\t"), 400, "contacts"),
    "csv header only": ("x,y,height_um\n", 422, "contacts"),
    "csv 20001 rows": ("x,y,height_um\n" + "1,1,1\n" * 20_001, 413, "contacts"),
    "csv NUL bytes": (CSV.replace("\n", "\x00\n"), 200, None),
    "csv emoji header": ("x,y,🧫\n1,2,3\n", 400, "contacts"),
    "csv rtl override": ("\u202ex,y,height_um\n1,2,3\n", 400, "contacts"),
    "csv unicode digits": (CSV + "\u0661,2,3\n", 422, "contacts.x"),
    "json wrapped object": (json.dumps({"contacts": good()}), 200, None),
    "json not json": ("{not json", 400, "contacts"),
    "json truncated": (JSON[:-5], 400, "contacts"),
    "json 5000 deep": ("[" * 5000 + "]" * 5000, 400, "contacts"),
    "json object, no list": ('{"x": 1}', 400, "contacts"),
    "json number": ("5", 400, "contacts"),
    "json NaN literal": (JSON.replace("2.0}", "NaN}"), 422, "contacts.height_um"),
    "json 1e400": (JSON.replace("2.0}", "1e400}"), 422, "contacts.height_um"),
    "json 10^400 integer": (JSON.replace("2.0}", "1" + "0" * 400 + "}"), 422, "contacts.height_um"),
    "json 5000-digit integer": (JSON.replace("2.0}", "1" * 5000 + "}"), 422, "contacts.height_um"),
    "json -5000-digit x": (JSON.replace('"x": 1.0', '"x": -' + "1" * 5000, 1), 422, "contacts.x"),
    "whitespace only": ("  \n\t ", 400, "contacts"),
    "latin-1 bytes": ("x,y,height_um\n1,2,3\nä,ö,ü\n".encode("latin-1"), 400, "contacts"),
    "utf-16": (CSV.encode("utf-16"), 400, "contacts"),
}
