"""`celldepth-train adapt --data CAPTURE_DIR… --out DIR`: fine-tune on a rig's own captures.

Starts from the base's weights-only ``NAME.pt`` (default: the bundled model's) and trains with
the weak loss alone (contacts; training.loop.train, the base's training config) on the
captured folders (training.adapt.data), validating on each folder's stored split. Then the
base and the adapted network are scored alike on the validation scenes' held-out contacts
(training.adapt.score) with the base's post-processing, and the correction is re-chosen for
the adapted network from the grid of training.tuning.residual_sweep.

Guard: unless the adapted MAE (base's post-processing) is below ``(1 − margin) ×`` the base's,
it prints both, writes no model and exits 3. Otherwise it exports ``OUT/NAME.onnx`` +
``NAME.pt`` (training.export.onnx) and the card ``OUT/NAME.json`` with the provenance (base
sha256, data content and split hashes, command, MAE before / after, steps, seed).

Default length: 600 steps at batch 8 on 256 crops, about 12 min at the 1.18 s/step the recipe
measured on 2 CPU cores (docs/training.md), plus validation and export: a lunch break.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch

from service.core.dataset import DatasetError
from service.runtime.predictor import Predictor
from training.adapt import data as rig
from training.adapt.score import AdaptError, Base, candidates, open_base, score, train_values
from training.data.run_data import open_run_data, spread
from training.export import onnx as export
from training.loop import train

DEFAULT_STEPS = 600
REFUSED = 3


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, nargs="+", help="capture folder(s) or their roots")
    p.add_argument("--out", required=True, type=Path, help="folder for the adapted model")
    p.add_argument("--base", help="weights-only NAME.pt beside NAME.onnx (default: bundled)")
    p.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="fine-tuning steps")
    p.add_argument("--seed", type=int, default=0, help="training seed (and a new split's)")
    p.add_argument("--margin", type=float, default=0.02, help="relative MAE gain required")
    p.add_argument("--lr", type=float, help="learning rate (default: half the base's)")
    p.add_argument("--eval-every", type=int, help="validate every K steps (default: steps/10)")
    p.add_argument("--counts", type=int, nargs="+", default=[50, 150], help="given contacts")
    p.add_argument("--val-fraction", type=float, default=0.1, help="of a folder without split")
    p.add_argument("--val-scenes", type=int, default=24, help="validation scenes scored, at most")
    p.add_argument("--pixel-size-um", type=float, help="the folders of this pixel size only")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--crop", type=int)
    p.add_argument("--threads", type=int, help="torch intra-op threads")
    p.add_argument("--name", default="celldepth-adapted", help="model name in the metadata")
    p.add_argument("--version", help="model version (default: the base's + '+rig')")


def train_config(args: argparse.Namespace, base: Base, run: Path) -> Path:
    """Write RUN/adapt-config.json: the base's config with the adaptation's settings."""
    values = train_values(base.predictor)
    every = args.eval_every or max(args.steps // 10, 1)
    values.update(steps=args.steps, seed=args.seed, eval_every=every, val_counts=args.counts)
    values["lr"] = args.lr or 0.5 * float(values.get("lr", 2e-3))
    values["warmup_steps"] = min(50, args.steps // 10)
    values["val_max_scenes"] = args.val_scenes
    for key in ("batch_size", "crop", "threads"):
        if getattr(args, key) is not None:
            values[key] = getattr(args, key)
    values["samples_per_epoch"] = int(values.get("batch_size", 8)) * every  # an epoch = a bar
    run.mkdir(parents=True, exist_ok=True)
    path = run / "adapt-config.json"
    path.write_text(json.dumps(values, indent=1) + "\n")
    return path


def fine_tune(args: argparse.Namespace, base: Base, folders: list[Path], run: Path) -> Path:
    """Train from the base's weights (training.loop.train); returns the checkpoint to export."""
    if args.steps <= 0:  # nothing to train: the candidate is the base itself
        state = torch.load(base.pt, map_location="cpu", weights_only=True)
        run.mkdir(parents=True, exist_ok=True)
        values = {**train_values(base.predictor), **_scale(base)}
        ckpt = {"model": state["state_dict"], "model_config": state["model_config"]}
        torch.save({**ckpt, "train_config": values, "step": 0}, run / "base.pt")
        return run / "base.pt"
    cfg = train_config(args, base, run)
    argv = ["--data", *map(str, folders), "--out", str(run), "--config", str(cfg)]
    parser = argparse.ArgumentParser()
    train.add_arguments(parser)
    train.run(parser.parse_args([*argv, "--init", str(base.pt)]))
    return run / "last.pt"


def _scale(base: Base) -> dict[str, float]:
    card = base.predictor.card
    return {"pixel_size_um": card.pixel_size_um, "tip_diameter_um": card.tip_diameter_um}


def export_model(ckpt: Path, out: Path, args: argparse.Namespace, base: Base, post: Any) -> None:
    """training.export.onnx on ``ckpt`` -> ``out`` (+ .pt), with the base's tta and ``post``."""
    version = args.version or f"{base.predictor.card.version}+rig"
    argv = [str(ckpt), "--out", str(out), "--no-bench", "--name", args.name, "--version", version]
    argv += ["--tta", base.predictor.tta]
    if post is not None:
        argv += ["--residual-correction", json.dumps(post.to_json())]
    parser = argparse.ArgumentParser()
    export.add_arguments(parser)
    if export.run(parser.parse_args(argv)) != 0:
        raise AdaptError(f"export of {ckpt} failed")


def run(args: argparse.Namespace) -> int:
    try:
        return adapt(args)
    except (AdaptError, DatasetError) as exc:
        print(f"adapt: {exc}", file=sys.stderr)
        return 2


def adapt(args: argparse.Namespace) -> int:
    if not 0.0 <= args.margin < 1.0:
        raise AdaptError(f"--margin: must be in [0, 1), got {args.margin}")
    base = open_base(args.base)
    folders = rig.select_folders(rig.dataset_folders(args.data), args.pixel_size_um)
    rig.keep_splits(folders, args.seed, args.val_fraction)
    data = open_run_data(folders, args.val_fraction)
    names = spread(data.val_names, args.val_scenes)
    base_post = base.predictor.residual
    before = score(base.predictor, folders, names, args.counts, [base_post])[0]
    print(f"base: held-out-contact MAE {before:.4f} µm on {len(names)} validation scenes")
    run_dir = args.out / "run"
    try:
        ckpt = fine_tune(args, base, folders, run_dir)
        variants = candidates(base_post)
        with tempfile.TemporaryDirectory() as tmp:
            export_model(ckpt, Path(tmp) / "candidate.onnx", args, base, None)
            candidate = Predictor.open(Path(tmp) / "candidate.onnx")
            scores = score(candidate, folders, names, args.counts, variants)
        after = scores[0]
        print(f"adapted: held-out-contact MAE {after:.4f} µm (the base's post-processing)")
        if not after < (1.0 - args.margin) * before:
            print(
                f"REFUSED: the adapted MAE {after:.4f} µm is not {args.margin:.0%} below the "
                f"base's {before:.4f} µm; no model written",
                file=sys.stderr,
            )
            return REFUSED
        best = min(range(len(variants)), key=lambda k: scores[k])
        out = args.out / f"{args.name}.onnx"
        export_model(ckpt, out, args, base, variants[best])
    finally:
        for stale in ("last.pt", "best.pt", "base.pt"):  # optimizer state; the model is NAME.pt
            (run_dir / stale).unlink(missing_ok=True)
    chosen = variants[best]
    names_post = "none" if chosen is None else chosen.to_json()
    mae = {"base": before, "adapted": after, "adapted_rechosen": scores[best]}
    write_card(out, args, base, data.records, mae, names_post, len(names))
    print(
        f"adapted model {out}: {before:.4f} -> {after:.4f} µm ({scores[best]:.4f} µm with "
        f"correction {names_post}); swap it in with POST /v1/admin/model"
    )
    return 0


def write_card(
    out: Path,
    args: argparse.Namespace,
    base: Base,
    records: list[dict[str, Any]],
    mae: dict[str, float],
    post: Any,
    n_val: int,
) -> None:
    """OUT/NAME.json: the card beside the model, with the adaptation's provenance."""
    from service.runtime.card import sha256_file

    card = {
        "name": args.name,
        "sha256": sha256_file(out),
        "file": out.name,
        "weights_sha256": sha256_file(out.with_suffix(".pt")),
        "adaptation": {
            "base_model": str(base.onnx),
            "base_sha256": base.onnx_sha256,
            "base_weights_sha256": base.weights_sha256,
            "data": records,
            "command": shlex.join(["celldepth-train", "adapt", *sys.argv[2:]])
            if sys.argv[1:2] == ["adapt"]
            else shlex.join(_command(args)),
            "steps": args.steps,
            "seed": args.seed,
            "margin": args.margin,
            "counts": args.counts,
            "validation_scenes": n_val,
            "heldout_mae_um": mae,
            "postprocess": post,
        },
    }
    out.with_suffix(".json").write_text(json.dumps(card, indent=1) + "\n")


def _command(args: argparse.Namespace) -> list[str]:
    """The equivalent command line of ``args``."""
    argv = ["celldepth-train", "adapt", "--data", *map(str, args.data), "--out", str(args.out)]
    for key in ("base", "steps", "seed", "margin", "lr", "eval_every", "pixel_size_um"):
        value = getattr(args, key)
        if value is not None:
            argv += [f"--{key.replace('_', '-')}", str(value)]
    return argv
