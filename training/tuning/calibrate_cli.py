"""`celldepth-train calibrate MODEL.onnx --data DIR (--out NEW.onnx | --sidecar FILE)`.

The command line of :func:`celldepth.training.tuning.calibrate.calibrate`: one flag per
:class:`~celldepth.training.tuning.calibrate.CalibrateConfig` field (celldepth.training.fields).
Exit 2 for a test
set or a dataset problem, 1 when retagging fails.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields as dataclass_fields
from pathlib import Path

from celldepth.training import fields
from celldepth.training.tuning.calibrate import CalibrateConfig, CalibrateError, calibrate


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", type=Path, help="exported .onnx model")
    p.add_argument(
        "--data", nargs="+", type=Path, required=True, help="development dataset folder(s)"
    )
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("--out", type=Path, help="write the retagged model here")
    out.add_argument("--sidecar", type=Path, help="write the calibration JSON here instead")
    fields.add_flags(p, CalibrateConfig, with_defaults=True)


def config_from_args(args: argparse.Namespace) -> CalibrateConfig:
    names = [f.name for f in dataclass_fields(CalibrateConfig)]
    return CalibrateConfig(**{n: getattr(args, n) for n in names})


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    try:
        calibrate(cfg, args.model, args.data, out=args.out, sidecar=args.sidecar)
    except ValueError as exc:  # a test set (TestSetError) or a dataset problem
        print(f"calibrate: {exc}", file=sys.stderr)
        return 2
    except CalibrateError:  # retag printed why
        return 1
    return 0
