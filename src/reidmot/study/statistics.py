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

#: the per-sequence metrics a study cell records
CELL_METRICS = ("HOTA", "DetA", "AssA", "MOTA", "IDSW", "IDF1")
#: the metrics whose paired difference to the geometry row is reported (issue 11)
DIFF_METRICS = ("HOTA", "AssA", "IDSW", "IDF1")
#: whether a larger value of the metric is better (IDSW: fewer identity switches are better)
HIGHER_IS_BETTER = {"HOTA": True, "DetA": True, "AssA": True, "MOTA": True, "IDF1": True, "IDSW": False}

HELPS, HURTS, NO_EFFECT, TOO_FEW = "helps", "hurts", "no detectable effect", "too few sequences"

DEFAULT_RESAMPLES = 10000


def paired_difference(a, b, confidence: float = 0.95) -> dict:
    """Mean of ``b − a`` over paired values with a Student-t interval; ``n`` pairs."""
    from scipy import stats

    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    if a.shape != b.shape:  # NumPy would broadcast one value against all of the others: a wrong mean, silently
        raise ValueError(f"paired_difference: {len(a)} baseline values but {len(b)} paired values")
    d = b - a
    n = len(d)
    mean = float(d.mean()) if n else math.nan
    if n < 2:
        return {"n": n, "mean": mean, "lo": math.nan, "hi": math.nan}
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1) * d.std(ddof=1) / math.sqrt(n))
    return {"n": n, "mean": mean, "lo": mean - half, "hi": mean + half}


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
