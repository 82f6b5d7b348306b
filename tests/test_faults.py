"""Fault injection over bridge-sim (issue 6): every fault through the real live runtime, never a crash or a wedge.

Each test runs BridgeSimulator (in-process, on a pty, one fault of its FaultPlan) -> SerialSource ->
:func:`edge.run.run` with OSC telemetry to a local python-osc receiver and, where the fault concerns them, the
bundled pose model (``/loco`` pose) and BVH recording, built by :func:`edge.run.build_outputs`. The run happens
on a thread that must finish within ``RUN_TIMEOUT_S`` (a wedged runtime fails the test), and each test asserts
the concrete outcome of its fault: counters, flags, what reached the orientation filter, what the receiver got.
"""

from __future__ import annotations

import errno
import math
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Self

import numpy as np
import pytest

import edge.run
from edge.config import EdgeConfig
from edge.run import Outputs, Pipeline, RunStats, build_outputs
from edge.samples import InsoleSample, Side
from edge.sinks.bvh_sink import BvhSink
from edge.sources.serial_source import SerialHealth, SerialSource
from firmware_bridge import host_driver
from firmware_bridge.host_driver import sample_from_packet
from firmware_bridge.sim import BadValue, BridgeSimulator, ClockJump, FaultPlan, TimeWindow, synthetic_samples
from firmware_bridge.sim_device import quantize_sample
from tests.osc_receiver import OscReceiver

pytestmark = pytest.mark.slow

RUN_TIMEOUT_S = 30.0
# The simulated bridge drops frames its 32 KB queue cannot hold (as the firmware does); a busy CI machine must not
# turn that into faults nobody injected, so these runs give it 1 MB (~75 s of data): only the planned faults lose data.
TX_QUEUE_BYTES = 1 << 20
RECONNECT_LIMIT_S = 2.0  # acceptance: serial unplug/replug reconnects within 2 s


class WatchedSource:
    """The serial source as ``run()`` sees it, plus the wall time of every non-empty read; exhausted once the
    simulator has finished and a read came back empty, so each run ends with its stream."""

    def __init__(self, inner: SerialSource, sim: BridgeSimulator) -> None:
        self.inner, self.sim = inner, sim
        self.batches: list[tuple[float, list[InsoleSample]]] = []  # (time.monotonic(), samples)
        self._done = False

    def open(self) -> None:
        self.inner.open()

    def close(self) -> None:
        self.inner.close()

    def read(self, timeout_s: float) -> list[InsoleSample]:
        got = self.inner.read(timeout_s)
        if got:
            self.batches.append((time.monotonic(), got))
        elif self.sim.finished:
            self._done = True
        return got

    @property
    def exhausted(self) -> bool:
        return self._done

    @property
    def health(self) -> SerialHealth:
        return self.inner.health

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def delivered(self, side: Side) -> list[InsoleSample]:
        return [s for _, batch in self.batches for s in batch if s.side is side]


class SpyPipeline(Pipeline):
    """The runtime's pipeline, recording every sample handed to the orientation filter."""

    def __init__(self, cfg: EdgeConfig) -> None:
        super().__init__(cfg)
        self.oriented: list[InsoleSample] = []
        update = self.orientation.update

        def spy(sample: InsoleSample) -> Any:
            self.oriented.append(sample)
            return update(sample)

        self.orientation.update = spy  # type: ignore[method-assign]


@pytest.fixture
def pipelines(monkeypatch: pytest.MonkeyPatch) -> list[SpyPipeline]:
    """Every pipeline ``edge.run.run`` builds during the test (one per run)."""
    made: list[SpyPipeline] = []

    def make(cfg: EdgeConfig) -> SpyPipeline:
        pipe = SpyPipeline(cfg)
        made.append(pipe)
        return pipe

    monkeypatch.setattr(edge.run, "Pipeline", make)
    return made


@dataclass
class FaultRun:
    """One finished run: what the runtime, the simulator and the receiver saw."""

    stats: RunStats
    source: WatchedSource
    outputs: Outputs
    sim: BridgeSimulator
    rx: OscReceiver
    pipe: SpyPipeline
    wall_s: float
    during: dict[str, Any] = field(default_factory=dict)  # what a test's probe recorded mid-run

    @property
    def health(self) -> SerialHealth:
        return self.source.health

    def times(self, address: str = "/loco/time") -> np.ndarray:
        return np.array([v[0] for v in self.rx.values(address)], dtype=float)


def fault_config(port: int, pose: bool, record_dir: str = "", host: str = "127.0.0.1") -> EdgeConfig:
    cfg = EdgeConfig()
    return replace(
        cfg,
        osc=replace(cfg.osc, host=host, port=port, telemetry=True, pose=pose),
        record=replace(cfg.record, dir=record_dir),
    )


def with_pose(port: int) -> EdgeConfig:
    """Telemetry and the /loco pose (the bundled model) to the receiver on ``port``."""
    return fault_config(port, pose=True)


def run_faulted(
    tmp_path: Path,
    pipelines: list[SpyPipeline],
    seconds: float,
    speed: float,
    faults: FaultPlan | None = None,
    make_cfg: Callable[[int], EdgeConfig] = lambda port: fault_config(port, pose=False),
    probe: Callable[[Outputs, dict[str, Any]], None] | None = None,
    **sim_kwargs: Any,
) -> FaultRun:
    """``seconds`` of the synthetic walk through bridge-sim with ``faults`` into ``edge.run.run``.

    ``make_cfg(port)`` gives the config for a fresh receiver's port (default: telemetry only); ``probe(outputs,
    during)`` runs on its own thread meanwhile (e.g. to break the disk). Fails when the run raises or does not
    end within RUN_TIMEOUT_S.
    """
    rx = OscReceiver()
    cfg = make_cfg(rx.port)
    outputs = build_outputs(cfg)
    sim_kwargs.setdefault("tx_queue_bytes", TX_QUEUE_BYTES)
    sim = BridgeSimulator(
        synthetic_samples(seconds),
        link_path=tmp_path / "bridge",
        speed=speed,
        faults=faults or FaultPlan(),
        **sim_kwargs,
    ).start()
    source = WatchedSource(SerialSource(sim.wait_ready(5.0), cfg.serial), sim)
    result: list[RunStats | BaseException] = []
    during: dict[str, Any] = {}

    def target() -> None:
        try:
            result.append(edge.run.run(cfg, source, outputs))
        except BaseException as e:  # noqa: BLE001 - re-raised in the test's thread below
            result.append(e)

    start = time.monotonic()
    runner = threading.Thread(target=target, name="edge-run", daemon=True)
    runner.start()
    prober = None
    if probe is not None:
        prober = threading.Thread(target=probe, args=(outputs, during), name="probe", daemon=True)
        prober.start()
    try:
        runner.join(RUN_TIMEOUT_S)
        assert not runner.is_alive(), f"the runtime wedged: run() still going after {RUN_TIMEOUT_S} s"
        wall_s = time.monotonic() - start
        if prober is not None:
            prober.join(5.0)
    finally:
        outputs.close()
        sim.stop()
        sim.join(5.0)
        time.sleep(0.2)  # the last datagrams
        rx.close()
    if isinstance(result[0], BaseException):
        raise result[0]
    assert sim.error is None, f"simulator failed: {sim.error!r}"
    return FaultRun(result[0], source, outputs, sim, rx, pipelines[-1], wall_s, during)


# -- serial unplug / replug ------------------------------------------------------------------------------------


def test_unplug_replug_reconnects_within_2s_and_output_resumes(
    tmp_path: Path, pipelines: list[SpyPipeline], record_property: Callable[[str, object], None]
) -> None:
    # 1.02 s of stream = 0.51 s wall: the link returns just after the host's second retry (every 0.25 s from the
    # unplug), the worst phase of the retry period, so the measured reconnect is not a lucky coincidence.
    faults = FaultPlan(disconnects=(TimeWindow(2.0, 1.02),))
    run = run_faulted(tmp_path, pipelines, 6.0, 2.0, faults)
    back = run.sim.stats.reconnected_at[0]  # the link (symlink) exists again
    after = [(t, batch) for t, batch in run.source.batches if t >= back]
    first_sample_s = after[0][0] - back
    first_frame_s = (
        min(m.arrival_s for m in run.rx.messages if m.address == "/loco/frame" and m.arrival_s >= back) - back
    )
    record_property("reconnect_first_sample_s", round(first_sample_s, 3))
    record_property("reconnect_first_frame_s", round(first_frame_s, 3))
    print(
        f"reconnect: first sample {first_sample_s:.3f} s, first telemetry frame {first_frame_s:.3f} s after the link"
    )
    assert first_sample_s <= RECONNECT_LIMIT_S and first_frame_s <= RECONNECT_LIMIT_S
    assert min(s.t_s for s in after[0][1]) >= 3.0  # data from after the unplug, not a stale buffer
    h = run.health
    assert run.sim.stats.disconnects == 1 and h.reconnects == 1 and h.reboots == 0
    assert min(h.lost) >= 90  # the second unplugged at 100 Hz per foot (+ frames in flight)
    t = run.times()
    assert np.all(np.diff(t) > 0) and np.sum(t > 3.5) >= 0.8 * 2.5 * 30  # telemetry resumed at 30 Hz


# -- bridge reboot mid-stream ----------------------------------------------------------------------------------


@pytest.mark.parametrize("link", ["uart", "usb"])
def test_bridge_reboot_mid_stream_new_session_time_never_goes_back(
    tmp_path: Path, pipelines: list[SpyPipeline], monkeypatch: pytest.MonkeyPatch, link: str
) -> None:
    raw_us: list[int] = []  # every device stamp the host unwrapped (SAMPLE, HEARTBEAT, STATUS)
    unwrap = host_driver.DeviceClock.unwrap_us

    def spy(self: host_driver.DeviceClock, raw: int) -> int:
        raw_us.append(raw)
        return unwrap(self, raw)

    monkeypatch.setattr(host_driver.DeviceClock, "unwrap_us", spy)
    window = TimeWindow(2.0, 0.5)
    faults = FaultPlan(reboots=(window,), disconnects=(window,) if link == "usb" else ())
    run = run_faulted(tmp_path, pipelines, 6.0, 2.0, faults, make_cfg=with_pose)
    stats = run.sim.stats
    assert stats.reboots == 1 and len(set(stats.session_ids)) == 2
    assert run.source.inner.driver.device_info is not None
    assert (
        run.source.inner.driver.device_info.session_id == stats.session_ids[-1]
    )  # the host follows the boot
    drop = int(np.argmin(np.diff(raw_us)))
    # the device clock restarted at 0 (first stamp seen: the boot's time to be reconfigured, < 0.75 s wall here)
    assert raw_us[drop] > 1_900_000 and raw_us[drop + 1] < 1_500_000
    h = run.health
    assert h.reboots == 1 and h.reconnects == (1 if link == "usb" else 0)
    for side in Side:
        got = run.source.delivered(side)
        t = np.array([s.t_s for s in got])
        assert np.all(np.diff(t) > 0), f"{side}: time went backwards"
        restart = int(np.argmax(np.diff([s.seq for s in got]) < 0)) + 1
        assert (
            got[restart].seq == 0 and got[restart - 1].seq >= 150
        )  # sequence numbers restarted with the boot
        assert (
            0 < got[restart].t_s - got[restart - 1].t_s < 1.0
        )  # ... and time continued just after the newest
        assert h.lost[side.index] < 20  # a reboot is not counted as lost samples
    assert run.pipe.aligner.clock_resets == 0  # no time going backwards into the window
    t = run.times()
    # Telemetry went on: >= 1 s of frames after t0 + 3 s. Of the 6 s of data the host sees ~4.5-5 s: what the sim
    # streams (at 2x) while the device boots and the host reconnects (0.5-1 s wall, more on a loaded box) is
    # lost, so 1.5-2 s remain after t0 + 3 s (65-71 frames on a quiet box, 47 and 26 in two loaded runs): half
    # a second of frames after it shows the output resumed and went on.
    assert np.all(np.diff(t) > 0) and np.sum(t > t[0] + 3.0) >= 15
    assert run.outputs.worker is not None and run.outputs.worker.stats.errors == 0
    pose_t = run.times("/loco/pose/time")
    assert np.sum(pose_t > pose_t[0] + 3.0) >= 15  # poses went on after the reboot


# -- one insole silent -----------------------------------------------------------------------------------------


def test_one_insole_silent_frames_flagged_degraded_and_output_continues(
    tmp_path: Path, pipelines: list[SpyPipeline]
) -> None:
    faults = FaultPlan(silent=((Side.RIGHT, TimeWindow(1.5, 2.0)),))
    run = run_faulted(tmp_path, pipelines, 5.0, 2.0, faults, make_cfg=with_pose)
    s = run.stats
    assert (
        s.stale_frames[1] >= 0.85 * 2.0 * 30
        and s.stale_frames[0] == 0
        and s.degraded_frames >= s.stale_frames[1]
    )
    assert run.health.lost == [0, 0]  # a silent insole is not a lossy link
    t = run.times()
    stale_r = np.array([v[0] for v in run.rx.values("/loco/foot/r/stale")])
    silent = (t > 1.7) & (t < 3.4)
    assert stale_r[silent].all() and not stale_r[t > 4.0].any() and not stale_r[t < 1.4].any()
    arrival = np.array([m.arrival_s for m in run.rx.messages if m.address == "/loco/frame"])
    right_back = min(
        t for t, batch in run.source.batches if any(s.side is Side.RIGHT and s.t_s >= 3.5 for s in batch)
    )
    # The silent foot blocked nothing: frames well inside the silence left before it came back (a blocked frame
    # would leave with the returning foot). A frame leaves once the left foot's data is stale_after_s (0.1 s)
    # past it; frames up to 3.0 s keep 0.4 s of data (0.2 s wall at 2x) between that and the right foot's
    # return, so a read delayed by a loaded box does not merge them into one batch.
    inside = (t > 1.7) & (t < 3.0)
    assert arrival[inside].max() < right_back
    pose_t, degraded = run.times("/loco/pose/time"), run.times("/loco/pose/degraded")
    assert degraded[(pose_t > 2.0) & (pose_t < 3.4)].all() and not degraded[pose_t > 6.0].any()
    # Poses kept coming, flagged: a blocked pipeline sends none here. Half the frames, not all: at speed 2 a loaded
    # CI box's pose worker drops windows to keep up (alone 51 of 51; once 38 during a full clean-clone run).
    assert np.sum((pose_t > 1.7) & (pose_t < 3.4)) >= 0.5 * 1.7 * 30


# -- corrupted bytes -------------------------------------------------------------------------------------------


def test_corrupted_bytes_counted_rejected_and_no_bad_sample_accepted(
    tmp_path: Path, pipelines: list[SpyPipeline]
) -> None:
    source_samples = list(synthetic_samples(4.0))
    run = run_faulted(tmp_path, pipelines, 4.0, 4.0, FaultPlan(corrupt_p=0.003, seed=5))
    h, frames = run.health, run.source.inner.driver.counters.frames
    assert run.sim.stats.corrupted_bytes > 100
    assert h.rejected == frames.crc_errors + frames.cobs_errors + frames.oversize + frames.malformed > 20
    assert h.implausible == [0, 0] and min(h.lost) > 0
    by_key = {}
    for side in Side:
        for seq, s in enumerate(x for x in source_samples if x.side is side):
            by_key[side, seq] = s
    oriented = run.pipe.oriented
    assert len(oriented) >= 0.8 * len(source_samples)
    for got in oriented:  # bit-exact: the packet the bridge made from that very source sample
        src = by_key[got.side, got.seq]
        want = sample_from_packet(quantize_sample(src, got.seq, round(src.t_s * 1e6)), src.t_s)
        assert np.array_equal(got.channels(), want.channels()) and got.t_s == pytest.approx(src.t_s, abs=1e-9)
    assert run.stats.frames_out >= 0.8 * 4.0 * 30


# -- NaN and saturated values ----------------------------------------------------------------------------------


def test_nan_and_saturated_values_are_counted_and_never_reach_orientation(
    tmp_path: Path, pipelines: list[SpyPipeline]
) -> None:
    run = run_faulted(tmp_path, pipelines, 4.0, 4.0, FaultPlan(bad_values_p=0.05, seed=3))
    records = run.sim.stats.bad_values
    kinds = {k: [r for r in records if r.kind is k] for k in BadValue}
    assert all(len(v) >= 5 for v in kinds.values()), {k.value: len(v) for k, v in kinds.items()}
    oriented = {(s.side, s.seq): s for s in run.pipe.oriented}
    h = run.health
    # NaN / 1e9 N/cm^2 / 1e9 N: the bridge clamps them to its wire range; out-of-range ones are dropped, counted.
    for kind in (BadValue.HUGE_PRESSURE, BadValue.HUGE_FORCE):
        assert not any((r.side, r.seq) in oriented for r in kinds[kind]), kind
    implausible = [
        sum(1 for k in (BadValue.HUGE_PRESSURE, BadValue.HUGE_FORCE) for r in kinds[k] if r.side is side)
        for side in Side
    ]
    assert h.implausible == implausible and h.rejected == sum(implausible)
    # NaN cannot cross the wire (sent as 0); acc beyond +-16 g arrives at full scale and is counted saturated.
    for r in kinds[BadValue.NAN_FORCE]:
        s = oriented[r.side, r.seq]
        assert s.force_n == 0.0 and s.pressure_ncm2[0] == 0.0
    for r in kinds[BadValue.ACC_OVERRANGE]:
        assert oriented[r.side, r.seq].acc_g[0] == np.float32(32767 / 2048)
    assert h.saturated == [sum(1 for r in kinds[BadValue.ACC_OVERRANGE] if r.side is side) for side in Side]
    assert all(s.is_plausible() for s in run.pipe.oriented)  # nothing NaN / out of range reached orientation
    floats = [v for m in run.rx.messages for v in m.args if isinstance(v, float)]
    assert floats and all(math.isfinite(v) for v in floats)
    quats = np.array(run.rx.values("/loco/foot/l/quat") + run.rx.values("/loco/foot/r/quat"))
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-3)


# -- device clock: jumps and wraparound ------------------------------------------------------------------------


@pytest.mark.parametrize("jump_s", [10.0, -10.0])
def test_device_clock_jump_reanchors_and_the_pose_history_restarts(
    tmp_path: Path, pipelines: list[SpyPipeline], caplog: pytest.LogCaptureFixture, jump_s: float
) -> None:
    faults = FaultPlan(clock_jumps=(ClockJump(2.0, jump_s),))
    with caplog.at_level("ERROR", logger="edge.pose_worker"):
        run = run_faulted(tmp_path, pipelines, 8.0, 2.0, faults, make_cfg=with_pose)
    assert run.sim.stats.clock_jumps == 1
    for side in Side:
        dt = np.diff([s.t_s for s in run.source.delivered(side)])
        step = dt[np.argmax(np.abs(dt))]
        assert step == pytest.approx(jump_s + 0.01, abs=0.05) and np.sum(np.abs(dt) > 0.05) == 1
    t = run.times()
    assert np.sum(np.diff(t) < 0) == (1 if jump_s < 0 else 0)
    assert run.pipe.aligner.clock_resets == (1 if jump_s < 0 else 0)  # back: a new time base; forward: a gap
    jumped = t >= 2.0 + jump_s if jump_s > 0 else np.arange(len(t)) > np.argmin(np.diff(t))
    assert np.sum(jumped) >= 0.8 * 6.0 * 30  # telemetry went on after the jump
    for side in ("l", "r"):  # ... and moving: orientation and odometry start a new time base, they do not freeze
        quat = np.array(run.rx.values(f"/loco/foot/{side}/quat"), dtype=float)[-len(t) :][jumped]
        still = np.array(run.rx.values(f"/loco/foot/{side}/still"), dtype=float)[-len(t) :][jumped]
        assert np.ptp(quat, axis=0).max() > 0.05 and 0 < still.mean() < 1
    worker = run.outputs.worker
    assert worker is not None
    assert worker.stats.errors == 0  # the gait tracker restarts when pose time goes back (it divided by 0)
    pose_t = run.times("/loco/pose/time")
    after = pose_t >= 2.0 + jump_s if jump_s > 0 else np.arange(len(pose_t)) > np.argmin(np.diff(pose_t))
    # poses went on live: after a re-anchor the 60-frame window refills first (2 s of the 6 s left), and the
    # restarted window's older 50 poses are the start-up backlog, recorded only (edge/pose_worker.py)
    assert np.sum(after) >= 0.8 * (4.0 * 30 - 50) and np.all(np.isfinite(run.times("/loco/joints")))
    # the start's backlog and each restart's (at least 25 each: a periodic cold start's)
    assert worker.stats.poses_backlog >= 25 * (1 + worker.estimator.restarts)
    if jump_s > 0:
        # Forward: a gap in time, not a new time base. The aligner crosses it in one step (no tick-by-tick walk
        # over the gap); the streaming estimator bridges it as it bridges any gap (edge/pose_stream.py,
        # checked window by window in tests/edge/test_pose_stream.py): the window joins the data on both sides
        # and pose indices jump by the gap. Here the worker runs behind at speed 2 (measured on a 2-core box:
        # 4-5 of ~20 windows run, the oldest dropped), so the windows it does run either side of the jump may
        # share no frame; a history restart is then right (it failed 3 of 8 runs on session 18's code too).
        # Never a clock restart: time did not go back.
        assert worker.estimator.clock_restarts == 0
        assert worker.estimator.restarts == 0 or worker.stats.windows_dropped > 0
        assert np.max(np.diff(run.times("/loco/pose/frame"))) >= jump_s * 30 * 0.9
    else:
        assert worker.estimator.clock_restarts >= 1  # time went back: the pose history restarted
        assert run.pipe.windows.restarts == 1  # ... on a window of the new time base only


def test_device_clock_wraparound_is_seamless(tmp_path: Path, pipelines: list[SpyPipeline]) -> None:
    start_us = (1 << 32) - 1_500_000  # wraps 1.5 s into the stream
    run = run_faulted(tmp_path, pipelines, 4.0, 4.0, make_cfg=with_pose, clock_start_us=start_us)
    for side in Side:
        t = np.array([s.t_s for s in run.source.delivered(side)])
        assert len(t) == 400 and t[0] == pytest.approx(start_us * 1e-6) and t[-1] > (1 << 32) * 1e-6
        np.testing.assert_allclose(np.diff(t), 0.01, atol=2e-6)
    assert run.pipe.aligner.clock_resets == 0 and run.stats.stale_frames == [0, 0]
    frame = run.times("/loco/frame")
    assert np.all(np.diff(frame) == 1) and len(frame) >= 115
    np.testing.assert_allclose(np.diff(run.times()), 1 / 30, atol=1e-3)
    worker = run.outputs.worker
    # No restart from time going back. (A restart for windows dropped while the worker catches up with the
    # start-up burst is not the clock's doing: at 4x replay the worker drops 2-10 of the 13 windows.)
    assert worker is not None and worker.estimator.clock_restarts == 0 and worker.stats.errors == 0
    assert np.all(np.diff(run.times("/loco/pose/time")) > 0)


# -- OSC destination unreachable -------------------------------------------------------------------------------


def _closed_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _senders(outputs: Outputs) -> list[Any]:
    return [
        s.sender for s in [outputs.telemetry, *outputs.pose_sinks] if s is not None and hasattr(s, "sender")
    ]


@pytest.mark.parametrize("destination", ["closed_port", "broadcast", "unresolvable"])
def test_osc_destination_unreachable_send_errors_counted_and_run_completes(
    tmp_path: Path, pipelines: list[SpyPipeline], destination: str
) -> None:
    host = {
        "closed_port": "127.0.0.1",
        "broadcast": "255.255.255.255",
        "unresolvable": "no-such-host.invalid",
    }
    host_name = host[destination]
    port = _closed_udp_port()
    # Every OSC output at the dead destination (a name is resolved off the sending threads: no stall).
    pose = True
    cfg = fault_config(port, pose=pose, host=host_name)
    if pose:
        cfg = replace(
            cfg,
            vrchat=replace(cfg.vrchat, host=host_name, port=port),
            vmc=replace(cfg.vmc, host=host_name, port=port),
        )
    run = run_faulted(tmp_path, pipelines, 3.0, 4.0, make_cfg=lambda _: cfg)
    reads = np.array([t for t, _ in run.source.batches])
    assert (
        run.stats.frames_out >= 0.8 * 3.0 * 30 and np.diff(reads).max() < 1.0
    )  # never stalled, never wedged
    senders = _senders(run.outputs)
    if pose:
        worker = run.outputs.worker
        assert worker is not None and worker.stats.errors == 0 and worker.stats.poses_out > 0
        assert len(senders) == 4  # telemetry, /loco pose, VRChat, VMC
    telemetry = run.outputs.telemetry
    assert telemetry is not None
    if destination == "closed_port":
        # The senders' sockets are connected: the kernel reports the port-unreachable ICMP on a later send.
        assert all(s.send_errors > 0 for s in senders)
    elif destination == "broadcast":  # allowed (SO_BROADCAST): a LAN broadcast is a legitimate OSC destination
        assert all(s.datagrams_sent + s.send_errors > 0 for s in senders)
    else:  # the name never resolves: every send fails, each one counted, none blocks
        assert telemetry.sender.send_errors >= run.stats.frames_out and telemetry.sender.datagrams_sent == 0
        assert all(s.send_errors > 0 and s.datagrams_sent == 0 for s in senders)


# -- disk full while recording ---------------------------------------------------------------------------------


def _active_take(outputs: Outputs) -> BvhSink | None:
    recording = getattr(outputs, "recording", None)
    if recording is not None:
        return recording.active  # type: ignore[no-any-return]
    return next((s for s in outputs.pose_sinks if isinstance(s, BvhSink)), None)


def _fill_disk_when_recording(outputs: Outputs, during: dict[str, Any]) -> None:
    """Once the take has chunks on disk, point its file descriptor at /dev/full: every later write fails."""
    deadline = time.monotonic() + 15.0
    take = None
    while time.monotonic() < deadline:
        take = _active_take(outputs)
        if take is not None and take.frames_written >= 30:
            break
        time.sleep(0.02)
    assert take is not None, "the recording never started"
    target = str(take.path.resolve())
    fds = [int(fd) for fd in os.listdir("/proc/self/fd") if _readlink(f"/proc/self/fd/{fd}") == target]
    assert len(fds) == 1, fds
    full = os.open("/dev/full", os.O_WRONLY)
    os.dup2(full, fds[0])
    os.close(full)
    worker = outputs.worker
    during.update(
        take=take,
        at=time.monotonic(),
        frames=take.frames_written,
        poses=worker.stats.poses_out if worker else 0,
    )


def _readlink(path: str) -> str:
    try:
        return os.readlink(path)
    except OSError:
        return ""


def test_disk_full_while_recording_stops_recording_and_live_output_continues(
    tmp_path: Path, pipelines: list[SpyPipeline], caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level("ERROR"):
        run = run_faulted(
            tmp_path,
            pipelines,
            8.0,
            2.0,
            probe=_fill_disk_when_recording,
            make_cfg=lambda port: fault_config(port, pose=True, record_dir=str(tmp_path / "rec")),
        )
    take: BvhSink = run.during["take"]
    assert take.write_errors == 1 and os.strerror(errno.ENOSPC) in take.error
    assert any("recording stopped" in r.getMessage() for r in caplog.records)
    assert (
        run.during["frames"] <= take.frames_written <= run.during["frames"] + 30
    )  # at most the chunk in flight
    worker = run.outputs.worker
    assert worker is not None and worker.stats.errors == 0
    assert worker.stats.poses_out >= run.during["poses"] + 45  # live pose output went on (1.5 s+ of data)
    # ... and so did telemetry: every frame after the fault reached the receiver, up to the run's last one. (How
    # many that is depends on when the take had its 30 frames on a loaded machine, so no fixed count.)
    at = run.during["at"]
    later = [m.args[0] for m in run.rx.messages if m.address == "/loco/frame" and m.arrival_s > at]
    assert len(later) >= 15 and later[-1] == run.stats.frames_out - 1
    assert np.all(np.diff(later) == 1), "telemetry frames went missing after the disk filled"
    text = take.path.read_text()  # the partial take stays a valid BVH: the count matches the rows on disk
    count = int(text.split("Frames:")[1].split()[0])
    rows = [r for r in text.split("Frame Time:")[1].splitlines()[1:] if r.strip()]
    assert count == take.frames_written == len(rows) >= 30
    assert all(len(r.split()) == 69 for r in rows)


def test_read_only_card_at_start_up_streams_poses_without_recording(
    tmp_path: Path, pipelines: list[SpyPipeline], monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
) -> None:  # fmt: skip
    """The backpack boots with its SD card read-only (or full): the take cannot even be created. The run must
    not stop (exit 2, never restarted by systemd): it streams poses without recording, as after a full disk
    mid-take. Injected (mkdir fails with EROFS), not a chmod'ed folder: root ignores permissions."""
    folder = tmp_path / "rec"
    mkdir = Path.mkdir

    def refuse(self: Path, *args: Any, **kwargs: Any) -> None:
        if self == folder or folder in self.parents:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(self))
        mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", refuse)

    def live(port: int) -> EdgeConfig:
        cfg = fault_config(port, pose=True, record_dir=str(folder))
        return replace(cfg, source=replace(cfg.source, url="serial:/dev/insole-bridge"))  # what the service runs

    with caplog.at_level("ERROR"):
        run = run_faulted(tmp_path, pipelines, 6.0, 2.0, make_cfg=live)
    rec = run.outputs.recording
    assert rec is not None and rec.takes == [] and rec.write_errors == 1 and rec.active is None
    assert rec.last_error is not None and str(folder) in rec.last_error
    errors = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert any(str(folder) in e and os.strerror(errno.EROFS) in e for e in errors), errors
    worker = run.outputs.worker
    assert worker is not None and worker.stats.errors == 0 and worker.stats.poses_out >= 100
    # The live poses reached the receiver (the old code exited 2 at start-up: none). How many depends on the
    # box's load, not on the card: a busy CI core once made the worker restart its history at the start
    # (frames 25-29 live, then 70 on: 55 live of 180, where a quiet run sends ~125).
    assert len(run.rx.values("/loco/pose/frame")) >= 30
    assert edge.run._summary(live(9000), run.stats, run.source, run.outputs)["recording"]["errors"] == 1
    assert not folder.exists()
