"""`celldepth-train train`: weakly-supervised training from contacts only, step by step.

The command line of :func:`celldepth.training.loop.trainer.train`: DATA folders, the run folder, an
optional ``--config FILE`` of TrainConfig fields and one flag per TrainConfig field (derived
from the dataclass, celldepth.training.fields; ``--no-local-aug`` / ``--no-global-aug`` are the
older
spellings of ``--no-use-local`` / ``--no-use-global``). Precedence: defaults < the resumed
checkpoint's config (``--resume``) < the config file < flags. ``--distill-tta MODE
--distill-teacher CKPT`` adds the one-pass distillation term (celldepth.training.loop.distill).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from celldepth.training import fields
from celldepth.training.config import TrainConfig, build_config, load_config_file
from celldepth.training.eval.manifest import TestSetError
from celldepth.training.loop.runner import contact_offsets
from celldepth.training.loop.trainer import resumed_values, train

__all__ = ["add_arguments", "command_line", "config_from_args", "contact_offsets", "run"]

# older spellings of two ablation switches: flag -> the field it sets False
ALIASES = {"--no-local-aug": "use_local", "--no-global-aug": "use_global"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data",
        required=True,
        nargs="+",
        type=Path,
        help="dataset folder(s) (images/, contacts/, split.json); several are read as one",
    )
    p.add_argument("--out", required=True, type=Path, help="run folder: checkpoints, logs, plots")
    p.add_argument("--config", type=Path, help="YAML or JSON file of TrainConfig fields")
    p.add_argument("--resume", action="store_true", help="continue from RUN/last.pt")
    p.add_argument(
        "--init", type=Path, help="start from these weights: NAME.pt (export) or RUN/best.pt"
    )
    group = p.add_argument_group("TrainConfig fields (training/config.py)")
    fields.add_flags(group, TrainConfig)
    for flag, name in ALIASES.items():
        older = f"ablation: older spelling of {fields.flag(name).replace('--', '--no-', 1)}"
        group.add_argument(flag, dest=name, action="store_const", const=False, help=older)


def config_from_args(args: argparse.Namespace, base: dict[str, Any] | None = None) -> TrainConfig:
    """TrainConfig from defaults < ``base`` (checkpoint) < config file < flags."""
    values = dict(base or {})
    if args.config:
        values.update(load_config_file(args.config))
    return build_config(values, fields.given(args, TrainConfig))


def command_line(
    cfg: TrainConfig,
    data: Sequence[Path],
    out: Path,
    *,
    init: Path | None = None,
    resume: bool = False,
) -> str:
    """The ``celldepth-train train`` command that runs ``cfg`` (its fields that differ from the
    defaults as flags)."""
    argv = ["--data", *map(str, data), "--out", str(out), *fields.config_argv(cfg)]
    argv += ["--init", str(init)] if init else []
    return shlex.join(["celldepth-train", "train", *argv, *(["--resume"] if resume else [])])


def run(args: argparse.Namespace) -> int:
    base = resumed_values(args.out) if args.resume else None
    cfg = config_from_args(args, base)
    try:
        train(cfg, args.data, args.out, init=args.init, resume=args.resume)
    except TestSetError as exc:  # the test-set guard refused the data: one line, exit 2
        print(f"train: {exc}", file=sys.stderr)
        return 2
    return 0
