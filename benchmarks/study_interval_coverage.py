"""Which 95 % interval for a mean over a handful of sequences? Coverage by simulation at the study's n.

The study compares two tracker rows by the mean of their per-sequence differences over n sequences (n = 6 per
scenario and block of test seeds, 12 pooled over two scenarios; 10/40 in the older full study). For each n and
each shape of the differences (normal; skewed: a centred log-normal; heavy-tailed: Student-t with 3 degrees of
freedom; a mixture of a few large differences among small ones, like identity switches in a crowd) it draws
``--reps`` samples with a known mean and counts how often each method's interval holds it:

* ``t``: Student-t, mean ± t_{n−1} s/√n (:func:`reidmot.study.statistics.t_interval`);
* ``percentile``: the percentile bootstrap (the study's interval before issue 19);
* ``bca``: the bias-corrected and accelerated bootstrap (:func:`reidmot.study.statistics.bca_interval`).

It prints the coverage (nominal 0.95; its Monte-Carlo standard error at 4000 reps is ≈ 0.0035) and each method's
mean width relative to the t interval's in the same run.

    .venv/bin/python benchmarks/study_interval_coverage.py [--reps 4000] [--resamples 2000] [--n 6 12 40]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from reidmot.study.statistics import INTERVAL_METHODS, mean_interval


def _draw(shape: str, rng: np.random.Generator, n: int) -> tuple[np.ndarray, float]:
    """``n`` differences of one shape and their true mean."""
    if shape == "normal":
        return rng.normal(1.0, 2.0, n), 1.0
    if shape == "skewed":  # log-normal, sigma 1: skewness ≈ 6
        return rng.lognormal(0.0, 1.0, n), float(np.exp(0.5))
    if shape == "heavy":  # Student-t, 3 degrees of freedom
        return rng.standard_t(3, n), 0.0
    if shape == "mixture":  # 85 % small differences, 15 % large ones of either sign
        big = rng.random(n) < 0.15
        return np.where(big, rng.normal(0.0, 8.0, n), rng.normal(0.0, 1.0, n)), 0.0
    raise ValueError(shape)


SHAPES = ("normal", "skewed", "heavy", "mixture")


def coverage(n: int, shape: str, reps: int, resamples: int, seed: int = 0) -> dict[str, tuple[float, float]]:
    """``{method: (coverage, mean width)}`` over ``reps`` samples of ``n`` differences."""
    rng = np.random.default_rng(seed)
    hits = {m: 0 for m in INTERVAL_METHODS}
    width = {m: 0.0 for m in INTERVAL_METHODS}
    for r in range(reps):
        x, mu = _draw(shape, rng, n)
        for m in INTERVAL_METHODS:
            iv = mean_interval(x, m, resamples=resamples, seed=r)
            hits[m] += iv["lo"] <= mu <= iv["hi"]
            width[m] += iv["hi"] - iv["lo"]
    return {m: (hits[m] / reps, width[m] / reps) for m in INTERVAL_METHODS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=4000)
    ap.add_argument("--resamples", type=int, default=2000)
    ap.add_argument("--n", type=int, nargs="+", default=[6, 12])
    args = ap.parse_args()
    t0 = time.perf_counter()
    print(f"95 % intervals of a mean: coverage over {args.reps} samples ({args.resamples} bootstrap resamples); "
          "width relative to the t interval of the same samples")
    print(f"{'n':>3} {'shape':8} " + " ".join(f"{m + ' cov':>15}" for m in INTERVAL_METHODS)
          + " " + " ".join(f"{m + ' width/t':>17}" for m in INTERVAL_METHODS))
    for n in args.n:
        for shape in SHAPES:
            res = coverage(n, shape, args.reps, args.resamples)
            print(f"{n:3d} {shape:8} " + " ".join(f"{res[m][0]:15.3f}" for m in INTERVAL_METHODS) + " "
                  + " ".join(f"{res[m][1] / res['t'][1]:17.2f}" for m in INTERVAL_METHODS), flush=True)
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
