"""Deformable convolution (DCNv1/DCNv2) without torchvision.

Two implementations with one set of semantics:

- ``impl="torch"``: :func:`deform_conv2d_sampled`, differentiable, for training: one
  ``grid_sample`` per layer reads every tap of every output pixel, one batched matmul contracts
  them with the weight (the network's deformable blocks take about 1.5× less CPU time forward +
  backward than with the reference; docs/performance.md, "Training step").
- ``impl="onnx"``: an ``autograd.Function`` whose forward is the reference and whose
  ``symbolic`` emits the native ONNX ``DeformConv`` op (opset ≥ 19) for the TorchScript
  exporter (``torch.onnx.export(..., dynamo=False)``).

:func:`deform_conv2d_torch` is the reference: an explicit gather of the 4 bilinear corners
(tests compare the other two with it and with ONNX Runtime).

Semantics (the ONNX ``DeformConv`` / torchvision ``deform_conv2d`` convention):

- ``offset`` is (B, 2·K, oH, oW) with K = kh·kw taps in row-major order; channel 2k is the
  row (y) offset and 2k+1 the column (x) offset of tap k, in input pixels.
- tap k = (i, j) of output pixel (oy, ox) samples the input at
  y = oy·stride − pad + i·dilation + dy, x = ox·stride − pad + j·dilation + dx.
- bilinear interpolation; neighbours outside the input contribute zero.
- ``mask`` (B, K, oH, oW), optional (DCNv2 modulation), multiplies each tap's sample.

Only ``group = offset_group = 1`` is supported (all this project needs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch._C import TensorType, Value
from torch.autograd.function import FunctionCtx

IMPLS = ("torch", "onnx")


def _sampling_points(
    offset: Tensor, kernel: Sequence[int], stride: int, padding: int, dilation: int
) -> tuple[Tensor, Tensor]:
    """Absolute sampling rows and columns (B, K, oH, oW) of every tap, in input pixels."""
    b, _, oh, ow = offset.shape
    kh, kw = kernel
    k = kh * kw
    dev, dt = offset.device, offset.dtype
    ty = (torch.arange(kh, device=dev, dtype=dt) * dilation).repeat_interleave(kw)  # (K,)
    tx = (torch.arange(kw, device=dev, dtype=dt) * dilation).repeat(kh)
    oy = torch.arange(oh, device=dev, dtype=dt) * stride - padding  # (oH,)
    ox = torch.arange(ow, device=dev, dtype=dt) * stride - padding
    off = offset.reshape(b, k, 2, oh, ow)
    py = off[:, :, 0] + (ty.view(1, k, 1, 1) + oy.view(1, 1, oh, 1))
    px = off[:, :, 1] + (tx.view(1, k, 1, 1) + ox.view(1, 1, 1, ow))
    return py, px


def bilinear_sample(x: Tensor, py: Tensor, px: Tensor) -> Tensor:
    """Bilinear samples of x (B, C, H, W) at rows py, columns px (B, *S) -> (B, C, *S).

    Corners outside the image contribute zero (ONNX DeformConv semantics). Indices come from
    floor() of the absolute coordinates, so integer positions are sampled exactly (no
    normalize/unnormalize round trip as with grid_sample).
    """
    b, c, h, w = x.shape
    flat = x.reshape(b, c, h * w)
    y0, x0 = torch.floor(py), torch.floor(px)
    fy, fx = py - y0, px - x0
    out = x.new_zeros(b, c, py[0].numel())
    for dy, wy in ((0, 1.0 - fy), (1, fy)):
        yi = y0 + dy
        for dx, wx in ((0, 1.0 - fx), (1, fx)):
            xi = x0 + dx
            inside = (yi >= 0) & (yi <= h - 1) & (xi >= 0) & (xi <= w - 1)
            idx = (yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1)).long().reshape(b, 1, -1)
            vals = torch.gather(flat, 2, idx.expand(b, c, -1))
            out = out + vals * (wy * wx * inside).reshape(b, 1, -1)
    return out.view(b, c, *py.shape[1:])


def deform_conv2d_torch(
    x: Tensor,
    offset: Tensor,
    weight: Tensor,
    bias: Tensor | None = None,
    mask: Tensor | None = None,
    stride: int = 1,
    padding: int = 0,
    dilation: int = 1,
) -> Tensor:
    """Reference deformable convolution (explicit corner gather, :func:`bilinear_sample`).

    x (B, C, H, W); offset (B, 2K, oH, oW); weight (O, C, kh, kw); bias (O,) or None;
    mask (B, K, oH, oW) or None. Returns (B, O, oH, oW), same dtype as x.
    """
    (b, c), o = x.shape[:2], weight.shape[0]
    py, px = _sampling_points(offset, weight.shape[-2:], stride, padding, dilation)
    k, oh, ow = py.shape[1:]
    cols = bilinear_sample(x.contiguous(), py, px)  # (B, C, K, oH, oW)
    if mask is not None:
        cols = cols * mask.reshape(b, 1, k, oh, ow)
    out = torch.einsum("bckhw,ock->bohw", cols, weight.reshape(o, c, k))
    if bias is not None:
        out = out + bias.view(1, o, 1, 1)
    return out


def pow2_canvas(x: Tensor) -> tuple[Tensor, float, float]:
    """x (B, C, H, W) zero-padded at the bottom and right to (2^m + 1, 2^n + 1), the smallest
    such size ≥ (H, W), and the half-extents (2^(m-1), 2^(n-1)) in pixels.

    ``grid_sample(align_corners=True)`` maps a normalized g to the pixel (g + 1)·(S − 1)/2;
    with (S − 1)/2 a power of two that is exact for integer pixels, so an integer sampling
    point (every tap of an untrained layer) reads exactly one pixel, as the reference's
    floor() does. The padding reads zero, as pixels outside the input do.
    """
    h, w = x.shape[-2:]
    sh, sw = 1 << max(h - 2, 0).bit_length(), 1 << max(w - 2, 0).bit_length()  # ≥ H−1, W−1
    return F.pad(x, (0, sw + 1 - w, 0, sh + 1 - h)), sh / 2.0, sw / 2.0


def deform_conv2d_sampled(
    x: Tensor,
    offset: Tensor,
    weight: Tensor,
    bias: Tensor | None = None,
    mask: Tensor | None = None,
    stride: int = 1,
    padding: int = 0,
    dilation: int = 1,
) -> Tensor:
    """Deformable convolution as one ``grid_sample`` and one batched matmul (the training path).

    Same arguments, semantics and shapes as :func:`deform_conv2d_torch`; agrees with it to
    float32 rounding (≈ 1e-6 relative), exactly at integer sampling points. The output has
    x's memory format (channels-last in, channels-last out).
    """
    (b, c), o = x.shape[:2], weight.shape[0]
    py, px = _sampling_points(offset, weight.shape[-2:], stride, padding, dilation)
    k, oh, ow = py.shape[1:]  # py, px: (B, K, oH, oW)
    canvas, half_h, half_w = pow2_canvas(x)
    grid = torch.stack((px / half_w - 1.0, py / half_h - 1.0), dim=-1).view(b, k * oh, ow, 2)
    cols = F.grid_sample(canvas, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    cols = cols.view(b, c, k, oh * ow)  # channel-major, tap-minor: weight.reshape(o, c·k) order
    if mask is not None:
        cols = cols * mask.reshape(b, 1, k, oh * ow)
    flat = weight.reshape(o, c * k).expand(b, o, c * k)
    out = torch.bmm(flat, cols.view(b, c * k, oh * ow)).view(b, o, oh, ow)
    if bias is not None:
        out = out + bias.view(1, o, 1, 1)
    if x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous():
        return out.contiguous(memory_format=torch.channels_last)
    return out


class _OnnxGraph(Protocol):
    """The graph context ONNX symbolic functions receive (only ``op`` is used)."""

    def op(self, name: str, *inputs: Value, **attributes: object) -> Value: ...


class _DeformConvOnnx(torch.autograd.Function):
    """Forward = torch reference; ``symbolic`` = ONNX ``DeformConv`` (opset 19)."""

    @staticmethod
    def forward(
        ctx: FunctionCtx,
        x: Tensor,
        offset: Tensor,
        weight: Tensor,
        bias: Tensor,
        mask: Tensor,
        stride: int,
        padding: int,
        dilation: int,
    ) -> Tensor:
        return deform_conv2d_torch(x, offset, weight, bias, mask, stride, padding, dilation)

    @staticmethod
    def symbolic(
        g: _OnnxGraph,
        x: Value,
        offset: Value,
        weight: Value,
        bias: Value,
        mask: Value,
        stride: int,
        padding: int,
        dilation: int,
    ) -> Value:
        kh, kw = _static_kernel(weight)
        return g.op(
            "DeformConv",
            x,
            weight,
            offset,
            bias,
            mask,
            dilations_i=[dilation, dilation],
            group_i=1,
            kernel_shape_i=[kh, kw],
            offset_group_i=1,
            pads_i=[padding] * 4,
            strides_i=[stride, stride],
        )


def _static_kernel(weight: Value) -> tuple[int, int]:
    """Kernel size from a traced weight value (its type carries the static shape)."""
    kind = weight.type()
    sizes = kind.sizes() if isinstance(kind, TensorType) else None
    if sizes is None:
        raise ValueError("DeformConv export: the weight's shape must be static")
    return int(sizes[2]), int(sizes[3])


def deform_conv2d(
    x: Tensor,
    offset: Tensor,
    weight: Tensor,
    bias: Tensor | None = None,
    mask: Tensor | None = None,
    stride: int = 1,
    padding: int = 0,
    dilation: int = 1,
    impl: str = "torch",
) -> Tensor:
    """Deformable convolution with the chosen implementation (see module docstring)."""
    if impl == "torch":
        return deform_conv2d_sampled(x, offset, weight, bias, mask, stride, padding, dilation)
    if impl != "onnx":
        raise ValueError(f"deform impl must be one of {IMPLS}, got {impl!r}")
    o, _, kh, kw = weight.shape
    if bias is None:
        bias = weight.new_zeros(o)
    if mask is None:
        mask = offset.new_ones(offset.shape[0], kh * kw, *offset.shape[-2:])
    out: Tensor = _DeformConvOnnx.apply(x, offset, weight, bias, mask, stride, padding, dilation)
    return out


class DeformConv2d(nn.Module):
    """Deformable conv layer whose offsets (and DCNv2 mask) come from a small 3×3 conv.

    The offset conv is zero-initialized and the mask is 2·sigmoid(·), so at initialization the
    layer is exactly an ordinary convolution. Input (B, C, H, W) -> (B, O, oH, oW).
    """

    def __init__(
        self,
        in_ch: int,
        out_ch: int,
        kernel_size: int = 3,
        stride: int = 1,
        padding: int | None = None,
        dilation: int = 1,
        bias: bool = True,
        modulated: bool = True,
        impl: str = "torch",
    ) -> None:
        super().__init__()
        if impl not in IMPLS:
            raise ValueError(f"deform impl must be one of {IMPLS}, got {impl!r}")
        self.k = kernel_size
        self.stride = stride
        self.padding = dilation * (kernel_size - 1) // 2 if padding is None else padding
        self.dilation = dilation
        self.modulated = modulated
        self.impl = impl
        taps = kernel_size * kernel_size
        self.offset_conv = nn.Conv2d(in_ch, taps * (3 if modulated else 2), 3, stride, 1)
        nn.init.zeros_(self.offset_conv.weight)
        nn.init.zeros_(self.offset_conv.bias)  # type: ignore[arg-type]
        self.weight = nn.Parameter(torch.empty(out_ch, in_ch, kernel_size, kernel_size))
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        self.bias = nn.Parameter(torch.zeros(out_ch)) if bias else None

    def forward(self, x: Tensor) -> Tensor:
        taps = self.k * self.k
        raw = self.offset_conv(x)
        offset = raw[:, : 2 * taps]
        mask = 2.0 * torch.sigmoid(raw[:, 2 * taps :]) if self.modulated else None
        return deform_conv2d(
            x,
            offset,
            self.weight,
            self.bias,
            mask,
            self.stride,
            self.padding,
            self.dilation,
            self.impl,
        )
