"""Compiled (numba) Kalman update of :class:`reidmot.tracking.kalman.CompactKalman`, imported lazily.

The same element-wise operations in the same order as the NumPy code there (which stays the reference and
the fallback, ``REIDMOT_NO_NUMBA=1``), one track at a time, so that the results are bit-identical; the final
wrap of the yaw to ``[-π, π)`` is left to the caller (rare, and done by the same NumPy function).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_INV_PI = 1.0 / np.pi


@njit(cache=True)
def compact_update(x, cov, z, r):
    """In place: ``x (k, 10)``, ``cov (k, 4)`` updated with ``z (k, 7)``; returns whether some updated yaw
    has ``|yaw| >= π`` (the caller then wraps ``x[:, 3]``)."""
    pi = np.pi
    wrap = False
    y = np.empty(7)
    for t in range(x.shape[0]):
        for j in range(7):
            y[j] = z[t, j] - x[t, j]
        y[3] -= pi * np.rint(y[3] * _INV_PI)  # the yaw innovation, within 90°
        x[t, 3] = z[t, 3] - y[3]  # the corrected prediction
        a, b, c, d = cov[t, 0], cov[t, 1], cov[t, 2], cov[t, 3]
        s, s_box = a + r, d + r
        g0, g1, g3 = a / s, b / s, d / s_box  # a/S, b/S, d/S_box
        for j in range(3):
            x[t, j] += g0 * y[j]
        for j in range(3, 7):
            x[t, j] += g3 * y[j]
        for j in range(3):
            x[t, 7 + j] += g1 * y[j]
        c_new = c - b * g1
        cov[t, 0] = g0 * r
        cov[t, 1] = g1 * r
        cov[t, 2] = c_new
        cov[t, 3] = g3 * r
        if abs(x[t, 3]) >= pi:
            wrap = True
    return wrap
