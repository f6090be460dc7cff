"""`celldepth-train simulate`: write a synthetic dataset (images, contacts, dense depth).

The command line of :func:`celldepth.training.sim.stage.simulate`: one flag per
:class:`~celldepth.training.sim.config.SimConfig` field (derived from the dataclass,
celldepth.training.fields;
``--strategy`` is the older spelling of ``--contact-strategy``), plus where to write and how
many processes. Flags that take several values choose one per scene; ``mixed`` means all.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields as dataclass_fields
from pathlib import Path

from celldepth.training import fields
from celldepth.training.sim.config import SimConfig, settings
from celldepth.training.sim.stage import simulate

__all__ = ["add_arguments", "config_from_args", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, type=Path, help="dataset folder to create")
    p.add_argument("--workers", type=int, default=2, help="processes (the same data for any)")
    p.add_argument("--overwrite", action="store_true", help="write into an existing dataset")
    fields.add_flags(p, SimConfig, with_defaults=True)


def config_from_args(args: argparse.Namespace) -> SimConfig:
    """The SimConfig of the command line; SystemExit naming the flag of a bad value."""
    cfg = SimConfig(**{f.name: getattr(args, f.name) for f in dataclass_fields(SimConfig)})
    try:
        settings(cfg)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    return cfg


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    try:
        result = simulate(cfg, args.out, workers=args.workers, overwrite=args.overwrite)
    except FileExistsError as exc:
        print(exc, file=sys.stderr)
        return 2
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    print(json.dumps(result.summary))
    return 0
