"""Contact detection simulator: tip disc, quantization, bias, noise, failure modes."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.training.sim.contacts_sim import (
    FALSE_EARLY,
    MISSED,
    OK,
    PENETRATION,
    SLIP,
    FailureRates,
    simulate_contacts,
    simulate_contacts_detailed,
    tip_max_map,
)

NO_FAIL = FailureRates(missed=0.0, penetration=0.0, false_early=0.0, slip=0.0)


def _grid_targets(shape: tuple[int, int], step: int = 3, border: int = 4) -> np.ndarray:
    ys, xs = np.mgrid[border : shape[0] - border : step, border : shape[1] - border : step]
    return np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float64)


def test_substrate_reads_zero_with_small_noise() -> None:
    height = np.zeros((120, 160), np.float32)
    pts, kinds = simulate_contacts(
        height, _grid_targets(height.shape), np.random.default_rng(0), rates=NO_FAIL
    )
    assert set(kinds) == {"substrate"}
    assert abs(pts[:, 2].mean()) < 0.01
    assert 0.04 < pts[:, 2].std() < 0.06
    assert (pts[:, 2] < 0).any(), "substrate noise may be negative (kept, not clamped)"


def test_plateau_quantized_biased_noisy() -> None:
    height = np.full((120, 160), 3.0, np.float32)
    tg = _grid_targets(height.shape)
    pts, kinds = simulate_contacts(
        height, tg, np.random.default_rng(1), z_step_um=0.1, rates=NO_FAIL
    )
    assert set(kinds) == {"cell"}
    np.testing.assert_allclose(pts[:, 2] / 0.1, np.round(pts[:, 2] / 0.1), atol=1e-9)
    # mean lag 0.1 µm below the truth; noise sqrt(0.05² + 0.06²) ≈ 0.08 plus lag/quantization
    assert pts[:, 2].mean() == pytest.approx(2.9, abs=0.03)
    assert 0.07 < pts[:, 2].std() < 0.13
    np.testing.assert_array_equal(pts[:, :2], tg)


def test_tip_disc_max_catches_nearby_peak() -> None:
    height = np.zeros((20, 20), np.float32)
    height[10, 10] = 5.0
    hmax = tip_max_map(height, pixel_size_um=0.293, tip_diameter_um=0.5)
    assert hmax[10, 11] == 5.0 and hmax[11, 10] == 5.0  # within the ~3 px disc
    assert hmax[10, 13] == 0.0
    wide = tip_max_map(height, pixel_size_um=0.1465, tip_diameter_um=0.5)
    assert wide[10, 12] == 5.0  # larger footprint at 40×


def test_failure_rates_and_effects() -> None:
    height = np.full((300, 400), 2.0, np.float32)
    tg = _grid_targets(height.shape, step=2)
    rng = np.random.default_rng(2)
    pts, kinds, code, keep = simulate_contacts_detailed(height, tg, rng, z_step_um=0.1)
    assert len(kinds) == len(pts)
    n = len(tg)
    assert len(pts) == keep.sum() == np.count_nonzero(code != MISSED)
    assert np.mean(code == MISSED) == pytest.approx(0.025, abs=0.006)
    assert np.mean(code == PENETRATION) == pytest.approx(0.01, abs=0.004)
    assert np.mean(code == FALSE_EARLY) == pytest.approx(0.0075, abs=0.004)
    assert 0.03 < np.mean(code != OK) < 0.07, f"total failures over {n}"
    kept_code = code[keep]
    pen = pts[kept_code == PENETRATION, 2]
    early = pts[kept_code == FALSE_EARLY, 2]
    assert pen.max() < 2.0 - 0.4 and pen.min() > -0.2  # too low, never below the substrate
    assert early.min() > 2.0 - 0.35 and early.mean() > 2.1  # too high


def test_slips_on_steep_slopes_read_down_slope() -> None:
    px = 0.293
    xs = np.arange(400) * px
    ramp = 2.0 + np.clip(xs - 40.0, 0.0, 6.0)  # flat 2 µm, slope 1 from 40 to 46 µm, flat 8 µm
    height = np.tile(ramp, (60, 1)).astype(np.float32)
    tg = _grid_targets(height.shape, step=1, border=5)
    rates = FailureRates(missed=0.0, penetration=0.0, false_early=0.0, slip=0.02)
    pts, _, code, _ = simulate_contacts_detailed(
        height, tg, np.random.default_rng(3), px, rates=rates
    )
    x = tg[:, 0] * px
    on_slope = (x > 41.0) & (x < 45.0)
    flat = (x < 35.0) | (x > 52.0)
    assert np.mean(code[on_slope] == SLIP) == pytest.approx(0.06, abs=0.02)  # 3× likelier
    assert np.mean(code[flat] == SLIP) == pytest.approx(0.02, abs=0.008)
    truth = tip_max_map(height, px, 0.5)[tg[:, 1].astype(int), tg[:, 0].astype(int)]
    err = pts[:, 2] - truth
    slips = err[on_slope & (code == SLIP)]
    assert slips.max() < -0.2 and slips.min() > -1.9 and slips.mean() < -0.6
    assert abs(np.median(err[on_slope & (code == OK)]) + 0.1) < 0.1


def test_targets_outside_raise() -> None:
    with pytest.raises(ValueError, match="targets"):
        simulate_contacts(
            np.zeros((10, 10), np.float32), np.array([[10.0, 2.0]]), np.random.default_rng(0)
        )


def test_contact_models_bracket_the_height_under_the_tip() -> None:
    from celldepth.training.sim.contacts_sim import CONTACT_MODELS, tip_height_map

    rng = np.random.default_rng(4)
    height = np.abs(rng.normal(0, 2.0, (40, 50))).astype(np.float32)
    maps = {m: tip_height_map(height, 0.15, 0.5, m) for m in CONTACT_MODELS}
    np.testing.assert_array_equal(maps["point"], height)
    np.testing.assert_array_equal(maps["tip_max"], tip_max_map(height, 0.15, 0.5))
    inner = (slice(3, -3), slice(3, -3))
    assert (maps["tip_mean"][inner] <= maps["tip_max"][inner] + 1e-6).all()
    assert (maps["tip_mean"][inner] < maps["tip_max"][inner] - 0.1).mean() > 0.5
    assert abs(float(maps["tip_mean"].mean()) - float(height.mean())) < 0.05
    with pytest.raises(ValueError, match="model"):
        tip_height_map(height, 0.15, 0.5, "soft")


def test_contact_model_changes_readings_on_a_peak() -> None:
    height = np.zeros((40, 40), np.float32)
    height[20, 20] = 4.0
    tg = np.array([[21.0, 20.0]])  # next to the peak: the disc catches it, the centre does not
    rng = np.random.default_rng
    hi = simulate_contacts(height, tg, rng(0), 0.293, rates=NO_FAIL, model="tip_max")[0]
    pt, kinds = simulate_contacts(height, tg, rng(0), 0.293, rates=NO_FAIL, model="point")
    assert hi[0, 2] > 3.0 and abs(pt[0, 2]) < 0.2 and kinds == ["substrate"]


def test_sim_strategies_keep_spacing_and_budget() -> None:
    from celldepth.core.planner import min_spacing_px
    from celldepth.training.sim.contact_plans import CONTACT_STRATEGIES, plan_contacts

    rng = np.random.default_rng(5)
    labels = np.zeros((120, 160), np.int32)
    yy, xx = np.mgrid[0:120, 0:160]
    for i, (cx, cy) in enumerate(((40, 40), (110, 70), (60, 95))):
        labels[(xx - cx) ** 2 + (yy - cy) ** 2 < 20**2] = i + 1
    image = np.where(labels > 0, 90, 140).astype(np.uint8)
    spacing = min_spacing_px(tip_diameter_um=0.5, pixel_size_um=0.293)
    for strategy in CONTACT_STRATEGIES:
        pts = plan_contacts(image, labels, 80, strategy, rng, 0.5, 0.293)
        assert 60 <= len(pts) <= 80, strategy
        assert (pts >= 0).all() and (pts[:, 0] <= 159).all() and (pts[:, 1] <= 119).all()
        d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        assert d[np.triu_indices(len(pts), 1)].min() >= spacing, strategy

    def under(strategy: str) -> np.ndarray:
        pts = plan_contacts(image, labels, 80, strategy, rng, 0.5, 0.293).astype(int)
        return labels[pts[:, 1], pts[:, 0]]

    on_cells, rand = under("clusters"), under("random")
    assert (on_cells > 0).mean() > (rand > 0).mean() + 0.2  # clusters sit on chosen cells
    assert len(np.unique(on_cells[on_cells > 0])) <= 3
    with pytest.raises(ValueError, match="strategy"):
        plan_contacts(image, labels, 10, "spiral", rng, 0.5, 0.293)


def test_planner_fingerprint_is_stable_and_sensitive(monkeypatch: pytest.MonkeyPatch) -> None:
    from celldepth.core import planner
    from celldepth.training.sim import contact_plans

    first = contact_plans.planner_fingerprint()
    assert first == contact_plans.planner_fingerprint() and len(first) == 64
    real = planner.plan

    def shifted(*args: object, **kw: object) -> list[planner.Target]:
        return [planner.Target(t.x + 1, t.y, t.region) for t in real(*args, **kw)]  # type: ignore[arg-type]

    monkeypatch.setattr(planner, "plan", shifted)
    assert contact_plans.planner_fingerprint() != first
