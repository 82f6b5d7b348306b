"""``edge-run --bench``: per-stage latency, end-to-end latency, real-time factor and peak RSS.

Two passes over the bundled (or configured) recording, with the runtime's own stages:

1. **Compute** (as fast as possible, one thread, every stage timed with ``perf_counter``): ingest (text parse
   + source delivery, per sample), orientation, odometry, gait report and alignment (per sample), telemetry OSC
   (per frame),
   inference (model per hop: encoder + K denoising steps + displacement), pose sinks (smoothing + foot lock + /loco pose +
   VRChat + VMC encode and UDP send, per pose). ``compute_per_frame`` adds, per output frame, a hop's
   inference divided by the hop plus one pose's sinks plus the frame's share of ingest/orientation/alignment.
2. **Real time** (speed 1, the threaded pose worker as ``edge-run`` runs it, poses paced one per frame):
   ``end_to_end`` per pose, from the read of the sample that completed the pose's own frame to its last sink
   send (= ``data_delay_ms`` = (hop - 1 + lookahead) frames, plus processing), against the budget of 15 ms +
   (hop + lookahead) frames; ``processing`` per pose from the read of the sample that released it.

The last line printed is one JSON object. Pin it to one core: ``taskset -c 0 edge-run --bench --threads 1``.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import socket
import time
from dataclasses import replace
from typing import Any

import numpy as np

from edge.config import EdgeConfig
from edge.foot_odometry import FootOdometry
from edge.gait_report import GaitReportBuilder
from edge.kinematics import PoseSolver
from edge.model import PoseModel
from edge.orientation import OrientationFilter
from edge.pose_filter import PoseFinish
from edge.pose_stream import StreamingPoseEstimator, available_cpus, mirror_pose_plan
from edge.sinks.osc_loco_sink import LocoOscSink
from edge.sinks.osc_pose_sink import LocoPoseSink
from edge.sinks.osc_vmc_sink import VmcSink
from edge.sinks.osc_vrchat_sink import VrchatSink
from edge.sources import open_source
from edge.window import FootAligner, WindowBuffer, foot_vector


def _percentiles_ms(values_s: list[float]) -> dict[str, float]:
    if not values_s:
        return {"p50_ms": 0.0, "p95_ms": 0.0, "p99_ms": 0.0, "mean_ms": 0.0, "n": 0}
    a = np.asarray(values_s) * 1e3
    return {
        "p50_ms": round(float(np.percentile(a, 50)), 3),
        "p95_ms": round(float(np.percentile(a, 95)), 3),
        "p99_ms": round(float(np.percentile(a, 99)), 3),
        "mean_ms": round(float(a.mean()), 3),
        "n": int(a.size),
    }


def _bench_cfg(cfg: EdgeConfig, port: int, speed: float) -> EdgeConfig:
    """Every OSC sink on (to a local socket nobody reads), no recording, the given replay speed."""
    return replace(
        cfg,
        source=replace(cfg.source, speed=speed),
        osc=replace(cfg.osc, host="127.0.0.1", port=port, telemetry=True, pose=True),
        vrchat=replace(cfg.vrchat, host="127.0.0.1", port=port),
        vmc=replace(cfg.vmc, host="127.0.0.1", port=port),
        record=replace(cfg.record, dir=""),
    )


def _compute_pass(cfg: EdgeConfig, min_data_s: float) -> dict[str, Any]:
    times: dict[str, list[float]] = {k: [] for k in ("ingest", "orientation", "odometry", "gait", "align",
                                                     "telemetry", "inference", "pose_prepare", "pose_sinks")}  # fmt: skip
    model = PoseModel.from_config(cfg.model, cfg.window)
    telemetry = LocoOscSink(cfg.osc)
    solver = PoseSolver()
    pose_sinks = [
        LocoPoseSink(cfg.osc, cfg.gait, solver),
        VrchatSink(cfg.vrchat, solver),
        VmcSink(cfg.vmc, solver),
    ]
    data_s = wall_s = 0.0
    samples = frames = poses = 0
    hop_totals: list[tuple[float, int]] = []  # (inference + that hop's pose sinks, poses emitted)
    while data_s < min_data_s:
        t0 = time.perf_counter()
        source = open_source(cfg.source.url, cfg)
        source.open()
        parse_s = time.perf_counter() - t0
        orientation, aligner = OrientationFilter(cfg.orientation), FootAligner(cfg.window)
        odometry, gait = FootOdometry(cfg.odometry), GaitReportBuilder(cfg.gait)
        windows, estimator, lock = (
            WindowBuffer(cfg.window),
            StreamingPoseEstimator(model, cfg.odometry),
            PoseFinish(cfg),
        )
        estimator.warm_up()  # as edge-run does before its source opens: no cold first pass in the figures
        start, first_t, last_t, since_hop, reads = time.perf_counter(), None, None, 0, []
        while not source.exhausted:
            a = time.perf_counter()
            batch = source.read(0.0)
            reads.append((time.perf_counter() - a, len(batch)))
            for sample in batch:
                c = time.perf_counter()
                state = orientation.update(sample)
                d = time.perf_counter()
                track = odometry.update(state)
                e = time.perf_counter()
                gait.update(state, track)
                e2 = time.perf_counter()
                done = aligner.push(sample.side, sample.t_s, foot_vector(state, track))
                times["orientation"].append(d - c)
                times["odometry"].append(e - d)
                times["gait"].append(e2 - e)
                times["align"].append(time.perf_counter() - e2)
                first_t = sample.t_s if first_t is None else first_t
                last_t = sample.t_s
                for frame in done:
                    f = time.perf_counter()
                    telemetry.send_frame(frame, time.time())
                    times["telemetry"].append(time.perf_counter() - f)
                    windows.append(frame)
                    frames += 1
                    since_hop += 1
                    window = windows.latest() if since_hop >= cfg.model.hop_frames else None
                    if window is None:
                        continue
                    since_hop = 0
                    g = time.perf_counter()
                    out = estimator.update(window)
                    times["inference"].append(time.perf_counter() - g)
                    h = time.perf_counter()
                    locked = [lock.update(pose) for pose in out]
                    solver.prepare(locked)  # as the pose worker does: one batched rotation solve per hop
                    times["pose_prepare"].append(time.perf_counter() - h)
                    for pose in locked:
                        h = time.perf_counter()
                        for sink in pose_sinks:
                            sink.send(pose, time.time())
                        times["pose_sinks"].append(time.perf_counter() - h)
                    hop_totals.append((time.perf_counter() - g, len(out)))
                    poses += len(out)
            samples += len(batch)
        n = sum(k for _, k in reads) or 1
        times["ingest"].extend(dt / k + parse_s / n for dt, k in reads if k for _ in range(k))
        wall_s += time.perf_counter() - start + parse_s
        data_s += (last_t - first_t) if first_t is not None and last_t is not None else 0.0
        source.close()
        estimator.close()
        if first_t is None:
            break
    for sink in [telemetry, *pose_sinks]:
        sink.close()
    # Compute per output frame: a hop's model + pose-sink work shared by the poses it emitted, plus the
    # frame's share of ingest/orientation/odometry/gait report/alignment (~3.3 samples per frame at 100 -> 30 Hz)
    # and telemetry.
    fixed_s = sum(float(np.sum(times[k])) for k in ("ingest", "orientation", "odometry", "gait", "align",
                                                    "telemetry")) / max(
        frames, 1
    )
    per_frame = [total / n + fixed_s for total, n in hop_totals if n > 0]
    ingest_orient_s = float(np.sum(times["ingest"]) + np.sum(times["orientation"]))
    return {
        "data_s": round(data_s, 2),
        "samples": samples,
        "frames": frames,
        "poses": poses,
        "stages": {k: _percentiles_ms(v) for k, v in times.items()},
        "compute_per_frame": _percentiles_ms(per_frame),
        "realtime_factor": round(data_s / wall_s, 2) if wall_s else 0.0,
        "realtime_factor_ingest_orientation": round(data_s / ingest_orient_s, 1) if ingest_orient_s else 0.0,
        "output_rate_hz_capacity": round(poses / wall_s, 1) if wall_s else 0.0,
    }


def _realtime_pass(cfg: EdgeConfig, duration_s: float) -> dict[str, Any]:
    from edge.run import build_outputs, run  # run.py wires; the bench reuses its wiring for the live pass

    cfg = replace(cfg, run=replace(cfg.run, duration_s=duration_s))
    outputs = build_outputs(cfg)
    source = open_source(cfg.source.url, cfg)
    t0 = time.perf_counter()
    stats = run(cfg, source, outputs)
    outputs.close()
    wall = time.perf_counter() - t0
    w = outputs.worker.stats if outputs.worker is not None else None
    e2e = _percentiles_ms(w.end_to_end_s if w else [])
    # The acceptance budget: 15 ms of processing on top of the data delay the hop and lookahead impose.
    budget_ms = 15.0 + 1e3 * (cfg.model.hop_frames + cfg.model.lookahead_frames) / cfg.window.rate_hz
    return {
        "data_s": round(stats.data_duration_s, 2),
        "wall_s": round(wall, 2),
        "output_rate_hz": round(w.paced_rate_hz, 2) if w else 0.0,  # after the first window (2 s of data)
        "end_to_end": e2e,
        "end_to_end_budget_ms": round(budget_ms, 1),
        "end_to_end_within_budget": bool(e2e["n"]) and e2e["p99_ms"] <= budget_ms,
        "processing": _percentiles_ms(w.processing_s if w else []),
        "inference_threaded": _percentiles_ms(w.inference_s if w else []),
        "windows_dropped": w.windows_dropped if w else 0,
        "poses_late": w.poses_late if w else 0,
        "poses_backlog": w.poses_backlog if w else 0,  # start-up frames recorded only, not sent live
        "worker_errors": w.errors if w else 0,
        "data_delay_ms": round(1e3 * cfg.model.data_delay_frames / cfg.window.rate_hz, 1),
    }


def run_bench(cfg: EdgeConfig, min_data_s: float = 60.0, realtime_s: float = 15.0) -> int:
    """Run both passes and print their JSON; returns the process exit code."""
    sink_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink_sock.bind(("127.0.0.1", 0))
    sink_sock.setblocking(False)
    port = sink_sock.getsockname()[1]
    compute = _compute_pass(_bench_cfg(cfg, port, speed=0.0), min_data_s)
    realtime = _realtime_pass(_bench_cfg(cfg, port, speed=1.0), realtime_s) if realtime_s > 0 else {}
    sink_sock.close()
    result = {
        "bench": "edge-run",
        "machine": platform.machine(),
        "cpu_affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "model": {
            "dir": cfg.model.dir or "models/default",
            "steps": cfg.model.steps,
            "hop": cfg.model.hop_frames,
            "lookahead": cfg.model.lookahead_frames,
            "threads": cfg.model.threads,
            "precision": cfg.model.precision,
            # the mirror average as this process runs it ("auto" resolves by the CPUs it may use)
            "mirror_pose": dict(zip(("on", "concurrent"), mirror_pose_plan(cfg.model.mirror_pose, available_cpus()))),
            "mirror_root": cfg.model.mirror_root,
        },  # fmt: skip
        "compute": compute,
        "realtime": realtime,
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
    }
    print(json.dumps(result))
    return 0
