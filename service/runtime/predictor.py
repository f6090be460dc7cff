"""The network pipeline: (image, validated contacts, pixel size) -> height map µm.

One definition used by the engine and by evaluation and tuning (celldepth.training.eval,
celldepth.training.tuning,
benchmarks), so what is scored is what is served:

1. rescale image and contacts to the model's pixel size (celldepth.core.rescale), after checking
   the scaled size against ``max_pixels`` without allocating anything;
2. network inputs (celldepth.core.preprocess.network_inputs: normalized image, local spread,
   global fill), with the model's tip diameter and preprocessing flags;
3. per pass of the test-time ensemble (celldepth.core.symmetry): pad to the model's multiple,
   one ONNX Runtime run, crop back; the passes' mean;
4. the contact-consistency correction the model ships with (celldepth.core.residual), if any;
5. resample the map back to the request's (H, W).

:meth:`Predictor.predict_full` also returns the per-pixel uncertainty (celldepth.core.uncertainty:
the network's ``uncertainty`` output when it has one, else the ensemble-spread fallback), with
the calibration of the model's metadata key ``uncertainty`` or of its sidecar
``NAME.uncertainty.json`` (which must name the model's sha256).

Each step is timed into a ``timings`` dict (ms per stage name: rescale, augment, infer,
correct, restore, uncertainty), the names the engine's metrics report.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypedDict, Unpack

import numpy as np

from celldepth.core import preprocess, rescale, residual, symmetry, uncertainty
from celldepth.core.contacts import ContactSet
from celldepth.core.errors import FieldError, InvalidInput, ModelError
from celldepth.core.timing import stage
from celldepth.runtime.card import ModelCard, decode_metadata
from celldepth.runtime.session import SHRINK_ABOVE_PIXELS, load_model, shrink_run_options

log = logging.getLogger("celldepth.engine")


class RunOptions(TypedDict, total=False):
    """Keyword options of :meth:`Predictor.predict` and :meth:`Predictor.predict_raw`."""

    tta: (
        str | None
    )  # test-time ensemble mode (celldepth.core.symmetry.MODES); None: the predictor's
    timings: dict[str, float]  # ms per stage are added here
    max_pixels: int | None  # refuse a model-scale frame over this many pixels (before resampling)
    uncertainty: bool  # also keep the ensemble's spread and the head's σ (predict_full sets it)
    normalized: np.ndarray  # the model-scale image, normalized before (reused, not recomputed)


@dataclass
class ModelScaleMap:
    """The network's answer on the model's grid, before the correction.

    depth (h, w) float32 µm; points (N, 3) x, y (model px), height µm; sparse, weight (h, w)
    float32 (µm, [0, 1]): the local-spread inputs the correction needs; shape: the request
    image's (H, W); spread, head (h, w) float32 µm or None: the ensemble passes' standard
    deviation and the mean of the network's ``uncertainty`` output (kept only when asked for);
    tta: the ensemble mode that ran.
    """

    depth: np.ndarray
    points: np.ndarray
    sparse: np.ndarray
    weight: np.ndarray
    shape: tuple[int, int]
    spread: np.ndarray | None = None
    head: np.ndarray | None = None
    tta: str = "none"


@dataclass
class Prediction:
    """depth float32 (H, W) µm; uncertainty float32 (H, W) µm (Laplace σ: E|error| = σ) or
    None; source: where σ came from (celldepth.core.uncertainty.SOURCES)."""

    depth: np.ndarray
    uncertainty: np.ndarray | None
    source: str = "none"

    @property
    def expected_mae_um(self) -> float | None:
        """Mean of the calibrated expected |error| over the frame (µm); None without σ."""
        return None if self.uncertainty is None else uncertainty.expected_mae_um(self.uncertainty)


class Predictor:
    """One ONNX Runtime session and its model card, run as the service runs it.

    ``tta`` (the ensemble mode) and ``residual`` (the correction, None: off) start as the
    model's own and may be set, e.g. by celldepth.training.tuning.residual_sweep.
    """

    def __init__(self, session: Any, card: ModelCard) -> None:
        self.session = session
        self.card = card
        self.tta: str = card.tta
        self.residual: residual.ResidualCorrection | None = card.residual
        self._shrink: Any = None  # RunOptions of frames over SHRINK_ABOVE_PIXELS, made on first use
        self.has_head = uncertainty.HEAD_OUTPUT in card.outputs
        self.calibration = load_calibration(card)

    @classmethod
    def open(cls, path: str | Path, threads: int = 0) -> Predictor:
        """The model at ``path`` (celldepth.runtime.session.load_model; ModelError if unusable)."""
        session, card = load_model(Path(path), threads)
        return cls(session, card)

    def metadata(self) -> dict[str, Any]:
        """The ONNX file's own metadata_props, JSON values decoded (no sidecar card)."""
        return decode_metadata(dict(self.session.get_modelmeta().custom_metadata_map))

    def model_shape(self, shape: tuple[int, int], pixel_size_um: float) -> tuple[int, int]:
        """(h, w) of an image of ``shape`` (H, W) at ``pixel_size_um`` on the model's grid."""
        return rescale.model_shape(shape, pixel_size_um, self.card.pixel_size_um)

    def check_size(self, shape: tuple[int, int], pixel_size_um: float, max_pixels: int) -> None:
        """InvalidInput naming ``pixel_size_um`` if the model-scale frame exceeds max_pixels."""
        h, w = self.model_shape(shape, pixel_size_um)
        if h * w > max_pixels:
            reason = f"is {w}x{h} at the model's pixel size, over max_pixels"
            raise InvalidInput(f"image {reason}", [FieldError("pixel_size_um", reason)])

    def predict(
        self,
        image: np.ndarray,
        contacts: ContactSet,
        pixel_size_um: float,
        **options: Unpack[RunOptions],
    ) -> np.ndarray:
        """Image (H, W[, C]) and contacts validated against it (celldepth.core.contacts.validate)
        at ``pixel_size_um`` -> float32 (H, W) µm, with the :attr:`residual` correction."""
        t = options.setdefault("timings", {})
        raw = self.predict_raw(image, contacts, pixel_size_um, **options)
        return self.finish(raw, self.residual, t)

    def predict_raw(
        self,
        image: np.ndarray,
        contacts: ContactSet,
        pixel_size_um: float,
        **options: Unpack[RunOptions],
    ) -> ModelScaleMap:
        """Steps 1-3 of the module docstring: the ensemble's map on the model's grid."""
        t = options.get("timings", {})
        tta = options.get("tta") or self.tta
        max_pixels = options.get("max_pixels")
        card = self.card
        shape = (int(image.shape[0]), int(image.shape[1]))
        if max_pixels is not None:
            self.check_size(shape, pixel_size_um, max_pixels)
        with stage(t, "rescale"):
            img, pts = rescale.to_model_scale(
                image, contacts.points, pixel_size_um, card.pixel_size_um
            )
        with stage(t, "augment"):
            inputs = preprocess.network_inputs(
                img,
                pts,
                card.tip_diameter_um,
                card.pixel_size_um,
                card.use_local,
                card.use_global,
                options.get("normalized"),
            )
        spread = head = None
        with stage(t, "infer"):
            if options.get("uncertainty"):
                out, spread, head = uncertainty.ensemble_stats(self.run_pair, inputs, tta)
            else:
                out = symmetry.ensemble(self.run_once, inputs, tta)
        grid = img.shape[:2]
        depth = np.asarray(out, dtype=np.float32).reshape(grid)
        spread = None if spread is None else spread.reshape(grid)
        head = None if head is None else head.reshape(grid)
        return ModelScaleMap(
            depth, pts, inputs["sparse"], inputs["weight"], shape, spread, head, tta
        )

    def predict_full(
        self,
        image: np.ndarray,
        contacts: ContactSet,
        pixel_size_um: float,
        **options: Unpack[RunOptions],
    ) -> Prediction:
        """:meth:`predict` plus the calibrated uncertainty σ float32 (H, W) µm (module doc)."""
        t = options.setdefault("timings", {})
        options["uncertainty"] = True
        raw = self.predict_raw(image, contacts, pixel_size_um, **options)
        depth = self.finish(raw, self.residual, t)
        with stage(t, "uncertainty"):
            sigma, source = self.sigma(raw)
            sigma = rescale.from_model_scale(sigma, raw.shape)
        return Prediction(depth, np.asarray(sigma, np.float32), source)

    def sigma(self, raw: ModelScaleMap) -> tuple[np.ndarray, str]:
        """(σ float32 (h, w) µm on the model's grid, its source) for a map kept with spread."""
        cal = self.calibration
        if raw.head is not None:
            return uncertainty.head_sigma(raw.head, cal.scale), "head"
        dist = uncertainty.contact_distance_um(raw.points, raw.depth.shape, self.card.pixel_size_um)
        sigma = uncertainty.fallback_sigma(
            raw.spread, dist, cal.fallback(raw.tta), cal.distance_power, cal.scale
        )
        return sigma, "ensemble-spread"

    def finish(
        self,
        raw: ModelScaleMap,
        post: residual.ResidualCorrection | None,
        timings: dict[str, float] | None = None,
    ) -> np.ndarray:
        """Steps 4-5: apply ``post`` on the model's grid, resample to float32 (H, W) µm."""
        t = {} if timings is None else timings
        depth = raw.depth
        if post is not None:
            with stage(t, "correct"):
                depth = residual.correct(depth, raw.points, raw.sparse, raw.weight, post)
        with stage(t, "restore"):
            depth = rescale.from_model_scale(depth, raw.shape)
        return np.asarray(depth, dtype=np.float32)

    def run_once(self, inputs: dict[str, np.ndarray]) -> np.ndarray:
        """One ONNX pass: pad the (1, 1, h, w) inputs, run, crop -> float32 (1, 1, h, w) µm."""
        return self._run(["depth"], inputs)[0]

    def run_pair(self, inputs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`run_once` that also returns the ``uncertainty`` output (None without a head)."""
        if not self.has_head:
            return self.run_once(inputs), None
        depth, sigma = self._run(["depth", uncertainty.HEAD_OUTPUT], inputs)
        return depth, sigma

    def _run(self, names: list[str], inputs: dict[str, np.ndarray]) -> list[np.ndarray]:
        """Pad, run the graph for the outputs ``names``, crop each -> float32 (1, 1, h, w)."""
        padded, size = preprocess.pad_inputs(inputs, self.card.pad_multiple)
        feed = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in padded.items()}
        options = None
        if size[0] * size[1] > SHRINK_ABOVE_PIXELS:
            self._shrink = self._shrink or shrink_run_options()
            options = self._shrink
        outs = self.session.run(names, feed, options)
        return [np.asarray(preprocess.crop(o, size), dtype=np.float32) for o in outs]


def sidecar_path(model_path: str | Path) -> Path:
    """Where a model's uncertainty sidecar lives: ``NAME.onnx`` -> ``NAME.uncertainty.json``."""
    return Path(model_path).with_suffix(".uncertainty.json")


def load_calibration(card: ModelCard) -> uncertainty.Calibration:
    """The model's uncertainty calibration: metadata ``uncertainty``, else a sidecar naming the
    model's sha256, else uncalibrated defaults. ModelError if the one found is malformed."""
    data: object = card.metadata.get("uncertainty")
    where = f"{card.path}: metadata 'uncertainty'"
    # A predictor built in memory (a torch checkpoint in the sweeps) has no file, so no sidecar.
    side = sidecar_path(card.path) if str(card.path) else None
    if data is None and side is not None and side.is_file():
        where = str(side)
        try:
            data = json.loads(side.read_text())
        except ValueError as exc:
            raise ModelError(f"{where}: not JSON: {exc}") from None
        if not isinstance(data, dict) or data.get("model_sha256") != card.sha256:
            log.warning("%s is for another model (sha256 differs): uncalibrated σ", side)
            data = None
    if data is None:
        return uncertainty.Calibration()
    try:
        return uncertainty.from_json(data, where)
    except ValueError as exc:
        raise ModelError(str(exc)) from None
