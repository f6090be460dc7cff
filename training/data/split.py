"""Seeded splits: a scene's contacts into input / held-out, and scenes into train / validation.

Contacts are (N, 3) float arrays x, y (px), height (µm). Every contact split draws ONE
permutation ``rng.permutation(N)`` and cuts it; the protocols differ only in where:

- :func:`holdout` (training samples, validation items, tuning sweeps): the first
  ``n_held = round(N · fraction)`` contacts of the permutation are held out. ``round`` is
  Python's (halves go to the even integer: N · fraction = 61.5 -> 62, 88.5 -> 88). The rest
  keeps the permutation's order, so ``rest[:k]`` (:func:`input_subset`) is a random k-subset.
- :func:`choose_inputs` (evaluation): the first ``min(count, N)`` are the input and every
  other contact is held out.

Same generator state, same points: same split, on any machine.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from celldepth.training.data.union import SceneSource

MIN_INPUTS = 3  # the engine refuses fewer (celldepth.core.contacts.validate)
VALIDATION_SALT = 104729  # seeds the scene split apart from every other use of the run's seed


def holdout(
    points: np.ndarray, fraction: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """(held (round(N·fraction), 3), rest (N − that, 3)) of ``points`` (N, 3), see module doc."""
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction: must be in [0, 1], got {fraction}")
    order = rng.permutation(len(points))
    n_held = round(len(points) * fraction)
    return points[order[:n_held]], points[order[n_held:]]


def input_subset(rest: np.ndarray, count: int, minimum: int = MIN_INPUTS) -> np.ndarray:
    """The first ``max(count, minimum)`` of ``rest`` (all of it when it has fewer)."""
    return rest[: max(int(count), minimum)]


def choose_inputs(
    points: np.ndarray, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """(given (min(count, N), 3), held (the other contacts)) of ``points`` (N, 3)."""
    order = rng.permutation(len(points))
    k = min(int(count), len(points))
    return points[order[:k]], points[order[k:]]


def split_scenes(names: Sequence[str], fraction: float, seed: int) -> tuple[list[str], list[str]]:
    """Seeded (train, validation) split of scene names.

    ``n_val = round(N · fraction)``, at least 1 when ``fraction > 0`` and at most N − 1; drawn
    without replacement from the sorted names by ``default_rng([seed, VALIDATION_SALT])``, so
    it depends on the set of names, not their order. Train keeps the input order; validation
    is sorted.
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction: must be in [0, 1], got {fraction}")
    n_val = min(max(round(len(names) * fraction), 1 if fraction > 0 else 0), len(names) - 1)
    rng = np.random.default_rng([seed, VALIDATION_SALT])
    val = set(rng.choice(sorted(names), size=max(n_val, 0), replace=False).tolist())
    return [n for n in names if n not in val], sorted(val)


def heldout_scenes(
    ds: SceneSource, names: list[str] | None, scenes: int, fraction: float = 0.3
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(image, held (M, 3), rest (N, 3)) per tuning scene, from contacts alone.

    The scenes: the first ``scenes`` of ``names`` that ``ds`` has (``names`` None: the
    dataset's last ``scenes``). Scene j's contacts: :func:`holdout` with ``default_rng(j)``.
    """
    pool = names if names is not None else ds.names[-scenes:]
    for j, name in enumerate([n for n in pool if n in ds.names][:scenes]):
        points = np.asarray(ds.contacts(name).points, dtype=np.float64)
        held, rest = holdout(points, fraction, np.random.default_rng(j))
        yield ds.image(name), held, rest
