"""Weak-supervision losses: L1 at contacts and edge-aware smoothness.

Contacts of a batch are padded to a common length: ``points`` (B, K, 3) float32 with
columns x, y (pixels, x = column, y = row, pixel centres at integers) and height (µm),
and ``mask`` (B, K) bool marking the real ones.

Total loss (weights from TrainConfig)::

    w_heldout * L1(depth @ held-out)                       # what makes the net *complete*
  + w_init    * L1(init  @ held-out) + w_aux * mean_k L1(aux_k @ held-out)   # deep supervision
  + w_input   * (L1(init @ input) + L1(depth @ input))     # the paper's 70 % term
  + w_smooth  * edge-aware smoothness of depth
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms (see module docstring)."""

    heldout: float = 1.0
    init: float = 0.5
    aux: float = 0.25
    input: float = 0.1
    smooth: float = 0.02
    edge_alpha: float = 10.0


def sample_at(maps: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Bilinear sample of ``maps`` (B, 1, H, W) at ``points`` (B, K, >=2) pixel x, y -> (B, K).

    Pixel centres at integer coordinates (``align_corners=True``); points outside are
    clamped to the border.
    """
    _, _, h, w = maps.shape
    gx = points[..., 0] / max(w - 1, 1) * 2.0 - 1.0
    gy = points[..., 1] / max(h - 1, 1) * 2.0 - 1.0
    grid = torch.stack([gx, gy], dim=-1).unsqueeze(1)  # (B, 1, K, 2)
    out = F.grid_sample(maps, grid, mode="bilinear", padding_mode="border", align_corners=True)
    return out[:, 0, 0, :]


def contact_l1(maps: torch.Tensor, points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean |map(x, y) - height| over real contacts of the batch (µm); 0 when there are none."""
    if points.shape[1] == 0:
        return maps.sum() * 0.0
    err = (sample_at(maps, points) - points[..., 2]).abs()
    m = mask.to(err.dtype)
    return (err * m).sum() / m.sum().clamp(min=1.0)


def edge_aware_smoothness(depth: torch.Tensor, image: torch.Tensor, alpha: float) -> torch.Tensor:
    """Mean of |∂x d|·exp(−α|∂x I|) + |∂y d|·exp(−α|∂y I|) (µm per pixel).

    ``depth`` and ``image`` are (B, 1, H, W); ``image`` is the normalized network input.
    """
    ddx = (depth[..., :, 1:] - depth[..., :, :-1]).abs()
    ddy = (depth[..., 1:, :] - depth[..., :-1, :]).abs()
    idx = (image[..., :, 1:] - image[..., :, :-1]).abs()
    idy = (image[..., 1:, :] - image[..., :-1, :]).abs()
    return (ddx * torch.exp(-alpha * idx)).mean() + (ddy * torch.exp(-alpha * idy)).mean()


def weak_supervision_loss(
    outputs: dict[str, torch.Tensor | list[torch.Tensor]],
    batch: dict[str, torch.Tensor],
    weights: LossWeights,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Total loss and its parts (floats, for logging).

    ``outputs``: the model's dict ("depth", "init", "aux"); ``batch`` holds "image",
    "held_points"/"held_mask" and "input_points"/"input_mask" (see module docstring).
    """
    depth = outputs["depth"]
    init = outputs.get("init", depth)
    aux = outputs.get("aux", [])
    assert isinstance(depth, torch.Tensor) and isinstance(init, torch.Tensor)
    assert isinstance(aux, list)
    hp, hm = batch["held_points"], batch["held_mask"]
    ip, im = batch["input_points"], batch["input_mask"]
    held = contact_l1(depth, hp, hm)
    held_init = contact_l1(init, hp, hm)
    held_aux = torch.stack([contact_l1(a, hp, hm) for a in aux]).mean() if aux else held * 0.0
    given = contact_l1(init, ip, im) + contact_l1(depth, ip, im)
    smooth = edge_aware_smoothness(depth, batch["image"], weights.edge_alpha)
    total = (
        weights.heldout * held
        + weights.init * held_init
        + weights.aux * held_aux
        + weights.input * given
        + weights.smooth * smooth
    )
    parts = {
        "loss": float(total.detach()),
        "heldout_l1": float(held.detach()),
        "heldout_init_l1": float(held_init.detach()),
        "heldout_aux_l1": float(held_aux.detach()),
        "input_l1": float(given.detach()),
        "smooth": float(smooth.detach()),
    }
    return total, parts
