"""What one training run reads: the dataset(s), their stored splits and their content hashes.

Each folder's train / validation split comes from its own ``split.json``
(:mod:`celldepth.training.data.split_file`; written once when absent), never from the run's seed.
With
several folders the lists are joined with the ``LABEL:NAME`` names of
:class:`celldepth.training.data.union.DatasetUnion`. Each folder's record (for the run's
config.json,
the checkpoints and the exported model's ``training_data`` metadata) holds its content hash
(:mod:`celldepth.training.data.fingerprint`) and the hash of its split file.

Every run (``celldepth-train train``, ``recipe``, ``adapt``) opens its data here, so here the
test scenes are refused (celldepth.training.eval.guard): a folder that is or holds a frozen test
set's scene, recognised by content, and one holding a scene of the held-out family and contrast.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from celldepth.core.dataset import Dataset
from celldepth.training.data import split_file
from celldepth.training.data.fingerprint import dataset_record
from celldepth.training.data.union import SEPARATOR, DatasetUnion, open_datasets
from celldepth.training.eval.guard import refuse_heldout_scenes, refuse_test_scenes


@dataclass
class RunData:
    """The opened data of a run: ``dataset`` (Dataset or DatasetUnion), the scene names to
    train and validate on, and one provenance record per folder."""

    dataset: Dataset | DatasetUnion
    train_names: list[str]
    val_names: list[str]
    records: list[dict[str, Any]]


def _folders(ds: Dataset | DatasetUnion) -> list[tuple[str, Dataset]]:
    """(name prefix, Dataset) per folder: "" for one folder, "LABEL:" for a union."""
    if isinstance(ds, DatasetUnion):
        return [(f"{label}{SEPARATOR}", part) for label, part in ds.parts.items()]
    return [("", ds)]


def folder_split(part: Dataset, fraction: float) -> tuple[list[str], list[str], dict[str, Any]]:
    """(train, val, record) of one folder from its split.json (written now if absent)."""
    split, created = split_file.ensure_split(part.root, fraction)
    unlisted = split_file.check_against(split, list(part.names), part.root)
    if created:
        print(f"{split_file.split_path(part.root)}: wrote the folder's split", file=sys.stderr)
    if unlisted:
        print(
            f"{split_file.split_path(part.root)}: {len(unlisted)} scenes in no list, not used "
            f"(assign them: celldepth-train split {part.root} --extend)",
            file=sys.stderr,
        )
    record = {
        **dataset_record(part.root),
        "split_sha256": split_file.split_sha256(part.root),
        "split_seed": split["seed"],
        "split_fraction": split["fraction"],
        "n_train": len(split["train"]),
        "n_val": len(split["val"]),
        "unlisted": len(unlisted),
    }
    return list(split["train"]), list(split["val"]), record


def open_run_data(roots: Sequence[str | Path], fraction: float) -> RunData:
    """Open ``roots`` as one dataset and read each folder's stored split (see module doc);
    ``fraction`` is used only for a folder that has no split yet. TestSetError for a folder
    holding test scenes or held-out scenes."""
    ds = open_datasets(list(roots))
    refuse_test_scenes(ds, "training data")
    refuse_heldout_scenes(ds, "training data")
    train: list[str] = []
    val: list[str] = []
    records = []
    for prefix, part in _folders(ds):
        t, v, record = folder_split(part, fraction)
        train += [prefix + n for n in t]
        val += [prefix + n for n in v]
        records.append(record)
    return RunData(ds, train, sorted(val), records)


def spread(names: list[str], limit: int) -> list[str]:
    """At most ``limit`` of ``names``, evenly spaced over the list (so a union's validation
    subset draws from every folder, not the first one alone)."""
    if limit <= 0 or len(names) <= limit:
        return list(names)
    idx = np.unique(np.linspace(0, len(names) - 1, limit).round().astype(int))
    return [names[i] for i in idx]
