"""End to end without hardware: bridge-sim on a pty -> edge-run --source serial:PTY -> python-osc receiver.

Same telemetry as the replay path on a clean link; with 1 % corrupted bytes, a 2 s disconnect and the right
insole silent for 3 s the run completes, the counters report each fault and output resumes within 1 s.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.osc_receiver import OscReceiver

pytestmark = pytest.mark.slow


def _bridge(export: Path, link: Path, *faults: str, speed: float) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "firmware_bridge.sim", "--source", f"replay:{export}", "--link", str(link),
           "--speed", str(speed), "--seed", "7", *faults]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()  # the pty path, printed once the link exists
    assert line.startswith("/dev/"), (line, proc.stderr.read() if proc.poll() is not None else "")
    return proc


def _edge(source: str, port: int, speed: float | None = None, timeout_s: float = 90.0) -> dict:
    cmd = [sys.executable, "-m", "edge.run", "--source", source, "--osc", f"127.0.0.1:{port}", "--telemetry"]
    if speed is not None:
        cmd += ["--speed", str(speed)]
    if source.startswith("serial:"):
        cmd += ["--set", "run.idle_exit_s=5.0"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _series(rx: OscReceiver, address: str) -> dict[float, list]:
    times = [round(v[0], 4) for v in rx.values("/loco/time")]
    return dict(zip(times, rx.values(address), strict=True))


def test_serial_path_matches_replay_telemetry(moticon_exports: list[Path], tmp_path: Path) -> None:
    export = moticon_exports[2]  # the 10 s fast walk keeps this test short
    rx_replay, rx_serial = OscReceiver(), OscReceiver()
    try:
        _edge(f"replay:{export}", rx_replay.port, speed=0)
        bridge = _bridge(export, tmp_path / "bridge", speed=4)
        summary = _edge(f"serial:{tmp_path / 'bridge'}", rx_serial.port)
        assert bridge.wait(timeout=30) == 0
        time.sleep(0.3)
    finally:
        rx_replay.close()
        rx_serial.close()
    assert summary["health"]["lost"] == [0, 0] and summary["health"]["rejected"] == 0
    # The bridge's clock starts at the first sample; compare on the replay's time axis from the first frame.
    replay_t = np.array([v[0] for v in rx_replay.values("/loco/time")])
    serial_t = np.array([v[0] for v in rx_serial.values("/loco/time")])
    assert abs(len(serial_t) - len(replay_t)) <= 1
    n = min(len(serial_t), len(replay_t))
    for address, tol in (("/loco/foot/l/force", 1e-3), ("/loco/foot/r/pressure", 1e-3), ("/loco/foot/r/cop", 1e-4),
                         ("/loco/foot/l/quat", 1e-3), ("/loco/foot/r/acc_world", 1e-3), ("/loco/foot/l/contact", 0)):  # fmt: skip
        a = np.array(rx_replay.values(address)[:n], dtype=float)
        b = np.array(rx_serial.values(address)[:n], dtype=float)
        # The standing calibration fires on one sample; if the two feet's samples of that instant arrive in
        # the other order, the one frame spanning it differs. Every other frame is identical.
        assert np.sum(np.max(np.abs(a - b), axis=1) > tol) <= 1, address


def test_serial_path_survives_corruption_disconnect_and_silent_foot(moticon_exports: list[Path], tmp_path: Path) -> None:
    export = moticon_exports[0]  # 17.5 s normal walk, real time
    rx = OscReceiver()
    faults = ["--corrupt", "0.01", "--disconnect", "4:2", "--silent-foot", "r", "10:3"]
    try:
        bridge = _bridge(export, tmp_path / "bridge", *faults, speed=1)
        summary = _edge(f"serial:{tmp_path / 'bridge'}", rx.port)
        assert bridge.wait(timeout=30) == 0
        time.sleep(0.3)
    finally:
        rx.close()
    h = summary["health"]
    assert h["rejected"] > 50  # corrupted frames were counted and dropped
    assert h["reconnects"] >= 1  # the disconnect
    assert h["lost"][1] >= 250  # 3 s of the silent right foot (+ frames lost to corruption)
    assert summary["stale_frames"][1] >= 80  # ~3 s x 30 Hz flagged stale on the right
    frames = [m for m in rx.messages if m.address == "/loco/frame"]
    arrival = np.array([m.arrival_s for m in frames])
    gaps = np.diff(arrival)
    # The disconnect is the only long silence: 2 s plus at most 1 s to resume.
    assert gaps.max() <= 3.0 and np.sum(gaps > 1.0) == 1, np.sort(gaps)[-3:]
    # The silent foot never blocks the other; stale clears within 1 s of the foot coming back.
    t = np.array([v[0] for v in rx.values("/loco/time")])
    stale_r = np.array([v[0] for v in rx.values("/loco/foot/r/stale")])
    silent = (t > 10.2) & (t < 12.9)
    assert stale_r[silent].mean() > 0.95
    assert not stale_r[(t > 14.0) & (t < 16.0)].any()
    during = np.diff(arrival[(t > 10.2) & (t < 12.9)])
    assert during.max() < 0.5  # left-foot frames kept flowing
