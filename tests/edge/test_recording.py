"""The switchable ``--record`` sink: take names, a failed start or write while the run goes on."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from edge.config import RecordConfig
from edge.recording import RecordingControl
from tests.edge.walk_fixture import ground_truth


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
