"""The self-check's arithmetic (celldepth.core.selfcheck) and the split-conformal rule
(celldepth.core.uncertainty.conformal_quantile / conformal_scale), on synthetic residuals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from celldepth.core import selfcheck, uncertainty


def test_the_conformal_quantile_takes_the_finite_sample_rank() -> None:
    scores = np.arange(1.0, 10.0)  # n = 9
    assert uncertainty.conformal_quantile(scores, 0.5) == 5.0  # ceil(10 · 0.5) = 5th
    assert uncertainty.conformal_quantile(scores, 0.9) == 9.0  # ceil(10 · 0.9) = 9th
    assert uncertainty.conformal_quantile(scores[:8], 0.9) == math.inf  # 9th of 8: no promise
    with pytest.raises(ValueError, match="coverage"):
        uncertainty.conformal_quantile(scores, 1.0)


@pytest.mark.parametrize("coverage", [0.5, 0.9])
@pytest.mark.parametrize("n", [20, 60])
def test_conformal_intervals_cover_new_points_as_promised(coverage: float, n: int) -> None:
    """Calibrate on n held-out points, test on fresh ones from the same (heavy-tailed, badly
    scaled) distribution: the coverage averaged over many calibrations is at least the level
    and at most the level + 1/(n+1) (the finite-sample bounds), up to simulation noise."""
    rng = np.random.default_rng(11)
    trials, fresh = 2000, 50
    sigma = rng.uniform(0.05, 0.5, size=(trials, n + fresh))
    errors = rng.standard_t(3, size=(trials, n + fresh)) * sigma * 2.7  # σ too small by 2.7×
    hits = []
    for i in range(trials):
        c = uncertainty.conformal_scale(errors[i, :n], sigma[i, :n], coverage)
        half = np.asarray(uncertainty.interval_half_width(c * sigma[i, n:], coverage))
        hits.append(np.mean(np.abs(errors[i, n:]) <= half))
    covered = float(np.mean(hits))
    noise = 3 * math.sqrt(coverage * (1 - coverage) / (trials * fresh)) + 0.01
    assert coverage - noise <= covered <= coverage + 1 / (n + 1) + noise


def test_the_conformal_scale_of_laplace_errors_is_one() -> None:
    rng = np.random.default_rng(12)
    sigma = rng.uniform(0.1, 1.0, 20_000)
    errors = rng.laplace(0.0, sigma)
    assert uncertainty.conformal_scale(errors, sigma, 0.9) == pytest.approx(1.0, abs=0.05)
    assert uncertainty.conformal_scale(3 * errors, sigma, 0.5) == pytest.approx(3.0, abs=0.15)


def test_the_distance_factor_moves_the_mean_to_the_pixels_distances() -> None:
    held = np.full(50, 16.0)
    near, far = (selfcheck.pixel_moment(np.full((4, 4), d)) for d in (4.0, 16.0))
    assert near == pytest.approx(2.0) and far == pytest.approx(4.0)
    assert selfcheck.distance_factor(near, held) == pytest.approx(0.5)
    assert selfcheck.distance_factor(far, held) == pytest.approx(1.0)


def test_the_estimate_is_the_scaled_mean_and_its_interval_covers_the_mean() -> None:
    """With held-out and pixel distances alike the estimate is the plain mean |r|; over many
    synthetic requests its 95 % interval covers the true mean |error| about 95 % of the time."""
    rng = np.random.default_rng(13)
    truth = 0.3  # E|r| of Laplace(0, 0.3)
    covered = 0
    trials = 600
    for _ in range(trials):
        r = rng.laplace(0.0, truth, 100)
        d = rng.uniform(5, 30, 100)
        moment = float(np.mean(d**selfcheck.DISTANCE_POWER))
        est = selfcheck.estimate(r, d, np.arange(100), moment)
        assert est.raw_mae_um == pytest.approx(np.mean(np.abs(r)))
        assert est.low_um <= est.mae_um <= est.high_um
        covered += est.low_um <= truth <= est.high_um
    assert 0.92 <= covered / trials <= 0.98


def test_the_estimate_grows_by_the_distance_factor_and_blocks_widen_the_interval() -> None:
    rng = np.random.default_rng(14)
    r, d = rng.laplace(0.0, 0.3, 120), np.full(120, 25.0)
    plain = selfcheck.estimate(r, d, np.arange(120), 25.0**0.5)
    near = selfcheck.estimate(r, d, np.arange(120), 4.0**0.5)  # pixels 4 px from a contact
    assert near.mae_um == pytest.approx(plain.mae_um * (4 / 25) ** 0.5)
    blocks = np.repeat(np.arange(12), 10)  # ten contacts per block, equal within a block
    same = selfcheck.estimate(np.repeat(r[:12], 10), d, blocks, 25.0**0.5)
    iid = selfcheck.estimate(np.repeat(r[:12], 10), d, np.arange(120), 25.0**0.5)
    assert same.high_um - same.low_um > 2 * (iid.high_um - iid.low_um)


def _random_case(rng: np.random.Generator) -> tuple[dict[str, np.ndarray], np.ndarray]:
    n = int(rng.integers(20, 200))
    block = rng.integers(0, max(n // int(rng.integers(1, 4)), 5), n)
    base = rng.laplace(0.0, 0.3, n)
    residuals = {
        name: base * rng.uniform(0.5, 1.5) + rng.laplace(0.0, rng.uniform(0.01, 0.3), n)
        for name in ("network", "delaunay", "bilinear")
    }
    return residuals, block


def test_auto_is_never_worse_than_the_best_candidate_beyond_its_margin() -> None:
    """By construction: the choice is the best candidate, or the default when the best beats it
    by at most SWITCH_Z standard errors of their paired difference."""
    rng = np.random.default_rng(15)
    switched = 0
    for _ in range(500):
        residuals, block = _random_case(rng)
        mae = {k: float(np.mean(np.abs(v))) for k, v in residuals.items()}
        best = min(mae, key=mae.__getitem__)
        chosen = selfcheck.choose(residuals, "network", block)
        assert chosen in (best, "network")
        if chosen != best:
            z = selfcheck.paired_z(residuals[best], residuals["network"], block)
            assert -selfcheck.SWITCH_Z <= z <= 0
        switched += chosen != "network"
    assert switched > 50  # the rule does switch when a fill is clearly better


def test_auto_keeps_the_default_on_ties_and_takes_a_clearly_better_fill() -> None:
    rng = np.random.default_rng(16)
    r = rng.laplace(0.0, 0.3, 100)
    block = np.arange(100)
    assert selfcheck.choose({"network": r, "delaunay": r.copy()}, "network", block) == "network"
    better = {"network": r, "delaunay": r * 0.5}
    assert selfcheck.choose(better, "network", block) == "delaunay"
    assert selfcheck.paired_z(r * 0.5, r, block) < -selfcheck.SWITCH_Z
    assert selfcheck.choose({"network": r * 0.5, "delaunay": r}, "network", block) == "network"
