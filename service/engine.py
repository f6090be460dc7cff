"""Transport-free inference: decode, validate, augment, ONNX Runtime, crop; plus the classical
fills and the contact planner. REST and gRPC receive one Engine and only translate. Beside it:
celldepth.engine_inputs (the request field checks), celldepth.engine_plan (planning),
celldepth.engine_types (requests and results).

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
from celldepth import engine_plan
from celldepth.admission import Admission
from celldepth.core import baselines, contacts, uncertainty
from celldepth.core.errors import CellDepthError, FieldError, ModelError, NoNetworkModel, NotReady
from celldepth.core.timing import stage
from celldepth.core.warnings import input_in_doubt, request_warnings
from celldepth.engine_inputs import CLASSICAL, METHODS, PIXEL_SIZE_RANGE_UM, STRATEGIES
from celldepth.engine_types import CompleteRequest, CompleteResult, PlanRequest, PlanResult
from celldepth.metrics import Metrics
from celldepth.runtime.predictor import Prediction
from celldepth.served import ModelSlot, ServedModel
from celldepth.settings import Settings

if TYPE_CHECKING:
    from celldepth.capture import Capture

log = logging.getLogger("celldepth.engine")
T = TypeVar("T")
R = TypeVar("R")
__all__ = [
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
        admitted with); raises core errors naming the bad field."""
        t: dict[str, float] = {}
        method = inputs.method(req.method)
        px = inputs.pixel_size(req.pixel_size_um, model.pixel_size_um)
        image = inputs.image(req.image, self.settings, t)
        cset = inputs.contact_set(req.contacts, image.shape[:2], self.settings, t)
        tta = inputs.tta(req.tta, model.tta) if method == "network" else "none"
        if method == "network":
            pred = self._network(model, image, cset, px, t, tta, full=True)
        else:
            with stage(t, "fill"):
                filled = baselines.fill(
                    method, cset.points, image.shape[:2], image, pixel_size_um=px
                )
                pred = Prediction(filled, None)
        depth = np.ascontiguousarray(pred.depth, dtype=np.float32)
        self.metrics.observe_stages(method, t)
        if self.capture is not None:
            self.capture.submit(image, cset.points, cset.kinds, px, req.request_id)
        notes = request_warnings(cset.points, image.shape[:2], px, req.pixel_size_um is not None)
        if method == "network" and pred.uncertainty is None:
            notes.append(uncertainty.omitted_warning(depth.shape, self.answer_limit_bytes))
        if notes:
            codes = [n.code for n in notes]
            fields = {"request_id": req.request_id, "warnings": codes}
            log.warning("request warnings: %s", ", ".join(codes), extra={"fields": fields})
        # σ cannot see a mistake that puts the input in doubt: no confident frame estimate then
        mae = None if input_in_doubt(notes) else pred.expected_mae_um
        return CompleteResult(
            depth=depth,
            method=method,
            contacts_used=len(cset.points),
            contacts_merged=int(cset.merged),
            pixel_size_um=px,
            model=model.ref(),
            request_id=req.request_id,
            timings_ms=t,
            tta=tta,
            warnings=notes,
            uncertainty=pred.uncertainty,
            uncertainty_source=pred.source,
            expected_mae_um=mae,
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
        full: bool = False,
    ) -> Prediction:
        """The model's map float32 (H, W) µm (celldepth.runtime.predictor), stages timed into t;
        with ``full`` also its uncertainty σ (predict_full), unless depth + σ (8 bytes per
        pixel) exceed :attr:`answer_limit_bytes`."""
        predictor = model.predictor
        if predictor is None:
            raise NoNetworkModel(
                f"no network model bundled; use method={CLASSICAL[0]} "
                f"(or {', '.join(CLASSICAL[1:])})",
                [FieldError("method", "network model not available on this server")],
            )
        h, w = image.shape[:2]
        limit = self.settings.max_pixels
        if full and 8 * h * w <= self.answer_limit_bytes:
            return predictor.predict_full(image, cset, px, tta=tta, timings=t, max_pixels=limit)
        depth = predictor.predict(image, cset, px, tta=tta, timings=t, max_pixels=limit)
        return Prediction(depth, None)
