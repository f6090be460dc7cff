"""Test-time symmetry ensemble: run a model on flipped/transposed copies of its inputs and
average the answers mapped back (numpy only; the caller supplies the model call).

A height map does not care which way the camera's rows run, so every map the network
produces from a mirrored scene is, mirrored back, an equally good estimate; their mean has
lower variance than any one of them. The contacts and the global fill are mirrored with
the image, so each pass sees the same data; the NSPN re-injects the contacts in every pass,
so the mean still reproduces them.

Modes (the model's metadata key ``tta``; the service setting ``CELLDEPTH_TTA`` overrides):

- ``none``: one pass.
- ``hflip``: identity + left-right mirror (2 passes).
- ``flip4``: identity, left-right, up-down, both (4 passes).
- ``d4``: the 4 of ``flip4`` and the same 4 transposed (8 passes; H and W swap inside).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np


@dataclass(frozen=True)
class Symmetry:
    """One element of the dihedral group on the last two axes: transpose first, then flips."""

    transpose: bool = False
    flip_rows: bool = False  # up-down
    flip_cols: bool = False  # left-right

    def forward(self, arr: np.ndarray) -> np.ndarray:
        """(..., H, W) -> the transformed array ((..., W, H) when transposed)."""
        out = np.swapaxes(arr, -1, -2) if self.transpose else arr
        if self.flip_rows:
            out = out[..., ::-1, :]
        if self.flip_cols:
            out = out[..., :, ::-1]
        return np.ascontiguousarray(out)

    def inverse(self, arr: np.ndarray) -> np.ndarray:
        """Undo :meth:`forward` (flips are their own inverse, then transpose back)."""
        out = arr
        if self.flip_cols:
            out = out[..., :, ::-1]
        if self.flip_rows:
            out = out[..., ::-1, :]
        if self.transpose:
            out = np.swapaxes(out, -1, -2)
        return np.ascontiguousarray(out)


_FLIPS = (
    Symmetry(),
    Symmetry(flip_cols=True),
    Symmetry(flip_rows=True),
    Symmetry(flip_rows=True, flip_cols=True),
)
MODES: dict[str, tuple[Symmetry, ...]] = {
    "none": _FLIPS[:1],
    "hflip": _FLIPS[:2],
    "flip4": _FLIPS,
    "d4": _FLIPS + tuple(Symmetry(True, s.flip_rows, s.flip_cols) for s in _FLIPS),
}


def check_mode(mode: object, where: str = "tta") -> str:
    """The mode name, lower-cased; ValueError naming ``where`` if it is not one of MODES."""
    name = str(mode).strip().lower() if isinstance(mode, str) else None
    if name not in MODES:
        raise ValueError(f"{where}: must be one of {', '.join(MODES)}, got {mode!r}")
    return name


def from_metadata(meta: dict[str, Any]) -> str:
    """The mode a model's decoded metadata asks for (key ``tta``; absent = ``none``)."""
    return check_mode(meta.get("tta", "none"), "model metadata 'tta'")


In = TypeVar("In")  # an input map: numpy.ndarray (the server) or torch.Tensor (distillation)
Out = TypeVar("Out")  # one pass's answer: a map, or a (depth, σ) pair


def passes(
    run: Callable[[dict[str, In]], Out],
    inputs: Mapping[str, In],
    mode: str,
    forward: Callable[[Symmetry, In], In],
    inverse: Callable[[Symmetry, Out], Out],
    where: str = "tta",
) -> Iterator[Out]:
    """The ensemble's passes in ``MODES[mode]`` order, the one loop every ensemble runs:
    ``run`` on each symmetry's transformed inputs (``forward``), its answer mapped back
    (``inverse``) to the inputs' (..., H, W) grid. ValueError naming ``where`` for an unknown
    mode."""
    for sym in MODES[check_mode(mode, where)]:
        yield inverse(sym, run({k: forward(sym, v) for k, v in inputs.items()}))


def _inverse_map(sym: Symmetry, out: np.ndarray) -> np.ndarray:
    return sym.inverse(np.asarray(out))


def ensemble(
    run: Callable[[dict[str, np.ndarray]], np.ndarray],
    inputs: dict[str, np.ndarray],
    mode: str,
) -> np.ndarray:
    """Mean of ``run`` over the mode's symmetries.

    inputs: arrays (..., H, W) (the network's image, sparse, weight, fill), untransformed.
    run: maps such a dict to one float map (..., H', W') for the dict's own H', W'.
    Returns float32 (..., H, W): the mean of each pass's answer mapped back.
    """
    syms = MODES[check_mode(mode)]
    if len(syms) == 1:  # the identity: no copies, no float64 accumulation on the hot path
        return np.asarray(run(inputs), dtype=np.float32)
    total: np.ndarray | None = None
    for out in passes(run, inputs, mode, Symmetry.forward, _inverse_map):
        total = out.astype(np.float64) if total is None else total + out
    assert total is not None
    return (total / len(syms)).astype(np.float32)
