"""Wall time of named steps: ``with stage(timings, "infer"): ...`` adds milliseconds.

The engine (decode, validate, fill, plan) and the predictor (rescale, augment,
infer, uncertainty, correct, restore) time their steps with it; the names are the ``stage``
label of the engine's metrics and the keys of an answer's ``timings_ms``.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def stage(timings: dict[str, float], name: str) -> Iterator[None]:
    """Add the wall time of the ``with`` body to ``timings[name]`` (ms)."""
    start = time.perf_counter()
    try:
        yield
    finally:
        timings[name] = timings.get(name, 0.0) + (time.perf_counter() - start) * 1000.0
