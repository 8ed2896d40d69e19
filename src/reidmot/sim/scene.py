"""The simulated world: static occluders, pedestrians with plans, the ego robot, and the kinematics
that turn plans into per-frame positions.

World frame = the rectified camera frame of frame 0: x right, y down, z forward (metres); the ground
is the plane ``y = CAMERA_HEIGHT`` (the camera never pitches or rolls). Ground positions are
``(x, z)`` pairs. Time advances in frames of ``DT`` seconds (KITTI's 10 Hz).

Pedestrians follow goals with a small social-force model (goal attraction, mutual repulsion,
occluder avoidance), so they slow down, wait, turn and give way like people do. Everything is a
pure function of the plans: no random numbers are drawn here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reidmot.sim.appearance import Appearance

DT = 0.1  # seconds per frame (10 Hz)
CAMERA_HEIGHT = 1.65  # metres above the ground (KITTI's left colour camera)

OCCLUDER_KINDS = ("van", "truck", "pillar", "wall", "kiosk", "bench", "building")


@dataclass(frozen=True)
class Occluder:
    """A static object standing on the ground.

    Attributes:
        kind: one of :data:`OCCLUDER_KINDS` (``pillar`` is a vertical cylinder, the rest are boxes).
        x, z: ground position of the centre (world frame).
        ry: yaw (KITTI convention: local length axis along ``(cos ry, 0, -sin ry)``).
        l, w, h: length, width, height (metres); a pillar's radius is ``l / 2``.
        colour: linear RGB body colour.
        fp_rate: per-frame probability that the simulated detector reports a false pedestrian here.
    """

    kind: str
    x: float
    z: float
    ry: float
    l: float
    w: float
    h: float
    colour: tuple = (0.6, 0.6, 0.6)
    fp_rate: float = 0.0

    @property
    def is_cylinder(self) -> bool:
        return self.kind == "pillar"

    def footprint_distance(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance from ground points ``p (n, 2)`` to this footprint and the outward unit direction."""
        d = p - np.array([self.x, self.z])
        if self.is_cylinder:
            r = np.linalg.norm(d, axis=1)
            n = d / np.maximum(r, 1e-9)[:, None]
            return r - self.l / 2, n
        c, s = np.cos(self.ry), np.sin(self.ry)
        # local coords: forward = (c, -s) in (x, z), lateral = (s, c)
        fwd = d[:, 0] * c - d[:, 1] * s
        lat = d[:, 0] * s + d[:, 1] * c
        qf = np.clip(fwd, -self.l / 2, self.l / 2)
        ql = np.clip(lat, -self.w / 2, self.w / 2)
        ef, el = fwd - qf, lat - ql
        dist = np.hypot(ef, el)
        inside = dist < 1e-9
        # inside: push out through the nearest side
        pf = self.l / 2 - np.abs(fwd)
        pl = self.w / 2 - np.abs(lat)
        ef = np.where(inside & (pf < pl), np.sign(fwd) * 1.0, ef)
        el = np.where(inside & (pf >= pl), np.sign(lat) * 1.0, el)
        dist = np.where(inside, -np.minimum(pf, pl), dist)
        norm = np.maximum(np.hypot(ef, el), 1e-9)
        ef, el = ef / norm, el / norm
        nx = ef * c + el * s
        nz = -ef * s + el * c
        return dist, np.stack([nx, nz], axis=1)


@dataclass(frozen=True)
class Goal:
    """A waypoint: walk to ``(x, z)`` at ``speed`` m/s (``None``: the person's own), then wait ``wait`` frames."""

    x: float
    z: float
    speed: float | None = None
    wait: int = 0


@dataclass
class PersonPlan:
    """One identity: appearance, when and where it appears, and where it goes.

    ``track_id`` is the ground-truth id written in the labels. ``label`` is ``Pedestrian`` or the
    ``Person`` distractor class (a seated person, ``static`` and never moving). A walking person
    disappears after reaching its last goal.
    """

    track_id: int
    appearance: Appearance
    spawn_frame: int
    start: tuple[float, float]
    goals: list[Goal]
    label: str = "Pedestrian"
    static: bool = False
    heading: float | None = None  # initial heading (radians in the x–z plane); default towards the first goal
    tags: tuple[str, ...] = ()
    sitting: bool = False  # seated (a ``Person`` distractor on a bench); implies ``static``


@dataclass
class Scene:
    """Everything a scenario defines (before kinematics)."""

    name: str
    num_frames: int
    occluders: list[Occluder]
    persons: list[PersonPlan]
    ego_poses: np.ndarray  # (F, 4, 4) camera-to-world (frame-0 camera) poses
    road: tuple = ("z", 34.0, 44.0)  # asphalt band (axis, lo, hi) in the world frame; paving elsewhere
    meta: dict = field(default_factory=dict)


@dataclass
class Trajectories:
    """Per-frame kinematic state of every person (index = position in ``Scene.persons``).

    Attributes:
        pos: ``(F, P, 2)`` ground position ``(x, z)`` in the world frame (NaN when absent).
        heading: ``(F, P)`` heading angle ``psi`` with forward direction ``(cos psi, sin psi)`` in (x, z).
        speed: ``(F, P)`` ground speed (m/s).
        phase: ``(F, P)`` gait phase (radians).
        active: ``(F, P)`` whether the person exists in that frame.
    """

    pos: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    phase: np.ndarray
    active: np.ndarray


def simulate_kinematics(scene: Scene) -> Trajectories:
    """Run the social-force walkers over all frames (deterministic, no randomness)."""
    F, P = scene.num_frames, len(scene.persons)
    pos = np.full((F, P, 2), np.nan)
    heading = np.zeros((F, P))
    speed = np.zeros((F, P))
    phase = np.zeros((F, P))
    active = np.zeros((F, P), dtype=bool)
    if P == 0:
        return Trajectories(pos, heading, speed, phase, active)

    p = np.array([pl.start for pl in scene.persons], dtype=np.float64)
    v = np.zeros((P, 2))
    hd = np.zeros(P)
    ph = np.zeros(P)
    for i, pl in enumerate(scene.persons):
        if pl.heading is not None:
            hd[i] = pl.heading
        elif pl.goals:
            g = pl.goals[0]
            hd[i] = np.arctan2(g.z - pl.start[1], g.x - pl.start[0])
        ph[i] = (pl.track_id * 1.7) % (2 * np.pi)
    goal_idx = np.zeros(P, dtype=int)
    wait_left = np.full(P, -1)  # -1: not waiting yet at the current goal
    alive = np.zeros(P, dtype=bool)
    gone = np.zeros(P, dtype=bool)
    pref = np.array([pl.appearance.speed for pl in scene.persons])
    stride = np.array([pl.appearance.stride for pl in scene.persons])
    static = np.array([pl.static for pl in scene.persons])
    spawn = np.array([pl.spawn_frame for pl in scene.persons])
    tau = 0.45

    for f in range(F):
        alive |= (spawn <= f) & ~gone
        idx = np.flatnonzero(alive)
        # desired velocities
        vdes = np.zeros((P, 2))
        for i in idx:
            pl = scene.persons[i]
            if static[i] or goal_idx[i] >= len(pl.goals):
                continue
            g = pl.goals[goal_idx[i]]
            delta = np.array([g.x, g.z]) - p[i]
            dist = float(np.hypot(*delta))
            if dist < 0.35:
                if wait_left[i] < 0:
                    wait_left[i] = g.wait
                if wait_left[i] > 0:
                    wait_left[i] -= 1
                    continue
                goal_idx[i] += 1
                wait_left[i] = -1
                if goal_idx[i] >= len(pl.goals):
                    gone[i] = True
                    continue
                g = pl.goals[goal_idx[i]]
                delta = np.array([g.x, g.z]) - p[i]
                dist = float(np.hypot(*delta))
            s = pref[i] if g.speed is None else g.speed
            s = min(s, dist / 0.6 + 0.15)  # slow down when arriving
            vdes[i] = delta / max(dist, 1e-9) * s
        alive &= ~gone
        idx = np.flatnonzero(alive)
        if idx.size:
            force = np.zeros((idx.size, 2))
            q = p[idx]
            if idx.size > 1:
                diff = q[:, None, :] - q[None, :, :]
                d = np.linalg.norm(diff, axis=2)
                np.fill_diagonal(d, np.inf)
                n = diff / np.maximum(d, 1e-9)[..., None]
                # anisotropy: people ahead matter more than people behind
                vd = v[idx] / np.maximum(np.linalg.norm(v[idx], axis=1, keepdims=True), 1e-9)
                cos = -np.einsum("ik,ijk->ij", vd, n)
                w = 0.35 + 0.65 * (1 + cos) / 2
                mag = np.where(d < 3.0, 2.2 * np.exp((0.6 - d) / 0.35), 0.0) * w
                force += np.einsum("ij,ijk->ik", mag, n)
            ego = scene.ego_poses[f, [0, 2], 3]
            de = q - ego[None, :]
            dist = np.linalg.norm(de, axis=1)
            mag = np.where(dist < 3.0, 5.0 * np.exp((1.0 - dist) / 0.35), 0.0)
            force += (mag / np.maximum(dist, 1e-9))[:, None] * de
            for occ in scene.occluders:
                dist, n = occ.footprint_distance(q)
                mag = np.where(dist < 1.5, 6.0 * np.exp((0.35 - dist) / 0.18), 0.0)
                force += mag[:, None] * n
            moving = ~static[idx]
            acc = (vdes[idx] - v[idx]) / tau + force
            nv = v[idx] + acc * DT
            sp = np.linalg.norm(nv, axis=1)
            cap = 1.4 * np.maximum(pref[idx], 0.5)
            nv *= np.minimum(1.0, cap / np.maximum(sp, 1e-9))[:, None]
            nv[~moving] = 0.0
            v[idx] = nv
            p[idx] += nv * DT
            sp = np.linalg.norm(nv, axis=1)
            # heading follows the walking direction, smoothly; kept while standing
            for k, i in enumerate(idx):
                if sp[k] > 0.25:
                    target = np.arctan2(nv[k, 1], nv[k, 0])
                    dh = (target - hd[i] + np.pi) % (2 * np.pi) - np.pi
                    hd[i] += 0.35 * dh
                ph[i] = (ph[i] + 2 * np.pi * sp[k] * DT / stride[i]) % (2 * np.pi)
            pos[f, idx] = p[idx]
            heading[f, idx] = hd[idx]
            speed[f, idx] = sp
            phase[f, idx] = ph[idx]
            active[f, idx] = True
    return Trajectories(pos, heading, speed, phase, active)


def yaw_pose(x: float, z: float, yaw: float) -> np.ndarray:
    """A camera-to-world pose: position ``(x, 0, z)`` and a yaw about y (forward = ``(sin yaw, 0, cos yaw)``)."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    T[0, 3], T[2, 3] = x, z
    return T


def static_poses(num_frames: int) -> np.ndarray:
    return np.tile(np.eye(4), (num_frames, 1, 1))
