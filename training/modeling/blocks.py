"""Building blocks of the depth-completion network: conv units, residual and SPP blocks.

All blocks take and return float32 feature maps (B, C, H, W) and keep H, W unless a stride is
given. They export to ONNX with dynamic H and W (no adaptive pooling to fixed bins).

Convolution weights are stored channels-last (:func:`channels_last`): a convolution whose
weight is channels-last returns channels-last maps, so from the first conv on the network's
features are channels-last, which oneDNN convolves faster on the CPU than the default layout
(BatchNorm's and ReLU's backward give part of that back at 12 channels; benchmarks/train_step.py,
docs/performance.md "Training step"). The layout changes no value and no state_dict key:
checkpoints load either way, and the ONNX export is the same graph.
"""

from __future__ import annotations

from typing import TypeVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from celldepth.training.modeling.deform import DeformConv2d

_Conv = TypeVar("_Conv", nn.Conv2d, nn.ConvTranspose2d)


def channels_last(conv: _Conv) -> _Conv:
    """``conv`` with its weight stored channels-last (the same values; see module docstring)."""
    conv.weight = nn.Parameter(conv.weight.detach().contiguous(memory_format=torch.channels_last))
    return conv


def conv_bn_relu(in_ch: int, out_ch: int, kernel: int = 3, stride: int = 1) -> nn.Sequential:
    """Conv (same padding) + BatchNorm + ReLU; (B, in, H, W) -> (B, out, H/stride, W/stride)."""
    return nn.Sequential(
        channels_last(nn.Conv2d(in_ch, out_ch, kernel, stride, kernel // 2, bias=False)),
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
        channels_last(nn.ConvTranspose2d(in_ch, out_ch, 2, 2, 0, bias=False)),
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
            self.conv2 = channels_last(nn.Conv2d(ch, ch, 3, 1, 1, bias=False))
        self.bn2 = nn.BatchNorm2d(ch)
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: Tensor) -> Tensor:
        out: Tensor = self.act(x + self.bn2(self.conv2(self.conv1(x))))
        return out


def cascaded_max_pools(x: Tensor, sizes: tuple[int, ...]) -> list[Tensor]:
    """Max pools of x (B, C, H, W) over k×k windows for each k in ``sizes`` (odd, increasing),
    stride 1, same size (outside pixels never win): [(B, C, H, W)] per size.

    Computed as one cascade of separable pools (a k×k max is a k×1 max of a 1×k max, and an
    a×a pool of a b×b pool is the (a+b−1)×(a+b−1) pool), so 5, 9, 13 cost three 5×1 and three
    1×5 windows per pixel instead of 25 + 81 + 169. The values equal the direct pools; so do the
    gradients, except where a window's maximum is tied (each form routes it to one of the tied
    pixels).
    """
    pools, done, y = [], 1, x
    for k in sizes:
        step = k - done + 1
        if k % 2 == 0 or step < 1:
            raise ValueError(f"pool sizes must be odd and increasing, got {sizes}")
        y = F.max_pool2d(y, (step, 1), 1, (step // 2, 0))
        y = F.max_pool2d(y, (1, step), 1, (0, step // 2))
        pools.append(y)
        done = k
    return pools


class SPPBlock(nn.Module):
    """Spatial pyramid pooling: max pools of growing size plus a global average, fused by 1×1.

    Branches: identity, max-pool 5, 9, 13 (stride 1, same size; :func:`cascaded_max_pools`) and
    the global mean broadcast to every pixel; concatenated (5C) and projected back to C with
    conv-BN-ReLU, + identity. (B, C, H, W) -> (B, C, H, W); any H, W.
    """

    def __init__(self, ch: int, sizes: tuple[int, ...] = (5, 9, 13)) -> None:
        super().__init__()
        self.sizes = tuple(sizes)
        cascaded_max_pools(torch.zeros(1, 1, 1, 1), self.sizes)  # rejects bad sizes here
        self.fuse = conv_bn_relu(ch * (len(sizes) + 2), ch, kernel=1)

    def forward(self, x: Tensor) -> Tensor:
        glob = x.mean(dim=(2, 3), keepdim=True).expand_as(x)
        feats = [x, *cascaded_max_pools(x, self.sizes), glob]
        out: Tensor = x + self.fuse(torch.cat(feats, dim=1))
        return out
