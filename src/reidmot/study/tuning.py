"""The tuning budget of the study's ``tuned`` family: what is searched, how many trials, and how they are drawn.

Every tuned row gets the same budget: ``trials`` tracker configurations, the first its starting point (the base
it is built on, untouched) and the others drawn at random from its search space, each run on every validation
sequence; the configuration with the highest mean HOTA over the validation sequences wins (ties: the earlier
trial). The geometry row searches the geometry and life-cycle fields (:data:`GEOMETRY_SPACE`) starting from the
``paper`` preset; every appearance row starts from the *tuned* geometry and searches only its own fields
(:func:`design_space`). Test and replication seeds are never seen (the config refuses overlaps).

A space maps a tracker field to one of

* ``("choice", [v, ...])``: one of the values, uniformly;
* ``("uniform", lo, hi)``: a number in [lo, hi] (rounded to 3 decimals);
* ``("int", lo, hi)``: an integer in [lo, hi];
* ``("maybe", p, spec)``: ``None`` (the field's "off") with probability ``p``, else drawn from ``spec``;
* ``("by", field, {value: spec})``: drawn from the spec of the value already drawn for ``field``.

Nothing here runs a tracker (that is :func:`reidmot.study.tasks.tune_task`).
"""

from __future__ import annotations

import zlib

import numpy as np

#: the geometry-only tracker's search space: gate (metric and threshold), matcher, gating, life cycle, output rules
GEOMETRY_SPACE: dict = {
    "geometry_metric": ("choice", ["giou_3d", "iou_3d", "dist_3d"]),
    # units of the metric: GIoU/IoU unitless; dist_3d is −metres (−2 accepts ≤ 2 m)
    "geometry_threshold": ("by", "geometry_metric", {"giou_3d": ("uniform", -0.8, 0.3),
                                                     "iou_3d": ("uniform", 0.01, 0.4),
                                                     "dist_3d": ("uniform", -3.0, -0.5)}),
    "matcher": ("choice", ["hungarian", "greedy"]),
    "geometry_gating": ("choice", ["after", "before"]),
    "min_hits": ("int", 1, 6),
    "max_age": ("int", 2, 30),
    "output_coasting": ("choice", [True, False]),
    "output_initial_frames": ("choice", [True, False]),
    "box2d_source": ("choice", ["detection", "projection", "detection_or_projection"]),
}

#: the similarity threshold's range (cosine similarity); the colour histogram's similarities are high (its
#: calibrated 1 %-false-match threshold is 0.93 on the simulator), so a config may narrow or move it
DEFAULT_EMB_RANGE = (0.5, 0.99)

#: each association's own fields (on top of the tuned geometry); ``{emb}`` is the similarity-threshold spec
ASSOCIATION_SPACES: dict = {
    "emb": {"emb_threshold": "{emb}"},
    "wsum": {"wsum_weight": ("uniform", 0.2, 0.9), "wsum_emb_gate": ("maybe", 0.5, "{emb}")},
    "two_step": {"emb_threshold": "{emb}", "two_step_max_distance": ("maybe", 0.3, ("uniform", 1.0, 8.0)),
                 "recovery_tracks": ("choice", ["all", "confirmed"]),
                 "recovery_update": ("choice", ["kalman", "reinit"])},
    # issue 19 item 2 (reidmot.tracking.gallery): geometry-only association plus a lost-track gallery
    "gallery": {"lost_gallery_frames": ("int", 10, 80), "lost_gallery_threshold": "{emb}",
                "lost_gallery_max_speed": ("uniform", 1.5, 3.5), "lost_gallery_slack": ("uniform", 0.3, 2.0)},
    # geometry decides unless a detection or a track has two or more feasible partners (no own numbers)
    "ambiguous": {},
}

#: the fields a design fixes (on top of the tuned geometry); its starting point for the rest
DESIGN_FIXED: dict = {
    "emb": {"association": "emb"},
    "wsum": {"association": "wsum"},
    "two_step": {"association": "two_step"},
    "gallery": {"association": "giou", "lost_gallery_frames": 30},
    "ambiguous": {"association": "giou", "appearance_when_ambiguous": True},
}

#: each memory's own fields
MEMORY_SPACES: dict = {
    "cma": {},
    "ema": {"ema_alpha": ("uniform", 0.5, 0.98)},
    "window": {"window_size": ("int", 1, 50)},
}


def parse_design(design: str) -> tuple[str, str]:
    """``"two_step/cma"`` → ``("two_step", "cma")``; an unknown part is a ``ValueError`` naming the choices."""
    assoc, _, memory = str(design).partition("/")
    if assoc not in ASSOCIATION_SPACES or memory not in MEMORY_SPACES:
        raise ValueError(f"unknown design {design!r}: ASSOCIATION/MEMORY with ASSOCIATION one of "
                         f"{', '.join(ASSOCIATION_SPACES)} and MEMORY one of {', '.join(MEMORY_SPACES)}")
    return assoc, memory


def design_space(design: str, emb_range=DEFAULT_EMB_RANGE) -> dict:
    """The search space of an appearance design (its association's and memory's own fields only)."""
    assoc, memory = parse_design(design)
    emb = ("uniform", float(emb_range[0]), float(emb_range[1]))

    def fill(spec):
        if spec == "{emb}":
            return emb
        if isinstance(spec, tuple) and spec[0] == "maybe":
            return ("maybe", spec[1], fill(spec[2]))
        return spec

    return {k: fill(v) for k, v in {**ASSOCIATION_SPACES[assoc], **MEMORY_SPACES[memory]}.items()}


def _draw(spec, rng: np.random.Generator, drawn: dict):
    kind = spec[0]
    if kind == "choice":
        return spec[1][int(rng.integers(len(spec[1])))]
    if kind == "uniform":
        return round(float(rng.uniform(spec[1], spec[2])), 3)
    if kind == "int":
        return int(rng.integers(spec[1], spec[2] + 1))
    if kind == "maybe":
        return None if rng.random() < spec[1] else _draw(spec[2], rng, drawn)
    if kind == "by":
        return _draw(spec[2][drawn[spec[1]]], rng, drawn)
    raise ValueError(f"unknown search-space entry {spec!r}")


def sample_trials(space: dict, trials: int, seed: int, row_id: str) -> list[dict]:
    """``trials`` field overrides: ``{}`` (the starting point) first, then random draws from ``space``.

    Deterministic in ``(seed, row_id)``; every row gets the same number of trials, except a row with no field of
    its own to tune (an empty space), which has exactly one configuration and runs it once.
    """
    if trials < 1:
        raise ValueError(f"trials must be ≥ 1, got {trials}")
    if not space:  # nothing of its own to tune (e.g. ambiguous): its one configuration
        return [{}]
    rng = np.random.default_rng([int(seed), zlib.crc32(row_id.encode())])
    out = [{}]
    for _ in range(trials - 1):
        drawn: dict = {}
        for field, spec in space.items():
            drawn[field] = _draw(spec, rng, drawn)
        out.append(drawn)
    return out


def describe_space(space: dict) -> str:
    """One line per field, e.g. ``max_age: integer in [2, 30]``: the budget printed before tuning."""
    def words(spec) -> str:
        kind = spec[0]
        if kind == "choice":
            return "one of " + ", ".join(map(str, spec[1]))
        if kind == "uniform":
            return f"uniform in [{spec[1]:g}, {spec[2]:g}]"
        if kind == "int":
            return f"integer in [{spec[1]}, {spec[2]}]"
        if kind == "maybe":
            return f"off (null) with probability {spec[1]:g}, else {words(spec[2])}"
        if kind == "by":
            return "by " + spec[1] + ": " + "; ".join(f"{k}: {words(v)}" for k, v in spec[2].items())
        raise ValueError(f"unknown search-space entry {spec!r}")

    return "\n".join(f"  {k}: {words(v)}" for k, v in space.items()) or "  (no own fields)"
