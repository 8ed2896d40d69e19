"""Typed tracker configuration and named presets.

Every field has a unit and a meaning; presets are plain instances:

* ``ab3dmot`` — AB3DMOT's Pedestrian settings (greedy matching, GIoU3D ≥ −0.4, min_hits 1, max_age 4),
  its output rule and its stale 2D box; reproduces the public implementation exactly. With its ``per_class``
  table (Car and Cyclist; the base fields are the Pedestrian row) it holds AB3DMOT's KITTI PointRCNN settings.
* ``ab3dmot_filtered`` — the same plus AB3DMOT's own post-hoc filter (drop tracks whose mean
  detection score is below 2.683133, its PointRCNN Pedestrian threshold; Car 3.240738, Cyclist 3.645319).
* ``paper`` — the paper's Implementation Details (Hungarian, GIoU3D ≥ 0, min_hits 5, max_age 10),
  otherwise AB3DMOT's behaviour.
* ``default`` — reidmot's own, see :data:`PRESETS` and the README for what makes the difference.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field, fields
from pathlib import Path

import yaml

ASSOCIATIONS = ("giou", "emb", "wsum", "two_step")
GEOMETRY_METRICS = ("giou_3d", "iou_3d", "dist_3d")
MATCHERS = ("hungarian", "greedy")
MEMORIES = ("window", "cma", "ema")
BOX2D_SOURCES = ("detection", "projection", "detection_or_projection")
# per-class settings (issue 15, perclass): the ReID branch is *person* ReID; with ``appearance=None`` only these
# classes feed embeddings into association (a cyclist's crop is a person on a bicycle, wider than the pedestrian
# crop aspect the embedder is fed; no cyclist crops exist here to check it on, so cyclists are off unless asked).
PERSON_REID_CLASSES = ("Pedestrian",)
# issue 10 (appear-track)
GEOMETRY_GATINGS = ("after", "before")
RECOVERY_UPDATES = ("kalman", "reinit")
RECOVERY_TRACKS = ("all", "confirmed")
# issue 20: which detections are embedded (reidmot.tracking.embeddings)
EMBED_POLICIES = ("all", "on_demand")
#: the on-demand policy chosen on the simulator's validation seeds (300–303, crowd + long_occlusion; OSNet x0.25,
#: two_step + CMA): the cheapest in crops of the 95th-percentile frame with no detectable loss on HOTA, AssA, IDSW
#: or IDF1 against every detection (benchmarks/study_on_demand.py, docs/benchmarks.md#embeddings-on-demand)
ON_DEMAND_DEFAULT = {"embed_policy": "on_demand", "embed_refresh_every": 5, "embed_refresh_near": 1.0,
                     "embed_max_crops": 8}
#: fields added after results and study keys were first written: omitted from to_dict() while they hold their
#: defaults, so a configuration that does not use them keeps its config.yaml, its resume digest and its study key
LATE_FIELDS_DEFAULTS = {"embed_policy": "all", "embed_refresh_every": 5, "embed_refresh_near": 1.0,
                        "embed_max_crops": None,
                        # issue 19 (reidmot.tracking.gallery)
                        "lost_gallery_frames": 0, "lost_gallery_threshold": 0.9, "lost_gallery_max_speed": 2.5,
                        "lost_gallery_slack": 1.0, "appearance_when_ambiguous": False}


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
        min_hits: matches needed to confirm (initialise) a track; only confirmed tracks are reported
            (apart from AB3DMOT's warm-up, ``output_initial_frames``). Once confirmed, a track stays
            confirmed: a missed frame does not re-impose ``min_hits``.
        max_age: a track is deleted after this many frames without a match; it is reported while
            coasting for at most ``max_age − 1`` frames (if ``output_coasting``).
        count_consecutive_hits: ``True``: ``min_hits`` *consecutive* matches confirm a track (the
            paper's wording, "min_hits consecutive matches to initialise a track"); ``False``
            (AB3DMOT's code, used by the ``ab3dmot``/``paper`` presets): ``hits ≥ min_hits`` counting
            all matches, gaps included.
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
    Association semantics (docs/association.md)
        geometry_gating: how ``geometry_threshold`` acts in the geometric stage (``giou``, the first
            round of ``two_step``): ``after`` (AB3DMOT's code, all presets: assign on every pair,
            then drop the pairs below the threshold) or ``before`` (pairs below the threshold are
            infeasible before the assignment: the most feasible pairs, then the least total cost).
            The appearance stages (``emb``, ``wsum``, the second round of ``two_step``) always
            exclude infeasible pairs before the assignment. Greedy matching gives the same result
            either way.
        wsum_geometry_gate: ``wsum`` accepts a pair only if its geometric affinity ≥ this (units of
            ``geometry_metric``); ``None`` (default) uses ``geometry_threshold``, so a ``wsum`` pair
            must be a plausible geometric match whatever its similarity.
        wsum_emb_gate: ``wsum`` accepts a pair with an embedding only if its similarity ≥ this;
            ``None`` (default): no appearance gate (appearance re-ranks geometrically plausible pairs).
        recovery_update: what an *appearance-only* match (accepted by appearance although its
            geometric affinity < ``geometry_threshold``: the second round of ``two_step``, ``emb``)
            does to the track: ``kalman`` (an ordinary Kalman update) or ``reinit`` (the box is
            set to the detection, the velocity to 0 and the covariance to ``P0``).
        recovery_tracks: which tracks may take an appearance-only match: ``all`` or ``confirmed``
            (tracks that have met ``min_hits``).
    Appearance on demand (issue 20, :mod:`reidmot.tracking.embeddings`)
        embed_policy: ``all`` (every detection is embedded every frame: the behaviour before issue 20) or
            ``on_demand`` (the tracker asks for what it uses: for ``two_step`` the detections its geometric round
            left over (when a leftover track has a template), the detections that may start a track, and the
            memory refreshes below; for ``wsum``/``emb`` every detection with a geometrically plausible pair plus
            those that may start a track).
        embed_refresh_every: ``on_demand``, ``two_step``: a track matched by geometry has its memory refreshed
            when at least this many frames passed since its last embedding (1: every frame). Always refreshed,
            whatever this says: a track without a template, a track back from coasting, and one near another.
        embed_refresh_near: ``on_demand``: refresh a geometrically matched track when another detection or another
            track's prediction lies within this bird's-eye distance (metres, x–z) of its detection; ``None``: never
            for that reason.
    Where appearance can win (issue 19, :mod:`reidmot.tracking.gallery`)
        lost_gallery_frames: a deleted confirmed track keeps its appearance this many frames after its deletion
            (0: off); a new detection re-takes its identity when the cosine similarity is ≥
            ``lost_gallery_threshold`` and it lies within ``lost_gallery_max_speed`` (m/s) × elapsed seconds
            (0.1 s per frame) + ``lost_gallery_slack`` (metres, bird's-eye) of where the track was lost.
        appearance_when_ambiguous: the geometric stage consults appearance only for the feasible pairs
            (affinity ≥ ``geometry_threshold``) of a detection or a track with two or more feasible partners;
            every other pair is decided by geometry alone (``giou`` with this on uses appearance).
        embed_max_crops: the most detections embedded in one frame (``None``: no budget). Over budget, requests
            are served in this order: the appearance round's detections, births, tracks without a template, tracks
            back from coasting, tracks near another, other consumers, periodic refreshes (ties: higher detection
            score first).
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
    # --- issue 10 (appear-track): gating before assignment, weighted-sum gates, appearance recovery.
    # See "Association semantics" in the docstring above and docs/association.md.
    geometry_gating: str = "after"
    wsum_geometry_gate: float | None = None
    wsum_emb_gate: float | None = None
    recovery_update: str = "kalman"
    recovery_tracks: str = "all"
    # --- issue 20: embeddings on demand (see "Appearance on demand" above; LATE_FIELDS_DEFAULTS)
    embed_policy: str = "all"
    embed_refresh_every: int = 5
    embed_refresh_near: float | None = 1.0
    embed_max_crops: int | None = None
    # --- issue 19: where appearance can win (see above; LATE_FIELDS_DEFAULTS)
    lost_gallery_frames: int = 0
    lost_gallery_threshold: float = 0.9
    lost_gallery_max_speed: float = 2.5
    lost_gallery_slack: float = 1.0
    appearance_when_ambiguous: bool = False
    name: str = field(default="custom", compare=False)
    # --- per-class settings (issue 15, perclass) ---
    # appearance: whether this class's detections feed their ReID embeddings into association; None = on
    #   for the classes in PERSON_REID_CLASSES only (the ReID branch is person ReID), True/False force it.
    # per_class: {class name: {field: value}} overrides of the fields above for one class (e.g.
    #   {"Car": {"max_age": 2}}); resolved by for_class(). YAML: a ``per_class:`` mapping; CLI: --set Car.max_age=2.
    appearance: bool | None = None
    per_class: dict = field(default_factory=dict, hash=False)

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
        choice("geometry_gating", GEOMETRY_GATINGS)
        choice("recovery_update", RECOVERY_UPDATES)
        choice("recovery_tracks", RECOVERY_TRACKS)
        choice("embed_policy", EMBED_POLICIES)
        if self.embed_refresh_every < 1:
            raise ValueError(f"TrackerConfig.embed_refresh_every must be >= 1 (frames), got {self.embed_refresh_every}")
        if self.embed_refresh_near is not None and not self.embed_refresh_near > 0:
            raise ValueError(f"TrackerConfig.embed_refresh_near must be > 0 (metres) or null, got {self.embed_refresh_near}")
        if self.lost_gallery_frames < 0 or not -1.0 <= self.lost_gallery_threshold <= 1.0 \
                or not self.lost_gallery_max_speed > 0 or self.lost_gallery_slack < 0:
            raise ValueError("TrackerConfig.lost_gallery_*: frames ≥ 0, threshold in [-1, 1], max_speed > 0 (m/s), "
                             f"slack ≥ 0 (m), got {self.lost_gallery_frames}, {self.lost_gallery_threshold}, "
                             f"{self.lost_gallery_max_speed}, {self.lost_gallery_slack}")
        if self.embed_max_crops is not None and self.embed_max_crops < 0:
            raise ValueError(f"TrackerConfig.embed_max_crops must be >= 0 or null, got {self.embed_max_crops}")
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
        self._check_per_class()

    @property
    def uses_appearance(self) -> bool:
        wants = self.association != "giou" or self.lost_gallery_frames > 0 or self.appearance_when_ambiguous
        return wants and self.appearance is not False

    def replace(self, **changes) -> TrackerConfig:
        """A copy with some fields changed (validated). Unknown names raise ``ValueError``."""
        names = {f.name for f in fields(self)}
        unknown = set(changes) - names
        if unknown:
            raise ValueError(f"unknown tracker parameter(s): {', '.join(sorted(unknown))}")
        return dataclasses.replace(self, **changes)

    # --- per-class settings (issue 15, perclass) ---
    def _check_per_class(self) -> None:
        if not isinstance(self.per_class, dict):
            raise ValueError(f"TrackerConfig.per_class must be a mapping {{class: {{field: value}}}}, "
                             f"got {type(self.per_class).__name__}")
        allowed = {f.name for f in fields(self)} - {"name", "per_class"}
        clean = {}
        for cls, overrides in self.per_class.items():
            if not isinstance(cls, str) or not cls:
                raise ValueError(f"TrackerConfig.per_class: class names must be non-empty strings, got {cls!r}")
            if not isinstance(overrides, dict):
                raise ValueError(f"TrackerConfig.per_class[{cls}] must be a mapping {{field: value}}, got {overrides!r}")
            unknown = set(overrides) - allowed
            if unknown:
                raise ValueError(f"TrackerConfig.per_class[{cls}]: unknown tracker parameter(s): "
                                 f"{', '.join(sorted(map(str, unknown)))}")
            where = f"TrackerConfig.per_class[{cls}]: "
            clean[cls] = {k: coerce_field(type(self), k, v, where=where) for k, v in overrides.items()}
        object.__setattr__(self, "per_class", clean)
        for cls in clean:
            try:
                self.for_class(cls)
            except ValueError as e:
                raise ValueError(f"TrackerConfig.per_class[{cls}]: {e}") from None

    @property
    def classes(self) -> tuple[str, ...]:
        """The classes that have their own overrides (any other class uses the base fields)."""
        return tuple(self.per_class)

    def for_class(self, label: str | None) -> TrackerConfig:
        """The settings of one class: the base fields, that class's overrides, and ``appearance`` resolved
        (``None`` → on only for :data:`PERSON_REID_CLASSES`). ``label=None`` resolves nothing."""
        if label is None:
            return self
        overrides = dict(self.per_class.get(label, {}))
        if overrides.get("appearance", self.appearance) is None:
            overrides["appearance"] = label in PERSON_REID_CLASSES
        return dataclasses.replace(self, per_class={}, **overrides)

    def with_class_override(self, label: str, **changes) -> TrackerConfig:
        """A copy with ``changes`` added to the overrides of class ``label`` (validated)."""
        per_class = {c: dict(v) for c, v in self.per_class.items()}
        per_class.setdefault(label, {}).update(changes)
        return dataclasses.replace(self, per_class=per_class)

    def to_dict(self) -> dict:
        """Every field, except the :data:`LATE_FIELDS_DEFAULTS` that hold their defaults (see there)."""
        d = dataclasses.asdict(self)
        for k, v in LATE_FIELDS_DEFAULTS.items():
            if d[k] == v and type(d[k]) is type(v):
                del d[k]
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "") -> TrackerConfig:
        """A config from a mapping; every value is checked against its field's declared type (:func:`coerce_field`)."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"{where}unknown tracker parameter(s): {', '.join(sorted(unknown))}")
        return cls(**{k: coerce_field(cls, k, v, where=where) for k, v in d.items()})

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_yaml(cls, text_or_path) -> TrackerConfig:
        """A config from YAML text or a ``.yaml``/``.yml`` file (a missing file is an error, not YAML text).

        The document is either the fields themselves or a mapping with a ``tracker`` key (a run's
        ``config.yaml``, a ``reidmot tune`` preset). Errors name the file (and line).
        """
        p = Path(str(text_or_path))
        is_path = p.suffix in (".yaml", ".yml") or "\n" not in str(text_or_path) and p.exists()
        if is_path:
            if not p.is_file():
                raise FileNotFoundError(f"config file not found: {p}")
            text, where = p.read_text(), str(p)
        else:
            text, where = str(text_or_path), "<yaml>"
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            line = f":{mark.line + 1}" if mark is not None else ""
            problem = getattr(err, "problem", None) or str(err).splitlines()[0]
            raise ValueError(f"{where}{line}: not valid YAML: {problem}") from None
        data = data or {}
        if not isinstance(data, dict):
            raise ValueError(f"{where}: expected a mapping of TrackerConfig fields, got {type(data).__name__}")
        if "tracker" in data and isinstance(data["tracker"], dict):
            data = data["tracker"]
        return cls.from_dict(data, where=f"{where}: ")


# --- --set / YAML coercion (robustness): every field is checked against its declared type -------------------
#: the allowed values of the string fields that are enums (checked by coerce_field and __post_init__)
FIELD_CHOICES: dict[str, tuple[str, ...]] = {
    "association": ASSOCIATIONS, "geometry_metric": GEOMETRY_METRICS, "matcher": MATCHERS, "memory": MEMORIES,
    "box2d_source": BOX2D_SOURCES, "score_source": ("detection", "mean"), "ema_convention": ("new", "old"),
    # issue 10 (appear-track) enums and the calibrated threshold's one word (appear-reid)
    "geometry_gating": GEOMETRY_GATINGS, "recovery_update": RECOVERY_UPDATES, "recovery_tracks": RECOVERY_TRACKS,
    "emb_threshold": ("auto",),
    "embed_policy": EMBED_POLICIES,
}
_NULL_WORDS = ("null", "none", "~", "")
_TRUE_WORDS = ("true", "yes", "on", "1")
_FALSE_WORDS = ("false", "no", "off", "0")


def _type_options(tp) -> list:
    """The alternatives of a field type: ``float | None`` → [float, NoneType]; ``Literal["a"]`` → ["a"]."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return [o for a in typing.get_args(tp) for o in _type_options(a)]
    if origin is typing.Literal:
        return list(typing.get_args(tp))
    return [tp]


def _describe(options: list, choices) -> str:
    words = []
    for o in options:
        if o is type(None):
            words.append("null")
        elif o is bool:
            words.append("true/false")
        elif o is int:
            words.append("an integer")
        elif o is float:
            words.append("a number")
        elif o is str:
            words.append(f"one of {', '.join(choices)}" if choices else "a string")
        else:
            words.append(repr(o))
    return " or ".join(words)


def coerce_field(cls, name: str, value, where: str = ""):
    """``value`` (a ``--set`` string or a YAML value) converted to the declared type of field ``name`` of the
    dataclass ``cls``, or a ``ValueError`` with one clear message.

    Works from the field annotations alone (``int``, ``float``, ``bool``, ``str`` with :data:`FIELD_CHOICES`,
    ``X | None``, ``Literal[...]``), so a new field is checked without further code. Strings: ``null``/``none``
    → ``None`` where allowed; ``true/false/yes/no/on/off/1/0`` for booleans; integers must be whole
    (``8.5`` is refused); numbers must be finite.
    """
    hints = typing.get_type_hints(cls)
    if name not in hints:
        raise ValueError(f"{where}unknown tracker parameter {name!r}")
    options = _type_options(hints[name])
    choices = FIELD_CHOICES.get(name)
    text = value.strip() if isinstance(value, str) else None
    if dict in options:  # per_class: a mapping (YAML, or YAML text from --set); entries checked by TrackerConfig
        if text is not None:
            try:
                value = yaml.safe_load(text)
            except yaml.YAMLError:
                value = None
        if isinstance(value, dict):
            return value
    for o in options:  # exact values first: None, literals, the right Python type
        if o is type(None) and (value is None or (text is not None and text.lower() in _NULL_WORDS)):
            return None
        if not isinstance(o, type) and value == o:
            return o
    for o in options:
        if o is bool:
            if isinstance(value, bool):
                return value
            if text is not None and text.lower() in _TRUE_WORDS + _FALSE_WORDS:
                return text.lower() in _TRUE_WORDS
        elif o is int:
            if isinstance(value, int) and not isinstance(value, bool):
                return value
            if isinstance(value, float) and value.is_integer():
                return int(value)
            if text is not None:
                try:
                    return int(text)
                except ValueError:
                    pass
        elif o is float:
            v = None
            if isinstance(value, int | float) and not isinstance(value, bool):
                v = float(value)
            elif text is not None:
                try:
                    v = float(text)
                except ValueError:
                    v = None
            if v is not None and math.isfinite(v):
                return v
        elif o is str and isinstance(value, str):
            if choices is None or text in choices:
                return text
    raise ValueError(f"{where}{name}={value!r}: expected {_describe(options, choices)}")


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
# --- per-class settings (issue 15, perclass) ---
# AB3DMOT's KITTI table for PointRCNN detections (AB3DMOT_libs/model.py, get_param, det_name == 'pointrcnn'):
# (algm, metric, thres, min_hits, max_age) = Car ('hungar', 'giou_3d', -0.2, 3, 2), Pedestrian ('greedy',
# 'giou_3d', -0.4, 1, 4), Cyclist ('hungar', 'dist_3d', 2, 3, 4); AB3DMOT negates a distance threshold, so
# Cyclist accepts a 3D centre distance <= 2 m (affinity -distance >= -2).
AB3DMOT_KITTI_POINTRCNN: dict[str, dict] = {
    "Car": dict(matcher="hungarian", geometry_metric="giou_3d", geometry_threshold=-0.2, min_hits=3, max_age=2),
    "Pedestrian": dict(matcher="greedy", geometry_metric="giou_3d", geometry_threshold=-0.4, min_hits=1, max_age=4),
    "Cyclist": dict(matcher="hungarian", geometry_metric="dist_3d", geometry_threshold=-2.0, min_hits=3, max_age=4),
}
# AB3DMOT's post-processing thresholds on the mean track score (AB3DMOT_libs/utils.py, get_threshold, KITTI
# pointrcnn), the offline filter of ``ab3dmot_filtered``.
AB3DMOT_POINTRCNN_SCORE_THRESHOLDS: dict[str, float] = {"Car": 3.240738, "Pedestrian": 2.683133, "Cyclist": 3.645319}
# The base fields are the table's Pedestrian row already, so Pedestrian gets no entry of its own: one would shadow
# every later change of a base field for pedestrians (``--preset ab3dmot --set max_age=8``, ``reidmot tune``) silently.
PRESETS["ab3dmot"] = _AB3DMOT.replace(per_class={c: dict(v) for c, v in AB3DMOT_KITTI_POINTRCNN.items()
                                                 if c != "Pedestrian"})
PRESETS["ab3dmot_filtered"] = PRESETS["ab3dmot_filtered"].replace(per_class={
    c: dict(v, post_min_mean_score=AB3DMOT_POINTRCNN_SCORE_THRESHOLDS[c]) for c, v in AB3DMOT_KITTI_POINTRCNN.items()
    if c != "Pedestrian"})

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
# --- per-class settings (issue 15, perclass) ---
# default's Car and Cyclist settings, chosen on the KITTI *train* split (scripts/select_per_class_default.py,
# docs/perclass.md): a 48-setting grid per class (GIoU3D >= 0 / >= -0.2 / centre distance <= 2 m, min_hits,
# max_age, output_min_score). The best train row beat the base settings by +0.24 HOTA for Car (95 % CI
# -0.30 … +0.79 over 9 sequences) and +0.95 for Cyclist (-0.62 … +2.52 over 5): neither interval is above
# zero, so both classes keep the base (Pedestrian) association and life cycle. They differ in appearance only:
# person ReID embeddings never enter car or cyclist association.
PRESETS["default"] = PRESETS["default"].replace(per_class={"Car": {"appearance": False}, "Cyclist": {"appearance": False}})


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
