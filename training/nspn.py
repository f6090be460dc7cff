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
3×; measured here with random guidance: ×10³ after 18 steps. With aff ≥ 0 every step is a
convex combination (maximum principle): the output stays within the range of the initial map
and the contacts for any number of iterations.

One propagation step is a single modulated deformable conv with an all-ones 3×3 weight and the
9 affinities as the mask, i.e. the ONNX ``DeformConv`` op on export.

The iteration count is fixed and the loop is plain Python, so export unrolls it. Contacts are
re-injected before each step and once more after the last: d ← (1 − w)·d + w·sparse, with w
the local-spread weight, so where w = 1 the output equals the contact heights.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from training.deform import deform_conv2d

NEIGHBOURS = 8
CENTRE = 4  # index of the centre tap in the row-major 3×3 ring
AFFINITY_BIAS = -0.7  # initial logit: (1 + tanh(-0.7))/2 ≈ 0.2


def insert_centre(ring: Tensor, centre: Tensor, per_tap: int) -> Tensor:
    """(B, 8·per_tap, H, W) ring values + (B, per_tap, H, W) centre -> (B, 9·per_tap, H, W)."""
    cut = CENTRE * per_tap
    return torch.cat((ring[:, :cut], centre, ring[:, cut:]), dim=1)


def _one_hot_ring(device: torch.device, dtype: torch.dtype) -> Tensor:
    """Weight (8, 1, 3, 3) whose output channel k picks ring tap k (centre skipped)."""
    eye = torch.eye(9, device=device, dtype=dtype)
    keep = [i for i in range(9) if i != CENTRE]
    return eye[keep].view(NEIGHBOURS, 1, 3, 3)


def sample_ring(x: Tensor, offsets9: Tensor, impl: str = "torch") -> Tensor:
    """Bilinear samples of x (B, 1, H, W) at the 8 ring points -> (B, 8, H, W), zero outside."""
    weight = _one_hot_ring(x.device, x.dtype)
    return deform_conv2d(x, offsets9, weight, None, None, 1, 1, 1, impl)


def reinject(d: Tensor, sparse: Tensor, weight: Tensor) -> Tensor:
    """d ← (1 − w)·d + w·sparse; all (B, 1, H, W), µm and weight in [0, 1]."""
    return d + weight * (sparse - d)


def propagate(
    d: Tensor,
    offsets9: Tensor,
    mask9: Tensor,
    sparse: Tensor,
    weight: Tensor,
    iterations: int,
    impl: str = "torch",
) -> Tensor:
    """Run ``iterations`` propagation steps with contacts re-injected before each and after.

    d, sparse, weight (B, 1, H, W); offsets9 (B, 18, H, W) (dy, dx) per tap relative to the 3×3
    ring; mask9 (B, 9, H, W) tap weights (centre included). Returns (B, 1, H, W).
    """
    ones = torch.ones(1, 1, 3, 3, device=d.device, dtype=d.dtype)
    for _ in range(iterations):
        d = reinject(d, sparse, weight)
        d = deform_conv2d(d, offsets9, ones, None, mask9, 1, 1, 1, impl)
    return reinject(d, sparse, weight)


class NSPN(nn.Module):
    """Learned non-local propagation of an initial depth map.

    forward(init (B,1,H,W) µm, guide (B,C,H,W) features, sparse (B,1,H,W) µm, weight
    (B,1,H,W) in [0,1]) -> refined depth (B,1,H,W) µm (not clamped).
    """

    def __init__(self, guide_ch: int, iterations: int = 6, impl: str = "torch") -> None:
        super().__init__()
        self.iterations = iterations
        self.impl = impl
        # 16 offsets (dy, dx per ring tap), 8 affinity logits, 1 confidence logit
        self.head = nn.Conv2d(guide_ch, 2 * NEIGHBOURS + NEIGHBOURS + 1, 3, 1, 1)
        with torch.no_grad():
            self.head.weight.mul_(0.1)
            self.head.bias.zero_()  # type: ignore[union-attr]
        with torch.no_grad():  # start close to identity: each aff ≈ 0.2/8, Σ aff ≈ 0.2
            self.head.bias[2 * NEIGHBOURS : 3 * NEIGHBOURS] = AFFINITY_BIAS  # type: ignore[index]
        self.gamma = nn.Parameter(torch.tensor(float(NEIGHBOURS)))

    def coefficients(self, guide: Tensor) -> tuple[Tensor, Tensor]:
        """Guidance (B, C, H, W) -> offsets9 (B, 18, H, W) and mask9 (B, 9, H, W)."""
        raw = self.head(guide)
        off8 = raw[:, : 2 * NEIGHBOURS]
        logits = raw[:, 2 * NEIGHBOURS : 3 * NEIGHBOURS]
        conf = torch.sigmoid(raw[:, 3 * NEIGHBOURS :])
        zero2 = torch.zeros_like(off8[:, :2])
        offsets9 = insert_centre(off8, zero2, per_tap=2)
        ring_offsets = offsets9.detach()  # as NLSPN: no offset gradient through the confidence
        conf_k = sample_ring(conf, ring_offsets, self.impl)
        valid_k = sample_ring(torch.ones_like(conf), ring_offsets, self.impl)
        aff = (1.0 + torch.tanh(logits)) / (2.0 * self.gamma.abs() + 1e-6) * conf_k
        scale = torch.clamp(aff.abs().sum(dim=1, keepdim=True) + 1e-4, min=1.0)
        aff = aff / scale
        centre = 1.0 - (aff * valid_k).sum(dim=1, keepdim=True)
        return offsets9, insert_centre(aff, centre, per_tap=1)

    def forward(self, init: Tensor, guide: Tensor, sparse: Tensor, weight: Tensor) -> Tensor:
        offsets9, mask9 = self.coefficients(guide)
        return propagate(init, offsets9, mask9, sparse, weight, self.iterations, self.impl)
