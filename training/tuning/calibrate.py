"""The calibrate stage: :func:`calibrate` over a :class:`CalibrateConfig` (its command line,
`celldepth-train calibrate MODEL.onnx --data DIR (--out NEW.onnx | --sidecar FILE)`, is
celldepth.training.tuning.calibrate_cli).

Calibrates the per-pixel uncertainty σ (celldepth.core.uncertainty: Laplace errors, E|e| = σ)
from contacts alone. On each development scene 30 % of the contacts are held out
(celldepth.training.data.split.heldout_scenes) and the model is given ``--counts`` of the rest, as
the
engine would be (celldepth.runtime.predictor, with the model's correction); the errors of the
served map at the held-out contacts are the calibration data. Dense depth is never read, and a
frozen test set is refused (celldepth.training.tuning.scenes.open_dev).

One ``d4`` ensemble (8 passes) per scene and count gives every ensemble mode at once (modes are
prefixes of ``d4``: none = 1 pass, hflip = 2, flip4 = 4). Then:

- a model with an ``uncertainty`` head: one scale s for the head's σ;
- otherwise the ensemble-spread fallback σ = a·spread + b·d_um^p: per mode (a, b) by the
  Laplace maximum likelihood (b alone for one pass), p from ``--distance-powers`` by the total
  likelihood;
- in both cases a final one-scale fit (``--match median``: median |e|/σ = ln 2, the Laplace
  median, so intervals are calibrated; ``mean``: mean |e|/σ = 1, the maximum-likelihood scale).

``--out`` writes the model with metadata ``uncertainty`` via retag (graph byte-identical, so
only metadata and the file's sha256 change); ``--sidecar`` writes the same object, plus the
model's sha256, the config and its command line, to a JSON file (``NAME.uncertainty.json``
beside the model is what the service reads).
"""

from __future__ import annotations

import dataclasses
import json
import shlex
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.stats import spearmanr

from celldepth.core import contacts, rescale, symmetry, uncertainty
from celldepth.core.hashing import sha256_file
from celldepth.core.metrics import sample_bilinear
from celldepth.runtime.predictor import ModelScaleMap, Predictor
from celldepth.training import fields
from celldepth.training.data.split import heldout_scenes
from celldepth.training.fields import about, setting
from celldepth.training.tuning.scenes import open_dev

MODES = tuple(symmetry.MODES)  # none, hflip, flip4, d4: prefixes of d4's passes
FEATURES = ("abs_err", "spread", "distance_um", "head")


@dataclass(frozen=True)
class CalibrateConfig:
    """How the calibration is fitted (module docstring)."""

    counts: list[int] = field(
        default_factory=lambda: [30, 60, 120, 200],
        metadata=about("contacts given to the model per scene"),
    )
    scenes: int = setting(24, "dev scenes to use (the last N)")
    match: str = setting("median", "the final one-scale fit", choices=("median", "mean"))
    distance_powers: list[float] = field(
        default_factory=lambda: [0.5, 0.75, 1.0], metadata=about("candidate powers p of d_um")
    )
    threads: int = setting(0, "ONNX Runtime threads (0: default)")


class CalibrateError(RuntimeError):
    """Retagging the model failed; nothing was written."""


@dataclass(frozen=True)
class CalibrateResult:
    """The file written (the retagged model or the sidecar) and the calibration object."""

    path: Path
    body: dict[str, Any]


def mode_maps(
    model: Predictor, image: np.ndarray, cset: contacts.ContactSet, px: float
) -> dict[str, ModelScaleMap]:
    """Each ensemble mode's model-grid map (with spread and head σ) from one d4 run."""
    passes: list[tuple[np.ndarray, np.ndarray | None]] = []
    run_pair = model.run_pair

    def record(inputs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        passes.append(run_pair(inputs))
        return passes[-1]

    model.run_pair = record  # type: ignore[method-assign]
    try:
        raw = model.predict_raw(image, cset, px, tta="d4", uncertainty=True)
    finally:
        del model.run_pair
    shape = raw.depth.shape
    out = {}
    for mode in MODES:
        stub = {"x": np.zeros((1, 1, *shape), np.float32)}
        mean, spread, head = uncertainty.ensemble_stats(_replay(iter(passes)), stub, mode)
        maps = [None if a is None else a.reshape(shape) for a in (spread, head)]
        out[mode] = dataclasses.replace(
            raw, depth=mean.reshape(shape), spread=maps[0], head=maps[1], tta=mode
        )
    return out


def _replay(
    passes: Iterator[tuple[np.ndarray, np.ndarray | None]],
) -> Callable[[dict[str, np.ndarray]], tuple[np.ndarray, np.ndarray | None]]:
    """A ``run`` for ensemble_stats that answers with recorded passes, in order."""
    return lambda _inputs: next(passes)


def scene_features(
    model: Predictor, image: np.ndarray, given: np.ndarray, held: np.ndarray, px: float
) -> dict[str, dict[str, np.ndarray]]:
    """Per mode, at the held-out contacts: |served map − reading| µm, spread µm (0 for one
    pass), distance to the nearest given contact µm and the head's σ µm (0 without a head)."""
    cset = contacts.validate(given, image.shape[:2])
    xy = held[:, :2]
    out = {}
    for mode, raw in mode_maps(model, image, cset, px).items():
        depth = model.finish(raw, model.residual)
        dist = uncertainty.contact_distance_um(
            raw.points, raw.depth.shape, model.card.pixel_size_um
        )
        feats = {"abs_err": np.abs(sample_bilinear(depth, xy) - held[:, 2])}
        for key, grid in (("spread", raw.spread), ("distance_um", dist), ("head", raw.head)):
            full = rescale.from_model_scale(grid, raw.shape) if grid is not None else None
            feats[key] = np.zeros(len(xy)) if full is None else sample_bilinear(full, xy)
        out[mode] = feats
    return out


def collect(
    model: Predictor, data: list[str], counts: list[int], scenes: int
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, Any]]:
    """Features of every mode pooled over scenes and counts, and what they were fitted on."""
    ds = open_dev([Path(d) for d in data], "calibrate")  # refuses a frozen test set
    px = float(ds.meta.pixel_size_um)
    pooled: dict[str, dict[str, list[np.ndarray]]] = {m: {f: [] for f in FEATURES} for m in MODES}
    n_scenes = 0
    for image, held, rest in heldout_scenes(ds, None, scenes):
        n_scenes += 1
        for n in counts:
            for mode, feats in scene_features(model, image, rest[:n], held, px).items():
                for key, values in feats.items():
                    pooled[mode][key].append(np.asarray(values, np.float64))
    joined = {m: {k: np.concatenate(v) for k, v in f.items()} for m, f in pooled.items()}
    fitted_on = {
        "data": [str(d) for d in data],
        "scenes": n_scenes,
        "counts": list(counts),
        "held_out_fraction": 0.3,
        "held_out_errors_per_mode": int(joined[MODES[0]]["abs_err"].size),
        "truth": "held-out contact readings (no dense depth)",
    }
    return joined, fitted_on


def laplace_nll(abs_err: np.ndarray, sigma: np.ndarray) -> float:
    """Mean Laplace negative log-likelihood of errors |e| under scales σ (µm)."""
    s = np.maximum(sigma, uncertainty.SIGMA_FLOOR_UM)
    return float(np.mean(np.log(2.0 * s) + abs_err / s))


def fit_scale(abs_err: np.ndarray, sigma: np.ndarray, match: str = "median") -> float:
    """The factor s making s·σ calibrated: median(|e|/(sσ)) = ln 2, or mean(|e|/(sσ)) = 1."""
    ratio = np.asarray(abs_err, np.float64) / np.maximum(sigma, uncertainty.SIGMA_FLOOR_UM)
    if match == "median":
        return float(np.median(ratio) / uncertainty.LN2)
    if match == "mean":
        return float(np.mean(ratio))
    raise ValueError(f"match: must be median or mean, got {match!r}")


def fit_terms(abs_err: np.ndarray, spread: np.ndarray, dist_p: np.ndarray) -> tuple[float, float]:
    """(a, b) ≥ 0 of σ = a·spread + b·dist_p by the Laplace maximum likelihood; a = 0 when the
    spread is all zero (one pass), where the optimum b = mean(|e| / dist_p) is closed-form."""
    keep = dist_p > 0
    if not np.any(spread > 0):
        return 0.0, float(np.mean(abs_err[keep] / dist_p[keep]))
    b0 = float(np.mean(abs_err[keep] / dist_p[keep]))

    def nll(theta: np.ndarray) -> float:
        a, b = np.exp(theta)
        return laplace_nll(abs_err, a * spread + b * dist_p)

    res = minimize(nll, np.log([1.0, b0 / 2.0]), method="Nelder-Mead")
    a, b = np.exp(res.x)
    return float(a), float(b)


def diagnostics(abs_err: np.ndarray, sigma: np.ndarray) -> dict[str, float]:
    """Coverage of the 50 % and 90 % Laplace intervals, mean |e| / mean σ, the mean Laplace
    NLL and the Spearman rank correlation of σ with |e| (how well σ says where errors are)."""
    return {
        "coverage_50": float(np.mean(abs_err <= uncertainty.interval_half_width(sigma, 0.5))),
        "coverage_90": float(np.mean(abs_err <= uncertainty.interval_half_width(sigma, 0.9))),
        "mae_over_mean_sigma": float(np.mean(abs_err) / np.mean(sigma)),
        "nll": laplace_nll(abs_err, sigma),
        "spearman": float(spearmanr(sigma, abs_err).statistic) if np.ptp(sigma) > 0 else 0.0,
    }


def fit_fallback(
    feats: dict[str, dict[str, np.ndarray]], powers: list[float], match: str
) -> tuple[uncertainty.Calibration, dict[str, Any]]:
    """The ensemble-spread calibration: p by total likelihood, (a, b) per mode, one scale."""
    best: tuple[float, float, dict[str, uncertainty.FallbackTerms]] | None = None
    for p in powers:
        terms, total = {}, 0.0
        for mode, f in feats.items():
            dp = f["distance_um"] ** p
            a, b = fit_terms(f["abs_err"], f["spread"], dp)
            s = fit_scale(f["abs_err"], a * f["spread"] + b * dp, match)
            terms[mode] = uncertainty.FallbackTerms(a * s, b * s)
            total += laplace_nll(f["abs_err"], (a * f["spread"] + b * dp) * s)
        if best is None or total < best[0]:
            best = (total, p, terms)
    assert best is not None
    _, p, terms = best
    report = {}
    for mode, f in feats.items():
        t = terms[mode]
        report[mode] = diagnostics(
            f["abs_err"], t.spread * f["spread"] + t.distance * f["distance_um"] ** p
        )
    return uncertainty.Calibration(1.0, terms, p, calibrated=True), report


def fit_head(
    feats: dict[str, dict[str, np.ndarray]], match: str
) -> tuple[uncertainty.Calibration, dict[str, Any]]:
    """One scale for the head's σ, fitted on the d4 ensemble's errors."""
    f = feats["d4"]
    s = fit_scale(f["abs_err"], f["head"], match)
    report = {
        m: diagnostics(g["abs_err"], s * np.maximum(g["head"], 1e-3)) for m, g in feats.items()
    }
    return uncertainty.Calibration(s, calibrated=True), report


def calibrate(
    cfg: CalibrateConfig,
    model: Path,
    data: Sequence[Path],
    *,
    out: Path | None = None,
    sidecar: Path | None = None,
) -> CalibrateResult:
    """Fit the calibration of ``model`` on the dev folders ``data``; write the retagged model
    to ``out`` or the calibration JSON to ``sidecar`` (exactly one). ValueError for a test
    set or a dataset problem; CalibrateError when retagging fails."""
    if (out is None) == (sidecar is None):
        raise ValueError("calibrate: give exactly one of out and sidecar")
    predictor = Predictor.open(model, cfg.threads)
    feats, fitted_on = collect(predictor, [str(d) for d in data], cfg.counts, cfg.scenes)
    source = "head" if predictor.has_head else "ensemble-spread"
    if predictor.has_head:
        cal, report = fit_head(feats, cfg.match)
    else:
        cal, report = fit_fallback(feats, list(cfg.distance_powers), cfg.match)
    cal = dataclasses.replace(cal, fitted_on={**fitted_on, "match": cfg.match})
    body = {**cal.to_json(source), "diagnostics": report}
    for mode, row in report.items():
        cells = ", ".join(f"{k} {v:.3f}" for k, v in row.items())
        print(f"{source} {mode}: {cells}")
    if sidecar is not None:
        record = {"config": fields.as_dict(cfg), "command": command_of(cfg, model, data, sidecar)}
        return write_sidecar(sidecar, model, body, predictor.card.version, record)
    assert out is not None
    return write_retagged(model, out, body)


def command_of(cfg: CalibrateConfig, model: Path, data: Sequence[Path], sidecar: Path) -> str:
    """The ``celldepth-train calibrate`` command that reproduces a sidecar's calibration."""
    argv = [str(model), "--data", *map(str, data), "--sidecar", str(sidecar)]
    return shlex.join(["celldepth-train", "calibrate", *argv, *fields.config_argv(cfg)])


def write_sidecar(
    path: Path, model: Path, body: dict[str, Any], version: str, record: dict[str, Any]
) -> CalibrateResult:
    """Write the calibration JSON with the model's identity, the config that fitted it and its
    command line."""
    side = {"model_sha256": sha256_file(model), "model_version": version, **body, **record}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(side, indent=1) + "\n")
    print(f"wrote {path}")
    return CalibrateResult(path, side)


def write_retagged(model: Path, out: Path, body: dict[str, Any]) -> CalibrateResult:
    """Write the model with metadata ``uncertainty`` (celldepth.training.export.retag: graph
    unchanged)."""
    from celldepth.training.export import retag

    changes: dict[str, object | None] = {"uncertainty": body}
    summary = "metadata 'uncertainty', graph unchanged"
    if retag.write_retagged(model, out, changes, "calibrate", summary) != 0:
        raise CalibrateError(f"retagging {model} failed; nothing written")
    return CalibrateResult(out, body)
