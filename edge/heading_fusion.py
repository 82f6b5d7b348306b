"""Pelvis-IMU heading fusion: the root heading follows the pelvis IMU on long time scales, the poses on short.

Why: the root trajectory is the sum of per-frame displacements in the insole world frame, whose yaw comes from
the foot AHRS without a magnetometer (heading hold). A residual insole z-gyro bias (and gyro scale error in
turns) makes that yaw, hence the body heading and the direction of every later step, drift. A BNO055 on the
pelvis/belt reports a heading that does not drift (NDOF: magnetometer) or drifts far less.

Model, per frame (angles about world Z up, counter-clockwise, rad):

- pose heading ``h_p``: the hip line of the pose (:attr:`edge.pose.PoseFrame.root_yaw_rad`, LeftUpLeg ->
  RightUpLeg). Preferred over the root velocity direction: it is defined while standing, and it is the facing
  even when side-stepping. Both hip line and IMU swing with gait (about +-8 deg at the stride frequency).
- measurement ``d = wrap(h_imu - h_p)`` = mount offset + insole drift + IMU error + swing/model differences.
- capture: the mount offset is the circular mean of ``d`` over the first ``heading_capture_s`` (also after
  :meth:`HeadingFusion.calibrate`); it defines zero correction.
- tracking: a first-order complementary filter ``offset += clamp(wrap(d - offset)) * dt / tau`` with
  ``tau = heading_tau_s`` (tens of seconds): gait swing at ~1 Hz is attenuated ~170x, a constant drift rate
  b is followed with a lag of b*tau (0.05 deg/s * 30 s = 1.5 deg). The clamp (``heading_max_step_deg``) bounds
  what one outlier (a magnetic transient) can do.
- correction ``c = wrap(offset - captured offset)`` is added to the pose's heading. Each frame is rotated
  about the vertical through its root, and the root trajectory is rebuilt from the input's INCREMENTS
  rotated by ``c``: positions never jump when ``c`` changes, step lengths are preserved exactly.

Staleness: with no reading newer than ``heading_stale_s`` the correction is frozen (output stays continuous:
dropping a 10 deg correction at once would spin the avatar) and the status says STALE; before the first
reading frames pass through unchanged (ABSENT). A reading from a new driver epoch (the chip was
re-initialised) in IMU mode, where the chip restarts its heading, re-captures the offset while keeping ``c``
continuous; NDOF headings are magnetic and stay comparable across epochs.

Timing: IMU readings carry the poller's clock (``time.perf_counter``); pose frames carry device time. Pass
``frame_read_s`` (the read time of each frame's own insole data, as the pose worker records) when available;
otherwise frames are mapped as ``now_s - (newest.t_s - frame.t_s) - heading_pose_lag_s``.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from bisect import bisect_left
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from edge.config import I2cConfig
from edge.i2c.bno055 import PelvisImuReading
from edge.pose import PoseFrame

_BUFFER_S = 5.0  # IMU readings kept for matching to (older) pose frames, s
_MAX_DT_S = 0.5  # a longer frame gap is integrated as this (no catch-up of a long dropout)
_MIN_HIP_M = 0.02  # hip line shorter than this: no pose heading


def wrap_rad(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class HeadingState(enum.Enum):
    """What the fusion did with the newest frame of a call."""

    ABSENT = "absent"  # no IMU reading yet: frames pass through unchanged
    CAPTURING = "capturing"  # measuring the mount offset: the held correction (0 at start) is applied
    TRACKING = "tracking"  # the correction follows the IMU
    STALE = "stale"  # no fresh IMU reading: the last correction is held


@dataclass(frozen=True, slots=True)
class HeadingFusionStatus:
    """State after one :meth:`HeadingFusion.update`.

    Attributes:
        state: see :class:`HeadingState`.
        correction_rad: yaw added to the newest frame (output heading - input heading), rad, CCW about Z.
        offset_rad: current estimate of IMU heading - pose heading, rad; None before the first capture.
        imu_age_s: ``now_s`` - time of the newest IMU reading, s; None before the first reading.
        frames_without_imu: frames of this call that did not update the estimate (no fresh IMU reading, or no
            usable hip line); the correction was held for them.
    """

    state: HeadingState
    correction_rad: float
    offset_rad: float | None
    imu_age_s: float | None
    frames_without_imu: int

    @property
    def stale(self) -> bool:
        """True when the IMU did not steer the newest frame (absent or stale)."""
        return self.state in (HeadingState.ABSENT, HeadingState.STALE)


@dataclass(frozen=True, slots=True)
class HeadingFusionResult:
    """The corrected frames (same order and count as the input) and the status."""

    frames: list[PoseFrame]
    status: HeadingFusionStatus


def _rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class HeadingFusion:
    """Stateful: ``update(frames, readings, now_s)`` once per hop; ``reset()`` when the trajectory restarts,
    ``calibrate()`` at a standing calibration (the insole world frame was re-zeroed).

    Counters: ``frames_in``, ``frames_without_imu``, ``readings_in``, ``readings_rejected`` (calibration
    below ``heading_min_calib_sys``), ``captures``.
    """

    def __init__(self, cfg: I2cConfig) -> None:
        self.cfg = cfg
        # IMU mode restarts its heading at each (re)initialisation; NDOF's is magnetic, same across epochs.
        self._relative_heading = cfg.pelvis_mode == "imu"
        self.frames_in = self.frames_without_imu = 0
        self.readings_in = self.readings_rejected = self.captures = 0
        self.reset()

    def reset(self) -> None:
        """Forget readings, offset, correction and the trajectory (counters are kept)."""
        self._imu_t: deque[float] = deque()
        self._imu_heading: deque[float] = deque()
        self._imu_epoch: deque[int] = deque()
        self._newest_reading_s: float | None = None
        self._prev_in_root: np.ndarray | None = None  # (3,) float64, m
        self._prev_out_root: np.ndarray | None = None
        self._prev_t_s: float | None = None
        self._hold_rad = 0.0  # correction kept while (re)capturing
        self.calibrate()

    def calibrate(self) -> None:
        """Standing calibration: correction back to 0 and a fresh capture of the mount offset."""
        self._hold_rad = 0.0
        self._recapture()

    def _recapture(self) -> None:
        self._captured = False
        self._offset_rad = 0.0
        self._ref_rad = 0.0
        self._cap_cos = self._cap_sin = self._cap_s = 0.0
        self._epoch: int | None = None

    @property
    def correction_rad(self) -> float:
        """Yaw currently added to the poses, rad."""
        return wrap_rad(self._offset_rad - self._ref_rad) if self._captured else self._hold_rad

    # ------------------------------------------------------------------------------------------ IMU buffer

    def _add_readings(self, readings: Sequence[PelvisImuReading]) -> None:
        for r in readings:
            self.readings_in += 1
            if r.calib_sys < self.cfg.heading_min_calib_sys or not math.isfinite(r.heading_rad):
                self.readings_rejected += 1
                continue
            if self._imu_t and r.t_s <= self._imu_t[-1]:
                continue  # out of order / duplicate
            self._imu_t.append(r.t_s)
            self._imu_heading.append(r.heading_rad)
            self._imu_epoch.append(r.epoch)
            self._newest_reading_s = r.t_s
        while self._imu_t and self._imu_t[0] < self._imu_t[-1] - _BUFFER_S:
            self._imu_t.popleft()
            self._imu_heading.popleft()
            self._imu_epoch.popleft()

    def _imu_at(self, t_s: float) -> tuple[float, int] | None:
        """(heading, epoch) at ``t_s``: interpolated between neighbours (wrap-aware), or the nearest
        reading within ``heading_stale_s``; None when there is none that close."""
        times, n = self._imu_t, len(self._imu_t)
        if n == 0:
            return None
        k = bisect_left(times, t_s)
        if 0 < k < n and self._imu_epoch[k - 1] == self._imu_epoch[k]:
            t0, t1 = times[k - 1], times[k]
            if t1 - t0 <= self.cfg.heading_stale_s:
                h0 = self._imu_heading[k - 1]
                a = (t_s - t0) / (t1 - t0)
                return wrap_rad(h0 + a * wrap_rad(self._imu_heading[k] - h0)), self._imu_epoch[k]
        j = min(max(k, 0), n - 1)
        if k > 0 and (k == n or t_s - times[k - 1] < times[k] - t_s):
            j = k - 1
        if abs(times[j] - t_s) > self.cfg.heading_stale_s:
            return None
        return self._imu_heading[j], self._imu_epoch[j]

    # -------------------------------------------------------------------------------------------- filter

    def _measure(self, d_rad: float, epoch: int, dt_s: float) -> None:
        """One IMU-vs-pose heading difference ``d_rad`` from a frame ``dt_s`` after the previous one."""
        if self._epoch is not None and epoch != self._epoch and self._relative_heading:
            # chip re-initialised (also mid-capture): new reference, same correction, capture from scratch
            self._hold_rad = self.correction_rad
            self._recapture()
        if not self._captured:
            self._epoch = epoch
            self._cap_cos += math.cos(d_rad)
            self._cap_sin += math.sin(d_rad)
            self._cap_s += dt_s
            if self._cap_s >= self.cfg.heading_capture_s and (self._cap_cos or self._cap_sin):
                mean = math.atan2(self._cap_sin, self._cap_cos)
                self._offset_rad, self._ref_rad = mean, wrap_rad(mean - self._hold_rad)
                self._captured = True
                self.captures += 1
            return
        step = math.radians(self.cfg.heading_max_step_deg)
        innovation = min(max(wrap_rad(d_rad - self._offset_rad), -step), step)
        self._offset_rad = wrap_rad(self._offset_rad + innovation * min(dt_s / self.cfg.heading_tau_s, 1.0))

    def _apply(self, frame: PoseFrame, correction_rad: float) -> PoseFrame:
        """Rotate ``frame`` by ``correction_rad`` about the vertical through its root; root = previous output
        root + the input's root increment rotated by ``correction_rad`` (z as in the input)."""
        in_root = frame.joints_m[0].astype(np.float64)
        if not np.all(np.isfinite(in_root)):  # an unusable pose passes as it is: its NaN must not stay in the state
            return frame
        if self._prev_in_root is None or self._prev_out_root is None:
            out_root = in_root.copy()
        else:
            rot = _rot_z(correction_rad)
            out_root = self._prev_out_root + rot @ (in_root - self._prev_in_root)
            out_root[2] = in_root[2]
        shifted = not np.array_equal(out_root, in_root)
        self._prev_in_root, self._prev_out_root = in_root, out_root
        if correction_rad == 0.0 and not shifted:
            return frame  # unchanged (no IMU yet, or no correction ever)
        rot = _rot_z(correction_rad)
        joints = out_root + (frame.joints_m.astype(np.float64) - in_root) @ rot.T
        velocity = rot @ frame.root_velocity_m_s.astype(np.float64)
        return dataclasses.replace(
            frame, joints_m=joints.astype(np.float32), root_velocity_m_s=velocity.astype(np.float32)
        )

    # ---------------------------------------------------------------------------------------------- API

    def update(
        self,
        frames: Sequence[PoseFrame],
        readings: Sequence[PelvisImuReading],
        now_s: float,
        frame_read_s: Sequence[float] | None = None,
    ) -> HeadingFusionResult:
        """Correct one hop of poses with the newest pelvis IMU readings.

        Args:
            frames: the hop's poses, oldest first (``StreamingPoseEstimator.update`` output).
            readings: the IMU readings since the last call, oldest first (``I2cPoller.drain_pelvis()``).
            now_s: the current time on the readings' clock (``time.perf_counter()`` by default), s.
            frame_read_s: optional, per frame, the read time of that frame's insole data on the same clock.
        Returns:
            New PoseFrames (``dataclasses.replace``; the input object itself when nothing changes) and status.
        Raises:
            ValueError: ``frame_read_s`` does not have one time per frame.
        """
        if frame_read_s is not None and len(frame_read_s) != len(frames):
            raise ValueError(f"frame_read_s has {len(frame_read_s)} times for {len(frames)} frames")
        self._add_readings(readings)
        newest_s = self._newest_reading_s
        fresh = newest_s is not None and now_s - newest_s <= self.cfg.heading_stale_s
        out: list[PoseFrame] = []
        missing = 0
        for i, frame in enumerate(frames):
            self.frames_in += 1
            dt_s = 0.0 if self._prev_t_s is None else min(max(frame.t_s - self._prev_t_s, 0.0), _MAX_DT_S)
            self._prev_t_s = frame.t_s
            if frame_read_s is not None:
                t_read = frame_read_s[i]
            else:
                t_read = now_s - (frames[-1].t_s - frame.t_s) - self.cfg.heading_pose_lag_s
            imu = self._imu_at(t_read) if fresh else None
            hip = frame.joints_m[1, :2] - frame.joints_m[5, :2]
            if imu is not None and float(np.hypot(hip[0], hip[1])) >= _MIN_HIP_M:
                self._measure(wrap_rad(imu[0] - frame.root_yaw_rad), imu[1], dt_s)
            else:
                missing += 1
            out.append(self._apply(frame, self.correction_rad))
        self.frames_without_imu += missing
        return HeadingFusionResult(out, self._status(now_s, fresh, missing))

    def _status(self, now_s: float, fresh: bool, missing: int) -> HeadingFusionStatus:
        if self._newest_reading_s is None:
            state, age = HeadingState.ABSENT, None
        else:
            age = now_s - self._newest_reading_s
            state = HeadingState.STALE if not fresh else (
                HeadingState.TRACKING if self._captured else HeadingState.CAPTURING)  # fmt: skip
        offset = self._offset_rad if self._captured else None
        return HeadingFusionStatus(state, self.correction_rad, offset, age, missing)
