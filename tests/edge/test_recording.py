"""The switchable ``--record`` sink: take names, a failed start (at start-up too) or write while the run goes on."""

from __future__ import annotations

import errno
import json
import os
import time
from pathlib import Path
from typing import Any

import pytest

import edge.run
from edge.config import RecordConfig
from edge.errors import ConfigError
from edge.recording import RecordingControl
from tests.edge.walk_fixture import ground_truth
from tests.osc_receiver import OscReceiver


def test_take_names_never_collide(tmp_path: Path) -> None:
    rec = RecordingControl(RecordConfig(dir=str(tmp_path), summary_png=False), 30.0, autostart=False)
    frame = ground_truth(1)[0]
    for name in ("walk", "walk", "walk-2", None, None):
        assert rec.start(name)
        rec.send(frame, 0.0)
    rec.start("nothing")  # a take that gets no frame leaves no file and is not listed
    rec.close()
    assert [p.name for p in rec.takes][:3] == ["walk.bvh", "walk-2.bvh", "walk-2-2.bvh"]
    assert len(set(rec.takes)) == len(rec.takes) == 5 and all(p.exists() for p in rec.takes)
    assert not (tmp_path / "nothing.bvh").exists()


def test_start_on_a_card_that_stopped_answering_is_counted_not_raised(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A USB stick pulled mid-session: stat() on the take's name says EIO; the control command must not
    crash the runtime (the I/O thread runs it), it is a failed start like a read-only folder."""
    rec = RecordingControl(RecordConfig(dir=str(tmp_path), summary_png=False), 30.0, autostart=False)

    def gone(self: Path) -> bool:
        raise OSError(errno.EIO, os.strerror(errno.EIO), str(self))

    monkeypatch.setattr(Path, "exists", gone)
    assert rec.start("walk") is False
    assert rec.active is None and rec.write_errors == 1
    assert rec.last_error is not None and os.strerror(errno.EIO) in rec.last_error


def test_a_take_stopped_by_a_full_disk_is_no_longer_reported_as_recording(tmp_path: Path) -> None:
    """/loco/status/recording is "a take is being written": after the disk filled, none is."""
    cfg = RecordConfig(dir=str(tmp_path), flush_period_s=0.1, rest_fit_s=0.1, summary_png=False)
    rec = RecordingControl(cfg, 30.0)
    take = rec.active
    assert take is not None
    frames = ground_truth(60)
    for f in frames[:30]:
        rec.send(f, 0.0)
    take.drain()
    assert take.frames_written > 0 and rec.active is take
    full = os.open("/dev/full", os.O_WRONLY)
    assert take._fd is not None
    os.dup2(full, take._fd)
    os.close(full)
    for f in frames[30:]:
        rec.send(f, 0.0)
    take.drain()
    assert take.error and rec.write_errors == 1
    assert rec.active is None
    rec.close()


def read_only(monkeypatch: pytest.MonkeyPatch, folder: Path) -> None:
    """The SD card went read-only: creating ``folder`` or anything in it fails with EROFS. Injected, not a chmod'ed
    folder, so it holds when the tests run as root (who ignores permissions)."""
    mkdir = Path.mkdir

    def refuse(self: Path, *args: object, **kwargs: object) -> None:
        if self == folder or folder in self.parents:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(self))
        mkdir(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Path, "mkdir", refuse)


def test_a_start_up_take_on_a_read_only_card_is_counted_not_raised(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    folder = tmp_path / "rec"
    cfg = RecordConfig(dir=str(folder), summary_png=False)
    read_only(monkeypatch, folder)
    with caplog.at_level("ERROR", logger="edge.recording"):
        rec = RecordingControl(cfg, 30.0)  # autostart: the take edge-run starts with
    assert rec.active is None and rec.takes == [] and rec.write_errors == 1
    assert rec.last_error is not None and str(folder) in rec.last_error and os.strerror(errno.EROFS) in rec.last_error
    (message,) = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert str(folder) in message and os.strerror(errno.EROFS) in message
    rec.send(ground_truth(1)[0], 0.0)  # poses keep coming: dropped, never raised
    with pytest.raises(ConfigError, match="record.dir"):  # the run's only output (edge.run.recording_required)
        RecordingControl(cfg, 30.0, required=True)
    monkeypatch.undo()  # the card has room again: a take started over OSC control writes (not DEGRADED then)
    assert rec.start("after") and rec.active is not None and rec.write_errors == 1
    rec.close()


def _main(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict[str, Any] | None, str]:
    """edge.run.main in this process (so the injected failure holds): (exit code, summary or None, stderr)."""
    code = edge.run.main(argv)
    out, err = capsys.readouterr()
    lines = [line for line in out.splitlines() if line.startswith("{")]
    return code, json.loads(lines[-1]) if lines else None, err


def test_edge_run_on_a_read_only_card_streams_without_recording_unless_the_recording_is_its_only_output(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:  # fmt: skip
    folder = tmp_path / "rec"
    read_only(monkeypatch, folder)
    erofs = os.strerror(errno.EROFS)

    def check_degraded(summary: dict[str, Any] | None, err: str) -> None:
        assert summary is not None and summary["recording"]["takes"] == [] and summary["recording"]["errors"] == 1
        assert str(folder) in summary["recording"]["last_error"] and erofs in summary["recording"]["last_error"]
        status = [line for line in err.splitlines() if line.startswith("t=")]
        assert status and all(line.endswith("DEGRADED") and " REC" not in line for line in status)

    # A live source (the backpack's serial or udp insoles), nothing but the recording configured: it runs on (exit
    # 2 would also keep systemd from restarting it: RestartPreventExitStatus=2), here until run.idle_exit_s.
    with caplog.at_level("ERROR"):
        code, summary, err = _main(["--source", "udp:127.0.0.1:0", "--record", str(folder),
                                    "--set", "run.idle_exit_s=0.3"], capsys)  # fmt: skip
    assert code == 0, err
    check_degraded(summary, err)
    errors = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert any(str(folder) in e and erofs in e and "recording not started" in e for e in errors), errors
    # A replay with a live destination streams its poses without the recording.
    rx = OscReceiver()
    try:
        code, summary, err = _main(["--speed", "0", "--duration", "3", "--osc", f"127.0.0.1:{rx.port}",
                                    "--record", str(folder)], capsys)  # fmt: skip
        time.sleep(0.2)
    finally:
        rx.close()
    assert code == 0, err
    check_degraded(summary, err)
    assert summary is not None and summary["poses"] == summary["frames"] > 60
    assert len(rx.values("/loco/pose/frame")) > 0 and summary["pose_windows"]["errors"] == 0
    # An offline job whose only output is the recording (a replay, no OSC/VRChat/VMC destination): nothing to do
    # without it, so a clear error at once, exit 2.
    code, summary, err = _main(["--speed", "0", "--record", str(folder)], capsys)
    assert code == 2 and summary is None
    assert f"edge-run: config record.dir = {str(folder)!r}" in err and erofs in err
    assert not folder.exists()


def test_each_take_gets_the_gait_report_of_the_strides_within_its_pose_times(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Square-wave walking for 8 s (stride 1 s); a take recorded over poses of 2.0-6.0 s holds the strides from
    its heel strikes at 2.2, 3.2, 4.2 (to 5.2) s and the left's 2.7 ... ; a report that cannot be written is a
    counted recording error, the run goes on."""
    import numpy as np

    from edge.config import GaitConfig
    from edge.gait_report import GaitReportBuilder
    from tests.edge.test_gait_report import _force, _state

    t = np.arange(0, 8.0, 0.01)
    gait = GaitReportBuilder(GaitConfig())
    for k, (left, right) in enumerate(zip(_force(t, 1.0, 0.6, 0.205), _force(t, 1.0, 0.6, 0.705))):
        gait.update(_state(0, float(t[k]), float(left)))
        gait.update(_state(1, float(t[k]), float(right)))
    rec = RecordingControl(RecordConfig(dir=str(tmp_path), summary_png=False), 30.0, autostart=False)
    rec.gait = gait
    frames = ground_truth(240)
    rec.start("walk")
    for f in frames[60:181]:  # poses at 2.0 .. 6.0 s
        rec.send(f, 0.0)
    rec.stop()
    report = json.loads((tmp_path / "walk.gait.json").read_text(encoding="utf-8"))
    assert report["take"] == "walk" and report["start_s"] == pytest.approx(2.0) and report["end_s"] == pytest.approx(6.0)
    assert report["left"]["strides"] == 3 and report["right"]["strides"] == 3  # 2.21-5.21 / 2.71-5.71
    assert report["left"]["heel_strikes"] == 4 and report["left"]["stance_pct"]["mean"] == pytest.approx(60.0)
    assert rec.write_errors == 0
    rows = (tmp_path / "walk.strides.csv").read_text(encoding="utf-8").splitlines()
    assert rows[0].startswith("foot,heel_strike_s,toe_off_s") and len(rows) == 1 + 6
    left = rows[1].split(",")
    assert left[0] == "left" and float(left[1]) == pytest.approx(2.21) and float(left[5]) == pytest.approx(0.6)
    assert left[8] == "0.5000" and left[9] == "" and left[10] == "1"  # a 0.5 s step; no odometry: no length; steady
    monkeypatch.setattr(Path, "write_text", lambda *a, **k: (_ for _ in ()).throw(OSError(errno.ENOSPC, "No space left on device")))
    rec.start("full")
    rec.send(frames[0], 0.0)
    rec.stop()
    assert rec.write_errors == 1 and "No space left" in (rec.last_error or "")
    assert not list(tmp_path.glob("*.tmp")) and not (tmp_path / "full.gait.json").exists()
    assert not (tmp_path / "full.strides.csv").exists()


def test_a_take_across_a_device_clock_restart_reports_only_its_own_strides(tmp_path: Path) -> None:
    """Walking 0-8 s, a take from the poses at 4 s, the bridge reboots (device time back to 0), walking 0-8 s
    again, the take stopped after the poses to 6 s: its strides are the first base's from 4 s and the second's
    to 6 s (left 4.21-7.21 and 0.21-5.21: 3 + 5), not everything between 0 and 8 s of either base."""
    import numpy as np

    from edge.config import GaitConfig
    from edge.gait_report import GaitReportBuilder
    from tests.edge.test_gait_report import _force, _state

    t = np.arange(0, 8.0, 0.01)
    forces = (_force(t, 1.0, 0.6, 0.205), _force(t, 1.0, 0.6, 0.705))
    gait = GaitReportBuilder(GaitConfig())

    def walk(k0: int, k1: int) -> None:
        for k in range(k0, k1):
            for side in (0, 1):
                gait.update(_state(side, float(t[k]), float(forces[side][k])))

    rec = RecordingControl(RecordConfig(dir=str(tmp_path), summary_png=False), 30.0, autostart=False)
    rec.gait = gait
    frames = ground_truth(240)
    walk(0, 430)
    rec.start("reboot")
    walk(430, 800)
    for f in frames[120:240]:  # poses at 4.0 .. 7.97 s of the first base
        rec.send(f, 0.0)
    walk(0, 800)  # the second base
    for f in frames[:181]:  # poses at 0 .. 6.0 s of the second base
        rec.send(f, 0.0)
    rec.stop()
    report = json.loads((tmp_path / "reboot.gait.json").read_text(encoding="utf-8"))
    assert report["left"]["strides"] == 3 + 5 and report["right"]["strides"] == 3 + 5
    assert report["left"]["heel_strikes"] == 4 + 6  # 4.21 ... 7.21 and 0.21 ... 5.21
    rows = (tmp_path / "reboot.strides.csv").read_text(encoding="utf-8").splitlines()[1:]
    left = [float(r.split(",")[1]) for r in rows if r.startswith("left")]
    assert left == pytest.approx([4.21, 5.21, 6.21, 0.21, 1.21, 2.21, 3.21, 4.21])  # in order of the take
