"""The model half of the runtime on its own thread: windows in, poses out to the pose sinks.

The I/O loop (source -> orientation -> aligner) must never wait for inference, so it hands every hop's window
to :class:`PoseWorker` through a bounded queue and returns at once. When inference falls behind, the OLDEST
queued window is dropped (counted): the newest data always wins and memory stays bounded; the streaming
estimator bridges the gap with what the windows share. onnxruntime releases the GIL while it runs, so the
I/O thread keeps reading meanwhile.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from edge.foot_lock import FootLock
from edge.pose import PoseFrame
from edge.pose_stream import StreamingPoseEstimator
from edge.window import InsoleWindow

log = logging.getLogger(__name__)

PoseSinkFn = Callable[[PoseFrame, float], None]


@dataclass
class PoseWorkerStats:
    """Counters and latency samples (seconds) of the model thread."""

    windows_in: int = 0
    windows_dropped: int = 0
    poses_out: int = 0
    errors: int = 0
    inference_s: list[float] = field(default_factory=list)  # estimator.update per hop
    sinks_s: list[float] = field(default_factory=list)  # foot lock + every sink, per pose
    end_to_end_s: list[float] = field(default_factory=list)  # newest sample read -> last sink sent, per hop
    # (hops after the first: the first window emits W - lookahead poses at once, a one-off start-up burst)

    def trim(self, keep: int = 20000) -> None:
        """Bound memory on long runs: keep the newest ``keep`` samples of each latency list."""
        for name in ("inference_s", "sinks_s", "end_to_end_s"):
            values = getattr(self, name)
            if len(values) > keep:
                del values[: len(values) - keep]


class PoseWorker:
    """Runs ``estimator`` on submitted windows and sends each pose through foot lock to ``sinks``."""

    def __init__(
        self,
        estimator: StreamingPoseEstimator,
        foot_lock: FootLock,
        sinks: Sequence[PoseSinkFn],
        queue_size: int = 2,
        threaded: bool = True,
    ) -> None:
        self.estimator = estimator
        self.foot_lock = foot_lock
        self.sinks = list(sinks)
        self.stats = PoseWorkerStats()
        self._queue: queue.Queue[tuple[InsoleWindow, float] | None] = queue.Queue(maxsize=queue_size)
        self._threaded = threaded
        self._thread: threading.Thread | None = None
        if threaded:
            self._thread = threading.Thread(target=self._loop, name="pose-worker", daemon=True)
            self._thread.start()

    def submit(self, window: InsoleWindow, sample_read_s: float) -> None:
        """Hand over one hop's window (``sample_read_s``: perf_counter when its newest sample was read)."""
        self.stats.windows_in += 1
        if not self._threaded:
            self._process(window, sample_read_s)
            return
        while True:
            try:
                self._queue.put_nowait((window, sample_read_s))
                return
            except queue.Full:
                try:
                    self._queue.get_nowait()
                    self.stats.windows_dropped += 1
                except queue.Empty:
                    pass

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            self._process(*item)

    def _process(self, window: InsoleWindow, sample_read_s: float) -> None:
        try:
            a = time.perf_counter()
            poses = self.estimator.update(window)
            b = time.perf_counter()
            for pose in poses:
                c = time.perf_counter()
                locked = self.foot_lock.update(pose)
                now = time.time()
                for sink in self.sinks:
                    sink(locked, now)
                self.stats.sinks_s.append(time.perf_counter() - c)
            self.stats.inference_s.append(b - a)
            if 0 < len(poses) <= self.estimator.hop_frames:  # the first window's start-up burst is not latency
                self.stats.end_to_end_s.append(time.perf_counter() - sample_read_s)
            self.stats.poses_out += len(poses)
            self.stats.trim()
        except Exception:  # a sink or model bug must not kill the live output thread: count and go on
            self.stats.errors += 1
            if self.stats.errors in (1, 10, 100):
                log.exception("pose worker error (%d so far)", self.stats.errors)

    def close(self, timeout_s: float = 10.0) -> None:
        """Finish the queued windows, then stop the thread."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=timeout_s)
            self._thread = None
