"""Tracks → ``visualization_msgs/MarkerArray`` (RViz, Foxglove): a box, an ID label and a velocity arrow per
track, in the rectified camera frame or an output frame given by a fixed transform; markers of tracks that are
no longer reported are deleted, every marker expires after ``lifetime`` seconds (a viewer clears what a stopped
node left), and :meth:`MarkerBuilder.delete_all` clears every marker (the node sends it on start and stop).

Colours are a function of the track ID alone (golden-ratio hues), so an ID keeps its colour across frames,
runs and viewers.
"""

from __future__ import annotations

import colorsys
import dataclasses

import numpy as np

from reidmot.ros.messages import MARKER_ARRAY, header, make

NAMESPACES = ("box", "label", "velocity")
_CUBE, _ARROW, _TEXT = 1, 0, 9
_ADD, _DELETE, _DELETEALL = 0, 2, 3


def track_colour(track_id: int) -> tuple[float, float, float]:
    """RGB in [0, 1], the same for the same ID everywhere."""
    hue = (int(track_id) * 0.618033988749895) % 1.0
    return colorsys.hsv_to_rgb(hue, 0.75, 0.95)


_TEMPLATES: dict = {}


def _fast(typename: str, **fields):
    """``make(typename, **fields)`` from a cached all-default message (a frame has ~75 markers: building every
    default sub-message each time cost 10–20 ms per frame under load). Unset fields share the template's
    defaults, which are never modified."""
    tpl = _TEMPLATES.get(typename)
    if tpl is None:
        tpl = _TEMPLATES[typename] = make(typename)
    return dataclasses.replace(tpl, **fields)


def _colour(rgb, a=0.6):
    return _fast("std_msgs/msg/ColorRGBA", r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=float(a))


def _point(p):
    return _fast("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _pose(centre, q):
    q = _fast("geometry_msgs/msg/Quaternion", x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))
    return _fast("geometry_msgs/msg/Pose", position=_point(centre), orientation=q)


_IDENTITY_Q = (0.0, 0.0, 0.0, 1.0)


class MarkerBuilder:
    """Keeps the IDs shown in the previous frame, to delete the markers of tracks that died.

    Args:
        frame_id: frame of the markers (``camera_rect``: KITTI rectified camera frame, or the output frame).
        frame_rate: frames per second, to draw velocity arrows in metres per second (1 s ahead).
        transform: ``(3, 4)`` ``frame_id`` ← camera frame (``None``: the markers are in the camera frame).
        lifetime: seconds after which a viewer drops a marker that was not refreshed (0: never).
    """

    def __init__(self, frame_id: str = "camera_rect", frame_rate: float = 10.0, transform=None, lifetime: float = 0.0):
        self.frame_id = frame_id
        self.frame_rate = frame_rate
        self.transform = None if transform is None else np.asarray(transform, dtype=np.float64).reshape(3, 4)
        self.lifetime = float(lifetime)
        self.shown: set[int] = set()

    def _lifetime(self):
        sec = int(self.lifetime)
        return make("builtin_interfaces/msg/Duration", sec=sec, nanosec=int(round((self.lifetime - sec) * 1e9)))

    def delete_all(self, stamp: int):
        """One DELETEALL marker: the viewer forgets every marker of this publisher (start, stop, tracker reset)."""
        self.shown = set()
        return make(MARKER_ARRAY, markers=[make("visualization_msgs/msg/Marker", header=header(stamp, self.frame_id),
                                                action=_DELETEALL)])

    def build(self, tracks, stamp: int):
        from reidmot.ros.messages import box_pose

        hdr = header(stamp, self.frame_id)
        life = self._lifetime()
        rot = np.eye(3) if self.transform is None else self.transform[:, :3]
        up = rot @ np.array([0.0, -1.0, 0.0])  # the camera's "up" (y points down) in the marker frame
        markers = []
        now = set()
        for t in tracks:
            tid = int(t.track_id)
            now.add(tid)
            _, _, _, _, l, w, h = (float(v) for v in t.box)
            _, centre, q = box_pose(t.box, self.transform)
            rgb = track_colour(tid)
            alpha = 0.7 if t.time_since_update == 0 else 0.3
            markers.append(_fast("visualization_msgs/msg/Marker", header=hdr, ns="box", id=tid, type=_CUBE,
                                action=_ADD, pose=_pose(centre, q), color=_colour(rgb, alpha), lifetime=life,
                                scale=_fast("geometry_msgs/msg/Vector3", x=l, y=h, z=w)))
            top = centre + up * (h / 2 + 0.3)
            markers.append(_fast("visualization_msgs/msg/Marker", header=hdr, ns="label", id=tid, type=_TEXT,
                                action=_ADD, pose=_pose(top, _IDENTITY_Q), color=_colour(rgb, 1.0), text=f"{tid}",
                                lifetime=life, scale=_fast("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.5)))
            v = rot @ (np.asarray(t.velocity, dtype=np.float64) * self.frame_rate)
            markers.append(_fast("visualization_msgs/msg/Marker", header=hdr, ns="velocity", id=tid, type=_ARROW,
                                action=_ADD, pose=_pose((0, 0, 0), _IDENTITY_Q), color=_colour(rgb, 1.0),
                                points=[_point(centre), _point(centre + v)], lifetime=life,
                                scale=_fast("geometry_msgs/msg/Vector3", x=0.08, y=0.16, z=0.2)))
        for tid in sorted(self.shown - now):
            for ns in NAMESPACES:
                markers.append(_fast("visualization_msgs/msg/Marker", header=hdr, ns=ns, id=tid, action=_DELETE))
        self.shown = now
        return make(MARKER_ARRAY, markers=markers)
