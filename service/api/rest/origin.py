"""Cross-site protection of the REST API: ``Host`` (DNS rebinding), ``Origin`` (requests from a
web page the operator happens to visit) and the CORS policy. Pure ASGI, inside the request
context middleware (refusals carry a request id and are logged like any answer).

* Host: the name in ``Host`` (any port) must be allowed: loopback names and the bind address by
  default (``CELLDEPTH_ALLOWED_HOSTS``; ``*`` = any), else 421 problem+json naming ``Host``.
  /healthz, /readyz and /metrics accept any Host (a kubelet probe sends the pod IP).
* Origin: a state-changing request (any method but GET, HEAD, OPTIONS) whose ``Origin`` is
  neither the server's own (same host and port as ``Host``) nor allowed
  (``CELLDEPTH_ALLOWED_ORIGINS``) is refused with 403 naming ``Origin``. Requests without an
  Origin (curl, the SDK, rig software) are not affected.
* CORS: no CORS headers unless origins are configured. An allowed origin gets
  Access-Control-Allow-Origin (itself) and the celldepth response headers exposed, and its
  preflight (OPTIONS with Access-Control-Request-Method) is answered 204; a preflight from any
  other origin gets 403.
"""

from __future__ import annotations

import json
from collections.abc import Collection
from urllib.parse import urlsplit

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from celldepth.api import wire
from celldepth.api.rest.errors import PROBLEM_JSON, problem_body
from celldepth.core import fields
from celldepth.core.errors import FieldError
from celldepth.settings import Settings

EXEMPT_PATHS = frozenset({"/healthz", "/readyz", "/metrics"})
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
WILDCARD_BINDS = frozenset({"", "0.0.0.0", "::"})
DEFAULT_PORTS = {"http": 80, "https": 443}
CORS_HEADERS = [
    (b"access-control-allow-methods", b"GET, POST"),
    (b"access-control-allow-headers", b"Authorization, Content-Type, Accept, X-Request-ID"),
    (b"access-control-max-age", b"600"),
]
# the request id (every answer), the depth answers' own headers, and Retry-After (429, 503)
EXPOSED = ", ".join(("X-Request-ID", *wire.HEADERS, "Retry-After")).encode("latin-1")


def _names(text: str) -> frozenset[str]:
    return frozenset(n.strip().lower().strip("[]") for n in text.split(",") if n.strip())


def allowed_hosts(settings: Settings) -> frozenset[str]:
    """Host names REST accepts: ``allowed_hosts`` plus a specific bind address; ``*`` = any."""
    names = set(_names(settings.allowed_hosts))
    bind = settings.http_host.strip().lower().strip("[]")
    if bind not in WILDCARD_BINDS:
        names.add(bind)
    return frozenset(names)


def allowed_origins(settings: Settings) -> frozenset[str]:
    """Normalised origins (``scheme://host:port``) allowed cross-site; ``*`` = any."""
    out = set()
    for item in settings.allowed_origins.split(","):
        item = item.strip()
        if item == "*":
            out.add("*")
        elif item and (norm := normal_origin(item)) is not None:
            out.add(norm)
    return frozenset(out)


def split_host(value: str) -> tuple[str, int | None] | None:
    """(name, port) of a Host header (``[::1]:8080`` -> ``('::1', 8080)``); None if malformed."""
    value = value.strip().lower()
    if value.startswith("["):
        name, bracket, rest = value[1:].partition("]")
        if not bracket or (rest and not rest.startswith(":")):
            return None
        port = rest[1:]
    else:
        name, _, port = value.partition(":")
        if ":" in port:
            return None
    if not name:
        return None
    if not port:
        return name.rstrip("."), None
    digits = port.lstrip("0") or "0"  # ASCII only: int() takes "١", refuses "²" and 5000 digits
    if not (port.isascii() and port.isdigit()) or len(digits) > 5 or int(digits) > 65535:
        return None
    return name.rstrip("."), int(digits)


def normal_origin(value: str) -> str | None:
    """``scheme://host:port`` with the default port made explicit; None for ``null`` or junk."""
    try:
        parts = urlsplit(value.strip().lower())
        port = parts.port
    except ValueError:
        return None
    if parts.scheme not in DEFAULT_PORTS or not parts.hostname:
        return None
    host = f"[{parts.hostname}]" if ":" in parts.hostname else parts.hostname
    return f"{parts.scheme}://{host}:{port or DEFAULT_PORTS[parts.scheme]}"


def same_origin(origin: str, host: str) -> bool:
    """Whether ``origin`` names the host and port the request was sent to (``Host``)."""
    norm, parsed = normal_origin(origin), split_host(host)
    if norm is None or parsed is None:
        return False
    scheme = norm.split(":", 1)[0]
    name = f"[{parsed[0]}]" if ":" in parsed[0] else parsed[0]
    return norm == f"{scheme}://{name}:{parsed[1] or DEFAULT_PORTS[scheme]}"


class CrossSiteMiddleware:
    """Host and Origin checks and CORS. ``hosts=None``: no Host check (in-process clients)."""

    def __init__(
        self, app: ASGIApp, *, hosts: Collection[str] | None, origins: Collection[str]
    ) -> None:
        self.app = app
        self.hosts = None if hosts is None or "*" in hosts else frozenset(hosts)
        self.origins = frozenset(origins)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope["headers"])
        host = headers.get(b"host", b"").decode("latin-1")
        rid = str(scope.get("state", {}).get("request_id", ""))
        if self.hosts is not None and scope["path"] not in EXEMPT_PATHS:
            parsed = split_host(host)
            if parsed is None or parsed[0] not in self.hosts:
                reason = f"{fields.show(host)} is not an allowed host; see CELLDEPTH_ALLOWED_HOSTS"
                await refuse(send, rid, 421, "misdirected-request", "Host", reason)
                return
        raw = headers.get(b"origin")
        if raw is None:
            await self.app(scope, receive, send)
            return
        origin = raw.decode("latin-1")
        listed = "*" in self.origins or normal_origin(origin) in self.origins
        preflight = scope["method"] == "OPTIONS" and b"access-control-request-method" in headers
        if preflight and listed:
            await send_preflight(send, raw)
            return
        if preflight or (
            not listed and scope["method"] not in SAFE_METHODS and not same_origin(origin, host)
        ):
            reason = f"{fields.show(origin)} may not call this API; see CELLDEPTH_ALLOWED_ORIGINS"
            await refuse(send, rid, 403, "forbidden", "Origin", reason)
            return
        await self.app(scope, receive, with_cors(send, raw) if listed else send)


def with_cors(send: Send, origin: bytes) -> Send:
    """``send`` that adds Access-Control-Allow-Origin (``origin``) to the response."""

    async def wrapped(message: Message) -> None:
        if message["type"] == "http.response.start":
            message["headers"] = [
                *message.get("headers", []),
                (b"access-control-allow-origin", origin),
                (b"access-control-expose-headers", EXPOSED),
                (b"vary", b"Origin"),
            ]
        await send(message)

    return wrapped


async def send_preflight(send: Send, origin: bytes) -> None:
    headers = [(b"access-control-allow-origin", origin), (b"vary", b"Origin"), *CORS_HEADERS]
    await send({"type": "http.response.start", "status": 204, "headers": headers})
    await send({"type": "http.response.body", "body": b""})


async def refuse(send: Send, rid: str, status: int, slug: str, field: str, reason: str) -> None:
    """Answer ``status`` problem+json naming ``field`` without calling the app."""
    title = {421: "Misdirected request", 403: "Forbidden"}[status]
    detail = f"{field}: {reason}"
    body = json.dumps(problem_body(status, slug, title, detail, rid, [FieldError(field, reason)]))
    headers = [(b"content-type", PROBLEM_JSON.encode())]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body.encode()})
