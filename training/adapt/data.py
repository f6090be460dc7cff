"""The rig data ``celldepth-train adapt`` reads: capture folders, their dataset folders, splits.

``celldepth serve --capture-dir DIR`` writes one dataset folder per pixel size (``DIR`` and
``DIR/px{SIZE}um/``, celldepth.capture), so each ``--data`` root is searched for every folder
holding ``images/``. A capture folder may still be written to: celldepth.core.dataset lists a
sample by its image, which is renamed into place last, and skips hidden temporary files, so
a partial sample is never read. Each folder keeps its stored ``split.json``
(celldepth.training.data.split_file): written once (seeded) when absent; scenes captured after it
was
written are assigned by :func:`celldepth.training.data.split_file.extend_split`, which keeps every
listed scene on its side. A folder is never re-split.

The folders chosen are refused when they hold test scenes or held-out scenes
(celldepth.training.eval.guard, as for every training run): captured rig data carry no family
and pass the held-out rule; a copy of a frozen test set among the captures does not.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from celldepth.core.dataset import Dataset
from celldepth.core.errors import DatasetError
from celldepth.training.data import split_file
from celldepth.training.eval.guard import refuse_heldout_scenes, refuse_test_scenes

MIN_SCENES = 2  # a split needs one training and one validation scene


def dataset_folders(roots: Sequence[str | Path]) -> list[Path]:
    """Every folder under ``roots`` (the roots included) that holds ``images/``, in order."""
    found: list[Path] = []
    for root in map(Path, roots):
        if not root.is_dir():
            raise DatasetError(f"--data: {root}: folder does not exist")
        subs = sorted(p.parent for p in root.rglob("images") if p.is_dir())
        for folder in ([root] if (root / "images").is_dir() else []) + subs:
            if folder.resolve() not in {f.resolve() for f in found}:
                found.append(folder)
    if not found:
        raise DatasetError(
            f"--data: no dataset folder (with images/) under {list(map(str, roots))}"
        )
    return found


def select_folders(folders: list[Path], pixel_size_um: float | None) -> list[Path]:
    """The folders with at least MIN_SCENES scenes at one pixel size (µm/px): ``pixel_size_um``
    or the only one there is; DatasetError naming ``--pixel-size-um`` when several are found,
    TestSetError when one holds test or held-out scenes (module docstring)."""
    chosen = _one_pixel_size(folders, pixel_size_um)
    refuse_test_scenes(chosen, "adapt --data")
    refuse_heldout_scenes(chosen, "adapt --data")
    return chosen


def _one_pixel_size(folders: list[Path], pixel_size_um: float | None) -> list[Path]:
    groups: dict[float, list[Path]] = {}
    for folder in folders:
        ds = Dataset(folder)
        if len(ds) < MIN_SCENES:
            print(f"{folder}: {len(ds)} scenes, skipped", file=sys.stderr)
            continue
        groups.setdefault(round(float(ds.meta.pixel_size_um), 9), []).append(folder)
    if pixel_size_um is not None:
        key = round(float(pixel_size_um), 9)
        if key not in groups:
            raise DatasetError(
                f"--pixel-size-um: no folder at {pixel_size_um} (found {sorted(groups)})"
            )
        return groups[key]
    if not groups:
        raise DatasetError(f"--data: no folder with at least {MIN_SCENES} scenes")
    if len(groups) > 1:
        listing = "; ".join(f"{px} µm/px: {', '.join(map(str, fs))}" for px, fs in groups.items())
        raise DatasetError(
            f"--pixel-size-um: the folders differ in pixel size ({listing}); pick one"
        )
    return next(iter(groups.values()))


def keep_splits(folders: list[Path], seed: int, fraction: float) -> None:
    """Write each folder's split.json once (``seed``, ``fraction``) or assign its new scenes."""
    for folder in folders:
        if not split_file.split_path(folder).exists():
            split = split_file.write_split(folder, seed, fraction)
            print(f"{split_file.split_path(folder)}: wrote the split ({len(split['val'])} val)")
            continue
        _, added = split_file.extend_split(folder)
        if added:
            print(f"{split_file.split_path(folder)}: assigned {len(added)} new scenes")
