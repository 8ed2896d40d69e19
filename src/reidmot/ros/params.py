"""Runtime parameter changes of the ROS 2 node (``ros2 param set``), pure Python: which ones take effect for
the next frame, and why the others are refused.

A tracker setting is applied to the running tracker (its tracks kept) when a tracker *built* with the new value
starts in exactly the state of one built with the old value — the setting is only read while frames are
tracked (``max_age``, thresholds, matcher, association weights, ...). A setting that shapes what the tracker
builds when it starts (the appearance memory, its window, ``ego_motion``'s frame choice, turning appearance on or
off) would leave the running tracks inconsistent: it is refused, naming the reason. The values themselves are
checked as ``--set`` checks them (:func:`reidmot.tracking.config.coerce_field`, then building a tracker).
"""

from __future__ import annotations

import numpy as np

from reidmot.tracking.config import TrackerConfig

#: node parameters (not TrackerConfig fields) that apply to the next frame
RUNTIME_NODE_PARAMS = ("sync_slop", "sync_timeout", "frame_period", "marker_lifetime", "reset_on_jump_back",
                       "gap_warn")
#: read while tracking, but fixed by the first frame (the tracker decides then whether it keeps a world frame)
_FIXED_AFTER_START = ("ego_motion",)


def _same_state(a, b, depth: int = 0) -> bool:
    """Whether two freshly built objects hold equal state (``config`` attributes ignored)."""
    if depth > 6:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape and \
            a.dtype == b.dtype and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_state(a[k], b[k], depth + 1) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same_state(x, y, depth + 1) for x, y in zip(a, b, strict=True))
    if type(a) is not type(b):
        return False
    if hasattr(a, "__dict__") and not isinstance(a, type):
        da = {k: v for k, v in vars(a).items() if k != "config"}
        db = {k: v for k, v in vars(b).items() if k != "config"}
        return _same_state(da, db, depth + 1)
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001
        return False


def refusal(old: TrackerConfig, new: TrackerConfig, classes, P2=None, image_size=None) -> str | None:
    """Why ``new`` cannot replace ``old`` in a running tracker (``None``: it can). Raises ``ValueError`` when
    ``new`` is not a valid configuration for this tracker (the same checks as at start)."""
    from reidmot.online.pipeline import make_tracker
    from reidmot.tracking.multiclass import appearance_classes, uses_appearance

    fresh_new = make_tracker(new, classes, P2=P2, image_size=image_size)  # validates (e.g. P2 for projection)
    changed = [f for f in old.to_dict() if f != "name" and old.to_dict()[f] != new.to_dict().get(f)]
    fixed = [f for f in changed if f in _FIXED_AFTER_START]
    if fixed:
        return f"{', '.join(fixed)} is fixed once the first frame was tracked: restart the node to change it"
    if uses_appearance(old, classes) != uses_appearance(new, classes) or \
            appearance_classes(old, classes) != appearance_classes(new, classes):
        return ("this change turns the appearance branch on or off for a class: the running tracks have no "
                "appearance memory for it; restart the node to change it")
    if not _same_state(make_tracker(old, classes, P2=P2, image_size=image_size), fresh_new):
        return (f"{', '.join(changed) or 'this setting'} shapes what the tracker builds when it starts (e.g. its "
                "appearance memory): restart the node to change it")
    return None


def apply_config(tracker, config: TrackerConfig, classes) -> None:
    """Give a running tracker (built by ``make_tracker(config, classes, ...)``) new settings that :func:`refusal`
    accepted: each class's tracker gets ``config.for_class`` as it would at start."""
    from reidmot.tracking.multiclass import MultiClassTracker

    if isinstance(tracker, MultiClassTracker):
        tracker.config = config
        for c, t in tracker.trackers.items():
            t.config = config.for_class(c)
    else:
        tracker.config = config if classes is None else config.for_class(tuple(classes)[0])
