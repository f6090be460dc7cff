"""`celldepth-train simulate`: write a synthetic dataset (images, contacts, dense depth).

Scene ``i`` is drawn from ``numpy.random.default_rng([seed, i])`` alone, so a dataset is
identical whatever ``--workers`` is. Contacts are placed by ``service.core.planner.plan``
and measured by :mod:`training.sim.contacts_sim`. Per-scene parameters go to ``scenes.jsonl``;
``dataset.json`` records the generator settings and a summary.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from service.core import dataset
from training.sim import contacts_sim, render, simulate

GENERATOR_VERSION = "celldepth-sim 1"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    p = parser
    p.add_argument("--out", required=True, type=Path, help="dataset folder to create")
    p.add_argument("--count", required=True, type=int, help="number of scenes")
    p.add_argument("--seed", required=True, type=int, help="scene i uses rng([seed, i])")
    p.add_argument("--contacts", type=int, default=300, help="planned contacts per scene")
    p.add_argument("--strategy", default="regions", help="planner strategy (regions|uniform|...)")
    p.add_argument("--modality", default="brightfield", choices=["brightfield", "phase", "mixed"])
    p.add_argument(
        "--defocus-sign",
        default="mixed",
        choices=["mixed", "+", "-"],
        help="bright field: side of focus (default: either, per scene)",
    )
    p.add_argument("--confluence", nargs=2, type=float, default=[0.3, 1.0], metavar=("LO", "HI"))
    p.add_argument("--pixel-size", type=float, default=0.293, help="µm per pixel")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--tip-diameter", type=float, default=0.5, help="pipette tip, µm")
    p.add_argument("--z-step", type=float, default=0.1, help="contact z step, µm")
    p.add_argument("--mitotic-fraction", type=float, default=0.04)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--overwrite", action="store_true", help="write into an existing dataset")


def scene_config(settings: dict[str, Any], rng: np.random.Generator) -> simulate.SceneConfig:
    """The SceneConfig of one scene: confluence and (for mixed) modality drawn from ``rng``."""
    modality = settings["modality"]
    if modality == "mixed":
        modality = str(rng.choice(simulate.MODALITIES))
    sign = {"mixed": 0, "+": 1, "-": -1}[settings["defocus_sign"]]
    return simulate.SceneConfig(
        height=settings["height"],
        width=settings["width"],
        pixel_size_um=settings["pixel_size"],
        modality=modality,
        confluence=float(rng.uniform(*settings["confluence"])),
        mitotic_fraction=settings["mitotic_fraction"],
        render=replace(render.RenderConfig(), defocus_sign=sign),
    )


def plan_targets(
    image: np.ndarray, count: int, strategy: str, seed: int, tip: float, pixel: float
) -> np.ndarray:
    """Planned targets (N, 2) x, y px from the service planner."""
    from service.core import planner

    targets = planner.plan(
        image, count, strategy=strategy, seed=seed, tip_diameter_um=tip, pixel_size_um=pixel
    )
    return np.array([[t.x, t.y] for t in targets], dtype=np.float64).reshape(-1, 2)


def make_sample(job: tuple[str, int, dict[str, Any]]) -> dict[str, Any]:
    """Simulate and write scene ``index``; returns its summary row for scenes.jsonl."""
    root, index, settings = job
    cv2.setNumThreads(1)
    rng = np.random.default_rng([settings["seed"], index])
    cfg = scene_config(settings, rng)
    scene = simulate.simulate_scene(cfg, rng)
    targets = plan_targets(
        scene.image,
        settings["contacts"],
        settings["strategy"],
        int(rng.integers(2**31)),
        settings["tip_diameter"],
        cfg.pixel_size_um,
    )
    points, kinds = contacts_sim.simulate_contacts(
        scene.height,
        targets,
        rng,
        cfg.pixel_size_um,
        settings["tip_diameter"],
        settings["z_step"],
    )
    name = f"scene_{index:04d}"
    dataset.write_sample(root, name, scene.image, points, kinds, scene.height)
    return {
        "name": name,
        "modality": scene.modality,
        "n_cells": scene.n_cells,
        "n_contacts": len(kinds),
        "n_substrate": kinds.count("substrate"),
        "max_height_um": round(float(scene.height.max()), 3),
        **{k: (round(v, 4) if isinstance(v, float) else v) for k, v in scene.params.items()},
    }


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    lo, hi = sorted(args.confluence)
    if not (lo >= 0.05 and hi <= 1.2):
        raise SystemExit(f"--confluence: values must be in [0.05, 1.2], got {lo} {hi}")
    if args.count < 1 or args.contacts < 3 or args.workers < 1:
        raise SystemExit("--count and --workers must be >= 1, --contacts >= 3")
    return {
        "seed": args.seed,
        "count": args.count,
        "contacts": args.contacts,
        "strategy": args.strategy,
        "modality": args.modality,
        "defocus_sign": args.defocus_sign,
        "confluence": [lo, hi],
        "pixel_size": args.pixel_size,
        "width": args.width,
        "height": args.height,
        "tip_diameter": args.tip_diameter,
        "z_step": args.z_step,
        "mitotic_fraction": args.mitotic_fraction,
    }


def _meta(settings: dict[str, Any], summary: dict[str, Any] | None) -> dataset.DatasetMeta:
    extra: dict[str, Any] = {
        "generator": GENERATOR_VERSION,
        "generator_settings": settings,
        "render_ranges": asdict(render.RenderConfig()),
        "contact_failure_rates": asdict(contacts_sim.FailureRates()),
        "planner_strategy": settings["strategy"],
        "scenes_file": "scenes.jsonl",
        "command": "celldepth-train simulate " + " ".join(sys.argv[2:]),
    }
    if summary is not None:
        extra["summary"] = summary
    return dataset.DatasetMeta(
        pixel_size_um=settings["pixel_size"],
        tip_diameter_um=settings["tip_diameter"],
        modality=settings["modality"],
        source="synthetic",
        extra=extra,
    )


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def stat(key: str) -> dict[str, float]:
        v = np.array([r[key] for r in rows], dtype=np.float64)
        return {"min": float(v.min()), "mean": round(float(v.mean()), 3), "max": float(v.max())}

    return {
        "scenes": len(rows),
        "n_cells": stat("n_cells"),
        "n_contacts": stat("n_contacts"),
        "coverage": stat("coverage"),
        "max_height_um": stat("max_height_um"),
    }


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    settings = _settings(args)
    root = Path(args.out)
    if (root / "dataset.json").exists() and not args.overwrite:
        print(f"{root}: already a dataset (use --overwrite)", file=sys.stderr)
        return 2
    root.mkdir(parents=True, exist_ok=True)
    dataset.write_meta(root, _meta(settings, None))
    jobs = [(str(root), i, settings) for i in range(args.count)]
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=args.count, desc=f"simulate {root.name}", unit="scene")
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
    dataset._atomic_write(root / "scenes.jsonl", lines.encode())
    summary = _summary(rows)
    dataset.write_meta(root, _meta(settings, summary))
    print(json.dumps(summary))
    return 0
