"""`celldepth-train testset`: freeze, verify, list and make the named test sets.

- ``freeze DATASET --name NAME``: write ``DATASET/testset.json`` (celldepth.training.eval.manifest)
and
  a freeze line in the ledger; refuses a name the ledger binds to other content.
- ``verify DATASET…``: check each folder against its manifest (exit 1 on any mismatch).
- ``list``: the standard sets (celldepth.training.eval.testsets) and their simulate commands.
- ``make (--all | --only NAME…) --root data/test``: simulate each standard set into
  ROOT/NAME (``celldepth-train simulate`` in a child process, so its dataset.json records
  its own command) and freeze it; a set already frozen there is verified, not remade.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from pathlib import Path

from celldepth.training.eval import manifest, testsets
from celldepth.training.eval.ledger import DEFAULT_LEDGER, Ledger
from celldepth.training.eval.manifest import TestSetError, TestSetId


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    fr = sub.add_parser("freeze", help="freeze a dataset folder as a named test set")
    fr.add_argument("dataset", type=Path)
    fr.add_argument("--name", required=True, help="the set's name, e.g. bf-main-sim2")
    ve = sub.add_parser("verify", help="check folders against their manifests")
    ve.add_argument("datasets", type=Path, nargs="+")
    sub.add_parser("list", help="the standard test sets and their simulate commands")
    mk = sub.add_parser("make", help="simulate and freeze the standard test sets")
    which = mk.add_mutually_exclusive_group(required=True)
    which.add_argument("--all", action="store_true", help="every standard set")
    which.add_argument("--only", nargs="+", metavar="NAME", help="these sets (name or base)")
    mk.add_argument("--root", type=Path, default=Path("data/test"), help="parent folder")
    mk.add_argument("--workers", type=int, default=2, help="simulate --workers")
    mk.add_argument("--dry-run", action="store_true", help="print the commands only")
    for q in (fr, mk):
        q.add_argument("--ledger", type=Path, default=DEFAULT_LEDGER, help="the test ledger")


def freeze_folder(root: Path, name: str, ledger: Ledger, command: str) -> dict:
    """Freeze ``root`` as ``name`` (manifest + ledger line); TestSetError if refused."""
    manifest.check_name(name)
    sha, _ = manifest.content_sha256(root)
    ledger.check_name(name, sha)
    old = manifest.read_manifest(root)
    data = manifest.freeze(root, name, command)
    if old is None:
        ts = TestSetId(name, data["sha256"], True, data.get("generator"))
        ledger.append([ledger.freeze_entry(ts, command)])
    return data


def make_sets(
    specs: list[testsets.TestSetSpec], root: Path, ledger: Ledger, workers: int, dry: bool
) -> int:
    """Simulate and freeze each spec under ROOT/NAME; 0 when every set is frozen and intact."""
    status = 0
    for spec in specs:
        name = spec.name()
        out = root / name
        argv = [*spec.simulate_args(out), "--workers", str(workers)]
        line = "celldepth-train simulate " + shlex.join(argv)
        if dry:
            print(line)
            continue
        if manifest.read_manifest(out) is not None:
            ts = manifest.verify(out)
            if ts.name != name:
                raise TestSetError(f"{out}: frozen as {ts.name!r}, not as the standard {name!r}")
            ledger.check_name(name, ts.sha256)
            print(f"{name}: already frozen at {out}, content intact")
            continue
        if (out / "dataset.json").exists():
            print(
                f"{name}: {out} holds an unfrozen dataset; remove it or freeze it", file=sys.stderr
            )
            status = 2
            continue
        print(f"{name}: {line}", flush=True)
        subprocess.run(
            [sys.executable, "-m", "celldepth.training.cli", "simulate", *argv], check=True
        )
        data = freeze_folder(out, name, ledger, f"celldepth-train testset make --only {name}")
        print(f"{name}: frozen, sha256 {data['sha256']}")
    return status


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except TestSetError as exc:
        print(f"testset {args.action}: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    if args.action == "freeze":
        command = (
            f"celldepth-train testset freeze {shlex.quote(str(args.dataset))} --name {args.name}"
        )
        data = freeze_folder(args.dataset, args.name, Ledger(args.ledger), command)
        print(f"{args.dataset}: frozen as {data['name']}, sha256 {data['sha256']}")
        return 0
    if args.action == "verify":
        status = 0
        for path in args.datasets:
            try:
                ts = manifest.verify(path)
                print(f"{path}: {ts.name} sha256 {ts.sha256} ok")
            except TestSetError as exc:
                print(f"{path}: {exc}", file=sys.stderr)
                status = 1
        return status
    specs = testsets.standard()
    if args.action == "list":
        fam, con, source = testsets.heldout_choice()
        print(f"held-out family {fam}, contrast {con} ({source})")
        for spec in specs:
            out = Path("data/test") / spec.name()
            print(f"{spec.name():28s} {spec.purpose}")
            print(f"    celldepth-train simulate {shlex.join(spec.simulate_args(out))}")
        return 0
    chosen = specs if args.all else testsets.by_name(specs, args.only)
    return make_sets(chosen, args.root, Ledger(args.ledger), args.workers, args.dry_run)
