"""Held-out MAE of the delaunay and edge-aware fills on development scenes, and the time of the
edge-aware fill at 640×480 with 300 contacts.

Development scenes only: a frozen test set is refused (celldepth.training.tuning.scenes.open_dev)
and the choice reads contacts alone. Scene j's contacts are split as every tuning sweep splits
them (celldepth.training.data.split.heldout_scenes: 30 % held out, ``default_rng(j)``); the first
COUNT of the rest (``input_subset``) are the input, validated as the engine validates a request
(celldepth.core.contacts.validate). Per count it prints the mean over scenes of the held-out MAE
(µm) of each fill and their ratio. ``--sweep`` varies each parameter of
celldepth.core.edge_fill.PARAMS one at a time around its value and prints the same means: the
parameters are the ones with the lowest mean of the two counts' held-out MAE (``grid_px``: the
finest spacing within celldepth.core.edge_fill.MAX_NODES at 640×480, so only coarser ones are
tried).
``--dense`` adds, as a diagnostic only (no choice reads it), the MAE against ``depth/`` over all
pixels and over pixels taller than 0.3 µm. Last, the median wall time of each fill over
``--repeats`` calls, cycling over the first dev scenes of 640×480 with 300 given contacts.

    python benchmarks/edge_fill.py DEV_DIR [--counts 50 300] [--scenes 16] [--sweep] [--dense]
        [--repeats 21] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from celldepth.bench.common import loadavg, machine, time_ms
from celldepth.core import baselines, contacts, edge_fill, metrics
from celldepth.core.dataset import DEFAULT_PIXEL_SIZE_UM
from celldepth.training.data.split import input_subset
from celldepth.training.tuning.scenes import dev_scenes, open_dev

TALL_UM = 0.3  # the dense diagnostic's "cell" pixels: true height above this
TIMING_SHAPE, TIMING_COUNT = (480, 640), 300
SWEEP: dict[str, tuple[float, ...]] = {
    "grid_px": (5, 6),
    "edge_sigma_px": (1.5, 3.0),
    "edge_scale": (0.06, 0.11),
    "floor": (1e-5, 1e-3),
    "membrane": (0.25, 2.25),
    "bending": (0.05, 0.5),
}

Scene = dict[str, Any]
FillFn = Callable[[np.ndarray, tuple[int, int], np.ndarray], np.ndarray]


def load_scenes(data: Path, counts: list[int], scenes: int, dense: bool) -> list[Scene]:
    """Per dev scene: image, held-out contacts, the validated input per count (and, with
    ``dense``, the true height for the diagnostic)."""
    ds = open_dev(data, "benchmarks/edge_fill.py")
    names = ds.names[:scenes]
    out = []
    for name, (image, held, rest) in zip(
        names, dev_scenes(ds, names, scenes, "scenes", quiet=True), strict=True
    ):
        shape = (int(image.shape[0]), int(image.shape[1]))
        given = {c: contacts.validate(input_subset(rest, c), shape).points for c in counts}
        scene = {"image": image, "held": held, "given": given, "shape": shape}
        scene["depth"] = ds.depth(name) if dense else None
        out.append(scene)
    return out


def fills(params: edge_fill.EdgeFillParams | None = None) -> dict[str, FillFn]:
    """delaunay and edge-aware as the registry serves them (``params``: edge-aware's instead)."""

    def registry(method: str) -> FillFn:  # neither fill reads the pixel size
        return lambda pts, shape, image: baselines.fill(
            method, pts, shape, image, pixel_size_um=DEFAULT_PIXEL_SIZE_UM
        )

    if params is None:
        return {"delaunay": registry("delaunay"), "edge-aware": registry("edge-aware")}
    return {"edge-aware": lambda pts, shape, image: edge_fill.fill(pts, shape, image, params)}


def score(scenes: list[Scene], counts: list[int], methods: dict[str, FillFn]) -> dict[str, Any]:
    """{count: {method: {heldout_mae, [dense_mae, dense_mae_tall]}}}: means over scenes (µm)."""
    out: dict[str, Any] = {}
    for count in counts:
        rows: dict[str, dict[str, list[float]]] = {m: {} for m in methods}
        for sc in scenes:
            for method, fn in methods.items():
                pred = fn(sc["given"][count], sc["shape"], sc["image"])
                row = rows[method]
                row.setdefault("heldout_mae", []).append(
                    metrics.heldout_metrics(pred, sc["held"])["mae"]
                )
                if sc["depth"] is not None:
                    err = np.abs(pred - sc["depth"])
                    row.setdefault("dense_mae", []).append(float(err.mean()))
                    tall = sc["depth"] > TALL_UM
                    row.setdefault("dense_mae_tall", []).append(float(err[tall].mean()))
        out[str(count)] = {
            m: {k: round(float(np.mean(v)), 4) for k, v in r.items()} for m, r in rows.items()
        }
    return out


def with_ratios(table: dict[str, Any]) -> dict[str, Any]:
    """Adds edge-aware / delaunay for every metric of each count."""
    for row in table.values():
        edge, base = row["edge-aware"], row["delaunay"]
        row["edge_aware_vs_delaunay"] = {k: round(edge[k] / base[k], 3) for k in edge}
    return table


def sweep(scenes: list[Scene], counts: list[int]) -> list[dict[str, Any]]:
    """Held-out means of PARAMS and of each one-parameter variation (module doc)."""
    variants = [("chosen", edge_fill.PARAMS)]
    for name, values in SWEEP.items():
        for value in values:
            current = dataclasses.asdict(edge_fill.PARAMS)[name]
            typed = type(current)(value)
            params = dataclasses.replace(edge_fill.PARAMS, **{name: typed})
            variants.append((f"{name}={typed:g}", params))
    out = []
    for label, params in variants:
        table = score(scenes, counts, fills(params))
        held = {c: table[c]["edge-aware"]["heldout_mae"] for c in table}
        out.append(
            {"variant": label, "heldout_mae": held, "mean": round(np.mean([*held.values()]), 4)}
        )
        print(
            f"  {label:<22} "
            + "  ".join(f"{c}: {v:.4f}" for c, v in held.items())
            + f"  mean {out[-1]['mean']:.4f}",
            flush=True,
        )
    best = min(out, key=lambda r: r["mean"])
    print(f"  lowest mean: {best['variant']}")
    return out


def timing(scenes: list[Scene], repeats: int) -> dict[str, Any]:
    """Wall-time stats (ms) of each fill, cycling over up to 4 dev scenes of TIMING_SHAPE with
    TIMING_COUNT given contacts (the stats of celldepth.bench.common.time_ms)."""
    pool = [s for s in scenes if s["shape"] == TIMING_SHAPE and TIMING_COUNT in s["given"]][:4]
    if not pool:
        return {}
    out = {}
    for method, fn in fills().items():
        turn = iter(range(10**9))

        def call(fn: FillFn = fn, turn: Any = turn) -> object:
            sc = pool[next(turn) % len(pool)]
            return fn(sc["given"][TIMING_COUNT], sc["shape"], sc["image"])

        out[method] = time_ms(call, repeats)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("data", type=Path, help="development dataset folder (never a test set)")
    p.add_argument("--counts", type=int, nargs="+", default=[50, 300])
    p.add_argument("--scenes", type=int, default=16)
    p.add_argument("--sweep", action="store_true", help="vary each parameter one at a time")
    p.add_argument("--dense", action="store_true", help="diagnostic MAE against depth/")
    p.add_argument("--repeats", type=int, default=21, help="timed calls per fill")
    p.add_argument("--json", type=Path, help="also write the results here")
    args = p.parse_args(argv)
    load_before = loadavg()
    scenes = load_scenes(args.data, args.counts, args.scenes, args.dense)
    result: dict[str, Any] = {
        "data": args.data.name,
        "scenes": len(scenes),
        "params": dataclasses.asdict(edge_fill.PARAMS),
        "load_average_before": load_before,
    }
    result["mae_um"] = with_ratios(score(scenes, args.counts, fills()))
    print_table(result["mae_um"])
    if args.sweep:
        print("sweep (held-out MAE µm of edge-aware, one parameter varied):")
        result["sweep"] = sweep(scenes, args.counts)
    result["time_ms"] = timing(scenes, args.repeats)
    result["machine"] = machine()
    for method, t in result["time_ms"].items():
        where = f"{TIMING_SHAPE[1]}x{TIMING_SHAPE[0]}, {TIMING_COUNT} contacts, {t['n']} calls"
        print(f"{method}: median {t['median']:.1f} ms (cpu {t['cpu_median']:.1f} ms) at {where}")
    after = " ".join(map(str, loadavg()))
    print(f"load average before: {' '.join(map(str, load_before))}, after: {after}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return 0


def print_table(table: dict[str, Any]) -> None:
    keys = list(next(iter(table.values()))["delaunay"])
    print("| contacts | metric (µm) | delaunay | edge-aware | edge-aware / delaunay |")
    print("|---:|---|---:|---:|---:|")
    for count, row in table.items():
        for k in keys:
            cells = [row["delaunay"][k], row["edge-aware"][k], row["edge_aware_vs_delaunay"][k]]
            print(f"| {count} | {k} | {cells[0]:.4f} | {cells[1]:.4f} | {cells[2]:.3f} |")


if __name__ == "__main__":
    raise SystemExit(main())
