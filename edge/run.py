"""``edge-run``: the only module that wires every stage (STYLE R1).

source -> samples -> orientation -> aligner/window -> sinks. One loop on one thread: a source read, then each
sample through orientation and the aligner, then every completed frame to the sinks.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from edge.config import EdgeConfig, OscConfig, load_config
from edge.errors import ConfigError, EdgeError
from edge.orientation import OrientationFilter
from edge.samples import InsoleSample
from edge.sinks.osc_loco_sink import LocoOscSink
from edge.sources import InsoleSource, bundled_recording, open_source
from edge.window import AlignedFrame, FootAligner, WindowBuffer, foot_vector

log = logging.getLogger("edge.run")


@dataclass
class RunStats:
    """What a run did, for the status line and the exit summary."""

    samples_in: list[int] = field(default_factory=lambda: [0, 0])
    frames_out: int = 0
    degraded_frames: int = 0
    stale_frames: list[int] = field(default_factory=lambda: [0, 0])  # per foot [left, right]
    data_start_s: float | None = None
    data_end_s: float = 0.0

    @property
    def data_duration_s(self) -> float:
        return 0.0 if self.data_start_s is None else self.data_end_s - self.data_start_s


class Pipeline:
    """The stages after the source; ``process`` takes samples and returns the frames they completed."""

    def __init__(self, cfg: EdgeConfig) -> None:
        self.cfg = cfg
        self.orientation = OrientationFilter(cfg.orientation)
        self.aligner = FootAligner(cfg.window)
        self.windows = WindowBuffer(cfg.window)
        self.stats = RunStats()

    def process(self, samples: list[InsoleSample]) -> list[AlignedFrame]:
        frames: list[AlignedFrame] = []
        for sample in samples:
            if not sample.is_plausible():
                continue  # NaN/saturated/corrupt values: the source counted it; never feed the filters
            state = self.orientation.update(sample)
            self.stats.samples_in[sample.side.index] += 1
            if self.stats.data_start_s is None:
                self.stats.data_start_s = sample.t_s
            self.stats.data_end_s = max(self.stats.data_end_s, sample.t_s)
            frames.extend(self.aligner.push(sample.side, sample.t_s, foot_vector(state)))
        for frame in frames:
            self.windows.append(frame)
            self.stats.frames_out += 1
            self.stats.degraded_frames += int(frame.degraded)
            for i in (0, 1):
                self.stats.stale_frames[i] += int(frame.stale[i])
        return frames


def _status_line(source: InsoleSource, pipe: Pipeline, wall_s: float) -> str:
    h = source.health
    s = pipe.stats
    rate = [n / wall_s if wall_s > 0 else 0.0 for n in s.samples_in]
    return (
        f"t={s.data_duration_s:7.2f}s in L/R {rate[0]:6.1f}/{rate[1]:6.1f} Hz "
        f"out {s.frames_out / wall_s if wall_s > 0 else 0.0:5.1f} Hz frames={s.frames_out} "
        f"lost L/R {h.lost[0]}/{h.lost[1]} dup {h.duplicates[0]}/{h.duplicates[1]} rej {h.rejected} "
        f"reconn {h.reconnects} stale L/R {pipe.aligner.stale_frames[0]}/{pipe.aligner.stale_frames[1]}"
    )


def run(
    cfg: EdgeConfig,
    source: InsoleSource,
    sinks: list[Callable[[AlignedFrame, float], None]],
    status: Callable[[str], None] | None = None,
) -> RunStats:
    """Open ``source`` and run the pipeline until it ends or ``cfg.run.duration_s`` of data have passed."""
    pipe = Pipeline(cfg)
    wall_start = last_status = last_data = time.monotonic()
    with source:
        while not source.exhausted:
            batch = source.read(timeout_s=0.05)
            limit_reached = False
            if cfg.run.duration_s > 0 and batch:
                start = pipe.stats.data_start_s if pipe.stats.data_start_s is not None else batch[0].t_s
                kept = [s for s in batch if s.t_s - start <= cfg.run.duration_s]
                limit_reached, batch = len(kept) < len(batch), kept
            frames = pipe.process(batch)
            mono = time.monotonic()
            if batch:
                last_data = mono
            elif cfg.run.idle_exit_s > 0 and mono - last_data >= cfg.run.idle_exit_s:
                log.info("no data for %.1f s: ending the run (run.idle_exit_s)", mono - last_data)
                break
            for frame in frames:
                now = time.time()
                for sink in sinks:
                    sink(frame, now)
            if status is not None and mono - last_status >= cfg.run.status_period_s:
                status(_status_line(source, pipe, mono - wall_start))
                last_status = mono
            if limit_reached:
                break
        if status is not None:
            status(_status_line(source, pipe, max(time.monotonic() - wall_start, 1e-9)))
    return pipe.stats


def _host_port(text: str, default_port: int | None, flag: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, str(default_port) if default_port else ""
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"{flag} {text!r}: expected HOST:PORT with a port 1..65535")
    return host, int(port)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="edge-run", description=__doc__.split("\n")[0])
    p.add_argument("--source", help="serial:PORT | udp:PORT | udp:HOST:PORT | replay:FILE (default: bundled)")
    p.add_argument("--osc", metavar="HOST:PORT", help="send /loco/... OSC bundles here")
    p.add_argument("--telemetry", action="store_true", help="include per-foot telemetry in /loco/...")
    p.add_argument("--speed", type=float, help="replay/sim pacing: N x real time (0 = as fast as possible)")
    p.add_argument("--duration", type=float, help="stop after S seconds of data")
    p.add_argument("--config", help="TOML override file (see deploy/edge.example.toml)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="config override")
    p.add_argument("--demo", action="store_true", help="bundled recording -> OSC telemetry on 127.0.0.1:9000")
    p.add_argument("--bench", action="store_true", help="latency/throughput benchmark; JSON on the last line")
    p.add_argument("--quiet", action="store_true", help="no status line")
    return p


def config_from_args(args: argparse.Namespace) -> EdgeConfig:
    cfg = load_config(args.config, args.set)
    if args.demo:
        cfg = replace(cfg, osc=replace(cfg.osc, host="127.0.0.1", telemetry=True))
    src = replace(cfg.source, url=args.source if args.source is not None else cfg.source.url)
    if args.speed is not None:
        src = replace(src, speed=args.speed)
    cfg = replace(cfg, source=src)
    if args.osc:
        host, port = _host_port(args.osc, None, "--osc")
        cfg = replace(cfg, osc=OscConfig(host=host, port=port, telemetry=args.telemetry or cfg.osc.telemetry))
    elif args.telemetry:
        cfg = replace(cfg, osc=replace(cfg.osc, telemetry=True))
    if args.duration is not None:
        cfg = replace(cfg, run=replace(cfg.run, duration_s=args.duration))
    return cfg


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
        source = open_source(cfg.source.url, cfg)  # validates the URL before anything is opened
    except ConfigError as e:
        print(f"edge-run: {e}", file=sys.stderr)
        return 2
    logging.basicConfig(level=cfg.run.log_level, format="%(levelname)s %(name)s: %(message)s")
    if args.bench:
        from edge.bench import run_bench

        return run_bench(cfg)
    log.info("config: %s", json.dumps(cfg.as_dict(), sort_keys=True))
    sinks: list[Callable[[AlignedFrame, float], None]] = []
    loco = LocoOscSink(cfg.osc) if cfg.osc.host else None
    if loco is not None:
        sinks.append(loco.send_frame)
    status = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        stats = run(cfg, source, sinks, status)
    except EdgeError as e:
        print(f"edge-run: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        if loco is not None:
            loco.close()
    summary = {
        "source": cfg.source.url or f"replay:{bundled_recording()}",
        "data_s": round(stats.data_duration_s, 3),
        "samples": stats.samples_in,
        "frames": stats.frames_out,
        "degraded_frames": stats.degraded_frames,
        "stale_frames": stats.stale_frames,
        "health": source.health.as_dict(),
        "osc_datagrams": loco.sender.datagrams_sent if loco else 0,
        "osc_errors": loco.sender.send_errors if loco else 0,
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
