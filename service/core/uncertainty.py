"""Per-pixel uncertainty of a completed height map: a Laplace scale σ (µm) per pixel.

The error e = map − true height at a pixel is modelled as Laplace(0, σ): E|e| = σ, the median
of |e| is σ·ln 2 and the central interval ±σ·ln(1/(1−p)) holds it with probability p. Two
sources (``SOURCES``; every answer says which one it used):

- ``head``: the network has a second output ``uncertainty`` (a σ head trained with a Laplace
  negative log-likelihood at held-out contacts, training/loop/losses.py); the passes of the
  test-time ensemble are averaged like the depth and multiplied by the calibrated ``scale``.
- ``ensemble-spread``: the fallback for a network without that head::

      σ = scale · (a · spread + b · d_um ** p)

  ``spread`` (µm) is the standard deviation of the test-time ensemble's passes (the
  symmetry.MODES copies of the scene: where the mirrored scenes disagree, the network is
  guessing); ``d_um`` is the distance to the nearest given contact in µm (the map is pinned at
  contacts and drifts away from them). Both vanish at a contact, so σ does too. With one pass
  (tta ``none``) the spread is absent and only the distance term remains; ``a``, ``b`` are fitted
  per ensemble mode, ``p`` once. ``none``: no uncertainty (classical methods).

Calibration (:class:`Calibration`) comes from the model's ONNX metadata key ``uncertainty``
(written by ``celldepth-train calibrate``) or else from a sidecar ``NAME.uncertainty.json``
beside the model that names the model's sha256. It is fitted on held-out contacts of a
development set only (celldepth.training.tuning.calibrate): never on test sets, never on dense
truth.

Per request the self-check (celldepth.engine_selfcheck) rescales σ once more from the request's
own held-out contacts by split conformal prediction (:func:`conformal_quantile`,
:func:`conformal_scale`): the factor that makes the 90 % interval hold there.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from celldepth.core import symmetry
from celldepth.core.warnings import RequestWarning

SOURCES = ("head", "ensemble-spread", "none")
HEAD_OUTPUT = "uncertainty"  # the ONNX output name of a network's σ head
DISTRIBUTION = "laplace"
SIGMA_FLOOR_UM = 1e-3  # numerical floor: σ is never exactly 0 (log-likelihoods stay finite)
LN2 = math.log(2.0)


@dataclass(frozen=True)
class FallbackTerms:
    """Weights of the ensemble-spread fallback for one ensemble mode: σ = a·spread + b·d_um^p."""

    spread: float = 1.0  # a (dimensionless)
    distance: float = 0.1  # b (µm per µm^p)


@dataclass(frozen=True)
class Calibration:
    """How raw uncertainty becomes a calibrated Laplace σ (µm).

    ``scale`` multiplies the head's output (source ``head``) or the fallback's σ; ``terms``
    holds the fallback's weights per tta mode and ``distance_power`` its p. ``fitted_on``
    records what the fit used (data folder, scenes, contact counts, held-out contacts).
    The defaults are uncalibrated placeholders (``calibrated`` False).
    """

    scale: float = 1.0
    terms: Mapping[str, FallbackTerms] = field(default_factory=dict)
    distance_power: float = 0.5
    fitted_on: Mapping[str, Any] = field(default_factory=dict)
    calibrated: bool = False

    def fallback(self, mode: str) -> FallbackTerms:
        """The weights of ``mode`` (the nearest fitted mode with as many or fewer passes)."""
        order = list(symmetry.MODES)
        for name in reversed(order[: order.index(symmetry.check_mode(mode)) + 1]):
            if name in self.terms:
                return self.terms[name]
        return FallbackTerms()

    def to_json(self, source: str) -> dict[str, Any]:
        """The metadata / sidecar object (``from_json`` reads it back)."""
        out: dict[str, Any] = {"distribution": DISTRIBUTION, "source": source, "scale": self.scale}
        if self.terms:
            out["fallback"] = {
                "distance_power": self.distance_power,
                "terms": {
                    k: {"spread": t.spread, "distance": t.distance} for k, t in self.terms.items()
                },
            }
        out["fitted_on"] = dict(self.fitted_on)
        return out


def _number(data: Mapping[str, Any], key: str, default: float, where: str) -> float:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where}.{key}: must be a finite number, got {value!r}")
    if value < 0:
        raise ValueError(f"{where}.{key}: must be ≥ 0, got {value!r}")
    return float(value)


def from_json(data: object, where: str = "uncertainty") -> Calibration:
    """A Calibration from its JSON object; ValueError naming the bad key."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected an object, got {type(data).__name__}")
    if data.get("distribution", DISTRIBUTION) != DISTRIBUTION:
        raise ValueError(f"{where}.distribution: must be {DISTRIBUTION!r}")
    fb = data.get("fallback") or {}
    if not isinstance(fb, Mapping):
        raise ValueError(f"{where}.fallback: expected an object")
    terms: dict[str, FallbackTerms] = {}
    for mode, t in (fb.get("terms") or {}).items():
        name = symmetry.check_mode(mode, f"{where}.fallback.terms")
        if not isinstance(t, Mapping):
            raise ValueError(f"{where}.fallback.terms.{mode}: expected an object")
        at = f"{where}.fallback.terms.{mode}"
        terms[name] = FallbackTerms(_number(t, "spread", 1.0, at), _number(t, "distance", 0.1, at))
    fitted = data.get("fitted_on") or {}
    return Calibration(
        scale=_number(data, "scale", 1.0, where),
        terms=terms,
        distance_power=_number(fb, "distance_power", 0.5, f"{where}.fallback"),
        fitted_on=dict(fitted) if isinstance(fitted, Mapping) else {},
        calibrated=True,
    )


def _inverse_pair(
    sym: symmetry.Symmetry, out: tuple[np.ndarray, np.ndarray | None]
) -> tuple[np.ndarray, np.ndarray | None]:
    """A (depth, σ or None) pass mapped back to the input grid."""
    depth, head = out
    return sym.inverse(np.asarray(depth)), None if head is None else sym.inverse(np.asarray(head))


def ensemble_stats(
    run: Callable[[dict[str, np.ndarray]], tuple[np.ndarray, np.ndarray | None]],
    inputs: dict[str, np.ndarray],
    mode: str,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The test-time ensemble (celldepth.core.symmetry) with its spread.

    run: inputs (..., H', W') -> (depth, head σ or None), each (..., H', W') µm.
    Returns float32 (..., H, W): the passes' mean depth (the same numbers as
    :func:`symmetry.ensemble`), their standard deviation (None for a single pass) and the mean
    head σ (None when ``run`` gives none). Extra memory: one float64 map per statistic.
    """
    syms = symmetry.MODES[symmetry.check_mode(mode)]
    if len(syms) == 1:
        depth, head = run(inputs)
        return np.asarray(depth, np.float32), None, _f32(head)
    total = squares = head_total = None
    for depth, head in symmetry.passes(run, inputs, mode, symmetry.Symmetry.forward, _inverse_pair):
        out = np.asarray(depth).astype(np.float64)
        total = out if total is None else total + out
        squares = out * out if squares is None else squares + out * out
        if head is not None:
            h = np.asarray(head).astype(np.float64)
            head_total = h if head_total is None else head_total + h
    assert total is not None and squares is not None
    n = len(syms)
    mean = total / n
    var = np.maximum(squares / n - mean * mean, 0.0)
    head_mean = None if head_total is None else head_total / n
    return mean.astype(np.float32), np.sqrt(var).astype(np.float32), _f32(head_mean)


def _f32(arr: np.ndarray | None) -> np.ndarray | None:
    return None if arr is None else np.asarray(arr, np.float32)


def contact_distance_um(
    points: np.ndarray, shape: tuple[int, int], pixel_size_um: float
) -> np.ndarray:
    """Distance (float32 (H, W) µm) of every pixel to the nearest contact (N, >=2) x, y px.

    Contacts are rounded to their pixel (clipped into the frame); with none, every pixel is as
    far as the frame's diagonal.
    """
    h, w = shape
    pts = np.asarray(points, np.float64)
    if pts.size == 0:
        return np.full(shape, math.hypot(h, w) * pixel_size_um, np.float32)
    free = np.full(shape, 255, np.uint8)
    xi = np.clip(np.rint(pts[:, 0]).astype(np.int64), 0, w - 1)
    yi = np.clip(np.rint(pts[:, 1]).astype(np.int64), 0, h - 1)
    free[yi, xi] = 0
    dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.asarray(dist * pixel_size_um, np.float32)


def fallback_sigma(
    spread: np.ndarray | None,
    distance_um: np.ndarray,
    terms: FallbackTerms,
    distance_power: float,
    scale: float = 1.0,
) -> np.ndarray:
    """σ = scale·(a·spread + b·d^p) (float32 (H, W) µm ≥ SIGMA_FLOOR_UM); spread None = 0."""
    sigma = terms.distance * np.power(distance_um.astype(np.float64), float(distance_power))
    if spread is not None:
        sigma += terms.spread * spread.astype(np.float64)
    sigma *= scale
    return np.maximum(sigma, SIGMA_FLOOR_UM).astype(np.float32)


def head_sigma(head: np.ndarray, scale: float) -> np.ndarray:
    """The head's σ times the calibrated scale (float32 µm ≥ SIGMA_FLOOR_UM)."""
    return np.maximum(np.asarray(head, np.float32) * np.float32(scale), np.float32(SIGMA_FLOOR_UM))


def expected_mae_um(sigma: np.ndarray) -> float:
    """The frame's expected mean absolute error (µm): for Laplace errors E|e| = σ."""
    return float(np.mean(sigma, dtype=np.float64))


def interval_half_width(sigma: np.ndarray | float, coverage: float) -> np.ndarray | float:
    """Half-width (µm) of the central Laplace interval holding the error with ``coverage``."""
    if not 0.0 < coverage < 1.0:
        raise ValueError(f"coverage: must be in (0, 1), got {coverage}")
    return np.asarray(sigma) * -math.log(1.0 - coverage)


def conformal_quantile(scores: np.ndarray, coverage: float) -> float:
    """The split-conformal quantile of ``scores`` (n,) at ``coverage`` p: the k-th smallest
    score with k = ceil((n + 1)·p) (the finite-sample rule), +inf when k > n (too few scores
    to promise p). For a new score exchangeable with these, P(score <= quantile) >= p."""
    if not 0.0 < coverage < 1.0:
        raise ValueError(f"coverage: must be in (0, 1), got {coverage}")
    z = np.sort(np.asarray(scores, np.float64).reshape(-1))
    k = math.ceil((len(z) + 1) * coverage)
    return float(z[k - 1]) if 1 <= k <= len(z) else math.inf


def conformal_scale(errors: np.ndarray, sigma: np.ndarray, coverage: float) -> float:
    """The factor c that makes the Laplace interval ±c·σ·ln(1/(1−p)) of coverage p hold by
    split conformal prediction: errors (n,) µm, σ (n,) µm at the same points, c = the
    :func:`conformal_quantile` of |error|/σ divided by ln(1/(1−p)) (+inf with too few)."""
    ratio = np.abs(np.asarray(errors, np.float64)) / np.maximum(sigma, SIGMA_FLOOR_UM)
    return conformal_quantile(ratio, coverage) / float(interval_half_width(1.0, coverage))


def omitted_warning(shape: tuple[int, int], limit_bytes: int) -> RequestWarning:
    """The ``uncertainty_omitted`` warning: two float32 maps of ``shape`` exceed the answer
    limit, so the answer carries the depth alone."""
    h, w = shape
    return RequestWarning(
        "uncertainty_omitted",
        f"the uncertainty map was not computed: depth + uncertainty for {w}x{h} px would be "
        f"{8 * h * w} bytes, over the answer limit of {limit_bytes} bytes",
    )
