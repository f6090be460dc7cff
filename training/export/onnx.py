"""`celldepth-train export RUN/best.pt --out model.onnx`: checkpoint -> ONNX, verified.

The stage is :func:`export` over an :class:`ExportConfig`; the command line (one flag per
field, celldepth.training.fields) only parses.

The graph has inputs ``image, sparse, weight, fill`` and output ``depth`` (plus ``uncertainty``,
the σ head's per-pixel Laplace scale in µm, for a model trained with ``uncertainty: true``), all
float32 (1, 1, H, W) with H and W dynamic (multiples of 32: the engine pads, see
``celldepth.core.preprocess.pad_inputs``). Deformable convs become the native ONNX ``DeformConv``
op (opset 19, run by onnxruntime ≥ 1.25 on CPU) and the NSPN loop is unrolled to its fixed
iteration count. Metadata (JSON strings in ``metadata_props``): name, version, model_config,
training_config, pixel_size_um, tip_diameter_um, pad_multiple, normalization,
nspn_iterations, metrics, created, torch/onnxruntime versions, opset, tta, (optional)
postprocess, training_data (content and split hashes of the training folders) and
weights_sha256: the sha256 of ``NAME.pt``, the weights-only checkpoint written beside
``NAME.onnx`` once the export passed (celldepth.training.export.weights; ``train --init NAME.pt``).

After export the model must pass ``onnx.checker`` and match the PyTorch model (torch deform
impl) on fresh realistic inputs at two sizes to ≤ 1e-3 µm (max abs); otherwise the output
is deleted (ExportError; the command exits 1).
"""

from __future__ import annotations

import argparse
import io
import json
import shlex
import sys
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
from torch import nn

from celldepth.core import symmetry
from celldepth.core.residual import ResidualCorrection
from celldepth.runtime.session import open_session
from celldepth.training import fields
from celldepth.training.config import residual_correction_arg
from celldepth.training.export.metadata import (
    INPUT_NAMES,
    OUTPUT_NAME,
    UNCERTAINTY_NAME,
    attach_metadata,
    metadata,
)
from celldepth.training.export.perf import gflops, inputs_for, median_p95, run_times_ms
from celldepth.training.export.weights import sha256_hex, weights_bytes, write_weights
from celldepth.training.fields import setting
from celldepth.training.modeling.build import build_from_checkpoint
from celldepth.training.modeling.model import CellDepthNet

__all__ = ["ExportConfig", "ExportError", "ExportResult", "add_arguments", "attach_metadata"]
__all__ += ["command_line", "config_from_args", "export", "metadata", "parity", "run"]
__all__ += ["to_onnx_bytes"]

DEFAULT_OPSET = 19
PARITY_TOL_UM = 1e-3
PARITY_SIZES = ((480, 640), (256, 320))
TRACE_SIZE = (96, 128)


def output_names(net: nn.Module) -> list[str]:
    """The graph's outputs: ``depth``, and ``uncertainty`` when ``net`` has a σ head."""
    has_head = isinstance(net, CellDepthNet) and net.sigma_head is not None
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


def parity(
    session: ort.InferenceSession,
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


@dataclass(frozen=True)
class ExportConfig:
    """How a checkpoint becomes a served model: the metadata's name and version, the NSPN
    iterations to unroll (None: the trained count), the opset, the parity inputs' seed, the
    engine's test-time ensemble and contact-consistency correction, and whether to measure
    params / GFLOPs / ORT latency (with ``threads``)."""

    name: str = setting("celldepth-default", "model name in the metadata")
    version: str = setting("0.1.0", "model version in the metadata")
    iterations: int | None = setting(None, "NSPN iterations to unroll (none: as trained)")
    opset: int = setting(DEFAULT_OPSET, "ONNX opset (≥ 19)")
    seed: int = setting(12345, "seed of the parity inputs")
    threads: int = setting(2, "ORT threads for the latency figure")
    tta: str = setting(
        "none",
        "test-time symmetry ensemble the engine runs the model with (1/2/4/8 passes)",
        choices=list(symmetry.MODES),
    )
    residual_correction: ResidualCorrection | None = None
    bench: bool = True


class ExportError(RuntimeError):
    """The exported graph failed its parity check (the output was deleted)."""


@dataclass(frozen=True)
class ExportResult:
    """The written model ``onnx`` and weights-only ``weights`` (NAME.pt beside it), the parity
    per size ((H, W), max |ORT − torch| µm) and the metadata ``props`` written."""

    onnx: Path
    weights: Path
    parity: list[tuple[tuple[int, int], float]]
    props: dict[str, str]


def export(
    cfg: ExportConfig, checkpoint: Path, out: Path, *, optimized_out: Path | None = None
) -> ExportResult:
    """Export ``checkpoint`` to ``out`` (+ ``out.pt``), verified (module docstring).
    ValueError for an opset below 19; ExportError when parity fails."""
    if cfg.opset < 19:
        raise ValueError("--opset must be ≥ 19 (DeformConv)")
    ckpt = torch.load(checkpoint, map_location="cpu", weights_only=False)
    net, model_cfg = build_from_checkpoint(ckpt, "onnx", cfg.iterations)
    reference, _ = build_from_checkpoint(ckpt, "torch", cfg.iterations)
    post, tta = cfg.residual_correction, cfg.tta
    props = metadata(ckpt, model_cfg, cfg.name, cfg.version, cfg.opset, post, tta)
    pt_bytes = weights_bytes(ckpt["model"], model_cfg)  # NAME.pt beside NAME.onnx
    props["weights_sha256"] = json.dumps(sha256_hex(pt_bytes))
    t0 = time.perf_counter()
    model = attach_metadata(to_onnx_bytes(net, cfg.opset), props)
    out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(out))
    print(
        f"exported {out} ({out.stat().st_size / 1e6:.2f} MB, opset {cfg.opset}) "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    diffs = check_parity(out, reference, props, cfg.seed)
    write_weights(out.with_suffix(".pt"), pt_bytes)
    if cfg.bench:
        report(out, reference, cfg.threads, optimized_out)
    return ExportResult(out, out.with_suffix(".pt"), diffs, props)


def check_parity(
    out: Path, reference: nn.Module, props: dict[str, str], seed: int
) -> list[tuple[tuple[int, int], float]]:
    """Parity of the written model with ``reference``; deletes it and raises ExportError
    above PARITY_TOL_UM."""
    session = open_session(out)
    pixel, tip = json.loads(props["pixel_size_um"]), json.loads(props["tip_diameter_um"])
    diffs = parity(session, reference, pixel, tip, seed)
    for (h, w), diff in diffs:
        print(f"parity {h}x{w}: max |onnxruntime - torch| = {diff:.2e} µm")
    worst = max(d for _, d in diffs)
    if not worst <= PARITY_TOL_UM:
        out.unlink(missing_ok=True)
        raise ExportError(f"parity {worst:.3e} µm > {PARITY_TOL_UM} µm; deleted {out}")
    return diffs


def report(out: Path, reference: nn.Module, threads: int, optimized_out: Path | None) -> None:
    """Print params, GFLOPs and ORT latency at 640×480; optionally write an optimized model."""
    params = sum(p.numel() for p in reference.parameters())
    print(f"parameters: {params:,}  GFLOPs at 640x480: {gflops(reference, (480, 640)):.2f}")
    if optimized_out:
        open_session(out, level="extended", optimized_out=optimized_out)
        print(f"wrote ORT-optimized model {optimized_out}")
    med, p95 = median_p95(run_times_ms(str(out), (480, 640), threads=threads))
    print(f"ORT latency at 640x480, {threads} threads: median {med:.1f} ms, p95 {p95:.1f} ms")


def command_line(cfg: ExportConfig, checkpoint: Path, out: Path) -> str:
    """The ``celldepth-train export`` command that runs ``cfg``."""
    argv = [str(checkpoint), "--out", str(out), *fields.config_argv(cfg)]
    return shlex.join(["celldepth-train", "export", *argv])


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", type=Path, help="training checkpoint, e.g. RUN/best.pt")
    p.add_argument("--out", type=Path, required=True, help="output .onnx path")
    p.add_argument(
        "--optimized-out",
        type=Path,
        help="also write an ORT offline-optimized model (ORT_ENABLE_EXTENDED)",
    )
    fields.add_flags(p, ExportConfig, skip=("residual_correction", "bench"), with_defaults=True)
    p.add_argument("--no-bench", action="store_true", help="skip params/GFLOPs/latency figures")
    p.add_argument(
        "--residual-correction",
        type=residual_correction_arg,
        metavar="JSON",
        help="ship the contact-consistency correction with these parameters, e.g. "
        '\'{"ring_inner_px": 3, "ring_outer_px": 5, "sigma_px": 8, "clip_um": 1}\' '
        "(choose them with python -m celldepth.training.tuning.residual_sweep)",
    )


def config_from_args(args: argparse.Namespace) -> ExportConfig:
    cfg = ExportConfig(**fields.given(args, ExportConfig))
    return replace(cfg, residual_correction=args.residual_correction, bench=not args.no_bench)


def run(args: argparse.Namespace) -> int:
    try:
        export(config_from_args(args), args.checkpoint, args.out, optimized_out=args.optimized_out)
    except ValueError as exc:
        print(f"export: {exc}", file=sys.stderr)
        return 2
    except ExportError as exc:
        print(f"EXPORT FAILED: {exc}", file=sys.stderr)
        return 1
    return 0
