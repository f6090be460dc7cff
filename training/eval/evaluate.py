"""The evaluate stage: Table I / II and the classical baselines on frozen test sets.

:func:`evaluate` over an :class:`~celldepth.training.eval.config.EvaluateConfig`; its command line,
``celldepth-train evaluate``, is celldepth.training.eval.evaluate_cli.

For every scene and every count in ``--counts`` a seeded random subset of the scene's contacts
is the input (celldepth.training.data.split.choose_inputs, capped by availability) and the rest are
held
out. The input is validated as the engine validates a request (celldepth.core.contacts.validate:
duplicates merged). Each method — the ONNX network (run by the engine's own pipeline,
celldepth.runtime.predictor.Predictor: rescale, network inputs, test-time ensemble, correction,
resample back), any ``--ablation`` models and the classical fills — is scored (a) against
dense ``depth/`` where present (metrics.depth_metrics, averaged over images) and (b) at the
held-out contacts (metrics.heldout_metrics, averaged over images that have any), with 95 %
paired bootstrap intervals over scenes (celldepth.training.eval.report). A model whose predictions
carry an uncertainty σ also gets the coverage of its nominal intervals
(celldepth.training.eval.uncertainty) and a reliability diagram. The classical fills are every
method of celldepth.core.baselines.FILLS by default; two of them, ``delaunay`` and
``edge-aware`` (celldepth.core.edge_fill), are the references that every method's MAE and
held-out MAE are also given as ratios to (celldepth.training.eval.report.REFERENCES), and both
stay in Table II beside the ablations.

Every folder must be a frozen test set whose content matches its manifest
(celldepth.training.eval.manifest; ``--allow-unfrozen`` scores other folders, marked unfrozen and
kept out of the ledger and the model card). Sets are recognised by content too
(celldepth.training.eval.guard.identify_set): a copy of a registered frozen set is scored as
that set. Each model is scored on each frozen set once
(celldepth.training.eval.ledger: ``--rescore-reason`` to score again). Writes evaluation.md,
evaluation.json, evaluation.png (and reliability.png) into ``--out``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from celldepth.core import baselines, contacts, metrics
from celldepth.core.uncertainty import DISTRIBUTION
from celldepth.runtime.predictor import Predictor
from celldepth.training.data.split import choose_inputs
from celldepth.training.eval import guard, ledger, progress, uncertainty
from celldepth.training.eval.config import EvaluateConfig
from celldepth.training.eval.manifest import TestSetError, TestSetId
from celldepth.training.eval.report import REFERENCES, report_head, report_md, summarize


def score_scene(
    preds: dict[str, np.ndarray],
    gt: np.ndarray | None,
    held: np.ndarray,
    sigmas: dict[str, np.ndarray] | None = None,
    distribution: str = "laplace",
) -> dict[str, dict[str, float]]:
    """Per method: depth metrics vs ``gt`` (if any), held-out metrics (if any held out) and,
    for methods in ``sigmas`` (σ (H, W) µm), the coverage at every reliability level."""
    out: dict[str, dict[str, float]] = {}
    for method, pred in preds.items():
        row: dict[str, float] = {}
        if gt is not None:
            row.update({k: float(v) for k, v in metrics.depth_metrics(pred, gt).items()})
        if len(held):
            hm = metrics.heldout_metrics(pred, held)
            row.update({"heldout_mae": float(hm["mae"]), "heldout_rmse": float(hm["rmse"])})
        sigma = (sigmas or {}).get(method)
        if sigma is not None:
            row["sigma_mean"] = float(np.mean(sigma, dtype=np.float64))
            cov = uncertainty.scene_coverage(pred, sigma, gt, held, distribution)
            for kind, levels in cov.items():
                row.update({f"coverage_{kind}_{p}": v for p, v in levels.items()})
        out[method] = row
    return out


def predict(
    model: Predictor, image: np.ndarray, cset: contacts.ContactSet, px: float, want_sigma: bool
) -> tuple[np.ndarray, np.ndarray | None, float]:
    """(depth (H, W) µm, σ (H, W) µm or None, seconds of the depth pipeline) of one model.

    With ``want_sigma`` the σ of :meth:`Predictor.predict_full` is kept and the time of its
    ``uncertainty`` stage left out of the seconds."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if want_sigma:
        out = model.predict_full(image, cset, px, timings=timings)
        depth, sigma = out.depth, out.uncertainty
    else:
        depth, sigma = model.predict(image, cset, px, timings=timings), None
    seconds = time.perf_counter() - t0 - timings.get("uncertainty", 0.0) / 1000.0
    return np.asarray(depth, np.float32), sigma, seconds


def evaluate_dataset(
    models: Mapping[str, Predictor],
    data: str,
    counts: list[int],
    methods: list[str],
    seed: int,
    max_scenes: int | None,
    keep_examples: int = 2,
    quiet: bool = False,
    want_sigma: bool = True,
) -> dict[str, Any]:
    """Per-scene scores of every method at every count on one dataset ({count: {method:
    [row per scene, in scene order]}}), example maps for the figure, network times."""
    from celldepth.core.dataset import Dataset

    ds = Dataset(data)
    names = ds.names[:max_scenes] if max_scenes else ds.names
    px = float(ds.meta.pixel_size_um)
    scores: dict[int, dict[str, list[dict[str, float]]]] = {c: {} for c in counts}
    examples: list[dict[str, Any]] = []
    times: dict[str, list[float]] = {}
    for i, name in enumerate(progress.bar(names, Path(data).name, quiet)):
        image, points = ds.image(name), np.asarray(ds.contacts(name).points, np.float64)
        gt = ds.depth(name)
        for count in counts:
            given, held = choose_inputs(points, count, np.random.default_rng([seed, i, count]))
            cset = contacts.validate(given, points_shape(image))
            preds: dict[str, np.ndarray] = {}
            sigmas: dict[str, np.ndarray] = {}
            for label, model in models.items():
                preds[label], sigma, secs = predict(model, image, cset, px, want_sigma)
                times.setdefault(label, []).append(secs)
                if sigma is not None:
                    sigmas[label] = sigma
            for method in methods:
                preds[method] = baselines.fill(
                    method, cset.points, points_shape(image), image, pixel_size_um=px
                )
            for method, row in score_scene(preds, gt, held, sigmas, DISTRIBUTION).items():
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


@dataclass(frozen=True)
class EvaluateResult:
    """The report (evaluation.json's content), its markdown and the folder it was written to."""

    report: dict[str, Any]
    markdown: str
    out: Path


def evaluate(cfg: EvaluateConfig) -> EvaluateResult:
    """Score, write evaluation.md / .json / .png (and reliability.png) into ``cfg.out``, record
    the scores in the ledger and (``cfg.card``) write the card. TestSetError when the release
    gate refuses a set (module docstring)."""
    from celldepth.training.eval import plots

    models = {"network": Predictor.open(cfg.model, cfg.threads)}
    models.update({n: Predictor.open(p, cfg.threads) for n, p in cfg.ablation})
    datasets = [("main", cfg.data), *cfg.data_ood]
    sets, pairs, book = _release_gate(cfg, models, datasets)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    report = report_head(cfg, models["network"], cfg.ablation, DISTRIBUTION)
    examples = _score_sets(cfg, models, datasets, sets, report)
    if plots.plot_reliability(report["datasets"], out / "reliability.png"):
        report["reliability_png"] = "reliability.png"
    order = ["network", *(n for n, _ in cfg.ablation), *cfg.methods]
    markdown = report_md(report, order)
    (out / "evaluation.json").write_text(json.dumps(report, indent=1))
    (out / "evaluation.md").write_text(markdown)
    plots.plot_comparison(examples, ["network", *cfg.methods], out / "evaluation.png")
    book.append(ledger.score_entries(pairs, report["command"], cfg.rescore_reason, str(out)))
    if cfg.card:
        from celldepth.training.eval.card import write_from_report

        meta = models["network"].metadata()
        notes, commands = cfg.card_notes, dict(cfg.card_commands)
        write_from_report(cfg.model, out, report, meta, cfg.train_data, commands, notes)
    return EvaluateResult(report, markdown, out)


Pair = ledger.Pair


def _release_gate(
    cfg: EvaluateConfig, models: dict[str, Predictor], datasets: list[tuple[str, Path]]
) -> tuple[dict[str, TestSetId], list[Pair], ledger.Ledger]:
    """Before any scoring: every set frozen and intact (or allowed unfrozen), known by its
    scenes (celldepth.training.eval.guard.identify_set: a copy or a regeneration of a
    registered set is that set, under its name), and no model scored on a set twice without a
    reason (celldepth.training.eval.ledger.check_release: the set's name or any of its hashes,
    historical ones included). Returns the sets' ids, the (model file, model key, set) pairs
    to record and the ledger; TestSetError otherwise."""
    sets = {name: guard.identify_set(path, cfg.allow_unfrozen) for name, path in datasets}
    if cfg.card and not all(ts.frozen for ts in sets.values()):
        raise TestSetError("--card: every set must be a frozen test set (no --allow-unfrozen)")
    files = {n: Path(p).name for n, p in [("network", cfg.model), *cfg.ablation]}
    pairs = [
        (files[label], ledger.ModelKey.of(models[label]), sets[name])
        for name, _ in datasets
        for label in (models if name == "main" else ["network"])
    ]
    book = ledger.Ledger(cfg.ledger)
    ledger.check_release(book, pairs, cfg.rescore_reason)
    return sets, pairs, book


def _score_sets(
    cfg: EvaluateConfig,
    models: dict[str, Predictor],
    datasets: list[tuple[str, Path]],
    sets: dict[str, TestSetId],
    report: dict[str, Any],
) -> list[dict[str, Any]]:
    """Score every set into ``report["datasets"]`` (ablations on the main set only); returns
    the main set's example maps for the figure."""
    examples: list[dict[str, Any]] = []
    opts = {"quiet": cfg.quiet, "want_sigma": cfg.uncertainty}
    for name, path in datasets:
        use = models if name == "main" else {"network": models["network"]}
        res = evaluate_dataset(
            use, str(path), cfg.counts, cfg.methods, cfg.seed, cfg.max_scenes, **opts
        )
        rows = summarize(res["scores"], cfg.bootstrap, cfg.seed)
        report["datasets"][name] = {
            "path": str(path),
            "testset": sets[name].to_json(),
            "n_scenes": res["n_scenes"],
            "pixel_size_um": res["pixel_size_um"],
            "rows": rows,
            "seconds_per_image": res["seconds_per_image"],
        }
        if name == "main":
            keep = {"network", *REFERENCES, *(n for n, _ in cfg.ablation)}
            ablated = bool(cfg.ablation)
            report["ablation_rows"] = [r for r in rows if r["method"] in keep] if ablated else []
            examples = res["examples"]
    return examples
