"""Procedural textures (albedo, linear RGB in [0, 1]) for people, occluders, the ground and the sky.

All functions are vectorized over hit points and deterministic (hash-based value noise, no RNG).
"""

from __future__ import annotations

import numpy as np

from reidmot.sim import body as B
from reidmot.sim.appearance import Appearance


def hash01(ix, iz, salt: int = 0) -> np.ndarray:
    """A deterministic pseudo-random value in [0, 1) per integer lattice point."""
    h = (np.asarray(ix, dtype=np.int64) * 374761393 + np.asarray(iz, dtype=np.int64) * 668265263 + salt * 1442695041)
    h &= 0xFFFFFFFF
    h = ((h ^ (h >> 13)) * 1274126177) & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF).astype(np.float64) / float(0x1000000)


def value_noise(x, z, salt: int = 0) -> np.ndarray:
    """Smooth 2D value noise in [0, 1) (bilinear with smoothstep)."""
    x0, z0 = np.floor(x), np.floor(z)
    fx, fz = x - x0, z - z0
    fx = fx * fx * (3 - 2 * fx)
    fz = fz * fz * (3 - 2 * fz)
    ix, iz = x0.astype(np.int64), z0.astype(np.int64)
    a = hash01(ix, iz, salt)
    b = hash01(ix + 1, iz, salt)
    c = hash01(ix, iz + 1, salt)
    d = hash01(ix + 1, iz + 1, salt)
    return (a * (1 - fx) + b * fx) * (1 - fz) + (c * (1 - fx) + d * fx) * fz


def _col(c, n):
    return np.broadcast_to(np.asarray(c, dtype=np.float64), (n, 3)).copy()


# ------------------------------------------------------------------------------------------------ people
def ellipsoid_albedo(app: Appearance, part: int, q: np.ndarray, height_u: np.ndarray) -> np.ndarray:
    """Albedo of an ellipsoid part at unit-sphere coordinates ``q = (front, side, up)``; ``height_u`` is
    the metric height above the ground."""
    n = q.shape[0]
    if part == B.HEAD:
        out = _col(app.skin, n)
        front, side, up = q[:, 0], q[:, 1], q[:, 2]
        hair = (up > 0.42) | ((front < -0.25) & (up > (-0.75 if app.long_hair else -0.05)))
        hair |= (np.abs(side) > 0.8) & (up > 0.1)
        out[hair] = app.hair
        if app.hat:
            out[up > 0.55] = app.shirt2
        # eyes and mouth hints
        eyes = (front > 0.8) & (np.abs(np.abs(side) - 0.33) < 0.12) & (np.abs(up - 0.12) < 0.08)
        out[eyes] *= 0.35
        return out
    if part == B.TORSO:
        out = _col(app.shirt, n)
        front, side, up = q[:, 0], q[:, 1], q[:, 2]
        if app.pattern == "stripes":
            m = np.floor(height_u / app.stripe_period).astype(np.int64) % 2 == 1
            out[m] = app.shirt2
        elif app.pattern == "two_tone":
            out[up < -0.05] = app.shirt2
        elif app.pattern == "logo":
            m = (front > 0.55) & (np.abs(side) < 0.42) & (up > 0.0) & (up < 0.5)
            out[m] = app.shirt2
        if app.bag == "backpack":  # straps over the shoulders
            m = (np.abs(np.abs(side) - 0.45) < 0.09) & (up > -0.3) & (front > -0.2)
            out[m] = np.asarray(app.bag_colour) * 0.7
        elif app.bag == "shoulder":  # a diagonal strap
            m = np.abs(side - (0.9 * up - 0.1)) < 0.1
            out[m] = np.asarray(app.bag_colour) * 0.7
        out[up < -0.9] = app.trousers
        return out
    if part == B.HIPS:
        out = _col(app.trousers, n)
        out[q[:, 2] > 0.78] = np.asarray(app.trousers) * 0.45  # belt
        return out
    if part == B.BAG:
        out = _col(app.bag_colour, n)
        out[np.abs(q[:, 2] - 0.2) < 0.08] *= 0.55
        return out
    return _col((0.5, 0.5, 0.5), n)


def capsule_albedo(app: Appearance, part: int, s: np.ndarray) -> np.ndarray:
    """Albedo of a limb capsule at axis parameter ``s`` (0 at the proximal joint)."""
    n = s.shape[0]
    if part == B.NECK:
        return _col(app.skin, n)
    if part == B.UPPER_ARM:
        out = _col(app.shirt2 if app.pattern == "two_tone" else app.shirt, n)
        if not app.long_sleeves:
            out[s > 0.55] = app.skin
        return out
    if part == B.FOREARM:
        out = _col(app.shirt2 if app.pattern == "two_tone" else app.shirt, n) if app.long_sleeves else _col(app.skin, n)
        out[s > 0.86] = app.skin
        return out
    if part == B.THIGH:
        out = _col(app.trousers, n)
        if app.shorts:
            out[s > 0.7] = app.skin
        return out
    if part == B.SHIN:
        out = _col(app.skin if app.shorts else app.trousers, n)
        out[s > 0.9] = app.shoes
        return out
    if part == B.FOOT:
        return _col(app.shoes, n)
    return _col((0.5, 0.5, 0.5), n)


class AppearanceTable:
    """The appearances of several people as arrays (row ``i`` = person ``i``), for vectorized shading."""

    COLOURS = ("skin", "hair", "shirt", "shirt2", "trousers", "shoes", "bag_colour")

    def __init__(self, apps: list[Appearance]):
        for name in self.COLOURS:
            setattr(self, name, np.array([getattr(a, name) for a in apps], dtype=np.float64).reshape(-1, 3))
        self.pattern = np.array([PATTERN_CODES[a.pattern] for a in apps], dtype=np.int64)
        self.bag = np.array([BAG_CODES[a.bag] for a in apps], dtype=np.int64)
        self.stripe_period = np.array([a.stripe_period for a in apps], dtype=np.float64)
        for name in ("long_sleeves", "shorts", "long_hair", "hat"):
            setattr(self, name, np.array([getattr(a, name) for a in apps], dtype=bool))


PATTERN_CODES = {"solid": 0, "stripes": 1, "two_tone": 2, "logo": 3}
BAG_CODES = {"none": 0, "backpack": 1, "shoulder": 2}


def _put(out, mask, colours):
    out[mask] = colours[mask] if np.ndim(colours) == 2 and len(colours) == len(out) else colours


def ellipsoid_albedo_vec(tab: AppearanceTable, who: np.ndarray, part: np.ndarray, q: np.ndarray,
                         height_u: np.ndarray) -> np.ndarray:
    """Vectorized :func:`ellipsoid_albedo` for hits on several people (``who``: row in ``tab``)."""
    n = len(who)
    out = np.full((n, 3), 0.5)
    front, side, up = q[:, 0], q[:, 1], q[:, 2]
    skin, hair, shirt, shirt2 = tab.skin[who], tab.hair[who], tab.shirt[who], tab.shirt2[who]
    trousers, bagc = tab.trousers[who], tab.bag_colour[who]
    pattern, bag = tab.pattern[who], tab.bag[who]
    head = part == B.HEAD
    if head.any():
        out[head] = skin[head]
        long_hair = tab.long_hair[who]
        hairm = (up > 0.42) | ((front < -0.25) & (up > np.where(long_hair, -0.75, -0.05)))
        hairm |= (np.abs(side) > 0.8) & (up > 0.1)
        m = head & hairm
        out[m] = hair[m]
        m = head & tab.hat[who] & (up > 0.55)
        out[m] = shirt2[m]
        m = head & (front > 0.8) & (np.abs(np.abs(side) - 0.33) < 0.12) & (np.abs(up - 0.12) < 0.08)
        out[m] *= 0.35
    torso = part == B.TORSO
    if torso.any():
        out[torso] = shirt[torso]
        stripe = (np.floor(height_u / tab.stripe_period[who]).astype(np.int64) % 2) == 1
        m = torso & (((pattern == 1) & stripe) | ((pattern == 2) & (up < -0.05))
                     | ((pattern == 3) & (front > 0.55) & (np.abs(side) < 0.42) & (up > 0.0) & (up < 0.5)))
        out[m] = shirt2[m]
        m = torso & (((bag == 1) & (np.abs(np.abs(side) - 0.45) < 0.09) & (up > -0.3) & (front > -0.2))
                     | ((bag == 2) & (np.abs(side - (0.9 * up - 0.1)) < 0.1)))
        out[m] = bagc[m] * 0.7
        m = torso & (up < -0.9)
        out[m] = trousers[m]
    hips = part == B.HIPS
    if hips.any():
        out[hips] = trousers[hips]
        m = hips & (up > 0.78)
        out[m] = trousers[m] * 0.45
    bg = part == B.BAG
    if bg.any():
        out[bg] = bagc[bg]
        m = bg & (np.abs(up - 0.2) < 0.08)
        out[m] *= 0.55
    return out


def capsule_albedo_vec(tab: AppearanceTable, who: np.ndarray, part: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Vectorized :func:`capsule_albedo` for hits on several people."""
    n = len(who)
    out = np.full((n, 3), 0.5)
    skin, shirt, shirt2 = tab.skin[who], tab.shirt[who], tab.shirt2[who]
    trousers, shoes = tab.trousers[who], tab.shoes[who]
    sleeve = np.where((tab.pattern[who] == 2)[:, None], shirt2, shirt)
    long_sl, shorts = tab.long_sleeves[who], tab.shorts[who]
    m = part == B.NECK
    out[m] = skin[m]
    m = part == B.UPPER_ARM
    out[m] = sleeve[m]
    mm = m & ~long_sl & (s > 0.55)
    out[mm] = skin[mm]
    m = part == B.FOREARM
    out[m] = np.where(long_sl[:, None], sleeve, skin)[m]
    mm = m & (s > 0.86)
    out[mm] = skin[mm]
    m = part == B.THIGH
    out[m] = trousers[m]
    mm = m & shorts & (s > 0.7)
    out[mm] = skin[mm]
    m = part == B.SHIN
    out[m] = np.where(shorts[:, None], skin, trousers)[m]
    mm = m & (s > 0.9)
    out[mm] = shoes[mm]
    m = part == B.FOOT
    out[m] = shoes[m]
    return out


# ------------------------------------------------------------------------------------------------ occluders
def box_albedo(kind: str, colour, l: float, w: float, h: float, local: np.ndarray, axis: np.ndarray, salt: int) -> np.ndarray:
    """Albedo of a box occluder at local hit coordinates (x along the length, y down from the centre, z across)."""
    n = local.shape[0]
    out = _col(colour, n)
    lx, ly, lz = local[:, 0], local[:, 1], local[:, 2]
    hgt = h / 2 - ly  # height above the ground
    if kind in ("van", "truck"):
        side = axis == 2
        end = axis == 0
        glass = (0.09, 0.11, 0.13)
        win = side & (hgt > 0.62 * h) & (hgt < 0.9 * h) & (np.abs(lx) < 0.45 * l)
        if kind == "truck":
            win = side & (hgt > 0.6 * h) & (hgt < 0.85 * h) & (lx > 0.3 * l)
        out[win] = glass
        ws = end & (lx > 0) & (hgt > 0.55 * h) & (hgt < 0.88 * h) & (np.abs(lz) < 0.42 * w)
        out[ws] = glass
        for cx in (-0.32 * l, 0.32 * l):
            wheel = side & ((lx - cx) ** 2 + (hgt - 0.33) ** 2 < 0.33 ** 2)
            out[wheel] = (0.03, 0.03, 0.03)
            hub = side & ((lx - cx) ** 2 + (hgt - 0.33) ** 2 < 0.12 ** 2)
            out[hub] = (0.5, 0.5, 0.5)
        out[(hgt < 0.45) & ~side] = (0.05, 0.05, 0.05)
        stripe = side & (np.abs(hgt - 0.5 * h) < 0.06)
        out[stripe] *= 0.6
        if kind == "truck":
            logo = side & (lx < 0.2 * l) & (lx > -0.4 * l) & (hgt > 0.9) & (hgt < 0.8 * h)
            out[logo] = (0.85, 0.6, 0.1)
    elif kind == "wall":
        course = np.floor(hgt / 0.075)
        brick = np.floor((lx + 0.125 * (course % 2)) / 0.25)
        mortar = (np.abs(hgt / 0.075 - np.round(hgt / 0.075)) < 0.12) | (
            np.abs((lx + 0.125 * (course % 2)) / 0.25 - np.round((lx + 0.125 * (course % 2)) / 0.25)) < 0.04)
        tint = 0.85 + 0.3 * hash01(brick.astype(np.int64), course.astype(np.int64), salt)
        out *= tint[:, None]
        out[mortar] = (0.72, 0.7, 0.66)
        # a poster on big walls
        if h > 2.0:
            poster = (axis == 2) & (np.abs(lx) < 0.35 * l) & (hgt > 0.6) & (hgt < h - 0.3)
            pc = np.where((np.floor((lx + l) / 0.6) % 2 == 0)[:, None], [[0.8, 0.2, 0.15]], [[0.95, 0.85, 0.3]])
            out[poster] = pc[poster]
    elif kind == "bench":
        slat = (np.floor((hgt + 10.0) / 0.06) % 2) == 0
        out[slat] *= 0.8
        out[hgt < 0.3] = (0.15, 0.15, 0.16)  # metal legs / shadow under the seat
    elif kind == "kiosk":
        panel = (np.floor((lx + lz + 5) / 0.8) % 2) == 0
        out[panel] *= 0.75
        out[hgt > h - 0.4] = (0.9, 0.9, 0.85)
    elif kind == "building":
        facade = axis != 1
        u = np.where(axis == 0, lz, lx)
        wx = (u / 3.0) - np.floor(u / 3.0)
        wy = (hgt / 3.2) - np.floor(hgt / 3.2)
        win = facade & (hgt > 1.0) & (wx > 0.22) & (wx < 0.78) & (wy > 0.3) & (wy < 0.8)
        out *= (0.9 + 0.2 * value_noise(u * 0.5, hgt * 0.5, salt))[:, None]
        wc = 0.12 + 0.12 * hash01(np.floor(u / 3.0).astype(np.int64), np.floor(hgt / 3.2).astype(np.int64), salt)
        out[win] = np.stack([wc, wc * 1.1, wc * 1.3], axis=1)[win]
    return np.clip(out, 0, 1)


def pillar_albedo(colour, hgt: np.ndarray, angle: np.ndarray, salt: int) -> np.ndarray:
    n = hgt.shape[0]
    out = _col(colour, n) * (0.85 + 0.25 * value_noise(angle * 3.0, hgt * 2.0, salt))[:, None]
    band = (hgt > 1.9) & (hgt < 2.6)
    out[band] = (0.2, 0.35, 0.7)
    out[hgt < 0.15] *= 0.6
    return out


# ------------------------------------------------------------------------------------------------ ground, sky
def ground_albedo(x: np.ndarray, z: np.ndarray, road: tuple) -> np.ndarray:
    """Paving tiles, and an asphalt band with lane markings (``road = (axis, lo, hi)``)."""
    n = x.shape[0]
    axis, lo, hi = road
    a = x if axis == "x" else z  # across the road
    b = z if axis == "x" else x  # along the road
    on_road = (a >= lo) & (a <= hi)
    out = np.empty((n, 3))
    # paving: 0.6 m tiles, grout lines, per-tile tint, fine grain
    tx, tz = np.floor(x / 0.6), np.floor(z / 0.6)
    tint = 0.82 + 0.3 * hash01(tx.astype(np.int64), tz.astype(np.int64), 7)
    grain = 0.9 + 0.2 * value_noise(x * 9.0, z * 9.0, 3)
    pav = np.array([0.50, 0.48, 0.45])[None, :] * (tint * grain)[:, None]
    gx = np.abs(x / 0.6 - np.round(x / 0.6)) < 0.035
    gz = np.abs(z / 0.6 - np.round(z / 0.6)) < 0.035
    pav[gx | gz] *= 0.6
    out[:] = pav
    asph = np.array([0.2, 0.2, 0.21])[None, :] * (0.8 + 0.35 * value_noise(x * 2.0, z * 2.0, 11) * grain)[:, None]
    centre = (lo + hi) / 2
    dash = (np.abs(a - centre) < 0.08) & ((np.floor(b / 3.0) % 2) == 0)
    edge = (np.abs(a - lo - 0.3) < 0.06) | (np.abs(hi - 0.3 - a) < 0.06)
    asph[dash | edge] = (0.8, 0.8, 0.75)
    out[on_road] = asph[on_road]
    kerb = (np.abs(a - lo) < 0.12) | (np.abs(a - hi) < 0.12)
    out[kerb] = (0.65, 0.65, 0.63)
    return out


def sky_colour(d: np.ndarray) -> np.ndarray:
    """Sky by ray elevation (``d`` unit directions, y down)."""
    up = np.clip(-d[:, 1], 0, 1)
    horizon = np.array([0.78, 0.84, 0.9])
    zenith = np.array([0.35, 0.52, 0.82])
    t = np.sqrt(up)[:, None]
    return horizon[None, :] * (1 - t) + zenith[None, :] * t
