"""Deformable convolution: torch reference semantics and parity with ONNX Runtime's DeformConv."""

from __future__ import annotations

import io
import warnings

import numpy as np
import onnxruntime as ort
import pytest
import torch
import torch.nn.functional as F

from celldepth.training.modeling.deform import DeformConv2d, deform_conv2d, deform_conv2d_torch

torch.set_num_threads(1)


class _Op(torch.nn.Module):
    """Wraps the functional op so it can be exported with its weight as an initializer."""

    def __init__(
        self,
        weight: torch.Tensor,
        bias: torch.Tensor | None,
        stride: int,
        pad: int,
        dil: int,
        impl: str,
    ) -> None:
        super().__init__()
        self.weight = torch.nn.Parameter(weight)
        self.bias = None if bias is None else torch.nn.Parameter(bias)
        self.stride, self.pad, self.dil, self.impl = stride, pad, dil, impl

    def forward(self, x: torch.Tensor, offset: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return deform_conv2d(
            x, offset, self.weight, self.bias, mask, self.stride, self.pad, self.dil, self.impl
        )


def _ort_run(
    module: torch.nn.Module,
    args: tuple[torch.Tensor, ...],
    names: list[str],
) -> np.ndarray:
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module,
            args,
            buf,  # type: ignore[arg-type]
            dynamo=False,
            opset_version=19,
            input_names=names,
            output_names=["y"],
            autograd_inlining=False,
        )
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(buf.getvalue(), opts, providers=["CPUExecutionProvider"])
    out: np.ndarray = sess.run(None, {n: a.numpy() for n, a in zip(names, args, strict=True)})[0]
    return out


@pytest.mark.parametrize(
    ("k", "stride", "pad", "dil"), [(3, 1, 1, 1), (3, 2, 1, 1), (3, 1, 2, 2), (1, 1, 0, 1)]
)
def test_torch_matches_onnxruntime(k: int, stride: int, pad: int, dil: int) -> None:
    gen = torch.Generator().manual_seed(k + 10 * stride + 100 * dil)
    b, c, o, h, w = 2, 3, 4, 13, 17
    oh = (h + 2 * pad - dil * (k - 1) - 1) // stride + 1
    ow = (w + 2 * pad - dil * (k - 1) - 1) // stride + 1
    x = torch.randn(b, c, h, w, generator=gen)
    offset = 2.5 * torch.randn(b, 2 * k * k, oh, ow, generator=gen)  # many fall off the edge
    mask = torch.rand(b, k * k, oh, ow, generator=gen)
    module = _Op(
        torch.randn(o, c, k, k, generator=gen),
        torch.randn(o, generator=gen),
        stride,
        pad,
        dil,
        "onnx",
    ).eval()
    got = _ort_run(module, (x, offset, mask), ["x", "offset", "mask"])
    module.impl = "torch"
    with torch.no_grad():
        ref = module(x, offset, mask).numpy()
    assert got.shape == ref.shape == (b, o, oh, ow)
    assert float(np.abs(got - ref).max()) < 1e-4


def test_zero_offsets_equal_plain_convolution() -> None:
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(1, 3, 9, 11, generator=gen)
    weight = torch.randn(5, 3, 3, 3, generator=gen)
    bias = torch.randn(5, generator=gen)
    for stride in (1, 2):
        oh, ow = (9 - 1) // stride + 1, (11 - 1) // stride + 1
        offset = torch.zeros(1, 18, oh, ow)
        got = deform_conv2d_torch(x, offset, weight, bias, None, stride, 1, 1)
        torch.testing.assert_close(got, F.conv2d(x, weight, bias, stride, 1), atol=1e-5, rtol=1e-5)


def test_offset_layout_is_dy_then_dx() -> None:
    """A 1×1 tap with offset (dy=1, dx=0) reads the row below; (0, 2) reads two columns right."""
    x = torch.arange(30, dtype=torch.float32).view(1, 1, 5, 6)
    one = torch.ones(1, 1, 1, 1)
    down = torch.zeros(1, 2, 5, 6)
    down[:, 0] = 1.0
    got = deform_conv2d_torch(x, down, one)
    torch.testing.assert_close(got[0, 0, :4], x[0, 0, 1:])
    assert float(got[0, 0, 4].abs().max()) == 0.0  # below the last row: zero
    right = torch.zeros(1, 2, 5, 6)
    right[:, 1] = 2.0
    got = deform_conv2d_torch(x, right, one)
    torch.testing.assert_close(got[0, 0, :, :4], x[0, 0, :, 2:])


def test_half_pixel_offset_interpolates() -> None:
    x = torch.tensor([[[[0.0, 10.0, 20.0]]]])
    offset = torch.zeros(1, 2, 1, 3)
    offset[:, 1] = 0.5
    got = deform_conv2d_torch(x, offset, torch.ones(1, 1, 1, 1))
    torch.testing.assert_close(got.flatten(), torch.tensor([5.0, 15.0, 10.0]))  # 20·0.5 at the edge


def test_module_starts_as_ordinary_convolution_and_learns_offsets() -> None:
    layer = DeformConv2d(3, 4, 3)
    x = torch.randn(2, 3, 8, 8, generator=torch.Generator().manual_seed(2))
    ref = F.conv2d(x, layer.weight, layer.bias, 1, 1)
    out = layer(x)
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
    out.square().sum().backward()
    grad = layer.offset_conv.weight.grad
    assert grad is not None and float(grad.abs().sum()) > 0


def test_gradients_match_finite_differences() -> None:
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(1, 2, 5, 5, generator=gen, dtype=torch.float64, requires_grad=True)
    offset = 0.3 + 0.4 * torch.rand(1, 18, 5, 5, generator=gen, dtype=torch.float64)
    offset.requires_grad_(True)
    weight = torch.randn(2, 2, 3, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda a, b, c: deform_conv2d_torch(a, b, c, None, None, 1, 1, 1), (x, offset, weight)
    )


def test_unknown_impl_rejected() -> None:
    with pytest.raises(ValueError, match="impl"):
        DeformConv2d(1, 1, impl="cuda")
