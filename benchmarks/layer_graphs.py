"""The graphs that benchmarks/bench_layers.py compares, and their inputs.

The project's NSPN steps (celldepth.training.modeling.nspn) exported by torch, the same steps as one
ONNX DeformConv per step built with onnx.helper, NLSPN's signed affinities for comparison, and
an NSPN whose head is the identity so that random head outputs can be fed directly.
"""

from __future__ import annotations

import io
import warnings
from collections.abc import Iterable

import numpy as np
import onnx
import torch
from onnx import TensorProto, helper
from torch import Tensor, nn

from celldepth.training.modeling.nspn import (
    NEIGHBOURS,
    NSPN,
    Ring,
    propagate,
    ring_footprint,
    sample_ring,
)

OPSET = 19
RAW_CH = 3 * NEIGHBOURS + 1  # the NSPN head's outputs: 16 offsets, 8 logits, 1 confidence
STEP_INPUTS = ["init", "sparse", "weight", "offsets", "aff", "centre"]


class Steps(nn.Module):
    """The project's NSPN steps on given coefficients: footprints once, then ``propagate``.

    forward(init, sparse, weight (B, 1, H, W), offsets (B, 16, H, W) pixels, aff (B, 8, H·W),
    centre (B, 1, H·W)) -> (B, 1, H, W).
    """

    def __init__(self, iterations: int) -> None:
        super().__init__()
        self.iterations = iterations

    def forward(self, *args: Tensor) -> Tensor:
        init, sparse, weight, offsets, aff, centre = args
        ring = ring_footprint(offsets)
        return propagate(init, ring, aff, centre, sparse, weight, self.iterations)


def export_bytes(module: nn.Module, args: tuple[Tensor, ...], names: list[str]) -> bytes:
    """``module`` traced at the shapes of ``args`` into a serialized ONNX model (opset 19)."""
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer warnings about shape-dependent Python ints
        torch.onnx.export(
            module.eval(),
            args,
            buf,  # type: ignore[arg-type]  # file-like objects are accepted
            dynamo=False,
            opset_version=OPSET,
            input_names=names,
            output_names=["out"],
        )
    return buf.getvalue()


def _reinject_nodes(nodes: list[onnx.NodeProto], d: str, tag: str) -> str:
    """Append d + weight·(sparse − d) to ``nodes``; returns its output's name."""
    nodes.append(helper.make_node("Sub", ["sparse", d], [f"{tag}_diff"]))
    nodes.append(helper.make_node("Mul", ["weight", f"{tag}_diff"], [f"{tag}_dw"]))
    nodes.append(helper.make_node("Add", [d, f"{tag}_dw"], [f"{tag}_d"]))
    return f"{tag}_d"


def deform_steps_graph(h: int, w: int, iterations: int) -> bytes:
    """The same steps with one DeformConv per step: inputs init, sparse, weight (1, 1, H, W),
    offset (1, 18, H, W) (tap-major (dy, dx), centre tap 0), mask (1, 9, H, W) (affinities,
    centre weight at tap 4); output ``out`` (1, 1, H, W)."""
    nodes: list[onnx.NodeProto] = []
    d = "init"
    for i in range(iterations):
        d = _reinject_nodes(nodes, d, f"r{i}")
        conv = helper.make_node(
            "DeformConv",
            [d, "ones", "offset", "", "mask"],
            [f"s{i}"],
            kernel_shape=[3, 3],
            pads=[1, 1, 1, 1],
            strides=[1, 1],
            dilations=[1, 1],
            group=1,
            offset_group=1,
        )
        nodes.append(conv)
        d = f"s{i}"
    nodes.append(helper.make_node("Identity", [_reinject_nodes(nodes, d, "last")], ["out"]))

    def value(name: str, ch: int) -> onnx.ValueInfoProto:
        return helper.make_tensor_value_info(name, TensorProto.FLOAT, [1, ch, h, w])

    ins = [value("init", 1), value("sparse", 1), value("weight", 1)]
    ins += [value("offset", 18), value("mask", 9)]
    ones = helper.make_tensor("ones", TensorProto.FLOAT, [1, 1, 3, 3], [1.0] * 9)
    graph = helper.make_graph(nodes, "deform_steps", ins, [value("out", 1)], [ones])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 9
    onnx.checker.check_model(model)
    return model.SerializeToString()


def identity_nspn() -> NSPN:
    """The project's NSPN whose 1×1 head is the identity: ``coefficients(raw)`` reads the
    head's 25 outputs (B, 25, H, W) directly."""
    net = NSPN(RAW_CH)
    with torch.no_grad():
        net.head.weight.copy_(torch.eye(RAW_CH).view(RAW_CH, RAW_CH, 1, 1))
        net.head.bias.zero_()  # type: ignore[union-attr]
    return net.eval()


def signed_coefficients(net: NSPN, raw: Tensor) -> tuple[Ring, Tensor, Tensor]:
    """NLSPN's signed affinities tanh(a)/γ, with ``net.coefficients``' footprint, confidence,
    normalization (Σ|aff| ≤ 1) and centre weight; raw (B, 25, H, W) head outputs."""
    b = raw.shape[0]
    ring = ring_footprint(raw[:, : 2 * NEIGHBOURS])
    logits = raw[:, 2 * NEIGHBOURS : 3 * NEIGHBOURS].reshape(b, NEIGHBOURS, -1)
    conf_k = sample_ring(torch.sigmoid(raw[:, 3 * NEIGHBOURS :]), ring)
    valid_k = ring.w.view(b, NEIGHBOURS, 4, -1).sum(dim=2)
    aff = torch.tanh(logits) / net.gamma.abs() * conf_k
    aff = aff / torch.clamp(aff.abs().sum(dim=1, keepdim=True) + 1e-4, min=1.0)
    return ring, aff, 1.0 - (aff * valid_k).sum(dim=1, keepdim=True)


def step_feeds(
    raw: Tensor, aff: Tensor, centre: Tensor, init: Tensor, rng: np.random.Generator
) -> dict:
    """{"gather": feeds of the Steps graph, "deform": feeds of the DeformConv graph} for the
    same coefficients: raw (1, 25, H, W) head outputs, aff (1, 8, H·W), centre (1, 1, H·W),
    init (1, 1, H, W) µm; contacts (weight 1, 0–6 µm) pin about 1 % of the cells."""
    h, w = init.shape[-2:]
    weight = (rng.random((1, 1, h, w)) < 0.01).astype(np.float32)  # a few pinned cells
    sparse = (weight * rng.uniform(0.0, 6.0, (1, 1, h, w))).astype(np.float32)
    offsets = raw[:, : 2 * NEIGHBOURS].numpy()
    aff_map, centre_map = aff.numpy().reshape(1, NEIGHBOURS, h, w), centre.numpy()
    base = {"init": init.numpy(), "sparse": sparse, "weight": weight}
    gather = {**base, "offsets": offsets, "aff": aff.numpy(), "centre": centre_map}
    zero = np.zeros((1, 2, h, w), np.float32)
    deform = {
        **base,
        "offset": np.concatenate([offsets[:, :8], zero, offsets[:, 8:]], axis=1),
        "mask": np.concatenate([aff_map[:, :4], centre_map.reshape(1, 1, h, w), aff_map[:, 4:]], 1),
    }
    return {"gather": gather, "deform": deform}


def as_feeds(names: list[str], tensors: Iterable[Tensor]) -> dict[str, np.ndarray]:
    """ORT feeds: ``names`` paired with the numpy arrays of ``tensors``."""
    return {n: t.numpy() for n, t in zip(names, tensors, strict=True)}
