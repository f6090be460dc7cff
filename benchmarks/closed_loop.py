"""Closed-loop contact planning: MAE (µm, against the true height) as contacts are added.

Per scene of each ``--set NAME=DIR`` (simulated datasets with ``depth/``; their own contacts
are not used): the rig simulator (training/sim/contacts_sim.py: tip disc, z step, lag, noise,
failures) measures the contacts wherever a strategy says.

- ``next``: start from the ``regions`` plan of ``--start`` contacts, then take ``--step`` at a
  time where strategy next says (the served map's calibrated uncertainty, greedy with spacing
  and batch diversity; celldepth.core.planner_next), up to ``--budget``;
- ``regions`` and ``uniform``: planned for each count at once (their best use: a non-adaptive
  plan that knows the final count), measured afresh;
- with ``--ablation`` also ``next-batch-only``: next without step 0 of
  celldepth.core.planner_next (no discount around the contacts taken so far), on the same
  measurement noise as ``next``.

Test scenes are refused (celldepth.training.eval.guard.refuse_test_scenes: a frozen test set, or
a folder holding one of its scenes, recognised by content): the benchmark reads dense truth and
steers the planner's design. Every map is the service's (celldepth.runtime.predictor with
``--tta``; its residual correction), scored by dense MAE against depth/. Also the expected MAE
the answer claims (mean σ) against the true MAE: per scene the Spearman rank correlation over
the steps of ``next``, across scenes per count, and the mean ratio. Writes OUT.json, OUT.md
(table at 50/100/150/200/300) and OUT.png.

    python benchmarks/closed_loop.py --set bright-field=data/bench-bf \
        --set neuron-dic=data/bench-neuron-dic --scenes 6 --tta flip4 \
        --out benchmarks/results/closed_loop
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from celldepth.core import contacts, metrics, planner, planner_next
from celldepth.core.dataset import Dataset
from celldepth.runtime.predictor import Prediction, Predictor
from celldepth.training.eval.guard import refuse_test_scenes
from celldepth.training.eval.manifest import TestSetError
from celldepth.training.sim.contacts_sim import simulate_contacts

STRATEGIES = ("next", "regions", "uniform")
ABLATION = "next-batch-only"  # next without discounting around the contacts taken so far


def strategies(args: argparse.Namespace) -> tuple[str, ...]:
    return (*STRATEGIES, ABLATION) if args.ablation else STRATEGIES


TABLE_COUNTS = (50, 100, 150, 200, 300)


def measure(
    height: np.ndarray, xy: np.ndarray, rng: np.random.Generator, px: float, tip: float
) -> np.ndarray:
    """Simulated readings (M, 3) x, y, µm at integer targets (K, 2) (missed ones dropped)."""
    points, _ = simulate_contacts(height, xy.astype(np.float64), rng, px, tip)
    return points


def predict(model: Predictor, image: np.ndarray, points: np.ndarray, px: float) -> Prediction:
    cset = contacts.validate(points, image.shape[:2])
    return model.predict_full(image, cset, px)


def score(pred: Prediction, height: np.ndarray) -> tuple[float, float]:
    """(true dense MAE, expected MAE the answer claims), µm."""
    assert pred.expected_mae_um is not None
    return metrics.depth_metrics(pred.depth, height)["mae"], pred.expected_mae_um


def run_next(
    model: Predictor,
    image: np.ndarray,
    height: np.ndarray,
    args: argparse.Namespace,
    rng: np.random.Generator,
    px: float,
    tip: float,
    discount_taken: bool = True,
) -> dict[int, tuple[float, float]]:
    """{count: (MAE, expected MAE)} along the closed loop of strategy next."""
    spacing = planner.min_spacing_px(tip_diameter_um=tip, pixel_size_um=px)
    start = planner.plan(
        image, args.start, "regions", args.seed, tip_diameter_um=tip, pixel_size_um=px
    )
    points = measure(height, np.array([[t.x, t.y] for t in start]), rng, px, tip)
    taken = args.start
    out = {}
    while True:
        pred = predict(model, image, points, px)
        out[taken] = score(pred, height)
        if taken >= args.budget:
            return out
        k = min(args.step, args.budget - taken)
        assert pred.uncertainty is not None
        xy = planner_next.plan_next(pred.uncertainty, points, k, spacing, None, discount_taken)
        points = np.concatenate([points, measure(height, xy, rng, px, tip)])
        taken += k


def run_fixed(model, image, height, strategy, counts, args, rng, px, tip):
    """{count: (MAE, expected MAE)} of a non-adaptive strategy planned for each count."""
    out = {}
    for n in counts:
        plan = planner.plan(image, n, strategy, args.seed, tip_diameter_um=tip, pixel_size_um=px)
        points = measure(height, np.array([[t.x, t.y] for t in plan]), rng, px, tip)
        out[n] = score(predict(model, image, points, px), height)
    return out


def run_set(model: Predictor, root: str, args: argparse.Namespace) -> dict[str, Any]:
    """Per strategy {count: [MAE per scene]} and {count: [expected MAE per scene]}."""
    ds = Dataset(root)
    px, tip = float(ds.meta.pixel_size_um), float(ds.meta.tip_diameter_um)
    names = strategies(args)
    mae: dict[str, dict[int, list[float]]] = {s: {} for s in names}
    expected: dict[str, dict[int, list[float]]] = {s: {} for s in names}
    fixed_counts = sorted({args.start, *(n for n in TABLE_COUNTS if n < args.budget), args.budget})
    for i, name in enumerate(ds.names[: args.scenes]):
        image, height = ds.image(name), ds.depth(name)
        assert height is not None, f"{root}: {name} has no depth/"
        t0 = time.perf_counter()
        runs = {"next": run_next(model, image, height, args, _rng(args, i, 0), px, tip)}
        if args.ablation:
            rng = _rng(args, i, 0)  # the same measurement noise as next's
            runs[ABLATION] = run_next(model, image, height, args, rng, px, tip, False)
        for k, strategy in enumerate(("regions", "uniform"), start=1):
            rng = _rng(args, i, k)
            runs[strategy] = run_fixed(
                model, image, height, strategy, fixed_counts, args, rng, px, tip
            )
        for strategy, curve in runs.items():
            for n, (m, e) in curve.items():
                mae[strategy].setdefault(n, []).append(m)
                expected[strategy].setdefault(n, []).append(e)
        print(f"{Path(root).name} {name}: {time.perf_counter() - t0:.1f} s", flush=True)
    return {
        "data": root,
        "scenes": min(args.scenes, len(ds.names)),
        "mae": mae,
        "expected": expected,
    }


def _rng(args: argparse.Namespace, scene: int, stream: int) -> np.random.Generator:
    return np.random.default_rng([args.seed, scene, stream])


def summarize(result: dict[str, Any]) -> dict[str, Any]:
    """Means per count, Spearman of expected vs true MAE, their ratio, and the count next needs
    to reach regions' MAE at the largest count."""
    mae, exp = result["mae"], result["expected"]
    mean = {s: {n: float(np.mean(v)) for n, v in sorted(c.items())} for s, c in mae.items()}
    per_scene = []
    for j in range(result["scenes"]):
        steps = sorted(mae["next"])
        rho = spearmanr([exp["next"][n][j] for n in steps], [mae["next"][n][j] for n in steps])
        per_scene.append(float(rho.statistic))
    across = {}
    for n in sorted(set(TABLE_COUNTS) & set(mae["next"])):
        if result["scenes"] > 2:
            across[n] = float(spearmanr(exp["next"][n], mae["next"][n]).statistic)
    ratios = [
        e / m
        for s in STRATEGIES
        for n in mae.get(s, {})
        for e, m in zip(exp[s][n], mae[s][n], strict=True)
    ]
    target = mean["regions"][max(mean["regions"])]
    reach = [n for n, v in mean["next"].items() if v <= target]
    return {
        "mean_mae": mean,
        "spearman_per_scene_over_steps": per_scene,
        "spearman_per_scene_mean": float(np.mean(per_scene)),
        "spearman_across_scenes": across,
        "expected_over_true_mean": float(np.mean(ratios)),
        "regions_mae_at_budget": target,
        "next_contacts_to_reach_it": min(reach) if reach else None,
    }


def table_md(sets: dict[str, dict[str, Any]], budget: int) -> str:
    counts = [n for n in TABLE_COUNTS if n <= budget]
    lines = ["| set | strategy | " + " | ".join(str(n) for n in counts) + " |"]
    lines.append("|---|---|" + "---|" * len(counts))
    for name, s in sets.items():
        for strategy in s["summary"]["mean_mae"]:
            row = s["summary"]["mean_mae"][strategy]
            cells = " | ".join(f"{row[n]:.3f}" if n in row else "" for n in counts)
            lines.append(f"| {name} | {strategy} | {cells} |")
    return "\n".join(lines)


def report_md(out: dict[str, Any]) -> str:
    parts = [
        "# Closed-loop contact planning",
        "",
        f"Dense MAE (µm) against the true height, mean over {out['scenes']} scenes per set; "
        f"model {out['model']['name']} {out['model']['version']}, tta {out['tta']}, uncertainty "
        f"{out['uncertainty_source']}. `next` starts from 30 `regions` contacts and adds "
        f"{out['step']} at a time; `regions` and `uniform` are planned for each count at once.",
        "",
        table_md(out["sets"], out["budget"]),
        "",
    ]
    for name, s in out["sets"].items():
        parts.append(f"- {name}: " + summary_line(s["summary"], out["budget"]))
    parts += ["", "Reproduce:", "", "    " + out["command"], ""]
    return "\n".join(parts)


def summary_line(m: dict[str, Any], budget: int) -> str:
    """One set's findings in a sentence."""
    reach = m["next_contacts_to_reach_it"]
    needs = f"{reach} contacts" if reach is not None else f"more than {budget} contacts"
    across = ", ".join(f"{k}: {v:.2f}" for k, v in m["spearman_across_scenes"].items())
    return (
        f"`next` reaches the MAE `regions` has at {budget} contacts "
        f"({m['regions_mae_at_budget']:.3f} µm) with {needs}; expected / true MAE "
        f"{m['expected_over_true_mean']:.2f} on average; Spearman (expected vs true MAE) over "
        f"the steps of a scene {m['spearman_per_scene_mean']:.2f} (mean), across scenes per "
        f"count {across}."
    )


def plot(out: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = out["sets"]
    fig, axes = plt.subplots(1, len(sets), figsize=(5.5 * len(sets), 4), squeeze=False)
    for ax, (name, s) in zip(axes[0], sets.items(), strict=True):
        for strategy in s["summary"]["mean_mae"]:
            row = s["summary"]["mean_mae"][strategy]
            ax.plot(list(row), list(row.values()), marker="o", ms=3, label=strategy)
        exp = {n: float(np.mean(v)) for n, v in sorted(s["expected"]["next"].items())}
        ax.plot(list(exp), list(exp.values()), "k--", lw=1, label="next: expected MAE")
        ax.set(title=name, xlabel="contacts", ylabel="MAE vs true height (µm)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--set", action="append", required=True, metavar="NAME=DIR")
    p.add_argument("--model", default="service/models/celldepth-default.onnx")
    p.add_argument("--scenes", type=int, default=6)
    p.add_argument("--tta", default="flip4", help="ensemble of every map (and of the spread)")
    p.add_argument("--start", type=int, default=30)
    p.add_argument("--step", type=int, default=10)
    p.add_argument("--budget", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/closed_loop"))
    p.add_argument(
        "--ablation", action="store_true", help=f"also run {ABLATION} (planner_next step 0 off)"
    )
    args = p.parse_args(argv)
    roots = {name: root for name, _, root in (item.partition("=") for item in args.set)}
    try:
        refuse_test_scenes(list(roots.values()), "closed_loop --set")
    except TestSetError as exc:
        p.error(str(exc))
    model = Predictor.open(args.model, args.threads)
    model.tta = args.tta
    sets = {}
    for name, root in roots.items():
        sets[name] = run_set(model, root, args)
        sets[name]["summary"] = summarize(sets[name])
    out = {
        "command": "python benchmarks/closed_loop.py "
        + " ".join(f"--set {s}" for s in args.set)
        + f" --model {args.model} --scenes {args.scenes} --tta {args.tta} --start {args.start}"
        f" --step {args.step} --budget {args.budget} --seed {args.seed} --out {args.out}"
        + (" --ablation" if args.ablation else ""),
        "model": {
            "name": model.card.name,
            "version": model.card.version,
            "sha256": model.card.sha256,
        },
        "tta": args.tta,
        "uncertainty_source": "head" if model.has_head else "ensemble-spread",
        "scenes": args.scenes,
        "start": args.start,
        "step": args.step,
        "budget": args.budget,
        "sets": sets,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(out, indent=1) + "\n")
    args.out.with_suffix(".md").write_text(report_md(out))
    plot(out, args.out.with_suffix(".png"))
    print(table_md(sets, args.budget))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
