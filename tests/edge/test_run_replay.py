"""edge-run end to end on a real Moticon export: replay -> orientation -> 30 Hz -> OSC telemetry."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from edge.config import ModelConfig
from edge.moticon_export import read_moticon_export
from edge.samples import Side
from edge.skeleton import JOINT_INDEX, JOINT_NAMES
from tests.osc_receiver import OscReceiver

DEMO = Path(__file__).resolve().parents[2] / "edge" / "data" / "demo_walk.txt"  # the bundled synthetic walk

FOOT_ADDRESSES = {
    "pressure": "f" * 16, "force": "f", "cop": "ff", "contact": "i", "quat": "ffff", "acc_world": "fff", "stale": "i",
    "position": "fff", "still": "i",
}  # fmt: skip


def run_edge(args: list[str], timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "edge.run", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)


def test_edge_run_replay_sends_one_frame_per_30hz_tick_and_left_force(moticon_exports: list[Path]) -> None:
    path = moticon_exports[0]
    rx = OscReceiver()
    try:
        proc = run_edge(["--source", f"replay:{path}", "--osc", f"127.0.0.1:{rx.port}", "--telemetry", "--speed", "20"])
        time.sleep(0.3)  # let the receiver thread drain the socket buffer
    finally:
        rx.close()
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "lost L/R" in proc.stderr  # the status line
    rec = read_moticon_export(path)
    duration = rec.frames[-1].t_s - rec.frames[0].t_s
    frames = rx.values("/loco/frame")
    assert abs(len(frames) - duration * 30) <= 2, (len(frames), duration)
    assert [f[0] for f in frames] == list(range(len(frames)))
    assert all(m.timetag > 1.6e9 for m in rx.messages[:50])  # timetags set (Unix time -> NTP)
    assert rx.bundles >= len(frames)  # one telemetry bundle per frame (+ the /loco pose bundles)
    for name, types in FOOT_ADDRESSES.items():
        for side in "lr":
            got = [m for m in rx.messages if m.address == f"/loco/foot/{side}/{name}"]
            assert len(got) == len(frames) and all(m.types == types for m in got), name
    # Left force equals the file's left total force at sample-aligned 30 Hz frames (every 3rd, t = k/10 s).
    t_left, ch_left = rec.foot_array(Side.LEFT)
    index = np.array([v[0] for v in frames])
    times = index / 30.0  # tick times; /loco/time carries the same as float32
    np.testing.assert_allclose([v[0] for v in rx.values("/loco/time")], times, atol=2e-3)
    force = np.array([v[0] for v in rx.values("/loco/foot/l/force")])
    stale = np.array([v[0] for v in rx.values("/loco/foot/l/stale")])
    by_time = dict(zip(np.round(t_left, 2), ch_left[:, 22], strict=True))
    checked = 0
    for k, f, s in zip(index, force, stale, strict=True):
        key = round(k / 30.0, 2)
        if not s and k % 3 == 0 and key in by_time:
            assert abs(f - by_time[key]) <= 1.0, (k, f, by_time[key])
            checked += 1
    assert checked > len(frames) // 3 - 30
    # And at every frame, the 30 Hz resampling of the file's left force (linear interpolation) within 1 N.
    ok = (~stale.astype(bool)) & (times >= t_left[0])
    ref = np.interp(times[ok], t_left, ch_left[:, 22])
    assert np.max(np.abs(ref - force[ok])) <= 1.0


def test_edge_run_duration_and_bad_source_errors(moticon_exports: list[Path], tmp_path: Path) -> None:
    proc = run_edge(["--source", f"replay:{moticon_exports[0]}", "--speed", "0", "--duration", "5", "--quiet",
                     "--record", str(tmp_path / "rec")])  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["data_s"] == 5.0 and abs(summary["frames"] - 150) <= 4
    # --speed 0 is offline work: reads of 512 samples complete several hops each, every hop's window is run
    # (none dropped), and the end of the data emits the lookahead's frames: a pose for every frame
    assert summary["poses"] == summary["frames"] and summary["pose_windows"]["dropped"] == 0
    # the recording starts standing still: the root hold keeps those frames' root steps out
    assert summary["root"]["held_frames"] > 30 and summary["root"]["nonfinite_steps"] == 0
    bad = run_edge(["--source", f"replay:{tmp_path / 'missing.txt'}"])
    assert bad.returncode == 1 and "missing.txt" in bad.stderr
    bad = run_edge(["--source", "tcp:1234"])
    assert bad.returncode == 2 and "unknown scheme 'tcp'" in bad.stderr
    header = [line for line in moticon_exports[0].read_text().splitlines() if line.startswith("#")]
    empty = tmp_path / "header_only.txt"
    empty.write_text("\n".join(header) + "\n")
    bad = run_edge(["--source", f"replay:{empty}", "--no-pose"])
    assert bad.returncode == 1 and f"{empty} holds no samples" in bad.stderr


def test_edge_run_records_the_start_up_backlog_and_streams_live_poses_from_the_first_paced_one(
    tmp_path: Path,
) -> None:
    """The first window finishes ~2 s of frames at once: the BVH gets every one of them, the live OSC pose
    stream starts at the first paced pose instead of a 50-pose burst (edge/pose_worker.py)."""
    rx = OscReceiver()
    try:
        proc = run_edge(["--osc", f"127.0.0.1:{rx.port}", "--record", str(tmp_path), "--speed", "2",
                         "--duration", "6", "--quiet"])  # fmt: skip
        time.sleep(0.3)
    finally:
        rx.close()
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    (bvh,) = summary["recording"]["takes"]
    frames_line = next(line for line in Path(bvh).read_text().splitlines() if line.startswith("Frames:"))
    recorded = int(frames_line.split()[1])
    live = [int(v[0]) for v in rx.values("/loco/pose/frame")]
    backlog = 60 - 5 - 5  # window - lookahead - hop of the default model config
    assert recorded == summary["poses"] > backlog + 60  # every pose made is recorded, from the stream's first frame
    assert live[0] == backlog and live == sorted(live) and len(live) == recorded - backlog
    assert summary["poses_backlog"] == backlog
    gait = json.loads(Path(bvh).with_suffix(".gait.json").read_text(encoding="utf-8"))  # the take's gait report
    assert 0 < gait["strides"] <= summary["gait"]["strides"] and gait["take"] == Path(bvh).stem


def test_the_low_latency_schedule_streams_every_frame_at_under_half_the_default_delay(tmp_path: Path) -> None:
    """README's low-latency schedule for a Pi (hop 3, lookahead 2: 4 frames = 133 ms of data delay instead of
    9): the model runs every third frame, every frame still gets one pose, in order, the live stream from the
    first paced one; edge-run --bench's data delay is the schedule's (edge.config.ModelConfig.data_delay_frames)."""
    rx = OscReceiver()
    schedule = ["--set", "model.hop_frames=3", "--set", "model.lookahead_frames=2"]
    try:
        proc = run_edge(["--osc", f"127.0.0.1:{rx.port}", "--record", str(tmp_path), "--speed", "2",
                         "--duration", "6", "--quiet", *schedule])  # fmt: skip
        time.sleep(0.3)
    finally:
        rx.close()
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    live = [int(v[0]) for v in rx.values("/loco/pose/frame")]
    backlog = 60 - 2 - 3  # window - lookahead - hop
    assert summary["poses_backlog"] == backlog and summary["poses"] > backlog + 90
    assert live[0] == backlog and live == list(range(backlog, backlog + len(live)))  # none lost, none repeated
    assert len(live) == summary["poses"] - backlog
    assert summary["pose_windows"]["in"] >= (summary["frames"] - 60) // 3  # a window every third frame
    assert ModelConfig(hop_frames=3, lookahead_frames=2).data_delay_frames == 4  # what --bench reports, 133 ms
    assert ModelConfig().data_delay_frames == 9


def _recorded_joints(summary: dict, s2m_bvh: Any) -> np.ndarray:
    """(F, 22, 3) the run's one recorded take through the training BVH reader's FK (canonical: Y up), m."""
    (bvh,) = summary["recording"]["takes"]
    motion = s2m_bvh.read_bvh(bvh)
    joints = [i for i, n in enumerate(motion.skeleton.names) if not n.endswith("/End")]
    return s2m_bvh.forward_kinematics(motion)[:, joints]


def test_a_replay_shorter_than_the_window_gets_and_records_a_pose_for_every_frame(tmp_path: Path) -> None:
    """1.4 s of the bundled walk: 43 frames, fewer than the model's 60-frame window. The stream's end reads them
    once, padded as training pads a short take: a pose for every frame, recorded, and the same skeleton a longer
    replay of the same start gives. Under model.min_stream_frames (16) frames: none, and the log says why."""
    s2m_bvh = pytest.importorskip("s2m.bvh")  # the independent BVH reader + FK (training side)
    rows = DEMO.read_text().splitlines()

    def replay(n_rows: int, name: str) -> tuple[dict, subprocess.CompletedProcess[str]]:
        path = tmp_path / f"{name}.txt"
        path.write_text("\n".join(rows[:n_rows]) + "\n")
        proc = run_edge(["--source", f"replay:{path}", "--speed", "0", "--record", str(tmp_path / name), "--quiet"])
        assert proc.returncode == 0, proc.stderr[-2000:]
        return json.loads(proc.stdout.strip().splitlines()[-1]), proc

    short, _ = replay(150, "short")
    assert short["frames"] == 43 and short["poses"] == 43 and short["pose_windows"]["in"] == 1
    joints = _recorded_joints(short, s2m_bvh)
    assert joints.shape == (43, 22, 3) and np.isfinite(joints).all()
    hips, head = JOINT_INDEX["Hips"], JOINT_INDEX["Head"]
    floor = joints[..., 1].min(axis=1)
    assert np.abs(floor).max() < 0.05  # the lowest joint on the floor (the take starts standing)
    assert 0.7 < (joints[:, hips, 1] - floor).min() and (joints[:, hips, 1] - floor).max() < 1.1
    assert 0.4 < (joints[:, head, 1] - joints[:, hips, 1]).min()
    longer, _ = replay(400, "longer")  # 118 frames: streamed window by window
    reference = _recorded_joints(longer, s2m_bvh)[:43]
    legs = [JOINT_INDEX[n] for n in JOINT_NAMES if "Leg" in n or "Foot" in n or "Toe" in n]
    rel, ref_rel = joints - joints[:, :1], reference - reference[:, :1]
    assert np.linalg.norm(rel[:, legs] - ref_rel[:, legs], axis=-1).mean() < 0.03  # m: measured 0.7 cm
    tiny, proc = replay(40, "tiny")  # 0.3 s: 10 frames
    assert tiny["frames"] == 10 and tiny["poses"] == 0 and tiny["recording"]["takes"] == []
    assert "ended after 10 frames" in proc.stderr and "at least 16 frames" in proc.stderr


def test_check_config_catches_what_the_run_would_fail_on(tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("")
    bad = run_edge(["--check-config", "--record", str(afile / "takes")])  # the run could not record
    assert bad.returncode == 2 and f"{afile} is a file, not a folder" in bad.stderr
    ok = run_edge(["--check-config", "--record", str(tmp_path / "new" / "takes")])
    assert ok.returncode == 0 and not (tmp_path / "new").exists()  # checked without leaving anything behind
    bad = run_edge(["--telemetry", "--check-config"])  # telemetry needs somewhere to go
    assert bad.returncode == 2 and "--telemetry" in bad.stderr
