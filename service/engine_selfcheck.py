"""The per-request self-check: every answer measures its own error on its own contacts, and
``method=auto`` picks the method that measures best (celldepth.engine.Engine.complete).

1. The contacts are split into ``folds`` spatially blocked folds (celldepth.core.folds), on the
   model's grid when the network is a candidate (else the request's).
2. Each candidate makes its map without each fold and is scored at the fold's contacts: the
   network in one pass over the folds' mosaic of inputs (celldepth.core.fold_mosaic; a model
   that ships a residual correction gets one pass per fold, since the correction reads the
   map around every kept contact), each classical fill once per fold (Delaunay's fold maps are
   the mosaic's own global fills).
3. celldepth.core.selfcheck turns the residuals into the held-out MAE and its interval and
   makes the auto choice; the network's σ is rescaled per request by split-conformal
   prediction at the 90 % level (celldepth.core.uncertainty.conformal_scale).

The candidates of ``auto``: the network (when the server has one) and the classical fills of
celldepth.core.baselines.FILLS, except those whose fold runs cost more than the self-check's
budget (:data:`FOLD_COSTLY`, each with its cost): the whole check is to cost about one network
pass. The network's answer pass runs on the engine's helper pool while the request's own
thread prepares the folds (the two overlap; the fold work is the stage ``folds``), and the
mosaic's pass starts only when the answer's pass is done: a request never runs two network
passes at once, so the check adds no network memory to the request's admission budget, and
besides the mosaic it holds one fold's maps at a time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field

import numpy as np

from celldepth.core import baselines, folds, metrics, rescale, selfcheck, uncertainty
from celldepth.core.contacts import ContactSet
from celldepth.core.fold_mosaic import mosaic_inputs
from celldepth.core.preprocess import normalize_image
from celldepth.core.timing import stage
from celldepth.core.warnings import RequestWarning, doubting_code, self_check_skipped
from celldepth.engine_inputs import AUTO, NETWORK
from celldepth.runtime.predictor import Prediction, Predictor

FOLD_COSTLY: dict[str, str] = {
    "nearest": "an exact distance transform per fold, ~25 CPU-ms per 640x480 fill",
    "bilinear": "a sparse least-squares solve per fold, ~6 CPU-ms per 640x480 fill",
    "ellipse": "segments the image again per fold, ~140 CPU-ms per 640x480 fill",
    "edge-aware": "a sparse factorization per fold, ~110 CPU-ms per 640x480 fill",
}
"""Fills left out of ``method=auto`` (an explicit method is still checked): their fold runs
alone would cost more than the network pass the check is allowed (costs from
``python benchmarks/self_check.py --costs``)."""
CONFORMAL_COVERAGE = 0.9  # σ is rescaled so that the 90 % interval holds (module doc)
# the Delaunay fill is the network's global input (celldepth.core.augment.global_fill), so on
# the request's own grid the mosaic's fold fills are that candidate's fold maps
_DELAUNAY = next((n for n, f in baselines.FILLS.items() if f is baselines.delaunay_fill), None)
NetworkCall = Callable[[ContactSet, dict[str, float], np.ndarray | None], Prediction]


def auto_candidates(network: bool) -> list[str]:
    """The methods ``auto`` compares, the default first: the network (if ``network``) and
    the fills of celldepth.core.baselines.FILLS not in :data:`FOLD_COSTLY`."""
    fills = [name for name in baselines.FILLS if name not in FOLD_COSTLY]
    return [NETWORK, *fills] if network else fills


@dataclass
class Request:
    """One request as the self-check needs it: the decoded image (H, W[, C]), validated
    contacts, pixel size (µm/px), the method asked for (``auto`` or a name of METHODS), folds
    (0: none), the served predictor (None: no network model) with the ensemble a network answer
    runs, ``network`` (the engine's network map of a contact set, timed into the dict, σ when it
    fits the answer; the third argument: the normalized model-scale image when already made, or
    None), the pool the answer's network pass may run on, and the request's warnings (the
    self-check adds its own)."""

    image: np.ndarray
    cset: ContactSet
    pixel_size_um: float
    method: str
    folds: int
    predictor: Predictor | None
    tta: str
    network: NetworkCall
    helpers: Executor
    warnings: list[RequestWarning]

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.image.shape[0]), int(self.image.shape[1])


@dataclass
class Answer:
    """The answering method's map and σ (celldepth.runtime.predictor.Prediction, σ rescaled
    when measured), the ensemble that ran, the held-out estimate of that method (None unless
    measured and no warning doubts the input) and the self-check's report."""

    method: str
    prediction: Prediction
    tta: str
    heldout: selfcheck.Estimate | None
    report: selfcheck.SelfCheck


@dataclass
class _Folds:
    """The split on its grid (contacts (N, 3) there), mean(d_pix^P) of the frame, and what the
    network's scoring needs: the mosaic's inputs, its Delaunay fold fills (N,) µm at the
    contacts and the answer's network pass running beside (all None without the mosaic)."""

    split: folds.Folds
    points: np.ndarray
    moment: float
    mosaic: dict[str, np.ndarray] | None = None
    delaunay_at: np.ndarray | None = None
    answer_pass: Future[Prediction] | None = None
    answer_times: dict[str, float] = field(default_factory=dict)


def answer(req: Request, t: dict[str, float]) -> Answer:
    """The checked answer of ``req`` (module doc); stages timed into ``t``."""
    auto = req.method == AUTO
    candidates = auto_candidates(req.predictor is not None) if auto else [req.method]
    by = "auto" if auto else "request"
    n = len(req.cset)
    if req.folds == 0 or n < selfcheck.MIN_CONTACTS:
        reason = None
        if req.folds:
            req.warnings.append(self_check_skipped(n, selfcheck.MIN_CONTACTS))
            reason = req.warnings[-1].code
        report = selfcheck.SelfCheck("off" if reason is None else "skipped", reason, chosen_by=by)
        method = candidates[0]
        return Answer(method, _final(req, method, t), _tta(req, method), None, report)
    prepared: _Folds | None = None
    try:
        with stage(t, "folds"):
            prepared = _prepare(req, candidates)
            fills = {n: _fill_residuals(req, n, prepared) for n in candidates if n != NETWORK}
        if prepared.answer_pass is not None:
            prepared.answer_pass.result()  # one network pass at a time per request
        with stage(t, "folds"):
            sigma = None
            if NETWORK in candidates:
                fills[NETWORK], sigma = _network_residuals(req, prepared)
            residuals = {name: fills[name] for name in candidates}  # the default first
        return _checked(req, prepared, residuals, sigma, by, t)
    finally:
        if prepared is not None and prepared.answer_pass is not None:
            prepared.answer_pass.exception()  # never leave it running past the request


def _checked(
    req: Request,
    prepared: _Folds,
    residuals: dict[str, np.ndarray],
    sigma: np.ndarray | None,
    by: str,
    t: dict[str, float],
) -> Answer:
    """Choose (the first of ``residuals`` is the default), estimate, make (or take) the
    answer's map and rescale its σ."""
    split = prepared.split
    method = selfcheck.choose(residuals, next(iter(residuals)), split.block)
    estimate = selfcheck.estimate(
        residuals[method], split.held_distance_px, split.block, prepared.moment
    )
    candidate_mae = {
        name: selfcheck.heldout_mae(r, split.held_distance_px, prepared.moment)
        for name, r in residuals.items()
    }
    if prepared.answer_pass is not None:  # it ran whichever method answers: its stages count
        for name, ms in prepared.answer_times.items():
            t[name] = t.get(name, 0.0) + ms
    if method == NETWORK and prepared.answer_pass is not None:
        prediction = prepared.answer_pass.result()
    else:
        prediction = _final(req, method, t)
    scale = None
    if prediction.uncertainty is not None and sigma is not None:
        c = uncertainty.conformal_scale(residuals[method], sigma, CONFORMAL_COVERAGE)
        if math.isfinite(c):  # always with MIN_CONTACTS scores; kept unscaled otherwise
            scale = c
            rescaled = np.asarray(prediction.uncertainty * np.float32(c), np.float32)
            prediction = Prediction(prediction.depth, rescaled, prediction.source)
    doubt = doubting_code(req.warnings)
    report = selfcheck.SelfCheck(
        "measured" if doubt is None else "withheld",
        doubt,
        folds=split.k,
        contacts_scored=len(req.cset),
        block_px=split.block_px,
        distance_factor=selfcheck.distance_factor(prepared.moment, split.held_distance_px),
        raw_mae_um=None if doubt else estimate.raw_mae_um,
        candidates={} if doubt else candidate_mae,
        chosen_by=by,
        sigma_scale=scale,
    )
    return Answer(method, prediction, _tta(req, method), None if doubt else estimate, report)


def _tta(req: Request, method: str) -> str:
    return req.tta if method == NETWORK else "none"


def _final(req: Request, method: str, t: dict[str, float]) -> Prediction:
    """The answering method's map from all contacts (the network: with σ when it fits)."""
    if method == NETWORK:
        return req.network(req.cset, t, None)
    with stage(t, "fill"):
        depth = baselines.fill(
            method, req.cset.points, req.shape, req.image, pixel_size_um=req.pixel_size_um
        )
    return Prediction(depth, None)


def _prepare(req: Request, candidates: list[str]) -> _Folds:
    """The folds; with the network's mosaic path also its inputs, with the answer's network
    pass started beside on the helper pool (it reuses the normalized image)."""
    predictor = req.predictor if NETWORK in candidates else None
    if predictor is None:
        points, grid = req.cset.points, req.shape
    else:
        grid = predictor.model_shape(req.shape, req.pixel_size_um)
        points = rescale.scale_points(req.cset.points, req.shape, grid)
    nearest, distance = folds.nearest_contact(points, grid)  # px on that grid
    split = folds.split(points, distance, req.folds, folds.request_seed(points, grid))
    out = _Folds(split, points, selfcheck.pixel_moment(distance))
    if predictor is None or predictor.residual is not None:
        return out
    card = predictor.card
    image, _ = rescale.to_model_scale(
        req.image, req.cset.points, req.pixel_size_um, card.pixel_size_um
    )
    norm = normalize_image(image)
    out.answer_pass = req.helpers.submit(req.network, req.cset, out.answer_times, norm)
    try:
        out.mosaic, delaunay_at = mosaic_inputs(
            norm,
            points,
            split.fold,
            nearest,
            split.held_distance_px,
            card.tip_diameter_um,
            card.pixel_size_um,
            card.use_local,
            card.use_global,
        )
    except BaseException:
        out.answer_pass.exception()  # never leave it running past the request
        raise
    out.delaunay_at = delaunay_at if card.use_global and grid == req.shape else None
    return out


def _fill_residuals(req: Request, name: str, prepared: _Folds) -> np.ndarray:
    """(N,) µm: fill ``name`` made without each fold, minus the readings of that fold."""
    pts = req.cset.points
    if name == _DELAUNAY and prepared.delaunay_at is not None:
        return prepared.delaunay_at - pts[:, 2]  # the mosaic's fold fills: the same maps
    split = prepared.split
    out = np.empty(len(pts), np.float64)
    for f in range(split.k):
        held = split.held(f)
        depth = baselines.fill(
            name, pts[~held], req.shape, req.image, pixel_size_um=req.pixel_size_um
        )
        out[held] = metrics.sample_bilinear(depth, pts[held, :2]) - pts[held, 2]
    return out


def _network_residuals(req: Request, prepared: _Folds) -> tuple[np.ndarray, np.ndarray | None]:
    """((N,) residuals µm, (N,) σ µm or None) of the network made without each fold: one pass
    over the mosaic, sampled at the contacts on the model's grid (or one pass per fold)."""
    predictor = req.predictor
    assert predictor is not None
    if prepared.mosaic is None:
        return _per_fold(req, prepared.split)
    cal, grid = predictor.calibration, predictor.model_shape(req.shape, req.pixel_size_um)
    depth, spread, head = uncertainty.ensemble_stats(predictor.run_pair, prepared.mosaic, req.tta)
    xy, pts = prepared.points[:, :2], prepared.points
    residual = metrics.sample_bilinear(depth.reshape(grid), xy) - pts[:, 2]
    if head is not None:
        at_head = metrics.sample_bilinear(head.reshape(grid), xy)
        return residual, uncertainty.head_sigma(at_head, cal.scale).astype(np.float64)
    at = None if spread is None else metrics.sample_bilinear(spread.reshape(grid), xy)
    dist_um = prepared.split.held_distance_px * predictor.card.pixel_size_um
    sigma = uncertainty.fallback_sigma(
        at, dist_um, cal.fallback(req.tta), cal.distance_power, cal.scale
    )
    return residual, np.asarray(sigma, np.float64)


def _per_fold(req: Request, split: folds.Folds) -> tuple[np.ndarray, np.ndarray | None]:
    """The network's residuals and σ with one full pass per fold (exact; the correction's)."""
    pts = req.cset.points
    residual = np.empty(len(pts), np.float64)
    sigma: np.ndarray | None = np.empty(len(pts), np.float64)
    for f in range(split.k):
        held = split.held(f)
        kinds = [k for k, h in zip(req.cset.kinds, held, strict=True) if not h]
        pred = req.network(ContactSet(pts[~held], kinds), {}, None)
        residual[held] = metrics.sample_bilinear(pred.depth, pts[held, :2]) - pts[held, 2]
        if pred.uncertainty is None or sigma is None:
            sigma = None
        else:
            sigma[held] = metrics.sample_bilinear(pred.uncertainty, pts[held, :2])
    return residual, sigma
