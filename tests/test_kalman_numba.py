"""The compiled Kalman update of ``CompactKalman`` equals its NumPy code (the reference) to 1e-12: the two are
the same arithmetic, but a compiler may reorder or fuse it (not bit-identity: that would test a compiler version)."""

from __future__ import annotations

import numpy as np
import pytest

from reidmot.geometry.iou import NO_NUMBA_ENV
from reidmot.tracking import kalman
from reidmot.tracking.kalman import CompactKalman

pytest.importorskip("numba")


def states(rng, k):
    x = np.column_stack([rng.normal(0, 10, (k, 3)), rng.uniform(-np.pi, np.pi, k), rng.uniform(0.3, 2, (k, 3)),
                         rng.normal(0, 0.3, (k, 3))])
    cov = np.column_stack([rng.uniform(0.01, 10, k), rng.uniform(-1, 1, k), rng.uniform(0.01, 10, k),
                           rng.uniform(0.01, 10, k)])
    z = x[:, :7] + rng.normal(0, 0.3, (k, 7))
    z[:, 3] = rng.uniform(-np.pi, np.pi, k)  # any yaw: innovations beyond ±90° and updated yaws beyond ±π
    return x, cov, z


def test_compiled_update_equals_numpy(monkeypatch):
    rng = np.random.default_rng(0)
    monkeypatch.delenv(NO_NUMBA_ENV, raising=False)
    kf = CompactKalman()
    assert kalman._compiled_update() is not None
    for k in (1, 3, 40):
        x, cov, z = states(rng, k)
        table = np.zeros((k, 26))  # the tracker's layout: non-contiguous column views of one table
        table[:, :10], table[:, 10:14] = x, cov
        x_fast, cov_fast = table.copy(), table.copy()
        kf.update(x_fast[:, :10], cov_fast[:, 10:14], z)
        monkeypatch.setenv(NO_NUMBA_ENV, "1")
        assert kalman._compiled_update() is None
        x_ref, cov_ref = table.copy(), table.copy()
        kf.update(x_ref[:, :10], cov_ref[:, 10:14], z)
        monkeypatch.delenv(NO_NUMBA_ENV)
        np.testing.assert_allclose(x_fast, x_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cov_fast, cov_ref, rtol=1e-12, atol=1e-12)
        assert not np.array_equal(x_fast[:, :10], x)  # it did update
        assert np.all(np.abs(x_fast[:, 3]) <= np.pi)
