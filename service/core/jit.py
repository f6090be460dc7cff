"""The one place celldepth.core touches numba: a ``njit`` with celldepth's settings.

Compiled functions use NumPy's error model (a float division by zero gives inf/nan, as in
the vectorized code, instead of raising) and release the GIL (the service's workers are
threads). Compiled code is cached on disk beside the module when that folder is writable,
else in ``$NUMBA_CACHE_DIR`` or the user's cache folder; when none of them is writable
(a read-only container without a home), functions compile once per process instead.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])


def njit(func: F) -> F:
    """Compile ``func`` in nopython mode (lazily, on its first call)."""
    options: dict[str, Any] = {"error_model": "numpy", "nogil": True}
    try:
        return numba.njit(cache=True, **options)(func)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(cache=False, **options)(func)
