"""Several classes in one pass: one :class:`Tracker` per class behind the same ``update()`` API.

``build_tracker(config, classes, P2=..., image_size=...)`` is the one factory for callers (the KITTI
runner, the streaming pipeline): for a single class (or none) it returns a plain :class:`Tracker` with
that class's settings (``config.for_class``), for several a :class:`MultiClassTracker`.

Each class has its own tracker with its own settings (``TrackerConfig.per_class``), its own Kalman
tracks and appearance memory: detections of one class never meet tracks of another. A class whose
resolved ``appearance`` is off (every class but Pedestrian by default: the ReID branch is person ReID)
gets its detections *without* embeddings, so person embeddings never enter, e.g., car association.
Track IDs are unique across classes: each (class, per-class ID) gets the next output ID the first time
it is reported (deterministic; the per-class trackers keep their own IDs).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from reidmot.data.detections import Detections3D
from reidmot.tracking.config import TrackerConfig
from reidmot.tracking.kalman import KalmanModel
from reidmot.tracking.tracker import Tracker, TrackOutput


class MultiClassTracker:
    """One :class:`Tracker` per class, fed the detections of its class; same ``update`` API as ``Tracker``.

    Args:
        config: base settings plus per-class overrides (:meth:`TrackerConfig.for_class`).
        classes: the class names to track, in output order (e.g. ``("Car", "Pedestrian", "Cyclist")``).
            A detection of any other class is an error.
        P2, image_size, kalman: as for :class:`Tracker` (shared by every class).
    """

    def __init__(self, config: TrackerConfig, classes: Iterable[str], P2=None, image_size=None,
                 kalman: KalmanModel | None = None):
        classes = tuple(classes)
        if not classes:
            raise ValueError("MultiClassTracker needs at least one class")
        if len(set(classes)) != len(classes):
            raise ValueError(f"MultiClassTracker: duplicate class in {classes}")
        self.config = config
        self.classes = classes
        self.P2, self.image_size, self._kalman = P2, image_size, kalman
        self.trackers: dict[str, Tracker] = {
            c: Tracker(config.for_class(c), P2=P2, image_size=image_size, kalman=kalman) for c in classes
        }
        self.frame_count = 0
        self._next_id = 1
        self._global_ids: dict[tuple[str, int], int] = {}

    # ------------------------------------------------------------------ inspection
    def __len__(self) -> int:
        return sum(len(t) for t in self.trackers.values())

    @property
    def num_tracks(self) -> int:
        return len(self)

    @property
    def stage_seconds(self) -> dict[str, float]:
        """Cumulative wall time of each stage, summed over the classes' trackers."""
        total: dict[str, float] = {}
        for t in self.trackers.values():
            for k, v in t.stage_seconds.items():
                total[k] = total.get(k, 0.0) + v
        return total

    @property
    def last_frame_crops(self) -> int:
        """Detections embedded in the last update, over every class."""
        return sum(t.last_frame_crops for t in self.trackers.values())

    @property
    def embed_stats(self) -> dict:
        """:attr:`Tracker.embed_stats` summed over the classes."""
        total: dict = {"by_priority": {}}
        for t in self.trackers.values():
            for k, v in t.embed_stats.items():
                if k == "by_priority":
                    for name, c in v.items():
                        total["by_priority"][name] = total["by_priority"].get(name, 0) + c
                else:
                    total[k] = total.get(k, 0) + v
        return total

    def reported_id(self, cls: str, track_id: int) -> int | None:
        """The ID ``update`` reports for ``cls``'s per-class track ``track_id`` (``None``: not reported yet)."""
        return self._global_ids.get((cls, int(track_id)))

    def reset(self) -> None:
        """Forget every track of every class and restart ID allocation (a new sequence)."""
        self.__init__(self.config, self.classes, self.P2, self.image_size, self._kalman)

    # ------------------------------------------------------------------ main step
    def update(self, detections: Detections3D | None, pose=None, embed=None,
               max_crops: int | None = None) -> list[TrackOutput]:
        """Process one frame: split the detections by label, update every class's tracker (each is
        stepped every frame, with or without detections), and return all reported tracks with IDs
        unique across classes (classes in ``self.classes`` order).

        ``embed(indices) -> rows`` (indices into ``detections``; see :meth:`Tracker.update`) is handed to the
        trackers whose class uses appearance, each with its own detections' indices mapped back (one batch per
        class that uses appearance); ``max_crops`` is each such class's budget."""
        self.frame_count += 1
        per_class: dict[str, Detections3D | None] = dict.fromkeys(self.classes)
        class_embed: dict[str, object] = dict.fromkeys(self.classes)
        if detections is not None and len(detections):
            labels = detections.labels
            unknown = sorted(set(labels.tolist()) - set(self.classes))
            if unknown:
                raise ValueError(
                    f"{detections.source or 'detections'}: label(s) {', '.join(map(str, unknown))} not among the "
                    f"tracked classes {', '.join(self.classes)}"
                )
            for c in self.classes:
                idx = np.flatnonzero(labels == c)
                if len(idx):
                    d = detections.subset(idx)
                    if d.embeddings is not None and not self.trackers[c].config.uses_appearance:
                        d.embeddings = None  # appearance off for this class: its tracker never sees them
                    per_class[c] = d
                    if embed is not None and self.trackers[c].config.uses_appearance:
                        class_embed[c] = _class_embed(embed, idx)
        out: list[TrackOutput] = []
        for c in self.classes:
            for t in self.trackers[c].update(per_class[c], pose=pose, embed=class_embed[c], max_crops=max_crops):
                key = (c, t.track_id)
                gid = self._global_ids.get(key)
                if gid is None:
                    gid = self._global_ids[key] = self._next_id
                    self._next_id += 1
                if gid != t.track_id:
                    t.__dict__["track_id"] = gid  # the frozen output is this call's own object
                out.append(t)
        return out


def _class_embed(embed, global_index: np.ndarray):
    """``embed`` for one class's detections: its indices are positions in ``global_index``."""
    def class_embed(idx):
        return embed(global_index[np.asarray(idx, dtype=np.int64)])

    return class_embed


def build_tracker(config: TrackerConfig, classes: Iterable[str] | None = None, P2=None, image_size=None,
                  kalman: KalmanModel | None = None) -> Tracker | MultiClassTracker:
    """The tracker for ``classes``: a plain :class:`Tracker` with ``config.for_class(c)`` for one class
    (the config as given for ``None``), a :class:`MultiClassTracker` for several."""
    classes = None if classes is None else tuple(classes)
    if classes is None or len(classes) == 1:
        cfg = config if classes is None else config.for_class(classes[0])
        return Tracker(cfg, P2=P2, image_size=image_size, kalman=kalman)
    return MultiClassTracker(config, classes, P2=P2, image_size=image_size, kalman=kalman)


def needs_projection(config: TrackerConfig, classes: Iterable[str] | None) -> bool:
    """Whether any class's settings write projected 2D boxes (and so need ``P2``)."""
    cfgs = [config] if classes is None else [config.for_class(c) for c in classes]
    return any(c.box2d_source != "detection" for c in cfgs)


def uses_appearance(config: TrackerConfig, classes: Iterable[str] | None) -> bool:
    """Whether any class's settings feed embeddings into association (and so need the appearance branch):
    the base config alone may say no (``association: giou``) while a class override says yes, or the reverse."""
    cfgs = [config] if classes is None else [config.for_class(c) for c in classes]
    return any(c.uses_appearance for c in cfgs)


def uses_ego_motion(config: TrackerConfig, classes: Iterable[str] | None) -> bool:
    """Whether any class's settings compensate ego-motion (and so want poses)."""
    cfgs = [config] if classes is None else [config.for_class(c) for c in classes]
    return any(c.ego_motion for c in cfgs)


def appearance_classes(config: TrackerConfig, classes: Iterable[str] | None) -> tuple[str, ...] | None:
    """The classes whose settings use appearance, when only some of several do (their detections alone need
    crops and embeddings); ``None`` when every detection's embedding may be used (one class, or all on)."""
    if classes is None:
        return None
    classes = tuple(classes)
    on = tuple(c for c in classes if config.for_class(c).uses_appearance)
    return None if len(on) == len(classes) else on
