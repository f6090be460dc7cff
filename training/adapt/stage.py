"""The adapt stage: ``adapt(cfg, data, out)`` fine-tunes on a rig's own captures, guarded.

Starts from the base's weights-only ``NAME.pt`` (default: the bundled model's) and trains with
the weak loss alone (contacts; celldepth.training.loop.trainer, the base's training config) on the
captured folders (celldepth.training.adapt.data), validating on each folder's stored split. Then the
base and the adapted network are scored alike on the validation scenes' held-out contacts
(celldepth.training.adapt.score) with the base's post-processing, and the correction is re-chosen
for
the adapted network from the grid of celldepth.training.tuning.residual_sweep.

Guard: unless the adapted MAE (base's post-processing) is below ``(1 − margin) ×`` the base's,
it prints both and writes no model (``accepted`` False). Otherwise it exports ``OUT/NAME.onnx``
+ ``NAME.pt`` (celldepth.training.export.onnx) and the card ``OUT/NAME.json`` with the provenance
(base
sha256, data content and split hashes, the config and its equivalent command, MAE before /
after, steps, seed).

Default length: 600 steps at batch 8 on 256 crops, about 12 min at the 1.18 s/step the recipe
measured on 2 CPU cores (docs/training.md), plus validation and export: a lunch break.
"""

from __future__ import annotations

import json
import shlex
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from celldepth.core.residual import ResidualCorrection
from celldepth.runtime.predictor import Predictor
from celldepth.training import fields
from celldepth.training.adapt import data as rig
from celldepth.training.adapt.score import (
    AdaptError,
    Base,
    candidates,
    open_base,
    score,
    train_values,
)
from celldepth.training.config import TrainConfig, build_config
from celldepth.training.data.run_data import open_run_data, spread
from celldepth.training.export import onnx as export
from celldepth.training.fields import about, setting
from celldepth.training.loop.trainer import train

DEFAULT_STEPS = 600
PostJson = str | dict[str, float]  # the card's postprocess: "none" or the correction's JSON


@dataclass(frozen=True)
class AdaptConfig:
    """An adaptation: its length and seed, the guard's margin, the scoring and the metadata of
    the model it writes; unset training values come from the base's training config."""

    steps: int = setting(DEFAULT_STEPS, "fine-tuning steps")
    seed: int = setting(0, "training seed (and a new split's)")
    margin: float = setting(0.02, "relative MAE gain required")
    lr: float | None = setting(None, "learning rate (none: half the base's)")
    eval_every: int | None = setting(None, "validate every K steps (none: steps/10)")
    counts: list[int] = field(default_factory=lambda: [50, 150], metadata=about("given contacts"))
    val_fraction: float = setting(0.1, "validation share of a folder without split")
    val_scenes: int = setting(24, "validation scenes scored, at most")
    pixel_size_um: float | None = setting(None, "the folders of this pixel size only")
    batch_size: int | None = setting(None, "samples per step (none: the base's)")
    crop: int | None = setting(None, "crop side, px (none: the base's)")
    threads: int | None = setting(None, "torch intra-op threads")
    name: str = setting("celldepth-adapted", "model name in the metadata")
    version: str | None = setting(None, "model version (none: the base's + '+rig')")


@dataclass(frozen=True)
class AdaptResult:
    """``accepted``: the guard passed and ``model`` (NAME.onnx) was written; ``mae``: the
    held-out-contact MAE (µm) of the base, the adapted network and (accepted) with the
    re-chosen correction."""

    accepted: bool
    model: Path | None
    mae: dict[str, float]


def train_config(cfg: AdaptConfig, base: Base) -> TrainConfig:
    """The base's training config with the adaptation's settings."""
    values = train_values(base.predictor)
    every = cfg.eval_every or max(cfg.steps // 10, 1)
    values.update(steps=cfg.steps, seed=cfg.seed, eval_every=every, val_counts=cfg.counts)
    values["lr"] = cfg.lr or 0.5 * float(values.get("lr", 2e-3))
    values["warmup_steps"] = min(50, cfg.steps // 10)
    values["val_max_scenes"] = cfg.val_scenes
    for key in ("batch_size", "crop", "threads"):
        if getattr(cfg, key) is not None:
            values[key] = getattr(cfg, key)
    values["samples_per_epoch"] = int(values.get("batch_size", 8)) * every  # an epoch = a bar
    return build_config(values, {})


def fine_tune(cfg: AdaptConfig, base: Base, folders: list[Path], run: Path) -> Path:
    """Train from the base's weights (celldepth.training.loop.trainer); returns the checkpoint to
    export."""
    if cfg.steps <= 0:  # nothing to train: the candidate is the base itself
        state = torch.load(base.pt, map_location="cpu", weights_only=True)
        run.mkdir(parents=True, exist_ok=True)
        values = {**train_values(base.predictor), **_scale(base)}
        ckpt = {"model": state["state_dict"], "model_config": state["model_config"]}
        torch.save({**ckpt, "train_config": values, "step": 0}, run / "base.pt")
        return run / "base.pt"
    return train(train_config(cfg, base), folders, run, init=base.pt).last


def _scale(base: Base) -> dict[str, float]:
    card = base.predictor.card
    return {"pixel_size_um": card.pixel_size_um, "tip_diameter_um": card.tip_diameter_um}


def export_model(
    ckpt: Path, out: Path, cfg: AdaptConfig, base: Base, post: ResidualCorrection | None
) -> None:
    """celldepth.training.export.onnx on ``ckpt`` -> ``out`` (+ .pt), with the base's tta and
    ``post``."""
    version = cfg.version or f"{base.predictor.card.version}+rig"
    ecfg = export.ExportConfig(
        name=cfg.name,
        version=version,
        tta=base.predictor.tta,
        residual_correction=post,
        bench=False,
    )
    try:
        export.export(ecfg, ckpt, out)
    except (ValueError, export.ExportError) as exc:
        raise AdaptError(f"export of {ckpt} failed: {exc}") from None


def adapt(
    cfg: AdaptConfig, data: Sequence[Path], out: Path, *, base: Path | None = None
) -> AdaptResult:
    """Fine-tune on the capture folders under ``data``, judge, and write the model and its
    card into ``out`` when the guard passes (module docstring). AdaptError (or DatasetError)
    naming the option of a bad input."""
    if not 0.0 <= cfg.margin < 1.0:
        raise AdaptError(f"--margin: must be in [0, 1), got {cfg.margin}")
    b = open_base(base)
    folders = rig.select_folders(rig.dataset_folders(data), cfg.pixel_size_um)
    rig.keep_splits(folders, cfg.seed, cfg.val_fraction)
    run_data = open_run_data(folders, cfg.val_fraction)
    names = spread(run_data.val_names, cfg.val_scenes)
    before = score(b.predictor, folders, names, cfg.counts, [b.predictor.residual])[0]
    print(f"base: held-out-contact MAE {before:.4f} µm on {len(names)} validation scenes")
    run_dir = out / "run"
    try:
        ckpt = fine_tune(cfg, b, folders, run_dir)
        result, post = judge(cfg, b, ckpt, Scoring(folders, names, before), out)
    finally:
        for stale in ("last.pt", "best.pt", "base.pt"):  # optimizer state; the model is NAME.pt
            (run_dir / stale).unlink(missing_ok=True)
    if result.model is not None:
        prov = Provenance(cfg, list(data), out, base, b, len(names))
        write_card(result.model, prov, run_data.records, result.mae, post)
        print(
            f"adapted model {result.model}: {before:.4f} -> {result.mae['adapted']:.4f} µm "
            f"({result.mae['adapted_rechosen']:.4f} µm with correction {post}); swap it in "
            "with POST /v1/admin/model"
        )
    return result


@dataclass(frozen=True)
class Scoring:
    """Where both networks are scored: the folders, the validation scenes, the base's MAE."""

    folders: list[Path]
    names: list[str]
    before: float


def judge(
    cfg: AdaptConfig, b: Base, ckpt: Path, s: Scoring, out: Path
) -> tuple[AdaptResult, PostJson | None]:
    """Score the adapted network under every correction variant (the base's first); export
    it with the best one when the guard passes. Returns the result and the correction's JSON
    (or "none")."""
    variants = candidates(b.predictor.residual)
    with tempfile.TemporaryDirectory() as tmp:
        export_model(ckpt, Path(tmp) / "candidate.onnx", cfg, b, None)
        candidate = Predictor.open(Path(tmp) / "candidate.onnx")
        scores = score(candidate, s.folders, s.names, cfg.counts, variants)
    mae = {"base": s.before, "adapted": scores[0]}
    print(f"adapted: held-out-contact MAE {scores[0]:.4f} µm (the base's post-processing)")
    if not scores[0] < (1.0 - cfg.margin) * s.before:
        print(
            f"REFUSED: the adapted MAE {scores[0]:.4f} µm is not {cfg.margin:.0%} below the "
            f"base's {s.before:.4f} µm; no model written",
            file=sys.stderr,
        )
        return AdaptResult(False, None, mae), None
    best = min(range(len(variants)), key=lambda k: scores[k])
    model = out / f"{cfg.name}.onnx"
    export_model(ckpt, model, cfg, b, variants[best])
    chosen = variants[best]
    post = "none" if chosen is None else chosen.to_json()
    return AdaptResult(True, model, {**mae, "adapted_rechosen": scores[best]}), post


@dataclass(frozen=True)
class Provenance:
    """What the card records of the run: the config, the paths it ran on and the base."""

    cfg: AdaptConfig
    data: list[Path]
    out: Path
    base_arg: Path | None
    base: Base
    n_val: int

    def command(self) -> str:
        """The ``celldepth-train adapt`` command that reproduces the run."""
        argv = ["--data", *map(str, self.data), "--out", str(self.out)]
        argv += ["--base", str(self.base_arg)] if self.base_arg else []
        return shlex.join(["celldepth-train", "adapt", *argv, *fields.config_argv(self.cfg)])


def write_card(
    out: Path,
    prov: Provenance,
    records: list[dict[str, Any]],
    mae: dict[str, float],
    post: PostJson | None,
) -> None:
    """OUT/NAME.json: the card beside the model, with the adaptation's provenance."""
    from celldepth.core.hashing import sha256_file

    cfg, base = prov.cfg, prov.base
    card = {
        "name": cfg.name,
        "sha256": sha256_file(out),
        "file": out.name,
        "weights_sha256": sha256_file(out.with_suffix(".pt")),
        "adaptation": {
            "base_model": str(base.onnx),
            "base_sha256": base.onnx_sha256,
            "base_weights_sha256": base.weights_sha256,
            "data": records,
            "config": fields.as_dict(cfg),
            "command": prov.command(),
            "steps": cfg.steps,
            "seed": cfg.seed,
            "margin": cfg.margin,
            "counts": cfg.counts,
            "validation_scenes": prov.n_val,
            "heldout_mae_um": mae,
            "postprocess": post,
        },
    }
    out.with_suffix(".json").write_text(json.dumps(card, indent=1) + "\n")
