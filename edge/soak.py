"""``python -m edge.soak``: the soak benchmark — a long simulated session through the whole live runtime.

bridge-sim (in-process, on a pty) streams a 100 Hz recording (the bundled one looped, or the synthetic walk) at
``--speed`` x real time -> ``serial:`` source -> :func:`edge.run.run` with OSC telemetry + ``/loco`` pose to a
local UDP receiver and BVH recording into a temporary folder. While it runs it samples, every
``--rss-period-s`` of wall time, the process's resident memory (``VmRSS`` of ``/proc/self/status``, MB) and
files each pose's end-to-end latency (``PoseWorker.stats.end_to_end_s``, seconds) by the stream time at which it
was sent: the first and the last ``--latency-window-min`` of data.

Criteria (issue 6): RSS growth <= 5 MB, measured from the end of a warm-up (the first ``--warmup-min`` of
data: model arenas, ring buffers and latency lists fill up there) to the end of the run, and the largest
sample after the warm-up; p99 latency of the last window <= 1.2 x the first; zero crashes (run exceptions,
pose-worker errors, simulator errors, ERROR log records). Windows the model could not keep up with are
dropped by the worker (counted, reported, not a failure).

Default (the README command)::

    .venv/bin/python -m edge.soak --minutes 60 --speed 10     # ~6 min wall; JSON summary on the last line
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import socket
import sys
import tempfile
import threading
import time
import tracemalloc
from array import array
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Self

import numpy as np

from edge.config import EdgeConfig
from edge.moticon_export import read_moticon_export
from edge.run import Outputs, build_outputs, run
from edge.samples import InsoleSample
from edge.sinks.bvh_sink import BvhSink
from edge.sources import bundled_recording
from edge.sources.serial_source import SerialSource
from firmware_bridge.sim import BridgeSimulator, synthetic_samples

log = logging.getLogger("edge.soak")

RSS_GROWTH_LIMIT_MB = 5.0
P99_RATIO_LIMIT = 1.2
# The soak's data never pause: a link silent this long (wall s) ends the run, e.g. a dead simulator, whose
# error then fails the soak instead of leaving the run waiting for data forever.
IDLE_EXIT_S = 10.0


def rss_mb(field_name: str = "VmRSS") -> float:
    """``VmRSS`` (resident now) or ``VmHWM`` (peak) of this process from /proc/self/status, MB (1e6 bytes)."""
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith(field_name + ":"):
                return int(line.split()[1]) * 1024 / 1e6
    raise OSError(f"/proc/self/status: no {field_name} line (expected Linux procfs)")


def looped(samples: list[InsoleSample], rate_hz: float) -> Iterator[InsoleSample]:
    """``samples`` repeated forever, times shifted so the stream is continuous (period = span + 1 / rate)."""
    t0 = samples[0].t_s
    period = samples[-1].t_s - t0 + 1.0 / rate_hz
    k = 0
    while True:
        for s in samples:
            yield replace(s, t_s=s.t_s - t0 + k * period)
        k += 1


def soak_samples(kind: str, total_s: float) -> Iterable[InsoleSample]:
    """``total_s`` seconds (+ 5 s margin) of 100 Hz two-foot samples: ``bundled`` (looped) or ``synthetic``."""
    if kind == "synthetic":
        return synthetic_samples(total_s + 5.0)
    rec = read_moticon_export(bundled_recording())
    end_s = total_s + 5.0
    return itertools.takewhile(lambda s: s.t_s <= end_s, looped(rec.samples(), rec.rate_hz))


class BucketedSeconds(list[float]):
    """Stands in for a latency list (``PoseWorkerStats.end_to_end_s``): behaves as the list, and also files
    every appended value by ``clock()`` (stream seconds) into ``first`` (< ``window_s``) or ``last`` (>=
    ``total_s - window_s``). The worker may trim the list; the buckets keep their values (bounded by the windows).
    """

    def __init__(self, clock: Callable[[], float], total_s: float, window_s: float) -> None:
        super().__init__()
        self._clock, self._total_s, self._window_s = clock, total_s, window_s
        self.first, self.last = array("d"), array("d")

    def append(self, value: float) -> None:
        super().append(value)
        st = self._clock()
        if st < self._window_s:
            self.first.append(value)
        elif st >= self._total_s - self._window_s:
            self.last.append(value)

    def extend(self, values: Iterable[float]) -> None:
        for v in values:
            self.append(v)

    def __iadd__(self, values: Iterable[float]) -> Self:  # type: ignore[override,misc]
        self.extend(values)
        return self


class UdpCounter:
    """Binds 127.0.0.1:0 and counts datagrams and bytes on a thread (the OSC destination of the soak)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port: int = self.sock.getsockname()[1]
        self.datagrams = self.bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="soak-udp", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        buf = bytearray(65536)
        while not self._stop.is_set():
            try:
                n = self.sock.recv_into(buf)
            except TimeoutError:
                continue
            except OSError:
                return
            self.datagrams += 1
            self.bytes += n

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()


class ErrorCounter(logging.Handler):
    """Counts log records at ERROR or above (any logger), keeping the first few messages."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.count = 0
        self.first: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1
        if len(self.first) < 5:
            self.first.append(f"{record.name}: {record.getMessage()}"[:300])


@dataclass
class RssSample:
    wall_s: float  # since the soak started
    stream_s: float  # simulator stream time (data seconds)
    rss_mb: float


@dataclass
class SoakState:
    """What the monitor thread collects while the run goes on."""

    warmup_s: float
    rss: list[RssSample] = field(default_factory=list)
    monitor_errors: list[str] = field(default_factory=list)
    warm_snapshot: tracemalloc.Snapshot | None = None  # taken at the end of the warm-up (--tracemalloc)


def _monitor(
    sim: BridgeSimulator,
    state: SoakState,
    t0: float,
    period_s: float,
    stop: threading.Event,
    progress: Callable[[str], None] | None,
) -> None:
    while True:
        try:
            sample = RssSample(time.monotonic() - t0, sim.stream_time_s, rss_mb())
            state.rss.append(sample)
            if tracemalloc.is_tracing() and state.warm_snapshot is None and sample.stream_s >= state.warmup_s:
                state.warm_snapshot = tracemalloc.take_snapshot()
            if progress is not None:
                progress(
                    f"soak: wall {sample.wall_s:6.0f} s  data {sample.stream_s / 60:6.2f} min  "
                    f"rss {sample.rss_mb:6.1f} MB"
                )
        except Exception as e:  # noqa: BLE001 - reported in the JSON, never kills the soak
            state.monitor_errors.append(repr(e))
        if stop.wait(period_s):
            return


def _growth_sites(before: tracemalloc.Snapshot | None, top: int = 12) -> list[dict[str, Any]]:
    """The allocation sites (file:line) that grew most since ``before``: the leak hunt of ``--tracemalloc``."""
    if before is None or not tracemalloc.is_tracing():
        return []
    after = tracemalloc.take_snapshot()
    keep = [
        tracemalloc.Filter(False, tracemalloc.__file__),
        tracemalloc.Filter(False, "<frozen importlib._bootstrap>"),
    ]
    stats = after.filter_traces(keep).compare_to(before.filter_traces(keep), "lineno")
    return [
        {
            "site": f"{st.traceback[0].filename.rsplit('/', 2)[-1]}:{st.traceback[0].lineno}",
            "kb": round(st.size_diff / 1e3, 1),
            "blocks": st.count_diff,
        }
        for st in stats[:top]
    ]


def _pcts_ms(values: Iterable[float]) -> dict[str, float | int]:
    a = np.asarray(list(values), dtype=np.float64) * 1e3
    if a.size == 0:
        return {"n": 0, "p50_ms": 0.0, "p99_ms": 0.0}
    return {
        "n": int(a.size),
        "p50_ms": round(float(np.percentile(a, 50)), 3),
        "p99_ms": round(float(np.percentile(a, 99)), 3),
    }


def soak_config(port: int, record_dir: str, total_s: float) -> EdgeConfig:
    """Telemetry + /loco pose to 127.0.0.1:``port``, BVH recording (none if ``record_dir`` is ""), stop after
    ``total_s`` of data."""
    cfg = EdgeConfig()
    return replace(
        cfg,
        osc=replace(cfg.osc, host="127.0.0.1", port=port, telemetry=True, pose=True),
        record=replace(cfg.record, dir=record_dir),
        run=replace(cfg.run, duration_s=total_s, idle_exit_s=IDLE_EXIT_S),
    )


def soak(
    minutes: float,
    speed: float,
    source: str = "bundled",
    warmup_min: float = 2.0,
    latency_window_min: float = 5.0,
    rss_period_s: float = 10.0,
    progress: Callable[[str], None] | None = None,
    record: bool = True,
    trace_memory: bool = False,
) -> dict[str, Any]:
    """Run the soak and return its summary (the JSON printed by :func:`main`); see the module doc.

    ``trace_memory`` runs tracemalloc (slower) and adds the allocation sites that grew after the warm-up.
    """
    total_s = minutes * 60.0
    warmup_s = min(warmup_min * 60.0, total_s / 4)  # short smoke runs: a quarter of the data
    window_s = min(latency_window_min * 60.0, total_s / 2)
    errors = ErrorCounter()
    logging.getLogger().addHandler(errors)
    if trace_memory:
        tracemalloc.start()
    state, stop = SoakState(warmup_s), threading.Event()
    rx = UdpCounter()
    t0 = time.monotonic()
    rss_start = rss_mb()
    run_exceptions: list[str] = []
    stats = None
    with tempfile.TemporaryDirectory(prefix="edge-soak-") as tmp:
        cfg = soak_config(rx.port, str(Path(tmp) / "rec") if record else "", total_s)
        outputs: Outputs = build_outputs(cfg)
        sim = BridgeSimulator(
            soak_samples(source, total_s), link_path=Path(tmp) / "bridge", speed=speed
        ).start()
        latencies = BucketedSeconds(lambda: sim.stream_time_s, total_s, window_s)
        assert outputs.worker is not None  # pose is on: the soak needs the model
        outputs.worker.stats.end_to_end_s = latencies
        monitor = threading.Thread(
            target=_monitor,
            args=(sim, state, t0, rss_period_s, stop, progress),
            name="soak-monitor",
            daemon=True,
        )
        monitor.start()
        serial = SerialSource(sim.wait_ready(10.0), cfg.serial)
        try:
            stats = run(cfg, serial, outputs)
        except Exception as e:  # a crash is a soak result, reported in the JSON
            run_exceptions.append(repr(e))
            log.exception("soak: the run crashed")
        rss_end = rss_mb()
        state.rss.append(RssSample(time.monotonic() - t0, sim.stream_time_s, rss_end))
        stop.set()
        monitor.join(timeout=5.0)
        growth_sites = _growth_sites(state.warm_snapshot)
        if trace_memory:
            tracemalloc.stop()
        wall_s = time.monotonic() - t0
        worker = outputs.worker.stats
        bvh = _active_take(outputs)
        outputs.close()  # drains the recording: frames_written is final after this
        sim.stop()
        sim.join(5.0)
        time.sleep(0.2)  # the last datagrams
        rx.close()
    logging.getLogger().removeHandler(errors)
    after = [s.rss_mb for s in state.rss if s.stream_s >= warmup_s]
    rss_warm = after[0] if after else rss_end
    growth_end = rss_end - rss_warm
    growth_max = max(after) - rss_warm if after else 0.0
    first, last = _pcts_ms(latencies.first), _pcts_ms(latencies.last)
    ratio = round(last["p99_ms"] / first["p99_ms"], 3) if first["p99_ms"] and last["n"] else None
    n_errors = (
        len(run_exceptions)
        + worker.errors
        + int(sim.error is not None)
        + errors.count
        + len(state.monitor_errors)
    )
    data_s = stats.data_duration_s if stats is not None else 0.0
    health = serial.health.as_dict()
    passed = {
        "rss_growth": growth_max <= RSS_GROWTH_LIMIT_MB,
        "p99_ratio": ratio is not None and ratio <= P99_RATIO_LIMIT,
        "zero_crashes": n_errors == 0,
        # a run that idled out early measured less than asked (the duration stops it 1 frame after total_s)
        "all_data": data_s >= total_s - 1.0,
    }
    return {
        "minutes_of_data": round(data_s / 60.0, 3),
        "speed": speed,
        "source": source,
        "recording_on": record,
        "wall_s": round(wall_s, 1),
        "rss_mb": {
            "start": round(rss_start, 1),
            "after_warmup": round(rss_warm, 1),
            "end": round(rss_end, 1),
            # the kernel's per-thread RSS counters are synced lazily: VmHWM can read a little below a VmRSS
            # taken earlier, so the peak is at least every value reported here
            "peak": round(max(rss_mb("VmHWM"), rss_end, *(s.rss_mb for s in state.rss)), 1),
            "growth_end": round(growth_end, 2),
            "growth_max": round(growth_max, 2),
            "samples": len(state.rss),
            "basis": f"VmRSS after the first {warmup_s / 60:.2f} min of data (warm-up) to the end of the run "
            "(growth_end) and to the largest sample after the warm-up (growth_max, the criterion)",
        },
        "latency_end_to_end": {
            "window_min": round(window_s / 60.0, 2),
            "first": first,
            "last": last,
            "p99_ratio": ratio,
            "basis": "PoseWorker.stats.end_to_end_s per pose, filed by the stream time it was sent at",
        },
        "frames": stats.frames_out if stats is not None else 0,
        "poses": worker.poses_out,
        "windows": {"in": worker.windows_in, "dropped": worker.windows_dropped},
        "osc_datagrams": {
            "sent": _sent(outputs),
            "received": rx.datagrams,
            "send_errors": _send_errors(outputs),
        },
        "recording": {
            "frames": getattr(bvh, "frames_written", 0),
            "write_errors": getattr(bvh, "write_errors", 0),
        },
        "health": health,
        "tracemalloc_growth_after_warmup": growth_sites if trace_memory else None,
        "errors": {
            "total": n_errors,
            "run_exceptions": run_exceptions,
            "worker_errors": worker.errors,
            "sim_error": repr(sim.error) if sim.error is not None else None,
            "error_logs": errors.count,
            "first_error_logs": errors.first,
            "monitor_errors": state.monitor_errors,
        },
        "limits": {"rss_growth_mb": RSS_GROWTH_LIMIT_MB, "p99_ratio": P99_RATIO_LIMIT},
        "pass": {**passed, "all": all(passed.values())},
    }


def _active_take(outputs: Outputs) -> BvhSink | None:
    """The BVH take being written (through the switchable recording when the runtime has one)."""
    recording = getattr(outputs, "recording", None)
    if recording is not None:
        take = recording.active
        return take if isinstance(take, BvhSink) else None
    return next((s for s in outputs.pose_sinks if isinstance(s, BvhSink)), None)


def _senders(outputs: Outputs) -> list[Any]:
    """Every OSC sender of the run (telemetry, status heartbeat, pose sinks)."""
    out = [
        s.sender for s in [outputs.telemetry, *outputs.pose_sinks] if s is not None and hasattr(s, "sender")
    ]
    status = getattr(outputs, "status", None)
    return out + ([status] if status is not None and hasattr(status, "datagrams_sent") else [])


def _sent(outputs: Outputs) -> int:
    return sum(s.datagrams_sent for s in _senders(outputs))


def _send_errors(outputs: Outputs) -> int:
    return sum(s.send_errors for s in _senders(outputs))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m edge.soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="minutes of data (default 60)")
    ap.add_argument("--speed", type=float, default=10.0, help="N x real time (default 10)")
    ap.add_argument(
        "--source",
        choices=("bundled", "synthetic"),
        default="bundled",
        help="the bundled recording looped (default) or the synthetic walk",
    )
    ap.add_argument("--warmup-min", type=float, default=2.0, help="data minutes before RSS growth counts")
    ap.add_argument("--latency-window-min", type=float, default=5.0, help="first/last window for latency")
    ap.add_argument("--rss-period-s", type=float, default=10.0, help="RSS sampling period, wall s")
    ap.add_argument("--no-record", action="store_true", help="no BVH recording (RSS of the live path alone)")
    ap.add_argument("--tracemalloc", action="store_true", help="list the allocation sites that grew (slower)")
    ap.add_argument("--json-only", action="store_true", help="no progress lines on stderr")
    args = ap.parse_args(argv)
    if args.minutes <= 0 or args.speed <= 0:
        ap.error(f"--minutes {args.minutes} --speed {args.speed}: expected both > 0")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    progress = None if args.json_only else (lambda line: print(line, file=sys.stderr, flush=True))
    summary = soak(
        args.minutes,
        args.speed,
        args.source,
        args.warmup_min,
        args.latency_window_min,
        args.rss_period_s,
        progress,
        record=not args.no_record,
        trace_memory=args.tracemalloc,
    )
    print(json.dumps(summary))
    return 0 if summary["pass"]["all"] else 1


if __name__ == "__main__":
    sys.exit(main())
