"""`celldepth-train adapt --data CAPTURE_DIR… --out DIR`: fine-tune on a rig's own captures.

The command line of :func:`celldepth.training.adapt.stage.adapt` (one flag per
:class:`~celldepth.training.adapt.stage.AdaptConfig` field, celldepth.training.fields). Exits 3 when
the guard
refuses the adapted network (no model written), 2 for a bad input.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields as dataclass_fields
from pathlib import Path

from celldepth.core.errors import DatasetError
from celldepth.training import fields
from celldepth.training.adapt.score import AdaptError
from celldepth.training.adapt.stage import DEFAULT_STEPS, AdaptConfig, adapt
from celldepth.training.eval.manifest import TestSetError

__all__ = ["DEFAULT_STEPS", "REFUSED", "add_arguments", "config_from_args", "run"]

REFUSED = 3


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data", required=True, nargs="+", type=Path, help="capture folder(s) or their roots"
    )
    p.add_argument("--out", required=True, type=Path, help="folder for the adapted model")
    p.add_argument(
        "--base", type=Path, help="weights-only NAME.pt beside NAME.onnx (default: bundled)"
    )
    fields.add_flags(p, AdaptConfig, with_defaults=True)


def config_from_args(args: argparse.Namespace) -> AdaptConfig:
    return AdaptConfig(**{f.name: getattr(args, f.name) for f in dataclass_fields(AdaptConfig)})


def run(args: argparse.Namespace) -> int:
    try:
        result = adapt(config_from_args(args), args.data, args.out, base=args.base)
    except (AdaptError, DatasetError, TestSetError) as exc:
        print(f"adapt: {exc}", file=sys.stderr)
        return 2
    return 0 if result.accepted else REFUSED
