"""How well each answer's self-check tells its own error, on the frozen test sets.

Per set, scene and contact count, a seeded random subset of the scene's contacts is the input
(celldepth.training.data.split.choose_inputs, rng [seed, scene, count], as
``celldepth-train evaluate`` draws it) and three answers are made by the engine
(celldepth.engine.Engine.complete, the server's code path, the model given by ``--model``):

- the default answer (``method=auto`` with the self-check),
- ``method=network`` and ``method=delaunay`` without one (``folds=0``: the maps as before),

and scored against the dense truth ``depth/``. Printed and written per set and count:

- ``ratio``: the mean over scenes of heldout_mae_um / dense MAE of the default answer, and
  ``spearman`` of heldout_mae_um against the dense MAE over scenes;
- ``coverage_50`` / ``coverage_90``: the share of pixels whose error lies in the answer's ±σ·ln 2
  / ±σ·ln 10 interval (σ rescaled by the self-check), beside ``*_before`` (σ of the folds=0
  network answer, the static calibration); scenes whose answer has no σ are left out;
- ``auto_mae`` beside ``network_mae`` and ``delaunay_mae`` (means over scenes) and
  ``auto_vs_best`` = auto_mae / min(network_mae, delaunay_mae); ``chosen``: auto's choices;
- ``held_px`` / ``pixel_px``: the mean distance of a held-out contact to its map's nearest
  contact and of a pixel to its nearest contact (celldepth.core.folds, on the request's grid);
  ``block_px``: the block sides the splitter used.

``--powers P …`` also prints the mean ratio the held-out MAE would have with other distance
powers P (celldepth.core.selfcheck.DISTANCE_POWER; choose it on development sets, never on
these); ``--exact N`` also scores the network's folds with one pass per fold on the first N
scenes of each set (what the mosaic of celldepth.core.fold_mosaic approximates) and prints both
held-out MAEs; ``--costs`` prints the CPU cost of each classical fill and of one network pass on a
640×480 frame with 300 contacts (the costs celldepth.engine_selfcheck.FOLD_COSTLY names).

    python benchmarks/self_check.py [--model M.onnx] [--sets data/test/*] [--counts 50 300]
        [--max-scenes 20] [--seed 0] [--exact 0] [--costs]
        [--out benchmarks/results/self_check.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from celldepth.bench.common import synthetic_frame
from celldepth.core import baselines, contacts, folds, metrics, selfcheck
from celldepth.core.dataset import Dataset
from celldepth.engine import CompleteRequest, CompleteResult, Engine
from celldepth.settings import BUNDLED_MODEL, Settings
from celldepth.training.data.split import choose_inputs

LEVELS = (0.5, 0.9)


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=BUNDLED_MODEL)
    p.add_argument("--sets", nargs="*", type=Path, default=sorted(Path("data/test").glob("*")))
    p.add_argument("--counts", nargs="*", type=int, default=[50, 300])
    p.add_argument("--max-scenes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--exact", type=int, default=0, help="scenes per set with one pass per fold")
    p.add_argument("--costs", action="store_true", help="print the fills' and a pass's cost")
    p.add_argument(
        "--powers",
        nargs="*",
        type=float,
        default=[],
        help="also the ratio with these distance powers P (to choose P on development sets)",
    )
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/self_check.json"))
    return p.parse_args(argv)


def coverage(result: CompleteResult, truth: np.ndarray) -> dict[str, float] | None:
    """Pixel share inside the Laplace ±σ·ln(1/(1−p)) interval at each level (None without σ)."""
    if result.uncertainty is None:
        return None
    err = np.abs(result.depth - truth)
    return {f"{p:g}": float(np.mean(err <= result.uncertainty * -math.log(1 - p))) for p in LEVELS}


def answer(
    engine: Engine,
    image: bytes,
    points: np.ndarray,
    px: float,
    method: str | None = None,
    folds: int | None = None,
) -> CompleteResult:
    """The engine's answer (None: the server's defaults, method auto with 5 folds)."""
    req = CompleteRequest(image, points, px, method, "bench", None, folds)
    return engine.complete(req, engine.model)


def distances(
    points: np.ndarray, shape: tuple[int, int], powers: list[float]
) -> tuple[float, float, int, dict[str, float]]:
    """(mean held-out distance px, mean pixel distance px, block side px, the distance factor
    mean(d_pix^P) / mean(d_i^P) per P of ``powers``) of the request's folds, cut as the engine
    cuts them at the model's pixel size (the same grid here unless the set's pixel size
    differs: 40x-sim2)."""
    cset = contacts.validate(points, shape)
    _, dist = folds.nearest_contact(cset.points, shape)
    seed = folds.request_seed(cset.points, shape)
    split = folds.split(cset.points, dist, selfcheck.DEFAULT_FOLDS, seed)
    held = split.held_distance_px
    factors = {f"{p:g}": float(np.mean(dist**p) / np.mean(held**p)) for p in powers}
    return float(held.mean()), split.pixel_distance_px, split.block_px, factors


def exact_network(engine: Engine, image: np.ndarray, points: np.ndarray, px: float) -> float:
    """The network's held-out MAE with one full pass per fold (the folds the engine cuts at the
    model's pixel size equal the request's here: the sets run at 0.293 µm/px)."""
    predictor = engine.model.predictor
    assert predictor is not None
    cset = contacts.validate(points, image.shape[:2])
    pts = cset.points
    shape = (int(image.shape[0]), int(image.shape[1]))
    _, dist = folds.nearest_contact(pts, shape)
    split = folds.split(pts, dist, selfcheck.DEFAULT_FOLDS, folds.request_seed(pts, shape))
    residual = np.empty(len(pts))
    for f in range(split.k):
        held = split.held(f)
        kept = contacts.ContactSet(pts[~held], ["unknown"] * int((~held).sum()))
        depth = predictor.predict(image, kept, px)
        residual[held] = metrics.sample_bilinear(depth, pts[held, :2]) - pts[held, 2]
    return selfcheck.heldout_mae(residual, split.held_distance_px, selfcheck.pixel_moment(dist))


def card_px(engine: Engine) -> float:
    return engine.model.pixel_size_um


def score_set(engine: Engine, folder: Path, args: argparse.Namespace) -> dict[str, Any]:
    ds = Dataset(folder)
    px = float(ds.meta.pixel_size_um)
    names = ds.names[: args.max_scenes]
    out: dict[str, Any] = {}
    for count in args.counts:
        rows = []
        for i, name in enumerate(names):
            truth = ds.depth(name)
            if truth is None:
                raise SystemExit(f"{folder}: scene {name} has no depth/ to score against")
            raw = (folder / "images").glob(f"{name}.*")
            image_bytes = next(iter(raw)).read_bytes()
            points = np.asarray(ds.contacts(name).points, np.float64)
            given, _ = choose_inputs(points, count, np.random.default_rng([args.seed, i, count]))
            auto = answer(engine, image_bytes, given, px)
            net = answer(engine, image_bytes, given, px, method="network", folds=0)
            dl = answer(engine, image_bytes, given, px, method="delaunay", folds=0)
            held, pix, block, factors = distances(given, truth.shape, args.powers)
            raw_mae = auto.self_check.raw_mae_um
            row = {
                "scene": name,
                "method": auto.method,
                "heldout": auto.heldout_mae_um,
                "auto_mae": float(np.abs(auto.depth - truth).mean()),
                "network_mae": float(np.abs(net.depth - truth).mean()),
                "delaunay_mae": float(np.abs(dl.depth - truth).mean()),
                "coverage": coverage(auto, truth),
                "coverage_before": coverage(net, truth),
                "held_px": held,
                "pixel_px": pix,
                "block_px": block,
                "ratio_by_power": {
                    p: raw_mae * f / float(np.abs(auto.depth - truth).mean())
                    for p, f in factors.items()
                    if raw_mae is not None
                },
            }
            same_grid = card_px(engine) == px
            if i < args.exact and same_grid and "network" in auto.self_check.candidates:
                row["mosaic_network"] = auto.self_check.candidates["network"]
                row["exact_network"] = exact_network(engine, ds.image(name), given, px)
            rows.append(row)
        out[str(count)] = summarize(rows)
        print(f"{folder.name} {count}: {json.dumps(out[str(count)]['summary'])}", flush=True)
    return out


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    measured = [r for r in rows if r["heldout"] is not None]
    ratio = [r["heldout"] / r["auto_mae"] for r in measured]
    held, dense = [r["heldout"] for r in measured], [r["auto_mae"] for r in measured]
    rho = float(stats.spearmanr(held, dense)[0]) if len(measured) > 2 else None
    summary: dict[str, Any] = {"scenes": len(rows), "measured": len(measured)}
    summary["ratio"] = _mean(ratio)
    summary["ratio_min_max"] = [min(ratio), max(ratio)] if ratio else None
    summary["spearman"] = rho
    for key in ("coverage", "coverage_before"):
        for p in LEVELS:
            vals = [r[key][f"{p:g}"] for r in rows if r[key] is not None]
            summary[f"{key}_{round(100 * p)}"] = _mean(vals)
    for key in ("auto_mae", "network_mae", "delaunay_mae", "held_px", "pixel_px"):
        summary[key] = _mean([r[key] for r in rows])
    best = min(summary["network_mae"], summary["delaunay_mae"])
    summary["auto_vs_best"] = summary["auto_mae"] / best
    methods = sorted({r["method"] for r in rows})
    summary["chosen"] = {m: sum(r["method"] == m for r in rows) for m in methods}
    summary["block_px"] = sorted({r["block_px"] for r in rows})
    for p in rows[0]["ratio_by_power"] if rows else []:
        by_p = [r["ratio_by_power"][p] for r in rows if p in r["ratio_by_power"]]
        summary[f"ratio_P{p}"] = _mean(by_p)
    exact = [r for r in rows if "exact_network" in r]
    if exact:
        ratios = [r["mosaic_network"] / r["exact_network"] for r in exact]
        summary["mosaic_vs_exact"] = _mean(ratios)
    return {"summary": summary, "scenes": rows}


def costs(engine: Engine, runs: int = 5) -> dict[str, float]:
    """Median CPU ms of each fill and of one network pass, 640×480, 300 contacts."""
    frame = synthetic_frame(300, 0)
    shape = frame.image.shape
    out = {}

    def fill(name: str) -> Any:
        return lambda: baselines.fill(name, frame.points, shape, frame.image, pixel_size_um=0.293)

    fns = {name: fill(name) for name in baselines.FILLS}
    predictor = engine.model.predictor
    if predictor is not None:
        cset = contacts.validate(frame.points, shape)
        fns["network pass"] = lambda: predictor.predict(frame.image, cset, 0.293, tta="none")
    for name, fn in fns.items():
        fn()
        times = []
        for _ in range(runs):
            t0 = time.process_time()
            fn()
            times.append((time.process_time() - t0) * 1000.0)
        out[name] = round(float(np.median(times)), 2)
    return out


def shown(path: Path) -> str:
    """``path`` relative to the working folder when inside it (results name no machine)."""
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    engine = Engine(Settings(model=args.model, threads=1, workers=1, queue_size=1))
    engine.load()
    engine.warm_up()
    card = engine.model.card
    res: dict[str, Any] = {
        "model": {"path": shown(args.model), **engine.model.ref()},
        "config": {k: shown(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "arguments": {
            k: v if isinstance(v, int | float | bool) else str(v) for k, v in vars(args).items()
        },
        "tta": card.tta if card else "none",
    }
    if args.costs:
        res["costs_cpu_ms"] = costs(engine)
        print(json.dumps(res["costs_cpu_ms"]))
    res["sets"] = {}
    for folder in args.sets:
        if (folder / "dataset.json").is_file():
            res["sets"][folder.name] = score_set(engine, folder, args)
    engine.shutdown(1.0)
    res["config"]["sets"] = [shown(s) for s in args.sets]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
