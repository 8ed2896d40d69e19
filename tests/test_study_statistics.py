"""Bootstrap intervals and verdicts of the study (reidmot.study.statistics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reidmot.study.statistics import (
    HELPS,
    HURTS,
    NO_EFFECT,
    TOO_FEW,
    bootstrap_mean,
    paired_bootstrap,
    verdict,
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
