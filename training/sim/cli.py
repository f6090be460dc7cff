"""`celldepth-train simulate`: write a synthetic dataset (images, contacts, dense depth).

Scene ``i`` is drawn from ``numpy.random.default_rng([seed, i])`` alone, so a dataset is
identical whatever ``--workers`` is (:mod:`training.sim.sample`). Contacts are placed by a
strategy of :mod:`training.sim.contact_plans` (the service planner's or the simulator's)
and measured by :mod:`training.sim.contacts_sim`. Per-scene parameters go to
``scenes.jsonl``; ``dataset.json`` records the generator version and settings, the ranges
drawn from, the planner's fingerprint and a summary; ``split.json`` the train / validation
split (training.data.split_file, seeded by ``--seed``).

Flags that take several values choose one per scene; ``mixed`` means all. ``--modality``
is the older spelling of ``--contrast`` (its ``mixed`` = bright field or phase contrast);
``--strategy`` is the older spelling of ``--contact-strategy``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from service.core import dataset
from training.data import split_file
from training.sim import GENERATOR_VERSION, camera, contact_plans, contacts_sim, render
from training.sim.families import FAMILIES
from training.sim.optics import CONTRASTS
from training.sim.sample import make_sample

__all__ = ["add_arguments", "run"]

CHOICES: dict[str, tuple[str, ...]] = {
    "family": tuple(FAMILIES),
    "contrast": tuple(CONTRASTS),
    "bit_depth": tuple(str(b) for b in camera.BIT_DEPTHS),
    "contact_strategy": contact_plans.CONTACT_STRATEGIES,
    "contact_model": contacts_sim.CONTACT_MODELS,
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    p = parser
    p.add_argument("--out", required=True, type=Path, help="dataset folder to create")
    p.add_argument("--count", required=True, type=int, help="number of scenes")
    p.add_argument("--seed", required=True, type=int, help="scene i uses rng([seed, i])")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--overwrite", action="store_true", help="write into an existing dataset")
    p.add_argument(
        "--val-fraction",
        type=float,
        default=0.1,
        help="validation share of split.json (drawn with --seed; training.data.split_file)",
    )
    _add_scene_arguments(p)
    _add_contact_arguments(p)


def _add_scene_arguments(p: argparse.ArgumentParser) -> None:
    many: dict[str, Any] = {"nargs": "+", "metavar": "NAME"}
    p.add_argument("--family", **many, default=["hela"], help=f"{'|'.join(FAMILIES)}|mixed")
    p.add_argument("--contrast", **many, default=None, help=f"{'|'.join(CONTRASTS)}|mixed")
    p.add_argument(
        "--modality",
        default="brightfield",
        choices=["brightfield", "phase", "mixed"],
        help="older --contrast; mixed = brightfield|phase (used without --contrast)",
    )
    p.add_argument("--bit-depth", **many, default=["8"], help="camera output: 8|12|16|mixed")
    p.add_argument(
        "--defocus-sign",
        default="mixed",
        choices=["mixed", "+", "-"],
        help="bright field: side of focus (default: either, per scene)",
    )
    p.add_argument("--confluence", nargs=2, type=float, default=[0.3, 1.0], metavar=("LO", "HI"))
    p.add_argument(
        "--pixel-size",
        nargs="+",
        type=float,
        default=[0.293],
        metavar="UM",
        help="µm per pixel, or LO HI: log-uniform per scene (0.15-0.6: 40x-10x)",
    )
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--mitotic-fraction", type=float, default=0.04)


def _add_contact_arguments(p: argparse.ArgumentParser) -> None:
    many: dict[str, Any] = {"nargs": "+", "metavar": "NAME"}
    p.add_argument("--contacts", type=int, default=300, help="planned contacts per scene")
    p.add_argument(
        "--contact-strategy",
        "--strategy",
        dest="contact_strategy",
        **many,
        default=["regions"],
        help=f"{'|'.join(contact_plans.CONTACT_STRATEGIES)}|mixed",
    )
    p.add_argument(
        "--contact-model",
        **many,
        default=["tip_max"],
        help=f"{'|'.join(contacts_sim.CONTACT_MODELS)}|mixed",
    )
    p.add_argument("--tip-diameter", type=float, default=0.5, help="pipette tip, µm")
    p.add_argument("--z-step", type=float, default=0.1, help="contact z step, µm")


def _names(flag: str, key: str, values: list[str]) -> list[str]:
    """Validated choice list: ``mixed`` expands to all; unknown names exit naming the flag."""
    if "mixed" in values:
        return list(CHOICES[key])
    bad = [v for v in values if v not in CHOICES[key]]
    if bad:
        raise SystemExit(f"{flag}: unknown {bad}; valid: {', '.join(CHOICES[key])}, mixed")
    return list(dict.fromkeys(values))


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    lo, hi = sorted(args.confluence)
    if not (lo >= 0.05 and hi <= 1.2):
        raise SystemExit(f"--confluence: values must be in [0.05, 1.2], got {lo} {hi}")
    if args.count < 1 or args.contacts < 3 or args.workers < 1:
        raise SystemExit("--count and --workers must be >= 1, --contacts >= 3")
    px = sorted(args.pixel_size)
    if len(px) > 2 or px[0] <= 0:
        raise SystemExit(f"--pixel-size: one value or LO HI, all > 0, got {args.pixel_size}")
    legacy = ["brightfield", "phase"] if args.modality == "mixed" else [args.modality]
    contrast = _names("--contrast", "contrast", args.contrast or legacy)
    return {
        "seed": args.seed,
        "count": args.count,
        "contacts": args.contacts,
        "family": _names("--family", "family", args.family),
        "contrast": contrast,
        "modality": contrast[0] if len(contrast) == 1 else "mixed",
        "contact_strategy": _names("--contact-strategy", "contact_strategy", args.contact_strategy),
        "contact_model": _names("--contact-model", "contact_model", args.contact_model),
        "bit_depth": [int(b) for b in _names("--bit-depth", "bit_depth", args.bit_depth)],
        "defocus_sign": args.defocus_sign,
        "confluence": [lo, hi],
        "pixel_size": [px[0], px[-1]],
        "width": args.width,
        "height": args.height,
        "tip_diameter": args.tip_diameter,
        "z_step": args.z_step,
        "mitotic_fraction": args.mitotic_fraction,
    }


def _meta(settings: dict[str, Any], summary: dict[str, Any] | None) -> dataset.DatasetMeta:
    lo, hi = settings["pixel_size"]
    extra: dict[str, Any] = {
        "generator": GENERATOR_VERSION,
        "generator_settings": settings,
        "render_ranges": asdict(render.RenderConfig()),
        "cameras": {str(k): asdict(v) for k, v in camera.CAMERAS.items()},
        "contact_failure_rates": asdict(contacts_sim.FailureRates()),
        "planner_strategy": " ".join(settings["contact_strategy"]),
        "planner": {
            "module": "service.core.planner",
            "strategies": list(contact_plans.PLANNER_STRATEGIES),
            "fingerprint": contact_plans.planner_fingerprint(),
        },
        "scenes_file": "scenes.jsonl",
        "command": "celldepth-train simulate " + " ".join(sys.argv[2:]),
    }
    if lo != hi:  # one pixel size per dataset in the format: the geometric mean; per scene
        extra["pixel_size_um_range"] = [lo, hi]  # in scenes.jsonl
    if summary is not None:
        extra["summary"] = summary
    return dataset.DatasetMeta(
        pixel_size_um=float(np.sqrt(lo * hi)),
        tip_diameter_um=settings["tip_diameter"],
        modality=settings["modality"],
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


def run(args: argparse.Namespace) -> int:
    # Before any OpenCV call: a worker forked while OpenCV's thread pool runs in this process
    # deadlocks in its own cv2.setNumThreads (the workers run one thread each anyway).
    cv2.setNumThreads(1)
    settings = _settings(args)
    if not 0.0 <= args.val_fraction < 1.0:
        raise SystemExit(f"--val-fraction: must be in [0, 1), got {args.val_fraction}")
    root = Path(args.out)
    if (root / "dataset.json").exists() and not args.overwrite:
        print(f"{root}: already a dataset (use --overwrite)", file=sys.stderr)
        return 2
    root.mkdir(parents=True, exist_ok=True)
    dataset.write_meta(root, _meta(settings, None))
    jobs = [(str(root), i, settings) for i in range(args.count)]
    rows: list[dict[str, Any]] = []
    bar = _Progress(args.count, f"simulate {root.name}")
    if args.workers == 1:
        for job in jobs:
            rows.append(make_sample(job))
            bar.update()
    else:
        with mp.get_context("fork").Pool(args.workers) as pool:
            for row in pool.imap(make_sample, jobs, chunksize=1):
                rows.append(row)
                bar.update()
    bar.close()
    lines = "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows)
    dataset.atomic_write(root / "scenes.jsonl", lines.encode())
    summary = _summary(rows)
    dataset.write_meta(root, _meta(settings, summary))
    split_file.write_split(root, args.seed, args.val_fraction)
    print(json.dumps(summary))
    return 0
