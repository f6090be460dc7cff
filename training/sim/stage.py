"""The simulate stage: ``simulate(cfg, out)`` writes a synthetic dataset, -> :class:`SimResult`.

Scene ``i`` is drawn from ``numpy.random.default_rng([seed, i])`` alone, so a dataset is
identical whatever ``workers`` is (:mod:`celldepth.training.sim.sample`). Contacts are placed by a
strategy of :mod:`celldepth.training.sim.contact_plans` (the service planner's or the simulator's)
and measured by :mod:`celldepth.training.sim.contacts_sim`. Per-scene parameters go to
``scenes.jsonl``; ``dataset.json`` records the generator version and settings, the config
(``simulate_config``, and the equivalent ``command``), the ranges drawn from, the planner's
fingerprint and a summary; ``split.json`` the train / validation split
(celldepth.training.data.split_file, seeded by ``seed``).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from celldepth.core import dataset
from celldepth.training.data import split_file
from celldepth.training.sim import camera, contact_plans, contacts_sim
from celldepth.training.sim.config import (
    SimConfig,
    command_line,
    config_record,
    generator_version,
    image_model,
    image_model_meta,
    settings,
)
from celldepth.training.sim.render_config import RenderConfig
from celldepth.training.sim.sample import make_sample


@dataclass(frozen=True)
class SimResult:
    """The written dataset: its folder, the resolved ``generator_settings`` and the summary."""

    root: Path
    settings: dict[str, Any]
    summary: dict[str, Any]


def simulate(cfg: SimConfig, out: Path, *, workers: int = 2, overwrite: bool = False) -> SimResult:
    """Write ``cfg``'s dataset into ``out`` with ``workers`` processes (the same data for any
    number). ValueError naming the flag of a bad value; FileExistsError when ``out`` holds a
    dataset and not ``overwrite``."""
    # Before any OpenCV call: a worker forked while OpenCV's thread pool runs in this process
    # deadlocks in its own cv2.setNumThreads (the workers run one thread each anyway).
    cv2.setNumThreads(1)
    resolved = settings(cfg)
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    root = Path(out)
    if (root / "dataset.json").exists() and not overwrite:
        raise FileExistsError(f"{root}: already a dataset (use --overwrite)")
    root.mkdir(parents=True, exist_ok=True)
    record = {"simulate_config": config_record(cfg), "command": command_line(cfg, root)}
    dataset.write_meta(root, _meta(resolved, record, None))
    rows = _scenes(root, resolved, cfg.count, workers)
    lines = "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows)
    dataset.atomic_write(root / "scenes.jsonl", lines.encode())
    summary = _summary(rows)
    dataset.write_meta(root, _meta(resolved, record, summary))
    split_file.write_split(root, cfg.seed, cfg.val_fraction)
    return SimResult(root, resolved, summary)


def _scenes(root: Path, resolved: dict[str, Any], count: int, workers: int) -> list[dict]:
    """Write every scene (in order, ``workers`` processes); their scenes.jsonl rows."""
    jobs = [(str(root), i, resolved) for i in range(count)]
    rows: list[dict[str, Any]] = []
    bar = _Progress(count, f"simulate {root.name}")
    if workers == 1:
        for job in jobs:
            rows.append(make_sample(job))
            bar.update()
    else:
        with mp.get_context("fork").Pool(workers) as pool:
            for row in pool.imap(make_sample, jobs, chunksize=1):
                rows.append(row)
                bar.update()
    bar.close()
    return rows


def _meta(
    resolved: dict[str, Any], record: dict[str, Any], summary: dict[str, Any] | None
) -> dataset.DatasetMeta:
    lo, hi = resolved["pixel_size"]
    extra: dict[str, Any] = {
        "generator": generator_version(image_model(resolved)),
        "generator_settings": resolved,
        "render_ranges": asdict(RenderConfig()),
        "cameras": {str(k): asdict(v) for k, v in camera.CAMERAS.items()},
        "contact_failure_rates": asdict(contacts_sim.FailureRates()),
        "planner_strategy": " ".join(resolved["contact_strategy"]),
        "planner": {
            "module": "celldepth.core.planner",
            "strategies": list(contact_plans.PLANNER_STRATEGIES),
            "fingerprint": contact_plans.planner_fingerprint(),
        },
        "scenes_file": "scenes.jsonl",
        **image_model_meta(resolved),
        **record,
    }
    if lo != hi:  # one pixel size per dataset in the format: the geometric mean; per scene
        extra["pixel_size_um_range"] = [lo, hi]  # in scenes.jsonl
    if summary is not None:
        extra["summary"] = summary
    return dataset.DatasetMeta(
        pixel_size_um=float(np.sqrt(lo * hi)),
        tip_diameter_um=resolved["tip_diameter"],
        modality=resolved["modality"],
        source="synthetic",
        extra=extra,
    )


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def stat(key: str) -> dict[str, float]:
        v = np.array([r[key] for r in rows], dtype=np.float64)
        return {"min": float(v.min()), "mean": round(float(v.mean()), 3), "max": float(v.max())}

    def counts(key: str) -> dict[str, int]:
        keys = sorted({str(r[key]) for r in rows})
        return {k: sum(str(r[key]) == k for r in rows) for k in keys}

    return {
        "scenes": len(rows),
        "n_cells": stat("n_cells"),
        "n_contacts": stat("n_contacts"),
        "coverage": stat("coverage"),
        "max_height_um": stat("max_height_um"),
        "pixel_size_um": stat("pixel_size_um"),
        **{
            f"by_{k}": counts(k)
            for k in ("family", "modality", "bit_depth", "contact_strategy", "contact_model")
        },
    }


class _Progress:
    """A progress bar: tqdm's when the train extra is installed, else a line per scene."""

    def __init__(self, total: int, desc: str) -> None:
        try:
            from tqdm import tqdm
        except ImportError:  # `pip install -e .` alone: simulate needs no train extra
            self._bar = None
        else:
            self._bar = tqdm(total=total, desc=desc, unit="scene")
        self.total, self.desc, self.done = total, desc, 0

    def update(self) -> None:
        self.done += 1
        if self._bar is not None:
            self._bar.update()
        else:
            print(f"{self.desc}: {self.done}/{self.total}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
