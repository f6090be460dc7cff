"""Bounded admission: at most ``limit`` requests in the engine (running + waiting), never a queue
that grows without bound. A full engine answers at once (REST 429, gRPC RESOURCE_EXHAUSTED)."""

from __future__ import annotations

import threading
from types import TracebackType

from celldepth.core.errors import NotReady, Overloaded


class Slot:
    """One admitted request; release exactly once (idempotent), usable as a context manager."""

    def __init__(self, admission: Admission) -> None:
        self._admission = admission
        self._released = False
        self._lock = threading.Lock()

    def release(self) -> None:
        with self._lock:
            if self._released:
                return
            self._released = True
        self._admission._release()

    def __enter__(self) -> Slot:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()


class Admission:
    """Counting gate with a non-blocking acquire; ``close()`` stops new admissions (drain)."""

    def __init__(self, limit: int, retry_after_s: float = 1.0) -> None:
        if limit < 1:
            raise ValueError("limit must be >= 1")
        self.limit = limit
        self.retry_after_s = retry_after_s
        self._inflight = 0
        self._closed = False
        self._cond = threading.Condition()

    @property
    def inflight(self) -> int:
        return self._inflight

    def try_acquire(self) -> Slot:
        """Admit one request or raise Overloaded (full) / NotReady (draining) immediately."""
        with self._cond:
            if self._closed:
                raise NotReady("server is shutting down; retry on another instance")
            if self._inflight >= self.limit:
                raise Overloaded(
                    f"{self._inflight} requests in progress (limit {self.limit}); retry later",
                    retry_after_s=self.retry_after_s,
                )
            self._inflight += 1
        return Slot(self)

    def check(self) -> None:
        """Raise what try_acquire would, without admitting: lets a transport refuse before it
        reads a large body (the real admission still happens in try_acquire)."""
        self.try_acquire().release()

    def _release(self) -> None:
        with self._cond:
            self._inflight -= 1
            self._cond.notify_all()

    def close(self) -> None:
        """Refuse new requests from now on; admitted ones keep running."""
        with self._cond:
            self._closed = True

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until no request is admitted; False if the timeout ran out first."""
        with self._cond:
            return self._cond.wait_for(lambda: self._inflight == 0, timeout)
