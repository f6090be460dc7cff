"""Evaluation summaries: means over scenes with bootstrap intervals, and the markdown report.

Per (count, method) every metric is the mean over the scenes that have it; MAE, held-out MAE
and their ratios to each reference fill (:data:`REFERENCES`: Delaunay, keys ``mae_vs_delaunay``
and ``heldout_vs_delaunay``, and the edge-aware fill, ``mae_vs_edge_aware`` and
``heldout_vs_edge_aware``; None when the reference was not scored) carry a 95 % paired
bootstrap interval over scenes (celldepth.training.eval.bootstrap), written
``0.192 [0.181, 0.204]`` in the tables and as ``row["ci"][key] = [lo, hi]`` in the JSON.
Rows of a model that returns an uncertainty also carry the mean coverage of its nominal
intervals (celldepth.training.eval.uncertainty; keys ``coverage_pixels_P``,
``coverage_heldout_P``) and its mean σ (``sigma_mean``, µm).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from celldepth.training.eval import bootstrap
from celldepth.training.eval.config import BASELINES, EvaluateConfig, argv_of
from celldepth.training.eval.uncertainty import NOMINAL
from celldepth.training.fields import as_dict

if TYPE_CHECKING:
    from celldepth.runtime.predictor import Predictor

__all__ = ["BASELINES", "argv_of", "report_head", "report_md", "summarize"]

DEPTH_KEYS = ("mae", "rmse", "imae", "irmse")
# The fills every method is also reported against: method -> the suffix of its ratio keys.
REFERENCES = {"delaunay": "delaunay", "edge-aware": "edge_aware"}
RATIO_KEYS = tuple(f"{k}_vs_{s}" for s in REFERENCES.values() for k in ("mae", "heldout"))
CI_KEYS = ("mae", "heldout_mae", *RATIO_KEYS)

Scores = dict[int, dict[str, list[dict[str, float]]]]


def summarize(
    scores: Scores, resamples: int = bootstrap.RESAMPLES, seed: int = 0
) -> list[dict[str, Any]]:
    """One row per (count, method): means over scenes, ratios of MAE and held-out MAE to each
    of :data:`REFERENCES`, and ``ci`` {key: [lo, hi] | None} for CI_KEYS. Per-scene rows of a
    count are in scene order, the same for every method (the pairing of the ratio intervals
    relies on it)."""
    rows: list[dict[str, Any]] = []
    for count, by_method in scores.items():
        for method, per_image in by_method.items():
            row: dict[str, Any] = {"count": count, "method": method, "images": len(per_image)}
            keys = [*DEPTH_KEYS, "heldout_mae", "heldout_rmse"]
            keys += sorted({k for r in per_image for k in r if k not in keys})
            for key in keys:
                row[key] = _mean([r.get(key) for r in per_image])
            ci = _intervals(per_image, resamples, seed)
            for ref, suffix in REFERENCES.items():
                base = by_method.get(ref, [])
                for key, ratio in (("mae", "mae_vs_"), ("heldout_mae", "heldout_vs_")):
                    row[ratio + suffix] = _ratio(row[key], _mean([r.get(key) for r in base]))
                    ci[ratio + suffix] = _ratio_ci(per_image, base, key, resamples, seed)
            row["ci"] = ci
            rows.append(row)
    return rows


def _intervals(
    per_image: list[dict[str, float]], resamples: int, seed: int
) -> dict[str, list[float] | None]:
    out: dict[str, list[float] | None] = {}
    for key in ("mae", "heldout_mae"):
        ci = bootstrap.mean_ci([r.get(key) for r in per_image], resamples, seed)
        out[key] = list(ci) if ci else None
    return out


def _ratio_ci(
    per_image: list[dict[str, float]],
    base: list[dict[str, float]],
    key: str,
    resamples: int,
    seed: int,
) -> list[float] | None:
    """Paired bootstrap interval of mean(key) / mean(the reference's key); None unpaired."""
    if len(base) != len(per_image):
        return None
    values, den = [r.get(key) for r in per_image], [r.get(key) for r in base]
    rci = bootstrap.ratio_ci(values, den, resamples, seed)
    return list(rci) if rci else None


def _mean(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(vals)) if vals else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b


def fmt(v: float | None, digits: int = 3) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def fmt_ci(row: dict[str, Any], key: str, digits: int = 3) -> str:
    """``value [lo, hi]`` (or the value alone when there is no interval)."""
    ci = (row.get("ci") or {}).get(key)
    text = fmt(row.get(key), digits)
    return text if not ci else f"{text} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def table_md(rows: list[dict[str, Any]], order: list[str]) -> str:
    """Table I layout: per count, one line per method (µm; iMAE/iRMSE in 1/µm), MAE and
    held-out MAE each followed by their ratios to Delaunay and to the edge-aware fill."""
    head = (
        "| contacts | method | MAE µm [95 % CI] | RMSE µm | iMAE 1/µm | iRMSE 1/µm "
        "| × Delaunay MAE [95 % CI] | × edge-aware MAE [95 % CI] | held-out MAE µm [95 % CI] "
        "| held-out × Delaunay [95 % CI] | held-out × edge-aware [95 % CI] | held-out RMSE µm |"
        f"\n|{'---|' * 12}\n"
    )
    rank = {m: i for i, m in enumerate(order)}
    lines = []
    for r in sorted(rows, key=lambda r: (-r["count"], rank.get(r["method"], 99))):
        lines.append(
            f"| {r['count']} | {r['method']} | {fmt_ci(r, 'mae')} | {fmt(r['rmse'])} | "
            f"{fmt(r['imae'])} | {fmt(r['irmse'])} | {fmt_ci(r, 'mae_vs_delaunay', 2)} | "
            f"{fmt_ci(r, 'mae_vs_edge_aware', 2)} | {fmt_ci(r, 'heldout_mae')} | "
            f"{fmt_ci(r, 'heldout_vs_delaunay', 2)} | {fmt_ci(r, 'heldout_vs_edge_aware', 2)} | "
            f"{fmt(r['heldout_rmse'])} |"
        )
    return head + "\n".join(lines) + "\n"


def coverage_md(rows: list[dict[str, Any]], distribution: str) -> str:
    """Coverage of the nominal intervals for rows that carry an uncertainty ('' if none)."""
    rows = [r for r in rows if r.get("sigma_mean") is not None]
    if not rows:
        return ""
    levels = [f"{p:g}" for p in NOMINAL]
    cols = [f"pixels {float(p):.0%}" for p in levels] + [f"held-out {float(p):.0%}" for p in levels]
    head = (
        f"| contacts | method | mean σ µm | MAE µm | {' | '.join(cols)} |\n"
        f"|{'---|' * (4 + len(cols))}\n"
    )
    lines = []
    for r in sorted(rows, key=lambda r: (-r["count"], r["method"])):
        cells = [fmt(r.get(f"coverage_pixels_{p}"), 2) for p in levels]
        cells += [fmt(r.get(f"coverage_heldout_{p}"), 2) for p in levels]
        lines.append(
            f"| {r['count']} | {r['method']} | {fmt(r['sigma_mean'])} | {fmt(r['mae'])} | "
            f"{' | '.join(cells)} |"
        )
    intro = (
        f"Fraction of true heights inside the central {distribution} intervals depth ± k(p)·σ "
        "(calibrated: ≈ p); pixels against dense truth, held-out at the held-out contacts.\n\n"
    )
    return intro + head + "\n".join(lines) + "\n"


def _set_line(ds: dict[str, Any]) -> str:
    ts = ds.get("testset") or {}
    state = "frozen" if ts.get("frozen") else "NOT frozen"
    return (
        f"test set `{ts.get('name')}` ({state}), content sha256 `{ts.get('sha256')}`, "
        f"generator {ts.get('generator')}\n"
    )


def report_md(report: dict[str, Any], order: list[str]) -> str:
    """The whole markdown report: one Table I per dataset, Table II if ablations were given."""
    boot = report.get("bootstrap", {})
    parts = [
        f"# Evaluation of `{report['model']['path']}`\n",
        f"sha256 `{report['model']['sha256']}`; seed {report['seed']}; counts "
        f"{report['counts']}. Command: `{report['command']}`\n",
        "MAE/RMSE in µm against dense ground truth, averaged over images; iMAE/iRMSE in "
        "1/µm where the true height ≥ metrics.INVERSE_FLOOR_UM; held-out = the scene's "
        "contacts not given as input (absent when all were given). Brackets: 95 % "
        f"paired bootstrap interval over scenes ({boot.get('resamples')} resamples, seed "
        f"{boot.get('seed')}; ratios recomputed per resample).\n",
    ]
    for name, ds in report["datasets"].items():
        parts.append(
            f"## {name} ({ds['n_scenes']} scenes, {ds['pixel_size_um']} µm/px, `{ds['path']}`)\n"
        )
        parts.append(_set_line(ds))
        parts.append(table_md(ds["rows"], order))
        secs = ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in ds["seconds_per_image"].items())
        parts.append(
            f"\nMedian network time per image (the engine's pipeline, rescale to restore): {secs}\n"
        )
        cov = coverage_md(ds["rows"], report.get("uncertainty_distribution", "laplace"))
        if cov:
            parts.append(f"### {name}: uncertainty calibration\n\n{cov}")
    if report.get("ablation_rows"):
        parts.append("## Table II: ablation\n")
        parts.append(table_md(report["ablation_rows"], order))
    if report.get("reliability_png"):
        parts.append(f"Reliability diagram: `{report['reliability_png']}`.\n")
    return "\n".join(parts)


def report_head(
    cfg: EvaluateConfig, model: Predictor, ablations: list[tuple[str, Path]], distribution: str
) -> dict[str, Any]:
    """The report's identity part: model, ablations, counts, seed, bootstrap, the config (as a
    dict) and its command line (which the ledger records)."""
    meta = model.metadata()
    keys = ("name", "version", "pixel_size_um", "tip_diameter_um")
    return {
        "model": {
            "path": str(cfg.model),
            "sha256": model.card.sha256,
            "meta": {k: v for k, v in meta.items() if k in keys},
        },
        "ablations": {n: {"path": str(p)} for n, p in ablations},
        "counts": cfg.counts,
        "seed": cfg.seed,
        "bootstrap": {
            "resamples": cfg.bootstrap,
            "seed": cfg.seed,
            "level": bootstrap.LEVEL,
            "method": "percentile; scenes resampled with replacement, paired across methods",
        },
        "uncertainty_distribution": distribution,
        "datasets": {},
        "config": as_dict(cfg),
        "command": "celldepth-train evaluate " + " ".join(argv_of(cfg)),
    }
