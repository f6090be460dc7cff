"""Several dataset folders read as one, for training on more than one simulated or real set.

``open_datasets([ROOT])`` is the plain :class:`celldepth.core.dataset.Dataset` (names unchanged, so
runs on one folder keep their validation names). With several folders the names become
``LABEL:NAME``, LABEL being the folder's own name (``train``, ``train-v2``) or, where two
folders share a name, its position in the list (``0``, ``1``…). The folders must agree on pixel
size and tip diameter: a sample's tip footprint and the model's scale are set once per run.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from celldepth.core.dataset import Dataset, DatasetMeta, SampleContacts
from celldepth.core.errors import DatasetError

SEPARATOR = ":"


class DatasetUnion:
    """Read-only union of dataset folders with the :class:`Dataset` reading interface."""

    def __init__(self, roots: Sequence[str | Path]) -> None:
        if len(roots) < 2:
            raise ValueError("DatasetUnion needs at least two folders (use Dataset for one)")
        parts = [Dataset(r) for r in roots]
        stems = [p.root.resolve().name for p in parts]
        labels = stems if len(set(stems)) == len(stems) else [str(i) for i in range(len(parts))]
        first = parts[0].meta
        for part in parts[1:]:
            for key in ("pixel_size_um", "tip_diameter_um"):
                a, b = getattr(first, key), getattr(part.meta, key)
                if not np.isclose(a, b, rtol=1e-6):
                    raise DatasetError(
                        f"--data: {parts[0].root} has {key} {a}, {part.root} has {b}; "
                        "datasets trained together must share pixel size and tip diameter"
                    )
        self.roots = [p.root for p in parts]
        self.meta = DatasetMeta(
            pixel_size_um=first.pixel_size_um,
            tip_diameter_um=first.tip_diameter_um,
            modality=_common(p.meta.modality for p in parts),
            source=_common(p.meta.source for p in parts),
        )
        self._parts = dict(zip(labels, parts, strict=True))
        self.names: list[str] = sorted(
            f"{label}{SEPARATOR}{name}"
            for label, part in self._parts.items()
            for name in part.names
        )

    def __len__(self) -> int:
        return len(self.names)

    @property
    def parts(self) -> dict[str, Dataset]:
        """LABEL -> the folder's Dataset, in the order of the folders given."""
        return dict(self._parts)

    def _locate(self, name: str) -> tuple[Dataset, str]:
        label, sep, inner = name.partition(SEPARATOR)
        if not sep or label not in self._parts:
            raise KeyError(
                f"no scene named {name!r} (expected LABEL{SEPARATOR}NAME, LABEL in "
                f"{sorted(self._parts)})"
            )
        return self._parts[label], inner

    def image(self, name: str) -> np.ndarray:
        """The image as stored: (H, W) or (H, W, C) uint8/uint16 (RGB order)."""
        part, inner = self._locate(name)
        return part.image(inner)

    def contacts(self, name: str) -> SampleContacts:
        """Contacts: points (N, 3) float64 x, y (px), height_um; kinds."""
        part, inner = self._locate(name)
        return part.contacts(inner)

    def has_depth(self, name: str) -> bool:
        part, inner = self._locate(name)
        return part.has_depth(inner)

    def depth(self, name: str) -> np.ndarray | None:
        """Dense ground truth float32 (H, W) µm, or None (never read by training)."""
        part, inner = self._locate(name)
        return part.depth(inner)


def _common(values: Iterable[str]) -> str:
    distinct = sorted(set(values))
    return distinct[0] if len(distinct) == 1 else "mixed"


SceneSource = Dataset | DatasetUnion  # what the splitter, samples and sweeps read scenes from


def open_datasets(roots: Sequence[str | Path] | str | Path) -> SceneSource:
    """One folder -> :class:`Dataset`; several -> :class:`DatasetUnion`."""
    if isinstance(roots, str | Path):
        return Dataset(roots)
    if not roots:
        raise ValueError("--data: give at least one dataset folder")
    return Dataset(roots[0]) if len(roots) == 1 else DatasetUnion(roots)
