"""CellDepthNet: two-branch encoder, transposed-conv decoder, NSPN refinement.

After Yang et al. (ICRA 2024). Inputs are the four maps of ``celldepth.core.preprocess.
network_inputs`` — image (normalized grey), sparse (local-spread contact heights, µm), weight
(local-spread weight in [0, 1]) and fill (global Delaunay fill, µm) — each (B, 1, H, W) float32
with H, W multiples of 32 (the engine pads and crops; the model does not pad).

- depth encoder on (sparse, weight, fill): large-kernel convs 7×7, 5×5, 5×5 (stride 2 each,
  to 1/8), then at 1/16 a 3×3 conv, a deformable residual block and SPP;
- image encoder: six 3×3 convs (two at 1/2, one at 1/4, 1/8, two at 1/16) with residual
  blocks at 1/4 and 1/8, a deformable residual block and SPP at 1/16;
- the branches are concatenated at every scale (skip connections) and at 1/16 (bottleneck);
- decoder: transposed conv + BN + ReLU per level, 1/16 → 1/8 → 1/4 → 1/2, each level fused
  with the concatenated skip; a 3×3 head per level predicts a residual over the global fill,
  upsampled (bilinear) to full size: 1/8 and 1/4 are the deep-supervision outputs ("aux"),
  1/2 the initial map ("init"); heads start at zero, so an untrained network returns the
  Delaunay fill;
- NSPN (training/modeling/nspn.py) refines the initial map at 1/``nspn_scale`` resolution,
  guided by the decoder features of that scale; the change it makes is upsampled and added to the
  full-resolution map, and contacts are re-injected at full resolution;
- outputs are clamped ≥ 0 (ReLU forward; straight-through gradient in training so that
  negative predictions still receive gradient);
- optional (``uncertainty``): a second 3×3 head on the 1/2-scale decoder features predicts a
  per-pixel Laplace scale σ (µm) of the height's error, upsampled, softplus + SIGMA_FLOOR_UM;
  trained by the Laplace NLL at held-out contacts (training/loop/losses.py), exported as the
  ONNX output ``uncertainty`` (celldepth.core.uncertainty);
- optional (``calibration`` = K > 0): per-image ridge calibration (training/modeling/ridge.py):
  K features of the image encoder alone are fitted in closed form to the request's contacts,
  and the resulting map (µm) enters the depth encoder as a fourth channel; trained with its
  own held-out loss term (``w_calib``), so the image features become worth calibrating. It is
  part of the exported graph: serving needs nothing but the ONNX file.

Deformable convs run only at 1/16 and the decoder stops at 1/2: on two CPU cores the
full-resolution and 1/8 deformable work dominated ONNX Runtime latency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from celldepth.training.modeling.blocks import ResBlock, SPPBlock, conv_bn_relu, up_bn_relu
from celldepth.training.modeling.deform import IMPLS
from celldepth.training.modeling.nspn import NSPN, reinject
from celldepth.training.modeling.ridge import RidgeCalibration


@dataclass
class ModelConfig:
    """Network hyper-parameters; stored in checkpoints as ``asdict(cfg)``."""

    width: int = 32  # channels per branch at 1/4 (see ``channels``)
    nspn_iterations: int = 6
    refine: bool = True
    # Table II's "no local augmentation" is a preprocessing flag (contacts as single pixels,
    # celldepth.core.preprocess.network_inputs), not a network option: the net always reads them
    use_global: bool = True  # False: fill zeroed and the output is the residual alone
    deform_impl: str = "torch"  # "torch" (bilinear sampling) | "onnx" (export path)
    nspn_scale: int = 4  # NSPN runs at 1/nspn_scale resolution (1, 2 or 4)
    uncertainty: bool = False  # second head: per-pixel Laplace scale σ (µm) of the error
    # per-image ridge calibration (training/modeling/ridge.py): K image features fitted to the
    # contacts in closed form; the map enters the depth encoder as a fourth channel (0: off)
    calibration: int = 0
    calibration_scale: int = 4  # the fit's resolution, 1/4 or 1/8 of the frame

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """Build from a checkpoint's dict, ignoring unknown keys."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


_GUIDE_LEVEL = {2: 2, 4: 1}  # decoder level (1/8, 1/4, 1/2) whose features guide NSPN
SIGMA_FLOOR_UM = 0.02  # the σ head's floor (µm): contact readings carry ≈ 0.05 µm noise
SIGMA_INIT_UM = 0.5  # the σ head's output before training (µm)


def channels(width: int) -> tuple[int, int, int, int]:
    """Per-branch channels at 1/2, 1/4, 1/8, 1/16 for ``width`` (= channels at 1/4)."""
    return (max(width // 2, 4), width, width * 3 // 2, width * 2)


def nonneg(x: Tensor, training: bool) -> Tensor:
    """ReLU forward; in training the gradient passes straight through (it never dies)."""
    if training:
        return x + (F.relu(x) - x).detach()
    return F.relu(x)


class ImageEncoder(nn.Module):
    """(B, 1, H, W) image -> features at 1/2, 1/4, 1/8, 1/16 (widths c1, c2, c3, c4).

    Six 3×3 conv stages (two at 1/2, one per further scale, two at 1/16) with residual blocks
    at 1/4 and 1/8, a deformable residual block and SPP at 1/16.
    """

    def __init__(self, ch: tuple[int, ...], impl: str) -> None:
        super().__init__()
        c1, c2, c3, c4 = ch
        self.s1 = nn.Sequential(conv_bn_relu(1, c1, stride=2), conv_bn_relu(c1, c1))
        self.s2 = nn.Sequential(conv_bn_relu(c1, c2, stride=2), ResBlock(c2))
        self.s3 = nn.Sequential(conv_bn_relu(c2, c3, stride=2), ResBlock(c3))
        self.s4 = nn.Sequential(
            conv_bn_relu(c3, c4, stride=2),
            conv_bn_relu(c4, c4),
            ResBlock(c4, True, impl),
            SPPBlock(c4),
        )

    def forward(self, x: Tensor) -> list[Tensor]:
        feats = [self.s1(x)]
        for stage in (self.s2, self.s3, self.s4):
            feats.append(stage(feats[-1]))
        return feats


class DepthEncoder(nn.Module):
    """(B, n, H, W) sparse/weight/fill[/calibrated] -> features at 1/2, 1/4, 1/8, 1/16 (c1, c2,
    c3, c4); ``n`` is 3, or 4 with the calibrated map.

    Large-kernel convs 7×7, 5×5, 5×5 (stride 2 each), a stride-2 3×3 conv, a deformable
    residual block and SPP at 1/16.
    """

    def __init__(self, ch: tuple[int, ...], impl: str, inputs: int = 3) -> None:
        super().__init__()
        c1, c2, c3, c4 = ch
        self.s1 = conv_bn_relu(inputs, c1, kernel=7, stride=2)
        self.s2 = conv_bn_relu(c1, c2, kernel=5, stride=2)
        self.s3 = conv_bn_relu(c2, c3, kernel=5, stride=2)
        self.s4 = nn.Sequential(
            conv_bn_relu(c3, c4, stride=2), ResBlock(c4, True, impl), SPPBlock(c4)
        )

    def forward(self, x: Tensor) -> list[Tensor]:
        feats = [self.s1(x)]
        for stage in (self.s2, self.s3, self.s4):
            feats.append(stage(feats[-1]))
        return feats


def _head(ch: int, kernel: int = 3) -> nn.Conv2d:
    """Zero-initialized residual head (B, ch, h, w) -> (B, 1, h, w) µm."""
    conv = nn.Conv2d(ch, 1, kernel, 1, kernel // 2)
    nn.init.zeros_(conv.weight)
    nn.init.zeros_(conv.bias)  # type: ignore[arg-type]
    return conv


def _sigma_head(ch: int) -> nn.Conv2d:
    """Uncertainty head (B, ch, h, w) -> (B, 1, h, w) pre-softplus; starts at SIGMA_INIT_UM."""
    conv = nn.Conv2d(ch, 1, 3, 1, 1)
    nn.init.zeros_(conv.weight)
    start = SIGMA_INIT_UM - SIGMA_FLOOR_UM
    nn.init.constant_(conv.bias, math.log(math.expm1(start)))  # type: ignore[arg-type]
    return conv


def _fuse(in_ch: int, out_ch: int) -> nn.Sequential:
    """Merge upsampled features with a concatenated skip: 1×1 projection, then a 3×3 conv."""
    return nn.Sequential(conv_bn_relu(in_ch, out_ch, kernel=1), conv_bn_relu(out_ch, out_ch))


class Decoder(nn.Module):
    """Transposed-conv decoder over concatenated skips -> residuals (µm) at 1/8, 1/4, 1/2.

    Also returns its features at 1/8, 1/4 and 1/2 (one of them guides the NSPN). The decoder
    stops at 1/2: full-resolution convolutions would dominate CPU latency, and the height
    field is smooth at the 0.3 µm pixel scale; full-resolution detail enters through the fill
    and the re-injected contacts.
    """

    def __init__(self, ch: tuple[int, ...]) -> None:
        super().__init__()
        c1, c2, c3, c4 = ch
        self.bottleneck = conv_bn_relu(2 * c4, c4, kernel=1)
        self.up = nn.ModuleList([up_bn_relu(c4, c3), up_bn_relu(c3, c2), up_bn_relu(c2, c1)])
        self.fuse = nn.ModuleList([_fuse(3 * c3, c3), _fuse(3 * c2, c2), _fuse(3 * c1, c1)])
        self.heads = nn.ModuleList([_head(c3), _head(c2), _head(c1)])

    def forward(self, img: list[Tensor], dep: list[Tensor]) -> tuple[list[Tensor], list[Tensor]]:
        x = self.bottleneck(torch.cat((img[3], dep[3]), dim=1))
        skips = [torch.cat((img[i], dep[i]), dim=1) for i in (2, 1, 0)]
        residuals, feats = [], []
        for up, fuse, head, skip in zip(self.up, self.fuse, self.heads, skips, strict=True):
            x = fuse(torch.cat((up(x), skip), dim=1))
            residuals.append(head(x))
            feats.append(x)
        return residuals, feats


class CellDepthNet(nn.Module):
    """forward(image, sparse, weight, fill), each (B, 1, H, W) float32, H, W % 32 == 0 ->
    {"depth": (B,1,H,W) µm ≥ 0, "init": (B,1,H,W) µm ≥ 0 before NSPN,
     "aux": [(B,1,H,W)] deep-supervision maps from 1/8 and 1/4 (µm ≥ 0)}, plus
     "sigma": (B,1,H,W) µm ≥ SIGMA_FLOOR_UM with ``cfg.uncertainty`` and "calibrated":
     (B,1,H,W) µm, the per-image ridge map, with ``cfg.calibration``."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if cfg.deform_impl not in IMPLS:
            raise ValueError(f"deform_impl must be one of {IMPLS}, got {cfg.deform_impl!r}")
        if cfg.nspn_scale not in _GUIDE_LEVEL:
            raise ValueError(f"nspn_scale must be 2 or 4, got {cfg.nspn_scale}")
        self.cfg = cfg
        ch = channels(cfg.width)
        self.image_encoder = ImageEncoder(ch, cfg.deform_impl)
        self.depth_encoder = DepthEncoder(ch, cfg.deform_impl, 4 if cfg.calibration else 3)
        self.calibration = (
            RidgeCalibration(ch, cfg.calibration, cfg.calibration_scale)
            if cfg.calibration
            else None
        )
        self.decoder = Decoder(ch)
        guide_ch = ch[2 - _GUIDE_LEVEL[cfg.nspn_scale]]
        self.nspn = NSPN(guide_ch, cfg.nspn_iterations) if cfg.refine else None
        self.sigma_head = _sigma_head(ch[0]) if cfg.uncertainty else None

    def forward(
        self, image: Tensor, sparse: Tensor, weight: Tensor, fill: Tensor
    ) -> dict[str, Any]:
        if not self.cfg.use_global:
            fill = torch.zeros_like(fill)
        img = self.image_encoder(image)
        maps_in = [sparse, weight, fill]
        calibrated = None
        if self.calibration is not None:
            calibrated = self.calibration(img, sparse, weight)
            maps_in.append(calibrated)
        residuals, guides = self.decoder(img, self.depth_encoder(torch.cat(maps_in, 1)))
        size = image.shape[-2:]
        maps = [
            nonneg(
                fill + F.interpolate(r, size=size, mode="bilinear", align_corners=False),
                self.training,
            )
            for r in residuals
        ]
        init = maps[-1]
        depth = init
        if self.nspn is not None:
            guide = guides[_GUIDE_LEVEL[self.cfg.nspn_scale]]
            depth = self._refine(init, guide, sparse, weight)
        out: dict[str, Any] = {"depth": depth, "init": init, "aux": maps[:-1]}
        if calibrated is not None:
            out["calibrated"] = calibrated
        if self.sigma_head is not None:
            raw = F.interpolate(
                self.sigma_head(guides[-1]), size=size, mode="bilinear", align_corners=False
            )
            out["sigma"] = F.softplus(raw) + SIGMA_FLOOR_UM
        return out

    def _refine(self, init: Tensor, guide: Tensor, sparse: Tensor, weight: Tensor) -> Tensor:
        """NSPN at 1/nspn_scale; its change is upsampled onto init; contacts re-injected.

        At the coarse scale a cell's weight is the max over its block and its contact height
        the weight-averaged mean, so a contact pins its coarse cell.
        """
        assert self.nspn is not None
        s = self.cfg.nspn_scale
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
