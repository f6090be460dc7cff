"""Benchmark global_fill against scipy's LinearNDInterpolator over a 640×480 grid.

For 300 and 1000 seeded random contacts (float positions and, separately, integer pixel
positions as a planner produces them), over several point sets each, prints the median time
of each, the speed ratio (wall and process CPU time), how many sets took the compiled path,
and the largest absolute difference on pixels inside the convex hull, away from exact ties.

Exact ties: integer positions put four or more contacts on one circle now and then; there the
Delaunay triangulation is not unique, global_fill breaks the tie by a fixed rule
(celldepth.core.delaunay_jit) and LinearNDInterpolator by qhull's processing order. The table
gives the share of hull pixels in tied triangles, the largest difference there, and, for
scale, how much LinearND differs from itself when the same contacts come in another order.

    python benchmarks/bench_global_fill.py [--repeats 31] [--sets 5] [--seed 0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.interpolate import LinearNDInterpolator

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from celldepth.bench.common import loadavg
from celldepth.core.augment import global_fill
from celldepth.core.delaunay_jit import tied_triangles, triangulate

HEIGHT, WIDTH = 480, 640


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


def _tie_mask(points: np.ndarray, simplices: np.ndarray | None) -> np.ndarray:
    """(H, W) bool: pixels inside triangles of global_fill's compiled triangulation
    ``simplices`` (None: it declined) that touch an exact tie (where another Delaunay
    triangulation, e.g. qhull's, may differ)."""
    from matplotlib.tri import Triangulation

    if simplices is None:
        return np.zeros((HEIGHT, WIDTH), dtype=bool)
    tied = tied_triangles(points[:, :2], simplices)
    tri = Triangulation(points[:, 0], points[:, 1], simplices)
    ys, xs = np.mgrid[0:HEIGHT, 0:WIDTH]
    which = np.asarray(tri.get_trifinder()(xs.astype(np.float64), ys.astype(np.float64)))
    return (which >= 0) & tied[np.maximum(which, 0)]


def run_case(
    n: int, seed: int, repeats: int, integer: bool, sets: int = 5
) -> dict[str, float | int | str]:
    """Time and compare one case over ``sets`` seeded point sets; returns the printed numbers.

    Per set, fill and reference runs alternate (so machine load hits both alike); medians
    are over all runs of all sets.
    """
    ys, xs = np.mgrid[0:HEIGHT, 0:WIDTH]
    grid = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)
    wall: dict[str, list[float]] = {"fill": [], "ref": []}
    cpu: dict[str, list[float]] = {"fill": [], "ref": []}
    worst, worst_tied, self_diff = 0.0, 0.0, 0.0
    inside_frac: list[float] = []
    tied_frac: list[float] = []
    finite, paths = True, []
    for k in range(sets):
        rng = np.random.default_rng([seed, k])
        points = _contacts(n, rng, integer)
        fill = global_fill(points, (HEIGHT, WIDTH))
        ref = _reference(points, grid)
        inside = np.isfinite(ref)
        found = triangulate(np.ascontiguousarray(points[:, :2]))  # the compiled path's
        tied = _tie_mask(points, None if found is None else found[0]) & inside
        diff = np.abs(fill - ref)
        worst = max(worst, float(diff[inside & ~tied].max()))
        if tied.any():
            worst_tied = max(worst_tied, float(diff[tied].max()))
        shuffled = _reference(points[rng.permutation(n)], grid)
        self_diff = max(self_diff, float(np.abs(shuffled - ref)[inside].max()))
        tied_frac.append(float(tied.sum() / inside.sum()))
        inside_frac.append(float(inside.mean()))
        finite &= bool(np.isfinite(fill).all())
        paths.append("qhull" if found is None else "compiled")
        for i in range(repeats):
            for key in ("fill", "ref"):
                if key == "ref" and i % 3:
                    continue  # the reference is ~15x slower: a third of the repeats
                w0, c0 = time.perf_counter(), time.process_time()
                if key == "fill":
                    global_fill(points, (HEIGHT, WIDTH))
                else:
                    _reference(points, grid)
                wall[key].append(time.perf_counter() - w0)
                cpu[key].append(time.process_time() - c0)
    t_fill, t_ref = (1e3 * statistics.median(wall[k]) for k in ("fill", "ref"))
    c_fill, c_ref = (1e3 * statistics.median(cpu[k]) for k in ("fill", "ref"))
    return {
        "contacts": n,
        "positions": "integer" if integer else "float",
        "point_sets": sets,
        "compiled_path_sets": paths.count("compiled"),
        "global_fill_ms": round(t_fill, 3),
        "linearnd_ms": round(t_ref, 3),
        "ratio": round(t_ref / t_fill, 2),
        "global_fill_cpu_ms": round(c_fill, 3),
        "linearnd_cpu_ms": round(c_ref, 3),
        "cpu_ratio": round(c_ref / c_fill, 2),
        "max_abs_diff_inside_um": worst,
        "tied_pixel_fraction": round(float(np.mean(tied_frac)), 5),
        "max_abs_diff_tied_um": worst_tied,
        "linearnd_reordered_max_diff_um": self_diff,
        "inside_fraction": round(float(np.mean(inside_frac)), 4),
        "finite_outside": finite,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=31)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sets", type=int, default=5, help="seeded point sets per case")
    parser.add_argument("--json", type=Path, default=None, help="also write results here")
    args = parser.parse_args(argv)
    rows = [
        run_case(n, args.seed, args.repeats, integer, args.sets)
        for integer in (False, True)
        for n in (300, 1000)
    ]
    print(
        f"global_fill vs LinearNDInterpolator, {WIDTH}x{HEIGHT}, seed {args.seed}, "
        f"{args.sets} point sets x {args.repeats} runs; "
        f"{platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}"
    )
    print(f"load average before: {' '.join(f'{v:.2f}' for v in loadavg())}")
    print(
        "| contacts | positions | compiled path | global_fill ms | LinearND ms | ratio "
        "| CPU ms fill / LinearND | CPU ratio | max abs diff in hull, off ties (µm) "
        "| tied pixels | max diff on ties | LinearND vs reordered LinearND |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['contacts']} | {r['positions']} | "
            f"{r['compiled_path_sets']}/{r['point_sets']} sets | {r['global_fill_ms']:.2f} | "
            f"{r['linearnd_ms']:.2f} | {r['ratio']:.1f}x | "
            f"{r['global_fill_cpu_ms']:.2f} / {r['linearnd_cpu_ms']:.2f} | "
            f"{r['cpu_ratio']:.1f}x | {r['max_abs_diff_inside_um']:.1e} | "
            f"{100 * float(r['tied_pixel_fraction']):.2f} % | {r['max_abs_diff_tied_um']:.2f} | "
            f"{r['linearnd_reordered_max_diff_um']:.2f} |"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
