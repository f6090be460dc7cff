"""Per-pixel uncertainty (celldepth.core.uncertainty) and next-best contacts
(celldepth.core.planner_next): ensemble spread, the fallback's shape, calibration objects, the
greedy planner's spacing, diversity and refusal without contacts."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial.distance import cdist, pdist

from celldepth.core import planner, planner_next, symmetry, uncertainty
from celldepth.core.errors import InvalidInput


def _inputs(shape: tuple[int, int] = (24, 32), seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {k: rng.random((1, 1, *shape)).astype(np.float32) for k in ("image", "fill")}


def test_ensemble_stats_mean_is_the_ensemble_and_spread_measures_disagreement() -> None:
    inputs = _inputs()

    def lopsided(x: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        ramp = np.arange(x["fill"].shape[-1], dtype=np.float32)  # not mirror-symmetric
        return x["fill"] + ramp, x["image"]

    for mode in symmetry.MODES:
        mean, spread, head = uncertainty.ensemble_stats(lopsided, inputs, mode)
        expected = symmetry.ensemble(lambda x: lopsided(x)[0], inputs, mode)
        np.testing.assert_array_equal(mean, expected)
        assert head is not None
        np.testing.assert_allclose(head, inputs["image"], atol=1e-6)  # head σ mapped back
        if mode == "none":
            assert spread is None
        else:  # the ramp mirrored left-right disagrees most at the edges, not at the centre
            assert spread is not None and spread.dtype == np.float32
            row = spread[0, 0, 0]
            assert row[0] > row[15] + 5.0
    _, spread, _ = uncertainty.ensemble_stats(lopsided, inputs, "hflip")
    assert spread is not None  # passes fill + c and fill + (31 - c): std |2c − 31| / 2
    np.testing.assert_allclose(spread[0, 0, 3], np.abs(2 * np.arange(32) - 31) / 2, atol=1e-4)


def test_ensemble_stats_spread_is_zero_for_a_symmetric_model() -> None:
    _, spread, head = uncertainty.ensemble_stats(lambda x: (2 * x["fill"], None), _inputs(), "d4")
    assert spread is not None and float(spread.max()) < 1e-5 and head is None


def test_fallback_is_floor_at_contacts_and_grows_away_from_them() -> None:
    shape = (60, 80)
    pts = np.array([[10.0, 10.0, 1.0], [70.0, 50.0, 2.0], [40.0, 30.0, 0.5]])
    dist = uncertainty.contact_distance_um(pts, shape, 0.293)
    assert dist[10, 10] == 0 and dist[50, 70] == 0
    assert dist[10, 12] == pytest.approx(2 * 0.293, rel=1e-3)
    terms = uncertainty.FallbackTerms(spread=2.0, distance=0.1)
    sigma = uncertainty.fallback_sigma(None, dist, terms, 0.5)
    assert sigma[10, 10] == pytest.approx(uncertainty.SIGMA_FLOOR_UM)
    near, far = sigma[10, 13], sigma[0, 79]  # 3 px from a contact; the far corner
    assert far > 3 * near > 0
    spread = np.zeros(shape, np.float32)
    spread[20:30, 50:60] = 0.5
    with_spread = uncertainty.fallback_sigma(spread, dist, terms, 0.5, scale=2.0)
    np.testing.assert_allclose(with_spread[25, 55], 2.0 * (1.0 + sigma[25, 55]), rtol=1e-5)
    assert uncertainty.expected_mae_um(sigma) == pytest.approx(float(sigma.mean()), rel=1e-6)


def test_laplace_intervals_hold_their_coverage() -> None:
    rng = np.random.default_rng(3)
    sigma = rng.uniform(0.1, 2.0, 200_000)
    err = np.abs(rng.laplace(0.0, sigma))
    for p in (0.5, 0.9):
        inside = np.mean(err <= uncertainty.interval_half_width(sigma, p))
        assert inside == pytest.approx(p, abs=0.01)
    assert np.mean(err) / np.mean(sigma) == pytest.approx(1.0, abs=0.02)  # E|e| = σ
    with pytest.raises(ValueError, match="coverage"):
        uncertainty.interval_half_width(sigma, 1.0)


def test_calibration_json_round_trip_and_errors_name_the_key() -> None:
    cal = uncertainty.Calibration(
        1.5,
        {"none": uncertainty.FallbackTerms(0.0, 0.2), "hflip": uncertainty.FallbackTerms(2.0, 0.1)},
        0.75,
        {"data": ["dev"]},
    )
    back = uncertainty.from_json(cal.to_json("ensemble-spread"))
    assert back.calibrated and back.scale == 1.5 and back.distance_power == 0.75
    assert back.fallback("hflip") == uncertainty.FallbackTerms(2.0, 0.1)
    assert back.fallback("d4") == uncertainty.FallbackTerms(2.0, 0.1)  # nearest fitted mode
    assert back.fallback("none").spread == 0.0
    assert not uncertainty.Calibration().calibrated
    with pytest.raises(ValueError, match=r"uncertainty\.scale"):
        uncertainty.from_json({"scale": -1})
    with pytest.raises(ValueError, match="distribution"):
        uncertainty.from_json({"distribution": "gaussian"})
    with pytest.raises(ValueError, match=r"terms\.flip4\.distance"):
        uncertainty.from_json({"fallback": {"terms": {"flip4": {"distance": "x"}}}})


def test_correlation_length_tracks_the_scale_of_the_map() -> None:
    rng = np.random.default_rng(1)
    noise = rng.normal(size=(256, 256)).astype(np.float32)
    for s in (3.0, 8.0):
        smooth = ndimage.gaussian_filter(noise, s, mode="wrap")
        # Gaussian-filtered white noise: autocorrelation exp(-r²/4s²), 1/e at r = 2s
        assert planner_next.correlation_length_px(smooth) == pytest.approx(2 * s, rel=0.2)


def _bumps(shape: tuple[int, int]) -> np.ndarray:
    """σ with a tall bump (one uncertain cell) and a lower one elsewhere."""
    yy, xx = np.indices(shape, dtype=np.float32)
    big = np.exp(-((xx - 40) ** 2 + (yy - 40) ** 2) / (2 * 15.0**2))
    small = np.exp(-((xx - 150) ** 2 + (yy - 80) ** 2) / (2 * 15.0**2))
    return (1.0 * big + 0.6 * small + 0.01).astype(np.float32)


def test_next_spreads_a_batch_over_uncertain_places_at_the_spacing() -> None:
    shape, spacing = (120, 200), planner.min_spacing_px(tip_diameter_um=0.5, pixel_size_um=0.293)
    sigma = _bumps(shape)
    taken = np.array([[5.0, 110.0, 0.0], [190.0, 5.0, 1.0], [100.0, 60.0, 2.0]])
    pts = planner_next.plan_next(sigma, taken, 10, spacing, length_px=12.0)
    assert pts.shape == (10, 2) and pts.dtype == np.int64
    assert pdist(pts).min() >= spacing and cdist(pts, taken[:, :2]).min() >= spacing
    near_big = np.hypot(pts[:, 0] - 40, pts[:, 1] - 40) < 35
    near_small = np.hypot(pts[:, 0] - 150, pts[:, 1] - 80) < 35
    assert tuple(pts[0]) == pytest.approx((40, 40), abs=6)  # the best place comes first
    assert near_small.sum() >= 2 and near_big.sum() >= 2  # diversity: both bumps
    # without the discount, the ten best pixels at the spacing all sit on the big bump
    gain = cv2.GaussianBlur(sigma, (0, 0), 12.0)
    order = np.argsort(gain, axis=None)[::-1]
    greedy: list[tuple[int, int]] = []
    for flat in order:
        y, x = divmod(int(flat), shape[1])
        if all(math.hypot(x - a, y - b) >= spacing for a, b in greedy):
            greedy.append((x, y))
        if len(greedy) == 10:
            break
    assert all(math.hypot(x - 40, y - 40) < 35 for x, y in greedy)


def test_next_returns_what_fits_and_refuses_without_contacts() -> None:
    sigma = np.ones((20, 20), np.float32)
    pts = planner_next.plan_next(sigma, np.array([[10.0, 10.0, 1.0]]), 500, 6)
    assert 0 < len(pts) < 500 and pdist(pts).min() >= 6
    with pytest.raises(InvalidInput) as info:
        planner_next.plan_next(sigma, np.zeros((0, 3)), 5, 6)
    assert info.value.errors[0].field == "contacts"


def test_targets_of_gives_regions() -> None:
    targets = planner.targets_of(np.array([[0, 0], [63, 47]]), (48, 64))
    assert [(t.x, t.y, t.region) for t in targets] == [(0, 0, 0), (63, 47, 15)]


def test_next_discounts_around_the_contacts_taken_so_far() -> None:
    shape = (120, 200)
    sigma = _bumps(shape)  # the tall bump at (40, 40) is ringed by contacts already
    ring = [(40 + 12 * math.cos(a), 40 + 12 * math.sin(a), 1.0) for a in np.arange(8) * np.pi / 4]
    taken = np.array([*ring, (190.0, 110.0, 0.0)])
    first = planner_next.plan_next(sigma, taken, 1, 6, length_px=12.0)[0]
    assert math.hypot(first[0] - 150, first[1] - 80) < 15  # the untouched bump
    alone = planner_next.plan_next(sigma, taken, 1, 6, length_px=12.0, discount_taken=False)[0]
    assert math.hypot(alone[0] - 40, alone[1] - 40) < 15  # without step 0: the crowded one
