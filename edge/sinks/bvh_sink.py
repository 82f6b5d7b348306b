"""Session recording: a BVH of the reconstruction on the canonical skeleton, crash-safe, plus a PNG summary.

File ``<dir>/<take>.bvh``: canonical frame (Y up, X left, Z forward), metres. Hierarchy = :data:`JOINT_NAMES`
/ :data:`PARENTS` with End Sites on the leaves (toes, head, hands: half their bone, same direction); root
channels ``Xposition Yposition Zposition Zrotation Yrotation Xrotation``, every other joint ``Zrotation
Yrotation Xrotation`` (``R = Rz Ry Rx``), degrees. Offsets are the take's mean bone lengths on the T-pose
directions (cluster shapes of Hips/Spine3 fitted too: :class:`edge.kinematics.RestPoseEstimator` over the
first ``record.rest_fit_s``); rotations are solved so FK reproduces the positions (exactly where the pose's
bone lengths equal the means). One row per output frame, ``Frame Time`` = 1 / the output rate; a frame with
non-finite joints repeats the previous row (counted) to keep the timing, and so do the frames of a gap in the
poses' indices (insoles lost, windows dropped: counted in ``gap_frames``) up to :data:`MAX_GAP_FILL_S`; a longer
gap is not filled (logged, counted in ``gaps_unfilled``): the file then runs shorter than the session.

Never blocks the frame loop: every ``record.flush_period_s`` of data the pending poses go to a writer thread,
which solves and formats them (one batched solve per chunk) and does the file I/O. Crash safety: each chunk is
written with one ``os.write`` and ``fsync``ed, then the ``Frames:`` count, a fixed-width (10 characters, space
padded) field in the header, is rewritten in place and fsynced. A ``kill -9`` therefore leaves a valid BVH whose count is the last completed chunk (at most
one flush period lost; a chunk written but not yet counted can add rows beyond the count, which count-trusting
readers ignore). The header itself is written after the first ``rest_fit_s`` of data.

A write that fails (disk full, card removed: any ``OSError``, a short write included) stops the recording, not
the runtime: the error is logged once, :attr:`BvhSink.error` says what happened, ``write_errors`` counts it,
the file keeps the chunks counted so far (still a valid BVH) and later frames are dropped; live output goes on.
"""

from __future__ import annotations

import errno
import logging
import os
import queue
import threading
import time
from pathlib import Path

import numpy as np

from edge.config import RecordConfig
from edge.errors import ConfigError
from edge.kinematics import (
    RestPose,
    RestPoseEstimator,
    local_rotations,
    runtime_to_canonical,
    solve_rotations,
)
from edge.pose import PoseFrame
from edge.rotations import euler_from_matrix
from edge.sinks.png_summary import write_summary_png
from edge.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS

log = logging.getLogger(__name__)

COUNT_WIDTH = 10
MAX_GAP_FILL_S = 60.0  # longest gap in the pose indices filled with held rows (60 s at 30 Hz: ~0.8 MB of BVH)
SUMMARY_ROWS = 8192  # PNG summary rows kept (0.8 MB); a take of 4.5 min or more is thinned to fit
_ROT = "Zrotation Yrotation Xrotation"
_LEAVES = tuple(j for j in range(NUM_JOINTS) if j not in PARENTS)


def format_header(rest: RestPose, frame_time_s: float, frames: int = 0) -> str:
    """BVH text up to and including ``Frame Time:``; the ``Frames:`` value is :data:`COUNT_WIDTH` wide."""
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        off = (0.0, 0.0, 0.0) if j == 0 else rest.offsets_c[j]
        lines.extend([f"{pad}{'ROOT' if j == 0 else 'JOINT'} {JOINT_NAMES[j]}", f"{pad}{{"])
        lines.append(f"{pad}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        lines.append(
            f"{pad}  CHANNELS 6 Xposition Yposition Zposition {_ROT}"
            if j == 0
            else f"{pad}  CHANNELS 3 {_ROT}"
        )
        kids = [c for c in range(NUM_JOINTS) if PARENTS[c] == j]
        for c in kids:
            emit(c, depth + 1)
        if not kids:
            end = rest.offsets_c[j] * 0.5
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}",
                          f"{pad}  }}"])  # fmt: skip
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {frames:<{COUNT_WIDTH}d}", f"Frame Time: {frame_time_s:.8f}"]
    return "\n".join(lines) + "\n"


def _write_all(fd: int, data: bytes) -> None:
    """``os.write`` until every byte is out; a write that makes no progress raises (ENOSPC)."""
    view = memoryview(data)
    while view:
        written = os.write(fd, view)
        if written <= 0:
            raise OSError(errno.ENOSPC, "no progress writing to disk")
        view = view[written:]


def motion_rows(positions_c: np.ndarray, rest: RestPose) -> np.ndarray:
    """(T, 69) channel values (root position m, then ZYX degrees per joint) of (T, 22, 3) canonical poses."""
    local = local_rotations(solve_rotations(positions_c, rest))
    euler = np.rad2deg(euler_from_matrix(local, "ZYX"))  # (T, 22, 3)
    return np.concatenate([positions_c[:, 0], euler.reshape(len(positions_c), -1)], axis=1)


class BvhSink:
    """Records a take to ``<cfg.dir>/<name>.bvh`` (+ ``.png`` on close).

    Args:
        cfg: the ``[record]`` section.
        frame_rate_hz: the pose output rate (``window.rate_hz``), for ``Frame Time``.
        name: take name; default ``take-YYYYmmdd-HHMMSS`` (local wall-clock time, used for the name only).

    Raises:
        ConfigError: ``cfg.dir`` cannot be created or the file cannot be opened (checked here, at start-up).
    """

    def __init__(self, cfg: RecordConfig, frame_rate_hz: float, name: str | None = None) -> None:
        self.cfg = cfg
        self.frame_time_s = 1.0 / frame_rate_hz
        name = name or time.strftime("take-%Y%m%d-%H%M%S")
        self.path = Path(cfg.dir) / f"{name}.bvh"
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as e:
            raise ConfigError(
                f"config record.dir = {cfg.dir!r}: cannot create {self.path}: {e.strerror}"
            ) from e
        self._fit_frames = max(1, round(cfg.rest_fit_s * frame_rate_hz))
        self._chunk_frames = max(1, round(cfg.flush_period_s * frame_rate_hz))
        self._pending: list[np.ndarray] = []  # (22, 3) canonical poses not yet written
        self._rest: RestPose | None = None
        self._last: np.ndarray | None = None
        self._last_index: int | None = None  # PoseFrame.index of the newest row
        self._max_fill = round(MAX_GAP_FILL_S * frame_rate_hz)
        self.frames_written = 0
        self.skipped_frames = 0  # non-finite frames (previous row repeated)
        self.gap_frames = 0  # frames missing from the poses' indices, filled with the previous row
        self.gaps_unfilled = 0  # gaps longer than MAX_GAP_FILL_S, left out
        self.write_errors = 0
        self.error = ""  # why recording stopped ("" while it runs)
        self._summary = np.empty((SUMMARY_ROWS, 12))  # per kept frame: t, root xy, contacts, heights, ankle xy
        self._summary_n = 0
        self._summary_seen = 0  # frames offered to the summary
        self._summary_stride = 1  # keep every n-th (doubles whenever the buffer fills)
        self._queue: queue.Queue[tuple[str, object]] = queue.Queue()
        self._thread = threading.Thread(target=self._writer_loop, name=f"bvh-{name}", daemon=True)
        self._thread.start()

    def send(self, pose: PoseFrame, timetag_s: float) -> None:
        """Record one frame (``timetag_s`` is unused: BVH time is the frame index). Never raises."""
        joints = np.asarray(pose.joints_m, dtype=np.float64)
        missing = pose.index - self._last_index - 1 if self._last_index is not None else 0
        if pose.index > (self._last_index if self._last_index is not None else -1):
            self._last_index = pose.index
        if missing > 0 and self._last is not None:
            if missing <= self._max_fill:
                self.gap_frames += missing
                for _ in range(missing):
                    self._append(self._last)
            else:
                self.gaps_unfilled += 1
                log.warning("%s: %d frames (%.0f s) without poses: longer than %.0f s, not filled; the file runs "
                            "shorter than the session", self.path, missing, missing * self.frame_time_s,
                            MAX_GAP_FILL_S)  # fmt: skip
        if not np.all(np.isfinite(joints)):
            self.skipped_frames += 1
            if self._last is None:
                return
            pos_c = self._last
        else:
            pos_c = runtime_to_canonical(joints)
            self._last = pos_c
            self._add_summary(self._summary_row(pose.t_s, joints, pose.contact))
        self._append(pos_c)

    def _append(self, pos_c: np.ndarray) -> None:
        """One row (22, 3) canonical, m: pending until the rest fit (header) or a chunk is full."""
        self._pending.append(pos_c)
        if self._rest is None and len(self._pending) >= self._fit_frames:
            self._start()
        elif self._rest is not None and len(self._pending) >= self._chunk_frames:
            self._flush()

    def _add_summary(self, row: np.ndarray) -> None:
        """Keep every ``_summary_stride``-th frame for the PNG; memory is bounded for takes of any length: when
        the buffer is full, every other row goes and the stride doubles (a picture needs no more rows)."""
        self._summary_seen += 1
        if (self._summary_seen - 1) % self._summary_stride:
            return
        if self._summary_n == len(self._summary):
            kept = self._summary[: self._summary_n : 2].copy()
            self._summary[: len(kept)] = kept
            self._summary_n, self._summary_stride = len(kept), self._summary_stride * 2
            if (self._summary_seen - 1) % self._summary_stride:
                return
        self._summary[self._summary_n] = row
        self._summary_n += 1

    @staticmethod
    def _summary_row(t_s: float, joints: np.ndarray, contact: np.ndarray) -> np.ndarray:
        lf, rf = JOINT_INDEX["LeftFoot"], JOINT_INDEX["RightFoot"]
        return np.array([t_s, joints[0, 0], joints[0, 1], float(contact[0]), float(contact[1]), joints[0, 2],
                         joints[lf, 2], joints[rf, 2], joints[lf, 0], joints[lf, 1], joints[rf, 0], joints[rf, 1]])  # fmt: skip

    def _start(self) -> None:
        estimator = RestPoseEstimator(max_frames=len(self._pending))
        for p in self._pending:
            estimator.update(p)
        self._rest = estimator.rest
        self._queue.put(("header", format_header(self._rest, self.frame_time_s)))
        self._flush()

    def _flush(self) -> None:
        """Hand the pending poses to the writer thread (solving, formatting, write and fsync happen there)."""
        if self._pending and self._rest is not None:
            self._queue.put(("rows", np.stack(self._pending)))
        self._pending = []

    def _writer_loop(self) -> None:
        """Writer thread: header, then per chunk rows -> write -> fsync -> count rewritten in place -> fsync."""
        count_at = 0
        while True:
            kind, item = self._queue.get()
            try:
                if kind == "stop":
                    return
                if self._fd is None:
                    continue  # recording stopped after an error: drop the rest
                if kind == "header":
                    assert isinstance(item, str)
                    count_at = item.index("Frames: ") + len("Frames: ")
                    _write_all(self._fd, item.encode("ascii"))
                elif self._rest is not None and isinstance(item, np.ndarray):
                    rows = motion_rows(item, self._rest)
                    text = "\n".join(" ".join(f"{v:.5f}" for v in r) for r in rows) + "\n"
                    _write_all(self._fd, text.encode("ascii"))
                    os.fsync(self._fd)
                    count = f"{self.frames_written + len(rows):<{COUNT_WIDTH}d}".encode("ascii")
                    if os.pwrite(self._fd, count, count_at) != len(count):
                        raise OSError(errno.ENOSPC, "short write of the frame count")
                    os.fsync(self._fd)
                    self.frames_written += len(rows)
            except OSError as e:  # disk full, removed card: stop recording, keep the runtime running
                self.write_errors += 1
                self.error = f"{self.path}: {e.strerror or e} after {self.frames_written} frames"
                log.error("recording stopped (live output continues): %s", self.error)
                self._close_fd()
            finally:
                self._queue.task_done()

    def drain(self) -> None:
        """Block until every chunk handed over so far is on disk (tests; :meth:`close` does it too)."""
        self._queue.join()

    def _close_fd(self) -> None:
        if self._fd is not None:
            try:
                os.close(self._fd)
            except OSError:
                pass
            self._fd = None

    def close(self) -> None:
        """Write what is pending (fitting the rest pose on it if the take was shorter), then the PNG."""
        if self._rest is None and self._pending:
            self._start()
        self._flush()
        self._queue.put(("stop", None))
        self._thread.join()
        self._close_fd()
        if self._rest is None and not self.error:  # not a frame came (no bridge, a stop at start-up): no file
            try:
                self.path.unlink()
            except OSError as e:
                log.warning("cannot remove the empty take %s: %s", self.path, e.strerror or e)
            log.info("%s: no frames, nothing recorded", self.path)
            return
        log.info("recorded %d frames to %s (%d skipped)", self.frames_written, self.path, self.skipped_frames)
        if self.cfg.summary_png and self._summary_n:
            self.write_png(self.path.with_suffix(".png"))

    def write_png(self, path: Path) -> None:
        """The session summary picture (see :mod:`edge.sinks.png_summary`); logged, never raised, on failure."""
        s = self._summary[: self._summary_n]
        try:
            write_summary_png(path, t_s=s[:, 0], root_xy=s[:, 1:3], contact=s[:, 3:5] > 0.5, heights=s[:, 5:8],
                              ankle_xy=s[:, 8:12].reshape(-1, 2, 2), title=f"{self.path.stem}: {len(s)} FRAMES")  # fmt: skip
        except OSError as e:
            log.error("cannot write %s: %s", path, e)
