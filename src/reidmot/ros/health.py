"""Health bookkeeping of the ROS 2 node, pure Python (no rclpy): counted conditions with throttled logging,
input rates, rolling latency percentiles, and the ``diagnostic_msgs/DiagnosticArray`` built from them.

A *condition* is one kind of trouble (``image: encoding 16UC1 is not supported``, ``frames dropped: worker
busy``): every occurrence is counted; the first is logged at once and later ones at most once per
``throttle_s`` with the count since the last line, so a stream of bad messages gives a few log lines, not one
per message, and nothing is lost from the counts.
"""

from __future__ import annotations

import re
import threading
import time
from collections import defaultdict, deque

import numpy as np

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels (bytes 0, 1, 2)


def condition_key(text: str) -> str:
    """The condition a message describes: its text with numbers replaced, so ``step 3000`` and ``step 3100``
    are one condition."""
    return re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", str(text))


class ConditionLog:
    """Counts conditions and logs each one the first time, then at most once per ``throttle_s`` seconds."""

    def __init__(self, log, throttle_s: float = 10.0, clock=time.monotonic):
        self._log = log  # callable(str)
        self.throttle_s = float(throttle_s)
        self._clock = clock
        self.counts: dict[str, int] = defaultdict(int)
        self._last: dict[str, float] = {}
        self._unlogged: dict[str, int] = defaultdict(int)
        self._lock = threading.Lock()

    def report(self, key: str, message: str, n: int = 1) -> bool:
        """Count ``n`` occurrences of condition ``key``; log ``message`` unless throttled. Returns whether it
        logged."""
        with self._lock:
            self.counts[key] += n
            now = self._clock()
            last = self._last.get(key)
            if last is not None and now - last < self.throttle_s:
                self._unlogged[key] += n
                return False
            more = self._unlogged.pop(key, 0)
            self._last[key] = now
            total = self.counts[key]
        suffix = "" if total == n else f" [{total} times so far, {more} since the last report]"
        self._log(message + suffix)
        return True


class RateMeter:
    """Messages per second over the last ``window_s`` seconds (arrival times on the monotonic clock)."""

    def __init__(self, window_s: float = 5.0, clock=time.monotonic):
        self.window_s = float(window_s)
        self._clock = clock
        self._t: deque = deque()
        self.total = 0
        self.last: float | None = None

    def tick(self) -> None:
        now = self._clock()
        self._t.append(now)
        self.total += 1
        self.last = now
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self._t and now - self._t[0] > self.window_s:
            self._t.popleft()

    def rate(self) -> float:
        now = self._clock()
        self._trim(now)
        return len(self._t) / self.window_s

    def silent_for(self) -> float | None:
        """Seconds since the last message (``None``: none yet)."""
        return None if self.last is None else self._clock() - self.last


class LatencyStats:
    """Rolling p50/p95 of the last ``keep`` samples per key (milliseconds)."""

    def __init__(self, keep: int = 300):
        self._v: dict[str, deque] = defaultdict(lambda: deque(maxlen=keep))
        self._lock = threading.Lock()

    def add(self, key: str, ms: float) -> None:
        with self._lock:
            self._v[key].append(float(ms))

    def percentiles(self) -> dict[str, tuple[float, float]]:
        with self._lock:
            items = {k: np.asarray(v) for k, v in self._v.items() if v}
        return {k: (float(np.percentile(v, 50)), float(np.percentile(v, 95))) for k, v in items.items()}


def diagnostic_array(stamp_ns: int, name: str, hardware_id: str, level: int, message: str, values: dict):
    """A ``diagnostic_msgs/DiagnosticArray`` (rosbags message) with one status of ``values`` (strings)."""
    from reidmot.ros.messages import header, make

    kv = [make("diagnostic_msgs/msg/KeyValue", key=str(k), value=str(v)) for k, v in values.items()]
    status = make("diagnostic_msgs/msg/DiagnosticStatus", level=int(level), name=name, message=message,
                  hardware_id=hardware_id, values=kv)
    return make("diagnostic_msgs/msg/DiagnosticArray", header=header(stamp_ns, ""), status=[status])
