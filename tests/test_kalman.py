"""The batched Kalman filters against a plain per-track reference (filterpy's equations)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from reidmot.tracking.kalman import (
    BatchKalman,
    CompactKalman,
    KalmanModel,
    compact_to_full,
    orientation_correction,
    within_range,
    wrap_angle,
    yaw_innovation,
)


# ----------------------------------------------------------------- the reference, one track at a time
def ref_within_range(t: float) -> float:
    if t >= math.pi:
        t -= 2 * math.pi
    if t < -math.pi:
        t += 2 * math.pi
    return t


def ref_orientation_correction(tp: float, to: float) -> tuple[float, float]:
    """AB3DMOT's ``orientation_correction``, verbatim in scalar Python."""
    tp, to = ref_within_range(tp), ref_within_range(to)
    if math.pi / 2 < abs(to - tp) < 3 * math.pi / 2:
        tp = ref_within_range(tp + math.pi)
    if abs(to - tp) >= 3 * math.pi / 2:
        tp += 2 * math.pi if to > 0 else -2 * math.pi
    return tp, to


class RefTrack:
    """filterpy-style constant-velocity filter: x = F x, P = F P Fᵀ + Q; Joseph-form update."""

    def __init__(self, box, m: KalmanModel):
        self.m = m
        self.F = np.eye(10)
        self.F[0, 7] = self.F[1, 8] = self.F[2, 9] = m.dt
        self.H = np.eye(7, 10)
        self.Q = np.diag([m.q_box] * 7 + [m.q_velocity] * 3)
        self.R = np.eye(7) * m.r_box
        self.x = np.concatenate([box, np.zeros(3)])
        self.P = np.diag([m.p0_box] * 7 + [m.p0_velocity] * 3)

    def predict(self):
        self.x = self.F @ self.x
        self.P = self.F @ self.P @ self.F.T + self.Q

    def update(self, z):
        z = np.array(z, dtype=float)
        self.x[3], z[3] = ref_orientation_correction(self.x[3], z[3])
        y = z - self.H @ self.x
        S = self.H @ self.P @ self.H.T + self.R
        K = self.P @ self.H.T @ np.linalg.inv(S)
        self.x = self.x + K @ y
        I_KH = np.eye(10) - K @ self.H
        self.P = I_KH @ self.P @ I_KH.T + K @ self.R @ K.T
        self.x[3] = ref_within_range(self.x[3])


def _random_run(rng, model, n_tracks=4, steps=12):
    """A random life: each step predicts every track and updates a random subset."""
    boxes = np.column_stack([rng.uniform(-10, 10, n_tracks), rng.uniform(0, 2, n_tracks), rng.uniform(5, 40, n_tracks),
                             rng.uniform(-3.1, 3.1, n_tracks), rng.uniform(0.4, 2, (n_tracks, 3))])
    schedule = []
    for _ in range(steps):
        matched = rng.random(n_tracks) < 0.7
        z = boxes + rng.normal(0, 0.2, boxes.shape)
        z[:, 3] = rng.uniform(-3.5, 3.5, n_tracks)  # any yaw, also flipped and beyond ±π
        schedule.append((matched, z))
    return boxes, schedule


@pytest.mark.parametrize("model", [KalmanModel(), KalmanModel(p0_box=3.0, p0_velocity=50.0, q_box=0.5,
                                                               q_velocity=0.2, r_box=2.0, dt=0.5)])
def test_compact_filter_equals_the_reference(model):
    rng = np.random.default_rng(0)
    boxes, schedule = _random_run(rng, model)
    refs = [RefTrack(b, model) for b in boxes]
    kf = CompactKalman(model)
    x = np.zeros((len(boxes), 10))
    x[:, :7] = boxes
    cov = np.tile(kf.cov0, (len(boxes), 1))
    for matched, z in schedule:
        for r in refs:
            r.predict()
        kf.predict(x, cov)
        idx = np.flatnonzero(matched)
        for i in idx:
            refs[i].update(z[i])
        rows_x, rows_cov = x[idx], cov[idx]
        kf.update(rows_x, rows_cov, z[idx])
        x[idx], cov[idx] = rows_x, rows_cov
        np.testing.assert_allclose(x, [r.x for r in refs], rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(compact_to_full(cov), [r.P for r in refs], rtol=1e-10, atol=1e-9)
        assert np.all((x[idx, 3] >= -np.pi) & (x[idx, 3] < np.pi))


def test_batch_filter_equals_the_reference():
    model = KalmanModel()
    rng = np.random.default_rng(1)
    boxes, schedule = _random_run(rng, model, n_tracks=3, steps=8)
    refs = [RefTrack(b, model) for b in boxes]
    kf = BatchKalman(model)
    x, P = kf.initiate(boxes)
    for matched, z in schedule:
        for r in refs:
            r.predict()
        x, P = kf.predict(x, P)
        idx = np.flatnonzero(matched)
        for i in idx:
            refs[i].update(z[i])
        xs, zs = x[idx].copy(), z[idx].copy()
        xs[:, 3], zs[:, 3] = orientation_correction(xs[:, 3], zs[:, 3])
        xs, Ps = kf.update(xs, P[idx], zs)
        xs[:, 3] = within_range(xs[:, 3])
        x[idx], P[idx] = xs, Ps
        np.testing.assert_allclose(x, [r.x for r in refs], rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(P, [r.P for r in refs], rtol=1e-10, atol=1e-9)


def test_compact_covariance_is_the_full_one():
    kf = CompactKalman()
    m = kf.model
    P0 = compact_to_full(kf.cov0)[0]
    np.testing.assert_array_equal(P0, m.P0)
    cov = np.array([[3.0, 0.5, 7.0, 2.0]])
    x = np.zeros((1, 10))
    kf.predict(x, cov)
    P = compact_to_full([[3.0, 0.5, 7.0, 2.0]])[0]
    np.testing.assert_allclose(compact_to_full(cov)[0], m.F @ P @ m.F.T + m.Q)


@pytest.mark.parametrize("tp, to", [
    (0.0, 0.1), (0.0, np.deg2rad(80)), (0.0, np.deg2rad(100)), (0.0, np.deg2rad(179)), (0.0, np.deg2rad(181)),
    (0.3, 0.3 + np.deg2rad(260)), (0.3, 0.3 + np.deg2rad(280)), (-3.0, 3.0), (3.0, -3.0), (3.1, -3.1),
    (-3.1, 1.5), (2.0, -2.0), (0.5, 3.5), (-0.5, -3.6), (np.pi - 1e-6, -np.pi + 1e-6),
])
def test_orientation_correction_cases(tp, to):
    want_tp, want_to = ref_orientation_correction(tp, to)
    got_tp, got_to = orientation_correction(np.array([tp]), np.array([to]))
    assert got_tp[0] == pytest.approx(want_tp, abs=1e-12) and got_to[0] == pytest.approx(want_to, abs=1e-12)
    # the compact filter's innovation is the corrected difference, at most 90°
    innov = yaw_innovation(np.array([tp]), np.array([to]))[0]
    assert innov == pytest.approx(want_to - want_tp, abs=1e-12)
    assert abs(innov) <= np.pi / 2 + 1e-12
    # and the updated yaw is the reference one
    ref = RefTrack([0, 0, 10, tp, 1, 1, 1], KalmanModel())
    ref.update([0, 0, 10, to, 1, 1, 1])
    kf = CompactKalman()
    x = np.array([[0, 0, 10, tp, 1, 1, 1, 0, 0, 0]], dtype=float)
    cov = kf.cov0[None].copy()
    kf.update(x, cov, np.array([[0, 0, 10, to, 1, 1, 1]], dtype=float))
    assert x[0, 3] == pytest.approx(ref.x[3], abs=1e-12)


def test_angle_helpers():
    t = np.array([-7.0, -np.pi, -1.0, 0.0, np.pi - 1e-9, np.pi, 4.0, 9.0])
    w = wrap_angle(t)
    assert np.all((w >= -np.pi) & (w < np.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(t), atol=1e-12)
    inside = (t >= -3 * np.pi) & (t < 3 * np.pi)
    np.testing.assert_allclose(w[inside], within_range(t[inside]), atol=1e-12)
    assert wrap_angle(np.array([0.25]))[0] == 0.25  # values in range are left exactly as they are
