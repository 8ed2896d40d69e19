"""Tracks → ``visualization_msgs/MarkerArray`` (RViz, Foxglove): a box, an ID label and a velocity arrow per
track, in the rectified camera frame; markers of tracks that are no longer reported are deleted.

Colours are a function of the track ID alone (golden-ratio hues), so an ID keeps its colour across frames,
runs and viewers.
"""

from __future__ import annotations

import colorsys

import numpy as np

from reidmot.ros.messages import MARKER_ARRAY, header, make

NAMESPACES = ("box", "label", "velocity")
_CUBE, _ARROW, _TEXT = 1, 0, 9
_ADD, _DELETE = 0, 2


def track_colour(track_id: int) -> tuple[float, float, float]:
    """RGB in [0, 1], the same for the same ID everywhere."""
    hue = (int(track_id) * 0.618033988749895) % 1.0
    return colorsys.hsv_to_rgb(hue, 0.75, 0.95)


def _colour(rgb, a=0.6):
    return make("std_msgs/msg/ColorRGBA", r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=float(a))


def _point(p):
    return make("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _pose(centre, ry: float):
    # KITTI yaw is about the camera y axis
    q = make("geometry_msgs/msg/Quaternion", x=0.0, y=float(np.sin(ry / 2)), z=0.0, w=float(np.cos(ry / 2)))
    return make("geometry_msgs/msg/Pose", position=_point(centre), orientation=q)


class MarkerBuilder:
    """Keeps the IDs shown in the previous frame, to delete the markers of tracks that died.

    Args:
        frame_id: frame of the boxes (``camera_rect``: KITTI rectified camera frame).
        frame_rate: frames per second, to draw velocity arrows in metres per second (1 s ahead).
    """

    def __init__(self, frame_id: str = "camera_rect", frame_rate: float = 10.0):
        self.frame_id = frame_id
        self.frame_rate = frame_rate
        self.shown: set[int] = set()

    def build(self, tracks, stamp: int):
        hdr = header(stamp, self.frame_id)
        markers = []
        now = set()
        for t in tracks:
            tid = int(t.track_id)
            now.add(tid)
            x, y, z, ry, l, w, h = (float(v) for v in t.box)
            centre = np.array([x, y - h / 2, z])  # (x, y, z) is the bottom centre, y points down
            rgb = track_colour(tid)
            alpha = 0.7 if t.time_since_update == 0 else 0.3
            markers.append(make("visualization_msgs/msg/Marker", header=hdr, ns="box", id=tid, type=_CUBE,
                                action=_ADD, pose=_pose(centre, ry), color=_colour(rgb, alpha),
                                scale=make("geometry_msgs/msg/Vector3", x=l, y=h, z=w)))
            top = centre - np.array([0.0, h / 2 + 0.3, 0.0])
            markers.append(make("visualization_msgs/msg/Marker", header=hdr, ns="label", id=tid, type=_TEXT,
                                action=_ADD, pose=_pose(top, 0.0), color=_colour(rgb, 1.0), text=f"{tid}",
                                scale=make("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.5)))
            v = np.asarray(t.velocity, dtype=np.float64) * self.frame_rate
            markers.append(make("visualization_msgs/msg/Marker", header=hdr, ns="velocity", id=tid, type=_ARROW,
                                action=_ADD, pose=_pose((0, 0, 0), 0.0), color=_colour(rgb, 1.0),
                                points=[_point(centre), _point(centre + v)],
                                scale=make("geometry_msgs/msg/Vector3", x=0.08, y=0.16, z=0.2)))
        for tid in sorted(self.shown - now):
            for ns in NAMESPACES:
                markers.append(make("visualization_msgs/msg/Marker", header=hdr, ns=ns, id=tid, action=_DELETE))
        self.shown = now
        return make(MARKER_ARRAY, markers=markers)
