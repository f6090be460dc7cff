"""Distillation of the test-time ensemble into one pass (``--distill-tta MODE``).

The engine can average a model over the symmetries of ``celldepth.core.symmetry`` (``tta``); that
costs 2-8 passes. With ``distill_tta`` set, training adds

    w_distill · mean |depth_student − ensemble_MODE(teacher)|

on the training crops, where the teacher is a frozen network (``distill_teacher``: a training
checkpoint or an exported weights-only ``NAME.pt``) and its ensemble is computed on the same
inputs, each pass's answer mapped back. Supervision stays weak: the teacher itself learned from
contacts only, and the contact terms of the loss are unchanged.

The torch transforms are not written again: :func:`forward` and :func:`inverse` move each pixel
where ``Symmetry.forward`` / ``.inverse`` move it (the numpy transform applied once to an index
grid, cached per shape), and :func:`ensemble` sums the passes in MODES order in float64 as
celldepth.core.symmetry.ensemble does, so the teacher's target is the served ensemble.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from functools import lru_cache

import numpy as np
import torch
from torch import nn

from celldepth.core import symmetry
from celldepth.core.symmetry import Symmetry
from celldepth.training.export.weights import load_weights
from celldepth.training.modeling.build import build_from_config

MAP_KEYS = ("image", "sparse", "weight", "fill")


@lru_cache(maxsize=64)  # 8 symmetries × 2 directions × a few crop shapes
def _order(sym: Symmetry, shape: tuple[int, int], back: bool, device: torch.device) -> torch.Tensor:
    """Flat source index (int64, on ``device``) of every pixel of ``Symmetry.forward`` (``back``:
    ``.inverse``) applied to an (h, w) grid: the numpy transform, recorded as a permutation."""
    grid = np.arange(shape[0] * shape[1], dtype=np.int64).reshape(shape)
    moved = sym.inverse(grid) if back else sym.forward(grid)
    return torch.from_numpy(moved.ravel()).to(device)


def _permuted(sym: Symmetry, x: torch.Tensor, back: bool) -> torch.Tensor:
    """(..., H, W) -> the transformed tensor ((..., W, H) when ``sym`` transposes)."""
    h, w = int(x.shape[-2]), int(x.shape[-1])
    out_shape = (w, h) if sym.transpose else (h, w)
    flat = x.flatten(-2)[..., _order(sym, (h, w), back, x.device)]
    return flat.reshape(*x.shape[:-2], *out_shape)


def forward(sym: Symmetry, x: torch.Tensor) -> torch.Tensor:
    """The torch form of ``Symmetry.forward`` on (..., H, W): the same pixels moved."""
    return _permuted(sym, x, back=False)


def inverse(sym: Symmetry, x: torch.Tensor) -> torch.Tensor:
    """The torch form of ``Symmetry.inverse``: undoes :func:`forward`."""
    return _permuted(sym, x, back=True)


def passes(
    run: Callable[[dict[str, torch.Tensor]], torch.Tensor],
    inputs: Mapping[str, torch.Tensor],
    mode: str,
) -> Iterator[torch.Tensor]:
    """The ensemble's passes in ``MODES[mode]`` order, as celldepth.core.symmetry.ensemble runs
    them: ``run`` on each symmetry's transformed inputs, its answer mapped back (..., H, W)."""
    yield from symmetry.passes(run, inputs, mode, forward, inverse, where="distill_tta")


@torch.no_grad()
def ensemble(net: nn.Module, batch: Mapping[str, torch.Tensor], mode: str) -> torch.Tensor:
    """Mean over MODES[mode] of ``net``'s depth (B, 1, H, W) µm on the transformed maps, mapped
    back: the passes summed in float64 in MODES order, as the engine averages them
    (celldepth.core.symmetry.ensemble); float32 out."""

    def run(maps: dict[str, torch.Tensor]) -> torch.Tensor:
        depth: torch.Tensor = net(*(maps[k] for k in MAP_KEYS))["depth"]
        return depth

    total, n = None, 0
    for out in passes(run, {k: batch[k] for k in MAP_KEYS}, mode):
        total = out.double() if total is None else total + out
        n += 1
    assert total is not None
    return (total / n).float()


def load_teacher(path: str, device: torch.device) -> nn.Module:
    """The frozen teacher network (eval mode, no gradients) from a checkpoint or NAME.pt."""
    state, config = load_weights(path)
    if config is None:
        raise ValueError(f"--distill-teacher: {path} has no model_config")
    net, _ = build_from_config(config)
    net.load_state_dict(state)
    for p in net.parameters():
        p.requires_grad_(False)
    return net.eval().to(device)


def distill_term(
    depth: torch.Tensor, teacher: nn.Module, batch: dict[str, torch.Tensor], mode: str
) -> torch.Tensor:
    """mean |depth (B, 1, H, W) − the teacher's ensemble| (µm), a scalar with gradient."""
    return (depth - ensemble(teacher, batch, mode)).abs().mean()
