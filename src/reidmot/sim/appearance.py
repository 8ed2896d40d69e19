"""Identity appearance of simulated pedestrians: build, clothing colours, patterns, bags, gait.

An :class:`Appearance` is sampled once per identity from the scenario's seeded generator and
never changes, so crops of one identity look alike across frames and cameras (what ReID needs).
Colours are linear RGB in ``[0, 1]``.
"""

from __future__ import annotations

import colorsys
from dataclasses import asdict, dataclass, replace

import numpy as np

PATTERNS = ("solid", "stripes", "two_tone", "logo")
BAGS = ("none", "backpack", "shoulder")

_SKIN = np.array([
    [0.93, 0.76, 0.62], [0.85, 0.64, 0.49], [0.70, 0.50, 0.36], [0.52, 0.36, 0.24], [0.36, 0.24, 0.16],
])
_HAIR = np.array([
    [0.05, 0.04, 0.03], [0.20, 0.12, 0.06], [0.40, 0.26, 0.13], [0.80, 0.68, 0.42], [0.62, 0.62, 0.62],
    [0.55, 0.22, 0.08],
])
_TROUSERS = np.array([
    [0.13, 0.20, 0.38], [0.08, 0.08, 0.09], [0.55, 0.48, 0.34], [0.35, 0.35, 0.37], [0.20, 0.28, 0.18],
    [0.42, 0.10, 0.10], [0.80, 0.80, 0.76],
])
_SHOES = np.array([[0.05, 0.05, 0.05], [0.90, 0.90, 0.90], [0.35, 0.20, 0.10], [0.70, 0.15, 0.15]])


def _rand_colour(rng: np.random.Generator, sat=(0.35, 0.95), val=(0.25, 0.95)) -> tuple[float, float, float]:
    h = rng.uniform(0, 1)
    s = rng.uniform(*sat)
    v = rng.uniform(*val)
    return tuple(float(c) for c in colorsys.hsv_to_rgb(h, s, v))


def _pick(rng: np.random.Generator, table: np.ndarray) -> tuple[float, float, float]:
    return tuple(float(c) for c in table[rng.integers(len(table))])


@dataclass(frozen=True)
class Appearance:
    """What makes one simulated person look like themselves.

    Attributes:
        height: standing height in metres (also the 3D box height).
        build: width factor (1 = average; scales torso, hips and limb thickness).
        skin, hair, shirt, shirt2, trousers, shoes, bag_colour: linear RGB colours.
        pattern: shirt pattern, one of :data:`PATTERNS` (``shirt2`` is the second colour).
        stripe_period: stripe period in metres (``stripes``).
        long_sleeves, shorts, long_hair, hat: clothing switches.
        bag: one of :data:`BAGS`.
        speed: preferred walking speed (m/s).
        stride: stride length (one full gait cycle, metres).
        arm_swing: arm swing amplitude (radians).
    """

    height: float
    build: float
    skin: tuple
    hair: tuple
    shirt: tuple
    shirt2: tuple
    trousers: tuple
    shoes: tuple
    pattern: str
    stripe_period: float
    long_sleeves: bool
    shorts: bool
    long_hair: bool
    hat: bool
    bag: str
    bag_colour: tuple
    speed: float
    stride: float
    arm_swing: float

    def to_dict(self) -> dict:
        return asdict(self)


def sample_appearance(rng: np.random.Generator) -> Appearance:
    """A random identity (all draws from ``rng``, in a fixed order)."""
    height = float(np.clip(rng.normal(1.74, 0.09), 1.52, 1.96))
    build = float(np.clip(rng.normal(1.0, 0.09), 0.82, 1.22))
    pattern = PATTERNS[rng.integers(len(PATTERNS))]
    shirt = _rand_colour(rng)
    shirt2 = _rand_colour(rng, val=(0.1, 1.0))
    if rng.uniform() < 0.25:  # white / black / grey shirts are common
        g = float(rng.choice([0.06, 0.5, 0.92]))
        shirt = (g, g, g)
    bag = BAGS[int(rng.choice(3, p=[0.55, 0.3, 0.15]))]
    return Appearance(
        height=height,
        build=build,
        skin=_pick(rng, _SKIN),
        hair=_pick(rng, _HAIR),
        shirt=shirt,
        shirt2=shirt2,
        trousers=_pick(rng, _TROUSERS),
        shoes=_pick(rng, _SHOES),
        pattern=pattern,
        stripe_period=float(rng.uniform(0.07, 0.16)),
        long_sleeves=bool(rng.uniform() < 0.6),
        shorts=bool(rng.uniform() < 0.15),
        long_hair=bool(rng.uniform() < 0.35),
        hat=bool(rng.uniform() < 0.12),
        bag=bag,
        bag_colour=_rand_colour(rng, val=(0.15, 0.7)),
        speed=float(np.clip(rng.normal(1.3, 0.15), 0.9, 1.7)),
        stride=float(1.45 * height / 1.75 * rng.uniform(0.92, 1.08)),
        arm_swing=float(rng.uniform(0.25, 0.5)),
    )


def _nudge(rng: np.random.Generator, colour, amount: float) -> tuple[float, float, float]:
    h, s, v = colorsys.rgb_to_hsv(*colour)
    h = (h + rng.uniform(-0.25, 0.25) * amount) % 1.0
    s = float(np.clip(s + rng.uniform(-1, 1) * amount, 0, 1))
    v = float(np.clip(v + rng.uniform(-1, 1) * amount, 0.03, 1))
    return tuple(float(c) for c in colorsys.hsv_to_rgb(h, s, v))


def look_alike(rng: np.random.Generator, base: Appearance) -> Appearance:
    """A different person who looks much like ``base``: same build and clothing style, similar colours,
    and exactly one consistent distinguishing detail (bag, sleeves, shirt pattern, hair or shoes)."""
    out = replace(
        base,
        height=float(np.clip(base.height + rng.choice([-1, 1]) * rng.uniform(0.02, 0.04), 1.5, 1.98)),
        build=float(np.clip(base.build + rng.uniform(-0.03, 0.03), 0.8, 1.25)),
        shirt=_nudge(rng, base.shirt, 0.10),
        shirt2=_nudge(rng, base.shirt2, 0.10),
        trousers=_nudge(rng, base.trousers, 0.06),
        speed=float(np.clip(base.speed + rng.uniform(-0.1, 0.1), 0.9, 1.7)),
    )
    detail = int(rng.integers(5))
    if detail == 0:
        out = replace(out, bag="none" if base.bag != "none" else "backpack", bag_colour=_rand_colour(rng, val=(0.15, 0.6)))
    elif detail == 1:
        out = replace(out, long_sleeves=not base.long_sleeves)
    elif detail == 2:
        alt = {"solid": "logo", "logo": "solid", "stripes": "two_tone", "two_tone": "stripes"}[base.pattern]
        out = replace(out, pattern=alt)
    elif detail == 3:
        out = replace(out, hair=_pick(rng, _HAIR) if base.hair != tuple(_HAIR[3]) else tuple(float(c) for c in _HAIR[0]),
                      hat=not base.hat)
    else:
        out = replace(out, shoes=tuple(float(c) for c in _SHOES[(list(map(tuple, _SHOES.tolist())).index(base.shoes) + 1) % 4])
                      if base.shoes in list(map(tuple, _SHOES.tolist())) else base.shoes, shorts=not base.shorts)
    return out
