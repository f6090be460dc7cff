"""`celldepth-train testset`: freeze, verify, list and make the named test sets.

A set is known by its scenes (celldepth.training.eval.manifest.scene_sha256), a standard set
also by the registry of its scenes (celldepth.training.eval.registry).

- ``freeze DATASET --name NAME``: write ``DATASET/testset.json``
  (celldepth.training.eval.manifest) and a freeze line in the ledger; refuses a name the ledger
  binds to other content, a registered name for other scenes and a registered set's scenes
  under another name (celldepth.training.eval.guard.claim).
- ``verify [--repair] DATASET…``: check each folder as evaluation does
  (celldepth.training.eval.guard.identify_set: its manifest, or without one its scenes against
  the registry) and print its name and scene hash (exit 1 on any refusal). ``--repair`` first
  rewrites the ``testset.json`` of a folder whose scenes are a registered set's, under that
  set's name (a regenerated standard set whose metadata files newer code wrote); other scenes
  under a registered name are never accepted.
- ``list``: the standard sets (celldepth.training.eval.testsets) and their simulate commands.
- ``make (--all | --only NAME…) --root data/test``: simulate each standard set into
  ROOT/NAME (``celldepth-train simulate`` in a child process, so its dataset.json records
  its own command) and freeze it; a set already frozen there is verified, not remade.
- ``register DATASET…``: add each frozen folder's scenes to the registry of test scenes
  (celldepth.training.eval.registry; default the committed ``training/eval/frozen_scenes.json``,
  ``--registry PATH`` another), by which training and tuning recognise them by content; the
  hashes the ledger's freeze lines (``--ledger``, the repository's) bound each name to are kept
  as its historical hashes.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from pathlib import Path

from celldepth.core.errors import DatasetError
from celldepth.training.eval import guard, manifest, registry, testsets
from celldepth.training.eval.ledger import DEFAULT_LEDGER, Ledger
from celldepth.training.eval.manifest import TestSetError


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    fr = sub.add_parser("freeze", help="freeze a dataset folder as a named test set")
    fr.add_argument("dataset", type=Path)
    fr.add_argument("--name", required=True, help="the set's name, e.g. bf-main-sim2")
    ve = sub.add_parser("verify", help="check folders as evaluation recognises them")
    ve.add_argument("datasets", type=Path, nargs="+")
    ve.add_argument(
        "--repair",
        action="store_true",
        help="rewrite the testset.json of a folder whose scenes are a registered set's",
    )
    sub.add_parser("list", help="the standard test sets and their simulate commands")
    mk = sub.add_parser("make", help="simulate and freeze the standard test sets")
    which = mk.add_mutually_exclusive_group(required=True)
    which.add_argument("--all", action="store_true", help="every standard set")
    which.add_argument("--only", nargs="+", metavar="NAME", help="these sets (name or base)")
    mk.add_argument("--root", type=Path, default=Path("data/test"), help="parent folder")
    mk.add_argument("--workers", type=int, default=2, help="simulate --workers")
    mk.add_argument("--dry-run", action="store_true", help="print the commands only")
    rg = sub.add_parser("register", help="record frozen folders' scenes in the registry")
    rg.add_argument("datasets", type=Path, nargs="+")
    rg.add_argument("--registry", type=Path, default=registry.REGISTRY, help="the registry file")
    for q in (fr, mk, rg):
        q.add_argument(
            "--ledger", type=Path, default=DEFAULT_LEDGER, help="the test ledger (the repository's)"
        )


def freeze_folder(root: Path, name: str, ledger: Ledger, command: str) -> dict:
    """Freeze ``root`` as ``name`` (manifest + ledger line, none when the ledger already has
    this one); TestSetError if refused (module docstring)."""
    ts = guard.claim(root, name)
    ledger.check_name(ts)
    old = manifest.read_manifest(root)
    data = manifest.freeze(root, name, command)
    if old is None and not ledger.has_freeze(ts):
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
            ts = guard.identify_set(out)
            if ts.name != name:
                raise TestSetError(f"{out}: frozen as {ts.name!r}, not as the standard {name!r}")
            ledger.check_name(ts)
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
        print(
            f"{name}: frozen, sha256 {data['sha256']}; register its scenes (training and "
            f"tuning refuse them by content): celldepth-train testset register {out}"
        )
    return status


def verify_line(path: Path, repair: bool) -> str:
    """``PATH: NAME sha256 SHA ok`` and what else ``verify`` found; TestSetError if refused
    (``repair``: after rewriting the manifest of a registered set's scenes first)."""
    command = f"celldepth-train testset verify --repair {shlex.quote(str(path))}"
    rewritten = guard.repair(path, command) if repair else False
    ts = guard.identify_set(path)
    found = manifest.read_manifest(path)
    notes = ["testset.json rewritten"] if rewritten else []
    if found is None:
        notes.append("no testset.json: recognised by its scenes")
    elif "files_sha256" not in found:
        notes.append("testset.json predates the scene hash (--repair rewrites it)")
    if ts.historical:
        notes.append("recorded before as " + ", ".join(h[:12] + "…" for h in ts.historical))
    return f"{path}: {ts.name} sha256 {ts.sha256} ok" + "".join(f"; {n}" for n in notes)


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
                print(verify_line(path, args.repair))
            except (TestSetError, DatasetError) as exc:  # DatasetError: not a dataset folder
                print(f"{path}: {exc}", file=sys.stderr)
                status = 1
        return status
    if args.action == "register":
        history: dict[str, list[str]] = {}
        for e in Ledger(args.ledger).entries():
            if e.get("event") == "freeze" and e.get("set_sha256"):
                history.setdefault(str(e.get("set")), []).append(str(e["set_sha256"]))
        data = registry.register(args.datasets, args.registry, history)
        for name, entry in data["sets"].items():
            old = "".join(f"; recorded before as {h}" for h in entry["historical_sha256"])
            print(f"{name}: {len(entry['scenes'])} scenes, scene sha256 {entry['sha256']}{old}")
        print(f"{args.registry}: {len(data['sets'])} sets")
        return 0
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
