"""The model half of the runtime on its own thread: windows in, poses out to the pose sinks at the output rate.

The I/O loop (source -> orientation -> aligner) must never wait for inference, so it hands every hop's window
to :class:`PoseWorker` and returns at once; onnxruntime releases the GIL while it runs, so the I/O thread keeps
reading meanwhile. When inference falls behind, the OLDEST waiting window is dropped (counted): the newest data
always wins and memory stays bounded; the streaming estimator bridges the gap with what the windows share.

Pacing: a hop's model pass finishes ``hop`` poses at once, but receivers (VRChat, VMC, a renderer) want one pose
per output frame, evenly spaced. So the worker releases ONE pose per aligned frame the I/O loop produces: the
first of a hop when its window is done, the others on the next frames' ticks (:meth:`PoseWorker.tick`). Every
pose therefore leaves a constant ``hop - 1 + lookahead`` frames after its own frame's data arrived, plus the
processing time, instead of in bursts; a new window flushes whatever of the previous hop is still waiting
(those poses are late, never dropped). Pacing follows the data, so it holds at any replay speed.

Start-up backlog: the first window (and the first after a gap longer than its history; with a periodic cold
start, the first two: the estimator's ``last_start_up``) finish up to W - lookahead frames at once, all but the
last hop already ~2 s old. They go to the ``record_sinks`` only (the BVH recording keeps every frame); the live
``sinks`` (OSC, VRChat, VMC) start at the first paced pose. Why: a live receiver gains nothing from 50 stale
poses in 60 ms, and sending them cost that hop 60 ms of OSC encoding (plus 15 ms of rotation solves), enough
to push its first window past the hop on a busy core (edge-run --bench: 4 poses late at every start). Any
other window that finishes more than a hop (after dropped windows) sends its older poses to every sink at once.

A time base's end (a device clock reset, :meth:`PoseWorker.end_time_base`): the old base's last window runs as a
final one in place of its windows still waiting (it holds their frames too), and its last poses are paced out by
the ticks of the new base's first frames while the new base's window refills (W frames, 2 s). Those still waiting
when the new base's first window runs (the worker was behind) are over 2 s old: they go to the ``record_sinks``
only, as a start-up backlog does. Sent live in one burst (8-40 ms a pose where the worker waits for the GIL after
each send), they lengthened the new base's first pass, a history restart, until the next window the worker could
take lay beyond its 55 frames of history: that one restarted too, and each restart sends all but a hop to the
recording only (the bridge-sim clock-jump test, worker behind at speed 2, lost its new base's live poses so). The
final window is dropped as any other, oldest first, when newer ones fill the queue: kept, it held the new base's
first windows back.

Latency, per pose (seconds, ``perf_counter``):

- ``processing_s``: read of the sample that released the pose (its hop's window, or its tick) -> last sink sent.
  For the first pose of a hop this holds the inference.
- ``end_to_end_s``: read of the sample that completed the pose's OWN frame -> last sink sent: the sample->OSC
  latency a receiver sees, = (hop - 1 + lookahead) frames of data delay + processing.

Liveness (:meth:`PoseWorker.health`): the I/O loop keeps reading even when this thread hangs (onnxruntime stuck,
a deadlock) or has died, so it asks, and edge.run pings the systemd watchdog only while the answer is good.
``pending_s`` is how long work (a window or a tick) has waited without the thread finishing any: it restarts at
every item finished and is 0 while the thread is idle with nothing queued (no data, a sensor gap, before the
first window), so a quiet stream never reads as a hang. A thread that ended on an error is ``dead``: logged
once, and :meth:`PoseWorker.submit` no longer waits for it or queues work for it.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from edge.pose import PoseFrame
from edge.pose_filter import PoseStage
from edge.pose_stream import StreamingPoseEstimator
from edge.window import InsoleWindow

log = logging.getLogger(__name__)

PoseSinkFn = Callable[[PoseFrame, float], None]
PreparePosesFn = Callable[[list[PoseFrame]], None]
CorrectPosesFn = Callable[[list[PoseFrame], list[float | None]], list[PoseFrame]]  # (poses, own-frame read s)

_FRAME_TIMES_KEPT = 512  # (frame time, read time) pairs remembered for end_to_end_s: > window + queue


@dataclass(frozen=True)
class PoseWorkerHealth:
    """Liveness of the model thread (module doc): ``pending_s``, seconds (worker clock) that work has waited
    with none finished, 0.0 while idle; ``dead``: the thread ended on an error, ``error`` says which."""

    pending_s: float = 0.0
    dead: bool = False
    error: str = ""


@dataclass
class PoseWorkerStats:
    """Counters and latency samples (seconds) of the model thread."""

    windows_in: int = 0
    windows_dropped: int = 0
    poses_out: int = 0
    poses_late: int = 0  # released by a newer window instead of their tick (inference or ticks fell behind)
    poses_backlog: int = 0  # to the record sinks only: a (re)start's backlog, a time base's stale end (module doc)
    errors: int = 0
    paced_first_s: float = 0.0  # perf_counter of the first paced (measured) pose sent
    paced_last_s: float = 0.0  # ... and of the newest
    paced_poses: int = 0  # poses sent at the output rate (after the start-up burst)
    inference_s: list[float] = field(default_factory=list)  # estimator.update per hop
    sinks_s: list[float] = field(default_factory=list)  # every sink, per pose
    processing_s: list[float] = field(
        default_factory=list
    )  # releasing sample read -> last sink sent, per pose
    end_to_end_s: list[float] = field(
        default_factory=list
    )  # own frame's sample read -> last sink sent, per pose
    end_to_end_count: int = 0  # end_to_end_s samples ever taken (the list keeps the newest: trim())

    @property
    def paced_rate_hz(self) -> float:
        """Poses per second sent at the output rate (the start-up burst and the close flush excluded)."""
        span = self.paced_last_s - self.paced_first_s
        return (self.paced_poses - 1) / span if self.paced_poses > 1 and span > 0 else 0.0

    def trim(self, keep: int = 20000) -> None:
        """Bound memory on long runs: keep the newest ``keep`` samples of each latency list."""
        for name in ("inference_s", "sinks_s", "processing_s", "end_to_end_s"):
            values = getattr(self, name)
            if len(values) > keep:
                del values[: len(values) - keep]


class PoseWorker:
    """Runs ``estimator`` on submitted windows; each hop's poses go through ``correct`` (optional), ``finish``
    (the output chain, :class:`edge.pose_filter.PoseFinish`: smoothing and foot lock) and ``prepare`` (the live
    sinks' batched rotation solve, on the poses they will get) and then, paced by :meth:`tick`, to ``sinks``
    (live) and ``record_sinks`` (every pose, the start-up backlog included; module doc)."""

    def __init__(
        self,
        estimator: StreamingPoseEstimator,
        finish: PoseStage,
        sinks: Sequence[PoseSinkFn],
        queue_size: int = 2,
        threaded: bool = True,
        prepare: PreparePosesFn | None = None,
        correct: CorrectPosesFn | None = None,
        record_sinks: Sequence[PoseSinkFn] = (),
        lossless: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.estimator = estimator
        self.finish = finish
        self.sinks = list(sinks)
        self.record_sinks = list(record_sinks)
        self.prepare = prepare
        self.correct = correct  # e.g. the pelvis-IMU heading (edge/pelvis_heading.py), before foot lock
        self.stats = PoseWorkerStats()
        self._queue_size = queue_size
        self._lossless = lossless  # a full queue makes submit() wait instead of dropping the oldest window
        self._windows: deque[tuple[InsoleWindow, float, bool]] = deque()  # waiting (window, read, final), oldest first
        self._ticks: deque[float] = deque(
            maxlen=4 * max(estimator.hop_frames, 1)
        )  # read times of frame ticks
        self._frame_read_s: deque[tuple[float, float]] = deque(maxlen=_FRAME_TIMES_KEPT)  # (frame t_s, read)
        self._pending: deque[PoseFrame] = deque()  # poses finished by the model, waiting for their tick
        self._pending_ended = False  # _pending holds a final window's poses: a time base's end, if windows follow
        self._cv = threading.Condition()
        self._closing = False
        self._clock = clock  # seconds, monotonic: what health() measures pending work with
        self._waiting_since_s: float | None = None  # clock time since work waits with none finished; None: idle
        self._failure = ""  # why the thread died ('' while it runs)
        self._threaded = threaded
        self._thread: threading.Thread | None = None
        if threaded:
            self._thread = threading.Thread(target=self._loop, name="pose-worker", daemon=True)
            self._thread.start()

    def submit(self, window: InsoleWindow, sample_read_s: float, final: bool = False) -> None:
        """Hand over one hop's window (``sample_read_s``: perf_counter when its newest sample was read).
        ``final``: the stream's last window (the source ended), or a time base's (a device clock reset: edge.run
        hands it over before the new base's first frame): its poses up to its last frame are made
        (``StreamingPoseEstimator.finish``) and wait for the following frames' ticks, one per frame as any pose
        (those left when the next window runs go to the record sinks only; module doc); at the stream's end
        :meth:`close` sends them, unpaced, to every sink. A stream or time base that ended before its first full
        window hands over the frames it has: all its poses leave that way."""
        self.stats.windows_in += 1
        self._note_frame(float(window.t_s[-1]), sample_read_s)
        if not self._threaded:
            self._process_window(window, sample_read_s, final)
            return
        with self._cv:
            if self._lossless:  # offline: the source waits for the model (edge.run: a replay at --speed 0)
                self._cv.wait_for(lambda: len(self._windows) < self._queue_size or self._dead())
            if self._dead():  # nobody will run it (logged when the thread died; edge.run reports it)
                self.stats.windows_dropped += 1
                return
            self._windows.append((window, sample_read_s, final))
            while len(self._windows) > self._queue_size:
                self._windows.popleft()
                self.stats.windows_dropped += 1
            self._work_waits()
            self._cv.notify()

    def end_time_base(self, window: InsoleWindow, sample_read_s: float) -> None:
        """A device clock reset: ``window`` is the old time base's last (edge.run hands it over before the new
        base's first frame). It is submitted as ``final`` in place of the old base's windows still waiting: it
        holds their frames too (at most ``queue_size`` hops back, within its W), so the reset costs one model
        pass, never one for each waiting window, when the new base's windows are about to come (module doc)."""
        if self._threaded:
            with self._cv:
                self.stats.windows_dropped += len(self._windows)
                self._windows.clear()
        self.submit(window, sample_read_s, final=True)

    def tick(self, frame_t_s: float, sample_read_s: float) -> None:
        """One aligned frame (device time ``frame_t_s``) that completed no hop: release the next waiting pose."""
        self._note_frame(frame_t_s, sample_read_s)
        if not self._threaded:
            self._release(sample_read_s, 1)
            return
        with self._cv:
            if self._dead():
                return
            self._ticks.append(sample_read_s)
            self._work_waits()
            self._cv.notify()

    def _note_frame(self, frame_t_s: float, sample_read_s: float) -> None:
        self._frame_read_s.append((frame_t_s, sample_read_s))  # deque.append is atomic: no lock needed

    def health(self) -> PoseWorkerHealth:
        """The thread's liveness now (module doc). Reads without the lock: the caller (the I/O loop) must never
        wait on a worker that may be hung. An unthreaded worker runs on the caller's thread: always healthy."""
        if self._thread is None:
            return PoseWorkerHealth()
        since = self._waiting_since_s  # one attribute read: atomic
        pending_s = 0.0 if since is None else max(self._clock() - since, 0.0)
        dead = self._dead()
        error = self._failure or ("the thread ended" if dead else "")
        return PoseWorkerHealth(pending_s=pending_s, dead=dead, error=error)

    def _dead(self) -> bool:
        """The thread is gone while it should run: it died on an error (not stopped by close())."""
        thread = self._thread
        return bool(self._failure) or (thread is not None and not thread.is_alive() and not self._closing)

    def _work_waits(self) -> None:
        """Work was queued (under the lock): a wait starts now unless one is already running."""
        if self._waiting_since_s is None:
            self._waiting_since_s = self._clock()

    def _loop(self) -> None:
        """The thread: serve until close(); anything escaping that (a BaseException from a sink, a bug outside
        the per-window guard) is logged once and marks the worker dead instead of ending it silently."""
        try:
            self._serve()
        except BaseException as e:  # the thread ends either way (SystemExit: silently): say so, and why
            failure = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
            log.exception("pose worker thread died, no more poses: %s", failure)
            self._failure = failure  # after the log: who sees the worker dead finds it in the log already
        finally:
            with self._cv:
                self._cv.notify_all()  # a lossless submit() waiting for room must not wait for a dead thread

    def _serve(self) -> None:
        while True:
            with self._cv:
                while not (self._windows or self._ticks or self._closing):
                    self._cv.wait()
                if self._windows:
                    item: tuple[InsoleWindow, float, bool] | float | None = self._windows.popleft()
                    self._cv.notify_all()  # a lossless submit() waits for this room
                elif self._ticks:
                    item = self._ticks.popleft()
                else:
                    item = None
            if item is None:
                self._release(
                    time.perf_counter(), len(self._pending), measure=False
                )  # closing: send the rest
                return
            if isinstance(item, tuple):
                self._process_window(*item)
            else:
                self._release(item, 1)
            with self._cv:  # progress: the next wait (if work is queued) starts now
                self._waiting_since_s = self._clock() if self._windows or self._ticks else None

    def _process_window(self, window: InsoleWindow, sample_read_s: float, final: bool = False) -> None:
        try:
            if self._pending and not final and self._pending_ended:  # a time base's last, left: stale (module doc)
                self.stats.poses_backlog += len(self._pending)
                self._send(list(self._pending), self.record_sinks)
                self._pending.clear()
            elif self._pending and not final:  # the previous hop's poses are late: send them now, in order
                self.stats.poses_late += len(self._pending)
                self._release(sample_read_s, len(self._pending))
            self._pending_ended = final  # a final followed by a window ended a time base, not the stream
            a = time.perf_counter()
            poses = self.estimator.finish(window) if final else self.estimator.update(window)
            self.stats.inference_s.append(time.perf_counter() - a)
            if self.correct is not None and poses:
                poses = self.correct(poses, [self._frame_read(p.t_s) for p in poses])
            locked = [self.finish.update(pose) for pose in poses]
            # More than a hop of poses at once have no earlier output to pace against: all but the last hop go
            # now, kept out of the latency figures, and the output settles into one pose per frame. After a
            # (re)start they are the backlog: recorded only (module doc).
            if final:  # the stream's end (close() sends these) or a time base's (the next frames' ticks do)
                if self.prepare is not None and locked:
                    self.prepare(locked)
                self._pending.extend(locked)
                return
            burst = max(len(locked) - self.estimator.hop_frames, 0)
            if burst and self.estimator.last_start_up:
                self._send(locked[:burst], self.record_sinks)
                self.stats.poses_backlog += burst
                locked, burst = locked[burst:], 0
            if self.prepare is not None and locked:
                self.prepare(locked)
            self._pending.extend(locked)
            if burst:
                self._release(sample_read_s, burst, measure=False)
            self._release(sample_read_s, 1)
        except Exception:  # noqa: BLE001 - a model or sink bug must not kill the live output thread
            self._count_error()

    def _release(self, sample_read_s: float, count: int, measure: bool = True) -> None:
        """Send up to ``count`` waiting poses; latencies (if ``measure``) are measured from ``sample_read_s``."""
        for _ in range(min(count, len(self._pending))):
            pose = self._pending.popleft()
            c = time.perf_counter()
            if not self._send([pose], self.sinks + self.record_sinks):
                continue
            done = time.perf_counter()
            if not measure:
                continue
            if self.stats.paced_poses == 0:
                self.stats.paced_first_s = done
            self.stats.paced_last_s = done
            self.stats.paced_poses += 1
            self.stats.sinks_s.append(done - c)
            self.stats.processing_s.append(done - sample_read_s)
            own = self._frame_read(pose.t_s)
            if own is not None:
                self.stats.end_to_end_s.append(done - own)
                self.stats.end_to_end_count += 1
        self.stats.trim()

    def _send(self, poses: Sequence[PoseFrame], sinks: Sequence[PoseSinkFn]) -> bool:
        """Each pose to every sink, in order (counted in poses_out); False when a sink failed on the last."""
        ok = True
        for pose in poses:
            ok = True
            now = time.time()
            for sink in sinks:
                try:
                    sink(pose, now)
                except Exception:  # noqa: BLE001 - one failing sink must not stop the others or the thread
                    self._count_error()
                    ok = False
            self.stats.poses_out += 1
        return ok

    def _frame_read(self, frame_t_s: float) -> float | None:
        """Read time of the sample that completed the aligned frame at device time ``frame_t_s``, if known."""
        tol_s = 0.25 / self.estimator.rate_hz
        for t_s, read_s in reversed(list(self._frame_read_s)):  # a snapshot: the I/O thread appends meanwhile
            if abs(t_s - frame_t_s) < tol_s:
                return read_s
            if t_s < frame_t_s - tol_s:
                return None
        return None

    def _count_error(self) -> None:
        self.stats.errors += 1
        if self.stats.errors in (1, 10, 100):
            log.exception("pose worker error (%d so far)", self.stats.errors)

    def close(self, timeout_s: float = 30.0) -> None:
        """Finish the waiting windows, send every pose they made, then stop the thread.

        At most ``queue_size`` windows wait (tens of ms of work); a thread that still does not end in
        ``timeout_s`` (a machine overloaded by something else) is logged. It is a daemon, but an interpreter
        exiting under a running onnxruntime call can abort, so the join is worth the wait.
        """
        if self._thread is not None:
            with self._cv:
                self._closing = True
                self._cv.notify()
            self._thread.join(timeout=timeout_s)
            if self._thread.is_alive():
                log.error("pose worker did not stop within %.0f s", timeout_s)
            self._thread = None
        else:
            self._release(time.perf_counter(), len(self._pending), measure=False)
        self.estimator.close()  # its mirror-pass thread
