"""JSON logs: one object per line on stderr (``ts``, ``level``, ``logger``, ``msg`` + fields)."""

from __future__ import annotations

import json
import logging
import sys
import time
from collections.abc import Callable
from typing import Any


class JsonFormatter(logging.Formatter):
    """Formats a record as one JSON line; ``extra={"fields": {...}}`` adds top-level keys."""

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {
            "ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
            + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            out.update(fields)
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str, ensure_ascii=False)


# Loggers whose warnings can repeat per connection (a flood of them must not flood the log).
RATE_LIMITED = ("asyncio", "uvicorn.error", "celldepth.connections")


def suppressed() -> dict[str, int]:
    """Records the RATE_LIMITED loggers dropped and have not yet counted in a line, by kind."""
    out: dict[str, int] = {}
    for name in RATE_LIMITED:
        for found in logging.getLogger(name).filters:
            if isinstance(found, RateLimitFilter):
                out.update(found.pending())
    return out


def configure(level: str = "info") -> None:
    """Route the root logger (and uvicorn's) to JSON lines on stderr; warnings of the
    RATE_LIMITED loggers at most once per 10 s per kind (RateLimitFilter)."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter())
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        logging.getLogger(name).handlers[:] = []
        logging.getLogger(name).propagate = True
    for name in RATE_LIMITED:
        logger = logging.getLogger(name)
        logger.filters[:] = [f for f in logger.filters if not isinstance(f, RateLimitFilter)]
        logger.addFilter(RateLimitFilter())


class RateLimitFilter(logging.Filter):
    """A logger's warnings and errors of one kind (logger + first line of the message) pass at
    most once per ``every_s`` seconds; the next one to pass carries ``suppressed``: how many
    were dropped meanwhile. Lower levels always pass. ``clock`` returns seconds (monotonic)."""

    MAX_KINDS = 256

    def __init__(self, every_s: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__()
        self.every_s = every_s
        self.clock = clock
        self._kinds: dict[str, list[float]] = {}  # kind -> [last passed, suppressed since]

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < logging.WARNING:
            return True
        kind = record.name + ":" + str(record.msg).split("\n", 1)[0][:200]
        now = self.clock()
        state = self._kinds.get(kind)
        if state is not None and now - state[0] < self.every_s:
            state[1] += 1
            return False
        if state is None and len(self._kinds) >= self.MAX_KINDS:
            self._kinds.clear()
        suppressed = int(state[1]) if state is not None else 0
        self._kinds[kind] = [now, 0]
        fields = getattr(record, "fields", None)
        record.fields = {**(fields if isinstance(fields, dict) else {}), "suppressed": suppressed}
        return True

    def pending(self) -> dict[str, int]:
        """{kind: records dropped since its last line} for every kind with some."""
        return {kind: int(state[1]) for kind, state in self._kinds.items() if state[1]}
