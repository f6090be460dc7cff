"""The guard of the test scenes: recognised by content wherever training or choice data enters.

A test set is its scenes (celldepth.training.eval.manifest.scene_sha256: every scene's image,
contacts and depth files and the pixel size), not its metadata files. The committed registry
of the standard sets (``training/eval/frozen_scenes.json``, celldepth.training.eval.registry)
holds per set its scene hash, the folder hashes the ledger and the model cards recorded for it
before, and per scene the sha256 of its files. A folder that regenerates a frozen set, or
copies it without ``testset.json``, is therefore that set; one that copies some of its scenes
under other names is still recognised.

- :func:`refuse_test_scenes`: TestSetError for a folder that is a frozen test set or holds a
  scene whose image bytes are a registered test scene's (its contacts need not match: the image
  is the scene). Called where training data (celldepth.training.data.run_data, the adapt
  loader) and choice data (the tuning sweeps, calibration, the closed-loop benchmark) enter.
- :func:`refuse_heldout_scenes`: TestSetError for a training folder holding a scene of the
  held-out family AND contrast (celldepth.training.eval.testsets.heldout_choice), read from the
  simulator's per-scene ``scenes.jsonl`` rows (``family``, ``contrast``; ``modality`` in older
  rows); captured rig data carry no family and pass.
- :func:`identify_set`: evaluation's (and ``testset verify``'s) view of a folder. A frozen
  folder is verified against its manifest and, under a registered name, must hold that set's
  scenes; a folder without one whose scene hash is a registered set's is that set; any other
  folder holding registered scenes is refused; the rest are unfrozen (``allow_unfrozen``).
- :func:`claim`: the id a folder would be frozen as under a name (``testset freeze``).
- :func:`repair`: rewrite the manifest of a folder whose scenes are a registered set's.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from celldepth.core.dataset import Dataset
from celldepth.training.data.union import DatasetUnion
from celldepth.training.eval import manifest, testsets
from celldepth.training.eval.manifest import TestSetError, TestSetId
from celldepth.training.eval.registry import Registry, load_registry

DataArg = Dataset | DatasetUnion | str | Path | Sequence[str | Path]


@dataclass(frozen=True)
class Scene:
    """One scene of a folder: its name and the sha256 of its image, contacts and depth files
    (None when absent)."""

    name: str
    image: str
    contacts: str | None
    depth: str | None = None


Hit = tuple[Scene, str, str]  # (a folder's scene, the test set, the test scene it is)


def folder_scenes(root: str | Path) -> list[Scene]:
    """Every scene of the dataset folder ``root`` (celldepth.core.dataset.Dataset's names),
    with its files' sha256 (celldepth.training.eval.manifest.scene_hashes)."""
    scenes, _ = manifest.scene_hashes(root)
    return [Scene(name, str(f["image"]), f["contacts"], f["depth"]) for name, f in scenes.items()]


def data_roots(data: DataArg) -> list[Path]:
    """The folders of a Dataset, a DatasetUnion, one path or several."""
    if isinstance(data, DatasetUnion):
        return list(data.roots)
    if isinstance(data, Dataset):
        return [data.root]
    if isinstance(data, str | Path):
        return [Path(data)]
    return [Path(p) for p in data]


def registered_hits(scenes: Iterable[Scene], registry: Registry) -> list[Hit]:
    """(scene, test set, test scene) for every scene whose image is a registered scene's."""
    index = registry.by_image
    return [(s, *index[s.image]) for s in scenes if s.image in index]


def foreign_hits(root: str | Path, name: str | None, registry: Registry) -> list[Hit]:
    """:func:`registered_hits` of the folder ``root`` that belong to a set other than ``name``
    (None: every hit)."""
    return [h for h in registered_hits(folder_scenes(root), registry) if h[1] != name]


def refuse_test_scenes(data: DataArg, purpose: str, registry: Path | None = None) -> None:
    """TestSetError naming the folder, the scene and the test set when a folder of ``data``
    is a frozen test set (``testset.json``) or holds a registered test scene (module doc).
    ``purpose`` says who reads the data (``train``, ``nspn_sweep``…)."""
    reg = load_registry(registry)
    for root in data_roots(data):
        found = manifest.read_manifest(root)
        if found is not None:
            raise TestSetError(
                f"{purpose}: {root} is the frozen test set {found['name']!r}; training and "
                "choices use development data only"
            )
        hits = foreign_hits(root, None, reg)
        if hits:
            scene, set_name, test_scene = hits[0]
            files = reg.sets[set_name]["scenes"][test_scene]
            same = "image and contacts" if scene.contacts == files.get("contacts") else "image"
            raise TestSetError(
                f"{purpose}: {root} holds {len(hits)} scene(s) of the frozen test set "
                f"{set_name!r}: {scene.name} has the {same} of {set_name}/{test_scene} "
                f"(registry {reg.path.name}); training and choices use development data only"
            )


def refuse_heldout_scenes(data: DataArg, purpose: str, recipe: Path = testsets.RECIPE) -> None:
    """TestSetError naming the folder and scene when a folder of ``data`` holds a scene of
    the held-out family and contrast of ``recipe`` (module doc). Without ``scenes.jsonl`` a
    simulated folder is judged by the ranges it was drawn from (``dataset.json``
    ``generator_settings``: refused when both lists hold the pair); captured data pass."""
    family, contrast, source = testsets.heldout_choice(recipe)
    for root in data_roots(data):
        names = set(Dataset(root).names)
        rows = scene_rows(root)
        held = sorted(
            str(row["name"])
            for row in rows
            if row.get("name") in names
            and row.get("family") == family
            and row.get("contrast", row.get("modality")) == contrast
        )
        which = f"{len(held)} scene(s), first {held[0]}" if held else ""
        if not rows and _may_hold(root, family, contrast):
            which = "no scenes.jsonl, and its dataset.json draws from both"
        if which:
            raise TestSetError(
                f"{purpose}: {root} holds scenes of the held-out family {family!r} in contrast "
                f"{contrast!r} ({which}; held out by {source}): the test set "
                f"'heldout-{family}-{contrast}' must stay unseen in training"
            )


def scene_rows(root: str | Path) -> list[dict[str, Any]]:
    """The simulator's per-scene rows (``ROOT/scenes.jsonl``; empty for captured data)."""
    path = Path(root) / "scenes.jsonl"
    if not path.exists():
        return []
    rows = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]
    return [r for r in rows if isinstance(r, dict)]


def _may_hold(root: Path, family: str, contrast: str) -> bool:
    """True when ``dataset.json``'s ``generator_settings`` list both ``family`` and ``contrast``."""
    path = root / "dataset.json"
    meta = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    drawn = meta.get("generator_settings") if isinstance(meta, dict) else None
    if not isinstance(drawn, dict):
        return False
    return family in drawn.get("family", []) and contrast in drawn.get("contrast", [])


def identify_set(
    root: str | Path, allow_unfrozen: bool = False, registry: Path | None = None
) -> TestSetId:
    """The set a folder is scored as (module doc); TestSetError for a changed frozen set, a
    folder frozen under a registered name without that set's scenes (or holding another set's
    scenes), a folder holding registered scenes that is no copy of their set, or an unfrozen
    folder without ``allow_unfrozen``."""
    root = Path(root)
    reg = load_registry(registry)
    if manifest.read_manifest(root) is not None:
        ts = manifest.verify(root)
        return _check_claim(root, ts, reg)
    sha, _ = manifest.scene_sha256(root)
    name = reg.named(sha)
    if name is not None:  # a copy or a regeneration of a registered set without testset.json
        return reg.set_id(name)
    others = foreign_hits(root, None, reg)
    if others:
        scene, set_name, test_scene = others[0]
        raise TestSetError(
            f"{root}: {len(others)} scene(s) are scenes of the frozen test set {set_name!r} "
            f"({scene.name} = {set_name}/{test_scene}) but the folder is not that set's scenes "
            f"({_differences(root, reg.sets[set_name])}); evaluate the frozen set itself"
        )
    return manifest.identify(root, allow_unfrozen)


def claim(root: str | Path, name: str, registry: Path | None = None) -> TestSetId:
    """The id of the folder ``root`` frozen as ``name`` (its scene hash, with a registered
    set's historical hashes); TestSetError when ``name`` is registered with other scenes, or
    the folder holds scenes of another registered set."""
    root = Path(root)
    sha, _ = manifest.scene_sha256(root)
    generator = Dataset(root).meta.extra.get("generator")
    ts = TestSetId(manifest.check_name(name), sha, True, generator)
    return _check_claim(root, ts, load_registry(registry))


def _check_claim(root: Path, ts: TestSetId, reg: Registry) -> TestSetId:
    """``ts`` (a folder's id under a name) with its registered set's historical hashes, after
    the registry's checks (:func:`claim`)."""
    entry = reg.sets.get(ts.name)
    if entry is not None and entry["sha256"] != ts.sha256:
        raise TestSetError(
            f"{root}: {ts.name!r} is a registered test set and this folder does not hold its "
            f"scenes ({_differences(root, entry)}); other scenes are a new set under a new name"
        )
    other = reg.named(ts.sha256)
    others = foreign_hits(root, ts.name, reg)
    if other not in (None, ts.name) or others:
        scene, set_name, test_scene = others[0] if others else (None, other, None)
        which = (
            f"{scene.name} = {set_name}/{test_scene}, a scene of"
            if scene is not None
            else "the scenes of"
        )
        raise TestSetError(
            f"{root}: holds {which} the frozen test set {set_name!r}; it cannot be frozen "
            f"again as {ts.name!r} nor scored under that name: evaluate the frozen set itself"
        )
    if entry is None:
        return ts
    old = tuple(dict.fromkeys([*ts.historical, *entry.get("historical_sha256", [])]))
    return dataclasses.replace(ts, generator=ts.generator or entry.get("generator"), historical=old)


def repair(root: str | Path, command: str, registry: Path | None = None) -> bool:
    """Rewrite ``ROOT/testset.json`` for a folder whose scenes are a registered set's, under
    that set's name (celldepth.training.eval.manifest.write_manifest; ``command`` recorded as
    ``frozen_by``); False when its manifest is already current. TestSetError when its scenes
    are no registered set's, or its manifest names another set."""
    root = Path(root)
    reg = load_registry(registry)
    sha, _ = manifest.scene_sha256(root)
    name = reg.named(sha)
    old = manifest.read_manifest(root)
    if name is None:
        entry = reg.sets.get(old["name"]) if old is not None else None
        why = f" ({_differences(root, entry)})" if entry is not None else ""
        raise TestSetError(
            f"{root}: its scenes are not a registered test set's{why}; only a registered set's "
            "manifest is rewritten, a changed set is a new set under a new name"
        )
    if old is not None and old["name"] != name:
        raise TestSetError(f"{root}: frozen as {old['name']!r}, but its scenes are {name!r}")
    if old is not None and "files_sha256" in old:
        try:
            manifest.verify(root)
            return False
        except TestSetError:
            pass  # stale: rewritten below
    manifest.write_manifest(root, name, command, replaces=old)
    return True


def _differences(root: Path, entry: Mapping[str, Any]) -> str:
    """The first scenes in which the folder ``root`` differs from a registry entry, in words."""
    scenes, pixel_size_um = manifest.scene_hashes(root)
    want = entry["scenes"]
    changed = [n for n in sorted(set(scenes) | set(want)) if scenes.get(n) != want.get(n)]
    if not changed and pixel_size_um != entry["pixel_size_um"]:
        return f"pixel size {pixel_size_um} µm/px, registered {entry['pixel_size_um']}"
    words = [
        f"{n} {'missing' if n not in scenes else 'added' if n not in want else 'changed'}"
        for n in changed[:3]
    ]
    more = f" and {len(changed) - 3} more" if len(changed) > 3 else ""
    return ", ".join(words) + more
