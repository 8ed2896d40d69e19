"""Z-buffered ray casting of one frame's scene through a grid of rays (camera pixels or LiDAR beams).

The scene of a frame is the ground plane, the static occluders and the people's body primitives,
all in the world frame. :func:`cast` returns, per ray, the nearest hit distance and who was hit
(the *owner*: a person's index, an occluder, the ground or nothing), and optionally the albedo and
normal at the hit for shading / reflectance. It also counts, per person, the rays that hit the
person when rendered alone (the *own* silhouette), from which visibility is computed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from reidmot.sim import materials as M
from reidmot.sim import raycast as rc
from reidmot.sim.appearance import Appearance
from reidmot.sim.body import BodyPrims
from reidmot.sim.scene import Occluder

NONE = -1
GROUND = -2
OCC_BASE = -10  # occluder k is owner OCC_BASE - k


def occluder_owner(k: int) -> int:
    return OCC_BASE - k


@dataclass
class FrameGeometry:
    """What can be hit in one frame (world frame)."""

    ground_y: float
    road: tuple
    occluders: list[Occluder]
    persons: list[tuple[int, Appearance, BodyPrims]] = field(default_factory=list)  # (person index, look, body)
    person_ground: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (n, 2) ground (x, z) of each


@dataclass
class CastResult:
    """Per-ray results of :func:`cast` (arrays shaped like the ray grid)."""

    t: np.ndarray  # distance to the hit along the unit ray (inf: no hit)
    owner: np.ndarray  # int32: person index >= 0, NONE, GROUND, or OCC_BASE - k
    own: dict  # person index -> number of rays hitting that person when rendered alone
    albedo: np.ndarray | None = None  # (R, C, 3) linear RGB
    normal: np.ndarray | None = None  # (R, C, 3) world unit normals

    def visible_counts(self, num_persons: int) -> np.ndarray:
        o = self.owner.ravel()
        return np.bincount(o[o >= 0], minlength=num_persons)[:num_persons] if num_persons else np.zeros(0, int)


WindowFn = Callable[[np.ndarray, np.ndarray], list]


@dataclass
class Blocks:
    """Vectorized window functions of a sensor for one frame (world-frame inputs)."""

    spheres: Callable
    capsules: Callable


def _occluder_sphere(o: Occluder, ground_y: float):
    c = np.array([o.x, ground_y - o.h / 2, o.z])
    if o.is_cylinder:
        r = np.hypot(o.l / 2, o.h / 2)
    else:
        r = float(np.sqrt((o.l / 2) ** 2 + (o.w / 2) ** 2 + (o.h / 2) ** 2))
    return c, r


def occluder_corners(o: Occluder, ground_y: float) -> np.ndarray:
    """The 8 corners ``(8, 3)`` of an occluder's bounding box (world frame)."""
    c, s = np.cos(o.ry), np.sin(o.ry)
    hl, hw = o.l / 2, o.w / 2
    fwd = np.array([hl, -hl, -hl, hl])
    lat = np.array([hw, hw, -hw, -hw])
    x = o.x + c * fwd + s * lat
    z = o.z - s * fwd + c * lat
    bottom = np.stack([x, np.full(4, ground_y), z], axis=1)
    top = bottom.copy()
    top[:, 1] = ground_y - o.h
    return np.concatenate([bottom, top])


def _cast_people(geom, origin, dirs, blocks, shade, t, owner, albedo, normal, own):
    """All people's primitives at once: every (primitive, ray-in-its-window) pair is tested in one
    vectorized pass, then the nearest hit per ray is z-tested against the static scene."""
    R, C = dirs.shape[:2]
    e_c, e_m, e_part, e_own, c_a, c_b, c_r, c_part, c_own = [], [], [], [], [], [], [], [], []
    for li, (_p, _app, bp) in enumerate(geom.persons):
        e_c.append(bp.ell_c)
        e_m.append(bp.ell_m)
        e_part.append(bp.ell_part)
        e_own.append(np.full(len(bp.ell_c), li))
        c_a.append(bp.cap_a)
        c_b.append(bp.cap_b)
        c_r.append(bp.cap_r)
        c_part.append(bp.cap_part)
        c_own.append(np.full(len(bp.cap_a), li))
    e_c, e_m, c_a, c_b, c_r = map(np.concatenate, (e_c, e_m, c_a, c_b, c_r))
    e_part, e_own, c_part, c_own = map(np.concatenate, (e_part, e_own, c_part, c_own))
    e_inv = np.linalg.inv(e_m)
    Ke = len(e_c)
    prim_own = np.concatenate([e_own, c_own])
    person_ids = np.array([p for p, _a, _b in geom.persons])
    for p in person_ids:
        own[int(p)] = 0
    ie, er0, er1, ec0, ec1 = blocks.spheres(e_c, np.linalg.norm(e_m, axis=1).max(1))
    ic, cr0, cr1, cc0, cc1 = blocks.capsules(c_a, c_b, c_r)
    idx = np.concatenate([ie, ic + Ke])
    r0, r1 = np.concatenate([er0, cr0]), np.concatenate([er1, cr1])
    c0, c1 = np.concatenate([ec0, cc0]), np.concatenate([ec1, cc1])
    if len(idx) == 0:
        return
    sizes = (r1 - r0) * (c1 - c0)
    N = int(sizes.sum())
    prim = np.repeat(idx, sizes)
    off = np.arange(N) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    wdt = np.repeat(c1 - c0, sizes)
    ray = (np.repeat(r0, sizes) + off // wdt) * C + np.repeat(c0, sizes) + off % wdt
    d = dirs.reshape(-1, 3)[ray]
    tp = np.empty(N)
    is_e = prim < Ke
    pe = prim[is_e]
    tp[is_e] = rc.ellipsoid_pair_t(origin, d[is_e], e_c[pe], e_inv[pe])
    pc = prim[~is_e] - Ke
    tp[~is_e] = rc.capsule_pair_t(origin, d[~is_e], c_a[pc], c_b[pc], c_r[pc])
    hit = np.isfinite(tp)
    hr, ht, hp = ray[hit], tp[hit], prim[hit]
    # own silhouettes: distinct rays hit per person
    key = np.unique(prim_own[hp].astype(np.int64) * (R * C) + hr)
    counts = np.bincount(key // (R * C), minlength=len(geom.persons))
    for li, p in enumerate(person_ids):
        own[int(p)] = int(counts[li])
    # nearest person hit per ray, then the z-test against the static scene
    order = np.lexsort((ht, hr))
    hr, ht, hp = hr[order], ht[order], hp[order]
    first = np.ones(len(hr), dtype=bool)
    first[1:] = hr[1:] != hr[:-1]
    hr, ht, hp = hr[first], ht[first], hp[first]
    tf = t.reshape(-1)
    better = ht < tf[hr]
    hr, ht, hp = hr[better], ht[better], hp[better]
    tf[hr] = ht
    owner.reshape(-1)[hr] = person_ids[prim_own[hp]]
    if not shade:
        return
    dm = dirs.reshape(-1, 3)[hr]
    p3 = origin[None, :] + ht[:, None] * dm
    alb = np.empty((len(hr), 3))
    nrm = np.empty((len(hr), 3))
    tab = M.AppearanceTable([app for _p, app, _b in geom.persons])
    who = prim_own[hp]
    sel = hp < Ke
    if sel.any():
        j = hp[sel]
        inv = e_inv[j]
        rel = p3[sel] - e_c[j]
        q = inv[:, :, 0] * rel[:, 0:1] + inv[:, :, 1] * rel[:, 1:2] + inv[:, :, 2] * rel[:, 2:3]
        n = inv[:, 0, :] * q[:, 0:1] + inv[:, 1, :] * q[:, 1:2] + inv[:, 2, :] * q[:, 2:3]  # inv^T q
        nrm[sel] = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
        alb[sel] = M.ellipsoid_albedo_vec(tab, who[sel], e_part[j], q, geom.ground_y - p3[sel, 1])
    sel = ~sel
    if sel.any():
        j = hp[sel] - Ke
        pa, pb = c_a[j], c_b[j]
        ba = pb - pa
        sp = np.clip(((p3[sel] - pa) * ba).sum(1) / np.maximum((ba * ba).sum(1), 1e-12), 0.0, 1.0)
        n = p3[sel] - (pa + sp[:, None] * ba)
        nrm[sel] = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
        alb[sel] = M.capsule_albedo_vec(tab, who[sel], c_part[j], sp)
    albedo.reshape(-1, 3)[hr] = alb
    normal.reshape(-1, 3)[hr] = nrm


def cast_static(geom: FrameGeometry, origin: np.ndarray, dirs: np.ndarray, windows: WindowFn, shade: bool = False,
                max_t: float = np.inf) -> CastResult:
    """Cast the ground and the static occluders (no people)."""
    R, C = dirs.shape[:2]
    flat = dirs.reshape(-1, 3)
    t = rc.ray_plane_y(origin, flat, geom.ground_y).reshape(R, C)
    t[t > max_t] = np.inf
    owner = np.where(np.isfinite(t), GROUND, NONE).astype(np.int32)
    albedo = np.zeros((R, C, 3), dtype=np.float32) if shade else None
    normal = np.zeros((R, C, 3), dtype=np.float32) if shade else None
    if geom.occluders:
        spheres = [_occluder_sphere(o, geom.ground_y) for o in geom.occluders]
        corners = np.array([occluder_corners(o, geom.ground_y) for o in geom.occluders])
        centres = np.array([sp[0] for sp in spheres])
        radii = np.array([sp[1] for sp in spheres])
        wins = windows(centres, radii, corners)
        for k, (occ, blocks) in enumerate(zip(geom.occluders, wins, strict=True)):
            dmin = float(np.linalg.norm(centres[k] - origin) - radii[k])
            for r0, r1, c0, c1 in blocks:
                Tb = t[r0:r1, c0:c1]
                tcur = Tb.reshape(-1)
                ix = np.flatnonzero(tcur > dmin) if dmin > 0 else np.arange(tcur.size)
                if ix.size == 0:
                    continue
                d = dirs[r0:r1, c0:c1].reshape(-1, 3)[ix]
                if occ.is_cylinder:
                    tn, _side = rc.ray_vcylinder(origin, d, occ.x, occ.z, occ.l / 2, geom.ground_y - occ.h, geom.ground_y)
                else:
                    centre = np.array([occ.x, geom.ground_y - occ.h / 2, occ.z])
                    half = np.array([occ.l / 2, occ.h / 2, occ.w / 2])
                    tn, local, axis = rc.ray_box(origin, d, centre, occ.ry, half)
                tn = np.where(tn > max_t, np.inf, tn)
                m = tn < tcur[ix]
                if not m.any():
                    continue
                sel = ix[m]
                wb = c1 - c0
                gidx = (r0 + sel // wb) * C + (c0 + sel % wb)  # flat indices into the full grid
                t.reshape(-1)[gidx] = tn[m]
                owner.reshape(-1)[gidx] = occluder_owner(k)
                if shade:
                    if occ.is_cylinder:
                        p = origin[None, :] + tn[m, None] * d[m]
                        n = np.zeros_like(p)
                        n[:, 0], n[:, 2] = p[:, 0] - occ.x, p[:, 2] - occ.z
                        nn = np.linalg.norm(n, axis=1, keepdims=True)
                        cap = nn[:, 0] < occ.l / 2 * 0.98
                        n = np.where(cap[:, None], [[0.0, -1.0, 0.0]], n / np.maximum(nn, 1e-9))
                        hgt = geom.ground_y - p[:, 1]
                        ang = np.arctan2(p[:, 2] - occ.z, p[:, 0] - occ.x)
                        a = M.pillar_albedo(occ.colour, hgt, ang, k)
                    else:
                        n = rc.box_normals(local[m], axis[m], occ.ry)
                        a = M.box_albedo(occ.kind, occ.colour, occ.l, occ.w, occ.h, local[m], axis[m], k)
                    albedo.reshape(-1, 3)[gidx] = a
                    normal.reshape(-1, 3)[gidx] = n
    if shade:
        g = owner == GROUND
        if g.any():
            p = origin[None, :] + t[g][:, None] * dirs[g]
            albedo[g] = M.ground_albedo(p[:, 0], p[:, 2], geom.road)
            normal[g] = (0.0, -1.0, 0.0)
        s = owner == NONE
        if s.any():
            albedo[s] = M.sky_colour(dirs[s])
    return CastResult(t=t, owner=owner, own={}, albedo=albedo, normal=normal)


def cast(geom: FrameGeometry, origin: np.ndarray, dirs: np.ndarray, windows: WindowFn, blocks: Callable,
         shade: bool = False, max_t: float = np.inf, static: CastResult | None = None) -> CastResult:
    """Cast the ray grid ``dirs (R, C, 3)`` (world frame, unit) from ``origin`` through ``geom``.

    ``windows(centres, radii[, corners])`` maps world bounding spheres (and optionally box corners)
    to lists of ray blocks ``(r0, r1, c0, c1)``; ``blocks`` gives the vectorized forms
    ``blocks.spheres(centres, radii)`` and ``blocks.capsules(a, b, radii)`` returning
    ``(index, r0, r1, c0, c1)`` arrays (world-frame inputs). ``static`` is a precomputed
    :func:`cast_static` result for the same rays (it is copied, not modified).
    """
    R, C = dirs.shape[:2]
    if static is None:
        static = cast_static(geom, origin, dirs, windows, shade, max_t)
    t = static.t.copy()
    owner = static.owner.copy()
    albedo = static.albedo.copy() if shade else None
    normal = static.normal.copy() if shade else None
    own: dict[int, int] = {}

    # ------------------------------------------------------------------ people
    if geom.persons:
        _cast_people(geom, origin, dirs, blocks, shade, t, owner, albedo, normal, own)
    return CastResult(t=t, owner=owner, own=own, albedo=albedo, normal=normal)
