"""Named scenario presets: ``crossing``, ``crowd``, ``long_occlusion``, ``robot_moving``.

Each builder takes the number of frames and a seeded ``numpy.random.Generator`` and returns a
:class:`~reidmot.sim.scene.Scene`. People keep appearing for as long as the sequence runs, so
any length gives a populated scene. World frame: x right, y down, z forward (frame-0 camera).
"""

from __future__ import annotations

import numpy as np

from reidmot.sim.appearance import look_alike, sample_appearance
from reidmot.sim.scene import (
    DT,
    Goal,
    Occluder,
    PersonPlan,
    Scene,
    static_poses,
    yaw_pose,
)

SCENARIOS = ("crossing", "crowd", "long_occlusion", "robot_moving")
DEFAULT_SCENARIO = "crossing"
TAN_HALF_FOV = 0.87  # tan(41 deg): the KITTI camera's horizontal half field of view

_VAN_COLOURS = ((0.85, 0.85, 0.83), (0.55, 0.57, 0.6), (0.15, 0.25, 0.5), (0.6, 0.12, 0.1), (0.1, 0.1, 0.11))


def _van(rng, x, z, ry, kind="van", fp_rate=0.04):
    col = _VAN_COLOURS[int(rng.integers(len(_VAN_COLOURS)))]
    if kind == "truck":
        return Occluder("truck", x, z, ry, float(rng.uniform(6.5, 7.5)), 2.4, float(rng.uniform(2.8, 3.1)), col, fp_rate)
    return Occluder("van", x, z, ry, float(rng.uniform(4.6, 5.2)), float(rng.uniform(1.9, 2.0)),
                    float(rng.uniform(1.95, 2.2)), col, fp_rate)


def _pillar(x, z, r=0.3, h=3.2, fp_rate=0.12):
    return Occluder("pillar", x, z, 0.0, 2 * r, 2 * r, h, (0.62, 0.61, 0.58), fp_rate)


def _wall(x, z, ry, l, h, w=0.3, colour=(0.55, 0.3, 0.22), fp_rate=0.0):
    return Occluder("wall", x, z, ry, l, w, h, colour, fp_rate)


def _backdrop(rng, z_far=50.0, x_half=42.0) -> list[Occluder]:
    """Building facades around a static plaza (they give LiDAR returns and a background)."""
    out = []
    x = -x_half
    while x < x_half:
        wdt = float(rng.uniform(14, 22))
        col = tuple(float(c) for c in rng.uniform(0.14, 0.5, 3) * np.array([1.0, 0.95, 0.9]))
        out.append(Occluder("building", x + wdt / 2, z_far + 6 + float(rng.uniform(0, 6)), 0.0, wdt - 1.0, 12.0,
                            float(rng.uniform(9, 22)), col))
        x += wdt
    for side in (-1, 1):
        col = tuple(float(c) for c in rng.uniform(0.14, 0.45, 3))
        out.append(Occluder("building", side * (x_half - 4), z_far / 2 + 8, np.pi / 2, z_far + 4, 8.0,
                            float(rng.uniform(10, 18)), col))
    return out


class _Ids:
    def __init__(self, start=0):
        self.next = start

    def __call__(self):
        self.next += 1
        return self.next - 1


def _edge_x(z, margin=1.2):
    return TAN_HALF_FOV * z + margin


# ---------------------------------------------------------------------------------------------- crossing
def crossing(num_frames: int, rng: np.random.Generator) -> Scene:
    """A few people crossing in front of a static robot, passing behind each other, a van, a pillar
    and a low wall; some walk towards the robot or stop for a while."""
    occ = [
        _van(rng, -3.4, 13.0, np.pi / 2, fp_rate=0.05),
        _pillar(2.3, 9.0, fp_rate=0.15),
        _wall(6.0, 16.5, 0.0, 5.0, 1.05),
    ] + _backdrop(rng)
    ids = _Ids()
    persons: list[PersonPlan] = []
    wave = 0
    f0 = -100  # the first wave is already under way at frame 0
    while f0 < num_frames:
        # A near, left -> right; B farther, right -> left; they meet near the image centre.
        za = float(rng.uniform(6.0, 10.0))
        zb = float(rng.uniform(13.0, 20.0))
        sa, sb = sample_appearance(rng), sample_appearance(rng)
        meet = f0 + int(rng.integers(60, 90))
        xm = float(rng.uniform(-2.5, 1.5))
        for app, z, sign in ((sa, za, 1.0), (sb, zb, -1.0)):
            x_start, x_end = -sign * _edge_x(z), sign * _edge_x(z)
            d_to_meet = abs(xm - x_start)
            spawn = meet - int(round(d_to_meet / app.speed / DT))
            dz = float(rng.uniform(-1.5, 1.5))
            start, goals = (x_start, z), [Goal(xm, z + dz / 2), Goal(x_end, z + dz)]
            if spawn < 0:  # already walking at frame 0: start part-way
                frac = min(1.0, -spawn * app.speed * DT / max(d_to_meet, 1e-6))
                start = (x_start + frac * (xm - x_start), z)
                spawn = 0
            persons.append(PersonPlan(ids(), app, spawn, start, goals))
        kind = wave % 3
        if kind == 1:  # someone walking towards the robot, stopping, then turning away
            app = sample_appearance(rng)
            x = float(rng.uniform(-1.5, 3.5))
            persons.append(PersonPlan(ids(), app, max(f0 + 20, 0), (x, 26.0), [
                Goal(x - 0.5, 11.0, wait=int(rng.integers(10, 30))), Goal(_edge_x(11.0) + 1, 9.0)]))
        elif kind == 2:  # a pair walking side by side, far, behind the van and the wall
            app1, app2 = sample_appearance(rng), sample_appearance(rng)
            z = float(rng.uniform(15.0, 19.0))
            s = float(rng.uniform(1.0, 1.3))
            spawn = max(f0 + 30, 0)
            for k, app in enumerate((app1, app2)):
                zz = z + 0.75 * k
                persons.append(PersonPlan(ids(), app, spawn, (-_edge_x(zz), zz), [Goal(_edge_x(zz), zz, speed=s)]))
        wave += 1
        f0 += int(rng.integers(40, 60))
    return Scene("crossing", num_frames, occ, persons, static_poses(num_frames), road=("z", 34.0, 44.0))


# ---------------------------------------------------------------------------------------------- crowd
def _in_plaza(rng, occ, z_lo=5.0, z_hi=30.0, tries=50):
    for _ in range(tries):
        z = float(rng.uniform(z_lo, z_hi))
        x = float(rng.uniform(-0.8, 0.8) * TAN_HALF_FOV * z)
        if all(o.footprint_distance(np.array([[x, z]]))[0][0] > 0.8 for o in occ):
            return x, z
    return x, z


def _plaza_exit(rng):
    side = int(rng.integers(3))
    z = float(rng.uniform(6.0, 30.0))
    if side == 2:
        return float(rng.uniform(-15, 15)), 34.0
    return (-1 if side == 0 else 1) * _edge_x(z, 2.0), z


def crowd(num_frames: int, rng: np.random.Generator) -> Scene:
    """20+ people milling about a plaza in front of a static robot: frequent mutual occlusion,
    groups walking side by side, people standing and talking, pillars, a kiosk and a van."""
    occ = [
        _pillar(-3.8, 11.0), _pillar(4.2, 14.5), _pillar(-0.8, 22.5),
        Occluder("kiosk", -8.5, 19.0, 0.3, 2.4, 2.2, 2.6, (0.2, 0.45, 0.3), 0.05),
        _van(rng, 9.5, 22.0, np.pi / 2 + 0.05),
    ] + _backdrop(rng)
    ids = _Ids()
    persons: list[PersonPlan] = []
    # two benches with seated people: the KITTI "Person" (sitting) distractor class
    for bx, bz, bry in ((5.5, 9.0, 0.0), (-6.0, 24.0, 0.2)):
        occ.insert(0, Occluder("bench", bx, bz, bry, 1.8, 0.45, 0.42, (0.45, 0.3, 0.18)))
        c, s = np.cos(bry), np.sin(bry)
        for k in range(int(rng.integers(1, 3))):
            off = -0.45 + 0.9 * k
            x, z = bx + off * c, bz - off * s
            # facing the robot: forward = -z (the box's width side faces the camera)
            persons.append(PersonPlan(ids(), sample_appearance(rng), 0, (x - 0.0 * s, z - 0.05), [],
                                      label="Person", static=True, heading=-np.pi / 2 - bry * 0, sitting=True,
                                      tags=("sitting",)))
    target = 24

    def plan(spawn, start, n_goals):
        goals = []
        for _ in range(n_goals):
            x, z = _in_plaza(rng, occ)
            wait = int(rng.integers(20, 90)) if rng.uniform() < 0.25 else 0
            goals.append(Goal(x, z, wait=wait))
        ex, ez = _plaza_exit(rng)
        goals.append(Goal(ex, ez))
        return goals

    def add(spawn, start, n_goals):
        app = sample_appearance(rng)
        goals = plan(spawn, start, n_goals)
        persons.append(PersonPlan(ids(), app, spawn, start, goals))
        if rng.uniform() < 0.3:  # a companion walking beside
            app2 = sample_appearance(rng)
            gx = [Goal(g.x + 0.7, g.z + 0.3, speed=app.speed, wait=g.wait) for g in goals]
            persons.append(PersonPlan(ids(), app2, spawn, (start[0] + 0.7, start[1] + 0.3), gx))

    n0 = 0
    while n0 < target:
        before = len(persons)
        add(0, _in_plaza(rng, occ), int(rng.integers(1, 4)))
        n0 += len(persons) - before
    f = 0
    while True:
        f += int(rng.integers(6, 14))
        if f >= num_frames:
            break
        side = int(rng.integers(3))
        z = float(rng.uniform(7.0, 28.0))
        start = (float(rng.uniform(-12, 12)), 33.0) if side == 2 else ((-1 if side == 0 else 1) * _edge_x(z, 1.5), z)
        add(f, start, int(rng.integers(1, 4)))
    return Scene("crowd", num_frames, occ, persons, static_poses(num_frames), road=("z", 34.0, 44.0))


# ---------------------------------------------------------------------------------------------- long_occlusion
LONG_OCC_WALL = dict(x=0.0, z=10.0, l=3.0, h=2.6)


def long_occlusion(num_frames: int, rng: np.random.Generator) -> Scene:
    """People walk behind a large billboard wall for 20-40 frames and re-emerge; while hidden some
    turn back, stop, change speed or change depth, and the people of each event are look-alike
    pairs (same build and clothing style, similar colours, one consistent difference). A
    constant-velocity tracker loses or swaps them; appearance can recover them."""
    w = LONG_OCC_WALL
    occ = [
        _wall(w["x"], w["z"], 0.0, w["l"], w["h"], w=0.35, colour=(0.78, 0.76, 0.7)),
        _van(rng, 7.6, 7.0, np.pi / 2, fp_rate=0.05),
        _pillar(-4.2, 7.5, fp_rate=0.12),
    ] + _backdrop(rng)
    ids = _Ids()
    persons: list[PersonPlan] = []
    wall_half = w["l"] / 2

    def hidden_edge(z):  # |x| below which a person at depth z is wholly hidden
        return wall_half * z / w["z"] - 0.3

    events = ("swap_turn", "swap_cross", "stop_and_go", "depth_change", "u_turn")
    order = list(rng.permutation(len(events)))
    t = 30  # the frame at which the event's people disappear behind the wall
    k = 0
    while t < num_frames - 15 or k < 2:
        ev = events[order[k % len(events)]]
        base = sample_appearance(rng)
        twin = look_alike(rng, base)
        za = float(rng.uniform(13.0, 13.8))
        zb = float(rng.uniform(14.6, 15.4))
        if ev in ("swap_turn", "swap_cross"):
            pair = ((base, za, -1.0), (twin, zb, 1.0))  # (appearance, depth, side it comes from)
        else:
            pair = ((base, za, float(rng.choice([-1.0, 1.0]))),)
            if rng.uniform() < 0.5:  # the look-alike walks by in the other direction, in plain view
                zt = float(rng.uniform(7.0, 8.5))
                sd = -pair[0][2]
                persons.append(PersonPlan(ids(), twin, max(t - 40, 0), (sd * _edge_x(zt), zt), [Goal(-sd * _edge_x(zt), zt)],
                                          tags=("look_alike_passer", f"pair{k}")))
        for j, (app, z, side) in enumerate(pair):
            x0 = side * _edge_x(z, 1.0)
            edge = side * hidden_edge(z)
            exit_x = -x0
            if ev == "swap_turn":  # both enter, meet behind the wall, turn back
                turn = side * float(rng.uniform(0.3, 0.8))
                hidden = [Goal(turn, z + 0.3 * side, wait=int(rng.integers(2, 7)))]
                exit_x, exit_z = x0, z + 0.4
            elif ev == "swap_cross":  # both cross; one slows down while hidden, the other hurries
                slow = j == 0
                hidden = [Goal(-edge, z + (0.6 if slow else -0.4), speed=1.0 if slow else 1.75)]
                exit_z = z + (0.6 if slow else -0.4)
            elif ev == "stop_and_go":
                hidden = [Goal(side * float(rng.uniform(-0.5, 0.8)), z, speed=1.5, wait=int(rng.integers(5, 10))),
                          Goal(-edge, z, speed=1.6)]
                exit_z = z
            elif ev == "depth_change":
                zz = z + float(rng.uniform(1.6, 2.4))
                hidden = [Goal(side * 0.2, (z + zz) / 2), Goal(-side * hidden_edge(zz), zz)]
                exit_z = zz
            else:  # u_turn
                hidden = [Goal(side * float(rng.uniform(0.0, 0.7)), z, wait=int(rng.integers(0, 5)))]
                exit_x, exit_z = x0, z - 0.4
            goals = [Goal(edge, z)] + hidden + [Goal(exit_x, exit_z)]
            spawn = t - int(round(abs(edge - x0) / app.speed / DT))
            start = (x0, z)
            if spawn < 0:  # already walking at frame 0
                start = (edge + side * (t * app.speed * DT), z)
                spawn = 0
            persons.append(PersonPlan(ids(), app, spawn, start, goals, tags=(ev, f"pair{k}")))
        if rng.uniform() < 0.5:  # a foreground walker passes in front of the wall now and then
            app = sample_appearance(rng)
            z = float(rng.uniform(5.5, 7.0))
            side = float(rng.choice([-1.0, 1.0]))
            persons.append(PersonPlan(ids(), app, max(t - 30, 0), (side * _edge_x(z), z), [Goal(-side * _edge_x(z), z)],
                                      tags=("foreground",)))
        t += int(rng.integers(24, 34))
        k += 1
    return Scene("long_occlusion", num_frames, occ, persons, static_poses(num_frames), road=("z", 34.0, 44.0),
                 meta={"wall": w})


# ---------------------------------------------------------------------------------------------- robot_moving
def robot_moving(num_frames: int, rng: np.random.Generator) -> Scene:
    """The robot drives along a sidewalk (gently weaving) past parked vans, lamp posts and low walls,
    meeting people walking both ways and crossing the road between the vans. Poses are written."""
    speed = float(rng.uniform(1.0, 1.3))
    poses = np.zeros((num_frames, 4, 4))
    x = z = 0.0
    for f in range(num_frames):
        yaw = 0.1 * np.sin(2 * np.pi * f / 260.0)
        poses[f] = yaw_pose(x, z, yaw)
        x += speed * DT * np.sin(yaw) * 0.3
        z += speed * DT * np.cos(yaw)
    length = z + 45.0
    occ: list[Occluder] = []
    zz = 6.0
    while zz < length:  # parked vans by the kerb, with gaps
        if rng.uniform() < 0.7:
            occ.append(_van(rng, 5.3, zz, np.pi / 2 + float(rng.uniform(-0.04, 0.04))))
        zz += float(rng.uniform(7.0, 11.0))
    zz = 4.0
    while zz < length:
        occ.append(_pillar(3.4, zz, r=0.12, h=4.0, fp_rate=0.06))  # lamp posts
        zz += float(rng.uniform(11.0, 15.0))
    zz = 8.0
    while zz < length:
        if rng.uniform() < 0.5:
            occ.append(_wall(-4.0, zz, np.pi / 2, float(rng.uniform(4, 8)), float(rng.uniform(0.8, 1.2))))
        zz += float(rng.uniform(10.0, 16.0))
    zz = -5.0
    while zz < length + 20:
        wdt = float(rng.uniform(10, 18))
        col = tuple(float(c) for c in rng.uniform(0.14, 0.5, 3))
        occ.append(Occluder("building", -10.0, zz + wdt / 2, np.pi / 2, wdt - 0.5, 8.0, float(rng.uniform(8, 16)), col))
        col = tuple(float(c) for c in rng.uniform(0.14, 0.5, 3))
        occ.append(Occluder("building", 18.0, zz + wdt / 2, np.pi / 2, wdt - 0.5, 8.0, float(rng.uniform(8, 20)), col))
        zz += wdt
    occ.append(Occluder("building", 4.0, length + 30, 0.0, 40.0, 10.0, 18.0, (0.6, 0.55, 0.5)))
    ids = _Ids()
    persons: list[PersonPlan] = []
    zz = 5.0
    while zz < length:
        app = sample_appearance(rng)
        r = rng.uniform()
        x0 = float(rng.uniform(-2.6, 2.4))
        if r < 0.4:  # walking towards the robot
            goals = [Goal(x0 + float(rng.uniform(-0.8, 0.8)), -15.0)]
        elif r < 0.75:  # walking away
            goals = [Goal(x0 + float(rng.uniform(-0.8, 0.8)), length + 30.0)]
        else:  # crossing the road between the vans (hidden by them on the way)
            goals = [Goal(3.6, zz + 1.0), Goal(14.0, zz + float(rng.uniform(-2, 2)))]
        spawn = 0 if rng.uniform() < 0.6 else int(rng.integers(0, max(1, num_frames // 3)))
        persons.append(PersonPlan(ids(), app, spawn, (x0, zz), goals))
        zz += float(rng.uniform(1.5, 4.0))
    return Scene("robot_moving", num_frames, occ, persons, poses, road=("x", 4.2, 11.5))


BUILDERS = {"crossing": crossing, "crowd": crowd, "long_occlusion": long_occlusion, "robot_moving": robot_moving}


def build_scene(name: str, num_frames: int, rng: np.random.Generator) -> Scene:
    """The scene of a named scenario (see :data:`SCENARIOS`)."""
    if name not in BUILDERS:
        raise ValueError(f"unknown scenario {name!r}: choose one of {', '.join(SCENARIOS)}")
    if num_frames < 1:
        raise ValueError(f"num_frames must be >= 1, got {num_frames}")
    return BUILDERS[name](num_frames, rng)
