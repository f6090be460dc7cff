"""Weak-supervision losses: L1 at contacts and edge-aware smoothness.

Contacts of a batch are padded to a common length: ``points`` (B, K, 3) float32 with
columns x, y (pixels, x = column, y = row, pixel centres at integers) and height (µm),
and ``mask`` (B, K) bool marking the real ones.

Total loss (weights from TrainConfig)::

    w_heldout * L1(depth @ held-out)                       # what makes the net *complete*
  + w_init    * L1(init  @ held-out) + w_aux * mean_k L1(aux_k @ held-out)   # deep supervision
  + w_input   * (L1(init @ input) + L1(depth @ input))     # the paper's 70 % term
  + w_smooth  * edge-aware smoothness of depth
  + w_uncertainty * Laplace NLL(depth, sigma @ held-out)    # only for a model with a σ head
  + w_calib   * L1(calibrated @ held-out)                  # only with the ridge calibration

The NLL, mean of log(2σ) + |depth − height|/σ at the held-out contacts, trains the σ head
(training/modeling/model.py, ``uncertainty``); with ``detach_nll_depth`` (the default) the depth
enters it detached, so the height head keeps exactly its L1 terms and cannot trade accuracy for
a smaller NLL.

Contact model (``LossWeights.tip_offsets``): a contact reads the *maximum* height under the
pipette tip's disc (the rim touches first on a slope; rig-facts), not the height at its
centre. With offsets given, each map is max-filtered over that disc before it is sampled at
the contacts, so the network learns the surface h rather than its tip-dilated version;
without (the default, and the bundled 1.x models) maps are sampled at the point.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from celldepth.training.config import TrainConfig


@dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms (see module docstring); the defaults are TrainConfig's
    ``w_*`` and ``edge_alpha`` (training/config.py owns them)."""

    heldout: float = TrainConfig.w_heldout
    init: float = TrainConfig.w_init
    aux: float = TrainConfig.w_aux
    input: float = TrainConfig.w_input
    smooth: float = TrainConfig.w_smooth
    edge_alpha: float = TrainConfig.edge_alpha
    tip_offsets: tuple[tuple[int, int], ...] | None = None  # (dy, dx) of the tip disc
    # weight of the Laplace NLL (used when the model outputs "sigma")
    uncertainty: float = TrainConfig.w_uncertainty
    detach_nll_depth: bool = True  # the NLL does not move the depth (module docstring)
    calib: float = TrainConfig.w_calib  # the per-image ridge map (used when it is output)


def tip_disc_offsets(tip_diameter_um: float, pixel_size_um: float) -> tuple[tuple[int, int], ...]:
    """(dy, dx) pixel offsets of the tip disc: pixel centres within r + 0.5 px of the tip
    centre, r = tip_diameter / pixel_size / 2 — the simulator's contact model
    (celldepth.training.sim.contacts_sim.tip_max_map). 0.5 µm at 0.293 µm/px: the centre and its 4
    neighbours."""
    r = tip_diameter_um / pixel_size_um / 2.0 + 0.5
    k = int(r)
    return tuple(
        (dy, dx) for dy in range(-k, k + 1) for dx in range(-k, k + 1) if dy * dy + dx * dx <= r * r
    )


def tip_max(maps: torch.Tensor, offsets: tuple[tuple[int, int], ...]) -> torch.Tensor:
    """Max of ``maps`` (B, 1, H, W) over the disc ``offsets`` around each pixel (edges
    replicated), the height a tip centred there would read."""
    k = max(max(abs(dy), abs(dx)) for dy, dx in offsets)
    if k == 0:
        return maps
    h, w = maps.shape[-2:]
    padded = F.pad(maps, (k, k, k, k), mode="replicate")
    out = maps
    for dy, dx in offsets:
        if dy or dx:
            out = torch.maximum(out, padded[..., k + dy : k + dy + h, k + dx : k + dx + w])
    return out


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


def contact_laplace_nll(
    depth: torch.Tensor, sigma: torch.Tensor, points: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """Mean Laplace NLL log(2σ) + |depth − height|/σ over real contacts; 0 with none.

    ``depth``, ``sigma`` (B, 1, H, W) µm (σ > 0); ``points``/``mask`` as :func:`contact_l1`.
    """
    if points.shape[1] == 0:
        return sigma.sum() * 0.0
    err = (sample_at(depth, points) - points[..., 2]).abs()
    s = sample_at(sigma, points)
    nll = torch.log(2.0 * s) + err / s
    m = mask.to(nll.dtype)
    return (nll * m).sum() / m.sum().clamp(min=1.0)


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
    smooth = edge_aware_smoothness(depth, batch["image"], weights.edge_alpha)
    if weights.tip_offsets is not None:  # what a tip would read (module docstring)
        depth, init = tip_max(depth, weights.tip_offsets), tip_max(init, weights.tip_offsets)
        aux = [tip_max(a, weights.tip_offsets) for a in aux]
    hp, hm = batch["held_points"], batch["held_mask"]
    ip, im = batch["input_points"], batch["input_mask"]
    held = contact_l1(depth, hp, hm)
    held_init = contact_l1(init, hp, hm)
    held_aux = torch.stack([contact_l1(a, hp, hm) for a in aux]).mean() if aux else held * 0.0
    given = contact_l1(init, ip, im) + contact_l1(depth, ip, im)
    total = (
        weights.heldout * held
        + weights.init * held_init
        + weights.aux * held_aux
        + weights.input * given
        + weights.smooth * smooth
    )
    sigma = outputs.get("sigma")
    nll = None
    if isinstance(sigma, torch.Tensor):
        target = depth.detach() if weights.detach_nll_depth else depth
        nll = contact_laplace_nll(target, sigma, hp, hm)
        total = total + weights.uncertainty * nll
    calibrated = outputs.get("calibrated")
    calib = None
    if isinstance(calibrated, torch.Tensor):
        if weights.tip_offsets is not None:
            calibrated = tip_max(calibrated, weights.tip_offsets)
        calib = contact_l1(calibrated, hp, hm)
        total = total + weights.calib * calib
    parts = {
        "loss": float(total.detach()),
        "heldout_l1": float(held.detach()),
        "heldout_init_l1": float(held_init.detach()),
        "heldout_aux_l1": float(held_aux.detach()),
        "input_l1": float(given.detach()),
        "smooth": float(smooth.detach()),
    }
    if nll is not None:
        parts["heldout_nll"] = float(nll.detach())
    if calib is not None:
        parts["heldout_calib_l1"] = float(calib.detach())
    return total, parts
