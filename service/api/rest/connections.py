"""Connection-level limits of the REST server: uvicorn's h11 protocol, subclassed.

* Header timeout: a connection must deliver a request line and its headers within
  ``header_timeout_s`` of opening, or of the end of its previous response. Otherwise it is
  closed; with a 408 problem+json naming ``headers`` if part of a request had arrived.
  (uvicorn's own keep-alive timer closes a connection idle after a response sooner.)
* Connection limit: at most ``max_connections`` open. One more closes the connection idle
  longest (no request in progress: new, between keep-alive requests, or still sending its
  headers); when every connection has a request in progress it is answered 503 and closed.
* Send timeout: a client that does not read its answer is cut off. When the transport's write
  buffer fills (asyncio calls ``pause_writing``: the socket's buffers are full, the client
  reads slower than the server writes), the client has ``send_timeout_s`` to take it back
  down to the low-water mark (``resume_writing``). Otherwise the connection is reset (RST,
  not a FIN after the kernel's queue drains): the buffered answer is dropped, its memory
  and file released, and a handler waiting to send more is freed. The keep-alive and header
  timeouts only ``close()`` a connection, which asyncio holds open until its buffer drains.
* Open-file limit: ``fit_open_files`` raises the soft RLIMIT_NOFILE so that the limit, a
  few accept bursts (BACKLOG each) and RESERVED_FILES fit.

Each event is counted (``ConnectionLimits.counts``, and the ``celldepth_connection_events``
metric when a Metrics is given) and logged as a warning of ``celldepth.connections``, which
``logs.configure`` rate-limits (as it does asyncio's ``socket.accept() out of system
resource``): a flood of connections is a few log lines.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import socket
import struct
import uuid
from collections import OrderedDict
from typing import ClassVar

from uvicorn.protocols.http.h11_impl import H11Protocol

from celldepth.api.rest.errors import PROBLEM_JSON, problem_body
from celldepth.core.errors import FieldError
from celldepth.metrics import CONNECTION_EVENTS, Metrics

log = logging.getLogger("celldepth.connections")
RESERVED_FILES = 256  # model, logs, gRPC sockets, capture files, ...
# Listen backlog. asyncio also accepts up to this many sockets per loop iteration, and a
# closed connection's file is released a few iterations later: the open-file limit must hold
# ACCEPT_BURSTS backlogs more than the connection limit.
BACKLOG = 256
ACCEPT_BURSTS = 4
RESET_ON_CLOSE = struct.pack("ii", 1, 0)  # SO_LINGER on, 0 s: close() sends RST, drops the queue


def raw_problem(
    status: int,
    slug: str,
    title: str,
    detail: str,
    errors: list[FieldError] | None = None,
    headers: tuple[tuple[str, str], ...] = (),
) -> bytes:
    """A complete HTTP/1.1 problem+json response that closes the connection, as bytes."""
    body = json.dumps(problem_body(status, slug, title, detail, uuid.uuid4().hex, errors))
    lines = [
        f"HTTP/1.1 {status} {title}",
        f"content-type: {PROBLEM_JSON}",
        f"content-length: {len(body.encode())}",
        "connection: close",
        *(f"{k}: {v}" for k, v in headers),
    ]
    return ("\r\n".join(lines) + "\r\n\r\n" + body).encode()


class ConnectionLimits:
    """State shared by all connections of one server: who is idle (oldest first), counts."""

    def __init__(
        self,
        max_connections: int,
        header_timeout_s: float,
        send_timeout_s: float = math.inf,
        metrics: Metrics | None = None,
    ) -> None:
        self.max_connections = max_connections
        self.header_timeout_s = header_timeout_s
        self.send_timeout_s = send_timeout_s
        self.metrics = metrics
        self.live: set[GuardedH11Protocol] = set()
        self.idle: OrderedDict[GuardedH11Protocol, None] = OrderedDict()
        self.counts = dict.fromkeys(CONNECTION_EVENTS, 0)

    def make_room(self) -> bool:
        """Close the longest-idle connection if the newest one is one too many; False if none
        is idle (every other connection has a request in progress)."""
        if len(self.live) <= self.max_connections:
            return True
        if not self.idle:
            return False
        oldest, _ = self.idle.popitem(last=False)
        oldest.close_quietly()
        self.note("evicted", "connection limit reached: closed the longest-idle connection")
        return True

    def note(self, event: str, msg: str) -> None:
        self.counts[event] += 1
        if self.metrics is not None:
            self.metrics.connection_events.labels(event).inc()
        fields = {"open": len(self.live), "limit": self.max_connections, **self.counts}
        log.warning(msg, extra={"fields": fields})


class GuardedH11Protocol(H11Protocol):
    """uvicorn's h11 protocol with a header timeout, a send timeout and a connection limit
    (``limits``)."""

    limits: ClassVar[ConnectionLimits]
    _timer: asyncio.TimerHandle | None = None
    _send_timer: asyncio.TimerHandle | None = None
    _is_idle = False
    _partial = False

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self.limits.live.add(self)
        if not self.limits.make_room():
            self.limits.note("refused", "connection limit reached: every connection is busy")
            detail = f"{len(self.limits.live) - 1} connections busy; retry later"
            transport.write(
                raw_problem(
                    503, "unavailable", "Service Unavailable", detail, None, (("retry-after", "1"),)
                )
            )
            self.close_quietly()
            return
        self._become_idle()

    def connection_lost(self, exc: Exception | None) -> None:
        self._leave_idle()
        self._stop_send_timer()
        self.limits.live.discard(self)
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._is_idle:
            self._partial = True
        super().data_received(data)
        self._sync()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        self._sync()

    def pause_writing(self) -> None:
        """The write buffer is over its high-water mark: the client has send_timeout_s."""
        super().pause_writing()
        if self._send_timer is None and math.isfinite(self.limits.send_timeout_s):
            self._send_timer = self.loop.call_later(self.limits.send_timeout_s, self._send_timeout)

    def resume_writing(self) -> None:
        """Back under the low-water mark: the client is reading."""
        super().resume_writing()
        self._stop_send_timer()

    def close_quietly(self) -> None:
        """Close without an answer (idle connection, or after a raw answer was written)."""
        self._leave_idle()
        self.limits.live.discard(self)
        if not self.transport.is_closing():
            self.transport.close()

    # -- idle bookkeeping ----------------------------------------------------------------
    def _sync(self) -> None:
        if self.transport.is_closing():
            self._leave_idle()
            return
        idle = self.cycle is None or self.cycle.response_complete
        if idle and not self._is_idle:
            self._become_idle()
        elif not idle and self._is_idle:
            self._leave_idle()

    def _become_idle(self) -> None:
        self._is_idle = True
        self._partial = False
        self.limits.idle[self] = None
        self._timer = self.loop.call_later(self.limits.header_timeout_s, self._header_timeout)

    def _leave_idle(self) -> None:
        self._is_idle = False
        self.limits.idle.pop(self, None)
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _stop_send_timer(self) -> None:
        if self._send_timer is not None:
            self._send_timer.cancel()
            self._send_timer = None

    def _send_timeout(self) -> None:
        """The client left the answer unread for send_timeout_s: reset the connection."""
        self._send_timer = None
        sock = self.transport.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):  # already gone: abort() alone is enough
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, RESET_ON_CLOSE)
        limit = f"{self.limits.send_timeout_s:g} s"
        self.limits.note("send_timed_out", f"reset connections whose answer was unread for {limit}")
        self._leave_idle()
        self.limits.live.discard(self)
        self.transport.abort()

    def _header_timeout(self) -> None:
        self._timer = None
        if self.transport.is_closing():
            return
        if self._partial:
            limit = f"{self.limits.header_timeout_s:g} s"
            reason = f"request line and headers not complete within {limit}"
            answer = raw_problem(
                408, "request-timeout", "Request Timeout", reason, [FieldError("headers", reason)]
            )
            self.transport.write(answer)
        self.limits.note("timed_out", "closed connections that sent no complete request in time")
        self.close_quietly()


def protocol_class(limits: ConnectionLimits) -> type[GuardedH11Protocol]:
    """A GuardedH11Protocol subclass bound to ``limits`` (what uvicorn.Config's http takes)."""
    return type("GuardedH11Protocol", (GuardedH11Protocol,), {"limits": limits})


def fit_open_files(max_connections: int) -> int:
    """Raise the soft limit of open files (up to the hard limit) to hold ``max_connections``
    plus ACCEPT_BURSTS * BACKLOG plus RESERVED_FILES; returns the connection limit that fits
    (``max_connections`` or less, with a warning)."""
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return max_connections
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    extra = ACCEPT_BURSTS * BACKLOG + RESERVED_FILES
    wanted = max_connections + extra
    if soft != resource.RLIM_INFINITY and soft < wanted:
        target = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
        resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
        soft = target
    if soft == resource.RLIM_INFINITY or soft >= wanted:
        return max_connections
    fits = min(max_connections, max(soft // 2, soft - extra))  # a burst may hit the limit
    log.warning(
        "open-file limit %d (hard %d) is too low for %d connections: serving at most %d",
        soft,
        hard,
        max_connections,
        fits,
    )
    return fits
