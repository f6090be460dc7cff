"""Synthetic rig numbers: time per scene and bright-field contrast vs defocus.

Usage: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_simulate.py [--scenes 10]
Timing: median seconds per 640×480 scene at 0.293 µm/px over ``--scenes`` scenes
(confluence 0.3–1) for every family × contrast mode. Contrast (HeLa, bright field, no
focus tilt) is |I / local background − 1| (background: 60-px Gaussian blur of the image):
mean over nuclei, 95th percentile in a ~4-px band around the outlines of spread (not
rounded) cells, and 99.5th percentile over those cells (nucleoli, granules; debris lying on
cells counts too). Prints numbers; gates nothing.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import cv2
import numpy as np

from celldepth.training.sim.render_config import RenderConfig
from celldepth.training.sim.simulate import CONTRASTS, FAMILIES, Scene, SceneConfig, simulate_scene


def contrast(sc: Scene) -> dict[str, float]:
    img = sc.image.astype(np.float64)
    rel = img / cv2.GaussianBlur(img, (0, 0), 60) - 1.0
    from scipy import ndimage

    n = int(sc.labels.max())
    tops = np.zeros(n + 1)
    tops[1:] = ndimage.maximum(sc.height, sc.labels, np.arange(1, n + 1))
    cell = ((sc.labels > 0) & (tops[sc.labels] < 7.5)).astype(np.uint8)  # no rounded cells
    band = cv2.dilate(cell, np.ones((7, 7), np.uint8)) > cv2.erode(cell, np.ones((3, 3), np.uint8))
    return {
        "nucleus_mean": float(np.mean(np.abs(rel[sc.nucleus]))) if sc.nucleus.any() else -1.0,
        "edge_p95": float(np.percentile(np.abs(rel[band]), 95)),
        "cell_p99.5": float(np.percentile(np.abs(rel[cell > 0]), 99.5)),
    }


def timing(scenes: int) -> None:
    """Print the median time per scene for every family × contrast mode."""
    print(f"median s per 640x480 scene over {scenes} (rows: family, columns: contrast)")
    print(f"{'':11s}" + "".join(f"{c:>12s}" for c in CONTRASTS))
    for family in FAMILIES:
        cols = []
        for modality in CONTRASTS:
            times = []
            for i in range(scenes):
                conf = 0.3 + 0.7 * i / max(scenes - 1, 1)
                cfg = SceneConfig(family=family, modality=modality, confluence=conf)
                t0 = time.perf_counter()
                simulate_scene(cfg, np.random.default_rng(i))
                times.append(time.perf_counter() - t0)
            cols.append(f"{np.median(times):12.3f}")
        print(f"{family:11s}" + "".join(cols))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=10)
    args = parser.parse_args()
    timing(args.scenes)
    for dz in (0.5, 1.0, 2.0, 3.0, -2.0):
        rc = replace(
            RenderConfig(),
            defocus_um=(abs(dz), abs(dz)),
            defocus_sign=int(np.sign(dz)),
            focus_tilt_um=(0.0, 0.0),
        )
        rows = [
            contrast(
                simulate_scene(
                    SceneConfig(confluence=0.5, render=rc), np.random.default_rng(100 + k)
                )
            )
            for k in range(3)
        ]
        mean = {k: np.mean([r[k] for r in rows]) for k in rows[0]}
        text = ", ".join(f"{k} {v:.3f}" for k, v in mean.items())
        print(f"bright field dz={dz:+.1f} um (3 scenes): {text}")


if __name__ == "__main__":
    main()
