"""The registry of the frozen standard test sets, by their scenes: ``frozen_scenes.json``.

Committed beside this module (:data:`REGISTRY`). Per set::

    {"sha256", "historical_sha256", "generator", "pixel_size_um",
     "scenes": {NAME: {"image", "contacts", "depth"}}}

``sha256`` is the set's scene hash (celldepth.training.eval.manifest.scene_sha256, recomputed
from ``scenes`` and ``pixel_size_um`` when the file is read); ``historical_sha256`` are the
folder hashes the ledger's freeze lines (and so the model cards' ``testset.sha256``) bound the
name to before sets were known by their scenes, so those lines and cards resolve to the set
(:meth:`Registry.resolve`); per scene, the sha256 of its image, contacts and depth files
(None when absent). ``celldepth-train testset register DATASET…`` writes it from frozen
folders, the historical hashes from the ledger. The guard (celldepth.training.eval.guard)
recognises test scenes by it.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from celldepth.training.eval import manifest
from celldepth.training.eval.manifest import TestSetError, TestSetId

REGISTRY = Path(__file__).resolve().with_name("frozen_scenes.json")
ABOUT = (
    "The scenes of the frozen test sets, by content: per set its scene hash (sha256), the "
    "folder hashes the ledger recorded for it before (historical_sha256), its pixel size and "
    "per scene the sha256 of its image, contacts and depth files "
    "(celldepth.training.eval.registry). Written by `celldepth-train testset register "
    "DATASET...` from frozen folders."
)
ENTRY_KEYS = ("sha256", "historical_sha256", "generator", "pixel_size_um", "scenes")


@dataclass(frozen=True)
class Registry:
    """The registered sets: name -> {"sha256", "historical_sha256", "generator",
    "pixel_size_um", "scenes": {NAME: {"image", "contacts", "depth"}}}."""

    path: Path
    sets: dict[str, dict[str, Any]]

    @property
    def by_image(self) -> dict[str, tuple[str, str]]:
        """An image sha256 -> its (set, scene)."""
        return {
            files["image"]: (set_name, scene)
            for set_name, entry in self.sets.items()
            for scene, files in entry["scenes"].items()
        }

    def named(self, scene_sha256: str) -> str | None:
        """The set whose scene hash is ``scene_sha256`` (None: no registered set)."""
        return next((n for n, e in self.sets.items() if e["sha256"] == scene_sha256), None)

    def resolve(self, sha256: str | None) -> str | None:
        """The set a recorded hash names: its scene hash or a historical one (a ledger line's
        ``set_sha256``, a card's ``testset.sha256``); None when no registered set's."""
        for name, entry in self.sets.items():
            if sha256 == entry["sha256"] or sha256 in entry.get("historical_sha256", []):
                return name
        return None

    def set_id(self, name: str) -> TestSetId:
        """The registered set ``name`` as evaluation names it."""
        entry = self.sets[name]
        old = tuple(entry.get("historical_sha256", []))
        return TestSetId(name, entry["sha256"], True, entry.get("generator"), old)


def load_registry(path: Path | None = None) -> Registry:
    """The registry at ``path`` (default :data:`REGISTRY`); TestSetError if it is missing or
    malformed (a guard without its list would pass everything), or if a set's ``sha256`` is
    not the scene hash of its listed scenes."""
    path = Path(path) if path is not None else REGISTRY
    if not path.exists():
        raise TestSetError(f"{path}: the registry of frozen test scenes is missing")
    sets = _read_sets(path)
    want = {"sha256", "pixel_size_um", "scenes"}
    bad = [n for n, e in sets.items() if not isinstance(e, dict) or not want <= set(e)]
    if bad:
        raise TestSetError(f"{path}: sets {bad} lack one of {sorted(want)}")
    wrong = [
        n
        for n, e in sets.items()
        if manifest.identity_sha256(e["scenes"], e["pixel_size_um"]) != e["sha256"]
    ]
    if wrong:
        raise TestSetError(f"{path}: the sha256 of {wrong} is not their scenes' scene hash")
    return Registry(path, sets)


def _read_sets(path: Path) -> dict[str, Any]:
    """The ``sets`` object of the registry file ``path``, unchecked."""
    try:
        return dict(json.loads(path.read_text(encoding="utf-8"))["sets"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise TestSetError(f"{path}: not a registry of frozen test scenes ({exc!r})") from None


def register(
    roots: Sequence[str | Path],
    path: Path | None = None,
    history: Mapping[str, Iterable[str]] | None = None,
) -> dict[str, Any]:
    """Add each frozen folder of ``roots`` (verified against its manifest) to the registry at
    ``path`` (default :data:`REGISTRY`; created when absent) and write it; returns its content.
    ``history``: set name -> the hashes ledger freeze lines bound it to (kept as
    ``historical_sha256`` beside those registered before). A set registered before must come
    back with the same scenes (the files registered before: an entry written before depth was
    registered is compared on its image and contacts), TestSetError otherwise; the file written
    must read back (:func:`load_registry`)."""
    path = Path(path) if path is not None else REGISTRY
    sets = _read_sets(path) if path.exists() else {}
    for root in roots:
        ts = manifest.verify(root)
        scenes, pixel_size_um = manifest.scene_hashes(root)
        old = sets.get(ts.name)
        if old is not None and (
            set(old["scenes"]) != set(scenes)
            or any(
                {k: scenes[n].get(k) for k in files} != files for n, files in old["scenes"].items()
            )
        ):
            raise TestSetError(
                f"{root}: test set {ts.name!r} is registered with other scenes ({path}); a "
                "changed set is a new set under a new name"
            )
        recorded = [*(old or {}).get("historical_sha256", []), *(history or {}).get(ts.name, [])]
        sets[ts.name] = {
            "sha256": ts.sha256,
            "historical_sha256": sorted(set(recorded) - {ts.sha256}),
            "generator": ts.generator,
            "pixel_size_um": pixel_size_um,
            "scenes": scenes,
        }
    data = {"about": ABOUT, "sets": dict(sorted(sets.items()))}
    path.write_text(_registry_text(data), encoding="utf-8")
    load_registry(path)
    return data


def _registry_text(data: dict[str, Any]) -> str:
    """The registry as JSON, one line per scene (short diffs when a set is added)."""
    lines = ["{", f' "about": {json.dumps(data["about"])},', ' "sets": {']
    for i, (name, entry) in enumerate(data["sets"].items()):
        lines.append(f"  {json.dumps(name)}: {{")
        for key in ENTRY_KEYS[:-1]:
            lines.append(f"   {json.dumps(key)}: {json.dumps(entry[key])},")
        lines.append('   "scenes": {')
        scenes = list(entry["scenes"].items())
        for j, (scene, files) in enumerate(scenes):
            comma = "," if j < len(scenes) - 1 else ""
            lines.append(f"    {json.dumps(scene)}: {json.dumps(files, sort_keys=True)}{comma}")
        lines.append("   }")
        lines.append("  }" + ("," if i < len(data["sets"]) - 1 else ""))
    lines += [" }", "}"]
    return "\n".join(lines) + "\n"
