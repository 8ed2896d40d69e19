"""Batched 10-state constant-velocity Kalman filter (AB3DMOT's model).

State ``s = (x, y, z, ry, l, w, h, vx, vy, vz)``: the box ``[x, y, z, ry, l, w, h]`` (camera frame,
bottom centre, metres / radians) and the velocity of the bottom centre in metres per frame.
The measurement is the seven box terms. One time step = one frame.

Noise model (AB3DMOT, Weng et al. 2020): initial covariance ``P0 = diag(10 × 7, 1e4 × 3)``,
process noise ``Q = diag(1 × 7, 0.01 × 3)``, measurement noise ``R = I_7``.

All functions act on every track at once: ``x (T, 10)``, ``P (T, 10, 10)``.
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
    """Map angles to ``[-π, π)`` (AB3DMOT's ``within_range``)."""
    t = np.asarray(theta, dtype=np.float64).copy()
    t = np.where(t >= np.pi, t - 2 * np.pi, t)
    t = np.where(t < -np.pi, t + 2 * np.pi, t)
    return t


def orientation_correction(theta_pred: np.ndarray, theta_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Make predicted and observed yaw differ by at most 90° (a box looks the same turned by π).

    If the two differ by more than 90° (and less than 270°) the prediction is flipped by π; a
    remaining difference above 270° is removed by a 2π shift of the prediction. Vectorized.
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


class BatchKalman:
    """Predict and update many independent constant-velocity filters at once."""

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
        # Joseph-free form as in filterpy's default: P = (I - KH) P (I - KH)ᵀ + K R Kᵀ
        P = I_KH @ P @ I_KH.transpose(0, 2, 1) + K @ self._R @ K.transpose(0, 2, 1)
        return x, P
