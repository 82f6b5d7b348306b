"""Time alignment of both feet onto the model clock, and a bounded ring buffer of model windows.

Each foot arrives at the sensor rate (100 Hz) with its own jitter, gaps and losses. :class:`FootAligner` linearly
interpolates each foot onto a common grid ``t_k = t_0 + k / rate_hz`` and emits a frame as soon as both feet
have data past ``t_k`` — or, when one foot is late or missing, once the other foot's data has run
``stale_after_s`` past ``t_k``: the missing foot then holds its last values and is flagged stale. A silent foot
therefore never blocks the other. Times are device times (data time), never the wall clock (STYLE R9).

Per-foot vector layout (:data:`FOOT_VECTOR_SIZE` = 37), used by the telemetry sink and the model:
    0:16  pressure, N/cm^2          16:19 linear acceleration, world frame, gravity removed, g
    19:22 angular rate, foot frame, deg/s   22 total force, N   23:25 CoP, normalised
    25:29 orientation quaternion (w, x, y, z), foot -> world   29 contact (0/1, interpolated then thresholded)
    30:33 odometry position of the insole IMU, world frame, m (edge.foot_odometry, dead-reckoned at 100 Hz)
    33 zero velocity (0/1)   34 odometry trusted (0/1): flags thresholded like contact
    35 odometry epoch: +1 at every untrusted landing (read as floor(value): a change says "re-anchor", even
       where the 30 Hz grid steps over the untrusted stance itself)
    36 odometry fixed (0/1): the position is as good as a stance's (zero velocity, or just after a running
       contact's late zero-velocity update): what the root fusion and the stride tracker read
The first 25 entries are Step2Motion's 25 per-foot model channels (IMU in world acceleration).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from edge.config import WindowConfig
from edge.foot_odometry import FootTrack
from edge.orientation import FootState
from edge.samples import CLOCK_RESET_S, Side

FOOT_VECTOR_SIZE = 37
MODEL_CHANNELS_PER_FOOT = 25
SL_PRESSURE = slice(0, 16)
SL_ACC_WORLD = slice(16, 19)
SL_GYRO = slice(19, 22)
IX_FORCE = 22
SL_COP = slice(23, 25)
SL_QUAT = slice(25, 29)
IX_CONTACT = 29
SL_FOOT_POS = slice(30, 33)
IX_ZERO_VELOCITY = 33
IX_TRACK_TRUSTED = 34
IX_TRACK_EPOCH = 35
IX_TRACK_FIXED = 36
SL_ODOMETRY = slice(30, 37)  # position, zero velocity, trusted, epoch, fixed: what s2m-dataset stores as foot_track
ODOMETRY_CHANNELS = SL_ODOMETRY.stop - SL_ODOMETRY.start
_FLAGS = (IX_CONTACT, IX_ZERO_VELOCITY, IX_TRACK_TRUSTED, IX_TRACK_FIXED)


def foot_vector(state: FootState, track: FootTrack) -> np.ndarray:
    """(37,) float32 per-foot vector of one orientation and odometry output (layout in the module doc)."""
    v = np.empty(FOOT_VECTOR_SIZE, dtype=np.float32)
    s = state.sample
    v[SL_PRESSURE] = s.pressure_ncm2
    v[SL_ACC_WORLD] = state.acc_world_g
    v[SL_GYRO] = state.gyro_dps
    v[IX_FORCE] = s.force_n
    v[SL_COP] = s.cop
    v[SL_QUAT] = state.quat_wxyz
    v[IX_CONTACT] = 1.0 if state.contact else 0.0
    v[SL_FOOT_POS] = track.position_m
    v[IX_ZERO_VELOCITY] = 1.0 if track.zero_velocity else 0.0
    v[IX_TRACK_TRUSTED] = 1.0 if track.trusted else 0.0
    v[IX_TRACK_EPOCH] = track.epoch
    v[IX_TRACK_FIXED] = 1.0 if track.fixed else 0.0
    return v


@dataclass(frozen=True, slots=True)
class AlignedFrame:
    """Both feet on one model-clock tick.

    Attributes:
        index: frame number since the aligner started (0, 1, 2, ...).
        t_s: device time of the tick, s.
        feet: (2, 30) float32, left then right, layout in the module doc.
        stale: (2,) bool, True where that foot had no data around t_s (values held from its last sample).
    """

    index: int
    t_s: float
    feet: np.ndarray
    stale: np.ndarray

    @property
    def degraded(self) -> bool:
        return bool(self.stale.any())


class _FootTrack:
    """The recent samples of one foot: enough to interpolate at the next tick."""

    def __init__(self) -> None:
        self.samples: deque[tuple[float, np.ndarray]] = deque()
        self.last: tuple[float, np.ndarray] | None = None
        self.dropped = 0  # out-of-order samples discarded

    @property
    def newest_t(self) -> float:
        return self.samples[-1][0] if self.samples else (self.last[0] if self.last else -math.inf)

    def push(self, t_s: float, vector: np.ndarray) -> None:
        if t_s <= self.newest_t:
            self.dropped += 1  # duplicates and reordering: the source already counted them, keep time monotonic
            return
        self.samples.append((t_s, vector))

    def value_at(self, t_s: float, max_gap_s: float) -> np.ndarray | None:
        """Interpolated vector at t_s; None when no samples less than ``max_gap_s`` apart bracket t_s.

        Drops samples no longer needed.
        """
        while len(self.samples) >= 2 and self.samples[1][0] <= t_s:
            self.last = self.samples.popleft()
        if not self.samples:
            return None
        t1, v1 = self.samples[0]
        if t1 >= t_s:
            if self.last is None or t1 == t_s:
                return v1.copy() if t1 == t_s else None
            t0, v0 = self.last
        elif len(self.samples) >= 2:
            (t0, v0), (t1, v1) = self.samples[0], self.samples[1]
        else:
            return None
        if t1 - t0 > max_gap_s:
            return None  # inside a dropout: interpolating across it would invent data; the foot is stale
        w = (t_s - t0) / (t1 - t0)
        step = v1.astype(np.float64) - v0
        if float(np.dot(v0[SL_QUAT], v1[SL_QUAT])) < 0.0:  # q, -q: one rotation; lerp to the nearer sign
            step[SL_QUAT] = -v1[SL_QUAT].astype(np.float64) - v0[SL_QUAT]
        out = (v0 + w * step).astype(np.float32)  # exact where v0 == v1
        quat = out[SL_QUAT]
        n = float(np.linalg.norm(quat))
        # Quaternions 10 ms apart are close: normalised lerp equals slerp to well below sensor noise.
        if n > 0:
            out[SL_QUAT] = quat / n
        for i in _FLAGS:
            out[i] = 1.0 if out[i] >= 0.5 else 0.0
        return out

    def next_after(self, t_s: float) -> float:
        """Time of the first buffered sample later than ``t_s`` (inf when there is none)."""
        return next((t for t, _ in self.samples if t > t_s), math.inf)

    def hold(self, t_s: float) -> np.ndarray | None:
        """The stand-in while this foot is stale at ``t_s``: its last known pressure, force, CoP, orientation
        and contact at or before ``t_s`` (its first sample where it has none before), but no motion
        (acceleration and angular rate 0) and no odometry fix (zero velocity, trusted, fixed 0). Drops older
        samples.

        Why: the newest sample may be mid-heel-strike (3.6 g, 1100 deg/s measured). Held as it was, the model
        read a foot accelerating all along: in a 10 s dropout of the demo walk's right insole the regressor's
        root ended 15.3 m from the undisturbed run's, now 2.1 m; and the root fusion anchored to a foot whose
        position nobody measures any more."""
        while len(self.samples) >= 2 and self.samples[1][0] <= t_s:  # bounded while late (no value_at)
            self.last = self.samples.popleft()
        if self.samples and (self.samples[0][0] <= t_s or self.last is None):
            v = self.samples[0][1].copy()  # not samples[-1]: after a dropout that can be a sample after t_s
        elif self.last:
            v = self.last[1].copy()
        else:
            return None
        v[SL_ACC_WORLD] = 0.0
        v[SL_GYRO] = 0.0
        v[[IX_ZERO_VELOCITY, IX_TRACK_TRUSTED, IX_TRACK_FIXED]] = 0.0
        return v


class FootAligner:
    """Resamples both feet to ``cfg.rate_hz``; stateful, Fusion-shaped: ``push`` samples, get frames back."""

    def __init__(self, cfg: WindowConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        """Forget everything, counters included."""
        self._start_epoch()
        self._index_offset = 0  # frame indices keep counting across clock resets
        self.frames_emitted = 0
        self.stale_frames = [0, 0]
        self.clock_resets = 0

    def _start_epoch(self) -> None:
        self._tracks = [_FootTrack(), _FootTrack()]
        self._t0: float | None = None
        self._next_index = 0

    def _tick(self, k: int) -> float:
        assert self._t0 is not None
        return self._t0 + k / self.cfg.rate_hz

    def push(self, side: Side, t_s: float, vector: np.ndarray) -> list[AlignedFrame]:
        """Add one foot sample (vector (30,), layout in the module doc); returns the frames now complete."""
        if not math.isfinite(t_s):
            return []
        track = self._tracks[side.index]
        if track.newest_t - t_s > CLOCK_RESET_S:
            self._reanchor()
        if self._t0 is None:
            self._t0 = t_s
        track.push(t_s, np.asarray(vector, dtype=np.float32))
        return self._emit_ready()

    def _reanchor(self) -> None:
        # Device clock restarted (bridge reboot): start a new time base but keep counting frame indices.
        self._index_offset += self._next_index
        self._start_epoch()
        self.clock_resets += 1

    def _emit_ready(self) -> list[AlignedFrame]:
        frames = []
        newest = [t.newest_t for t in self._tracks]
        while True:
            t_k = self._tick(self._next_index)
            have = [n >= t_k for n in newest]
            late = [not have[i] and newest[1 - i] >= t_k + self.cfg.stale_after_s for i in (0, 1)]
            if not all(h or s for h, s in zip(have, late, strict=True)):
                return frames
            frame = self._make_frame(t_k, late)
            if frame is None:  # neither foot has data around t_k: a gap in both (link down, device clock jump)
                self._next_index = max(self._next_index + 1, self._first_tick_after_gap(t_k, late, newest))
                continue
            frames.append(frame)
            self._next_index += 1

    def _first_tick_after_gap(self, t_k: float, late: list[bool], newest: list[float]) -> int:
        """The first tick at which a frame could exist again, so a long gap is crossed in one step (a 35-min
        device clock jump would otherwise visit 63,000 empty ticks) without skipping any frame the tick-by-tick
        walk would emit: until a foot's next sample it stays without data, and a late foot stays late until
        the other foot's newest sample is less than ``stale_after_s`` ahead."""
        until = math.inf
        for i, track in enumerate(self._tracks):
            until = min(until, newest[1 - i] - self.cfg.stale_after_s if late[i] else track.next_after(t_k))
        if not math.isfinite(until):
            return self._next_index + 1
        assert self._t0 is not None
        return math.ceil((until - self._t0) * self.cfg.rate_hz - 1e-6)

    def _make_frame(self, t_k: float, late: list[bool]) -> AlignedFrame | None:
        feet = np.zeros((2, FOOT_VECTOR_SIZE), dtype=np.float32)
        feet[:, SL_QUAT.start] = 1.0  # identity orientation until a foot has been seen
        stale = np.zeros(2, dtype=bool)
        for i, track in enumerate(self._tracks):
            value = None if late[i] else track.value_at(t_k, self.cfg.stale_after_s)
            if value is None:
                value = track.hold(t_k)
                stale[i] = True
            if value is not None:
                feet[i] = value
        if stale.all():
            return None
        for i in (0, 1):
            self.stale_frames[i] += int(stale[i])
        index = self._next_index + self._index_offset
        self.frames_emitted += 1
        return AlignedFrame(index=index, t_s=t_k, feet=feet, stale=stale)


def pad_frames(x: np.ndarray, frames: int) -> np.ndarray:
    """x (n, ...), n >= 1 -> (max(n, frames), ...): its last frame repeated after it up to ``frames``.

    The one padding of a take shorter than the model window: s2m training's short takes (``s2m.data``
    WindowDataset, ``short_takes``: the same frames, the padding kept out of the loss), s2m-eval's
    (TorchReconstructor), and the runtime's stream that ends before its first full window
    (``edge.pose_stream.StreamingPoseEstimator.finish``; its denoiser reads one that keeps a gait inside that gait
    instead, ``model.short_stream_periodic``).
    """
    if len(x) == 0:
        raise ValueError("pad_frames: nothing to pad (0 frames)")
    return np.pad(x, [(0, max(0, frames - len(x)))] + [(0, 0)] * (x.ndim - 1), mode="edge")


@dataclass(frozen=True, slots=True)
class InsoleWindow:
    """The newest ``window_frames`` aligned frames, oldest first.

    Attributes:
        t_s: (W,) float64 device times, s.
        feet: (W, 2, 30) float32, per-foot vectors (layout in the module doc).
        stale: (W, 2) bool.
    """

    t_s: np.ndarray
    feet: np.ndarray
    stale: np.ndarray

    def model_channels(self) -> np.ndarray:
        """(W, 50) float32: left then right, 25 channels each (Step2Motion's insole input)."""
        return self.feet[:, :, :MODEL_CHANNELS_PER_FOOT].reshape(len(self.t_s), -1)

    def padded(self, frames: int, rate_hz: float) -> InsoleWindow:
        """This window of n frames padded to ``frames`` (:func:`pad_frames`: its last frame repeated, stale flags
        too); the padding's times go on along the frame grid (``rate_hz``), so times still increase."""
        n = len(self.t_s)
        extra = max(0, frames - n)
        feet, stale = pad_frames(self.feet, frames), pad_frames(self.stale, frames)  # raises on an empty window
        t_s = np.concatenate([self.t_s, self.t_s[-1] + np.arange(1, extra + 1) / rate_hz])
        return InsoleWindow(t_s=t_s, feet=feet, stale=stale)


class WindowBuffer:
    """Bounded ring buffer of aligned frames (``cfg.capacity_frames``); memory never grows with run time.

    A window never mixes two time bases: a frame older than the newest (the aligner re-anchored after a device
    clock reset) empties the buffer first (counted in ``restarts``), so the next window is the new base's own,
    once it has refilled. A window across both would have times going back mid-window, which the pose history
    (edge.pose_stream) reads as frames already emitted: the poses stopped until the new clock passed the old.
    :meth:`append` hands back the old base's last window as it empties, so its last poses can still be made.
    """

    def __init__(self, cfg: WindowConfig) -> None:
        self.cfg = cfg
        cap = cfg.capacity_frames
        self._t = np.zeros(cap, dtype=np.float64)
        self._feet = np.zeros((cap, 2, FOOT_VECTOR_SIZE), dtype=np.float32)
        self._stale = np.zeros((cap, 2), dtype=bool)
        self._count = 0  # frames appended since the buffer was last emptied
        self.restarts = 0

    def __len__(self) -> int:
        return min(self._count, self.cfg.capacity_frames)

    def append(self, frame: AlignedFrame) -> InsoleWindow | None:
        """Add the newest frame. Returns None, or when it starts a new time base (class doc), the old base's newest
        frames (up to ``cfg.window_frames``): the window that base ended with, for its last poses (edge.run
        finishes it as it finishes a stream's last window)."""
        ended = None
        if self._count and frame.t_s < self._t[(self._count - 1) % self.cfg.capacity_frames] - 0.5 / self.cfg.rate_hz:
            ended = self.latest(min(len(self), self.cfg.window_frames))
            self._count = 0  # a new time base (class doc)
            self.restarts += 1
        i = self._count % self.cfg.capacity_frames
        self._t[i], self._feet[i], self._stale[i] = frame.t_s, frame.feet, frame.stale
        self._count += 1
        return ended

    def latest(self, frames: int | None = None, back: int = 0) -> InsoleWindow | None:
        """The newest ``frames`` (default ``cfg.window_frames``) frames, or None until that many arrived; with
        ``back`` > 0 the ones ending ``back`` frames before the newest (a batch that completed several hops
        gets each hop's window), None when they are no longer (or not yet) buffered."""
        n = self.cfg.window_frames if frames is None else frames
        if n + back > len(self) or n <= 0 or back < 0:
            return None
        end = self._count - back
        idx = (np.arange(end - n, end)) % self.cfg.capacity_frames
        return InsoleWindow(t_s=self._t[idx].copy(), feet=self._feet[idx].copy(), stale=self._stale[idx].copy())
