"""Intervals (bootstrap, BCa, Student-t), Holm's correction, replication and verdicts of the study
(reidmot.study.statistics), cross-checked against SciPy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reidmot.study.statistics import (
    DEFAULT_INTERVAL,
    HELPS,
    HURTS,
    NO_EFFECT,
    TOO_FEW,
    bca_interval,
    bootstrap_mean,
    holm,
    mean_interval,
    paired_bootstrap,
    replication,
    t_interval,
    t_test_p,
    verdict,
    verdict_from_p,
)


def _slow_bootstrap(values, resamples, seed, confidence=0.95):
    """Reference: one resample at a time, means summed by hand, the percentile by linear interpolation."""
    rng = np.random.default_rng(seed)
    n = len(values)
    means = []
    for _ in range(resamples):
        idx = rng.integers(0, n, size=n)
        total = 0.0
        for i in idx:
            total += float(values[int(i)])
        means.append(total / n)
    means.sort()

    def pct(q):
        pos = q * (len(means) - 1)
        k = math.floor(pos)
        frac = pos - k
        return means[k] if k + 1 >= len(means) else means[k] + frac * (means[k + 1] - means[k])

    a = (1 - confidence) / 2
    return pct(a), pct(1 - a)


def test_bootstrap_matches_an_explicit_loop():
    values = [55.2, 61.0, 48.3, 70.1, 52.9, 66.4, 59.9]
    got = bootstrap_mean(values, resamples=2000, seed=11)
    lo, hi = _slow_bootstrap(values, 2000, 11)
    assert got["n"] == 7 and got["mean"] == pytest.approx(np.mean(values), abs=1e-12)
    assert got["lo"] == pytest.approx(lo, abs=1e-9) and got["hi"] == pytest.approx(hi, abs=1e-9)


def test_bootstrap_agrees_with_normal_theory_on_large_n():
    x = np.random.default_rng(5).normal(10.0, 3.0, size=400)
    got = bootstrap_mean(x, resamples=20000, seed=1)
    half = 1.959963984540054 * x.std(ddof=1) / math.sqrt(len(x))  # z_{0.975}
    assert got["lo"] == pytest.approx(x.mean() - half, abs=0.06 * half)
    assert got["hi"] == pytest.approx(x.mean() + half, abs=0.06 * half)
    assert got["hi"] - got["lo"] == pytest.approx(2 * half, rel=0.05)


def test_bootstrap_is_deterministic_and_seeded():
    x = [1.3, 4.7, 2.2, 8.9, 5.1, 3.3]
    assert bootstrap_mean(x, resamples=200, seed=3) == bootstrap_mean(x, resamples=200, seed=3)
    a, b = bootstrap_mean(x, resamples=200, seed=3), bootstrap_mean(x, resamples=200, seed=4)
    assert (a["lo"], a["hi"]) != (b["lo"], b["hi"])


def test_bootstrap_degenerate_inputs():
    one = bootstrap_mean([3.0])
    assert one["n"] == 1 and one["mean"] == 3.0 and math.isnan(one["lo"]) and math.isnan(one["hi"])
    const = bootstrap_mean([2.0, 2.0, 2.0])
    assert const["lo"] == const["hi"] == 2.0
    with pytest.raises(ValueError, match="NaN"):
        bootstrap_mean([1.0, math.nan])


def test_paired_bootstrap_resamples_sequences_not_rows():
    # a huge spread between sequences that both rows share, a small constant gain: the paired interval
    # sees only the gain; two independent intervals would overlap completely
    base = np.array([10.0, 90.0, 30.0, 70.0, 50.0, 20.0])
    gain = np.array([1.0, 1.2, 0.8, 1.1, 0.9, 1.0])
    d = paired_bootstrap(base, base + gain, resamples=4000, seed=0)
    assert d["mean"] == pytest.approx(gain.mean())
    assert 0.8 <= d["lo"] < d["mean"] < d["hi"] <= 1.2
    assert d["t_lo"] < d["mean"] < d["t_hi"]
    ref = _slow_bootstrap(list(gain), 4000, 0)
    assert (d["lo"], d["hi"]) == pytest.approx(ref, abs=1e-9)
    assert verdict("HOTA", d) == HELPS
    with pytest.raises(ValueError, match="paired"):
        paired_bootstrap([1.0, 2.0], [1.0])


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-100, 100, allow_nan=False), min_size=2, max_size=12))
def test_bootstrap_interval_lies_within_the_data_and_contains_nothing_odd(xs):
    r = bootstrap_mean(xs, resamples=500, seed=0)
    assert min(xs) - 1e-9 <= r["lo"] <= r["hi"] <= max(xs) + 1e-9


@pytest.mark.parametrize(("metric", "lo", "hi", "expected"), [
    ("HOTA", 0.5, 2.0, HELPS),
    ("HOTA", -2.0, -0.5, HURTS),
    ("HOTA", -1.0, 1.0, NO_EFFECT),
    ("HOTA", 0.0, 1.0, NO_EFFECT),  # touching zero is not excluding it
    ("HOTA", -1.0, 0.0, NO_EFFECT),
    ("HOTA", 0.0, 0.0, NO_EFFECT),  # identical rows on every sequence
    ("AssA", 0.1, 0.2, HELPS),
    ("IDF1", -0.2, -0.1, HURTS),
    ("IDSW", -3.0, -1.0, HELPS),  # fewer identity switches
    ("IDSW", 1.0, 3.0, HURTS),
    ("IDSW", -1.0, 2.0, NO_EFFECT),
    ("IDSW", math.nan, math.nan, TOO_FEW),
    ("HOTA", math.nan, math.nan, TOO_FEW),
])
def test_verdict(metric, lo, hi, expected):
    assert verdict(metric, {"mean": (lo + hi) / 2, "lo": lo, "hi": hi}) == expected


def test_verdict_rejects_an_unknown_metric():
    with pytest.raises(ValueError, match="direction"):
        verdict("FPS", {"lo": 1.0, "hi": 2.0})


# ------------------------------------------------------- issue 19: t / BCa intervals, Holm, replication, coverage


def test_t_interval_matches_scipy():
    from scipy import stats

    x = np.array([2.1, -0.4, 3.3, 1.7, 0.2, 2.8, 1.1])
    got = t_interval(x)
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    assert got["lo"] == pytest.approx(lo, rel=1e-12) and got["hi"] == pytest.approx(hi, rel=1e-12)
    assert t_test_p(x) == pytest.approx(stats.ttest_1samp(x, 0.0).pvalue, rel=1e-12)
    assert t_test_p([0.0, 0.0, 0.0]) == 1.0 and t_test_p([2.0, 2.0]) == 0.0 and math.isnan(t_test_p([1.0]))


@pytest.mark.parametrize("values", [
    [55.2, 61.0, 48.3, 70.1, 52.9, 66.4, 59.9, 41.0, 63.3, 57.7],  # roughly symmetric
    [0.1, 0.3, 0.2, 0.4, 0.2, 5.5, 0.3, 0.1, 0.2, 9.0, 0.4, 0.3],  # skewed: BCa moves away from the percentile
])
def test_bca_interval_matches_scipy_bootstrap(values):
    from scipy import stats

    x = np.asarray(values)
    ours = bca_interval(x, resamples=40000, seed=1)
    ref = stats.bootstrap((x,), np.mean, confidence_level=0.95, n_resamples=40000, method="BCa",
                          random_state=np.random.default_rng(2)).confidence_interval
    width = ref.high - ref.low
    # two independent Monte-Carlo runs of the same interval: they agree to a few % of its width
    assert ours["lo"] == pytest.approx(ref.low, abs=0.04 * width)
    assert ours["hi"] == pytest.approx(ref.high, abs=0.04 * width)
    assert ours["mean"] == pytest.approx(x.mean())
    const = bca_interval([3.0, 3.0, 3.0])
    assert const["lo"] == const["hi"] == 3.0
    assert mean_interval(x, "bca", resamples=2000, seed=1) == bca_interval(x, resamples=2000, seed=1)
    with pytest.raises(ValueError, match="unknown interval"):
        mean_interval(x, "wald")


def test_bca_differs_from_the_percentile_interval_on_skewed_data():
    x = [0.1, 0.3, 0.2, 0.4, 0.2, 5.5, 0.3, 0.1, 0.2, 9.0, 0.4, 0.3]
    bca, pct = bca_interval(x, resamples=20000, seed=0), bootstrap_mean(x, resamples=20000, seed=0)
    assert bca["hi"] > pct["hi"] + 0.1  # the acceleration stretches the long tail's side


def test_holm_against_the_step_down_definition():
    p = [0.01, 0.04, 0.03, 0.005, math.nan, 0.5]
    got = holm(p)
    # by hand: sorted 0.005, 0.01, 0.03, 0.04, 0.5 (m = 5) → ×5, ×4, ×3, ×2, ×1, running max, capped at 1
    expected = [0.04, 0.09, 0.09, 0.025, math.nan, 0.5]
    for g, e in zip(got, expected, strict=True):
        assert (math.isnan(g) and math.isnan(e)) or g == pytest.approx(e, rel=1e-12)
    assert holm([]) == [] and holm([0.2]) == [0.2] and holm([0.9, 0.8]) == [1.0, 1.0]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 1, allow_nan=False), min_size=1, max_size=15))
def test_holm_is_monotone_and_never_below_the_raw_p(ps):
    adj = holm(ps)
    assert all(a >= p - 1e-15 and a <= 1.0 for a, p in zip(adj, ps, strict=True))
    order = np.argsort(ps, kind="stable")
    assert all(adj[order[i]] <= adj[order[i + 1]] + 1e-15 for i in range(len(ps) - 1))


def test_verdict_from_p_and_replication():
    assert verdict_from_p("HOTA", 1.2, 0.01) == HELPS and verdict_from_p("HOTA", -1.2, 0.01) == HURTS
    assert verdict_from_p("IDSW", -3.0, 0.01) == HELPS and verdict_from_p("IDSW_per100", 3.0, 0.01) == HURTS
    assert verdict_from_p("HOTA", 1.2, 0.06) == NO_EFFECT and verdict_from_p("HOTA", 1.0, math.nan) == TOO_FEW
    assert replication(HELPS, HELPS) == "replicated" and replication(HELPS, NO_EFFECT) == "not replicated"
    assert replication(NO_EFFECT, NO_EFFECT) == "replicated: no effect" and replication(HELPS, HURTS) == "not replicated"


def test_the_study_interval_is_the_one_the_coverage_check_supports():
    """The choice of DEFAULT_INTERVAL rests on benchmarks/study_interval_coverage.py: at the study's n = 6 the
    percentile bootstrap and BCa cover a normal mean far less often than 95 %, the t interval does not."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "study_interval_coverage.py"
    spec = importlib.util.spec_from_file_location("coverage_bench", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    res = bench.coverage(6, "normal", reps=300, resamples=400, seed=0)
    assert DEFAULT_INTERVAL == "t"
    assert res["t"][0] >= 0.92  # 95 % nominal; 300 samples: standard error ≈ 0.013
    assert res["percentile"][0] < res["t"][0] - 0.04 and res["bca"][0] < res["t"][0] - 0.04
