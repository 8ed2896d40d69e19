"""Approximate time synchronisation of the driving stream (LiDAR clouds or detections) with the camera and pose.

Each driving message at stamp ``s`` is paired with the image whose header stamp is nearest to ``s`` within
``slop``; it is released once an image stamped at or after ``s`` has arrived (images arrive in stamp order,
so no nearer one can follow), or when :meth:`FrameSync.pop` is called with ``flush=True`` (end of a bag; the
ROS node's timeout). A frame released without an image in the slop is tracked on geometry alone. Pure
Python: the bag replay and the rclpy node share it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


@dataclass
class SyncedFrame:
    stamp: int  # ns
    payload: object
    image: object | None
    image_stamp: int | None
    pose: object | None
    arrival: float = 0.0  # wall seconds (monotonic) when the driving message arrived


class FrameSync:
    def __init__(self, slop_ns: int = 50_000_000, keep: int = 64):
        self.slop = int(slop_ns)
        self.images: deque = deque(maxlen=keep)
        self.poses: deque = deque(maxlen=keep)
        self.pending: deque = deque()

    def add_image(self, stamp: int, image) -> None:
        """An image (``None``: one that arrived unusable; it still releases the frames waiting for its stamp)."""
        self.images.append((int(stamp), image))

    def reset(self) -> None:
        """Forget every image, pose and pending frame (time jumped back: a replay restarted)."""
        self.images.clear()
        self.poses.clear()
        self.pending.clear()

    def add_pose(self, stamp: int, pose) -> None:
        self.poses.append((int(stamp), pose))

    def add(self, stamp: int, payload, arrival: float = 0.0) -> None:
        """A driving message; ``arrival`` (wall seconds) lets :meth:`pop` give up waiting for its image."""
        self.pending.append((int(stamp), payload, float(arrival)))

    @staticmethod
    def _nearest(buf, s: int, slop: int):
        best = None
        for t, item in buf:
            d = abs(t - s)
            if d <= slop and (best is None or d < best[0]):
                best = (d, t, item)
        return (None, None) if best is None else (best[2], best[1])

    def pop(self, flush: bool = False, now: float | None = None, timeout: float | None = None) -> list[SyncedFrame]:
        """The pending frames whose image is decided, in arrival order; with ``now``/``timeout`` (wall seconds) a
        frame that waited ``timeout`` for its image is released without one."""
        out = []
        latest = self.images[-1][0] if self.images else None
        while self.pending:
            s, payload, arrival = self.pending[0]
            expired = now is not None and timeout is not None and now - arrival >= timeout
            if not (flush or expired) and (latest is None or latest < s):
                break
            self.pending.popleft()
            image, istamp = self._nearest(self.images, s, self.slop)
            pose, _ = self._nearest(self.poses, s, self.slop)
            out.append(SyncedFrame(s, payload, image, istamp, pose, arrival))
        return out
