"""Bootstrap confidence intervals over sequences and the verdicts drawn from them.

Every table cell of a study is a mean over sequences (one value per simulated seed, or per KITTI
sequence) with a 95 % percentile-bootstrap interval (:func:`bootstrap_mean`); every appearance row is
compared with the geometry-only row *on the same sequences* by the paired bootstrap of the per-sequence
differences (:func:`paired_bootstrap`: the sequences are resampled, each keeping both of its values, so the
sequence-to-sequence spread that both rows share cancels). The Student-t interval of the same paired
differences (:func:`paired_difference`) is reported beside it as a cross-check.

The metrics a study cell records (:data:`CELL_METRICS`), those compared with the geometry row
(:data:`DIFF_METRICS`) and each metric's direction (:data:`HIGHER_IS_BETTER`) are defined here, once.

Everything is deterministic: the resampling indices come from ``numpy.random.default_rng(seed)``.

Sign convention: a difference is always ``appearance − geometry`` in the metric's own unit. For HOTA,
AssA, IDF1, MOTA (higher is better) a positive difference means appearance helps; for IDSW (identity
switches, fewer is better) a *negative* difference means appearance helps. :func:`verdict` applies that.
"""

from __future__ import annotations

import math

import numpy as np

#: the per-sequence metrics a study cell takes from TrackEval
CELL_METRICS = ("HOTA", "DetA", "AssA", "MOTA", "IDSW", "IDF1")
#: identity switches per 100 ground-truth identities of the sequence: a rate, so that scenarios with many
#: people (crowd) do not dominate a pooled mean of counts (issue 19)
IDSW_RATE = "IDSW_per100"
#: every per-sequence metric of a cell: TrackEval's and the rate
SEQUENCE_METRICS = (*CELL_METRICS, IDSW_RATE)
#: the metrics whose paired difference to the geometry row is reported
DIFF_METRICS = ("HOTA", "AssA", "IDSW", IDSW_RATE, "IDF1")
#: whether a larger value of the metric is better (IDSW: fewer identity switches are better)
HIGHER_IS_BETTER = {"HOTA": True, "DetA": True, "AssA": True, "MOTA": True, "IDF1": True, "IDSW": False,
                    IDSW_RATE: False}

HELPS, HURTS, NO_EFFECT, TOO_FEW = "helps", "hurts", "no detectable effect", "too few sequences"

DEFAULT_RESAMPLES = 10000


def paired_difference(a, b, confidence: float = 0.95) -> dict:
    """Mean of ``b − a`` over paired values with a Student-t interval (:func:`t_interval`); ``n`` pairs."""
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    if a.shape != b.shape:  # NumPy would broadcast one value against all of the others: a wrong mean, silently
        raise ValueError(f"paired_difference: {len(a)} baseline values but {len(b)} paired values")
    return t_interval(b - a, confidence)


def _resample_indices(n: int, resamples: int, seed: int) -> np.ndarray:
    """``resamples × n`` indices drawn with replacement (row ``i`` is the ``i``-th bootstrap sample)."""
    return np.random.default_rng(seed).integers(0, n, size=(resamples, n))


def _percentile_interval(stats: np.ndarray, confidence: float) -> tuple[float, float]:
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def bootstrap_mean(values, confidence: float = 0.95, resamples: int = DEFAULT_RESAMPLES, seed: int = 0) -> dict:
    """Mean of ``values`` with its percentile-bootstrap interval: ``{"n", "mean", "lo", "hi"}``.

    With fewer than two values the interval is undefined (``nan``): one sequence says nothing about the spread.
    """
    x = np.asarray(values, dtype=float).ravel()
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    if np.isnan(x).any():
        raise ValueError("bootstrap_mean: the values contain NaN (a sequence without a metric)")
    n = len(x)
    mean = float(x.mean()) if n else math.nan
    if n < 2:
        return {"n": n, "mean": mean, "lo": math.nan, "hi": math.nan}
    means = x[_resample_indices(n, resamples, seed)].mean(axis=1)
    lo, hi = _percentile_interval(means, confidence)
    return {"n": n, "mean": mean, "lo": lo, "hi": hi}


def paired_bootstrap(baseline, other, confidence: float = 0.95, resamples: int = DEFAULT_RESAMPLES,
                     seed: int = 0) -> dict:
    """Mean of ``other − baseline`` over paired sequences with its paired-bootstrap interval.

    ``baseline[i]`` and ``other[i]`` must be the same sequence. Returns ``{"n", "mean", "lo", "hi", "t_lo",
    "t_hi"}``; ``t_lo``/``t_hi`` are the Student-t interval of the same differences (a cross-check).
    """
    a = np.asarray(baseline, dtype=float).ravel()
    b = np.asarray(other, dtype=float).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired_bootstrap: {len(a)} baseline values but {len(b)} paired values")
    boot = bootstrap_mean(b - a, confidence, resamples, seed)
    t = paired_difference(a, b, confidence)
    return {**boot, "t_lo": t["lo"], "t_hi": t["hi"]}


def verdict(metric: str, diff: dict) -> str:
    """``helps`` / ``hurts`` / ``no detectable effect`` for an ``appearance − geometry`` interval.

    The interval must exclude zero (strictly) for an effect: ``lo > 0`` or ``hi < 0``. For a metric where
    fewer is better (IDSW) the direction flips: an interval below zero means fewer switches, i.e. helps.
    An undefined interval (fewer than two sequences) is ``too few sequences``.
    """
    if metric not in HIGHER_IS_BETTER:
        raise ValueError(f"no direction known for metric {metric!r}: one of {', '.join(HIGHER_IS_BETTER)}")
    lo, hi = diff["lo"], diff["hi"]
    if lo is None or hi is None or math.isnan(lo) or math.isnan(hi):
        return TOO_FEW
    if lo > 0:
        return HELPS if HIGHER_IS_BETTER[metric] else HURTS
    if hi < 0:
        return HURTS if HIGHER_IS_BETTER[metric] else HELPS
    return NO_EFFECT


# ------------------------------------------------------------------ interval methods, p-values, Holm (issue 19)

#: the interval methods :func:`mean_interval` knows: Student-t, bias-corrected and accelerated bootstrap, percentile
INTERVAL_METHODS = ("t", "bca", "percentile")
#: the study's interval for a mean over sequences: chosen by the coverage simulation of
#: ``benchmarks/study_interval_coverage.py`` at the study's n (docs/study.md, "Statistics"): at n = 6–12 the
#: Student-t interval keeps its 95 % best on normal, skewed and heavy-tailed differences; the percentile
#: bootstrap and BCa under-cover (BCa the most on skewed data at n = 6)
DEFAULT_INTERVAL = "t"


def t_interval(values, confidence: float = 0.95) -> dict:
    """Mean of ``values`` with its Student-t interval ``mean ± t_{n−1} s/√n``: ``{"n", "mean", "lo", "hi"}``."""
    x = _finite(values, "t_interval")
    n = len(x)
    mean = float(x.mean()) if n else math.nan
    if n < 2:
        return {"n": n, "mean": mean, "lo": math.nan, "hi": math.nan}
    from scipy import stats

    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return {"n": n, "mean": mean, "lo": mean - half, "hi": mean + half}


def bca_interval(values, confidence: float = 0.95, resamples: int = DEFAULT_RESAMPLES, seed: int = 0) -> dict:
    """Mean of ``values`` with its bias-corrected and accelerated bootstrap interval (Efron 1987).

    ``z0 = Φ⁻¹(share of bootstrap means below the mean)``, acceleration ``a`` from the jackknife means; the
    interval is the bootstrap means' quantiles at ``Φ(z0 + (z0 + z)/(1 − a (z0 + z)))`` for ``z = ±z_{α/2}``.
    Values all equal: the interval is that value (no spread to resample).
    """
    from scipy.special import ndtr, ndtri

    x = _finite(values, "bca_interval")
    n = len(x)
    mean = float(x.mean()) if n else math.nan
    if n < 2:
        return {"n": n, "mean": mean, "lo": math.nan, "hi": math.nan}
    if np.ptp(x) == 0.0:
        return {"n": n, "mean": mean, "lo": mean, "hi": mean}
    means = x[_resample_indices(n, resamples, seed)].mean(axis=1)
    # scipy.stats.bootstrap counts ties as half below: the same convention
    z0 = float(ndtri((np.sum(means < mean) + 0.5 * np.sum(means == mean)) / resamples))
    jack = (x.sum() - x) / (n - 1)
    d = jack.mean() - jack
    denom = 6.0 * float(np.sum(d ** 2)) ** 1.5
    a = float(np.sum(d ** 3)) / denom if denom > 0 else 0.0
    z = ndtri(np.array([(1 - confidence) / 2, (1 + confidence) / 2]))
    q = ndtr(z0 + (z0 + z) / (1 - a * (z0 + z)))
    lo, hi = np.quantile(means, q)
    return {"n": n, "mean": mean, "lo": float(lo), "hi": float(hi)}


def mean_interval(values, method: str = DEFAULT_INTERVAL, confidence: float = 0.95,
                  resamples: int = DEFAULT_RESAMPLES, seed: int = 0) -> dict:
    """The mean of ``values`` with its interval by ``method`` (one of :data:`INTERVAL_METHODS`)."""
    if method == "t":
        return t_interval(values, confidence)
    if method == "bca":
        return bca_interval(values, confidence, resamples, seed)
    if method == "percentile":
        return bootstrap_mean(values, confidence, resamples, seed)
    raise ValueError(f"unknown interval method {method!r}: one of {', '.join(INTERVAL_METHODS)}")


def t_test_p(values) -> float:
    """Two-sided p-value of the one-sample t-test of mean 0 (the test behind :func:`t_interval`): ``nan`` for
    fewer than two values; 1 when every value is 0, 0 when they are all the same non-zero value."""
    x = _finite(values, "t_test_p")
    if len(x) < 2:
        return math.nan
    if np.ptp(x) == 0.0:
        return 1.0 if x[0] == 0.0 else 0.0
    from scipy import stats

    return float(stats.ttest_1samp(x, 0.0).pvalue)


def holm(pvalues) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error control), in the order given; ``nan`` stays ``nan``
    and is not counted in the family. ``p_adj(i) = max_{j ≤ i} min(1, (m − j + 1) p_(j))`` over sorted p."""
    p = np.asarray(pvalues, dtype=float).ravel()
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(~np.isnan(p))
    m = len(ok)
    if m:
        order = ok[np.argsort(p[ok], kind="stable")]
        adj = np.minimum(1.0, (m - np.arange(m)) * p[order])
        out[order] = np.maximum.accumulate(adj)
    return [float(v) for v in out]


def verdict_from_p(metric: str, mean: float, p: float, alpha: float = 0.05) -> str:
    """``helps`` / ``hurts`` / ``no detectable effect`` from a (corrected) p-value and the sign of the mean
    difference (IDSW: fewer is better, so a negative difference helps)."""
    if metric not in HIGHER_IS_BETTER:
        raise ValueError(f"no direction known for metric {metric!r}: one of {', '.join(HIGHER_IS_BETTER)}")
    if p is None or math.isnan(p):
        return TOO_FEW
    if p >= alpha or mean == 0:
        return NO_EFFECT
    return HELPS if (mean > 0) == HIGHER_IS_BETTER[metric] else HURTS


def replication(verdict_a: str, verdict_b: str) -> str:
    """Whether two disjoint blocks of test seeds agree: ``replicated`` (the same effect in both),
    ``replicated: no effect`` (neither detects one), else ``not replicated``."""
    if TOO_FEW in (verdict_a, verdict_b):
        return TOO_FEW
    if verdict_a == verdict_b:
        return "replicated" if verdict_a != NO_EFFECT else "replicated: no effect"
    return "not replicated"


def _finite(values, who: str) -> np.ndarray:
    x = np.asarray(values, dtype=float).ravel()
    if np.isnan(x).any():
        raise ValueError(f"{who}: the values contain NaN (a sequence without a metric)")
    return x
