"""Planner × classical fill on simulated scenes: MAE (µm) against the true height map.

Scenes come from the synthetic rig (training/sim/simulate.py) with seeded random modality and
confluence; contacts are measured at each strategy's targets by training/sim/contacts_sim.py
(tip disc, z step, bias, noise, failures). Also prints segmentation quality (foreground IoU,
fraction of cells recovered with IoU > 0.5) and planning time. Numbers only, no gating.

    OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_planners --scenes 6 --seed 100
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from celldepth.core import baselines, planner, segment
from celldepth.core.dataset import DEFAULT_PIXEL_SIZE_UM, DEFAULT_TIP_DIAMETER_UM
from celldepth.training.sim.contacts_sim import simulate_contacts
from celldepth.training.sim.simulate import SceneConfig, simulate_scene


def cells_recovered(truth: np.ndarray, labels: np.ndarray, min_px: int = 500) -> tuple[int, int]:
    """(true cells matched by one label with IoU > 0.5, true cells of at least ``min_px``)."""
    ok = total = 0
    for k in range(1, int(truth.max()) + 1):
        cell = truth == k
        if cell.sum() < min_px:
            continue
        total += 1
        hits = np.bincount(labels[cell], minlength=int(labels.max()) + 1)
        hits[0] = 0
        if hits.max() > 0:
            best = labels == int(np.argmax(hits))
            ok += int((cell & best).sum() / (cell | best).sum() > 0.5)
    return ok, total


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--counts", type=int, nargs="+", default=[50, 150, 300])
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    px, tip = DEFAULT_PIXEL_SIZE_UM, DEFAULT_TIP_DIAMETER_UM  # every scene's scale and tip
    scenes = []
    for _ in range(args.scenes):
        modality = "phase" if rng.random() < 0.3 else "brightfield"
        confluence = float(rng.uniform(0.3, 0.9))
        cfg = SceneConfig(pixel_size_um=px, modality=modality, confluence=confluence)
        scenes.append(simulate_scene(cfg, rng))
    for i, sc in enumerate(scenes):
        labels = segment.segment_cells(sc.image, pixel_size_um=px)
        fg, gt = labels > 0, sc.labels > 0
        iou = (fg & gt).sum() / max((fg | gt).sum(), 1)
        ok, total = cells_recovered(sc.labels, labels)
        print(f"scene {i} {sc.modality}: foreground IoU {iou:.2f}, cells {ok}/{total}")
    for strategy in planner.STRATEGIES:
        for count in args.counts:
            mae: dict[str, list[float]] = {m: [] for m in baselines.FILLS}
            secs = []
            for sc in scenes:
                t0 = time.perf_counter()
                targets = planner.plan(
                    sc.image, count, strategy, seed=0, tip_diameter_um=tip, pixel_size_um=px
                )
                secs.append(time.perf_counter() - t0)
                xy = np.array([(t.x, t.y) for t in targets], float)
                pts, _ = simulate_contacts(sc.height, xy, np.random.default_rng(count), px, tip)
                for method in baselines.FILLS:
                    depth = baselines.fill(method, pts, sc.height.shape, sc.image, pixel_size_um=px)
                    mae[method].append(float(np.abs(depth - sc.height).mean()))
            cols = " ".join(f"{m}={np.mean(v):.3f}" for m, v in mae.items())
            print(f"{strategy:8s} N={count:4d} MAE µm: {cols}  plan {np.mean(secs):.2f}s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
