"""Training samples: the frame rescale keeps contacts on the image features they were taken on."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.training.data.samples import ContactSamples, SampleSpec, rescale_frame


def _spot_frame() -> tuple[np.ndarray, np.ndarray]:
    """A 120x160 frame with three bright 5x5 spots and a contact at each spot's centre."""
    gray = np.zeros((120, 160), np.float32)
    pts = np.array([[20.0, 30.0, 1.0], [100.0, 60.0, 2.0], [140.0, 100.0, 3.0]])
    for x, y, _ in pts:
        gray[int(y) - 2 : int(y) + 3, int(x) - 2 : int(x) + 3] = 1.0
    return gray, pts


@pytest.mark.parametrize("scale", [0.5, 0.8, 1.6])
def test_rescale_moves_contacts_with_the_image(scale: float) -> None:
    gray, pts = _spot_frame()
    out, moved = rescale_frame(gray, pts, scale, min_side=32)
    assert out.shape == (round(120 * scale), round(160 * scale))
    assert out.dtype == np.float32
    np.testing.assert_array_equal(moved[:, 2], pts[:, 2])  # heights in µm are unchanged
    for x, y, _ in moved:  # each contact still sits on the brightest part of its spot
        r = max(2, round(2 * scale))
        yi, xi = round(y), round(x)
        win = out[yi - r : yi + r + 1, xi - r : xi + r + 1]
        assert out[yi, xi] >= 0.9 * win.max()
        assert out[yi, xi] > 0.3


def test_rescale_never_goes_below_the_crop() -> None:
    gray, pts = _spot_frame()
    out, moved = rescale_frame(gray, pts, 0.1, min_side=96)
    assert min(out.shape) == 96
    assert (moved[:, 0] <= out.shape[1] - 1).all() and (moved[:, 1] <= out.shape[0] - 1).all()


class _OneScene:
    """The two calls ContactSamples may make on a dataset (no depth)."""

    def __init__(self, gray: np.ndarray, pts: np.ndarray) -> None:
        self.gray, self.pts = (gray * 255).astype(np.uint8), pts

    def image(self, name: str) -> np.ndarray:
        return self.gray

    def contacts(self, name: str) -> object:
        return type("C", (), {"points": self.pts})()


def test_scale_range_changes_samples_and_stays_seeded() -> None:
    rng = np.random.default_rng(0)
    gray = rng.random((256, 320)).astype(np.float32)
    pts = np.column_stack(
        [rng.uniform(0, 319, 200), rng.uniform(0, 255, 200), rng.uniform(0, 5, 200)]
    )
    data = _OneScene(gray, pts)
    plain = SampleSpec(crop=128, count_min=150, count_max=150)
    jittered = SampleSpec(crop=128, count_min=150, count_max=150, scale_range=(0.5, 0.5))
    a = ContactSamples(data, ["s"], plain, seed=1)[0]
    b = ContactSamples(data, ["s"], jittered, seed=1)[0]
    b2 = ContactSamples(data, ["s"], jittered, seed=1)[0]
    for key in ("image", "sparse", "fill"):
        np.testing.assert_array_equal(b[key].numpy(), b2[key].numpy())
    # at half scale the 128 crop covers ~4x the frame area, so ~4x the contacts land in it
    n_plain, n_half = len(a["input_points"]), len(b["input_points"])
    assert n_half > 2.5 * n_plain, (n_plain, n_half)
    assert b["image"].shape == (1, 128, 128)


def test_blur_jitter_is_seeded_and_smooths() -> None:
    from celldepth.training.data.samples import jitter_image

    rng = np.random.default_rng(5)
    gray = rng.random((64, 64)).astype(np.float32)
    spec = SampleSpec(jitter_blur=1.5, jitter_noise=0.0, jitter_invert=0.0, jitter_gain=0.0)
    outs = [jitter_image(gray, spec, np.random.default_rng(s)) for s in range(8)]
    again = [jitter_image(gray, spec, np.random.default_rng(s)) for s in range(8)]
    for a, b in zip(outs, again, strict=True):
        np.testing.assert_array_equal(a, b)
    rough = [float(np.abs(np.diff(o, axis=1)).mean()) for o in outs]
    sharp = float(np.abs(np.diff(gray, axis=1)).mean())
    assert min(rough) < 0.6 * sharp  # some samples were blurred
