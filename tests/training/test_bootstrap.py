"""Paired bootstrap intervals over scenes (celldepth.training.eval.bootstrap) and their use in
summaries."""

from __future__ import annotations

import numpy as np
import pytest

from celldepth.training.eval import bootstrap, report


def test_mean_interval_matches_the_normal_approximation_and_is_seeded() -> None:
    values = np.random.default_rng(1).normal(1.0, 1.0, 400)
    lo, hi = bootstrap.mean_ci(values.tolist(), 2000, seed=0)  # type: ignore[misc]
    half = 1.96 * values.std(ddof=1) / np.sqrt(values.size)
    assert lo == pytest.approx(values.mean() - half, abs=0.02)
    assert hi == pytest.approx(values.mean() + half, abs=0.02)
    assert bootstrap.mean_ci(values.tolist(), 2000, seed=0) == (lo, hi)
    assert bootstrap.mean_ci(values.tolist(), 2000, seed=1) != (lo, hi)


def test_ratio_interval_is_paired_over_scenes() -> None:
    den = np.random.default_rng(2).uniform(0.2, 2.0, 30)  # scenes differ a lot in difficulty
    num = 0.5 * den  # ... but the method halves the baseline's error on every one
    assert bootstrap.ratio_ci(num.tolist(), den.tolist(), 500, 0) == pytest.approx((0.5, 0.5))
    a = bootstrap.mean_ci(num.tolist(), 500, 0)
    b = bootstrap.mean_ci(den.tolist(), 500, 0)
    assert a is not None and b is not None and a[1] / b[0] > 0.6  # unpaired would be wide


def test_missing_scenes_are_left_out_and_empty_gives_none() -> None:
    assert bootstrap.mean_ci([None, float("nan")]) is None
    assert bootstrap.mean_ci([None, 2.0, 2.0]) == (2.0, 2.0)
    assert bootstrap.ratio_ci([1.0, None, 3.0], [2.0, 5.0, None]) == (0.5, 0.5)
    with pytest.raises(ValueError, match="one value per scene"):
        bootstrap.ratio_ci([1.0], [1.0, 2.0])


def test_summary_rows_carry_intervals_around_their_means() -> None:
    rng = np.random.default_rng(3)
    base = rng.uniform(0.5, 1.0, 12)
    net = base * rng.uniform(0.3, 0.6, 12)
    edge = base * rng.uniform(0.6, 0.9, 12)
    scores = {
        50: {
            "network": [{"mae": float(v), "heldout_mae": float(v)} for v in net],
            "delaunay": [{"mae": float(v), "heldout_mae": float(v)} for v in base],
            "edge-aware": [{"mae": float(v), "heldout_mae": float(v)} for v in edge],
        }
    }
    rows = {r["method"]: r for r in report.summarize(scores, 1000, 0)}
    net_row = rows["network"]
    assert net_row["mae_vs_delaunay"] == pytest.approx(net.mean() / base.mean())
    assert net_row["heldout_vs_edge_aware"] == pytest.approx(net.mean() / edge.mean())
    for key in report.CI_KEYS:
        lo, hi = net_row["ci"][key]
        assert lo < net_row[key] < hi, key
    assert rows["delaunay"]["ci"]["mae_vs_delaunay"] == pytest.approx([1.0, 1.0])
    text = report.fmt_ci(net_row, "mae")
    assert (
        text == f"{net.mean():.3f} [{net_row['ci']['mae'][0]:.3f}, {net_row['ci']['mae'][1]:.3f}]"
    )
