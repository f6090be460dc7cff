"""Benchmark global_fill against scipy's LinearNDInterpolator over a 640×480 grid.

For 300 and 1000 seeded random contacts (float positions and, separately, integer pixel
positions as a planner produces them) prints the median time of each over repeats, the
speed ratio and the largest absolute difference on pixels inside the convex hull.

    python benchmarks/bench_global_fill.py [--repeats 31] [--seed 0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.interpolate import LinearNDInterpolator

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from service.core.augment import global_fill

HEIGHT, WIDTH = 480, 640


def _median_ms(fn: Callable[[], object], repeats: int, warmup: int = 2) -> tuple[float, float]:
    """Median wall-clock and median CPU (process) time of ``fn`` in ms.

    CPU time is less disturbed by other processes on a shared machine; both are printed.
    """
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return 1e3 * statistics.median(wall), 1e3 * statistics.median(cpu)


def _contacts(n: int, rng: np.random.Generator, integer: bool) -> np.ndarray:
    if integer:
        flat = rng.choice(HEIGHT * WIDTH, size=n, replace=False)
        xy = np.stack([flat % WIDTH, flat // WIDTH], axis=1).astype(np.float64)
    else:
        xy = np.stack([rng.uniform(0, WIDTH - 1, n), rng.uniform(0, HEIGHT - 1, n)], axis=1)
    return np.concatenate([xy, rng.uniform(0.0, 6.0, (n, 1))], axis=1)


def _reference(points: np.ndarray, grid: np.ndarray) -> np.ndarray:
    interp = LinearNDInterpolator(points[:, :2], points[:, 2])
    return np.asarray(interp(grid)).reshape(HEIGHT, WIDTH)


def run_case(n: int, seed: int, repeats: int, integer: bool) -> dict[str, float | int | str]:
    """Time and compare one case; returns the printed numbers."""
    points = _contacts(n, np.random.default_rng(seed), integer)
    ys, xs = np.mgrid[0:HEIGHT, 0:WIDTH]
    grid = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)
    fill = global_fill(points, (HEIGHT, WIDTH))
    ref = _reference(points, grid)
    inside = np.isfinite(ref)
    t_fill, c_fill = _median_ms(lambda: global_fill(points, (HEIGHT, WIDTH)), repeats)
    t_ref, c_ref = _median_ms(lambda: _reference(points, grid), max(repeats // 3, 5))
    return {
        "contacts": n,
        "positions": "integer" if integer else "float",
        "global_fill_ms": round(t_fill, 3),
        "linearnd_ms": round(t_ref, 3),
        "ratio": round(t_ref / t_fill, 2),
        "global_fill_cpu_ms": round(c_fill, 3),
        "linearnd_cpu_ms": round(c_ref, 3),
        "cpu_ratio": round(c_ref / c_fill, 2),
        "max_abs_diff_inside_um": float(np.abs(fill[inside] - ref[inside]).max()),
        "inside_fraction": round(float(inside.mean()), 4),
        "finite_outside": bool(np.isfinite(fill).all()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=31)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="also write results here")
    args = parser.parse_args(argv)
    rows = [
        run_case(n, args.seed, args.repeats, integer)
        for integer in (False, True)
        for n in (300, 1000)
    ]
    print(
        f"global_fill vs LinearNDInterpolator, {WIDTH}x{HEIGHT}, seed {args.seed}, "
        f"median of {args.repeats} runs; {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}"
    )
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(
        "| contacts | positions | global_fill ms | LinearND ms | ratio "
        "| CPU ms fill / LinearND | CPU ratio | max abs diff in hull (µm) |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['contacts']} | {r['positions']} | {r['global_fill_ms']:.2f} | "
            f"{r['linearnd_ms']:.2f} | {r['ratio']:.1f}x | "
            f"{r['global_fill_cpu_ms']:.2f} / {r['linearnd_cpu_ms']:.2f} | "
            f"{r['cpu_ratio']:.1f}x | {r['max_abs_diff_inside_um']:.1e} |"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
