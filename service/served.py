"""The served model as one immutable snapshot, so that a live swap is one reference assignment.

A :class:`ServedModel` holds the model card, the predictor (its ONNX Runtime session) and the
test-time ensemble requests run with by default. The engine keeps exactly one current snapshot;
a request takes the snapshot current at its admission and is handed it explicitly
(``Engine.complete(req, model)``, ``Engine.plan(req, model)``), so it uses one model to its end
(card, predictor, ensemble, the model reference of its answer), whatever swaps meanwhile. A swap
loads and warms the new model beside the old one and then replaces the reference
(celldepth.engine.Engine.swap_model); the old ORT session is freed when its last request is done.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from celldepth.core.errors import ModelError, SwapInProgress
from celldepth.engine_inputs import AUTO, CLASSICAL, METHODS
from celldepth.metrics import Metrics
from celldepth.runtime.card import DEFAULT_PIXEL_SIZE_UM, DEFAULT_TIP_DIAMETER_UM, ModelCard
from celldepth.runtime.predictor import Predictor
from celldepth.settings import Settings

log = logging.getLogger("celldepth.engine")
NO_MODEL = {"name": "none", "version": "none", "sha256": ""}


@dataclass(frozen=True)
class ServedModel:
    """One model as served: card and predictor (both None: no network model) and ``tta``,
    the test-time ensemble of requests that name none (the setting, else the model's own)."""

    card: ModelCard | None
    predictor: Predictor | None
    tta: str

    @classmethod
    def empty(cls, settings: Settings) -> ServedModel:
        """No network model: classical methods only."""
        return cls(None, None, settings.tta if settings.tta != "model" else "none")

    @property
    def network_available(self) -> bool:
        return self.predictor is not None

    def methods(self) -> list[str]:
        """The methods a request may name with this model (the network only when present)."""
        return list(METHODS) if self.network_available else [AUTO, *CLASSICAL]

    @property
    def version(self) -> str:
        return self.card.version if self.card else NO_MODEL["version"]

    @property
    def pixel_size_um(self) -> float:
        """The model's pixel size, µm per pixel (the default without a model)."""
        return self.card.pixel_size_um if self.card else DEFAULT_PIXEL_SIZE_UM

    @property
    def tip_diameter_um(self) -> float:
        return self.card.tip_diameter_um if self.card else DEFAULT_TIP_DIAMETER_UM

    def ref(self) -> dict[str, str]:
        """{name, version, sha256}: what every answer names as the model that computed it."""
        if self.card is None:
            return dict(NO_MODEL)
        return {"name": self.card.name, "version": self.card.version, "sha256": self.card.sha256}

    def describe(self) -> str:
        """'name version (sha256 prefix)' for log lines."""
        ref = self.ref()
        return f"{ref['name']} {ref['version']} ({ref['sha256'][:12] or 'no file'})"


def open_model(path: Path, settings: Settings) -> ServedModel:
    """The model at ``path`` opened with the settings' threads and ensemble (not yet warmed up).

    Raises ModelError naming the file and the reason (missing, not ONNX, wrong inputs or
    outputs, bad metadata).
    """
    try:
        found = path.is_file()
    except (OSError, ValueError) as exc:  # e.g. a name too long, a NUL byte
        raise ModelError(f"{path}: cannot be read: {exc}") from None
    if not found:
        raise ModelError(f"{path}: no such file")
    predictor = Predictor.open(path, settings.threads)
    card = predictor.card
    tta = settings.tta if settings.tta != "model" else card.tta
    return ServedModel(card, predictor, tta)


class ModelSlot:
    """The current snapshot of one engine, replaced whole: ``swap`` loads and checks the new
    model beside the old, then assigns ``current``; a lock admits one swap (or the start's
    warm-up) at a time."""

    def __init__(self, settings: Settings, metrics: Metrics) -> None:
        self.settings = settings
        self.metrics = metrics
        self.current = ServedModel.empty(settings)
        self._lock = threading.Lock()
        metrics.set_model(self.current.ref())

    def load(self) -> None:
        """Open the setting's model (if the file exists); ModelError if it is broken."""
        path = self.settings.model
        if not path.is_file():
            log.warning("no network model at %s: method=network answers 503", path)
            return
        self.current = open_model(path, self.settings)
        self.metrics.set_model(self.current.ref())
        log.info(
            "model %s loaded, test-time ensemble %s", self.current.describe(), self.current.tta
        )

    def warm(self, check: Callable[[ServedModel], None]) -> None:
        """Run ``check`` on the current model, with swaps held off meanwhile."""
        with self._lock:
            check(self.current)

    def swap(
        self, path: Path, check: Callable[[ServedModel], None]
    ) -> tuple[ServedModel, ServedModel, float]:
        """Open ``path``, ``check`` it (the warm-up), then make it current.

        Returns (old, new, load + check ms). Raises SwapInProgress while another swap or the
        warm-up runs, ModelError (logged as a warning; ``current`` unchanged) if ``path`` fails
        either step.
        """
        if not self._lock.acquire(blocking=False):
            raise SwapInProgress("another model swap is in progress; retry when it has finished")
        try:
            start, old = time.perf_counter(), self.current
            try:
                new = open_model(path, self.settings)
                check(new)
            except ModelError as exc:
                self.metrics.model_swaps.labels("failed").inc()
                # warning: the caller answers for it (the admin route's 422, SIGHUP's error line)
                log.warning("model swap failed, still serving %s: %s", old.describe(), exc)
                raise
            self.current = new
            self.metrics.set_model(new.ref())
            self.metrics.model_swaps.labels("ok").inc()
        finally:
            self._lock.release()
        load_ms = (time.perf_counter() - start) * 1000.0
        log_swap(old, new, load_ms)
        return old, new, load_ms


def log_swap(old: ServedModel, new: ServedModel, load_ms: float) -> None:
    """One info line per swap: old -> new name, version and sha256."""
    fields = {"old_model": old.ref(), "new_model": new.ref(), "load_ms": round(load_ms, 1)}
    log.info("model swapped: %s -> %s", old.describe(), new.describe(), extra={"fields": fields})
