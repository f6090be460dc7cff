"""Per-image ridge calibration: the image's appearance → height map, fitted at its contacts.

Every request brings ~50–300 labelled pixels, its contacts. A network that maps intensity to
height the way one renderer does cannot transfer to optics it never saw; one that learns *per
image* how this image's appearance relates to height can. :class:`RidgeCalibration` does that
inside the network, in closed form, with no contact ever entering its features:

1. features φ (B, K, h, w) at 1/``scale`` from the *image* encoder alone (its four scales
   resampled to 1/``scale``, concatenated, a 1×1 conv + BN): they never see a contact, so a
   fit at the contacts cannot read the answer off its own inputs;
2. per image, the contact-weighted mean and standard deviation of each feature standardize φ
   (φ̃ = (φ − μ) / s, statistics over the contact cells only);
3. ridge regression of the contact heights z on φ̃: (C + λI) w = r with C = Σ m φ̃ φ̃ᵀ / Σ m,
   r = Σ m φ̃ (z − z̄) / Σ m, z̄ the contacts' mean height and λ = softplus(ρ) a learned
   ridge strength (trained by the held-out loss, so the network itself picks how much to trust
   a fit from few contacts);
4. the calibrated map z̄ + w·φ̃ (B, 1, h, w) µm, upsampled bilinearly to the full frame.

The contact cells at 1/``scale`` come from the ``weight`` input as the NSPN does
(training/modeling/model.py ``_refine``): a cell's mask is the max of the contact-centre mask
over its block (centre pixels have weight 1, :func:`celldepth.core.augment.footprint`), its
height the mask-weighted mean. The K×K system is solved by :func:`spd_solve`, Gauss–Jordan
elimination unrolled over K pivots: exact for a symmetric positive definite matrix, made of
slices, products and sums only, so the same code trains in torch and exports to ONNX (no
linear-algebra operator exists there), and served maps need no torch.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from celldepth.training.modeling.blocks import conv_bn_relu

CENTRE_WEIGHT = 0.99  # ``weight`` ≥ this marks a contact's own pixel (footprint centre = 1)
RIDGE_INIT = 0.1  # λ before training (features are standardized: λ is relative to var 1)
MIN_MASS = 1e-3  # contact mass below this: no fit, the map is the contacts' mean (or 0)


def spd_solve(a: Tensor, b: Tensor) -> Tensor:
    """Solve a x = b for symmetric positive definite ``a`` (B, K, K) and ``b`` (B, K, 1).

    Gauss–Jordan without pivoting (stable for SPD matrices), unrolled over the K pivots:
    at pivot k, row k is divided by its pivot and removed from every other row. Returns x
    (B, K, 1), same dtype; differentiable; exports to ONNX as Slice/Div/Mul/Sub.
    """
    k = a.shape[-1]
    eye = torch.eye(k, dtype=a.dtype, device=a.device)
    for i in range(k):
        pivot = a[:, i : i + 1, i : i + 1]
        row = a[:, i : i + 1, :] / pivot
        rhs = b[:, i : i + 1, :] / pivot
        factor = a[:, :, i : i + 1] - eye[:, i : i + 1]  # (B, K, 1); row i: pivot − 1
        a = a - factor * row
        b = b - factor * rhs
    return b


def contact_cells(sparse: Tensor, weight: Tensor, scale: int) -> tuple[Tensor, Tensor]:
    """(mask, height) at 1/``scale`` from the full-resolution inputs (B, 1, H, W).

    mask (B, 1, H/s, W/s) in {0, 1}: the block holds a contact's centre pixel; height µm: the
    mean of the centre pixels' heights in the block (0 where none).
    """
    centre = (weight >= CENTRE_WEIGHT).to(sparse.dtype)
    if scale == 1:
        return centre, sparse * centre
    mass = F.avg_pool2d(centre, scale)
    height = F.avg_pool2d(centre * sparse, scale) / mass.clamp(min=1e-6)
    return F.max_pool2d(centre, scale), height


class RidgeCalibration(nn.Module):
    """Image features -> per-image ridge map (see the module docstring).

    ``channels``: the image encoder's widths at 1/2, 1/4, 1/8, 1/16; ``features``: K;
    ``scale``: the fit's resolution (1/``scale`` of the frame, 4 or 8).
    forward(feats, sparse, weight, size) with feats the encoder's four maps and sparse /
    weight (B, 1, H, W) -> calibrated map (B, 1, H, W) µm (not clamped).
    """

    def __init__(self, channels: tuple[int, ...], features: int, scale: int = 4) -> None:
        super().__init__()
        if scale not in (4, 8):
            raise ValueError(f"calibration scale must be 4 or 8, got {scale}")
        self.scale = scale
        self.project = nn.Sequential(
            conv_bn_relu(sum(channels), 2 * features, kernel=1),
            nn.Conv2d(2 * features, features, 1),
            nn.BatchNorm2d(features),
        )
        self.ridge = nn.Parameter(torch.tensor(math.log(math.expm1(RIDGE_INIT))))

    def features(self, feats: list[Tensor]) -> Tensor:
        """φ (B, K, H/s, W/s) from the encoder's maps at 1/2, 1/4, 1/8, 1/16."""
        target = feats[1].shape[-2:] if self.scale == 4 else feats[2].shape[-2:]
        parts = []
        for f in feats:
            if f.shape[-2] > target[0]:
                f = F.avg_pool2d(f, f.shape[-2] // target[0])
            elif f.shape[-2] < target[0]:
                f = F.interpolate(f, size=target, mode="bilinear", align_corners=False)
            parts.append(f)
        return self.project(torch.cat(parts, dim=1))

    def forward(self, feats: list[Tensor], sparse: Tensor, weight: Tensor) -> Tensor:
        phi = self.features(feats)
        mask, height = contact_cells(sparse, weight, self.scale)
        b, k = phi.shape[:2]
        m = mask.flatten(2)  # (B, 1, N)
        mass = m.sum(-1, keepdim=True).clamp(min=MIN_MASS)  # (B, 1, 1)
        x = phi.flatten(2)  # (B, K, N)
        z = height.flatten(2)  # (B, 1, N)
        mean = (x * m).sum(-1, keepdim=True) / mass
        xc = x - mean
        std = torch.sqrt((xc * xc * m).sum(-1, keepdim=True) / mass + 1e-4)
        xs = xc / std
        zbar = (z * m).sum(-1, keepdim=True) / mass
        xm = xs * m
        gram = torch.matmul(xm, xs.transpose(1, 2)) / mass  # (B, K, K)
        lam = F.softplus(self.ridge)
        gram = gram + lam * torch.eye(k, dtype=phi.dtype, device=phi.device)
        rhs = torch.matmul(xm, (z - zbar).transpose(1, 2)) / mass  # (B, K, 1)
        w = spd_solve(gram, rhs)
        fit = zbar + torch.matmul(w.transpose(1, 2), xs)  # (B, 1, N)
        fit = fit.reshape(b, 1, *phi.shape[-2:])
        return F.interpolate(fit, size=sparse.shape[-2:], mode="bilinear", align_corners=False)
