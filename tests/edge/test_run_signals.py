"""edge-run stopped by a signal, as systemd (KillSignal=SIGINT), a terminal (Ctrl-C, twice) or ``kill``
(SIGTERM) stop it: at start-up (waiting for the bridge, loading the model), while streaming and during the
shutdown itself. Every stop closes the BVH take with a valid frame count, prints the JSON summary and exits
130."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

# Loads the model slowly (a slow SD card), saying so on stderr first: the signal lands inside build_outputs.
SLOW_MODEL_LOAD = """
import sys, time
import edge.model, edge.run
load = edge.model.PoseModel.from_config
def slow(*args, **kwargs):
    print("LOADING THE MODEL", file=sys.stderr, flush=True)
    time.sleep(30.0)
    return load(*args, **kwargs)
edge.run.PoseModel.from_config = slow
sys.exit(edge.run.main(sys.argv[1:]))
"""


class EdgeProcess:
    """``edge-run`` (or ``code`` with its arguments) in a subprocess; stderr is collected line by line."""

    def __init__(self, args: list[str], code: str | None = None) -> None:
        cmd = [sys.executable, "-c", code, *args] if code else [sys.executable, "-m", "edge.run", *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.err: list[str] = []
        self._reader = threading.Thread(target=self._read_stderr, daemon=True)
        self._reader.start()

    def _read_stderr(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.err.append(line)

    def wait_for(self, text: str, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not any(text in line for line in self.err):
            tail = "".join(self.err)[-2000:]
            assert self.proc.poll() is None, f"edge-run ended (rc {self.proc.returncode}): {tail}"
            assert time.monotonic() < deadline, f"no {text!r} on stderr: {''.join(self.err)[-2000:]}"
            time.sleep(0.05)

    def finish(self, timeout_s: float = 60.0) -> tuple[int, str, str]:
        """Exit status, stdout, stderr."""
        try:
            out, _ = self.proc.communicate(timeout=timeout_s)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
        self._reader.join(5.0)
        return self.proc.returncode, out, "".join(self.err)


def _summary(out: str, err: str) -> dict[str, object]:
    lines = out.strip().splitlines()
    assert lines, f"no JSON summary on stdout; stderr: {err[-2000:]}"
    summary = json.loads(lines[-1])
    assert isinstance(summary, dict)
    return summary


def _check_take(summary: dict[str, object]) -> None:
    """The take is closed: a header whose Frames count is every pose made and every row written, + its PNG."""
    recording = summary["recording"]
    assert isinstance(recording, dict)
    (take,) = recording["takes"]
    bvh = Path(take)
    text = bvh.read_text().splitlines()
    frames = int(next(line for line in text if line.startswith("Frames:")).split()[1])
    rows = len(text) - 1 - next(i for i, line in enumerate(text) if line.startswith("Frame Time:"))
    poses = summary["poses"]
    assert isinstance(poses, int) and poses > 30
    assert frames == rows, (frames, rows)
    dropped = summary["pose_windows"]["dropped"]  # type: ignore[index]
    assert frames >= poses if dropped else frames == poses, (frames, poses)  # dropped windows: gap rows
    assert bvh.with_suffix(".png").is_file()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_streaming_closes_the_take_prints_the_summary_and_exits_130(
    tmp_path: Path, sig: signal.Signals
) -> None:
    run = EdgeProcess(["--record", str(tmp_path), "--speed", "1", "--quiet"])
    run.wait_for("replaying")
    time.sleep(3.5)  # past the first window and the BVH header (record.rest_fit_s): poses are being recorded
    run.proc.send_signal(sig)
    rc, out, err = run.finish()
    assert rc == 130, err[-2000:]
    assert "Traceback" not in err
    _check_take(_summary(out, err))


def test_more_signals_during_the_shutdown_do_not_cut_it_short(tmp_path: Path) -> None:
    """Ctrl-C pressed again (and again) while the take is being finished: the shutdown still completes."""
    run = EdgeProcess(["--record", str(tmp_path), "--speed", "1", "--quiet"])
    run.wait_for("replaying")
    time.sleep(3.5)
    run.proc.send_signal(signal.SIGINT)
    deadline, n = time.monotonic() + 10.0, 0
    while run.proc.poll() is None and time.monotonic() < deadline:  # a signal every 5 ms until it has ended
        time.sleep(0.005)
        run.proc.send_signal(signal.SIGTERM if n % 4 == 3 else signal.SIGINT)
        n += 1
    rc, out, err = run.finish()
    assert rc == 130, err[-2000:]
    assert "Traceback" not in err
    _check_take(_summary(out, err))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_waiting_for_the_bridge_exits_130_with_a_summary(
    tmp_path: Path, sig: signal.Signals
) -> None:
    bridge = f"serial:{tmp_path / 'no-bridge'}"
    run = EdgeProcess(["--source", bridge, "--set", "run.open_retry_s=-1", "--quiet"])
    run.wait_for("retrying every 1 s")
    time.sleep(0.5)
    run.proc.send_signal(sig)
    rc, out, err = run.finish()
    assert rc == 130, err[-2000:]
    assert "Traceback" not in err
    summary = _summary(out, err)
    assert summary["samples"] == [0, 0] and summary["frames"] == 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_loading_the_model_exits_130_without_a_traceback(
    tmp_path: Path, sig: signal.Signals
) -> None:
    run = EdgeProcess(["--record", str(tmp_path), "--quiet"], code=SLOW_MODEL_LOAD)
    run.wait_for("LOADING THE MODEL")
    run.proc.send_signal(sig)
    rc, _, err = run.finish(timeout_s=20.0)
    assert rc == 130, err[-2000:]
    assert "Traceback" not in err
