"""`celldepth-train recipe --out RUN --seed S [--scale full|smoke]`: the reproducible model.

One command from nothing to a shipped model, driven by ``training/configs/recipe.yaml``:

1. simulate every training part into ``RUN/data/PART`` (each with its ``split.json``), seed
   :func:`derived_seed` (S, part index); no part may use the held-out family or contrast, nor
   the held-out image model;
2. train on all parts at once (``RUN/train``, the step schedule, ``--seed S``);
3. export ``RUN/train/best.pt`` to ``RUN/model/NAME.onnx`` + ``NAME.pt``;
4. write ``RUN/provenance.json``: the recipe's sha256, scale, seeds, every step's config (as a
   dict), its equivalent command line and its wall time, data content and split hashes, the
   training summary (steps made, what stopped it, s/step), the model's and weights' sha256,
   package versions.

The stage is :func:`run_recipe` over a :class:`RecipeConfig`; each step calls its stage's
function (celldepth.training.sim.stage.simulate, celldepth.training.loop.trainer.train,
celldepth.training.export.onnx.export) with a typed config built from the recipe, never a command
line.

``--scale smoke`` applies the recipe's ``smoke`` overrides (tiny scenes, a few steps) and runs
the same code path end to end in seconds. ``--resume`` keeps parts already simulated and
continues training from ``RUN/train/last.pt``.
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import yaml

from celldepth.core.hashing import sha256_file
from celldepth.training import fields
from celldepth.training.config import TrainConfig, build_config, check_config_keys
from celldepth.training.sim import config as sim_config
from celldepth.training.sim import heldout_optics
from celldepth.training.sim.config import SimConfig

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

    from celldepth.training.loop.trainer import TrainResult

T = TypeVar("T")

RECIPE = Path(__file__).resolve().parent / "configs" / "recipe.yaml"
SEED_SALT = 20250  # keeps recipe data seeds apart from other uses of S
SCALES = ("full", "smoke")


def derived_seed(seed: int, index: int) -> int:
    """Seed of data part ``index`` for recipe seed ``seed``: a 31-bit integer from
    ``numpy.random.SeedSequence([seed, SEED_SALT, index])``."""
    return int(np.random.SeedSequence([seed, SEED_SALT, index]).generate_state(1)[0] >> 1)


def load_recipe(path: Path, scale: str) -> dict[str, Any]:
    """The recipe at ``path`` with the ``smoke`` overrides applied for ``scale="smoke"``."""
    if scale not in SCALES:
        raise ValueError(f"--scale: must be one of {SCALES}, got {scale!r}")
    recipe = yaml.safe_load(path.read_text(encoding="utf-8"))
    smoke = recipe.pop("smoke", {}) or {}
    if scale == "smoke":
        recipe["simulate"].update(smoke.get("simulate", {}))
        recipe["train"].update(smoke.get("train", {}))
        recipe["export"].update(smoke.get("export", {}))
        for part in recipe["parts"]:
            part["count"] = smoke.get("count", part["count"])
    check_held_out(recipe)
    for i in range(len(recipe["parts"])):  # every part a valid simulation, before any runs
        sim_config.settings(part_config(recipe, i, 0))
    build_config(check_config_keys(recipe["train"], "train"), {})  # a valid TrainConfig
    return recipe


def check_held_out(recipe: dict[str, Any]) -> None:
    """ValueError naming the part that uses the held-out family or contrast (or ``mixed``), or
    an image model other than the simulator's renderer (the held-out image model,
    celldepth.training.sim.heldout_optics, images test sets only)."""
    held = recipe["held_out"]
    for part in recipe["parts"]:
        flags = part["flags"]
        model = {**(recipe.get("simulate") or {}), **flags}.get("image_model")
        if model is not None and str(model) != sim_config.DEFAULT_IMAGE_MODEL:
            raise ValueError(
                f"parts[{part['name']}]: image_model {model!r} is held out of training (the "
                f"default {sim_config.DEFAULT_IMAGE_MODEL!r} only; {heldout_optics.IMAGE_MODEL!r} "
                "images test sets only)"
            )
        for key in ("family", "contrast"):
            values = [str(v) for v in flags.get(key, [])]
            if held[key] in values or "mixed" in values or not values:
                raise ValueError(
                    f"parts[{part['name']}].flags.{key}: must list values without the held-out "
                    f"{key} {held[key]!r} (and not 'mixed'), got {values}"
                )


@dataclass(frozen=True)
class RecipeConfig:
    """A recipe run: the seed S, the scale (``smoke``: the recipe's tiny overrides), the
    recipe file, simulator processes (the same data for any) and whether to resume."""

    seed: int
    scale: str = "full"
    recipe: Path = RECIPE
    workers: int = 2
    resume: bool = False


class RecipeError(ValueError):
    """A recipe that cannot run (bad file, held-out data in a part, a finished run)."""


@dataclass(frozen=True)
class RecipeResult:
    """The shipped model (``NAME.onnx``; ``NAME.pt`` beside it) and the provenance record."""

    model: Path
    provenance: dict[str, Any]


def part_config(recipe: dict[str, Any], index: int, seed: int) -> SimConfig:
    """The SimConfig of part ``index``: the shared ``simulate`` flags, the part's own, its
    count and data seed."""
    part = recipe["parts"][index]
    values = {**recipe["simulate"], **part["flags"], "count": part["count"], "seed": seed}
    return sim_config.from_values(values)


class Steps:
    """The config, the equivalent command line and the wall time of every step."""

    def __init__(self) -> None:
        self.done: list[dict[str, Any]] = []

    def run(self, stage: str, config: DataclassInstance, command: str, call: Callable[[], T]) -> T:
        """``call()`` (the stage's function), recorded as ``stage``."""
        t0 = time.perf_counter()
        result = call()
        seconds = round(time.perf_counter() - t0, 1)
        record = {"stage": stage, "config": fields.as_dict(config), "command": command}
        self.done.append({**record, "s": seconds})
        return result


def make_data(recipe: dict[str, Any], out: Path, cfg: RecipeConfig, steps: Steps) -> list[Path]:
    """Simulate every part into ``OUT/data/PART`` (kept when ``resume`` finds it whole)."""
    from celldepth.training.data.split_file import split_path
    from celldepth.training.sim.stage import simulate

    roots = []
    for i, part in enumerate(recipe["parts"]):
        root = out / "data" / part["name"]
        roots.append(root)
        if cfg.resume and split_path(root).exists():
            continue
        sim = part_config(recipe, i, derived_seed(cfg.seed, i))
        call = partial(simulate, sim, root, workers=cfg.workers, overwrite=True)
        steps.run("simulate", sim, sim_config.command_line(sim, root), call)
    return roots


def train_config(recipe: dict[str, Any], run_dir: Path, cfg: RecipeConfig) -> TrainConfig:
    """The recipe's TrainConfig with seed S (below it, with ``resume``, the checkpoint's)."""
    from celldepth.training.loop.trainer import resumed_values

    base = (resumed_values(run_dir) if cfg.resume else None) or {}
    return build_config({**base, **recipe["train"]}, {"seed": cfg.seed})


def train_and_export(
    recipe: dict[str, Any], out: Path, roots: list[Path], cfg: RecipeConfig, steps: Steps
) -> tuple[Path, TrainResult]:
    """Train on every part, export the best checkpoint; returns the ONNX path and the run."""
    from celldepth.training.export import onnx as export
    from celldepth.training.loop import train as train_cli
    from celldepth.training.loop.trainer import train

    run_dir = out / "train"
    tcfg = train_config(recipe, run_dir, cfg)
    command = train_cli.command_line(tcfg, roots, run_dir, resume=cfg.resume)
    call = partial(train, tcfg, roots, run_dir, resume=cfg.resume)
    result = steps.run("train", tcfg, command, call)
    ex = recipe["export"]
    ecfg = export.ExportConfig(
        name=ex["name"], version=str(ex["version"]), tta=ex["tta"], bench=bool(ex.get("bench"))
    )
    model = out / "model" / f"{ex['name']}.onnx"
    command = export.command_line(ecfg, result.best, model)
    steps.run("export", ecfg, command, partial(export.export, ecfg, result.best, model))
    return model, result


def versions() -> dict[str, str]:
    """Python and the packages that make the model (installed distribution versions)."""
    out = {"python": platform.python_version()}
    for dist in ("celldepth", "torch", "numpy", "onnx", "onnxruntime", "opencv-python-headless"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return out


def provenance(
    cfg: RecipeConfig, recipe: dict[str, Any], model: Path, run: TrainResult, steps: Steps
) -> dict[str, Any]:
    """The provenance record of a finished recipe run (module docstring, step 4)."""
    summary = run.summary()
    done = summary["steps_done"]
    return {
        "recipe": {"file": cfg.recipe.name, "sha256": sha256_file(cfg.recipe)},
        "scale": cfg.scale,
        "seed": cfg.seed,
        "data_seeds": {p["name"]: derived_seed(cfg.seed, i) for i, p in enumerate(recipe["parts"])},
        "held_out": recipe["held_out"],
        "steps": steps.done,
        "training_data": run.training_data,
        # s_per_step: the run's wall time (steps, data waits, validation) per step
        "training": {**summary, "s_per_step": round(summary["elapsed_s"] / max(done, 1), 3)},
        "model": {
            "onnx": model.name,
            "onnx_sha256": sha256_file(model),
            "weights": model.with_suffix(".pt").name,
            "weights_sha256": sha256_file(model.with_suffix(".pt")),
        },
        "versions": versions(),
    }


def run_recipe(cfg: RecipeConfig, out: Path) -> RecipeResult:
    """Simulate, train, export and write ``OUT/provenance.json`` (module docstring).
    RecipeError for a recipe that cannot run or an ``out`` that holds a finished run."""
    try:
        recipe = load_recipe(cfg.recipe, cfg.scale)
    except (ValueError, KeyError, TypeError) as exc:
        raise RecipeError(f"{cfg.recipe}: {exc}") from None
    if (out / "provenance.json").exists() and not cfg.resume:
        raise RecipeError(f"{out} holds a finished run (another --out, or --resume)")
    out.mkdir(parents=True, exist_ok=True)
    (out / "recipe.json").write_text(json.dumps(copy.deepcopy(recipe), indent=1) + "\n")
    steps = Steps()
    roots = make_data(recipe, out, cfg, steps)
    model, run = train_and_export(recipe, out, roots, cfg, steps)
    record = provenance(cfg, recipe, model, run, steps)
    (out / "provenance.json").write_text(json.dumps(record, indent=1) + "\n")
    return RecipeResult(model, record)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="run folder (data, train, model)")
    p.add_argument("--seed", type=int, required=True, help="S: the training seed, data seeds")
    p.add_argument("--scale", choices=SCALES, default="full", help="smoke: tiny, seconds")
    p.add_argument("--recipe", type=Path, default=RECIPE, help="recipe file (default: shipped)")
    p.add_argument("--workers", type=int, default=2, help="simulator processes (same data)")
    p.add_argument("--resume", action="store_true", help="keep simulated parts, resume training")


def run(args: argparse.Namespace) -> int:
    from celldepth.training.export.onnx import ExportError

    cfg = RecipeConfig(args.seed, args.scale, args.recipe, args.workers, args.resume)
    try:
        result = run_recipe(cfg, args.out)
    except RecipeError as exc:
        print(f"recipe: {exc}", file=sys.stderr)
        return 2
    except ExportError as exc:
        print(f"recipe: the export step failed: {exc}", file=sys.stderr)
        return 1
    model = result.model
    print(f"recipe: wrote {model}, {model.with_suffix('.pt')} and {args.out / 'provenance.json'}")
    return 0
