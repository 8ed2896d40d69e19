"""Batched 10-state constant-velocity Kalman filter (AB3DMOT's model).

State ``s = (x, y, z, ry, l, w, h, vx, vy, vz)``: the box ``[x, y, z, ry, l, w, h]`` (camera frame,
bottom centre, metres / radians) and the velocity of the bottom centre in metres per frame.
The measurement is the seven box terms. One time step = one frame.

Noise model (AB3DMOT, Weng et al. 2020): initial covariance ``P0 = diag(10 × 7, 1e4 × 3)``,
process noise ``Q = diag(1 × 7, 0.01 × 3)``, measurement noise ``R = I_7``.

Two implementations of the same filter:

* :class:`BatchKalman` — the textbook matrix equations on full covariances ``P (T, 10, 10)``
  (filterpy's ``predict``/``update`` with the Joseph form), for reference and general use;
* :class:`CompactKalman` — what the tracker runs. ``F``, ``H``, ``Q``, ``R`` and ``P0`` act
  identically and independently on each position axis with its velocity (a 2 × 2 block) and on
  each of ``ry, l, w, h`` (a scalar random walk), so ``P`` stays block diagonal with three equal
  position–velocity blocks ``[[a, b], [b, c]]`` and four equal box variances ``d``. The tracker
  keeps just ``cov = (a, b, c, d)`` per track: predict and update become a few element-wise
  operations on ``(T, 4)`` arrays. :func:`compact_to_full` rebuilds ``P``.

All functions act on every track at once: ``x (T, 10)``, ``P (T, 10, 10)`` or ``cov (T, 4)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DIM_X = 10
DIM_Z = 7


@dataclass(frozen=True)
class KalmanModel:
    """Noise parameters of the constant-velocity model (defaults: AB3DMOT)."""

    p0_box: float = 10.0
    p0_velocity: float = 1e4
    q_box: float = 1.0
    q_velocity: float = 0.01
    r_box: float = 1.0
    dt: float = 1.0

    @property
    def F(self) -> np.ndarray:
        F = np.eye(DIM_X)
        F[0, 7] = F[1, 8] = F[2, 9] = self.dt
        return F

    @property
    def H(self) -> np.ndarray:
        return np.eye(DIM_Z, DIM_X)

    @property
    def Q(self) -> np.ndarray:
        return np.diag([self.q_box] * 7 + [self.q_velocity] * 3)

    @property
    def R(self) -> np.ndarray:
        return np.eye(DIM_Z) * self.r_box

    @property
    def P0(self) -> np.ndarray:
        return np.diag([self.p0_box] * 7 + [self.p0_velocity] * 3)


def wrap_pi_once(theta: np.ndarray) -> np.ndarray:
    """AB3DMOT's post-prediction wrap: subtract/add 2π once if outside ``[-π, π]``."""
    t = np.asarray(theta, dtype=np.float64).copy()
    t[t > np.pi] -= 2 * np.pi
    t[t < -np.pi] += 2 * np.pi
    return t


def within_range(theta: np.ndarray) -> np.ndarray:
    """Map angles to ``[-π, π)`` (AB3DMOT's ``within_range``: one shift of 2π at most)."""
    t = np.asarray(theta, dtype=np.float64).copy()
    t = np.where(t >= np.pi, t - 2 * np.pi, t)
    t = np.where(t < -np.pi, t + 2 * np.pi, t)
    return t


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Map angles (radians) to ``[-π, π)``, any number of turns (equals :func:`within_range` on ``[-3π, 3π)``)."""
    t = np.asarray(theta, dtype=np.float64)
    return t - (2 * np.pi) * np.floor(t * (0.5 / np.pi) + 0.5)


def orientation_correction(theta_pred: np.ndarray, theta_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Make predicted and observed yaw differ by at most 90° (a box looks the same turned by π).

    AB3DMOT's rule, vectorized: both angles are mapped to ``[-π, π)``; if they differ by more than
    90° (and less than 270°) the prediction is flipped by π; a remaining difference of 270° or
    more is removed by a 2π shift of the prediction. Returns the corrected ``(pred, obs)``.
    """
    tp = within_range(theta_pred)
    to = within_range(theta_obs)
    d = np.abs(to - tp)
    flip = (d > np.pi / 2) & (d < 3 * np.pi / 2)
    tp = np.where(flip, within_range(tp + np.pi), tp)
    d = np.abs(to - tp)
    wrap = d >= 3 * np.pi / 2
    tp = np.where(wrap & (to > 0), tp + 2 * np.pi, tp)
    tp = np.where(wrap & (to <= 0), tp - 2 * np.pi, tp)
    return tp, to


def yaw_innovation(theta_pred: np.ndarray, theta_obs: np.ndarray) -> np.ndarray:
    """``theta_obs - theta_pred`` reduced to ``[-π/2, π/2]`` by a multiple of π (radians).

    This is the yaw innovation AB3DMOT's update sees after :func:`orientation_correction`:
    the corrected prediction is ``theta_obs - yaw_innovation(...)`` (the prediction turned by a
    multiple of π). Differences of exactly ±90° are not flipped and ±270° are, as in AB3DMOT.
    """
    d = np.asarray(theta_obs, dtype=np.float64) - theta_pred
    return d - np.pi * np.rint(d * (1.0 / np.pi))


class BatchKalman:
    """Predict and update many independent constant-velocity filters at once (full covariances)."""

    def __init__(self, model: KalmanModel | None = None):
        self.model = model or KalmanModel()
        self._F = self.model.F
        self._Q = self.model.Q
        self._R = self.model.R
        self._P0 = self.model.P0

    def initiate(self, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """New states from boxes ``(n, 7)``: zero velocity, covariance ``P0``."""
        n = boxes.shape[0]
        x = np.zeros((n, DIM_X))
        x[:, :7] = boxes
        P = np.broadcast_to(self._P0, (n, DIM_X, DIM_X)).copy()
        return x, P

    def predict(self, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``x ← F x``, ``P ← F P Fᵀ + Q`` for all tracks, then AB3DMOT's single yaw wrap."""
        if x.shape[0] == 0:
            return x, P
        x = x.copy()
        x[:, 0:3] += self.model.dt * x[:, 7:10]
        P = self._F @ P @ self._F.T + self._Q
        x[:, 3] = wrap_pi_once(x[:, 3])
        return x, P

    def update(self, x: np.ndarray, P: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Standard update with measurements ``z (k, 7)`` for the ``k`` given states.

        The caller applies :func:`orientation_correction` to ``x[:, 3]`` and ``z[:, 3]`` first.
        """
        if x.shape[0] == 0:
            return x, P
        y = z - x[:, :7]
        S = P[:, :7, :7] + self._R  # H P Hᵀ + R
        PHt = P[:, :, :7]  # P Hᵀ
        K = np.linalg.solve(S, PHt.transpose(0, 2, 1)).transpose(0, 2, 1)  # (k, 10, 7)
        x = x + np.einsum("kij,kj->ki", K, y)
        I_KH = np.eye(DIM_X)[None] - np.concatenate([K, np.zeros((K.shape[0], DIM_X, 3))], axis=2)
        # Joseph form as in filterpy's default: P = (I - KH) P (I - KH)ᵀ + K R Kᵀ
        P = I_KH @ P @ I_KH.transpose(0, 2, 1) + K @ self._R @ K.transpose(0, 2, 1)
        return x, P


#: for each of the 10 state terms, the compact gain that updates it (0: a/S position, 3: d/S_box
#: box terms, 1: b/S velocity) and the innovation term it uses
_GAIN_OF_STATE = np.array([0, 0, 0, 3, 3, 3, 3, 1, 1, 1])
_INNOVATION_OF_STATE = np.array([0, 1, 2, 3, 4, 5, 6, 0, 1, 2])
_S_OF_GAIN = np.array([0, 0, 0, 1])


def _compiled_update():
    """:func:`reidmot.tracking._kalman_numba.compact_update`, or ``None`` when the compiled kernels are off
    (``REIDMOT_NO_NUMBA`` set or numba absent; see :func:`reidmot.geometry.iou.numba_enabled`)."""
    from reidmot.geometry.iou import numba_enabled

    if not numba_enabled():
        return None
    from reidmot.tracking._kalman_numba import compact_update

    return compact_update


def compact_to_full(cov: np.ndarray) -> np.ndarray:
    """Full covariances ``(T, 10, 10)`` from compact ``cov (T, 4) = (a, b, c, d)``."""
    cov = np.asarray(cov, dtype=np.float64).reshape(-1, 4)
    P = np.zeros((cov.shape[0], DIM_X, DIM_X))
    for i in range(3):  # position axis i and its velocity 7 + i
        P[:, i, i] = cov[:, 0]
        P[:, i, 7 + i] = P[:, 7 + i, i] = cov[:, 1]
        P[:, 7 + i, 7 + i] = cov[:, 2]
    for i in range(3, 7):
        P[:, i, i] = cov[:, 3]
    return P


class CompactKalman:
    """The AB3DMOT filter on compact covariances ``cov (T, 4) = (a, b, c, d)`` (module docstring).

    Per position axis the covariance block is ``[[a, b], [b, c]]`` (m², m²/frame, m²/frame²); ``d``
    is the variance of each of ``ry, l, w, h`` (rad² or m²). With ``S = a + r`` and
    ``S_box = d + r`` the Kalman gains are ``a/S`` (positions), ``b/S`` (velocities) and ``d/S_box``
    (box terms), and the updated covariance is ``(I - K H) P``: ``a r/S, b r/S, c - b²/S, d r/S_box``
    (equal to the Joseph form for this optimal gain). All methods work in place on views.
    """

    def __init__(self, model: KalmanModel | None = None):
        self.model = m = model or KalmanModel()
        self.cov0 = np.array([m.p0_box, 0.0, m.p0_velocity, m.p0_box])
        dt = m.dt
        # (a, b, c, d) @ A + q = F P Fᵀ + Q per block
        self._A = np.array([[1.0, 0.0, 0.0, 0.0], [2 * dt, 1.0, 0.0, 0.0], [dt * dt, dt, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        self._q = np.array([m.q_box, 0.0, m.q_velocity, m.q_box])

    def predict(self, x: np.ndarray, cov: np.ndarray) -> None:
        """In place: ``x ← F x`` (positions move by ``dt ×`` velocity) and ``P ← F P Fᵀ + Q``."""
        if self.model.dt == 1.0:
            x[:, 0:3] += x[:, 7:10]
        else:
            x[:, 0:3] += self.model.dt * x[:, 7:10]
        cov[:] = cov @ self._A + self._q

    def update(self, x: np.ndarray, cov: np.ndarray, z: np.ndarray) -> None:
        """In place: update states ``x (k, 10)`` and ``cov (k, 4)`` with measured boxes ``z (k, 7)``.

        The yaw follows AB3DMOT: the prediction is first turned by the multiple of π that brings
        it within 90° of the measurement (:func:`yaw_innovation`), and the updated yaw is mapped to
        ``[-π, π)``.
        """
        r = self.model.r_box
        kernel = _compiled_update()  # the numba kernel (speed, issue 13): bit-identical results
        if kernel is not None:
            if kernel(x, cov, z, float(r)):
                x[:, 3] = wrap_angle(x[:, 3])
            return
        y = z - x[:, :7]
        yaw = y[:, 3]  # = yaw_innovation(x[:, 3], z[:, 3]), in place
        yaw -= np.pi * np.rint(yaw * (1.0 / np.pi))
        x[:, 3] = z[:, 3] - yaw  # the corrected prediction
        gain = cov / (cov[:, 0:4:3] + r).take(_S_OF_GAIN, axis=1)  # a/S, b/S, (c/S), d/S_box
        x += gain.take(_GAIN_OF_STATE, axis=1) * y.take(_INNOVATION_OF_STATE, axis=1)
        c_new = cov[:, 2] - cov[:, 1] * gain[:, 1]
        np.multiply(gain, r, out=cov)
        cov[:, 2] = c_new
        if (np.abs(x[:, 3]) >= np.pi).any():
            x[:, 3] = wrap_angle(x[:, 3])
