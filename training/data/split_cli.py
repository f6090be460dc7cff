"""`celldepth-train split DATASET --seed S`: write the dataset's train / validation split.

Writes ``DATASET/split.json`` (celldepth.training.data.split_file). A folder that has one keeps it
unless ``--force`` (re-draws every scene: validation scenes may become training scenes of
runs made before, so do it only for a new folder) or ``--extend`` (assigns only the scenes
the file does not list, e.g. new captures; listed scenes keep their side).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from celldepth.core.errors import DatasetError
from celldepth.training.data import split_file


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", type=Path, help="dataset folder (images/, contacts/)")
    p.add_argument("--seed", type=int, default=split_file.DEFAULT_SEED, help="split seed")
    p.add_argument(
        "--fraction", type=float, default=split_file.DEFAULT_FRACTION, help="validation share"
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--force", action="store_true", help="re-draw an existing split")
    mode.add_argument("--extend", action="store_true", help="assign scenes the split lacks")


def run(args: argparse.Namespace) -> int:
    path = split_file.split_path(args.dataset)
    try:
        if args.extend:
            split, added = split_file.extend_split(args.dataset)
            print(f"{path}: {len(added)} scenes added")
        elif path.exists() and not args.force:
            print(f"{path}: exists (keep it, or --extend / --force)", file=sys.stderr)
            return 2
        else:
            if not 0.0 <= args.fraction < 1.0:
                print(f"--fraction: must be in [0, 1), got {args.fraction}", file=sys.stderr)
                return 2
            split = split_file.write_split(args.dataset, args.seed, args.fraction)
    except DatasetError as exc:
        print(f"split: {exc}", file=sys.stderr)
        return 2
    print(f"{path}: {len(split['train'])} train, {len(split['val'])} validation scenes")
    return 0
