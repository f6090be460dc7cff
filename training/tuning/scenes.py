"""Development scenes for the tuning sweeps: held-out contacts only, never a test set.

Every sweep reads its scenes through :func:`dev_scenes`: the folders are refused if any is
a frozen test set or holds a scene of one, recognised by content
(celldepth.training.eval.guard.refuse_test_scenes), and each scene yields only its image and its
contacts split into input and held-out (celldepth.training.data.split.heldout_scenes), so dense
``depth/`` is never read: a choice made here is safe on real rig data and leaks nothing from a
test set.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from celldepth.training.data.split import heldout_scenes
from celldepth.training.data.union import SceneSource, open_datasets
from celldepth.training.eval.guard import refuse_test_scenes
from celldepth.training.eval.progress import bar


def open_dev(data: Path | list[Path], who: str) -> SceneSource:
    """The folder(s) as one dataset (celldepth.training.data.union); TestSetError for a test set
    or a folder holding test scenes."""
    refuse_test_scenes(data, who)
    return open_datasets(data)


def dev_scenes(
    ds: SceneSource, names: list[str] | None, scenes: int, desc: str, quiet: bool = False
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """heldout_scenes(ds, names, scenes): (image, held (M, 3), rest (N, 3)) per scene, with a
    progress bar (celldepth.training.eval.progress) over them."""
    pool = names if names is not None else ds.names[-scenes:]
    total = min(scenes, sum(1 for n in pool if n in ds.names))
    yield from bar(heldout_scenes(ds, names, scenes), desc, quiet, total)


def add_dev_arguments(p: argparse.ArgumentParser, counts: list[int]) -> None:
    """The options every dev sweep shares: --counts (given contacts per scene), --scenes,
    --val-names-from and --quiet."""
    p.add_argument("--counts", type=int, nargs="+", default=counts)
    p.add_argument("--scenes", type=int, default=12)
    p.add_argument(
        "--val-names-from",
        help="a run's config.json whose val_names to score, or 'dataset' (its first --scenes)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
