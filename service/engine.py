"""Transport-free inference: decode, validate, augment, ONNX Runtime, crop; plus the classical
fills and the contact planner. REST and gRPC receive one Engine and only translate. Beside it:
celldepth.engine_inputs (the request field checks), celldepth.engine_selfcheck (every answer's
check against its own held-out contacts, and ``method=auto``), celldepth.engine_plan
(planning), celldepth.engine_types (requests and results).

All CPU work runs on the engine's own thread pool behind bounded admission (``submit``), so the
event loop stays free and a full server refuses at once instead of queueing forever.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from celldepth import engine_inputs as inputs
from celldepth import engine_plan, engine_selfcheck
from celldepth.admission import Admission
from celldepth.core import baselines, contacts, uncertainty
from celldepth.core.errors import CellDepthError, FieldError, ModelError, NoNetworkModel, NotReady
from celldepth.core.warnings import input_in_doubt, request_warnings
from celldepth.engine_inputs import (
    AUTO,
    CLASSICAL,
    METHODS,
    NETWORK,
    PIXEL_SIZE_RANGE_UM,
    STRATEGIES,
)
from celldepth.engine_types import CompleteRequest, CompleteResult, PlanRequest, PlanResult
from celldepth.metrics import Metrics
from celldepth.runtime.predictor import Prediction, RunOptions
from celldepth.served import ModelSlot, ServedModel
from celldepth.settings import Settings

if TYPE_CHECKING:
    from celldepth.capture import Capture

log = logging.getLogger("celldepth.engine")
T = TypeVar("T")
R = TypeVar("R")
__all__ = [
    "AUTO",
    "CLASSICAL",
    "METHODS",
    "PIXEL_SIZE_RANGE_UM",
    "STRATEGIES",
    "CompleteRequest",
    "CompleteResult",
    "Engine",
    "PlanRequest",
    "PlanResult",
]


class Engine:
    """One served model (celldepth.served.ServedModel, if a model exists) shared by all requests
    of both transports; ``swap_model`` replaces it live."""

    def __init__(self, settings: Settings, metrics: Metrics | None = None) -> None:
        self.settings = settings
        self.metrics = metrics or Metrics()
        self.admission = Admission(settings.queue_size, settings.retry_after_s)
        self.metrics.track_inflight(lambda: float(self.admission.inflight))
        self.serving = ModelSlot(settings, self.metrics)  # the served model, swapped whole
        self._pool = ThreadPoolExecutor(settings.workers, thread_name_prefix="engine")
        # one answer pass per running request beside its self-check (celldepth.engine_selfcheck)
        self._helpers = ThreadPoolExecutor(settings.workers, thread_name_prefix="engine-pass")
        self._warm = threading.Event()
        self._draining = False
        self.capture: Capture | None = None
        if settings.capture_dir is not None:
            from celldepth.capture import Capture

            self.capture = Capture(settings.capture_dir, self.metrics)

    # -- lifecycle ---------------------------------------------------------------------------
    def load(self) -> None:
        """Open the model (if the file exists) and check its interface; ModelError if broken."""
        self.serving.load()

    def warm_up(self) -> None:
        """Run every code path once on a tiny input, then mark the engine ready.

        Raises ModelError if the model cannot run or answers with the wrong shape.
        """
        self.serving.warm(self._check)
        self._warm.set()
        self.metrics.ready.set(1)

    def swap_model(self, path: Path) -> tuple[ServedModel, ServedModel, float]:
        """Load and warm up ``path`` beside the served model, then serve it to requests admitted
        from now on; those admitted before finish on the old one. Readiness never drops.

        Returns (old, new, load + warm-up ms); raises SwapInProgress during another swap,
        ModelError (the old model keeps serving) if ``path`` cannot be loaded or warmed up.
        """
        return self.serving.swap(path, self._check)

    # -- the served model (one immutable snapshot; see celldepth.served) ------------------------
    @property
    def model(self) -> ServedModel:
        """The current snapshot. Read it once and use that object: card, predictor, tta,
        ref() and methods() of one snapshot agree with each other across a live swap."""
        return self.serving.current

    def _check(self, model: ServedModel) -> None:
        """Run the classical fill and ``model``'s network once on a tiny input; ModelError if the
        network fails or answers with the wrong shape."""
        where = model.card.path if model.card else self.settings.model
        shape = (64, 80)
        rng = np.random.default_rng(0)
        image = (rng.random(shape) * 255).astype(np.uint8)
        pts = np.array([[5, 5, 0.0], [70, 8, 1.0], [40, 60, 2.0], [10, 50, 0.5]], np.float64)
        baselines.fill("delaunay", pts, shape, image, pixel_size_um=model.pixel_size_um)
        if model.predictor is None:
            return
        try:
            cset = contacts.validate(pts, shape)
            depth = self._network(model, image, cset, model.pixel_size_um, {}, model.tta).depth
        except Exception as exc:
            raise ModelError(f"{where}: warm-up inference failed: {exc}") from exc
        if depth.shape != shape:
            raise ModelError(f"{where}: warm-up output {depth.shape} for input {shape}")

    @property
    def ready(self) -> bool:
        """Warm and not draining: what /readyz and gRPC health report."""
        return self._warm.is_set() and not self._draining

    def begin_drain(self) -> None:
        """Report not-ready from now on; admitted and arriving requests are still answered."""
        self._draining = True
        self.metrics.ready.set(0)

    def shutdown(self, grace_s: float) -> bool:
        """Stop admitting, wait up to grace_s for admitted requests; True if all finished."""
        self.begin_drain()
        self.admission.close()
        done = self.admission.wait_idle(grace_s)
        self._pool.shutdown(wait=done, cancel_futures=not done)
        self._helpers.shutdown(wait=done, cancel_futures=not done)
        if self.capture is not None:
            self.capture.close()
        return done

    # -- admission ---------------------------------------------------------------------------
    def submit(
        self, fn: Callable[[R, ServedModel], T], req: R, model: ServedModel | None = None
    ) -> Future[T]:
        """Admit (or raise Overloaded / NotReady at once) and run ``fn(req, model)`` on the
        engine pool (``model`` default: the snapshot current now, at admission)."""
        if not self._warm.is_set():
            raise NotReady("engine is warming up; retry in a moment")
        slot = self._counted(self.admission.try_acquire)
        try:
            fut = self._pool.submit(fn, req, model or self.model)
        except RuntimeError:
            slot.release()
            raise NotReady("server is shutting down") from None
        fut.add_done_callback(lambda _f: slot.release())
        return fut

    def precheck(self) -> None:
        """Raise what :meth:`submit` would at admission (Overloaded when full, NotReady when
        draining) without admitting, so a transport can refuse before reading a large body;
        counted in ``celldepth_rejected`` as refusals by submit are."""
        self._counted(self.admission.check)

    def _counted(self, admit: Callable[[], T]) -> T:
        try:
            return admit()
        except CellDepthError as exc:
            self.metrics.rejected.labels(type(exc).__name__.lower()).inc()
            raise

    # -- work (run on the pool) --------------------------------------------------------------
    def complete(self, req: CompleteRequest, model: ServedModel) -> CompleteResult:
        """Dense depth for one image + contacts with ``model`` (the snapshot the request was
        admitted with), checked against its own held-out contacts (celldepth.engine_selfcheck);
        raises core errors naming the bad field."""
        t: dict[str, float] = {}
        method = inputs.method(req.method)
        folds = inputs.folds(req.folds)
        px = inputs.pixel_size(req.pixel_size_um, model.pixel_size_um)
        image = inputs.image(req.image, self.settings, t)
        cset = inputs.contact_set(req.contacts, image.shape[:2], self.settings, t)
        if method in (NETWORK, AUTO) and model.predictor is not None:
            model.predictor.check_size(image.shape[:2], px, self.settings.max_pixels)
        elif method == NETWORK:
            raise _no_network()
        tta = inputs.tta(req.tta, model.tta) if method in (NETWORK, AUTO) else "none"
        notes = request_warnings(cset.points, image.shape[:2], px, req.pixel_size_um is not None)
        checked = engine_selfcheck.answer(
            engine_selfcheck.Request(
                image,
                cset,
                px,
                method,
                folds,
                model.predictor,
                tta,
                lambda c, times, norm: self._network(model, image, c, px, times, tta, norm),
                self._helpers,
                notes,
            ),
            t,
        )
        pred = checked.prediction
        depth = np.ascontiguousarray(pred.depth, dtype=np.float32)
        self.metrics.observe_stages(checked.method, t)
        if self.capture is not None:
            self.capture.submit(image, cset.points, cset.kinds, px, req.request_id)
        if checked.method == NETWORK and pred.uncertainty is None:
            notes.append(uncertainty.omitted_warning(depth.shape, self.answer_limit_bytes))
        if notes:
            codes = [n.code for n in notes]
            fields = {"request_id": req.request_id, "warnings": codes}
            log.warning("request warnings: %s", ", ".join(codes), extra={"fields": fields})
        held = checked.heldout
        # σ cannot see a mistake that puts the input in doubt: no confident frame estimate then
        mae = None if input_in_doubt(notes) else pred.expected_mae_um
        return CompleteResult(
            depth=depth,
            method=checked.method,
            contacts_used=len(cset.points),
            contacts_merged=int(cset.merged),
            pixel_size_um=px,
            model=model.ref(),
            request_id=req.request_id,
            timings_ms=t,
            tta=checked.tta,
            warnings=notes,
            uncertainty=pred.uncertainty,
            uncertainty_source=pred.source,
            expected_mae_um=mae if held is None else held.mae_um,
            heldout_mae_um=None if held is None else held.mae_um,
            heldout_mae_ci_um=None if held is None else (held.low_um, held.high_um),
            self_check=checked.report,
        )

    def plan(self, req: PlanRequest, model: ServedModel) -> PlanResult:
        """Contact targets for one image (x = column, y = row, integer pixels) with ``model``;
        see celldepth.engine_plan."""
        return engine_plan.plan(req, model, self.settings, self.metrics)

    @property
    def answer_limit_bytes(self) -> int:
        """The most a depth answer may carry (the gRPC message limit, for both transports)."""
        return int(self.settings.grpc_max_message_bytes)

    def _network(
        self,
        model: ServedModel,
        image: np.ndarray,
        cset: contacts.ContactSet,
        px: float,
        t: dict[str, float],
        tta: str,
        normalized: np.ndarray | None = None,
    ) -> Prediction:
        """The model's map float32 (H, W) µm (celldepth.runtime.predictor), stages timed into t,
        with its uncertainty σ (predict_full) unless depth + σ (8 bytes per pixel) exceed
        :attr:`answer_limit_bytes`; ``normalized``: the model-scale image normalized already
        (celldepth.core.preprocess.normalize_image), or None."""
        predictor = model.predictor
        if predictor is None:
            raise _no_network()
        h, w = image.shape[:2]
        options: RunOptions = {"tta": tta, "timings": t, "max_pixels": self.settings.max_pixels}
        if normalized is not None:
            options["normalized"] = normalized
        if 8 * h * w <= self.answer_limit_bytes:
            return predictor.predict_full(image, cset, px, **options)
        return Prediction(predictor.predict(image, cset, px, **options), None)


def _no_network() -> NoNetworkModel:
    return NoNetworkModel(
        f"no network model bundled; use method={AUTO} (the fills) or {', '.join(CLASSICAL)}",
        [FieldError("method", "network model not available on this server")],
    )
