"""CellDepthNet: two-branch encoder, transposed-conv decoder, NSPN refinement.

After Yang et al. (ICRA 2024). Inputs are the four maps of ``service.core.preprocess.
network_inputs`` — image (normalized grey), sparse (local-spread contact heights, µm), weight
(local-spread weight in [0, 1]) and fill (global Delaunay fill, µm) — each (B, 1, H, W) float32
with H, W multiples of 32 (the engine pads and crops; the model does not pad).

- depth encoder on (sparse, weight, fill): large-kernel convs 7×7, 5×5, 5×5 (stride 2 each,
  to 1/8), a deformable residual block at 1/8, a stride-2 conv and a deformable residual block
  at 1/16, then SPP;
- image encoder: six 3×3 conv stages (full res, then stride 2 to 1/2 … 1/16) with residual
  blocks at 1/4, deformable residual blocks at 1/8 and 1/16 and SPP at 1/16;
- the branches are concatenated at every scale (skip connections) and at 1/16 (bottleneck);
- decoder: transposed conv + BN + ReLU per level up to full res; a 1×1 head at 1/8, 1/4 and
  1/2 gives deep-supervision outputs upsampled to full size ("aux");
- every head predicts a residual over the global fill, so a network that has learned nothing
  returns the Delaunay fill; heads start at zero;
- NSPN (training/nspn.py) refines the initial map at 1/``nspn_scale`` resolution; the change it
  makes is upsampled and added to the full-resolution map, and contacts are re-injected at
  full resolution; the output is clamped ≥ 0 (ReLU forward, straight-through gradient in
  training so that negative predictions still receive gradient).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from training.blocks import ResBlock, SPPBlock, conv_bn_relu, up_bn_relu
from training.deform import IMPLS
from training.nspn import NSPN, reinject


@dataclass
class ModelConfig:
    """Network hyper-parameters; stored in checkpoints as ``asdict(cfg)``."""

    width: int = 32  # channels per branch at 1/4 (see ``channels``)
    nspn_iterations: int = 6
    refine: bool = True
    use_local: bool = True  # False: sparse and weight inputs zeroed (Table II ablation)
    use_global: bool = True  # False: fill zeroed and the output is the residual alone
    deform_impl: str = "torch"  # "torch" (bilinear sampling) | "onnx" (export path)
    nspn_scale: int = 4  # NSPN runs at 1/nspn_scale resolution (1, 2 or 4)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """Build from a checkpoint's dict, ignoring unknown keys."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


_GUIDE_LEVEL = {1: 3, 2: 2, 4: 1}  # decoder level whose features guide NSPN at 1/scale


def channels(width: int) -> tuple[int, int, int, int, int]:
    """Per-branch channels at 1, 1/2, 1/4, 1/8, 1/16 for ``width`` (= channels at 1/4)."""
    return (max(width // 4, 4), max(width // 2, 4), width, width * 3 // 2, width * 2)


def nonneg(x: Tensor, training: bool) -> Tensor:
    """ReLU forward; in training the gradient passes straight through (it never dies)."""
    if training:
        return x + (F.relu(x) - x).detach()
    return F.relu(x)


class ImageEncoder(nn.Module):
    """(B, 1, H, W) image -> features at 1, 1/2, 1/4, 1/8, 1/16 (widths c0, c1, c2, c3, c4)."""

    def __init__(self, ch: tuple[int, ...], impl: str) -> None:
        super().__init__()
        c0, c1, c2, c3, c4 = ch
        self.s0 = conv_bn_relu(1, c0)
        self.s1 = conv_bn_relu(c0, c1, stride=2)
        self.s2 = nn.Sequential(conv_bn_relu(c1, c2, stride=2), ResBlock(c2))
        self.s3 = nn.Sequential(conv_bn_relu(c2, c3, stride=2), ResBlock(c3, True, impl))
        self.s4 = nn.Sequential(
            conv_bn_relu(c3, c4, stride=2),
            conv_bn_relu(c4, c4),
            ResBlock(c4, True, impl),
            SPPBlock(c4),
        )

    def forward(self, x: Tensor) -> list[Tensor]:
        feats = [self.s0(x)]
        for stage in (self.s1, self.s2, self.s3, self.s4):
            feats.append(stage(feats[-1]))
        return feats


class DepthEncoder(nn.Module):
    """(B, 3, H, W) sparse/weight/fill -> features at 1/2, 1/4, 1/8, 1/16 (c1, c2, c3, c4)."""

    def __init__(self, ch: tuple[int, ...], impl: str) -> None:
        super().__init__()
        _, c1, c2, c3, c4 = ch
        self.s1 = conv_bn_relu(3, c1, kernel=7, stride=2)
        self.s2 = conv_bn_relu(c1, c2, kernel=5, stride=2)
        self.s3 = nn.Sequential(conv_bn_relu(c2, c3, kernel=5, stride=2), ResBlock(c3, True, impl))
        self.s4 = nn.Sequential(
            conv_bn_relu(c3, c4, stride=2), ResBlock(c4, True, impl), SPPBlock(c4)
        )

    def forward(self, x: Tensor) -> list[Tensor]:
        feats = [self.s1(x)]
        for stage in (self.s2, self.s3, self.s4):
            feats.append(stage(feats[-1]))
        return feats


def _head(ch: int) -> nn.Conv2d:
    """Zero-initialized 3×3 residual head (B, ch, h, w) -> (B, 1, h, w) µm."""
    conv = nn.Conv2d(ch, 1, 3, 1, 1)
    nn.init.zeros_(conv.weight)
    nn.init.zeros_(conv.bias)  # type: ignore[arg-type]
    return conv


def _fuse(in_ch: int, out_ch: int) -> nn.Sequential:
    """Merge upsampled features with a concatenated skip: 1×1 projection, then a 3×3 conv."""
    return nn.Sequential(conv_bn_relu(in_ch, out_ch, kernel=1), conv_bn_relu(out_ch, out_ch))


class Decoder(nn.Module):
    """Transposed-conv decoder over concatenated skips -> residuals at 1/8, 1/4, 1/2, 1.

    Also returns the decoder features at 1/8, 1/4, 1/2 and 1 (one of them guides the NSPN).
    """

    def __init__(self, ch: tuple[int, ...]) -> None:
        super().__init__()
        c0, c1, c2, c3, c4 = ch
        self.bottleneck = conv_bn_relu(2 * c4, c4, kernel=1)
        self.up = nn.ModuleList(
            [up_bn_relu(c4, c3), up_bn_relu(c3, c2), up_bn_relu(c2, c1), up_bn_relu(c1, c0)]
        )
        self.fuse = nn.ModuleList(
            [_fuse(3 * c3, c3), _fuse(3 * c2, c2), _fuse(3 * c1, c1), _fuse(2 * c0 + 4, c0)]
        )
        self.heads = nn.ModuleList([_head(c) for c in (c3, c2, c1, c0)])

    def forward(
        self,
        img: list[Tensor],
        dep: list[Tensor],
        full_in: Tensor,
    ) -> tuple[list[Tensor], list[Tensor]]:
        x = self.bottleneck(torch.cat((img[4], dep[3]), dim=1))
        skips = [
            torch.cat((img[3], dep[2]), 1),
            torch.cat((img[2], dep[1]), 1),
            torch.cat((img[1], dep[0]), 1),
            torch.cat((img[0], full_in), 1),
        ]
        residuals, feats = [], []
        for up, fuse, head, skip in zip(self.up, self.fuse, self.heads, skips, strict=True):
            x = fuse(torch.cat((up(x), skip), dim=1))
            residuals.append(head(x))
            feats.append(x)
        return residuals, feats


class CellDepthNet(nn.Module):
    """forward(image, sparse, weight, fill), each (B, 1, H, W) float32, H, W % 32 == 0 ->
    {"depth": (B,1,H,W) µm ≥ 0, "init": (B,1,H,W) µm ≥ 0 before NSPN,
     "aux": [(B,1,H,W)] deep-supervision maps from 1/8, 1/4, 1/2 (µm ≥ 0)}."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if cfg.deform_impl not in IMPLS:
            raise ValueError(f"deform_impl must be one of {IMPLS}, got {cfg.deform_impl!r}")
        if cfg.nspn_scale not in (1, 2, 4):
            raise ValueError(f"nspn_scale must be 1, 2 or 4, got {cfg.nspn_scale}")
        self.cfg = cfg
        w = cfg.width
        ch = channels(w)
        self.image_encoder = ImageEncoder(ch, cfg.deform_impl)
        self.depth_encoder = DepthEncoder(ch, cfg.deform_impl)
        self.decoder = Decoder(ch)
        guide_ch = ch[3 - _GUIDE_LEVEL[cfg.nspn_scale]]
        self.nspn = NSPN(guide_ch, cfg.nspn_iterations, cfg.deform_impl) if cfg.refine else None

    def forward(
        self,
        image: Tensor,
        sparse: Tensor,
        weight: Tensor,
        fill: Tensor,
    ) -> dict[str, Any]:
        if not self.cfg.use_local:
            sparse, weight = torch.zeros_like(sparse), torch.zeros_like(weight)
        if not self.cfg.use_global:
            fill = torch.zeros_like(fill)
        depth_in = torch.cat((sparse, weight, fill), dim=1)
        img = self.image_encoder(image)
        dep = self.depth_encoder(depth_in)
        full_in = torch.cat((image, depth_in), dim=1)
        residuals, guides = self.decoder(img, dep, full_in)
        size = image.shape[-2:]
        aux = [
            nonneg(
                fill + F.interpolate(r, size=size, mode="bilinear", align_corners=False),
                self.training,
            )
            for r in residuals[:-1]
        ]
        init = nonneg(fill + residuals[-1], self.training)
        depth = init
        if self.nspn is not None:
            guide = guides[_GUIDE_LEVEL[self.cfg.nspn_scale]]
            depth = self._refine(init, guide, sparse, weight)
        return {"depth": depth, "init": init, "aux": aux}

    def _refine(self, init: Tensor, guide: Tensor, sparse: Tensor, weight: Tensor) -> Tensor:
        """NSPN at 1/nspn_scale; its change is upsampled onto init; contacts re-injected."""
        assert self.nspn is not None
        s = self.cfg.nspn_scale
        if s == 1:
            out = self.nspn(init, guide, sparse, weight)
            return nonneg(out, self.training)
        init_s = F.avg_pool2d(init, s)
        w_s = F.max_pool2d(weight, s)
        sparse_s = F.avg_pool2d(weight * sparse, s) / F.avg_pool2d(weight, s).clamp(min=1e-6)
        refined_s = self.nspn(init_s, guide, sparse_s, w_s)
        delta = F.interpolate(
            refined_s - init_s, scale_factor=float(s), mode="bilinear", align_corners=False
        )
        return nonneg(reinject(init + delta, sparse, weight), self.training)


def build_model(cfg: ModelConfig) -> CellDepthNet:
    """The network for ``cfg`` (randomly initialized, residual heads at zero)."""
    return CellDepthNet(cfg)
