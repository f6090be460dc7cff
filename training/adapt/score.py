"""The base model of an adaptation and the held-out-contact score used to judge it.

Both models are scored the same way: the engine's pipeline (celldepth.runtime.predictor) on the
rig's validation scenes, each scene's contacts split by celldepth.training.data.split.heldout_scenes
(30 % held out), the model given each of ``counts`` of the rest, through the correction sweep
of celldepth.training.tuning.residual_sweep. Dense depth is never read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import celldepth.models
from celldepth.core.hashing import sha256_file
from celldepth.core.residual import ResidualCorrection
from celldepth.runtime.predictor import Predictor
from celldepth.training.tuning import residual_sweep

BUNDLED_BASE = Path(celldepth.models.__file__).parent / "celldepth-default.pt"


class AdaptError(ValueError):
    """Bad input to ``adapt``; the message names the option."""


@dataclass
class Base:
    """The base: weights-only file ``pt``, its model ``onnx`` (NAME.onnx beside it), the
    model's Predictor and both files' sha256."""

    pt: Path
    onnx: Path
    predictor: Predictor
    onnx_sha256: str
    weights_sha256: str


def open_base(path: str | Path | None) -> Base:
    """The base model of ``--base`` (None: the bundled model's NAME.pt); AdaptError naming
    ``--base`` when a file is missing or the weights are not the model's."""
    pt = Path(path) if path else BUNDLED_BASE
    if not pt.is_file():
        if path is None:
            raise AdaptError(
                f"--base: {pt} is missing: the bundled model ships no weights file; "
                "pass --base NAME.pt from `celldepth-train export`"
            )
        raise AdaptError(f"--base: {pt}: no such file (NAME.pt from `celldepth-train export`)")
    onnx = pt.with_suffix(".onnx")
    if not onnx.is_file():
        raise AdaptError(f"--base: no model {onnx} beside {pt} (export writes both)")
    predictor = Predictor.open(onnx)
    weights_sha = sha256_file(pt)
    if predictor.metadata().get("weights_sha256") != weights_sha:
        raise AdaptError(f"--base: {pt} is not the weights of {onnx} (weights_sha256 differs)")
    return Base(pt, onnx, predictor, predictor.card.sha256, weights_sha)


def train_values(predictor: Predictor) -> dict[str, Any]:
    """The base's training config (TrainConfig fields only) with the run-specific keys
    dropped: length, schedule position, time cap, distillation, data scale."""
    from celldepth.training.config import config_fields

    stored = predictor.card.metadata.get("training_config") or {}
    drop = {"steps", "epochs", "eval_every", "samples_per_epoch", "time_budget_min", "seed"}
    drop |= {"distill_tta", "distill_teacher", "pixel_size_um", "tip_diameter_um"}
    drop |= {"warmup_steps"}
    return {k: v for k, v in stored.items() if k in config_fields() and k not in drop}


def score(
    model: Predictor,
    folders: list[Path],
    names: list[str],
    counts: list[int],
    variants: list[ResidualCorrection | None],
) -> list[float]:
    """Per variant: held-out-contact MAE (µm), mean over ``counts`` and the scenes ``names``."""
    res = residual_sweep.sweep(model, folders, names, counts, len(names), variants, quiet=True)
    return [float(np.mean([res[(k, n)] for n in counts])) for k in range(len(variants))]


def candidates(base_post: ResidualCorrection | None) -> list[ResidualCorrection | None]:
    """The base's own correction first, then the sweep's grid (without repeating it)."""
    return [base_post, *[v for v in residual_sweep.grid() if v != base_post]]
