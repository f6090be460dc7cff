"""Appearance randomization of a training image that keeps its geometry.

A network trained on one renderer learns that renderer's intensity → height mapping. These
transforms change how the same cells *look* — as other optics, focus, cameras and
illumination would — while every pixel stays where it is, so the contacts and heights still
fit. Each is drawn per sample with its own probability (TrainConfig ``jitter_*``; 0 draws
nothing from the generator, so a config without them reproduces older runs exactly):

- ``tone``: a random monotone tone curve (camera response, LUTs, saturation): 6 knots with
  Dirichlet increments, applied by linear interpolation;
- ``relief``: a directional derivative of the Gaussian-smoothed image at a random angle and
  scale (σ 0.7–2.5 px) mixed in with weight 0.3–1 (DIC / Hoffman shadow-cast relief,
  oblique illumination), so outlines appear as one-sided bright/dark pairs;
- ``bandpass``: ``I + b·(I − G_σ * I)`` with σ 2–12 px and b in [−0.7, 2.0] (phase-contrast
  halos and unsharp masking for b > 0, a softer, low-passed look for b < 0);
- ``illum``: a multiplicative illumination field 1 + g·(linear ramp) − v·r² (g up to ±0.3,
  v 0–0.3) and an additive low-frequency veil (stray light) up to 0.1.

Input and output: grey float32 (H, W) in [0, 1]; the output is stretched back to [0, 1]
between its 0.5th and 99.5th percentiles where a transform changed the range.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class AppearanceSpec:
    """Probabilities of each transform per sample (module docstring)."""

    tone: float = 0.0
    relief: float = 0.0
    bandpass: float = 0.0
    illum: float = 0.0

    @property
    def active(self) -> bool:
        return max(self.tone, self.relief, self.bandpass, self.illum) > 0.0


def _stretch(img: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(img[::4, ::4], (0.5, 99.5))
    if hi - lo < 1e-6:
        return np.clip(img, 0.0, 1.0).astype(np.float32)
    return np.clip((img - lo) / (hi - lo), 0.0, 1.0).astype(np.float32)


def tone_curve(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A random monotone curve through (0, 0) and (1, 1), 6 knots."""
    steps = rng.dirichlet(np.full(5, 1.5))
    knots_y = np.concatenate([[0.0], np.cumsum(steps)])
    knots_x = np.linspace(0.0, 1.0, 6)
    return np.interp(img, knots_x, knots_y).astype(np.float32)


def relief(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Mix of the image and its directional derivative (random angle, scale and weight)."""
    sigma = float(rng.uniform(0.7, 2.5))
    angle = float(rng.uniform(0.0, 2.0 * np.pi))
    smooth = cv2.GaussianBlur(img, (0, 0), sigma)
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    d = np.cos(angle) * gx + np.sin(angle) * gy
    d = d / (float(np.std(d)) + 1e-6) * float(np.std(img) + 1e-3)
    a = float(rng.uniform(0.3, 1.0))
    return ((1.0 - a) * (img - float(img.mean())) + a * d).astype(np.float32)


def bandpass(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``I + b·(I − G_σ * I)``: halos / unsharp masking (b > 0) or a softer look (b < 0)."""
    sigma = float(rng.uniform(2.0, 12.0))
    b = float(rng.uniform(-0.7, 2.0))
    low = cv2.GaussianBlur(img, (0, 0), sigma)
    return (img + b * (img - low)).astype(np.float32)


def illumination_field(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Multiplicative ramp and vignette, plus an additive low-frequency veil."""
    h, w = img.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    xx, yy = xx / max(w - 1, 1) - 0.5, yy / max(h - 1, 1) - 0.5
    angle = float(rng.uniform(0.0, 2.0 * np.pi))
    ramp = np.cos(angle) * xx + np.sin(angle) * yy
    g, v = float(rng.uniform(-0.3, 0.3)), float(rng.uniform(0.0, 0.3))
    cx, cy = rng.uniform(-0.2, 0.2, 2)
    field = 1.0 + g * ramp - v * ((xx - cx) ** 2 + (yy - cy) ** 2) * 2.0
    veil = float(rng.uniform(0.0, 0.1)) * (0.5 + ramp)
    return (img * field + veil).astype(np.float32)


def randomize(img: np.ndarray, spec: AppearanceSpec, rng: np.random.Generator) -> np.ndarray:
    """``img`` (H, W) float32 in [0, 1] with the drawn transforms (illumination, relief,
    band-pass, tone, in that order); unchanged, and no draw, for transforms at probability 0."""
    out = img
    changed = False
    for p, transform in (
        (spec.illum, illumination_field),
        (spec.relief, relief),
        (spec.bandpass, bandpass),
    ):
        if p > 0.0 and rng.random() < p:
            out = transform(out, rng)
            changed = True
    if changed:
        out = _stretch(out)
    if spec.tone > 0.0 and rng.random() < spec.tone:
        out = tone_curve(out, rng)
    return out
