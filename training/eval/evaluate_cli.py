"""`celldepth-train evaluate`: the command line of
:func:`celldepth.training.eval.evaluate.evaluate`.

It parses into an :class:`~celldepth.training.eval.config.EvaluateConfig` (``NAME=VALUE`` items
split
here), runs the stage and prints its markdown; exit 2 when the release gate refuses a set.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from celldepth.training.config import name_value_pairs
from celldepth.training.eval import bootstrap, ledger
from celldepth.training.eval.config import BASELINES, EvaluateConfig
from celldepth.training.eval.evaluate import evaluate
from celldepth.training.eval.manifest import TestSetError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--model", required=True, type=Path, help="ONNX model (e.g. service/models/…onnx)"
    )
    p.add_argument("--data", required=True, type=Path, help="main evaluation dataset folder")
    p.add_argument(
        "--data-ood",
        nargs="*",
        default=[],
        metavar="NAME=DIR",
        help="further datasets reported in their own tables",
    )
    p.add_argument("--counts", nargs="+", type=int, default=[50, 150, 300])
    p.add_argument(
        "--ablation",
        nargs="*",
        default=[],
        metavar="NAME=MODEL.onnx",
        help="Table II: further models, scored on --data",
    )
    p.add_argument("--methods", nargs="*", default=list(BASELINES), help="classical baselines")
    p.add_argument("--out", required=True, type=Path, help="report folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-scenes", type=int, help="use only the first N scenes of each set")
    p.add_argument("--threads", type=int, default=0, help="ONNX Runtime intra-op threads")
    p.add_argument("--bootstrap", type=int, default=bootstrap.RESAMPLES, help="resamples")
    p.add_argument(
        "--ledger",
        type=Path,
        default=ledger.DEFAULT_LEDGER,
        help="the test ledger (default: the repository's; another file is a private ledger)",
    )
    p.add_argument("--rescore-reason", help="why a model is scored again on a set (recorded)")
    p.add_argument(
        "--allow-unfrozen",
        action="store_true",
        help="also score folders that are no frozen test set and hold no test scene (not in "
        "the ledger or a card)",
    )
    p.add_argument("--no-uncertainty", action="store_true", help="skip σ and its coverage")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_card_arguments(p)


def _add_card_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--card",
        action="store_true",
        help="also write the model card MODEL.json + MODEL.md beside --model",
    )
    p.add_argument(
        "--train-data", nargs="*", default=[], help="training dataset folder(s), for the model card"
    )
    p.add_argument(
        "--card-notes", type=Path, help="markdown file of notes/limitations for the model card"
    )
    p.add_argument(
        "--card-command",
        nargs="*",
        default=[],
        metavar="STEP=COMMAND",
        help="commands to reproduce, recorded in the model card",
    )


def config_from_args(args: argparse.Namespace) -> EvaluateConfig:
    """The EvaluateConfig of the command line; SystemExit naming a bad ``NAME=VALUE`` item."""
    return EvaluateConfig(
        model=args.model,
        data=args.data,
        out=args.out,
        data_ood=_paths(args.data_ood, "--data-ood"),
        ablation=_paths(args.ablation, "--ablation"),
        counts=args.counts,
        methods=args.methods,
        seed=args.seed,
        max_scenes=args.max_scenes,
        threads=args.threads,
        bootstrap=args.bootstrap,
        ledger=args.ledger,
        rescore_reason=args.rescore_reason,
        allow_unfrozen=args.allow_unfrozen,
        uncertainty=not args.no_uncertainty,
        quiet=args.quiet,
        card=args.card,
        train_data=[Path(p) for p in args.train_data],
        card_notes=args.card_notes,
        card_commands=dict(name_value_pairs(args.card_command, "--card-command")),
    )


def _paths(items: list[str], flag: str) -> list[tuple[str, Path]]:
    return [(name, Path(value)) for name, value in name_value_pairs(items, flag)]


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    try:
        result = evaluate(cfg)
    except TestSetError as exc:
        print(f"evaluate: {exc}", file=sys.stderr)
        return 2
    print(result.markdown)
    return 0
