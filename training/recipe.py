"""`celldepth-train recipe --out RUN --seed S [--scale full|smoke]`: the reproducible model.

One command from nothing to a shipped model, driven by ``training/configs/recipe.yaml``:

1. simulate every training part into ``RUN/data/PART`` (each with its ``split.json``), seed
   :func:`derived_seed` (S, part index); no part may use the held-out family or contrast;
2. train on all parts at once (``RUN/train``, the step schedule, ``--seed S``);
3. export ``RUN/train/best.pt`` to ``RUN/model/NAME.onnx`` + ``NAME.pt``;
4. write ``RUN/provenance.json``: the recipe's sha256, scale, seeds, the equivalent command of
   every step with its wall time, data content and split hashes, the training summary (steps
   made, what stopped it, s/step), the model's and weights' sha256, package versions.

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
from importlib import metadata
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np
import yaml

from service.runtime.card import sha256_file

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
    return recipe


def check_held_out(recipe: dict[str, Any]) -> None:
    """ValueError naming the part that uses the held-out family or contrast (or ``mixed``)."""
    held = recipe["held_out"]
    for part in recipe["parts"]:
        flags = part["flags"]
        for key in ("family", "contrast"):
            values = [str(v) for v in flags.get(key, [])]
            if held[key] in values or "mixed" in values or not values:
                raise ValueError(
                    f"parts[{part['name']}].flags.{key}: must list values without the held-out "
                    f"{key} {held[key]!r} (and not 'mixed'), got {values}"
                )


def simulate_argv(recipe: dict[str, Any], index: int, root: Path, seed: int) -> list[str]:
    """``celldepth-train simulate`` arguments (after the subcommand) of part ``index``."""
    part = recipe["parts"][index]
    argv = ["--out", str(root), "--count", str(part["count"]), "--seed", str(seed)]
    for key, value in {**recipe["simulate"], **part["flags"]}.items():
        values = value if isinstance(value, list) else [value]
        argv += [f"--{key.replace('_', '-')}", *(str(v) for v in values)]
    return argv


class Steps:
    """The equivalent command line and wall time of every step, for the provenance."""

    def __init__(self) -> None:
        self.done: list[dict[str, Any]] = []

    def run(self, what: str, module: Any, argv: list[str]) -> None:
        """Parse ``argv`` with ``module``'s parser and run it as ``celldepth-train WHAT``."""
        parser = argparse.ArgumentParser(prog=f"celldepth-train {what}")
        module.add_arguments(parser)
        args = parser.parse_args(argv)
        t0 = time.perf_counter()
        with mock.patch.object(sys, "argv", ["celldepth-train", what, *argv]):
            code = int(module.run(args) or 0)
        seconds = round(time.perf_counter() - t0, 1)
        self.done.append({"command": " ".join(["celldepth-train", what, *argv]), "s": seconds})
        if code != 0:
            raise SystemExit(f"recipe: step failed (exit {code}): celldepth-train {what}")


def make_data(
    recipe: dict[str, Any], out: Path, args: argparse.Namespace, steps: Steps
) -> list[Path]:
    """Simulate every part into ``OUT/data/PART`` (kept when ``--resume`` finds it whole)."""
    import cv2

    from training.data.split_file import split_path
    from training.sim import cli as sim_cli

    # OpenCV's thread pool, once started in this process, deadlocks the simulator's forked
    # workers (their cv2.setNumThreads); the workers run one thread each anyway
    cv2.setNumThreads(1)
    roots = []
    for i, part in enumerate(recipe["parts"]):
        root = out / "data" / part["name"]
        roots.append(root)
        if args.resume and split_path(root).exists():
            continue
        argv = simulate_argv(recipe, i, root, derived_seed(args.seed, i))
        steps.run("simulate", sim_cli, [*argv, "--workers", str(args.workers), "--overwrite"])
    return roots


def train_and_export(
    recipe: dict[str, Any], out: Path, roots: list[Path], args: argparse.Namespace, steps: Steps
) -> Path:
    """Write RUN/train-config.json, train, export; returns the ONNX path."""
    from training.export import onnx as export
    from training.loop import train

    config = out / "train-config.json"
    config.write_text(json.dumps(recipe["train"], indent=1) + "\n")
    run_dir = out / "train"
    argv = ["--data", *map(str, roots), "--out", str(run_dir), "--config", str(config)]
    argv += ["--seed", str(args.seed), *(["--resume"] if args.resume else [])]
    steps.run("train", train, argv)
    ex = recipe["export"]
    model = out / "model" / f"{ex['name']}.onnx"
    argv = [str(run_dir / "best.pt"), "--out", str(model), "--name", ex["name"]]
    argv += ["--version", str(ex["version"]), "--tta", ex["tta"]]
    steps.run("export", export, argv + ([] if ex.get("bench") else ["--no-bench"]))
    return model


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
    recipe_path: Path,
    recipe: dict[str, Any],
    args: argparse.Namespace,
    model: Path,
    steps: Steps,
) -> dict[str, Any]:
    """The provenance record of a finished recipe run (module docstring, step 4)."""
    run_dir = args.out / "train"
    summary = json.loads((run_dir / "summary.json").read_text())
    config = json.loads((run_dir / "config.json").read_text())
    done = summary["steps_done"]
    return {
        "recipe": {"file": recipe_path.name, "sha256": sha256_file(recipe_path)},
        "scale": args.scale,
        "seed": args.seed,
        "data_seeds": {
            p["name"]: derived_seed(args.seed, i) for i, p in enumerate(recipe["parts"])
        },
        "held_out": recipe["held_out"],
        "steps": steps.done,
        "training_data": config["training_data"],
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


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="run folder (data, train, model)")
    p.add_argument("--seed", type=int, required=True, help="S: the training seed, data seeds")
    p.add_argument("--scale", choices=SCALES, default="full", help="smoke: tiny, seconds")
    p.add_argument("--recipe", type=Path, default=RECIPE, help="recipe file (default: shipped)")
    p.add_argument("--workers", type=int, default=2, help="simulator processes (same data)")
    p.add_argument("--resume", action="store_true", help="keep simulated parts, resume training")


def run(args: argparse.Namespace) -> int:
    try:
        recipe = load_recipe(args.recipe, args.scale)
    except (ValueError, KeyError, TypeError) as exc:
        print(f"recipe: {args.recipe}: {exc}", file=sys.stderr)
        return 2
    out: Path = args.out
    if (out / "provenance.json").exists() and not args.resume:
        print(f"recipe: {out} holds a finished run (another --out, or --resume)", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    (out / "recipe.json").write_text(json.dumps(copy.deepcopy(recipe), indent=1) + "\n")
    steps = Steps()
    roots = make_data(recipe, out, args, steps)
    model = train_and_export(recipe, out, roots, args, steps)
    record = provenance(args.recipe, recipe, args, model, steps)
    (out / "provenance.json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"recipe: wrote {model}, {model.with_suffix('.pt')} and {out / 'provenance.json'}")
    return 0
