"""BVH recording: FK of the written file reproduces the poses (oracle: the training BVH reader), crash safety
under kill -9, NaN handling, unusable directories, and the PNG summary."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from edge.config import RecordConfig
from edge.errors import ConfigError
from edge.kinematics import runtime_to_canonical
from edge.pose import PoseFrame
from edge.sinks.bvh_sink import COUNT_WIDTH, BvhSink
from edge.sinks.png_summary import _GLYPHS, encode_png
from edge.skeleton import JOINT_NAMES
from tests.edge.walk_fixture import ground_truth

REPO = Path(__file__).resolve().parents[2]


def _record(tmp_path: Path, frames: list[PoseFrame], **cfg: object) -> BvhSink:
    sink = BvhSink(RecordConfig(dir=str(tmp_path), **cfg), 30.0, name="take")  # type: ignore[arg-type]
    for f in frames:
        sink.send(f, 0.0)
    sink.close()
    return sink


def test_bvh_sink_file_fk_reproduces_poses(tmp_path: Path) -> None:
    s2m_bvh = pytest.importorskip("s2m.bvh")  # independent reader + FK (training side), oracle only
    frames = ground_truth(200)
    sink = _record(tmp_path, frames)
    motion = s2m_bvh.read_bvh(tmp_path / "take.bvh")
    assert motion.num_frames == 200 == sink.frames_written and motion.frame_time_s == pytest.approx(1 / 30)
    joints = [i for i, n in enumerate(motion.skeleton.names) if not n.endswith("/End")]
    assert tuple(motion.skeleton.names[i] for i in joints) == JOINT_NAMES
    pos = s2m_bvh.forward_kinematics(motion)[:, joints]
    truth = np.stack([runtime_to_canonical(f.joints_m) for f in frames])
    assert np.abs(pos - truth).max() < 1e-3  # 5-decimal text; constant bone lengths
    header = (tmp_path / "take.bvh").read_text().split("MOTION\n")[1].splitlines()[0]
    assert header == f"Frames: {200:<{COUNT_WIDTH}d}"


def test_a_take_that_got_no_frame_leaves_no_file(tmp_path: Path) -> None:
    """No bridge, a stop at start-up: the take never saw a pose. An empty .bvh per service restart helped no one."""
    sink = _record(tmp_path, [])
    assert sink.frames_written == 0 and not (tmp_path / "take.bvh").exists()
    assert not list(tmp_path.iterdir())
    _record(tmp_path, ground_truth(3))  # one frame is a take: it stays
    assert (tmp_path / "take.bvh").exists()


def test_bvh_sink_nan_frames_repeat_previous_row(tmp_path: Path) -> None:
    frames = ground_truth(40)
    bad = frames[20].joints_m.copy()
    bad[7] = np.nan
    frames[20] = PoseFrame(20, frames[20].t_s, bad, frames[20].root_velocity_m_s, frames[20].contact)
    sink = _record(tmp_path, frames, rest_fit_s=0.5)
    rows = (tmp_path / "take.bvh").read_text().split("Frame Time:")[1].splitlines()[1:]
    assert sink.skipped_frames == 1 and len(rows) == 40 and rows[20] == rows[19] and rows[21] != rows[20]


def test_bvh_sink_fills_a_gap_in_the_pose_indices_with_held_rows_to_keep_time(tmp_path: Path) -> None:
    frames = ground_truth(90)
    kept = frames[:30] + frames[60:]  # frames 30..59 never came (insoles lost, windows dropped)
    sink = _record(tmp_path, kept, rest_fit_s=0.5)
    rows = (tmp_path / "take.bvh").read_text().split("Frame Time:")[1].splitlines()[1:]
    assert len(rows) == 90 == sink.frames_written and sink.gap_frames == 30 and sink.gaps_unfilled == 0
    assert all(rows[k] == rows[29] for k in range(30, 60)) and rows[60] != rows[29]  # the gap holds, then moves


def test_bvh_sink_leaves_a_gap_longer_than_a_minute_unfilled(tmp_path: Path) -> None:
    frames = ground_truth(40)
    late = [PoseFrame(f.index + 30 * 3600, f.t_s + 3600.0, f.joints_m, f.root_velocity_m_s, f.contact)
            for f in frames[20:]]  # fmt: skip
    sink = _record(tmp_path, frames[:20] + late, rest_fit_s=0.5)
    assert sink.frames_written == 40 and sink.gap_frames == 0 and sink.gaps_unfilled == 1


_CHILD = """
import sys, numpy as np
sys.path.insert(0, {repo!r})
from edge.config import RecordConfig
from edge.sinks.bvh_sink import BvhSink
from tests.edge.walk_fixture import ground_truth
sink = BvhSink(RecordConfig(dir={out!r}, flush_period_s=1.0, rest_fit_s=1.0), 30.0, name="killed")
for f in ground_truth(110):  # 3.67 s of data: header+1 s, then 1 s chunks -> 90 frames on disk
    sink.send(f, 0.0)
sink.drain()  # the writer thread has put every handed-over chunk on disk
print("ready", flush=True)
sys.stdin.read()  # wait to be killed
"""


def test_bvh_sink_survives_kill_9_with_a_readable_file(tmp_path: Path) -> None:
    child = subprocess.Popen([sys.executable, "-c", _CHILD.format(repo=str(REPO), out=str(tmp_path))],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait(timeout=10)
    text = (tmp_path / "killed.bvh").read_text()
    count = int(text.split("Frames:")[1].split()[0])
    rows = [r for r in text.split("Frame Time:")[1].splitlines()[1:] if r.strip()]
    assert count == len(rows) == 90  # everything but the last (unflushed) 0.67 s
    s2m_bvh = pytest.importorskip("s2m.bvh")
    assert s2m_bvh.parse_bvh(text).num_frames == 90


def test_bvh_sink_unusable_dir_is_a_config_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ConfigError, match="record.dir"):
        BvhSink(RecordConfig(dir=str(blocker / "sub")), 30.0)


def _decode_png(data: bytes) -> np.ndarray:
    """Minimal independent PNG reader for 8-bit RGB, filter 0 (what encode_png writes)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, size = 8, b"", (0, 0)
    while pos < len(data):
        n = int.from_bytes(data[pos : pos + 4], "big")
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + n]
        assert zlib.crc32(kind + body) == int.from_bytes(data[pos + 8 + n : pos + 12 + n], "big")
        if kind == b"IHDR":
            size = (int.from_bytes(body[:4], "big"), int.from_bytes(body[4:8], "big"))
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(size[1], 1 + size[0] * 3)
    assert not raw[:, 0].any()
    return raw[:, 1:].reshape(size[1], size[0], 3)


def test_encode_png_roundtrips_and_summary_has_the_three_panels(tmp_path: Path) -> None:
    img = np.random.default_rng(0).integers(0, 256, size=(7, 5, 3), dtype=np.uint8)
    np.testing.assert_array_equal(_decode_png(encode_png(img)), img)
    assert all(len(g) == 15 for g in _GLYPHS.values()) and len(_GLYPHS) == 45
    _record(tmp_path, ground_truth(150))
    pic = _decode_png((tmp_path / "take.png").read_bytes())
    assert pic.shape == (760, 1000, 3)
    red = (pic[..., 0] > 180) & (pic[..., 1] < 80)
    blue = (pic[..., 2] > 180) & (pic[..., 0] < 80)
    for y0, y1 in ((50, 390), (430, 480), (520, 730)):  # trajectory+footfalls, contacts, heights
        assert red[y0:y1].any() and blue[y0:y1].any()
    assert (pic[50:390].sum(axis=2) == 0).sum() > 100  # the black root path


def test_png_summary_memory_is_bounded_for_long_takes_and_spans_the_whole_take(tmp_path: Path) -> None:
    from edge.sinks.bvh_sink import SUMMARY_ROWS

    sink = BvhSink(RecordConfig(dir=str(tmp_path)), 30.0, name="long")
    try:
        n = 5 * SUMMARY_ROWS + 123  # ~23 min at 30 Hz
        for k in range(n):
            sink._add_summary(np.full(12, float(k)))
        rows = sink._summary[: sink._summary_n, 0]
        assert sink._summary.shape[0] == SUMMARY_ROWS and SUMMARY_ROWS // 2 <= sink._summary_n <= SUMMARY_ROWS
        assert rows[0] == 0.0 and rows[-1] >= n - sink._summary_stride
        assert np.all(np.diff(rows) == sink._summary_stride)  # evenly thinned, in order
    finally:
        sink.close()
