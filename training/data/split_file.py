"""The train / validation split stored WITH a dataset: ``DATASET/split.json``.

```
{"train": [NAME, ...], "val": [NAME, ...], "seed": S, "fraction": f, "method": "..."}
```

Written by ``celldepth-train simulate`` (seeded by the dataset's seed), by
``celldepth-train split DATASET --seed S``, or, for a folder without one (a rig's capture
folder), once on the first training run that reads it (seed :data:`DEFAULT_SEED`). The split
itself is :func:`celldepth.training.data.split.split_scenes`. Training never re-splits: every run on
a
folder validates on the same scenes, whatever the run's own seed, so a validation scene is
never a training scene of an earlier stage. Scenes added to a folder after its split was
written are in neither list: :func:`extend_split` assigns them (existing ones keep their side).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from celldepth.core.dataset import Dataset, atomic_write
from celldepth.core.errors import DatasetError
from celldepth.training.data.split import split_scenes

SPLIT_FILE = "split.json"
DEFAULT_SEED = 0
DEFAULT_FRACTION = 0.1
METHOD = "celldepth.training.data.split.split_scenes"


def split_path(root: str | Path) -> Path:
    return Path(root) / SPLIT_FILE


def make_split(names: list[str], seed: int, fraction: float) -> dict[str, Any]:
    """The split.json dict of scene ``names`` (validation: sorted; train: sorted)."""
    train, val = split_scenes(sorted(names), fraction, seed)
    return {
        "train": train,
        "val": val,
        "seed": int(seed),
        "fraction": float(fraction),
        "method": METHOD,
    }


def write_split(root: str | Path, seed: int, fraction: float = DEFAULT_FRACTION) -> dict[str, Any]:
    """Split every scene of the dataset at ``root`` and write ``ROOT/split.json`` (atomic)."""
    split = make_split(list(Dataset(root).names), seed, fraction)
    _write(root, split)
    return split


def _write(root: str | Path, split: dict[str, Any]) -> None:
    atomic_write(split_path(root), (json.dumps(split, indent=1) + "\n").encode())


def extend_split(root: str | Path) -> tuple[dict[str, Any], list[str]]:
    """Assign the dataset's scenes that ``split.json`` does not list, keeping every listed
    scene on its side; the new ones are split alone by the file's seed and fraction. Returns
    (the split, the added names) and rewrites the file when something was added."""
    split = read_split(root)
    listed = set(split["train"]) | set(split["val"])
    new = [n for n in Dataset(root).names if n not in listed]
    if new:
        part = make_split(new, split["seed"], split["fraction"])
        split["train"] = sorted([*split["train"], *part["train"]])
        split["val"] = sorted([*split["val"], *part["val"]])
        _write(root, split)
    return split, new


def read_split(root: str | Path) -> dict[str, Any]:
    """``ROOT/split.json`` checked: two disjoint lists of names, seed, fraction.

    Raises DatasetError naming the file and the field at fault.
    """
    path = split_path(root)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(
            f"{path}: no split file (write one: celldepth-train split {root})"
        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: invalid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a JSON object")
    for key in ("train", "val"):
        value = data.get(key)
        if not isinstance(value, list) or not all(isinstance(n, str) for n in value):
            raise DatasetError(f"{path}: {key}: must be a list of scene names")
    both = sorted(set(data["train"]) & set(data["val"]))
    if both:
        raise DatasetError(f"{path}: val: scenes also in train: {both[:5]}")
    for key in ("seed", "fraction"):
        if not isinstance(data.get(key), int | float):
            raise DatasetError(f"{path}: {key}: must be a number")
    return data


def ensure_split(
    root: str | Path, fraction: float = DEFAULT_FRACTION
) -> tuple[dict[str, Any], bool]:
    """(the folder's split, whether it was written now): read ``split.json``, or write it once
    (seed :data:`DEFAULT_SEED`, ``fraction``) for a folder that has none."""
    if split_path(root).exists():
        return read_split(root), False
    return write_split(root, DEFAULT_SEED, fraction), True


def split_sha256(root: str | Path) -> str:
    """sha256 (hex) of the bytes of ``ROOT/split.json``."""
    return hashlib.sha256(split_path(root).read_bytes()).hexdigest()


def check_against(split: dict[str, Any], names: list[str], root: str | Path) -> list[str]:
    """Names of the dataset that the split does not list (they are trained on by no one);
    raises DatasetError when the split lists a scene the dataset does not have."""
    have = set(names)
    missing = sorted(n for n in [*split["train"], *split["val"]] if n not in have)
    if missing:
        raise DatasetError(
            f"{split_path(root)}: lists scenes that are not in images/: {missing[:5]} "
            f"(rewrite it: celldepth-train split {root} --force)"
        )
    listed = set(split["train"]) | set(split["val"])
    return [n for n in names if n not in listed]
