"""Synthetic rig, part 3: micropipette contact detection on a true height map.

Per ``rig-facts.md`` ("Contact detection"): the reading is the maximum of the height over
the tip disc (the rim touches first on a slope; contact model ``tip_max``), plus noise
N(0, √(0.05² + (0.02·h)²)) µm,
minus a detection-lag bias U(0, 0.2) µm, quantized to the z step (0.05–0.2 µm, 0.1 typical).
Failures (≈ 5 % in all): missed contacts (point lost), penetration / late detection
(0.5–2 µm too low, never below the substrate), false early detection (0.2–0.5 µm too high),
and slips, three times likelier where |∇h| > 0.5, that read the height 0.5–1.5 µm
down-slope while the rig records the planned position. Substrate contacts read
0 ± 0.05 µm (the zero is anchored by averaging substrate touches: no lag, no quantization);
they may be slightly negative, as real readings are. ``kind`` is ``"substrate"`` where the
true height under the tip is below 0.05 µm, else ``"cell"``.

Two other contact models (:data:`CONTACT_MODELS`) bound the tip–cell interaction for
robustness: ``tip_mean``, the mean height over the tip disc (a soft cell that the tip
indents until the disc is loaded evenly), and ``point``, the height under the tip's centre
(a sharp tip or a height sensor of negligible footprint).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from celldepth.core.metrics import sample_bilinear

SUBSTRATE_MAX_UM = 0.05
STEEP_SLOPE = 0.5
# failure codes returned by simulate_contacts_detailed
OK, MISSED, PENETRATION, FALSE_EARLY, SLIP = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class FailureRates:
    """Per-contact probabilities of each failure (slip: on gentle slopes; ×3 where steep)."""

    missed: float = 0.025
    penetration: float = 0.01
    false_early: float = 0.0075
    slip: float = 0.005
    steep_factor: float = 3.0


CONTACT_MODELS = ("tip_max", "tip_mean", "point")


def tip_disc(pixel_size_um: float, tip_diameter_um: float) -> np.ndarray:
    """The tip footprint, uint8 (2k+1, 2k+1): pixels whose centres lie within r + 0.5 px of
    the tip centre, r = tip_diameter / pixel_size / 2 (3×3 minus corners at 20×)."""
    r = tip_diameter_um / pixel_size_um / 2.0 + 0.5
    k = int(np.floor(r))
    yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
    return (xx * xx + yy * yy <= r * r).astype(np.uint8)


def tip_max_map(height: np.ndarray, pixel_size_um: float, tip_diameter_um: float) -> np.ndarray:
    """Max of ``height`` (float32 (H, W) µm) over the tip disc centred on each pixel."""
    kernel = tip_disc(pixel_size_um, tip_diameter_um)
    return np.asarray(cv2.dilate(np.asarray(height, np.float32), kernel), np.float32)


def tip_height_map(
    height: np.ndarray, pixel_size_um: float, tip_diameter_um: float, model: str = "tip_max"
) -> np.ndarray:
    """Height (float32 (H, W) µm) at which the tip centred on each pixel makes contact.

    ``model``: ``tip_max`` (max over the disc), ``tip_mean`` (mean over the disc, edges
    replicated) or ``point`` (the height at the centre).
    """
    h = np.asarray(height, np.float32)
    if model == "tip_max":
        return tip_max_map(h, pixel_size_um, tip_diameter_um)
    if model == "tip_mean":
        kernel = tip_disc(pixel_size_um, tip_diameter_um).astype(np.float32)
        out = cv2.filter2D(h, -1, kernel / kernel.sum(), borderType=cv2.BORDER_REPLICATE)
        return np.asarray(out, np.float32)
    if model == "point":
        return h.copy()
    raise ValueError(f"model: must be one of {CONTACT_MODELS}, got {model!r}")


def _draw_failures(
    steep: np.ndarray, substrate: np.ndarray, rates: FailureRates, rng: np.random.Generator
) -> np.ndarray:
    """Failure code per contact (int8 (N,)); penetration only on cells."""
    n = steep.size
    slip = np.where(steep, rates.slip * rates.steep_factor, rates.slip)
    pen = np.where(substrate, 0.0, rates.penetration)
    edges = np.cumsum(
        np.stack([np.full(n, rates.missed), pen, np.full(n, rates.false_early), slip]), axis=0
    )
    u = rng.random(n)
    code = np.zeros(n, np.int8)
    for i, bound in enumerate(edges[::-1]):  # assign from the last class down
        code[u < bound] = 4 - i
    return code


def _readings(
    seen: np.ndarray, code: np.ndarray, z_step_um: float, rng: np.random.Generator
) -> np.ndarray:
    """Readings (N,) µm from the heights the tip met: noise, lag, z steps, failure offsets."""
    n = len(seen)
    noise = rng.normal(0.0, np.sqrt(0.05**2 + (0.02 * seen) ** 2))
    lag = rng.uniform(0.0, 0.2, n)
    reading = z_step_um * np.round((seen + noise - lag) / z_step_um)
    substrate = seen < SUBSTRATE_MAX_UM
    reading = np.where(substrate, rng.normal(0.0, 0.05, n), reading)
    floor = rng.normal(0.0, 0.05, n)  # a late detection stops at the substrate
    late = np.maximum(reading - rng.uniform(0.5, 2.0, n), floor)
    reading = np.where(code == PENETRATION, late, reading)
    return np.where(code == FALSE_EARLY, reading + rng.uniform(0.2, 0.5, n), reading)


def simulate_contacts_detailed(
    height: np.ndarray,
    targets: np.ndarray,
    rng: np.random.Generator,
    pixel_size_um: float = 0.293,
    tip_diameter_um: float = 0.5,
    z_step_um: float = 0.1,
    rates: FailureRates | None = None,
    model: str = "tip_max",
) -> tuple[np.ndarray, list[str], np.ndarray, np.ndarray]:
    """Like :func:`simulate_contacts`, also returning, for every planned target, its failure
    code (int8 (N,): OK, MISSED, PENETRATION, FALSE_EARLY, SLIP) and whether it was kept
    (bool (N,)).
    """
    rates = rates or FailureRates()
    if not 0.0 < z_step_um <= 1.0:
        raise ValueError(f"z_step_um: must be in (0, 1], got {z_step_um}")
    tg = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
    h, w = height.shape
    if len(tg) and ((tg < 0).any() or (tg[:, 0] > w - 1).any() or (tg[:, 1] > h - 1).any()):
        raise ValueError("targets: every x must be in [0, W-1] and y in [0, H-1]")
    hmax = tip_height_map(height, pixel_size_um, tip_diameter_um, model)
    xi, yi = np.round(tg[:, 0]).astype(int), np.round(tg[:, 1]).astype(int)
    true_h = hmax[yi, xi].astype(np.float64)
    grads = np.gradient(np.asarray(height, np.float64), pixel_size_um)
    gy, gx = np.asarray(grads[0]), np.asarray(grads[1])
    sx, sy = gx[yi, xi], gy[yi, xi]
    slope = np.hypot(sx, sy)
    code = _draw_failures(slope > STEEP_SLOPE, true_h < SUBSTRATE_MAX_UM, rates, rng)
    # a slip slides the tip down-slope and reads the height there
    shift = rng.uniform(0.5, 1.5, len(tg)) / pixel_size_um / np.maximum(slope, 1e-9)
    slipped = sample_bilinear(hmax, np.column_stack([tg[:, 0] - sx * shift, tg[:, 1] - sy * shift]))
    seen = np.where(code == SLIP, slipped, true_h)
    reading = _readings(seen, code, z_step_um, rng)
    keep = code != MISSED
    kinds = ["substrate" if t < SUBSTRATE_MAX_UM else "cell" for t in true_h[keep]]
    points = np.column_stack([tg[keep], reading[keep]]).astype(np.float64)
    return points, kinds, code, keep


def simulate_contacts(
    height: np.ndarray,
    targets: np.ndarray,
    rng: np.random.Generator,
    pixel_size_um: float = 0.293,
    tip_diameter_um: float = 0.5,
    z_step_um: float = 0.1,
    rates: FailureRates | None = None,
    model: str = "tip_max",
) -> tuple[np.ndarray, list[str]]:
    """Measured contacts at planned ``targets`` on a true ``height`` map.

    ``height`` float32 (H, W) µm; ``targets`` (N, 2) x (column), y (row) in pixels;
    ``model`` one of :data:`CONTACT_MODELS`.
    Returns ``points`` (M, 3) float64 x, y (px, the planned position), height_um (the
    reading), M ≤ N after missed contacts, and ``kinds`` (M,) "cell" | "substrate".
    """
    points, kinds, _, _ = simulate_contacts_detailed(
        height, targets, rng, pixel_size_um, tip_diameter_um, z_step_um, rates, model
    )
    return points, kinds
