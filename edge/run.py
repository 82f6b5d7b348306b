"""``edge-run``: the only module that wires every stage (STYLE R1).

source -> samples -> orientation -> aligner/window -> [model -> pose -> smoothing -> foot lock] -> sinks.
The I/O thread reads the source, runs orientation and the aligner and sends telemetry; every ``hop_frames``
frames it hands the newest window to the pose worker thread (edge/pose_worker.py), which runs the model and
the pose sinks, one pose per frame. Ingest never waits for inference. The I/O thread also polls the OSC
control input (edge/control.py, off by default), pings the systemd watchdog (only while the pose worker is
alive: :class:`WatchdogGate`) and, once per status period, sends the run status (edge/status.py) to stderr,
OSC and systemd.

Exit codes: 0 the source ended (or ``run.duration_s``, ``run.idle_exit_s``), 130 a stop signal, 1 a runtime
error (e.g. a source that could not be opened), 2 a config or model error that restarting cannot fix
(deploy/step2motion-edge.service does not restart on it: RestartPreventExitStatus=2). A recording folder that
cannot be written at start-up (a read-only or full SD card) is no exit 2 for a live source: the run streams
without recording, as after a write error mid-take (logged, DEGRADED, the summary's ``recording.errors``); only
an offline job whose only output is the recording exits 2 at once (:func:`recording_required`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from edge.cli import folder_problem
from edge.config import EdgeConfig, load_config
from edge.control import ControlCommand, ControlServer
from edge.errors import ConfigError, EdgeError, ModelArtifactError, SourceError
from edge.foot_odometry import FootOdometry
from edge.gait_report import GaitReportBuilder
from edge.i2c.bus import I2cBus, open_bus
from edge.i2c.devices import I2cPoller
from edge.kinematics import PoseSolver
from edge.model import PoseModel
from edge.orientation import OrientationFilter
from edge.pelvis_heading import PelvisHeading
from edge.pose_filter import PoseFinish
from edge.pose_stream import StreamingPoseEstimator
from edge.pose_worker import PoseSinkFn, PoseWorker
from edge.recording import RecordingControl
from edge.samples import InsoleSample
from edge.sd_notify import SystemdNotifier
from edge.sinks.osc_loco_sink import LocoOscSink
from edge.sinks.osc_pose_sink import LocoPoseSink
from edge.sinks.osc_transport import OscSender
from edge.sinks.osc_vmc_sink import VmcSink
from edge.sinks.osc_vrchat_sink import VrchatSink
from edge.sources import InsoleSource, bundled_recording, check_source, open_source
from edge.status import RuntimeStatus, status_messages
from edge.window import AlignedFrame, FootAligner, InsoleWindow, WindowBuffer, foot_vector

log = logging.getLogger("edge.run")

# The pose worker counts as hung once work has waited on it this many hop periods with none finished (and at
# least one watchdog ping interval: pose_stall_limit_s); 5 s at the default 5 frames per hop at 30 Hz. A hop's
# inference takes tens of ms on a Pi 4, well under one hop period, so a live worker never comes near it, while
# the margin absorbs a slow first window, a recording's write stalling on the SD card or a core throttled by
# heat: a false restart costs more than a few seconds more before a real hang is restarted (within about the
# limit + WatchdogSec).
POSE_STALL_HOPS = 30


@dataclass
class RunStats:
    """What a run did, for the status line and the exit summary."""

    samples_in: list[int] = field(default_factory=lambda: [0, 0])
    frames_out: int = 0
    degraded_frames: int = 0
    stale_frames: list[int] = field(default_factory=lambda: [0, 0])  # per foot [left, right]
    implausible: list[int] = field(default_factory=lambda: [0, 0])  # samples dropped by is_plausible, per foot
    data_start_s: float | None = None
    data_end_s: float = 0.0
    gait: GaitReportBuilder | None = None  # the run's strides (the pipeline's, edge/gait_report.py)

    @property
    def data_duration_s(self) -> float:
        return 0.0 if self.data_start_s is None else self.data_end_s - self.data_start_s


class Pipeline:
    """The stages after the source; ``process`` takes samples and returns the frames they completed."""

    def __init__(self, cfg: EdgeConfig) -> None:
        self.cfg = cfg
        self.orientation = OrientationFilter(cfg.orientation)
        self.odometry = FootOdometry(cfg.odometry)
        self.aligner = FootAligner(cfg.window)
        self.windows = WindowBuffer(cfg.window)
        self.gait = GaitReportBuilder(cfg.gait)
        self.stats = RunStats(gait=self.gait)
        self.last_stale = [False, False]  # per foot: the newest frame held that foot's values (no data)
        # Of the last process() call, per device clock reset: frames[k] is the new time base's first frame ->
        # the old base's last window (WindowBuffer.append), for its last poses (run()).
        self.ended_bases: dict[int, InsoleWindow] = {}

    def process(self, samples: list[InsoleSample]) -> list[AlignedFrame]:
        """The frames ``samples`` completed, oldest first, added to :attr:`windows` (and :attr:`ended_bases`)."""
        frames: list[AlignedFrame] = []
        self.ended_bases = {}
        for sample in samples:
            if not sample.is_plausible():
                self.stats.implausible[sample.side.index] += 1
                continue  # NaN/out-of-range/corrupt values: counted here, never fed to the filters
            state = self.orientation.update(sample)
            self.stats.samples_in[sample.side.index] += 1
            if self.stats.data_start_s is None:
                self.stats.data_start_s = sample.t_s
            self.stats.data_end_s = max(self.stats.data_end_s, sample.t_s)
            track = self.odometry.update(state)
            self.gait.update(state, track)
            frames.extend(self.aligner.push(sample.side, sample.t_s, foot_vector(state, track)))
        for k, frame in enumerate(frames):
            ended = self.windows.append(frame)
            if ended is not None:
                self.ended_bases[k] = ended
            self.stats.frames_out += 1
            self.stats.degraded_frames += int(frame.degraded)
            for i in (0, 1):
                self.stats.stale_frames[i] += int(frame.stale[i])
                self.last_stale[i] = bool(frame.stale[i])
        return frames


@dataclass
class Outputs:
    """Every sink of a run, built from the config before the source is opened."""

    telemetry: LocoOscSink | None = None
    status: OscSender | None = None  # /loco/status/... heartbeat
    pose_sinks: list[Any] = field(default_factory=list)
    recording: RecordingControl | None = None  # also in pose_sinks
    worker: PoseWorker | None = None
    i2c: I2cPoller | None = None  # pelvis IMU and/or battery gauge, when found
    pelvis: PelvisHeading | None = None  # the worker's heading stage, when a pelvis IMU is fused

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()
        if self.i2c is not None:
            self.i2c.close()
        for sink in self.pose_sinks:
            sink.close()
        for sender in (self.telemetry, self.status):
            if sender is not None:
                sender.close()


def is_replay(cfg: EdgeConfig) -> bool:
    """The source is a file (``replay:FILE``, or "" for the bundled recording), not a live insole stream."""
    return cfg.source.url == "" or cfg.source.url.startswith("replay:")


def live_output(cfg: EdgeConfig) -> bool:
    """The run sends something besides the recording: OSC (pose, telemetry or the status heartbeat), VRChat, VMC."""
    osc = bool(cfg.osc.host) and (cfg.osc.pose or cfg.osc.telemetry or cfg.osc.status)
    return osc or bool(cfg.vrchat.host) or bool(cfg.vmc.host)


def recording_required(cfg: EdgeConfig) -> bool:
    """A start-up take that cannot be created ends the run at once (ConfigError: exit 2) instead of being left out.

    Only for an offline job whose only output is the recording: a replay (any ``--speed``) with no OSC, VRChat or
    VMC destination, e.g. ``edge-run --source replay:walk.txt --speed 0 --record takes``. It would produce nothing,
    and it can simply be run again once the folder is writable. Everything else goes on without the recording
    (logged, DEGRADED, the summary's ``recording.errors``: edge/recording.py), as after a write error mid-take:
    a live source (serial:, udp:) always, whatever its outputs (a backpack whose SD card is read-only or full
    must keep streaming, and exit 2 would keep systemd from ever restarting it; a take can still be started over
    OSC control once the card has room), and a replay with a live destination (``--demo``: the poses are wanted).
    """
    return bool(cfg.record.dir) and cfg.record.autostart and is_replay(cfg) and not live_output(cfg)


def build_outputs(
    cfg: EdgeConfig, threaded: bool = True, i2c_bus_factory: Callable[[int], I2cBus] = open_bus
) -> Outputs:
    """Telemetry sink, status heartbeat, pose sinks, the model worker (when any pose sink is on) and the I2C
    poller (``i2c_bus_factory``: the real bus, or a software twin such as edge/i2c/fake_bus.py in tests).
    A start-up take that cannot be created is logged and counted, and the run goes on without it, unless the
    recording is the run's only output (:func:`recording_required`).

    Raises:
        ModelArtifactError: a pose sink is on but the model directory is missing, corrupt or incompatible.
        ConfigError: the recording is required (:func:`recording_required`) and its folder cannot be written.
    """
    out = Outputs()
    if cfg.osc.host and cfg.osc.telemetry:
        out.telemetry = LocoOscSink(cfg.osc)
    if cfg.osc.host and cfg.osc.status:
        out.status = OscSender(cfg.osc.host, cfg.osc.port)
    solver = PoseSolver()
    if cfg.osc.host and cfg.osc.pose:
        out.pose_sinks.append(LocoPoseSink(cfg.osc, cfg.gait, solver))
    if cfg.vrchat.host:
        out.pose_sinks.append(VrchatSink(cfg.vrchat, solver))
    if cfg.vmc.host:
        out.pose_sinks.append(VmcSink(cfg.vmc, solver))
    if cfg.record.dir:
        out.recording = RecordingControl(cfg.record, cfg.window.rate_hz, autostart=cfg.record.autostart,
                                         required=recording_required(cfg))  # fmt: skip
        out.pose_sinks.append(out.recording)
    out.i2c = I2cPoller.from_config(cfg.i2c, i2c_bus_factory)  # None: off, no bus, or nothing on it
    if out.pose_sinks:
        model = PoseModel.from_config(cfg.model, cfg.window)
        live: list[PoseSinkFn] = [sink.send for sink in out.pose_sinks if sink is not out.recording]
        record: list[PoseSinkFn] = [out.recording.send] if out.recording is not None else []
        estimator = StreamingPoseEstimator(model, cfg.odometry)
        estimator.warm_up()  # now, while the first window fills, not in the first pose's latency
        log.info("mirror average: pose %s, root %s", ("on, second thread" if estimator.mirror_concurrent else "on")
                 if estimator.mirror_pose else "off", "on" if cfg.model.mirror_root else "off")  # fmt: skip
        if out.i2c is not None and out.i2c.has_pelvis and cfg.i2c.heading_fusion:
            out.pelvis = PelvisHeading(cfg.i2c, out.i2c, estimator)
        # A replay as fast as possible is offline work: every window waits its turn (lossless). Anything paced
        # by time drops the oldest waiting window instead, so the newest data always wins (edge/pose_worker.py).
        lossless = is_replay(cfg) and cfg.source.speed == 0
        out.worker = PoseWorker(estimator, PoseFinish(cfg), live, threaded=threaded, prepare=solver.prepare,
                                correct=out.pelvis.correct if out.pelvis else None, record_sinks=record,
                                lossless=lossless)  # fmt: skip
    if out.i2c is not None:
        out.i2c.start()
    return out


def pose_stall_limit_s(cfg: EdgeConfig, watchdog_interval_s: float | None) -> float:
    """Seconds the pose worker may hold pending work without finishing any before it counts as hung:
    ``POSE_STALL_HOPS`` hop periods, and at least one watchdog ping interval (None: no watchdog)."""
    hop_s = cfg.model.hop_frames / cfg.window.rate_hz
    return max(POSE_STALL_HOPS * hop_s, watchdog_interval_s or 0.0)


@dataclass
class WatchdogGate:
    """Pings systemd's watchdog every ``interval_s`` (None: no watchdog) from the I/O loop, only while the pose
    path is alive. The I/O loop keeps running when the pose worker hangs or its thread dies, so pinging from it
    alone would keep a service that makes no poses alive forever; instead a worker whose work has waited longer
    than ``stall_limit_s`` with none finished, or whose thread died, stops the pings and systemd restarts the
    service (WatchdogSec). An idle worker (no data: a sensor gap, before the first window) is alive, and so is
    one whose every window fails (a model that raises: the thread survives each error, counted in its stats):
    a restart would only loop on a model bug, so the pings go on and the status shows it instead
    (:attr:`edge.status.RuntimeStatus.poses_failing`: ``POSE ERRORS n``, DEGRADED).
    ``problem``: why the pose path is down ('' while it is up), logged once per outage and shown in the status.
    """

    notifier: SystemdNotifier
    interval_s: float | None
    worker: PoseWorker | None
    stall_limit_s: float
    last_ping_s: float = -math.inf  # ``now_s`` clock
    problem: str = ""

    def update(self, now_s: float) -> str:
        """Check the pose worker, ping if it is alive and a ping is due; returns ``problem``."""
        problem = self._pose_problem()
        if problem and not self.problem:
            if self.interval_s is not None:
                log.error("%s: no poses; systemd watchdog pings stop (restart after WatchdogSec)", problem)
            else:
                log.error("%s: no poses (no systemd watchdog to restart the run)", problem)
        elif self.problem and not problem:
            log.warning("pose worker working again (was: %s); watchdog pings resume", self.problem)
        self.problem = problem
        if self.interval_s is not None and not problem and now_s - self.last_ping_s >= self.interval_s:
            self.notifier.watchdog()
            self.last_ping_s = now_s
        return problem

    def _pose_problem(self) -> str:
        if self.worker is None:
            return ""
        health = self.worker.health()
        if health.dead:
            return f"pose worker dead ({health.error})"
        if health.pending_s > self.stall_limit_s:
            return f"pose worker hung: work pending {health.pending_s:.1f} s (limit {self.stall_limit_s:.1f} s)"
        return ""


class StatusTracker:
    """Takes a :class:`RuntimeStatus` snapshot per status period: rates over the period, counters so far. Logs
    when the pose windows start failing (a period with errors and not one pose: ``poses_failing``) and when poses
    come again: the worker logs only its 1st, 10th and 100th error."""

    def __init__(self, source: InsoleSource, pipe: Pipeline, outputs: Outputs) -> None:
        self.source, self.pipe, self.outputs = source, pipe, outputs
        self.start_s = time.monotonic()
        self._last_s = self.start_s
        self._last = (
            list(pipe.stats.samples_in),
            pipe.stats.frames_out,
            0,
            0,
            0,
        )  # samples, frames, poses, e2e n, pose worker errors
        self.seq = 0
        self._failing = False  # the last snapshot had poses_failing

    def _silent(self, foot: int, samples: int) -> bool:
        """That insole is silent now: its newest frame was held, or none of its samples came this period."""
        return self.pipe.last_stale[foot] or samples == self._last[0][foot]

    def snapshot(self, pose_problem: str = "") -> RuntimeStatus:
        """``pose_problem``: why no poses are made now ('' when they are; :class:`WatchdogGate`)."""
        now = time.monotonic()
        dt = max(now - self._last_s, 1e-9)
        st, h, w = self.pipe.stats, self.source.health, self.outputs.worker
        poses = w.stats.poses_out if w is not None else 0
        errors = w.stats.errors if w is not None else 0
        e2e = w.stats.end_to_end_s if w is not None else []
        # counted, not len(): the list is trimmed to its newest 20000, after which its length stays put
        n_e2e = w.stats.end_to_end_count if w is not None else 0
        new = min(n_e2e - self._last[3], len(e2e))
        recent = e2e[-new:] if new > 0 else []
        rec = self.outputs.recording
        battery = self.outputs.i2c.latest_battery() if self.outputs.i2c is not None else None
        status = RuntimeStatus(
            seq=self.seq,
            uptime_s=now - self.start_s,
            data_s=st.data_duration_s,
            input_rate_hz=(
                (st.samples_in[0] - self._last[0][0]) / dt,
                (st.samples_in[1] - self._last[0][1]) / dt,
            ),
            frame_rate_hz=(st.frames_out - self._last[1]) / dt,
            pose_rate_hz=(poses - self._last[2]) / dt,
            frames=st.frames_out,
            lost=(h.lost[0], h.lost[1]),
            duplicates=(h.duplicates[0], h.duplicates[1]),
            rejected=h.rejected,
            reconnects=h.reconnects,
            stale=(self._silent(0, st.samples_in[0]), self._silent(1, st.samples_in[1])),
            pose_windows_dropped=w.stats.windows_dropped if w is not None else 0,
            latency_p99_ms=float(np.percentile(recent, 99)) * 1e3 if len(recent) else 0.0,
            battery_v=battery.voltage_v if battery is not None else -1.0,
            battery_pct=battery.soc_pct if battery is not None else -1.0,
            recording=rec is not None and rec.active is not None,
            record_errors=rec.write_errors if rec is not None else 0,
            pelvis=self.outputs.pelvis.state_code if self.outputs.pelvis is not None else 0,
            pose_problem=pose_problem,
            pose_errors=errors - self._last[4],
        )
        self._last_s, self._last = now, (list(st.samples_in), st.frames_out, poses, n_e2e, errors)
        self.seq += 1
        if status.poses_failing and not self._failing:
            log.error("pose windows failing: %d errors and no pose in the last %.1f s (the watchdog keeps pinging: "
                      "a restart would not fix the model)", status.pose_errors, dt)  # fmt: skip
            self._failing = True
        elif self._failing and status.pose_rate_hz > 0.0:
            log.warning("poses again (%d pose worker errors so far)", errors)
            self._failing = False
        return status


def _open_with_retry(cfg: EdgeConfig, source: InsoleSource, notifier: SystemdNotifier) -> None:
    """Open ``source``; with ``run.open_retry_s`` keep retrying (the bridge may be plugged in after boot),
    pinging the systemd watchdog meanwhile. Raises the last SourceError when the retry time is used up."""
    deadline = None if cfg.run.open_retry_s < 0 else time.monotonic() + cfg.run.open_retry_s
    warned = False
    while True:
        try:
            source.open()
            return
        except SourceError as e:
            if deadline is not None and time.monotonic() >= deadline:
                raise
            if not warned:
                log.warning("%s: retrying every 1 s (run.open_retry_s = %s)", e, cfg.run.open_retry_s)
                warned = True
                # Started: waiting for hardware is this service's job, not a failed start (systemd would stop
                # and restart a unit that sends no READY within TimeoutStartSec: once a minute without a bridge)
                notifier.ready()
            notifier.status(f"waiting for the source: {e}")
            notifier.watchdog()
            time.sleep(1.0)


def _apply_command(command: ControlCommand, pipe: Pipeline, outputs: Outputs) -> None:
    if command.name == "calibrate":
        pipe.orientation.calibrate()
        if outputs.pelvis is not None:
            outputs.pelvis.request_calibration()
    elif command.name == "record_start":
        if outputs.recording is None:
            log.warning("OSC control record/start ignored: no record.dir configured")
        else:
            outputs.recording.start(command.take)
    elif command.name == "record_stop" and outputs.recording is not None:
        outputs.recording.stop()


def run(
    cfg: EdgeConfig,
    source: InsoleSource,
    outputs: Outputs,
    status: Callable[[str], None] | None = None,
    notifier: SystemdNotifier | None = None,
    stats: RunStats | None = None,
) -> RunStats:
    """Open ``source`` and run the pipeline until it ends or ``cfg.run.duration_s`` of data have passed.

    Once per ``run.status_period_s`` a :class:`RuntimeStatus` goes to ``status`` (the stderr line), to the
    OSC heartbeat and to systemd (``notifier``: READY once the source is open, WATCHDOG pings while the pose
    worker is alive (:class:`WatchdogGate`), STATUS).
    ``stats``: the counters to fill in (the caller still has them when the run is interrupted).
    """
    notifier = notifier if notifier is not None else SystemdNotifier({})
    pipe = Pipeline(cfg)
    if stats is not None:
        pipe.stats = stats
        stats.gait = pipe.gait
    if outputs.recording is not None:
        outputs.recording.gait = pipe.gait  # each take's <take>.gait.json
    hop = cfg.model.hop_frames
    frames_since_hop = 0
    control = ControlServer(cfg.control) if cfg.control.enabled else None
    watchdog_s = notifier.watchdog_interval_s()
    _open_with_retry(cfg, source, notifier)
    try:
        if control is not None:
            control.open()
        notifier.ready()
        tracker = StatusTracker(source, pipe, outputs)
        last_status = last_data = time.monotonic()
        gate = WatchdogGate(notifier, watchdog_s, outputs.worker, pose_stall_limit_s(cfg, watchdog_s),
                            last_ping_s=last_status)  # fmt: skip
        while not source.exhausted:
            batch = source.read(timeout_s=0.05)
            read_s = time.perf_counter()
            limit_reached = False
            if cfg.run.duration_s > 0 and batch:
                start = pipe.stats.data_start_s if pipe.stats.data_start_s is not None else batch[0].t_s
                kept = [s for s in batch if s.t_s - start <= cfg.run.duration_s]
                limit_reached, batch = len(kept) < len(batch), kept
            was_calibrated = pipe.orientation.calibrated
            frames = pipe.process(batch)
            if outputs.pelvis is not None and pipe.orientation.calibrated and not was_calibrated:
                outputs.pelvis.request_calibration()  # the auto calibration re-zeroed the insole heading
            mono = time.monotonic()
            if batch:
                last_data = mono
            elif cfg.run.idle_exit_s > 0 and mono - last_data >= cfg.run.idle_exit_s:
                log.info("no data for %.1f s: ending the run (run.idle_exit_s)", mono - last_data)
                break
            for frame in frames:
                if outputs.telemetry is not None:
                    outputs.telemetry.send_frame(frame, time.time())
            if outputs.worker is not None:
                # One pose leaves per aligned frame: the last frame of a hop submits its window (which releases
                # that hop's first pose), every other frame ticks the next one out. A read that completed several
                # hops (a fast replay, a stalled link catching up) submits each hop's own window, not only the
                # newest: otherwise the frames between them were never reconstructed. A device clock reset ends
                # the old time base as the stream's end does (below): its last window goes as final before the new
                # base's first frame, so its last frames get poses too, paced out by the next frames' ticks.
                for k, frame in enumerate(frames):
                    if k in pipe.ended_bases:
                        outputs.worker.end_time_base(pipe.ended_bases[k], read_s)
                    frames_since_hop += 1
                    window = pipe.windows.latest(back=len(frames) - 1 - k) if frames_since_hop >= hop else None
                    if window is not None:
                        outputs.worker.submit(window, read_s)
                        frames_since_hop = 0
                    else:
                        outputs.worker.tick(frame.t_s, read_s)
            if control is not None:
                for command in control.poll():
                    _apply_command(command, pipe, outputs)
            gate.update(mono)
            if mono - last_status >= cfg.run.status_period_s:
                _report(tracker.snapshot(gate.problem), outputs, status, notifier)
                last_status = mono
            if limit_reached:
                break
        # The stream ended: its last lookahead frames get their poses too. A stream that ended before its first
        # full window (since its start or a device clock reset) hands over the frames it has: the estimator
        # reads them once, padded as the model was trained on short takes (edge.pose_stream: Short stream).
        last_window = (pipe.windows.latest(min(len(pipe.windows), cfg.window.window_frames))
                       if outputs.worker is not None else None)  # fmt: skip
        if last_window is not None:
            outputs.worker.submit(last_window, time.perf_counter(), final=True)
        _report(tracker.snapshot(gate.update(time.monotonic())), outputs, status, notifier)
    finally:
        notifier.stopping()
        if control is not None:
            control.close()
        source.close()
    return pipe.stats


def _report(snapshot: RuntimeStatus, outputs: Outputs, status: Callable[[str], None] | None,
            notifier: SystemdNotifier) -> None:  # fmt: skip
    line = snapshot.line()
    if status is not None:
        status(line)
    notifier.status(line)
    if outputs.status is not None:
        outputs.status.send_bundle(status_messages(snapshot), time.time())


def _host_port(text: str, default_port: int | None, flag: str) -> tuple[str, int]:
    """HOST:PORT, HOST (with a default port), [IPv6]:PORT, [IPv6] or a bare IPv6 address -> (host, port)."""
    if text.startswith("["):  # [::1]:9000, [fe80::1%wlan0]
        host, sep, rest = text[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else ("" if rest else str(default_port or ""))
        if not sep or (rest and not rest.startswith(":")):
            host = ""
    elif text.count(":") > 1:  # a bare IPv6 address has no port: brackets say where the port begins
        host, port = text, str(default_port) if default_port else ""
    else:
        host, sep, port = text.rpartition(":")
        if not sep:
            host, port = text, str(default_port) if default_port else ""
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"{flag} {text!r}: expected HOST:PORT (or [IPv6]:PORT) with a port 1..65535")
    return host, int(port)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="edge-run", description=__doc__.split("\n")[0])
    p.add_argument("--source", help="serial:PORT | udp:PORT | udp:HOST:PORT | replay:FILE (default: bundled)")
    p.add_argument("--osc", metavar="HOST:PORT", help="creative /loco/... OSC (pose; + --telemetry)")
    p.add_argument("--telemetry", action="store_true", help="per-foot /loco/foot/... telemetry on --osc")
    p.add_argument("--no-pose", action="store_true", help="telemetry only: no model, no /loco pose messages")
    p.add_argument("--vrchat", metavar="HOST[:PORT]", help="VRChat OSC trackers (default port 9000)")
    p.add_argument("--vmc", metavar="HOST[:PORT]", help="VMC protocol performer (default port 39539)")
    p.add_argument("--record", metavar="DIR", help="record the session: BVH + PNG summary in DIR")
    p.add_argument(
        "--model", metavar="DIR", help="model directory with manifest.json (default: models/default)"
    )
    p.add_argument("--steps", type=int, help="denoising steps K per hop")
    p.add_argument("--threads", type=int, help="onnxruntime threads")
    p.add_argument("--speed", type=float, help="replay/sim pacing: N x real time (0 = as fast as possible)")
    p.add_argument("--duration", type=float, help="stop after S seconds of data")
    p.add_argument("--config", help="TOML override file (see deploy/edge.example.toml)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="config override")
    p.add_argument("--demo", action="store_true",
                   help="bundled recording -> OSC pose+telemetry on 127.0.0.1:9000, BVH+PNG in out/demo")  # fmt: skip
    p.add_argument("--bench", action="store_true", help="latency/throughput benchmark; JSON on the last line")
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.add_argument("--check-config", action="store_true", help="validate the config and exit (0 OK, 2 error)")
    return p


def config_from_args(args: argparse.Namespace) -> EdgeConfig:
    """The config file + --set overrides, then the explicit flags (flags win)."""
    cfg = load_config(args.config, args.set)
    if args.demo:
        cfg = replace(cfg, osc=replace(cfg.osc, host="127.0.0.1", telemetry=True),
                      record=replace(cfg.record, dir=cfg.record.dir or "out/demo"))  # fmt: skip
    src = replace(cfg.source, url=args.source if args.source is not None else cfg.source.url)
    if args.speed is not None:
        src = replace(src, speed=args.speed)
    cfg = replace(cfg, source=src)
    if args.osc:
        host, port = _host_port(args.osc, None, "--osc")
        cfg = replace(cfg, osc=replace(cfg.osc, host=host, port=port))
    if args.telemetry:
        cfg = replace(cfg, osc=replace(cfg.osc, telemetry=True))
        if not cfg.osc.host:
            raise ConfigError("--telemetry: goes to the --osc HOST:PORT (or osc.host), and none is given")
    if args.no_pose:
        cfg = replace(cfg, osc=replace(cfg.osc, pose=False))
    if args.vrchat:
        host, port = _host_port(args.vrchat, 9000, "--vrchat")
        cfg = replace(cfg, vrchat=replace(cfg.vrchat, host=host, port=port))
    if args.vmc:
        host, port = _host_port(args.vmc, 39539, "--vmc")
        cfg = replace(cfg, vmc=replace(cfg.vmc, host=host, port=port))
    if args.record:
        cfg = replace(cfg, record=replace(cfg.record, dir=args.record))
    model = cfg.model
    if args.model:
        model = replace(model, dir=args.model)
    if args.steps is not None:
        model = replace(model, steps=args.steps)
    if args.threads is not None:
        model = replace(model, threads=args.threads)
    cfg = replace(cfg, model=model)
    if args.duration is not None:
        cfg = replace(cfg, run=replace(cfg.run, duration_s=args.duration))
    return cfg


def _summary(cfg: EdgeConfig, stats: RunStats, source: InsoleSource, outputs: Outputs) -> dict[str, Any]:
    summary: dict[str, Any] = {
        "source": cfg.source.url or f"replay:{bundled_recording()}",
        "data_s": round(stats.data_duration_s, 3),
        "samples": stats.samples_in,
        "frames": stats.frames_out,
        "degraded_frames": stats.degraded_frames,
        "stale_frames": stats.stale_frames,
        "implausible_samples": stats.implausible,
        "health": source.health.as_dict(),
    }
    if stats.gait is not None:
        summary["gait"] = stats.gait.report().as_dict()
    if outputs.telemetry is not None:
        summary["osc_datagrams"] = outputs.telemetry.sender.datagrams_sent
        summary["osc_errors"] = outputs.telemetry.sender.send_errors
    if outputs.worker is not None:
        w = outputs.worker.stats
        summary["poses"] = w.poses_out
        summary["pose_windows"] = {"in": w.windows_in, "dropped": w.windows_dropped, "errors": w.errors}
        summary["poses_backlog"] = w.poses_backlog  # of "poses": recorded only, not sent live (edge.pose_worker)
        est = outputs.worker.estimator
        summary["root"] = {"held_frames": est.held_frames, "nonfinite_steps": est.nonfinite_steps}
    if outputs.status is not None:
        summary["status_datagrams"] = outputs.status.datagrams_sent
    if outputs.i2c is not None:
        summary["i2c"] = [dataclasses.asdict(s) for s in outputs.i2c.stats()]
    if outputs.pelvis is not None and outputs.pelvis.status is not None:
        summary["pelvis_heading"] = {"state": outputs.pelvis.status.state.value,
                                     "correction_deg": round(math.degrees(outputs.pelvis.status.correction_rad), 2)}  # fmt: skip
    if outputs.recording is not None:
        rec = outputs.recording
        summary["recording"] = {"takes": [str(p) for p in rec.takes], "errors": rec.write_errors,
                                "last_error": rec.last_error}  # fmt: skip
    return summary


class _StopSignals:
    """SIGINT and SIGTERM stop the run the same way: the first raises KeyboardInterrupt (sinks closed, the
    take finished, the summary printed, exit 130); any later one, which would cut that shutdown short (a BVH
    take without its last chunk and PNG, a traceback), is logged and ignored. systemd's TimeoutStopSec
    (SIGKILL) still ends a shutdown that hangs. Installed only on the main thread; :meth:`restore` puts the
    previous handlers back, or after a stop signal ignores both: the process is exiting, and the interpreter's
    own teardown resets Python handlers to the default (a signal then would still kill it: no exit 130)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: int | None = None
        self._previous: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}

    def _handle(self, signum: int, frame: object) -> None:
        if self.received is None:
            self.received = signum
            raise KeyboardInterrupt
        log.warning("%s: already stopping, ignored (the take is being finished)", signal.Signals(signum).name)

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler if self.received is None else signal.SIG_IGN)
        self._previous = {}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
        source = open_source(cfg.source.url, cfg)  # validates the URL before anything is opened
    except ConfigError as e:
        print(f"edge-run: {e}", file=sys.stderr)
        return 2
    if args.check_config:  # deploy/setup.sh runs this before (re)starting the service
        try:
            if cfg.osc.host and cfg.osc.pose or cfg.vrchat.host or cfg.vmc.host or cfg.record.dir:
                PoseModel.from_config(cfg.model, cfg.window)  # verifies the manifest and every file's sha256
        except ModelArtifactError as e:
            print(f"edge-run: {e}", file=sys.stderr)
            return 2
        # An unusable record.dir is reported whatever the outputs (a live run would go on without recording:
        # recording_required): this check runs while someone is there to fix it.
        problem = folder_problem(cfg.record.dir)
        if problem:
            print(f"edge-run: config record.dir = {cfg.record.dir!r}: {problem}", file=sys.stderr)
            return 2
        problem = check_source(source)  # a replay file that is missing or no text export (names file and line)
        if problem:
            print(f"edge-run: config source.url = {cfg.source.url!r}: {problem}", file=sys.stderr)
            return 2
        print(f"config OK: {args.config or 'defaults'}")
        return 0
    logging.basicConfig(level=cfg.run.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    if args.bench:
        from edge.bench import run_bench

        return run_bench(cfg)
    log.info("config: %s", json.dumps(cfg.as_dict(), sort_keys=True))
    stop = _StopSignals()
    try:
        return _main_run(cfg, args, source)
    except KeyboardInterrupt:  # before the run (loading the model): nothing was started yet
        return 130
    finally:
        stop.restore()


def _main_run(cfg: EdgeConfig, args: argparse.Namespace, source: InsoleSource) -> int:
    try:
        outputs = build_outputs(cfg)
    except (ConfigError, ModelArtifactError) as e:
        print(f"edge-run: {e}", file=sys.stderr)
        return 2
    status = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    notifier = SystemdNotifier()  # a no-op unless started by systemd (deploy/step2motion-edge.service)
    stats = RunStats()
    code = 0
    try:
        run(cfg, source, outputs, status, notifier, stats)
    except ConfigError as e:  # e.g. the control port is taken: restarting will not help (exit 2)
        print(f"edge-run: {e}", file=sys.stderr)
        return 2
    except EdgeError as e:
        print(f"edge-run: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # SIGINT (systemd's KillSignal, Ctrl-C) or SIGTERM: a normal stop
        code = 130
    finally:
        outputs.close()
        notifier.close()
    print(json.dumps(_summary(cfg, stats, source, outputs)))  # after a stop too: the journal keeps the run's
    return code


if __name__ == "__main__":
    sys.exit(main())
