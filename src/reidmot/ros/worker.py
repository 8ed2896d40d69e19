"""Latest-frame processing for the ROS 2 node, pure Python: one worker thread, a bounded queue.

The executor's callback thread only decodes and synchronises messages, then :meth:`LatestFrameWorker.submit`\\ s
each ready frame. When the worker is still busy and ``depth`` frames already wait, the oldest waiting frame is
dropped (returned to the caller to be counted with its stamp), never queued: a node slower than its sensor
tracks the newest frame and the tracker predicts through the stamps it skipped (``Pipeline(frame_period=...)``).
"""

from __future__ import annotations

import threading
from collections import deque


class LatestFrameWorker:
    """Runs ``process(item)`` on its own (daemon) thread for submitted items, newest first-come.

    Args:
        process: called with each item on the worker thread; an exception it raises goes to ``on_error``.
        on_error: ``on_error(item, exc)``, also on the worker thread (the worker never dies of an item).
        depth: items that may wait while one is processed (1: only the latest).
    """

    def __init__(self, process, on_error, depth: int = 1, name: str = "reidmot-worker"):
        if depth < 1:
            raise ValueError(f"queue depth must be >= 1, got {depth}")
        self._process = process
        self._on_error = on_error
        self.depth = int(depth)
        self._queue: deque = deque()
        self._cv = threading.Condition()
        self._stop = False
        self.busy = False
        self.processed = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, item) -> list:
        """Queue ``item``; returns the older items it pushed out (dropped, oldest first)."""
        dropped = []
        with self._cv:
            if self._stop:
                return [item]
            while len(self._queue) >= self.depth:
                dropped.append(self._queue.popleft())
            self._queue.append(item)
            self._cv.notify()
        return dropped

    def pending(self) -> int:
        with self._cv:
            return len(self._queue) + (1 if self.busy else 0)

    def idle(self) -> bool:
        return self.pending() == 0

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                item = self._queue.popleft()
                self.busy = True
            try:
                self._process(item)
            except Exception as exc:  # noqa: BLE001  (counted and logged by on_error; the worker goes on)
                try:
                    self._on_error(item, exc)
                except Exception:  # noqa: BLE001
                    pass
            finally:
                with self._cv:
                    self.busy = False
                    self.processed += 1
                    self._cv.notify_all()

    def stop(self, timeout: float) -> tuple[bool, list]:
        """Stop taking items; wait up to ``timeout`` seconds for the item in progress. Returns (whether the thread
        ended, the items that were still waiting)."""
        with self._cv:
            self._stop = True
            left = list(self._queue)
            self._queue.clear()
            self._cv.notify_all()
        self._thread.join(timeout)
        return not self._thread.is_alive(), left

    def wait_idle(self, timeout: float) -> bool:
        """Block until nothing is queued or in progress (tests, end of a replay)."""
        with self._cv:
            return self._cv.wait_for(lambda: not self._queue and not self.busy, timeout)
