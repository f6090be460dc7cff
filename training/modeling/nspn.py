"""Non-local spatial propagation (NSPN), after NLSPN (Park et al., ECCV 2020).

Per pixel the guidance features predict 8 neighbour offsets (added to the 3×3 ring), 8
affinities and a confidence map. Affinities use a learnable normalization of NLSPN's
tanh/γ form, aff = (1 + tanh(a))/(2γ) (γ learnable, initially 8), times the confidence
sampled at the same offset points as the depth, divided by max(1, Σ|aff|) so that
Σ|aff| ≤ 1. The centre weight is 1 − Σ_k aff_k·valid_k, where valid_k is the in-image
fraction of tap k's bilinear footprint: samples outside the image read zero, and this keeps
a constant map constant up to the borders.

Why non-negative: with NLSPN's signed aff = tanh(a)/γ the row sums stay 1 but
|centre| + Σ|aff| reaches 1 + 2·Σ|negative aff|, so a step can amplify a checkerboard up to
3×, and repeated steps compound it. With aff ≥ 0 every step is a convex combination (maximum
principle): the output stays within the range of the initial map and the contacts for any
number of iterations. The growth of a checkerboard under random guidance, both ways, is
measured by benchmarks/bench_layers.py (docs/performance.md, "Layer choices").

Sampling is bilinear with ONNX DeformConv semantics (corners outside the image read zero),
formulated for speed: the 8×4 corner indices and weights of every pixel are computed once
(the offsets do not change between iterations), so one step is a gather (ONNX
``GatherElements``), a multiply and a sum, identical in training and in the exported graph.
The ONNX DeformConv op with an all-ones 3×3 weight and the affinities as its mask computes the
same step, but recomputes the bilinear footprint of every tap at every step; the two are
timed against each other by benchmarks/bench_layers.py (docs/performance.md, "Layer
choices").

The iteration count is fixed and the loop is plain Python, so export unrolls it. Contacts are
re-injected before each step and once more after the last: d ← (1 − w)·d + w·sparse, with w
the local-spread weight, so where w = 1 the output equals the contact heights.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

NEIGHBOURS = 8
AFFINITY_BIAS = -0.7  # initial logit: (1 + tanh(-0.7))/2 ≈ 0.2
_RING = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))  # (dy, dx)


@dataclass
class Ring:
    """Bilinear footprints of the 8 ring taps of every pixel, computed once per forward.

    idx (B, 32·H·W) int64 flat pixel index of each tap's 4 corners (tap-major, corner-minor,
    then pixel); w (B, 32, H·W) the bilinear corner weights, 0 for corners outside the image.
    """

    idx: Tensor
    w: Tensor


def ring_footprint(offsets: Tensor) -> Ring:
    """offsets (B, 16, H, W): (dy, dx) of each ring tap relative to its 3×3 position, pixels."""
    b, _, h, w = offsets.shape
    dev, dt = offsets.device, offsets.dtype
    base = torch.tensor(_RING, device=dev, dtype=dt)  # (8, 2)
    off = offsets.reshape(b, NEIGHBOURS, 2, h, w)
    rows = torch.arange(h, device=dev, dtype=dt).view(1, 1, h, 1)
    cols = torch.arange(w, device=dev, dtype=dt).view(1, 1, 1, w)
    py = off[:, :, 0] + base[:, 0].view(1, NEIGHBOURS, 1, 1) + rows  # (B, 8, H, W)
    px = off[:, :, 1] + base[:, 1].view(1, NEIGHBOURS, 1, 1) + cols
    y0, x0 = torch.floor(py), torch.floor(px)
    fy, fx = py - y0, px - x0
    idx, wts = [], []
    for dy, wy in ((0, 1.0 - fy), (1, fy)):
        yi = y0 + dy
        for dx, wx in ((0, 1.0 - fx), (1, fx)):
            xi = x0 + dx
            inside = (yi >= 0) & (yi <= h - 1) & (xi >= 0) & (xi <= w - 1)
            idx.append(yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1))
            wts.append(wy * wx * inside.to(dt))
    flat_idx = torch.stack(idx, dim=2).reshape(b, -1).long()  # (B, 8·4·H·W)
    return Ring(flat_idx, torch.stack(wts, dim=2).reshape(b, 4 * NEIGHBOURS, h * w))


def gather_corners(x: Tensor, ring: Ring) -> Tensor:
    """x (B, 1, H, W) -> its values at every tap corner (B, 32, H·W)."""
    b = x.shape[0]
    flat = x.reshape(b, -1)
    return torch.gather(flat, 1, ring.idx).view(b, 4 * NEIGHBOURS, -1)


def sample_ring(x: Tensor, ring: Ring) -> Tensor:
    """Bilinear samples of x (B, 1, H, W) at the 8 ring points -> (B, 8, H·W), zero outside."""
    b = x.shape[0]
    return (gather_corners(x, ring) * ring.w).view(b, NEIGHBOURS, 4, -1).sum(dim=2)


def reinject(d: Tensor, sparse: Tensor, weight: Tensor) -> Tensor:
    """d ← (1 − w)·d + w·sparse; all (B, 1, H, W), µm and weight in [0, 1]."""
    return d + weight * (sparse - d)


def propagate(
    d: Tensor,
    ring: Ring,
    aff: Tensor,
    centre: Tensor,
    sparse: Tensor,
    weight: Tensor,
    iterations: int,
) -> Tensor:
    """Run ``iterations`` steps d ← centre·d + Σ_k aff_k·d(ring point k), contacts re-injected
    before each step and once after the last.

    d, sparse, weight (B, 1, H, W); aff (B, 8, H·W) ring affinities; centre (B, 1, H·W).
    Returns (B, 1, H, W).
    """
    b = d.shape[0]
    coef = (aff.unsqueeze(2) * ring.w.view(b, NEIGHBOURS, 4, -1)).view(b, 4 * NEIGHBOURS, -1)
    for _ in range(iterations):
        d = reinject(d, sparse, weight)
        step = (gather_corners(d, ring) * coef).sum(dim=1, keepdim=True) + centre * d.view(b, 1, -1)
        d = step.view_as(d)
    return reinject(d, sparse, weight)


class NSPN(nn.Module):
    """Learned non-local propagation of an initial depth map.

    forward(init (B,1,H,W) µm, guide (B,C,H,W) features, sparse (B,1,H,W) µm, weight
    (B,1,H,W) in [0,1]) -> refined depth (B,1,H,W) µm (not clamped).
    """

    def __init__(self, guide_ch: int, iterations: int = 6) -> None:
        super().__init__()
        self.iterations = iterations
        # 16 offsets (dy, dx per ring tap), 8 affinity logits, 1 confidence logit
        self.head = nn.Conv2d(guide_ch, 2 * NEIGHBOURS + NEIGHBOURS + 1, 1)
        with torch.no_grad():
            self.head.weight.mul_(0.1)
            self.head.bias.zero_()  # type: ignore[union-attr]
        with torch.no_grad():  # start close to identity: each aff ≈ 0.2/8, Σ aff ≈ 0.2
            self.head.bias[2 * NEIGHBOURS : 3 * NEIGHBOURS] = AFFINITY_BIAS  # type: ignore[index]
        self.gamma = nn.Parameter(torch.tensor(float(NEIGHBOURS)))

    def coefficients(self, guide: Tensor) -> tuple[Ring, Tensor, Tensor]:
        """Guidance (B, C, H, W) -> ring footprints, affinities (B, 8, H·W), centre (B, 1, H·W)."""
        # the coefficients are slices and reshapes of raw's channels: views in the default
        # layout, copies (and slower gradients) in the channels-last one of the decoder's maps
        raw = self.head(guide.contiguous())
        b = raw.shape[0]
        ring = ring_footprint(raw[:, : 2 * NEIGHBOURS])
        logits = raw[:, 2 * NEIGHBOURS : 3 * NEIGHBOURS].reshape(b, NEIGHBOURS, -1)
        conf = torch.sigmoid(raw[:, 3 * NEIGHBOURS :])
        # as NLSPN: no offset gradient through the confidence sampling
        conf_ring = Ring(ring.idx, ring.w.detach())
        conf_k = sample_ring(conf, conf_ring)
        valid_k = ring.w.detach().view(b, NEIGHBOURS, 4, -1).sum(dim=2)
        aff = (1.0 + torch.tanh(logits)) / (2.0 * self.gamma.abs() + 1e-6) * conf_k
        scale = torch.clamp(aff.abs().sum(dim=1, keepdim=True) + 1e-4, min=1.0)
        aff = aff / scale
        centre = 1.0 - (aff * valid_k).sum(dim=1, keepdim=True)
        return ring, aff, centre

    def forward(self, init: Tensor, guide: Tensor, sparse: Tensor, weight: Tensor) -> Tensor:
        ring, aff, centre = self.coefficients(guide)
        return propagate(init, ring, aff, centre, sparse, weight, self.iterations)
