"""Distillation of the test-time ensemble into one pass (``--distill-tta MODE``).

The engine can average a model over the symmetries of ``service.core.symmetry`` (``tta``); that
costs 2-8 passes. With ``distill_tta`` set, training adds

    w_distill · mean |depth_student − ensemble_MODE(teacher)|

on the training crops, where the teacher is a frozen network (``distill_teacher``: a training
checkpoint or an exported weights-only ``NAME.pt``) and its ensemble is computed on the same
inputs, each pass's answer mapped back. Supervision stays weak: the teacher itself learned from
contacts only, and the contact terms of the loss are unchanged.
"""

from __future__ import annotations

import torch
from torch import nn

from service.core.symmetry import MODES, Symmetry, check_mode
from training.export.weights import load_weights
from training.modeling.build import build_from_config

MAP_KEYS = ("image", "sparse", "weight", "fill")


def forward(s: Symmetry, x: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) -> transformed (B, C, W, H when transposed); as Symmetry.forward."""
    out = x.transpose(-1, -2) if s.transpose else x
    if s.flip_rows:
        out = out.flip(-2)
    if s.flip_cols:
        out = out.flip(-1)
    return out


def inverse(s: Symmetry, x: torch.Tensor) -> torch.Tensor:
    """Undo :func:`forward`."""
    out = x
    if s.flip_cols:
        out = out.flip(-1)
    if s.flip_rows:
        out = out.flip(-2)
    return out.transpose(-1, -2) if s.transpose else out


@torch.no_grad()
def ensemble(net: nn.Module, batch: dict[str, torch.Tensor], mode: str) -> torch.Tensor:
    """Mean over MODES[mode] of ``net``'s depth (B, 1, H, W) µm on the transformed maps,
    mapped back (square crops, or non-transposing modes, keep H, W)."""
    outs = []
    for s in MODES[check_mode(mode, "distill_tta")]:
        maps = [forward(s, batch[k]) for k in MAP_KEYS]
        outs.append(inverse(s, net(*maps)["depth"]))
    return torch.stack(outs).mean(0)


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
