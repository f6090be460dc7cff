"""ONNX Runtime vs PyTorch eager on the same network and the same 640×480 inputs.

The network is the checkpoint's (``--checkpoint``) or, by default, a randomly initialised
CellDepthNet with the model config stored in ``--model``'s metadata (the cost does not depend
on the weights). It is exported in memory exactly as ``celldepth-train export`` does, and both
run with the same intra-op thread count. Writes JSON for ``celldepth bench`` to fold in.

    python benchmarks/bench_torch_vs_ort.py [--model M.onnx] [--threads 2] [--runs 30]
        [--json benchmarks/results/torch_vs_ort.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from celldepth.bench.common import loadavg, time_ms
from celldepth.runtime.card import decode_metadata
from celldepth.runtime.session import open_session
from celldepth.settings import BUNDLED_MODEL
from celldepth.training.export import onnx as export
from celldepth.training.export.perf import inputs_for
from celldepth.training.modeling.build import build_from_checkpoint, build_from_config


def _model_config(model: Path) -> dict[str, Any]:
    """The model_config stored in an exported model's metadata ({} if none)."""
    if not model.is_file():
        return {}
    meta = decode_metadata(dict(open_session(model).get_modelmeta().custom_metadata_map))
    return dict(meta.get("model_config") or {})


def _networks(args: argparse.Namespace) -> tuple[torch.nn.Module, torch.nn.Module, dict[str, Any]]:
    """(torch-eager net, export net) with identical weights, and the model config used."""
    if args.checkpoint:
        ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    else:
        torch.manual_seed(0)
        net, cfg = build_from_config(_model_config(args.model) or {"width": 24})
        ckpt = {"model": net.state_dict(), "model_config": cfg}
    eager, cfg_used = build_from_checkpoint(ckpt, "torch")
    exportable, _ = build_from_checkpoint(ckpt, "onnx")
    return eager, exportable, cfg_used


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=BUNDLED_MODEL)
    parser.add_argument("--checkpoint", type=Path, help="time this checkpoint's network instead")
    parser.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--json", type=Path, help="write the result here")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    eager, exportable, cfg = _networks(args)
    feeds = inputs_for((480, 640), np.random.default_rng(0))
    tensors = [torch.from_numpy(feeds[n]) for n in export.INPUT_NAMES]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "net.onnx"
        path.write_bytes(export.to_onnx_bytes(exportable))
        session = open_session(path, args.threads)  # as the service opens it (no spinning)
    load_before = loadavg()
    # ORT first: PyTorch's OpenMP threads keep spinning for a while after eager work
    t_ort = time_ms(lambda: session.run(["depth"], feeds), args.runs)
    got = session.run(["depth"], feeds)[0]
    with torch.inference_mode():
        ref = eager(*tensors)["depth"].numpy()
        t_torch = time_ms(lambda: eager(*tensors), args.runs)
    result = {
        "threads": args.threads,
        "runs": args.runs,
        "model_config": cfg,
        "source": str(args.checkpoint or f"random init, config of {args.model}"),
        "torch_median_ms": t_torch["median"],
        "torch_p95_ms": t_torch["p95"],
        "ort_median_ms": t_ort["median"],
        "ort_p95_ms": t_ort["p95"],
        "speedup": round(t_torch["median"] / t_ort["median"], 2),
        "max_abs_diff_um": float(np.abs(got - ref).max()),
        "torch_version": torch.__version__,
        "load_average_before": load_before,
        "load_average_after": loadavg(),
    }
    print(json.dumps(result, indent=1))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
