"""Appearance randomization (celldepth.training.data.appearance): geometry kept, off by default."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.training.data import appearance
from celldepth.training.data.samples import SampleSpec, jitter_image


def _cells(seed: int = 0) -> np.ndarray:
    """A grey frame (96, 128) in [0, 1] with two bright discs on a mid-grey background."""
    yy, xx = np.mgrid[0:96, 0:128]
    img = np.full((96, 128), 0.4, np.float32)
    for cx, cy, r in ((40, 40, 14), (90, 60, 18)):
        img[(xx - cx) ** 2 + (yy - cy) ** 2 < r * r] = 0.7
    noise = np.random.default_rng(seed).normal(0, 0.01, img.shape)
    return np.clip(img + noise, 0, 1).astype(np.float32)


def test_zero_probabilities_leave_the_image_and_the_generator_untouched() -> None:
    img = _cells()
    rng = np.random.default_rng(3)
    out = appearance.randomize(img, appearance.AppearanceSpec(), rng)
    assert out is img
    assert rng.random() == np.random.default_rng(3).random()
    base = SampleSpec()
    a = jitter_image(img, base, np.random.default_rng(7))
    b = jitter_image(img, base, np.random.default_rng(7))
    assert np.array_equal(a, b)


@pytest.mark.parametrize("part", ["tone", "relief", "bandpass", "illum"])
def test_each_transform_changes_the_look_but_keeps_shape_range_and_outlines(part: str) -> None:
    img = _cells()
    spec = appearance.AppearanceSpec(**{part: 1.0})
    out = appearance.randomize(img, spec, np.random.default_rng(11))
    assert out.shape == img.shape and out.dtype == np.float32
    assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0
    assert not np.allclose(out, img, atol=0.02)
    # the discs' outlines stay where they are: the gradient peaks lie on the true border
    gy, gx = np.gradient(out.astype(np.float64))
    mag = np.hypot(gx, gy)
    yy, xx = np.mgrid[0:96, 0:128]
    r = np.hypot(xx - 90, yy - 60)
    ring = np.abs(r - 18) < 2.5
    assert mag[ring].mean() > 2.0 * mag[np.abs(r - 30) < 2.5].mean()


def test_relief_is_one_sided_along_its_direction() -> None:
    """A DIC-like relief: the two sides of a disc get opposite signs of contrast."""
    img = _cells()
    out = appearance.relief(img, np.random.default_rng(4))
    left, right = out[60, 72:74].mean(), out[60, 106:108].mean()
    top, bottom = out[42:44, 90].mean(), out[76:78, 90].mean()
    assert max(abs(left - right), abs(top - bottom)) > 0.2 * float(out.std())


def test_tone_curves_are_monotone() -> None:
    ramp = np.linspace(0, 1, 256, dtype=np.float32)[None, :]
    for seed in range(20):
        out = appearance.tone_curve(ramp, np.random.default_rng(seed))
        assert np.all(np.diff(out[0]) >= -1e-6)
        assert out[0, 0] == pytest.approx(0.0) and out[0, -1] == pytest.approx(1.0)
