"""Frozen test sets: ``DATASET/testset.json``, a name bound to the folder's exact content.

The manifest records::

    {"name", "sha256", "files", "scenes", "generator", "command", "frozen_by", "created"}

``sha256`` is :func:`content_sha256`: the SHA-256 of the lines ``"<file sha256>  <path>\\n"``
of every file under the folder (images, contacts, depth, dataset.json, scenes.jsonl, …),
paths relative and sorted, the manifest itself and hidden files (``.NAME``, the dataset
writer's temporaries) left out. It is what coreutils print for::

    cd DATASET && find . -type f ! -name testset.json ! -path '*/.*' -printf '%P\\n' \\
        | LC_ALL=C sort | xargs sha256sum | sha256sum

``generator`` and ``command`` come from ``dataset.json`` (the simulator's version and the
``celldepth-train simulate`` command that made the folder). A folder whose content no longer
hashes to its manifest is refused by :func:`verify` (and so by ``celldepth-train evaluate``):
a changed set is a new set, made in a new folder under a new name.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from celldepth.core.hashing import sha256_file

MANIFEST = "testset.json"
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")


class TestSetError(ValueError):
    """A test set is unfrozen, changed, or its name is already bound; the message says which."""

    __test__ = False  # not a pytest class


@dataclass(frozen=True)
class TestSetId:
    """What a report and the ledger name a scored folder by: name, content hash, generator."""

    __test__ = False

    name: str
    sha256: str
    frozen: bool
    generator: str | None = None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def content_files(root: Path) -> list[Path]:
    """Every non-hidden file under ``root`` except the manifest, sorted by relative path."""
    out = []
    for path in root.rglob("*"):
        rel = path.relative_to(root)
        if any(part.startswith(".") for part in rel.parts) or not path.is_file():
            continue
        if rel.as_posix() != MANIFEST:
            out.append(rel)
    return sorted(out, key=lambda p: p.as_posix().encode())


def content_sha256(root: str | Path) -> tuple[str, int]:
    """(hex SHA-256 of the folder's content as the module docstring defines it, file count)."""
    root = Path(root)
    files = content_files(root)
    h = hashlib.sha256()
    for rel in files:
        h.update(f"{sha256_file(root / rel)}  {rel.as_posix()}\n".encode())
    return h.hexdigest(), len(files)


def check_name(name: str) -> str:
    if not NAME_RE.match(name):
        raise TestSetError(f"name: {name!r} must be 1-100 of A-Z a-z 0-9 . _ - (not first . _ -)")
    return name


def read_manifest(root: str | Path) -> dict[str, Any] | None:
    """The folder's manifest dict, or None when it has none; TestSetError if unreadable."""
    path = Path(root) / MANIFEST
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise TestSetError(f"{path}: invalid JSON ({exc})") from None
    if not isinstance(data, dict) or not {"name", "sha256"} <= set(data):
        raise TestSetError(f"{path}: expected an object with 'name' and 'sha256'")
    return data


def _dataset_json(root: Path) -> dict[str, Any]:
    path = root / "dataset.json"
    if not path.exists():
        raise TestSetError(f"{root}: no dataset.json, not a dataset folder")
    data = json.loads(path.read_text(encoding="utf-8"))
    return data if isinstance(data, dict) else {}


def freeze(root: str | Path, name: str, frozen_by: str) -> dict[str, Any]:
    """Write ``ROOT/testset.json`` for the folder's current content; returns the manifest.

    Refuses (TestSetError) a folder that already has a manifest under another name or for
    other content; the same name and content again is a no-op (the manifest is returned).
    """
    root = Path(root)
    check_name(name)
    meta = _dataset_json(root)
    sha, n_files = content_sha256(root)
    old = read_manifest(root)
    if old is not None:
        if old["name"] == name and old["sha256"] == sha:
            return old
        raise TestSetError(
            f"{root}: already frozen as {old['name']!r} (sha256 {old['sha256'][:12]}…); a "
            "changed set is a new set: make it in a new folder under a new name"
        )
    images = root / "images"
    manifest = {
        "name": name,
        "sha256": sha,
        "files": n_files,
        "scenes": sum(1 for p in images.iterdir() if not p.name.startswith("."))
        if images.is_dir()
        else 0,
        "generator": meta.get("generator"),
        "command": meta.get("command"),
        "frozen_by": frozen_by,
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }
    (root / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    return manifest


def verify(root: str | Path) -> TestSetId:
    """The frozen set's id; TestSetError if the folder has no manifest or its content changed."""
    root = Path(root)
    manifest = read_manifest(root)
    if manifest is None:
        raise TestSetError(
            f"{root}: not a frozen test set (no {MANIFEST}); freeze it with "
            "`celldepth-train testset freeze DATASET --name NAME`"
        )
    sha, _ = content_sha256(root)
    if sha != manifest["sha256"]:
        raise TestSetError(
            f"{root}: content sha256 {sha[:12]}… no longer matches its manifest "
            f"({manifest['name']!r}, {manifest['sha256'][:12]}…); a changed set is a new set "
            "(new folder, new name), never a rewrite of a frozen one"
        )
    return TestSetId(manifest["name"], sha, True, manifest.get("generator"))


def identify(root: str | Path, allow_unfrozen: bool = False) -> TestSetId:
    """:func:`verify`'s id; with ``allow_unfrozen`` a folder without a manifest is named
    ``unfrozen:FOLDER`` with its current content hash (a changed frozen set is still refused)."""
    root = Path(root)
    if allow_unfrozen and read_manifest(root) is None:
        meta = _dataset_json(root) if (root / "dataset.json").exists() else {}
        return TestSetId(
            f"unfrozen:{root.name}", content_sha256(root)[0], False, meta.get("generator")
        )
    return verify(root)


def refuse_test_sets(paths: str | Path | Sequence[str | Path], who: str) -> None:
    """TestSetError if any of ``paths`` (one path or several) is a frozen test set: choices
    (tuning sweeps, diagnostics) run on development data only."""
    many = [paths] if isinstance(paths, str | Path) else list(paths)
    for path in many:
        manifest = read_manifest(Path(path))
        if manifest is not None:
            raise TestSetError(
                f"{who}: {path} is the frozen test set {manifest['name']!r}; choices are made on "
                "development sets only"
            )
