"""`celldepth-train evaluate`: Table I / II and the classical baselines on any dataset.

For every scene and every count in ``--counts`` a seeded random subset of the scene's contacts
is the input (training.data.split.choose_inputs, capped by availability) and the rest are held
out. The input is validated as the engine validates a request (service.core.contacts.validate:
duplicates merged). Each method — the ONNX network (run by the engine's own pipeline,
service.runtime.predictor.Predictor: rescale, network inputs, test-time ensemble, correction,
resample back), any ``--ablation`` models and the classical fills — is scored (a) against
dense ``depth/`` where present (metrics.depth_metrics, averaged over images) and (b) at the
held-out contacts (metrics.heldout_metrics, averaged over images that have any). Writes
evaluation.md, evaluation.json and evaluation.png into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from service.core import baselines, contacts, metrics
from service.runtime.predictor import Predictor
from training.config import name_value_pairs
from training.data.split import choose_inputs

BASELINES = ("nearest", "bilinear", "delaunay", "ellipse")
DEPTH_KEYS = ("mae", "rmse", "imae", "irmse")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", required=True, help="ONNX model (e.g. service/models/…onnx)")
    p.add_argument("--data", required=True, help="main evaluation dataset folder")
    p.add_argument(
        "--data-ood",
        nargs="*",
        default=[],
        metavar="NAME=DIR",
        help="further datasets reported in their own tables",
    )
    p.add_argument("--counts", nargs="+", type=int, default=[50, 150, 300])
    p.add_argument(
        "--ablation",
        nargs="*",
        default=[],
        metavar="NAME=MODEL.onnx",
        help="Table II: further models, scored on --data",
    )
    p.add_argument("--methods", nargs="*", default=list(BASELINES), help="classical baselines")
    p.add_argument("--out", required=True, help="report folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-scenes", type=int, help="use only the first N scenes of each set")
    p.add_argument("--threads", type=int, default=0, help="ONNX Runtime intra-op threads")
    p.add_argument(
        "--card",
        action="store_true",
        help="also write the model card MODEL.json + MODEL.md beside --model",
    )
    p.add_argument(
        "--train-data", nargs="*", default=[], help="training dataset folder(s), for the model card"
    )
    p.add_argument("--card-notes", help="markdown file of notes/limitations for the model card")
    p.add_argument(
        "--card-command",
        nargs="*",
        default=[],
        metavar="STEP=COMMAND",
        help="commands to reproduce, recorded in the model card",
    )


def score_scene(
    preds: dict[str, np.ndarray], gt: np.ndarray | None, held: np.ndarray
) -> dict[str, dict[str, float]]:
    """Per method: depth metrics vs ``gt`` (if any) and held-out metrics (if any held out)."""
    out: dict[str, dict[str, float]] = {}
    for method, pred in preds.items():
        row: dict[str, float] = {}
        if gt is not None:
            row.update({k: float(v) for k, v in metrics.depth_metrics(pred, gt).items()})
        if len(held):
            hm = metrics.heldout_metrics(pred, held)
            row.update({"heldout_mae": float(hm["mae"]), "heldout_rmse": float(hm["rmse"])})
        out[method] = row
    return out


def evaluate_dataset(
    models: dict[str, Predictor],
    data: str,
    counts: list[int],
    methods: list[str],
    seed: int,
    max_scenes: int | None,
    keep_examples: int = 2,
) -> dict[str, Any]:
    """Scores of every method at every count on one dataset, plus example maps for the figure."""
    from service.core.dataset import Dataset

    ds = Dataset(data)
    names = ds.names[:max_scenes] if max_scenes else ds.names
    px = float(ds.meta.pixel_size_um)
    scores: dict[int, dict[str, list[dict[str, float]]]] = {c: {} for c in counts}
    examples: list[dict[str, Any]] = []
    times: dict[str, list[float]] = {}
    for i, name in enumerate(tqdm(names, desc=Path(data).name, leave=False)):
        image, points = ds.image(name), np.asarray(ds.contacts(name).points, np.float64)
        gt = ds.depth(name)
        for count in counts:
            given, held = choose_inputs(points, count, np.random.default_rng([seed, i, count]))
            cset = contacts.validate(given, points_shape(image))
            preds: dict[str, np.ndarray] = {}
            for label, model in models.items():
                t0 = time.perf_counter()
                preds[label] = model.predict(image, cset, px)
                times.setdefault(label, []).append(time.perf_counter() - t0)
            for method in methods:
                preds[method] = baselines.fill(method, cset.points, points_shape(image), image)
            for method, row in score_scene(preds, gt, held).items():
                scores[count].setdefault(method, []).append(row)
            if len(examples) < keep_examples and count == max(counts) and gt is not None:
                examples.append(
                    {"name": name, "image": image, "gt": gt, "points": cset.points, "preds": preds}
                )
    return {
        "scores": scores,
        "examples": examples,
        "n_scenes": len(names),
        "pixel_size_um": px,
        "seconds_per_image": {k: float(np.median(v)) for k, v in times.items()},
    }


def points_shape(image: np.ndarray) -> tuple[int, int]:
    return int(image.shape[0]), int(image.shape[1])


def summarize(scores: dict[int, dict[str, list[dict[str, float]]]]) -> list[dict[str, Any]]:
    """Mean over images of each metric per (count, method); ratio of MAE to delaunay's."""
    rows: list[dict[str, Any]] = []
    for count, by_method in scores.items():
        base = _mean([r.get("mae") for r in by_method.get("delaunay", [])])
        base_h = _mean([r.get("heldout_mae") for r in by_method.get("delaunay", [])])
        for method, per_image in by_method.items():
            row: dict[str, Any] = {"count": count, "method": method, "images": len(per_image)}
            for key in (*DEPTH_KEYS, "heldout_mae", "heldout_rmse"):
                row[key] = _mean([r.get(key) for r in per_image])
            row["mae_vs_delaunay"] = _ratio(row["mae"], base)
            row["heldout_vs_delaunay"] = _ratio(row["heldout_mae"], base_h)
            rows.append(row)
    return rows


def _mean(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(vals)) if vals else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b


def _fmt(v: float | None, digits: int = 3) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def table_md(rows: list[dict[str, Any]], order: list[str]) -> str:
    """Table I layout: per count, one line per method (µm; iMAE/iRMSE in 1/µm)."""
    head = (
        "| contacts | method | MAE µm | RMSE µm | iMAE 1/µm | iRMSE 1/µm | × delaunay MAE "
        "| held-out MAE µm | held-out RMSE µm |\n|---|---|---|---|---|---|---|---|---|\n"
    )
    rank = {m: i for i, m in enumerate(order)}
    lines = []
    for r in sorted(rows, key=lambda r: (-r["count"], rank.get(r["method"], 99))):
        lines.append(
            f"| {r['count']} | {r['method']} | {_fmt(r['mae'])} | {_fmt(r['rmse'])} | "
            f"{_fmt(r['imae'])} | {_fmt(r['irmse'])} | {_fmt(r['mae_vs_delaunay'], 2)} | "
            f"{_fmt(r['heldout_mae'])} | {_fmt(r['heldout_rmse'])} |"
        )
    return head + "\n".join(lines) + "\n"


def report_md(report: dict[str, Any], order: list[str]) -> str:
    """The whole markdown report: one Table I per dataset, Table II if ablations were given."""
    parts = [
        f"# Evaluation of `{report['model']['path']}`\n",
        f"sha256 `{report['model']['sha256']}`; seed {report['seed']}; counts "
        f"{report['counts']}. Command: `{report['command']}`\n",
        "MAE/RMSE in µm against dense ground truth, averaged over images; iMAE/iRMSE in "
        "1/µm where the true height ≥ metrics.INVERSE_FLOOR_UM; held-out = the scene's "
        "contacts not given as input (absent when all were given).\n",
    ]
    for name, ds in report["datasets"].items():
        parts.append(
            f"## {name} ({ds['n_scenes']} scenes, {ds['pixel_size_um']} µm/px, `{ds['path']}`)\n"
        )
        parts.append(table_md(ds["rows"], order))
        secs = ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in ds["seconds_per_image"].items())
        parts.append(
            f"\nMedian network time per image (the engine's pipeline, rescale to restore): {secs}\n"
        )
    if report.get("ablation_rows"):
        parts.append("## Table II: ablation\n")
        parts.append(table_md(report["ablation_rows"], order))
    return "\n".join(parts)


def run(args: argparse.Namespace) -> int:
    from training.eval import plots

    models = {"network": Predictor.open(args.model, args.threads)}
    meta = models["network"].metadata()
    ablations = name_value_pairs(args.ablation, "--ablation")
    datasets = [("main", args.data), *name_value_pairs(args.data_ood, "--data-ood")]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {
        "model": {
            "path": str(args.model),
            "sha256": models["network"].card.sha256,
            "meta": {
                k: v
                for k, v in meta.items()
                if k in ("name", "version", "pixel_size_um", "tip_diameter_um")
            },
        },
        "counts": args.counts,
        "seed": args.seed,
        "datasets": {},
        "command": "celldepth-train evaluate " + " ".join(_argv_of(args)),
    }
    order = ["network", *(n for n, _ in ablations), *args.methods]
    figure_examples: list[dict[str, Any]] = []
    for name, path in datasets:
        use = dict(models)
        if name == "main":
            use.update({n: Predictor.open(p, args.threads) for n, p in ablations})
        res = evaluate_dataset(use, path, args.counts, args.methods, args.seed, args.max_scenes)
        rows = summarize(res["scores"])
        report["datasets"][name] = {
            "path": str(path),
            "n_scenes": res["n_scenes"],
            "pixel_size_um": res["pixel_size_um"],
            "rows": rows,
            "seconds_per_image": res["seconds_per_image"],
        }
        if name == "main":
            keep = {"network", "delaunay", *(n for n, _ in ablations)}
            report["ablation_rows"] = [r for r in rows if r["method"] in keep] if ablations else []
            figure_examples = res["examples"]
    (out / "evaluation.json").write_text(json.dumps(report, indent=1))
    (out / "evaluation.md").write_text(report_md(report, order))
    plots.plot_comparison(figure_examples, ["network", *args.methods], out / "evaluation.png")
    if args.card:
        from training.eval.card import write_from_report

        commands = dict(name_value_pairs(args.card_command, "--card-command"))
        write_from_report(args.model, out, report, meta, args.train_data, commands, args.card_notes)
    print((out / "evaluation.md").read_text())
    return 0


def _argv_of(args: argparse.Namespace) -> list[str]:
    argv = ["--model", str(args.model), "--data", str(args.data)]
    if args.data_ood:
        argv += ["--data-ood", *args.data_ood]
    if args.ablation:
        argv += ["--ablation", *args.ablation]
    argv += ["--counts", *map(str, args.counts), "--seed", str(args.seed), "--out", str(args.out)]
    if args.max_scenes:
        argv += ["--max-scenes", str(args.max_scenes)]
    return argv
