"""Cost of the held-out image model per 640×480 frame, beside the simulator's renderer.

Usage: OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_heldout_optics.py [--runs 5]
For each family (hela, fibroblast), pixel size (0.293 µm/px: 20×; 0.1465: 40×, the largest
canvas) and contrast mode of celldepth.training.sim.heldout_optics, one scene's geometry is
drawn (seed 0, confluence 0.7) and imaged ``--runs`` times (after one warm-up) by the held-out
model and by the renderer (celldepth.training.sim.render) in the same mode; prints the median
wall and process-CPU milliseconds per frame (one thread). Prints numbers; gates nothing.
"""

from __future__ import annotations

import argparse
from functools import partial

import numpy as np

from celldepth.bench.common import loadavg, time_ms
from celldepth.training.sim import heldout_optics, render
from celldepth.training.sim.families import FAMILIES
from celldepth.training.sim.render_config import RenderConfig
from celldepth.training.sim.simulate import SceneConfig, _canvas


def frame_costs(family: str, px: float, runs: int) -> list[str]:
    """Table rows: mode, held-out wall / CPU ms, renderer wall / CPU ms."""
    cfg = SceneConfig(family=family, pixel_size_um=px, confluence=0.7)
    canvas = _canvas(cfg)
    geo = FAMILIES[family](canvas, np.random.default_rng(0))
    m = canvas.margin
    crop = (slice(m, m + cfg.height), slice(m, m + cfg.width))
    rows = []
    for mode in heldout_optics.MODES:
        rng = np.random.default_rng(1)
        held_call = partial(heldout_optics.render_scene, geo.opl, geo.absorb, mode, px, crop, rng)
        main_call = partial(
            render.render_scene, geo.opl, geo.absorb, mode, px, crop, RenderConfig(), rng
        )
        held = time_ms(held_call, runs, warmup=1)
        main = time_ms(main_call, runs, warmup=1)
        rows.append(
            f"{family:11s}{px:8.4f} {canvas.shape!s:>11s} {mode:12s}"
            f"{held['median']:9.0f}{held['cpu_median']:9.0f}{main['median']:9.0f}"
            f"{main['cpu_median']:9.0f}"
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    print(f"load average before: {loadavg()}")
    print(f"median ms per 640x480 frame over {args.runs} runs")
    head = f"{'family':11s}{'µm/px':>8s} {'canvas':>11s} {'mode':12s}"
    print(head + f"{'held':>9s}{'held cpu':>9s}{'sim':>9s}{'sim cpu':>9s}")
    for family in ("hela", "fibroblast"):
        for px in (0.293, 0.1465):
            print("\n".join(frame_costs(family, px, args.runs)))


if __name__ == "__main__":
    main()
