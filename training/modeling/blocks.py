"""Building blocks of the depth-completion network: conv units, residual and SPP blocks.

All blocks take and return float32 feature maps (B, C, H, W) and keep H, W unless a stride is
given. They export to ONNX with dynamic H and W (no adaptive pooling to fixed bins).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from celldepth.training.modeling.deform import DeformConv2d


def conv_bn_relu(in_ch: int, out_ch: int, kernel: int = 3, stride: int = 1) -> nn.Sequential:
    """Conv (same padding) + BatchNorm + ReLU; (B, in, H, W) -> (B, out, H/stride, W/stride)."""
    return nn.Sequential(
        nn.Conv2d(in_ch, out_ch, kernel, stride, kernel // 2, bias=False),
        nn.BatchNorm2d(out_ch),
        nn.ReLU(inplace=True),
    )


def up_bn_relu(in_ch: int, out_ch: int) -> nn.Sequential:
    """Transposed conv 2×2 stride 2 + BatchNorm + ReLU: doubles H and W exactly.

    Kernel 2 (no overlap: each input pixel writes its own 2×2 output block) takes a quarter of
    the multiply-adds of kernel 4 stride 2 padding 1, and needs no summing of overlapping
    contributions; the following 3×3 conv supplies the spatial context. Both are timed in ONNX
    Runtime by benchmarks/bench_layers.py (docs/performance.md, "Layer choices").
    """
    return nn.Sequential(
        nn.ConvTranspose2d(in_ch, out_ch, 2, 2, 0, bias=False),
        nn.BatchNorm2d(out_ch),
        nn.ReLU(inplace=True),
    )


class ResBlock(nn.Module):
    """Basic residual block: conv-BN-ReLU, conv-BN (deformable if asked), + identity, ReLU.

    (B, C, H, W) -> (B, C, H, W). With ``deform=True`` the second 3×3 conv is a modulated
    deformable conv (DCNv2) using ``impl`` ("torch" | "onnx").
    """

    def __init__(self, ch: int, deform: bool = False, impl: str = "torch") -> None:
        super().__init__()
        self.conv1 = conv_bn_relu(ch, ch)
        self.conv2: nn.Module
        if deform:
            self.conv2 = DeformConv2d(ch, ch, 3, bias=False, impl=impl)
        else:
            self.conv2 = nn.Conv2d(ch, ch, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(ch)
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: Tensor) -> Tensor:
        out: Tensor = self.act(x + self.bn2(self.conv2(self.conv1(x))))
        return out


class SPPBlock(nn.Module):
    """Spatial pyramid pooling: max pools of growing size plus a global average, fused by 1×1.

    Branches: identity, max-pool 5, 9, 13 (stride 1, same size) and the global mean broadcast
    to every pixel; concatenated (5C) and projected back to C with conv-BN-ReLU, + identity.
    (B, C, H, W) -> (B, C, H, W); any H, W.
    """

    def __init__(self, ch: int, sizes: tuple[int, ...] = (5, 9, 13)) -> None:
        super().__init__()
        self.pools = nn.ModuleList(nn.MaxPool2d(k, 1, k // 2) for k in sizes)
        self.fuse = conv_bn_relu(ch * (len(sizes) + 2), ch, kernel=1)

    def forward(self, x: Tensor) -> Tensor:
        glob = x.mean(dim=(2, 3), keepdim=True).expand_as(x)
        feats = [x, *(pool(x) for pool in self.pools), glob]
        out: Tensor = x + self.fuse(torch.cat(feats, dim=1))
        return out
