"""``edge-run --bench``: per-stage latency and throughput on the bundled (or configured) recording.

Stages are timed separately with ``perf_counter``: ingest (text parse + source delivery, per sample),
orientation (per sample), alignment (per sample), sink (OSC encode + UDP send, per output frame). The run
is as fast as possible (speed 0), repeated until ``min_data_s`` of data went through. The last line printed
is one JSON object. Run it pinned to one core: ``taskset -c 0 edge-run --bench``.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import socket
import time
from dataclasses import replace

import numpy as np

from edge.config import EdgeConfig, OscConfig
from edge.orientation import OrientationFilter
from edge.sinks.osc_loco_sink import LocoOscSink
from edge.sources import open_source
from edge.window import FootAligner, foot_vector


def _percentiles_us(values_s: list[float]) -> dict[str, float]:
    if not values_s:
        return {"p50_us": 0.0, "p95_us": 0.0, "p99_us": 0.0, "n": 0}
    a = np.asarray(values_s) * 1e6
    return {
        "p50_us": round(float(np.percentile(a, 50)), 2),
        "p95_us": round(float(np.percentile(a, 95)), 2),
        "p99_us": round(float(np.percentile(a, 99)), 2),
        "mean_us": round(float(a.mean()), 2),
        "n": int(a.size),
    }


def run_bench(cfg: EdgeConfig, min_data_s: float = 120.0) -> int:
    """Run the benchmark and print its JSON; returns the process exit code."""
    cfg = replace(cfg, source=replace(cfg.source, speed=0.0))
    # A local UDP receiver that nobody reads keeps sendto() realistic without ICMP errors.
    sink_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink_sock.bind(("127.0.0.1", 0))
    sink = LocoOscSink(OscConfig(host="127.0.0.1", port=sink_sock.getsockname()[1], telemetry=True))
    t_ingest: list[float] = []
    t_orient: list[float] = []
    t_align: list[float] = []
    t_sink: list[float] = []
    data_s = wall_s = 0.0
    samples = frames = 0
    while data_s < min_data_s:
        t0 = time.perf_counter()
        source = open_source(cfg.source.url, cfg)
        source.open()
        parse_s = time.perf_counter() - t0
        orientation = OrientationFilter(cfg.orientation)
        aligner = FootAligner(cfg.window)
        run_start = time.perf_counter()
        first_t = last_t = None
        batch_samples = []
        while not source.exhausted:
            a = time.perf_counter()
            batch = source.read(0.0)
            b = time.perf_counter()
            batch_samples.append((b - a, len(batch)))
            for sample in batch:
                c = time.perf_counter()
                state = orientation.update(sample)
                d = time.perf_counter()
                done = aligner.push(sample.side, sample.t_s, foot_vector(state))
                e = time.perf_counter()
                t_orient.append(d - c)
                t_align.append(e - d)
                for frame in done:
                    f = time.perf_counter()
                    sink.send_frame(frame, time.time())
                    t_sink.append(time.perf_counter() - f)
                    frames += 1
                first_t = sample.t_s if first_t is None else first_t
                last_t = sample.t_s
            samples += len(batch)
        n = sum(k for _, k in batch_samples) or 1
        per_sample_parse = parse_s / n
        t_ingest.extend(dt / k + per_sample_parse for dt, k in batch_samples if k for _ in range(k))
        wall_s += time.perf_counter() - run_start + parse_s
        data_s += (last_t - first_t) if first_t is not None else 0.0
        source.close()
        if first_t is None:
            break
    sink.close()
    sink_sock.close()
    ingest_orient_s = sum(t_ingest) + sum(t_orient)
    result = {
        "bench": "ingest",
        "machine": platform.machine(),
        "cpu_affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "data_s": round(data_s, 2),
        "samples": samples,
        "frames": frames,
        "stages": {
            "ingest": _percentiles_us(t_ingest),
            "orientation": _percentiles_us(t_orient),
            "align": _percentiles_us(t_align),
            "sink_osc": _percentiles_us(t_sink),
        },
        "throughput_samples_per_s": round(samples / wall_s, 1) if wall_s else 0.0,
        "realtime_factor_total": round(data_s / wall_s, 1) if wall_s else 0.0,
        "realtime_factor_ingest_orientation": round(data_s / ingest_orient_s, 1) if ingest_orient_s else 0.0,
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
    }
    print(json.dumps(result))
    return 0
