"""Typed tracker configuration and named presets.

Every field has a unit and a meaning; presets are plain instances:

* ``ab3dmot`` — AB3DMOT's Pedestrian settings (greedy matching, GIoU3D ≥ −0.4, min_hits 1, max_age 4),
  its output rule and its stale 2D box; reproduces the public implementation exactly.
* ``ab3dmot_filtered`` — the same plus AB3DMOT's own post-hoc filter (drop tracks whose mean
  detection score is below 2.683133, its PointRCNN Pedestrian threshold).
* ``paper`` — the paper's Implementation Details (Hungarian, GIoU3D ≥ 0, min_hits 5, max_age 10),
  otherwise AB3DMOT's behaviour.
* ``default`` — reidmot's own, see :data:`PRESETS` and the README for what makes the difference.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields
from pathlib import Path

import yaml

ASSOCIATIONS = ("giou", "emb", "wsum", "two_step")
GEOMETRY_METRICS = ("giou_3d", "iou_3d", "dist_3d")
MATCHERS = ("hungarian", "greedy")
MEMORIES = ("window", "cma", "ema")
BOX2D_SOURCES = ("detection", "projection", "detection_or_projection")


@dataclass(frozen=True)
class TrackerConfig:
    """All tracker parameters.

    Association
        association: ``giou`` (geometry only), ``emb`` (appearance only), ``wsum`` (weighted sum of costs)
            or ``two_step`` (geometry, then appearance for the leftovers).
        geometry_metric: ``giou_3d``, ``iou_3d`` (affinities in [-1, 1] / [0, 1]) or ``dist_3d``
            (affinity = −centre distance in metres).
        matcher: ``hungarian`` (SciPy's optimal assignment) or ``greedy`` (AB3DMOT's: best affinity
            first; the threshold is applied after the greedy pass).
        geometry_threshold: a geometric match is accepted when its affinity ≥ this value
            (GIoU/IoU unitless; for ``dist_3d`` it is −metres, e.g. −2 accepts ≤ 2 m).
        emb_threshold: an appearance match (``emb``, ``two_step`` second round) is accepted when the cosine
            similarity ≥ this value (paper 0.9), or ``"auto"``: the embedder's calibrated threshold
            (``reidmot reid calibrate``), resolved before the Tracker is built.
        wsum_weight: ``w`` in ``C = w·(1 − GIoU) + (1 − w)·(1 − S)`` (paper 0.5).
        wsum_cost_threshold: ``wsum`` matches with a cost above this are discarded; ``None`` uses
            ``1 − geometry_threshold`` so that, with no appearance, ``wsum`` equals geometry only.
        two_step_max_distance: optional gate in metres (BEV centre distance) for the appearance round
            of ``two_step``; ``None`` (paper) disables it.
    Appearance memory
        memory: ``window``, ``cma`` or ``ema``; window_size: ``N`` of the window gallery;
        ema_alpha and ema_convention: see :mod:`reidmot.tracking.memory`.
    Life cycle
        min_hits: matches needed before a track is reported.
        max_age: a track is deleted after this many frames without a match; it is reported while
            coasting for at most ``max_age − 1`` frames (if ``output_coasting``).
        count_consecutive_hits: ``min_hits`` counts consecutive matches (the paper's wording) instead
            of all matches (AB3DMOT's code).
        output_initial_frames: report every track during the first ``min_hits`` frames of a sequence
            (AB3DMOT's warm-up rule ``frame_count ≤ min_hits``).
        output_coasting: report tracks on frames where they were not matched.
        birth_min_score: detections below this score do not start tracks (``None``: all do).
        output_min_score: a track is reported only while the mean score of its matched detections
            is ≥ this (online, causal); ``None``: no filter.
        post_min_mean_score: AB3DMOT's offline filter, applied when a sequence is written: drop
            tracks whose mean written score is below this; ``None``: off.
    Output
        box2d_source: the 2D box written for a track: ``detection`` (its last matched detection's,
            stale while coasting — AB3DMOT), ``projection`` (the filtered 3D box projected through
            the calibration) or ``detection_or_projection`` (the detection's when matched this
            frame, else the projection).
        score_source: ``detection`` (last matched detection's score) or ``mean`` (mean matched score).
    Ego motion
        ego_motion: track in the world frame of the sequence's first frame using per-frame poses
            passed to ``update`` (ORB-SLAM3 / oxts); off when no pose is given.
    """

    association: str = "giou"
    geometry_metric: str = "giou_3d"
    matcher: str = "hungarian"
    geometry_threshold: float = 0.0
    emb_threshold: float | str = 0.9  # or "auto" (calibrated, see reidmot.reid.calibration)
    wsum_weight: float = 0.5
    wsum_cost_threshold: float | None = None
    two_step_max_distance: float | None = None
    memory: str = "cma"
    window_size: int = 1
    ema_alpha: float = 0.9
    ema_convention: str = "new"
    min_hits: int = 5
    max_age: int = 10
    count_consecutive_hits: bool = False
    output_initial_frames: bool = True
    output_coasting: bool = True
    birth_min_score: float | None = None
    output_min_score: float | None = None
    post_min_mean_score: float | None = None
    box2d_source: str = "detection"
    score_source: str = "detection"
    ego_motion: bool = False
    name: str = field(default="custom", compare=False)

    def __post_init__(self):
        def choice(name, allowed):
            v = getattr(self, name)
            if v not in allowed:
                raise ValueError(f"TrackerConfig.{name}={v!r}: expected one of {', '.join(allowed)}")

        choice("association", ASSOCIATIONS)
        choice("geometry_metric", GEOMETRY_METRICS)
        choice("matcher", MATCHERS)
        choice("memory", MEMORIES)
        choice("box2d_source", BOX2D_SOURCES)
        choice("score_source", ("detection", "mean"))
        choice("ema_convention", ("new", "old"))
        if self.min_hits < 0:
            raise ValueError(f"TrackerConfig.min_hits must be >= 0, got {self.min_hits}")
        if self.max_age < 1:
            raise ValueError(f"TrackerConfig.max_age must be >= 1, got {self.max_age}")
        if self.window_size < 1:
            raise ValueError(f"TrackerConfig.window_size must be >= 1, got {self.window_size}")
        if not 0.0 <= self.wsum_weight <= 1.0:
            raise ValueError(f"TrackerConfig.wsum_weight must be in [0, 1], got {self.wsum_weight}")
        if not 0.0 <= self.ema_alpha <= 1.0:
            raise ValueError(f"TrackerConfig.ema_alpha must be in [0, 1], got {self.ema_alpha}")
        # calibrated appearance threshold (appear-reid): a number in [-1, 1] or "auto"
        if isinstance(self.emb_threshold, str):
            if self.emb_threshold != "auto":
                raise ValueError(f"TrackerConfig.emb_threshold={self.emb_threshold!r}: expected a number or 'auto'")
        elif isinstance(self.emb_threshold, bool) or not isinstance(self.emb_threshold, (int, float)) \
                or not -1.0 <= float(self.emb_threshold) <= 1.0:
            raise ValueError(f"TrackerConfig.emb_threshold={self.emb_threshold!r}: expected a number in [-1, 1] or 'auto'")

    @property
    def uses_appearance(self) -> bool:
        return self.association != "giou"

    def replace(self, **changes) -> TrackerConfig:
        """A copy with some fields changed (validated). Unknown names raise ``ValueError``."""
        names = {f.name for f in fields(self)}
        unknown = set(changes) - names
        if unknown:
            raise ValueError(f"unknown tracker parameter(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrackerConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown tracker parameter(s): {', '.join(sorted(unknown))}")
        return cls(**d)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_yaml(cls, text_or_path) -> TrackerConfig:
        p = Path(str(text_or_path))
        text = p.read_text() if p.suffix in (".yaml", ".yml") and p.is_file() else str(text_or_path)
        data = yaml.safe_load(text) or {}
        if "tracker" in data and isinstance(data["tracker"], dict):
            data = data["tracker"]
        return cls.from_dict(data)


_AB3DMOT = TrackerConfig(
    name="ab3dmot",
    association="giou",
    geometry_metric="giou_3d",
    matcher="greedy",
    geometry_threshold=-0.4,
    min_hits=1,
    max_age=4,
    output_initial_frames=True,
    output_coasting=True,
    box2d_source="detection",
    score_source="detection",
)

# AB3DMOT's published post-processing threshold for PointRCNN Pedestrian detections on KITTI val.
AB3DMOT_PEDESTRIAN_SCORE_THRESHOLD = 2.683133

PRESETS: dict[str, TrackerConfig] = {
    "ab3dmot": _AB3DMOT,
    "ab3dmot_filtered": _AB3DMOT.replace(name="ab3dmot_filtered", post_min_mean_score=AB3DMOT_PEDESTRIAN_SCORE_THRESHOLD),
    "paper": _AB3DMOT.replace(name="paper", matcher="hungarian", geometry_threshold=0.0, min_hits=5, max_age=10),
    "paper_filtered": _AB3DMOT.replace(name="paper_filtered", matcher="hungarian", geometry_threshold=0.0,
                                       min_hits=5, max_age=10, post_min_mean_score=AB3DMOT_PEDESTRIAN_SCORE_THRESHOLD),
}
# reidmot's own default (chosen on the KITTI *train* split and the simulator's long_occlusion scenario,
# confirmed on KITTI val; see the README): the paper's Hungarian / GIoU3D >= 0 association, plus
#  * ego-motion compensation from per-frame poses (ORB-SLAM3 / oxts): the dominant gain on KITTI,
#    where the car drives; without poses the tracker runs in the camera frame;
#  * score-aware, causal output: a track is written only while the mean score of its matched
#    detections is >= 2.0 (PointRCNN logit scale: re-tune for another detector);
#  * min_hits 3 and coasting tracks written with their *projected filtered* 3D box instead of the
#    stale detection box (needs the camera matrix P2).
PRESETS["default"] = PRESETS["paper"].replace(
    name="default", min_hits=3, max_age=10, output_min_score=2.0, ego_motion=True,
    box2d_source="detection_or_projection",
)


# The tracker side of every row of the paper's Tables I and II (the ReID model and d are run settings:
# MGN(MobileNetV3-Small) d=128, MobileNetV2 d=2048, ResNet-18 d=128). Both tables share the paper's
# Implementation Details (GIoU threshold 0, similarity threshold 0.9, min_hits 5, max_age 10).
# Table I compares associations with the CMA memory; Table II compares memories, with the 2-step
# cascade (the paper's best association; the text does not name it for Table II) and EMA alpha 0.9.
_PAPER = PRESETS["paper"]
PAPER_TABLE_PRESETS: dict[str, TrackerConfig] = {
    "paper_giou": _PAPER.replace(name="paper_giou", association="giou"),
    "paper_2d_emb": _PAPER.replace(name="paper_2d_emb", association="emb", memory="cma"),
    "paper_w_sum": _PAPER.replace(name="paper_w_sum", association="wsum", memory="cma", wsum_weight=0.5),
    "paper_2_step": _PAPER.replace(name="paper_2_step", association="two_step", memory="cma"),
    "paper_window_1": _PAPER.replace(name="paper_window_1", association="two_step", memory="window", window_size=1),
    "paper_window_10": _PAPER.replace(name="paper_window_10", association="two_step", memory="window", window_size=10),
    "paper_window_50": _PAPER.replace(name="paper_window_50", association="two_step", memory="window", window_size=50),
    "paper_ema": _PAPER.replace(name="paper_ema", association="two_step", memory="ema", ema_alpha=0.9),
}
PRESETS.update(PAPER_TABLE_PRESETS)

#: (table, ReID model, embedding size d, tracker preset) for every row of the paper's Tables I and II
PAPER_TABLE_ROWS: tuple[tuple[int, str | None, int | None, str], ...] = (
    (1, None, None, "paper_giou"),
    *((1, m, d, p) for m, d in (("mgn", 128), ("mobilenet_v2", 2048), ("resnet18", 128))
      for p in ("paper_2d_emb", "paper_w_sum", "paper_2_step")),
    (2, None, None, "paper_giou"),
    *((2, m, d, p) for m, d in (("mgn", 128), ("mobilenet_v2", 2048), ("resnet18", 128))
      for p in ("paper_window_1", "paper_window_10", "paper_window_50", "paper_ema")),
)


def register_preset(config: TrackerConfig) -> None:
    """Make ``config`` available by its ``name`` (used by later modules for the paper's table rows)."""
    PRESETS[config.name] = config


def get_preset(name: str) -> TrackerConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown tracker preset {name!r}: choose from {', '.join(sorted(PRESETS))}")
    return PRESETS[name]
