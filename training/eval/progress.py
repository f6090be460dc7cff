"""Progress bars for evaluation and tuning: tqdm on a terminal, nothing otherwise.

``bar(items, desc, quiet)`` wraps an iterable in a tqdm bar on stderr (one step per scene)
when stderr is a terminal and ``quiet`` is false; in logs, CI and tests it is the iterable
itself.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


def bar(
    items: Iterable[T], desc: str, quiet: bool = False, total: int | None = None
) -> Iterator[T]:
    """``items`` with a per-item bar (tqdm's ``disable=None``: off when stderr is no TTY)."""
    return iter(
        tqdm(
            items,
            desc=desc,
            total=total,
            unit="scene",
            leave=False,
            disable=True if quiet else None,
        )
    )
