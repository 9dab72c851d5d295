"""The study statistics, held to values worked out by hand (the arithmetic is in each comment)."""

import math

import pytest

from mvpdata.experiments import stats


def test_wilson_interval():
    # 8/10: centre (0.8 + 1.96^2/20) / (1 + 1.96^2/10) = 0.71675, half-width
    # 1.96 sqrt(0.016 + 1.96^2/400) / 1.38415 = 0.22658
    lo, hi = stats.wilson(8, 10)
    assert lo == pytest.approx(0.49016, abs=1e-4) and hi == pytest.approx(0.94333, abs=1e-4)
    assert stats.wilson(0, 10)[0] == pytest.approx(0.0) and stats.wilson(10, 10)[1] == pytest.approx(1.0)
    assert all(math.isnan(x) for x in stats.wilson(0, 0))


def test_t_interval_over_seeds():
    # [30, 40, 50]: mean 40, sd 10, t(0.975, 2) = 4.30265, half-width 4.30265 * 10 / sqrt(3) = 24.841
    mean, lo, hi = stats.t_interval([30.0, 40.0, 50.0])
    assert mean == 40.0 and lo == pytest.approx(15.159, abs=1e-3) and hi == pytest.approx(64.841, abs=1e-3)
    # two seeds: t(0.975, 1) = 12.7062, sd 14.142, half-width 127.06: two seeds say little
    mean, lo, hi = stats.t_interval([40.0, 60.0])
    assert lo == pytest.approx(-77.06, abs=0.01) and hi == pytest.approx(177.06, abs=0.01)
    mean, lo, hi = stats.t_interval([40.0])
    assert mean == 40.0 and math.isnan(lo) and math.isnan(hi)


def test_exact_mcnemar():
    # 1 gained, 5 lost: P(X <= 1 | n=6, 1/2) = 7/64, two-sided 14/64
    assert stats.mcnemar_exact(1, 5) == pytest.approx(14 / 64)
    assert stats.mcnemar_exact(5, 1) == pytest.approx(14 / 64)
    assert stats.mcnemar_exact(0, 0) == 1.0 and stats.mcnemar_exact(3, 3) == 1.0
    # 0 against 8: 2 / 256
    assert stats.mcnemar_exact(0, 8) == pytest.approx(2 / 256)


def test_sign_flip_permutation_over_seeds():
    # [10, 20]: sums 30, 10, -10, -30; two of four reach |30|
    assert stats.sign_flip_p([10.0, 20.0]) == 0.5
    # [10, -5, 20]: observed 25; the eight sums 25, 35, -15, -5, 5, 15, -35, -25: four reach it
    assert stats.sign_flip_p([10.0, -5.0, 20.0]) == 0.5
    # four seeds all one way: 2 of 16
    assert stats.sign_flip_p([5.0, 6.0, 7.0, 8.0]) == pytest.approx(2 / 16)


def test_holm_adjustment():
    # sorted 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 = 0.04 -> stays 0.06 (monotone)
    assert stats.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert stats.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    out = stats.holm([0.02, math.nan])
    assert out[0] == pytest.approx(0.02) and math.isnan(out[1])


def test_a_row_and_a_contrast_from_made_up_outcomes():
    a = {0: {"e1": True, "e2": True, "e3": False, "e4": False}, 1: {"e1": True, "e2": False, "e3": False, "e4": False}}
    b = {0: {"e1": True, "e2": False, "e3": False, "e4": False}, 1: {"e1": False, "e2": False, "e3": True, "e4": False}}
    row = stats.summarise({s: list(ep.values()) for s, ep in a.items()})
    assert row.per_seed == [50.0, 25.0] and row.mean == 37.5
    assert (row.successes, row.episodes) == (3, 8)
    lo, hi = stats.wilson(3, 8)
    assert (row.wilson_low, row.wilson_high) == pytest.approx((100 * lo, 100 * hi))
    c = stats.contrast(a, b)
    # seed 0: 50 - 25 = 25, e2 gained; seed 1: 25 - 25 = 0, e1 gained and e3 lost
    assert c.seeds == [0, 1] and c.differences == [25.0, 0.0] and c.mean == 12.5
    assert c.per_seed == [(1, 0, 1.0), (1, 1, 1.0)] and (c.gained, c.lost) == (2, 1)
    # paired t over [25, 0]: sd 17.678, half-width 12.7062 * 17.678 / sqrt(2) = 158.83
    assert c.low == pytest.approx(-146.33, abs=0.01) and c.high == pytest.approx(171.33, abs=0.01)
    assert c.permutation_p == 1.0  # every sign assignment of [25, 0] reaches |25|
    assert c.mcnemar_p == 1.0  # 2 against 1: P(X <= 1 | 3) = 1/2, doubled
    # only the seeds both rows have are paired
    assert stats.contrast(a, {0: b[0]}).seeds == [0]
