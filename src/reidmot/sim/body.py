"""Articulated pedestrian bodies made of ellipsoids (head, torso, hips, bag) and capsules (limbs).

A body is built in the person's local frame ``(f, s, u)``: ``f`` forward (the heading), ``s`` to the
side, ``u`` up from the ground point below the pelvis (metres), then placed in the world. Walking
swings legs and arms with the gait phase. The ground-truth 3D box of a person has constant size
per identity, computed from the body's extent over a whole gait cycle at full swing, so every
rendered pixel and every LiDAR return of that person lies inside its box.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from reidmot.sim.appearance import Appearance

# part codes (materials)
HEAD, NECK, TORSO, HIPS, UPPER_ARM, FOREARM, THIGH, SHIN, FOOT, BAG = range(10)
PART_NAMES = ("head", "neck", "torso", "hips", "upper_arm", "forearm", "thigh", "shin", "foot", "bag")


@dataclass
class BodyPrims:
    """A body's primitives in local coordinates.

    ``ell_c (ne, 3)``, ``ell_m (ne, 3, 3)`` (semi-axis vectors as columns), ``ell_part (ne,)``;
    ``cap_a, cap_b (nc, 3)``, ``cap_r (nc,)``, ``cap_part (nc,)``.
    """

    ell_c: np.ndarray
    ell_m: np.ndarray
    ell_part: np.ndarray
    cap_a: np.ndarray
    cap_b: np.ndarray
    cap_r: np.ndarray
    cap_part: np.ndarray


def _leg_arm_angles(phase: float, amp_scale: float, arm_swing: float):
    a = 0.36 * amp_scale
    th = a * np.sin(phase)
    legs = []
    for side, sign in ((1.0, 1.0), (-1.0, -1.0)):
        theta = sign * th
        # the knee bends while the leg swings forward
        kappa = 0.6 * amp_scale * max(0.0, sign * np.cos(phase))
        legs.append((side, theta, kappa))
    arms = []
    for side, sign in ((1.0, -1.0), (-1.0, 1.0)):
        phi = sign * arm_swing * amp_scale * np.sin(phase)
        arms.append((side, phi, 0.25 + 0.25 * amp_scale * max(0.0, np.sin(phi + 0.3))))
    return legs, arms


SEAT_HEIGHT = 0.46  # metres: where a sitting person's hip joints are


def body_local(app: Appearance, phase: float, amp_scale: float, sitting: bool = False) -> BodyPrims:
    """The body of ``app`` at gait ``phase`` with swing amplitude ``amp_scale`` in ``[0, 1]``
    (or seated, thighs forward, on a seat ``SEAT_HEIGHT`` high)."""
    H, b = app.height, app.build
    dz = (SEAT_HEIGHT - 0.525 * H) if sitting else 0.0  # the upper body moves down when sitting
    ell_c, ell_m, ell_p = [], [], []
    cap_a, cap_b, cap_r, cap_p = [], [], [], []

    def ell(c, semi, part):
        c = (c[0], c[1], c[2] + dz)
        ell_c.append(c)
        ell_m.append(np.diag(semi))
        ell_p.append(part)

    def cap(a, bb, r, part):
        cap_a.append(a)
        cap_b.append(bb)
        cap_r.append(r)
        cap_p.append(part)

    # head (top at ~0.995 H), neck, torso, hips
    ell((0.006 * H, 0.0, 0.925 * H), (0.058 * H, 0.052 * H, 0.068 * H), HEAD)
    cap((0.0, 0.0, 0.835 * H + dz), (0.0, 0.0, 0.885 * H + dz), 0.03 * H, NECK)
    torso_semi_f = 0.066 * H * b
    torso_semi_s = 0.104 * H * b
    ell((0.0, 0.0, 0.70 * H), (torso_semi_f, torso_semi_s, 0.145 * H), TORSO)
    ell((0.0, 0.0, 0.545 * H), (0.064 * H * b, 0.094 * H * b, 0.062 * H), HIPS)

    legs, arms = _leg_arm_angles(phase, amp_scale, app.arm_swing)
    hip_u = 0.525 * H + dz
    lt, ls = 0.245 * H, 0.238 * H
    if sitting:  # thighs forward, shins down, forearms resting forward
        legs = [(1.0, np.pi / 2, np.pi / 2), (-1.0, np.pi / 2 - 0.08, np.pi / 2 - 0.08)]
        arms = [(1.0, 0.25, 1.1), (-1.0, 0.2, 1.2)]
    for side, theta, kappa in legs:
        hip = np.array([0.0, side * 0.05 * H * b, hip_u])
        knee = hip + lt * np.array([np.sin(theta), 0.0, -np.cos(theta)])
        ank = knee + ls * np.array([np.sin(theta - kappa), 0.0, -np.cos(theta - kappa)])
        ank[2] = max(ank[2], 0.04 * H)
        if sitting:
            ank = np.array([knee[0] + 0.03, knee[1], 0.04 * H])
        cap(hip, knee, 0.037 * H * b, THIGH)
        cap(knee, ank, 0.029 * H * b, SHIN)
        toe = ank + np.array([0.07 * H, 0.0, -0.02 * H])
        toe[2] = max(toe[2], 0.016 * H)
        cap(ank, toe, 0.016 * H + 0.004, FOOT)
    sh_u = 0.80 * H + dz
    ua, fa = 0.175 * H, 0.165 * H
    for side, phi, bend in arms:
        sh = np.array([0.0, side * (torso_semi_s + 0.018 * H), sh_u])
        abd = 0.07
        elbow = sh + ua * np.array([np.sin(phi), side * np.sin(abd), -np.cos(phi)])
        wrist = elbow + fa * np.array([np.sin(phi + bend), side * np.sin(abd), -np.cos(phi + bend)])
        cap(sh, elbow, 0.027 * H * b, UPPER_ARM)
        cap(elbow, wrist, 0.023 * H * b, FOREARM)
    if app.bag == "backpack" and not sitting:
        ell((-(torso_semi_f + 0.07), 0.0, 0.71 * H), (0.075, 0.13 * b, 0.17), BAG)
    elif app.bag == "shoulder":
        ell((0.02, torso_semi_s + 0.065 * b + 0.02, 0.55 * H), (0.11, 0.045, 0.09), BAG)
    return BodyPrims(
        np.array(ell_c, dtype=np.float64), np.array(ell_m, dtype=np.float64), np.array(ell_p),
        np.array(cap_a, dtype=np.float64), np.array(cap_b, dtype=np.float64), np.array(cap_r, dtype=np.float64),
        np.array(cap_p),
    )


def _local_extent(bp: BodyPrims) -> tuple[float, float, float]:
    """Max |f|, max |s| and max u of a body's surface (exact for these primitives)."""
    ext_e = np.sqrt((bp.ell_m ** 2).sum(axis=2))  # (ne, 3) half-extents per axis
    f = max(np.max(np.abs(bp.ell_c[:, 0]) + ext_e[:, 0]),
            np.max(np.maximum(np.abs(bp.cap_a[:, 0]), np.abs(bp.cap_b[:, 0])) + bp.cap_r))
    s = max(np.max(np.abs(bp.ell_c[:, 1]) + ext_e[:, 1]),
            np.max(np.maximum(np.abs(bp.cap_a[:, 1]), np.abs(bp.cap_b[:, 1])) + bp.cap_r))
    u = max(np.max(bp.ell_c[:, 2] + ext_e[:, 2]), np.max(np.maximum(bp.cap_a[:, 2], bp.cap_b[:, 2]) + bp.cap_r))
    return float(f), float(s), float(u)


@lru_cache(maxsize=4096)
def _box_size_cached(app: Appearance, sitting: bool) -> tuple[float, float, float]:
    fs, ss, us = [], [], []
    for ph in np.linspace(0, 2 * np.pi, 24, endpoint=False):
        f, s, u = _local_extent(body_local(app, ph, 1.0, sitting))
        fs.append(f)
        ss.append(s)
        us.append(u)
    margin = 0.01
    h = max(us) + margin / 2
    return 2 * max(fs) + margin, 2 * max(ss) + margin, h if sitting else max(h, app.height)


def box_size(app: Appearance, sitting: bool = False) -> tuple[float, float, float]:
    """The identity's 3D box size ``(l, w, h)``: contains the body at every gait phase."""
    return _box_size_cached(app, bool(sitting))


def local_to_world_matrix(psi: float) -> np.ndarray:
    """Columns: the world directions of local ``f``, ``s`` and ``u`` for heading ``psi``."""
    c, s = np.cos(psi), np.sin(psi)
    F = np.array([c, 0.0, s])
    S = np.array([-s, 0.0, c])
    U = np.array([0.0, -1.0, 0.0])
    return np.stack([F, S, U], axis=1)


def body_world(app: Appearance, x: float, z: float, ground_y: float, psi: float, phase: float, speed: float,
               sitting: bool = False) -> BodyPrims:
    """The body placed at ground point ``(x, ground_y, z)`` (world frame) with heading ``psi``."""
    amp = float(np.clip(speed / 1.2, 0.0, 1.0))
    bp = body_local(app, phase, amp, sitting)
    R = local_to_world_matrix(psi)
    base = np.array([x, ground_y, z])
    return BodyPrims(
        bp.ell_c @ R.T + base,
        R @ bp.ell_m,
        bp.ell_part,
        bp.cap_a @ R.T + base,
        bp.cap_b @ R.T + base,
        bp.cap_r,
        bp.cap_part,
    )
