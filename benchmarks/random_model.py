"""A stand-in for the bundled model: a randomly initialised CellDepthNet, exported to ONNX.

Same architecture and cost as the bundled model (width and NSPN iterations of
``training/configs/celldepth-default.yaml`` unless given), so inference timings are
representative without a trained model. Writes a checkpoint in the training
format (never commit it) and exports it (celldepth.training.export.onnx.export, the function behind
``celldepth-train export``).

    python benchmarks/random_model.py --out runs/celldepth-random.onnx [--width 24]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from celldepth.training.export import onnx as export
from celldepth.training.modeling.build import build_from_config


def write_checkpoint(path: Path, width: int, iterations: int, seed: int) -> Path:
    """torch.save a random CellDepthNet in the checkpoint format of
    celldepth.training.loop.trainer."""
    torch.manual_seed(seed)
    net, model_config = build_from_config({"width": width, "nspn_iterations": iterations})
    train_cfg = {"pixel_size_um": 0.293, "tip_diameter_um": 0.5, "note": "random init (bench)"}
    ckpt = {
        "model": net.state_dict(),
        "model_config": model_config,
        "train_config": train_cfg,
        "epoch": 0,
        "metrics": {},
        "optimizer": None,
        "rng": None,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, path)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/celldepth-random.onnx"))
    parser.add_argument("--width", type=int, default=24, help="as the bundled model's config")
    parser.add_argument("--iterations", type=int, default=6, help="NSPN iterations")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    ckpt = write_checkpoint(args.out.with_suffix(".pt"), args.width, args.iterations, args.seed)
    cfg = export.ExportConfig(name="celldepth-random", version="0.0.0")
    try:
        export.export(cfg, ckpt, args.out)
    except export.ExportError as exc:
        print(f"EXPORT FAILED: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
