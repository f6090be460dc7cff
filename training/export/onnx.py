"""`celldepth-train export RUN/best.pt --out model.onnx`: checkpoint -> ONNX, verified.

The graph has inputs ``image, sparse, weight, fill`` and output ``depth`` (plus ``uncertainty``,
the σ head's per-pixel Laplace scale in µm, for a model trained with ``uncertainty: true``), all
float32 (1, 1, H, W) with H and W dynamic (multiples of 32: the engine pads, see
``service.core.preprocess.pad_inputs``). Deformable convs become the native ONNX ``DeformConv``
op (opset 19, run by onnxruntime ≥ 1.25 on CPU) and the NSPN loop is unrolled to its fixed
iteration count. Metadata (JSON strings in ``metadata_props``): name, version, model_config,
training_config, pixel_size_um, tip_diameter_um, pad_multiple, normalization,
nspn_iterations, metrics, created, torch/onnxruntime versions, opset, tta, (optional)
postprocess, training_data (content and split hashes of the training folders) and
weights_sha256: the sha256 of ``NAME.pt``, the weights-only checkpoint written beside
``NAME.onnx`` once the export passed (training.export.weights; ``train --init NAME.pt``).

After export the model must pass ``onnx.checker`` and match the PyTorch model (torch deform
impl) on fresh realistic inputs at two sizes to ≤ 1e-3 µm (max abs); otherwise the output
is deleted and the command exits 1.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
import warnings
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import onnxruntime as ort
import torch
from torch import nn

from service.core import preprocess, symmetry
from service.core.residual import ResidualCorrection
from service.runtime.session import open_session
from training.config import residual_correction_arg
from training.export.perf import gflops, inputs_for, median_p95, run_times_ms
from training.export.weights import sha256_hex, weights_bytes, write_weights
from training.modeling.build import build_from_checkpoint

INPUT_NAMES = list(preprocess.INPUT_NAMES)
OUTPUT_NAME = "depth"
UNCERTAINTY_NAME = "uncertainty"  # second output of a model with a σ head
DEFAULT_OPSET = 19
PARITY_TOL_UM = 1e-3
PARITY_SIZES = ((480, 640), (256, 320))
TRACE_SIZE = (96, 128)


def output_names(net: nn.Module) -> list[str]:
    """The graph's outputs: ``depth``, and ``uncertainty`` when ``net`` has a σ head."""
    has_head = getattr(net, "sigma_head", None) is not None
    return [OUTPUT_NAME, UNCERTAINTY_NAME] if has_head else [OUTPUT_NAME]


class DepthOnly(nn.Module):
    """Export wrapper: the network's ``depth`` output (and its σ, ``sigma``, if ``with_sigma``)."""

    def __init__(self, net: nn.Module, with_sigma: bool = False) -> None:
        super().__init__()
        self.net = net
        self.with_sigma = with_sigma

    def forward(
        self, image: torch.Tensor, sparse: torch.Tensor, weight: torch.Tensor, fill: torch.Tensor
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        out = self.net(image, sparse, weight, fill)
        if self.with_sigma:
            return out["depth"], out["sigma"]
        depth: torch.Tensor = out["depth"]
        return depth


def to_onnx_bytes(net: nn.Module, opset: int = DEFAULT_OPSET) -> bytes:
    """Trace ``net`` (deform_impl "onnx") with dynamic H, W into a serialized ONNX model."""
    gen = torch.Generator().manual_seed(0)
    args = tuple(torch.rand(1, 1, *TRACE_SIZE, generator=gen) for _ in INPUT_NAMES)
    outputs = output_names(net)
    dyn = {n: {2: "H", 3: "W"} for n in [*INPUT_NAMES, *outputs]}
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer warnings about shape-dependent Python ints
        torch.onnx.export(
            DepthOnly(net, len(outputs) > 1),
            args,
            buf,  # type: ignore[arg-type]  # file-like objects are accepted
            dynamo=False,
            opset_version=opset,
            input_names=INPUT_NAMES,
            output_names=outputs,
            dynamic_axes=dyn,
            do_constant_folding=True,
            autograd_inlining=False,
        )
    return buf.getvalue()


def metadata(
    ckpt: dict[str, Any],
    model_cfg: dict[str, Any],
    name: str,
    version: str,
    opset: int,
    post: ResidualCorrection | None = None,
    tta: str = "none",
) -> dict[str, str]:
    """metadata_props: every value a JSON string. ``post``: the contact-consistency
    correction the engine applies after the network (service.core.residual), if any;
    ``tta``: the test-time symmetry ensemble it runs with (service.core.symmetry)."""
    train_cfg = ckpt.get("train_config", {}) or {}
    normalization = {
        "function": "service.core.preprocess.normalize_image",
        "version": getattr(preprocess, "NORMALIZATION_VERSION", preprocess.NORMALIZATION),
        "description": preprocess.NORMALIZATION,
    }
    props: dict[str, Any] = {
        "name": name,
        "version": version,
        "model_config": model_cfg,
        "training_config": train_cfg,
        "pixel_size_um": train_cfg.get("pixel_size_um", 0.293),
        "tip_diameter_um": train_cfg.get("tip_diameter_um", 0.5),
        "pad_multiple": preprocess.PAD_MULTIPLE,
        "normalization": normalization,
        "nspn_iterations": model_cfg.get("nspn_iterations", 0),
        # how the engine must build the inputs (Table II ablations turn these off)
        "use_local": bool(train_cfg.get("use_local", True)),
        "use_global": bool(train_cfg.get("use_global", True)),
        "metrics": ckpt.get("metrics", {}),
        "epoch": ckpt.get("epoch"),
        "step": ckpt.get("step"),
        # per training folder: content and split hashes (training.data.run_data)
        "training_data": ckpt.get("training_data", []),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "torch_version": torch.__version__,
        "onnxruntime_version": ort.__version__,
        "opset": opset,
        "inputs": INPUT_NAMES,
        "output": OUTPUT_NAME,
    }
    if model_cfg.get("uncertainty"):
        props["outputs"] = [OUTPUT_NAME, UNCERTAINTY_NAME]
    if post is not None:
        props["postprocess"] = {"residual_correction": post.to_json()}
    props["tta"] = symmetry.check_mode(tta)
    return {k: json.dumps(v, default=str) for k, v in props.items()}


def attach_metadata(model_bytes: bytes, props: dict[str, str]) -> onnx.ModelProto:
    """Parse, set metadata_props and doc string, run the checker."""
    model = onnx.load_from_string(model_bytes)
    del model.metadata_props[:]
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.doc_string = "celldepth: image + sparse contacts -> dense height (µm)"
    model.producer_name = "celldepth-train export"
    onnx.checker.check_model(model, full_check=True)
    return model


def parity(
    session: Any,
    reference: nn.Module,
    pixel_size_um: float,
    tip_diameter_um: float,
    seed: int,
) -> list[tuple[tuple[int, int], float]]:
    """Max |ORT − torch| (µm) on fresh realistic inputs at each of PARITY_SIZES, over every
    output (``uncertainty`` compared with the torch model's ``sigma``)."""
    rng = np.random.default_rng(seed)
    keys = {OUTPUT_NAME: "depth", UNCERTAINTY_NAME: "sigma"}
    names = [o.name for o in session.get_outputs()]
    results = []
    for size in PARITY_SIZES:
        feeds = inputs_for(size, rng, pixel_size_um, tip_diameter_um)
        got = session.run(names, feeds)
        with torch.no_grad():
            ref = reference(*(torch.from_numpy(feeds[n]) for n in INPUT_NAMES))
        diff = max(
            float(np.abs(g - ref[keys[n]].numpy()).max()) for n, g in zip(names, got, strict=True)
        )
        results.append((size, diff))
    return results


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", type=Path, help="training checkpoint, e.g. RUN/best.pt")
    p.add_argument("--out", type=Path, required=True, help="output .onnx path")
    p.add_argument("--iterations", type=int, help="NSPN iterations to unroll (default: trained)")
    p.add_argument("--opset", type=int, default=DEFAULT_OPSET, help="ONNX opset (≥ 19)")
    p.add_argument("--name", default="celldepth-default", help="model name in the metadata")
    p.add_argument("--version", default="0.1.0", help="model version in the metadata")
    p.add_argument("--seed", type=int, default=12345, help="seed of the parity inputs")
    p.add_argument("--threads", type=int, default=2, help="ORT threads for the latency figure")
    p.add_argument(
        "--optimized-out",
        type=Path,
        help="also write an ORT offline-optimized model (ORT_ENABLE_EXTENDED)",
    )
    p.add_argument("--no-bench", action="store_true", help="skip params/GFLOPs/latency figures")
    p.add_argument(
        "--residual-correction",
        type=residual_correction_arg,
        metavar="JSON",
        help="ship the contact-consistency correction with these parameters, e.g. "
        '\'{"ring_inner_px": 3, "ring_outer_px": 5, "sigma_px": 8, "clip_um": 1}\' '
        "(choose them with python -m training.tuning.residual_sweep)",
    )
    p.add_argument(
        "--tta",
        choices=list(symmetry.MODES),
        default="none",
        help="test-time symmetry ensemble the engine runs the model with (1/2/4/8 passes)",
    )


def run(args: argparse.Namespace) -> int:
    if args.opset < 19:
        print("export: --opset must be ≥ 19 (DeformConv)", file=sys.stderr)
        return 2
    ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    net, model_cfg = build_from_checkpoint(ckpt, "onnx", args.iterations)
    reference, _ = build_from_checkpoint(ckpt, "torch", args.iterations)
    post = getattr(args, "residual_correction", None)
    tta = getattr(args, "tta", "none")
    props = metadata(ckpt, model_cfg, args.name, args.version, args.opset, post, tta)
    pt_bytes = weights_bytes(ckpt["model"], model_cfg)  # NAME.pt beside NAME.onnx
    props["weights_sha256"] = json.dumps(sha256_hex(pt_bytes))
    t0 = time.perf_counter()
    model = attach_metadata(to_onnx_bytes(net, args.opset), props)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(args.out))
    print(
        f"exported {args.out} ({args.out.stat().st_size / 1e6:.2f} MB, opset {args.opset}) "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    session = open_session(args.out)
    pixel, tip = json.loads(props["pixel_size_um"]), json.loads(props["tip_diameter_um"])
    diffs = parity(session, reference, pixel, tip, args.seed)
    for (h, w), diff in diffs:
        print(f"parity {h}x{w}: max |onnxruntime - torch| = {diff:.2e} µm")
    worst = max(d for _, d in diffs)
    if not worst <= PARITY_TOL_UM:
        args.out.unlink(missing_ok=True)
        print(
            f"EXPORT FAILED: parity {worst:.3e} µm > {PARITY_TOL_UM} µm; deleted {args.out}",
            file=sys.stderr,
        )
        return 1
    write_weights(args.out.with_suffix(".pt"), pt_bytes)
    if not args.no_bench:
        report(args, reference)
    return 0


def report(args: argparse.Namespace, reference: nn.Module) -> None:
    """Print params, GFLOPs and ORT latency at 640×480; optionally write an optimized model."""
    params = sum(p.numel() for p in reference.parameters())
    print(f"parameters: {params:,}  GFLOPs at 640x480: {gflops(reference, (480, 640)):.2f}")
    if args.optimized_out:
        open_session(args.out, level="extended", optimized_out=args.optimized_out)
        print(f"wrote ORT-optimized model {args.optimized_out}")
    med, p95 = median_p95(run_times_ms(str(args.out), (480, 640), threads=args.threads))
    print(f"ORT latency at 640x480, {args.threads} threads: median {med:.1f} ms, p95 {p95:.1f} ms")
