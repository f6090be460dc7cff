"""Frozen test sets: ``DATASET/testset.json``, a name bound to the folder's scenes.

A set is known by its scenes, not by its metadata files: :func:`scene_sha256`, the SHA-256 of
the text ::

    pixel_size_um <µm/px>
    <NAME> image <sha256> contacts <sha256|-> depth <sha256|->     (one line per scene, sorted)

over every scene of the folder (celldepth.core.dataset.Dataset's names; a file's sha256 is
celldepth.core.hashing.sha256_file of its bytes, ``-`` for an absent contacts or depth file;
the pixel size is the one evaluation reads, ``dataset.json`` ``pixel_size_um`` or its
default). It is what a report, the ledger and the registry of the standard sets
(celldepth.training.eval.guard) name a set by. Left out: ``dataset.json`` and ``split.json``
(they record module names, the split method and the simulate configuration, which change
with the code while the scenes do not) and ``scenes.jsonl`` (the simulator's record of each
scene's draws: no scorer reads it, its keys have changed with the writer, and captured data
have none).

The manifest records::

    {"name", "sha256", "files_sha256", "files", "scenes", "generator", "command",
     "frozen_by", "created"}

``sha256`` is the scene hash; ``files_sha256`` is :func:`content_sha256`, the SHA-256 of the
lines ``"<file sha256>  <path>\\n"`` of every file under the folder (images, contacts, depth,
dataset.json, scenes.jsonl, …), paths relative and sorted, the manifest itself and hidden files
(``.NAME``, the dataset writer's temporaries) left out. It is what coreutils print for::

    cd DATASET && find . -type f ! -name testset.json ! -path '*/.*' -printf '%P\\n' \\
        | LC_ALL=C sort | xargs sha256sum | sha256sum

A manifest written before the scene hash has no ``files_sha256``: its ``sha256`` is the folder
hash (:attr:`TestSetId.historical` keeps it). :func:`verify` refuses a folder whose files no
longer hash to its manifest, metadata files included: a changed set is a new set, made in a new
folder under a new name. For a standard set whose scenes are still the registered ones
(regenerated, its metadata files written by newer code), ``celldepth-train testset verify
--repair`` rewrites the manifest (celldepth.training.eval.guard.repair). ``generator`` and
``command`` come from ``dataset.json`` (the simulator's version and the ``celldepth-train
simulate`` command that made the folder).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from celldepth.core.dataset import Dataset
from celldepth.core.hashing import sha256_file

MANIFEST = "testset.json"
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")
SCENE_FILES = ("image", "contacts", "depth")  # a scene's files, in the scene hash's order
SceneFiles = Mapping[str, str | None]  # {"image", "contacts", "depth"}: sha256 hex or None


class TestSetError(ValueError):
    """A test set is unfrozen, changed, or its name is already bound; the message says which."""

    __test__ = False  # not a pytest class


@dataclass(frozen=True)
class TestSetId:
    """What a report and the ledger name a scored folder by: name, scene hash
    (:func:`scene_sha256`), generator, and ``historical``: the folder hashes that manifests,
    ledger lines and model cards recorded for this set before it was known by its scenes."""

    __test__ = False

    name: str
    sha256: str
    frozen: bool
    generator: str | None = None
    historical: tuple[str, ...] = ()

    @property
    def hashes(self) -> set[str]:
        """Every content hash that names this set: its scene hash and the historical ones."""
        return {self.sha256, *self.historical}

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name,
            "sha256": self.sha256,
            "frozen": self.frozen,
            "generator": self.generator,
        }
        return out | ({"historical_sha256": list(self.historical)} if self.historical else {})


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
    """(hex SHA-256 of every file of the folder as the module docstring defines it, file
    count): the manifest's ``files_sha256``."""
    root = Path(root)
    files = content_files(root)
    h = hashlib.sha256()
    for rel in files:
        h.update(f"{sha256_file(root / rel)}  {rel.as_posix()}\n".encode())
    return h.hexdigest(), len(files)


def scene_hashes(root: str | Path) -> tuple[dict[str, dict[str, str | None]], float]:
    """({scene name: {"image", "contacts", "depth": file sha256 or None}}, pixel size µm/px)
    of the dataset folder ``root``: what :func:`scene_sha256` hashes."""
    ds = Dataset(root)
    out: dict[str, dict[str, str | None]] = {}
    for name in ds.names:
        csv, depth = ds.contacts_path(name), ds.root / "depth" / f"{name}.tif"
        out[name] = {
            "image": sha256_file(ds.image_path(name)),
            "contacts": sha256_file(csv) if csv.exists() else None,
            "depth": sha256_file(depth) if depth.exists() else None,
        }
    return out, float(ds.meta.pixel_size_um)


def identity_sha256(scenes: Mapping[str, SceneFiles], pixel_size_um: float) -> str:
    """The scene hash (module docstring) of ``scenes`` ({name: its files' sha256}) at
    ``pixel_size_um`` µm/px; a registry entry's scenes give the same hash as the folder."""
    lines = [f"pixel_size_um {float(pixel_size_um)!r}\n"]
    for name in sorted(scenes, key=str.encode):
        files = " ".join(f"{kind} {scenes[name].get(kind) or '-'}" for kind in SCENE_FILES)
        lines.append(f"{name} {files}\n")
    return hashlib.sha256("".join(lines).encode()).hexdigest()


def scene_sha256(root: str | Path) -> tuple[str, int]:
    """(the folder's scene hash, its number of scenes): the set's identity."""
    scenes, pixel_size_um = scene_hashes(root)
    return identity_sha256(scenes, pixel_size_um), len(scenes)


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


def recorded_files_sha256(manifest: Mapping[str, Any]) -> str:
    """The folder hash a manifest binds (``files_sha256``; ``sha256`` in an older one)."""
    return str(manifest.get("files_sha256", manifest["sha256"]))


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
    old = read_manifest(root)
    if old is not None:
        if old["name"] == name and recorded_files_sha256(old) == content_sha256(root)[0]:
            return old
        raise TestSetError(
            f"{root}: already frozen as {old['name']!r} (sha256 {old['sha256'][:12]}…); a "
            "changed set is a new set: make it in a new folder under a new name"
        )
    return write_manifest(root, name, frozen_by)


def write_manifest(
    root: str | Path, name: str, frozen_by: str, replaces: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Write ``ROOT/testset.json`` binding ``name`` to the folder's scenes and files, over any
    manifest there; ``replaces`` (the manifest it rewrites) is recorded by its ``sha256`` and
    ``created``. Callers decide that the name may be written (:func:`freeze`, the guard's
    repair)."""
    root = Path(root)
    meta = _dataset_json(root)
    sha, n_scenes = scene_sha256(root)
    files_sha, n_files = content_sha256(root)
    manifest: dict[str, Any] = {
        "name": check_name(name),
        "sha256": sha,
        "files_sha256": files_sha,
        "files": n_files,
        "scenes": n_scenes,
        "generator": meta.get("generator"),
        "command": meta.get("command"),
        "frozen_by": frozen_by,
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }
    if replaces is not None:
        manifest["replaces"] = {k: replaces.get(k) for k in ("sha256", "created")}
    (root / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    return manifest


def verify(root: str | Path) -> TestSetId:
    """The frozen set's id; TestSetError if the folder has no manifest or any file changed."""
    root = Path(root)
    manifest = read_manifest(root)
    if manifest is None:
        raise TestSetError(
            f"{root}: not a frozen test set (no {MANIFEST}); freeze it with "
            "`celldepth-train testset freeze DATASET --name NAME`"
        )
    files_sha, _ = content_sha256(root)
    recorded = recorded_files_sha256(manifest)
    if files_sha != recorded:
        raise TestSetError(
            f"{root}: content sha256 {files_sha[:12]}… no longer matches its manifest "
            f"({manifest['name']!r}, {recorded[:12]}…); a changed set is a new set (new "
            "folder, new name), never a rewrite of a frozen one; a standard set whose scenes "
            "are still the registered ones: `celldepth-train testset verify --repair DATASET`"
        )
    sha, _ = scene_sha256(root)
    if "files_sha256" in manifest and manifest["sha256"] != sha:
        raise TestSetError(
            f"{root}: its manifest's scene hash {manifest['sha256'][:12]}… is not its scenes' "
            f"({sha[:12]}…)"
        )
    old = () if "files_sha256" in manifest else (str(manifest["sha256"]),)
    return TestSetId(manifest["name"], sha, True, manifest.get("generator"), old)


def identify(root: str | Path, allow_unfrozen: bool = False) -> TestSetId:
    """:func:`verify`'s id; with ``allow_unfrozen`` a folder without a manifest is named
    ``unfrozen:FOLDER`` with its current scene hash (a changed frozen set is still refused)."""
    root = Path(root)
    if allow_unfrozen and read_manifest(root) is None:
        meta = _dataset_json(root) if (root / "dataset.json").exists() else {}
        return TestSetId(
            f"unfrozen:{root.name}", scene_sha256(root)[0], False, meta.get("generator")
        )
    return verify(root)
