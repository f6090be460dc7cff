"""The training fast paths compute what the reference implementations compute.

- deformable conv: ``deform_conv2d_sampled`` (one grid_sample, one matmul) against the corner
  gather ``deform_conv2d_torch``: values and the gradients of x, offset, weight, bias and mask
  to 1e-5 (float32 rounding; values and gradients are O(1)); at integer sampling points (zero
  offsets) the plain convolution and the reference's offset gradient (the floor() side);
- SPP: the cascade of separable pools equals the direct 5/9/13 pools, values exactly and
  gradients to 1e-5 (the same routed terms summed in another order; inputs without ties);
- the network: the bundled checkpoint loads (same state_dict keys) and, in training mode,
  matches the reference paths (benchmarks/train_step_setup.reference_paths, NCHW weights):
  every output to 1e-4 µm, every parameter gradient to 2e-4 of its largest entry (measured:
  1e-5 µm and 2e-5; float32 rounding of other conv algorithms and sum orders); in eval
  mode it matches the bundled ONNX graph (exported from the reference code) within the export's
  parity tolerance.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from benchmarks.train_step_setup import default_layout, reference_paths
from celldepth.runtime.session import open_session
from celldepth.settings import BUNDLED_MODEL
from celldepth.training.export.onnx import INPUT_NAMES, PARITY_TOL_UM
from celldepth.training.export.perf import inputs_for
from celldepth.training.export.weights import load_weights
from celldepth.training.modeling.blocks import cascaded_max_pools, conv_bn_relu
from celldepth.training.modeling.build import build_from_config
from celldepth.training.modeling.deform import deform_conv2d_sampled, deform_conv2d_torch

torch.set_num_threads(1)
TOL = 1e-5


def _grads(
    fn: Callable[..., torch.Tensor], args: list[torch.Tensor | None], gout: torch.Tensor, **kw: int
) -> tuple[torch.Tensor, list[torch.Tensor | None]]:
    leaves = [None if a is None else a.detach().clone().requires_grad_() for a in args]
    out = fn(*leaves, **kw)
    (out * gout).sum().backward()
    return out.detach(), [None if a is None else a.grad for a in leaves]


@pytest.mark.parametrize(
    ("k", "stride", "pad", "dil", "hw"),
    [(3, 1, 1, 1, (16, 16)), (3, 2, 1, 1, (13, 17)), (3, 1, 2, 2, (9, 30)), (1, 1, 0, 1, (5, 1))],
)
def test_sampled_deform_matches_the_reference_with_gradients(
    k: int, stride: int, pad: int, dil: int, hw: tuple[int, int]
) -> None:
    gen = torch.Generator().manual_seed(k + 10 * stride + 100 * dil)
    b, c, o, (h, w) = 2, 5, 4, hw
    oh = (h + 2 * pad - dil * (k - 1) - 1) // stride + 1
    ow = (w + 2 * pad - dil * (k - 1) - 1) // stride + 1
    args = [
        torch.randn(b, c, h, w, generator=gen),
        2.5 * torch.randn(b, 2 * k * k, oh, ow, generator=gen),  # many taps off the edge
        torch.randn(o, c, k, k, generator=gen),
        torch.randn(o, generator=gen),
        torch.rand(b, k * k, oh, ow, generator=gen),
    ]
    gout = torch.randn(b, o, oh, ow, generator=gen)
    kw = {"stride": stride, "padding": pad, "dilation": dil}
    ref, ref_grads = _grads(deform_conv2d_torch, args, gout, **kw)
    got, got_grads = _grads(deform_conv2d_sampled, args, gout, **kw)
    torch.testing.assert_close(got, ref, atol=TOL, rtol=TOL)
    names = ("x", "offset", "weight", "bias", "mask")
    for name, g, r in zip(names, got_grads, ref_grads, strict=True):
        assert g is not None and r is not None
        torch.testing.assert_close(g, r, atol=TOL, rtol=TOL, msg=name)


def test_integer_points_sample_exactly_and_take_the_floor_side_gradient() -> None:
    """Zero offsets (an untrained layer): the plain convolution, and the offset gradient of
    the reference (x[i + 1] − x[i] at an integer point, not x[i] − x[i − 1])."""
    gen = torch.Generator().manual_seed(7)
    x = torch.randn(2, 3, 16, 23, generator=gen)
    weight = torch.randn(4, 3, 3, 3, generator=gen)
    offset = torch.zeros(2, 18, 16, 23)
    gout = torch.randn(2, 4, 16, 23, generator=gen)
    args = [x, offset, weight, None, None]
    got, got_grads = _grads(deform_conv2d_sampled, args, gout, padding=1)
    _, ref_grads = _grads(deform_conv2d_torch, args, gout, padding=1)
    torch.testing.assert_close(got, F.conv2d(x, weight, None, 1, 1), atol=TOL, rtol=TOL)
    torch.testing.assert_close(got_grads[1], ref_grads[1], atol=TOL, rtol=TOL)


def test_channels_last_input_gives_the_same_values_channels_last() -> None:
    gen = torch.Generator().manual_seed(8)
    x = torch.randn(2, 6, 9, 11, generator=gen)
    offset, mask = 1.5 * torch.randn(2, 18, 9, 11, generator=gen), torch.rand(2, 9, 9, 11)
    weight = torch.randn(6, 6, 3, 3, generator=gen)
    nchw = deform_conv2d_sampled(x, offset, weight, None, mask, 1, 1, 1)
    cl = x.contiguous(memory_format=torch.channels_last)
    got = deform_conv2d_sampled(cl, offset, weight, None, mask, 1, 1, 1)
    assert got.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(got, nchw, atol=TOL, rtol=TOL)


@pytest.mark.parametrize(("sizes", "hw"), [((5, 9, 13), (16, 16)), ((3, 7), (6, 21))])
def test_cascaded_pools_equal_direct_pools_with_gradients(
    sizes: tuple[int, ...], hw: tuple[int, int]
) -> None:
    gen = torch.Generator().manual_seed(len(sizes))
    x = torch.randn(2, 3, *hw, generator=gen)  # continuous values: no tied maxima
    grads = [torch.randn(2, 3, *hw, generator=gen) for _ in sizes]
    a, b = x.clone().requires_grad_(), x.clone().requires_grad_()
    got = cascaded_max_pools(a, sizes)
    ref = [F.max_pool2d(b, k, 1, k // 2) for k in sizes]
    for g, r in zip(got, ref, strict=True):
        torch.testing.assert_close(g, r, atol=0, rtol=0)
    sum((g * w).sum() for g, w in zip(got, grads, strict=True)).backward()
    sum((r * w).sum() for r, w in zip(ref, grads, strict=True)).backward()
    # each pixel's gradient is the same sum of routed terms, added in another order
    torch.testing.assert_close(a.grad, b.grad, atol=TOL, rtol=TOL)


def test_cascaded_pools_reject_even_or_unsorted_sizes() -> None:
    for sizes in ((4,), (9, 5)):
        with pytest.raises(ValueError, match="odd and increasing"):
            cascaded_max_pools(torch.zeros(1, 1, 4, 4), sizes)


def test_conv_units_store_weights_channels_last_and_return_channels_last_maps() -> None:
    unit = conv_bn_relu(3, 8)
    assert unit[0].weight.is_contiguous(memory_format=torch.channels_last)
    out = unit(torch.rand(2, 3, 16, 16))
    assert out.is_contiguous(memory_format=torch.channels_last) and not out.is_contiguous()


Weights = tuple[dict[str, torch.Tensor], dict[str, Any]]


@pytest.fixture(scope="module")
def bundled() -> Weights:
    state, config = load_weights(BUNDLED_MODEL.with_suffix(".pt"))
    assert config is not None
    return state, config


def _net(bundled: Weights) -> torch.nn.Module:
    state, config = bundled
    net, _ = build_from_config(config)
    net.load_state_dict(state)  # strict: the state_dict keys did not change
    return net


def test_bundled_checkpoint_trains_as_on_the_reference_paths(bundled: Weights) -> None:
    feeds = inputs_for((64, 96), np.random.default_rng(0))
    args = [torch.from_numpy(np.concatenate([feeds[n]] * 2)) for n in INPUT_NAMES]
    results = []
    for old in (False, True):
        net = _net(bundled).train()
        if old:
            default_layout(net)
        with reference_paths() if old else contextlib.nullcontext():
            out = net(*args)
        maps = [out["depth"], out["init"], out["sigma"], *out["aux"]]
        sum(m.square().mean() for m in maps).backward()
        grads = {n: p.grad.clone() for n, p in net.named_parameters() if p.grad is not None}
        results.append(([m.detach() for m in maps], grads))
    (new_maps, new_grads), (old_maps, old_grads) = results
    for a, b in zip(new_maps, old_maps, strict=True):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)
    assert new_grads.keys() == old_grads.keys() and len(new_grads) > 50
    for name, g in new_grads.items():
        scale = float(old_grads[name].abs().max()) + 1e-12
        assert float((g - old_grads[name]).abs().max()) <= 2e-4 * scale, name


def test_bundled_checkpoint_matches_the_bundled_onnx_graph(bundled: Weights) -> None:
    net = _net(bundled).eval()
    session = open_session(BUNDLED_MODEL, threads=1)
    feeds = inputs_for((96, 128), np.random.default_rng(1))
    names = [o.name for o in session.get_outputs()]
    assert names == ["depth", "uncertainty"]
    got = dict(zip(names, session.run(names, feeds), strict=True))
    with torch.no_grad():
        out = net(*(torch.from_numpy(feeds[n]) for n in INPUT_NAMES))
    assert float(np.abs(got["depth"] - out["depth"].numpy()).max()) <= PARITY_TOL_UM
    assert float(np.abs(got["uncertainty"] - out["sigma"].numpy()).max()) <= PARITY_TOL_UM
