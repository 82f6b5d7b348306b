"""PoseWorker: poses paced one per aligned frame, late poses flushed in order, latency bookkeeping, a
failing sink that never stops the output thread, and the liveness edge.run gates the systemd watchdog on."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
import pytest

from edge.config import FootLockConfig
from edge.foot_lock import FootLock
from edge.pose import PoseFrame
from edge.pose_worker import PoseWorker, PoseWorkerHealth
from edge.window import FOOT_VECTOR_SIZE, InsoleWindow

RATE_HZ, HOP, W, LOOKAHEAD = 30.0, 5, 20, 3


class FakeEstimator:
    """StreamingPoseEstimator's shape: each window emits its frames newer than the last emitted, up to W-1-L."""

    hop_frames, rate_hz, lookahead_frames = HOP, RATE_HZ, LOOKAHEAD

    def __init__(self) -> None:
        self.last_t_s = -np.inf
        self.closed = False
        self.last_start_up = False

    def close(self) -> None:  # the estimator's mirror-pass thread
        self.closed = True

    def finish(self, window: InsoleWindow) -> list[PoseFrame]:  # the stream's end: up to W-1
        return self.update(window, lookahead=0)

    def update(self, window: InsoleWindow, lookahead: int = LOOKAHEAD) -> list[PoseFrame]:
        self.last_start_up = bool(window.t_s[0] > self.last_t_s + 1e-6)  # no emitted frame in it: no history
        ts = [t for t in window.t_s[: W - lookahead] if t > self.last_t_s + 1e-6]
        if ts:
            self.last_t_s = ts[-1]
        return [PoseFrame(round(t * RATE_HZ), float(t), np.zeros((22, 3), np.float32), np.zeros(3, np.float32),
                          np.zeros(2, bool)) for t in ts]  # fmt: skip


def window_ending_at(frame: int) -> InsoleWindow:
    t_s = (np.arange(frame - W + 1, frame + 1) / RATE_HZ).astype(np.float64)
    return InsoleWindow(t_s, np.zeros((W, 2, FOOT_VECTOR_SIZE), np.float32), np.zeros((W, 2), bool))


class Recorder:
    def __init__(self) -> None:
        self.sent: list[tuple[int, float]] = []  # (pose index, perf_counter at send)

    def __call__(self, pose: PoseFrame, _now: float) -> None:
        self.sent.append((pose.index, time.perf_counter()))


def drive(worker: PoseWorker, frames: range) -> None:
    """What edge.run does: every HOP-th frame submits the window, every other frame ticks."""
    for f in frames:
        if (f + 1) >= W and (f + 1 - W) % HOP == 0:
            worker.submit(window_ending_at(f), time.perf_counter())
        else:
            worker.tick(f / RATE_HZ, time.perf_counter())


def test_one_pose_leaves_per_frame_after_the_start_up_backlog() -> None:
    live, record = Recorder(), Recorder()
    worker = PoseWorker(FakeEstimator(), FootLock(FootLockConfig(enabled=False)), [live], threaded=False,
                        record_sinks=[record])  # fmt: skip
    drive(worker, range(W))  # first window at frame W-1 emits W-L poses: all but the last hop are the backlog
    backlog = W - LOOKAHEAD - HOP
    assert len(record.sent) == backlog + 1 and worker.stats.poses_backlog == backlog
    assert [i for i, _ in live.sent] == [backlog]  # live sinks start at the first paced pose
    before = len(live.sent)
    for f in range(W, W + 3 * HOP):
        drive(worker, range(f, f + 1))
        assert len(live.sent) == before + (f - W + 1), f"frame {f}: exactly one pose per frame"
    assert [i for i, _ in record.sent] == list(range(W + 3 * HOP - (HOP - 1 + LOOKAHEAD)))  # every frame, in order
    assert [i for i, _ in live.sent] == [i for i, _ in record.sent][backlog:]
    assert worker.stats.poses_late == 0 and worker.stats.errors == 0
    assert worker.stats.poses_out == len(record.sent)
    # Pose f leaves at frame f + HOP - 1 + L: the data delay is constant.
    assert live.sent[-1][0] == W + 3 * HOP - 1 - (HOP - 1 + LOOKAHEAD)


def test_a_gap_longer_than_the_history_backlogs_again() -> None:
    live, record = Recorder(), Recorder()
    worker = PoseWorker(FakeEstimator(), FootLock(FootLockConfig(enabled=False)), [live], threaded=False,
                        record_sinks=[record])  # fmt: skip
    drive(worker, range(W + HOP))
    drive(worker, range(3 * W, 4 * W))  # 2 W frames later: the window shares nothing with the last one
    assert worker.stats.poses_backlog == 2 * (W - LOOKAHEAD - HOP)
    assert len(live.sent) == len(record.sent) - worker.stats.poses_backlog


def test_a_new_window_flushes_the_poses_still_waiting_in_order_and_counts_them_late() -> None:
    rec = Recorder()
    worker = PoseWorker(FakeEstimator(), FootLock(FootLockConfig(enabled=False)), [rec], threaded=False)
    drive(worker, range(W))
    worker.submit(window_ending_at(W - 1 + HOP), time.perf_counter())  # the hop's ticks never came
    assert worker.stats.poses_late == HOP - 1
    indices = [i for i, _ in rec.sent]
    assert indices == list(range(indices[0], indices[0] + len(indices)))
    worker.close()
    assert worker.stats.poses_out == len(rec.sent) + worker.stats.poses_backlog == W - LOOKAHEAD + HOP


@pytest.mark.parametrize("threaded", [False, True])
@pytest.mark.parametrize("extra", [0, 2])  # the stream ends on a hop's last frame / 2 frames into a hop
def test_the_final_window_sends_every_frame_to_the_end_in_order_none_late(threaded: bool, extra: int) -> None:
    live, record = Recorder(), Recorder()
    worker = PoseWorker(FakeEstimator(), FootLock(FootLockConfig(enabled=False)), [live], threaded=threaded,
                        record_sinks=[record])  # fmt: skip
    last = W - 1 + 3 * HOP + extra
    for f in range(last + 1):
        drive(worker, range(f, f + 1))
        time.sleep(0.002 * threaded)  # frames 2 ms apart: the thread keeps up, no window is dropped
    worker.submit(window_ending_at(last), time.perf_counter(), final=True)
    worker.close()
    assert [i for i, _ in record.sent] == list(range(last + 1))  # the lookahead's frames too, in order
    assert [i for i, _ in live.sent] == list(range(W - LOOKAHEAD - HOP, last + 1))
    assert worker.stats.poses_late == 0 and worker.stats.errors == 0


@pytest.mark.parametrize("threaded", [False, True])
def test_a_stream_that_ends_before_its_first_full_window_sends_its_poses_as_the_stream_end_does(
    threaded: bool,
) -> None:
    """The only window is the final one, of fewer than W frames (edge.run hands over what the buffer holds):
    its poses go, at close, to the live sinks and the recording alike, like any stream's last frames."""
    live, record = Recorder(), Recorder()
    worker = PoseWorker(FakeEstimator(), FootLock(FootLockConfig(enabled=False)), [live], threaded=threaded,
                        record_sinks=[record])  # fmt: skip
    n = W - 6
    for f in range(n):
        worker.tick(f / RATE_HZ, time.perf_counter())  # no full window: every frame only ticks
    short = window_ending_at(n - 1)
    worker.submit(InsoleWindow(short.t_s[-n:], short.feet[-n:], short.stale[-n:]), time.perf_counter(), final=True)
    worker.close()
    assert [i for i, _ in record.sent] == [i for i, _ in live.sent] == list(range(n))
    assert worker.stats.poses_out == n and worker.stats.poses_backlog == 0 and worker.stats.errors == 0


def test_threaded_worker_measures_end_to_end_from_each_pose_own_frame() -> None:
    rec = Recorder()
    worker = PoseWorker(FakeEstimator(), FootLock(FootLockConfig(enabled=False)), [rec])
    for f in range(W + 4 * HOP):
        drive(worker, range(f, f + 1))
        time.sleep(0.002)  # frames 2 ms apart: the data delay of HOP-1+L frames is ~14 ms
    worker.close()
    assert worker.estimator.closed  # the worker stops the estimator's own thread too
    e2e = np.array(worker.stats.end_to_end_s)
    assert e2e.size == 1 + 4 * HOP  # the first hop's paced pose, then one per frame; not the backlog or close
    assert np.all(e2e >= (HOP - 1 + LOOKAHEAD) * 0.002 * 0.9)
    assert np.all(np.array(worker.stats.processing_s) < e2e)
    assert worker.stats.poses_out == W - LOOKAHEAD + 4 * HOP  # close sends the poses still waiting


def test_a_failing_sink_is_counted_and_the_other_poses_still_go_out() -> None:
    rec = Recorder()
    calls = {"n": 0}

    def flaky(pose: PoseFrame, now: float) -> None:
        calls["n"] += 1
        if calls["n"] % 3 == 0:
            raise OSError("network is unreachable")

    worker = PoseWorker(
        FakeEstimator(), FootLock(FootLockConfig(enabled=False)), [flaky, rec], threaded=False
    )
    drive(worker, range(W + 2 * HOP))
    worker.close()
    assert worker.stats.errors == calls["n"] // 3 > 0
    assert len(rec.sent) == calls["n"] == worker.stats.poses_out - worker.stats.poses_backlog  # all of them


@pytest.mark.parametrize("queue_size", [1, 2])
def test_windows_beyond_the_queue_drop_the_oldest(queue_size: int) -> None:
    ran: list[float] = []  # the newest time of each window the model ran on

    class SlowEstimator(FakeEstimator):
        def update(self, window: InsoleWindow, lookahead: int = LOOKAHEAD) -> list[PoseFrame]:
            ran.append(float(window.t_s[-1]))
            time.sleep(0.05)
            return super().update(window, lookahead)

    worker = PoseWorker(SlowEstimator(), FootLock(FootLockConfig(enabled=False)), [Recorder()], queue_size)
    ends = [(W - 1 + k * HOP) / RATE_HZ for k in range(6)]
    for k in range(6):
        worker.submit(window_ending_at(W - 1 + k * HOP), time.perf_counter())
    worker.close()
    assert worker.stats.windows_dropped >= 6 - 1 - queue_size
    assert worker.stats.windows_in == 6 == len(ran) + worker.stats.windows_dropped
    # the newest windows ran (the last one always, the queue's before it), the dropped ones were the oldest
    assert ran[-queue_size:] == pytest.approx(ends[-queue_size:]) and ran == sorted(ran)


def test_paced_rate_counts_one_pose_per_frame_after_the_backlog() -> None:
    worker = PoseWorker(FakeEstimator(), FootLock(FootLockConfig(enabled=False)), [Recorder()], threaded=False)
    for f in range(W + 10 * HOP):
        drive(worker, range(f, f + 1))
        time.sleep(0.002)
    assert worker.stats.paced_poses == 1 + 10 * HOP
    assert 0.6 / 0.002 < worker.stats.paced_rate_hz < 1.05 / 0.002  # one pose per 2 ms frame


class FakeClock:
    """The worker's monotonic clock, advanced by hand: a stall of seconds without waiting for it."""

    def __init__(self) -> None:
        self.now_s = 1000.0

    def __call__(self) -> float:
        return self.now_s


class BlockingEstimator(FakeEstimator):
    """Its model pass waits for ``release`` (an onnxruntime call that hangs); ``entered`` once it is inside."""

    def __init__(self) -> None:
        super().__init__()
        self.entered, self.release = threading.Event(), threading.Event()

    def update(self, window: InsoleWindow, lookahead: int = LOOKAHEAD) -> list[PoseFrame]:
        self.entered.set()
        self.release.wait(timeout=10.0)
        return super().update(window, lookahead)


def _wait_until(condition: Callable[[], bool], timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.001)


def test_health_counts_only_work_that_waits_on_a_stuck_model_not_an_idle_gap() -> None:
    clock, est = FakeClock(), BlockingEstimator()
    worker = PoseWorker(est, FootLock(FootLockConfig(enabled=False)), [Recorder()], clock=clock)
    try:
        clock.now_s += 600.0  # ten minutes without data (no window yet): idle, not hung
        assert worker.health() == PoseWorkerHealth(pending_s=0.0, dead=False, error="")
        worker.submit(window_ending_at(W - 1), time.perf_counter())
        assert est.entered.wait(2.0)
        clock.now_s += 7.5
        worker.tick(W / RATE_HZ, time.perf_counter())  # more work behind it does not restart the wait
        clock.now_s += 0.5
        assert worker.health().pending_s == pytest.approx(8.0) and not worker.health().dead
        est.release.set()
        _wait_until(lambda: worker.health().pending_s == 0.0)  # both items done: idle again
        clock.now_s += 600.0
        assert worker.health().pending_s == 0.0
    finally:
        est.release.set()
        worker.close()
    assert worker.health() == PoseWorkerHealth()  # stopped by close(): not dead


def test_a_thread_killed_by_a_sink_is_reported_dead_once_and_submit_stops_waiting_for_it(
    caplog: pytest.LogCaptureFixture,
) -> None:
    def exits(pose: PoseFrame, now: float) -> None:
        raise SystemExit(3)  # not an Exception: passes the per-sink guard; a thread ends on it without a word

    # lossless: submit() waits for room in the queue, which a dead thread would never make
    worker = PoseWorker(FakeEstimator(), FootLock(FootLockConfig(enabled=False)), [exits], queue_size=1,
                        lossless=True)  # fmt: skip
    with caplog.at_level("ERROR", logger="edge.pose_worker"):
        worker.submit(window_ending_at(W - 1), time.perf_counter())
        _wait_until(lambda: worker.health().dead)
    assert worker.health().error == "SystemExit: 3"
    assert [r.getMessage() for r in caplog.records] == ["pose worker thread died, no more poses: SystemExit: 3"]
    submitter = threading.Thread(target=lambda: [worker.submit(window_ending_at(W - 1 + k * HOP), time.perf_counter())
                                                 for k in range(1, 4)], daemon=True)  # fmt: skip
    submitter.start()
    submitter.join(2.0)
    assert not submitter.is_alive(), "a lossless submit() waits forever for a dead worker"
    assert worker.stats.windows_dropped == 3 and worker.stats.windows_in == 4
    worker.tick(W / RATE_HZ, time.perf_counter())  # no error either
    worker.close()


class BaseEndingEstimator(FakeEstimator):
    """finish() ends a time base, as StreamingPoseEstimator's does: the next window is a new base's, any time."""

    def finish(self, window: InsoleWindow) -> list[PoseFrame]:
        poses = super().finish(window)
        self.last_t_s = -np.inf
        return poses


def test_a_time_base_that_ends_mid_stream_gets_its_last_poses_paced_and_what_is_left_recorded_only() -> None:
    """A device clock reset: edge.run hands over the old time base's last window as final before the new base's
    first frame. Its last poses wait like any pose and leave one per following frame (the new base's ticks), in
    order. Those still waiting when the new base's first window runs (here after 3 ticks: the worker was behind)
    are 2 s old: they go to the recording only, as a start-up backlog does, not in a burst to the live sinks (that
    burst lengthened the new base's first pass, a history restart, enough to restart the next one too)."""
    live, record = Recorder(), Recorder()
    worker = PoseWorker(BaseEndingEstimator(), FootLock(FootLockConfig(enabled=False)), [live], threaded=False,
                        record_sinks=[record])  # fmt: skip
    last = W - 1 + HOP + 2  # the old base's newest frame, 2 frames into a hop
    drive(worker, range(last + 1))
    sent = len(record.sent)
    worker.end_time_base(window_ending_at(last), time.perf_counter())  # edge.run, at the new base's first frame
    assert len(record.sent) == sent  # nothing at once: the lookahead and the part hop wait, with 2 of the hop's
    for k in range(3):
        worker.tick(k / RATE_HZ, time.perf_counter())  # the new base's frames (its times from 0)
        assert len(record.sent) == sent + k + 1
    worker.submit(window_ending_at(W - 1), time.perf_counter())  # the new base's first window
    backlog = W - LOOKAHEAD - HOP
    assert [i for i, _ in record.sent] == list(range(last + 1)) + list(range(backlog + 1))  # every frame, in order
    assert [i for i, _ in live.sent] == list(range(backlog, last + 1 - 4)) + [backlog]  # 4 left: recorded only
    assert worker.stats.poses_backlog == backlog + 4 + backlog and worker.stats.poses_late == 0
    assert worker.stats.errors == 0


class GatedEstimator(BaseEndingEstimator):
    """Keeps the newest time of each window it runs; each run waits for ``gate``: the model is busy until then."""

    def __init__(self) -> None:
        super().__init__()
        self.ran: list[float] = []
        self.gate = threading.Event()

    def update(self, window: InsoleWindow, lookahead: int = LOOKAHEAD) -> list[PoseFrame]:
        self.ran.append(float(window.t_s[-1]))
        self.gate.wait(5.0)
        return super().update(window, lookahead)


def busy_worker(est: GatedEstimator, record: Recorder) -> PoseWorker:
    """A threaded worker whose model runs (and holds) the old base's window ending at frame W - 1."""
    worker = PoseWorker(est, FootLock(FootLockConfig(enabled=False)), [Recorder()], queue_size=2,
                        record_sinks=[record])  # fmt: skip
    worker.submit(window_ending_at(W - 1), time.perf_counter())
    deadline = time.monotonic() + 2.0
    while not est.ran and time.monotonic() < deadline:
        time.sleep(0.001)
    return worker


def test_an_old_time_base_s_last_window_runs_in_place_of_its_waiting_windows() -> None:
    """The worker behind at a device clock reset, two of the old base's windows waiting: its last window
    (end_time_base) runs in their place, one model pass before the new base's first window instead of three, and
    still gives every frame of the old base its pose, in order."""
    est, record = GatedEstimator(), Recorder()
    worker = busy_worker(est, record)
    for k in (1, 2):
        worker.submit(window_ending_at(W - 1 + k * HOP), time.perf_counter())  # waiting
    last = W - 1 + 2 * HOP + 3  # the old base's newest frame
    worker.end_time_base(window_ending_at(last), time.perf_counter())
    worker.submit(window_ending_at(1000 + W - 1), time.perf_counter())  # the new base's first window
    est.gate.set()
    worker.close()
    assert est.ran == [pytest.approx(f / RATE_HZ) for f in (W - 1, last, 1000 + W - 1)]
    assert worker.stats.windows_dropped == 2 and worker.stats.errors == 0
    assert [i for i, _ in record.sent if i <= last] == list(range(last + 1))


def test_an_old_time_base_s_last_window_never_holds_back_the_new_base_s_windows() -> None:
    """The worker still on the old base's last hop when the new base's windows come: the old base's final window
    waits in the queue as any window does, and the new base's windows that arrive before the worker is free push
    it out, oldest first; the worker goes on with the new base's first window. (Kept instead, it dropped the new
    base's first windows and delayed the others by a model pass: the bridge-sim clock-jump test lost the new
    base's live poses to repeated history restarts.)"""
    est = GatedEstimator()
    worker = busy_worker(est, Recorder())
    worker.end_time_base(window_ending_at(W + 1), time.perf_counter())  # the old base ends 2 frames later
    new = [1000 + W - 1 + k * HOP for k in range(2)]  # the new base's first windows' newest frames
    for f in new:
        worker.submit(window_ending_at(f), time.perf_counter())
    est.gate.set()
    worker.close()
    assert est.ran == [pytest.approx(f / RATE_HZ) for f in (W - 1, *new)] and worker.stats.windows_dropped == 1
