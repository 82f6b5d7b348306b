"""Per-foot IMU orientation: the imufusion adapter (STYLE R8: the only module that imports ``imufusion``).

Frames and conventions (quaternions are (w, x, y, z) everywhere, STYLE R2):

- *IMU foot frame*: :func:`edge.samples.foot_frame_imu` output, right-handed, X toes, Y body-left, Z up (the
  Moticon sensor sits ~11 deg pitched in the shoe, MOTICON_FORMATS.md §4).
- *Foot frame*: the IMU foot frame corrected by the mounting tilt captured at standing calibration
  (``OrientationConfig.remove_mount_tilt``); identical to the IMU foot frame before calibration.
- *World frame*: Z up (gravity is -Z), X = forward after calibration, Y = left (imufusion's NWU convention,
  with "north" being whatever heading calibration called forward; there is no magnetometer).

Per update: the gyro is bias-corrected (imufusion ``Bias``, fed only while the foot is in stance), its
yaw component is removed while the loaded foot is still (heading hold), and imufusion's ``Ahrs`` integrates
it with gravity correction over the measured dt from ``t_s`` (never the wall clock, STYLE R9).
Sensor faults never raise: non-finite samples are skipped (the state is held and flagged), dt <= 0 updates
nothing, long gaps are integrated over one nominal period and flagged (STYLE R5).
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass

import imufusion
import numpy as np

from edge.config import OrientationConfig
from edge.samples import InsoleSample, Side, foot_frame_imu

log = logging.getLogger(__name__)

_IDENTITY_WXYZ = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)
_ZERO3 = np.zeros(3, dtype=np.float32)
# Accelerometer magnitudes (g) we accept as "gravity dominated" for the first-sample tilt initialisation.
_INIT_ACC_RANGE_G = (0.7, 1.3)


class OrientationFlag(enum.IntFlag):
    """State bits of one foot's orientation (STYLE R5: state as data)."""

    NONE = 0
    INITIALISING = enum.auto()  # no valid sample yet, or imufusion's start-up ramp is running
    ACCELERATION_IGNORED = enum.auto()  # gravity correction skipped this update (swing / rejected)
    ACCELERATION_RECOVERY = enum.auto()  # imufusion forced gravity back in after a long rejection
    OVERRANGE_RECOVERY = enum.auto()  # gyro beyond range: imufusion is re-converging
    INVALID_INPUT = enum.auto()  # non-finite/implausible sample: state held, outputs are the last ones
    TIME_GAP = enum.auto()  # dt was > max_gap_s: integrated over one nominal period instead
    STALE_TIME = enum.auto()  # dt <= 0 (duplicate / out of order): nothing integrated
    HEADING_HELD = enum.auto()  # stance and still: yaw rate removed before integration
    CALIBRATED = enum.auto()  # a standing calibration has set heading (and mounting tilt)


@dataclass(frozen=True, slots=True)
class FootState:
    """One foot after orientation, for the resampler: orientation plus the sample's 25 channels.

    Attributes:
        side: which foot.
        t_s: device time of the sample, s.
        seq: the sample's sequence number.
        quat_wxyz: (4,) float32, unit quaternion (w, x, y, z) rotating foot-frame vectors into the world frame.
        acc_world_g: (3,) float32, g, linear acceleration in the world frame, gravity removed (0 at rest).
        gyro_dps: (3,) float32, deg/s, bias-corrected angular rate in the foot frame.
        contact: total force > ``contact_force_n`` (foot loaded).
        stance: contact and |gyro| < ``stance_gyro_dps`` (foot loaded and not rolling; feeds bias/heading).
        flags: :class:`OrientationFlag` bits.
        sample: the input sample (pressure_ncm2, force_n, cop, raw IMU in the insole's own axes).
    """

    side: Side
    t_s: float
    seq: int
    quat_wxyz: np.ndarray
    acc_world_g: np.ndarray
    gyro_dps: np.ndarray
    contact: bool
    stance: bool
    flags: OrientationFlag
    sample: InsoleSample

    @property
    def pressure_ncm2(self) -> np.ndarray:
        """(16,) float32, N/cm^2 (pass-through)."""
        return self.sample.pressure_ncm2

    @property
    def force_n(self) -> float:
        """Total force, N (pass-through)."""
        return self.sample.force_n

    @property
    def cop(self) -> np.ndarray:
        """(2,) float32, normalised CoP (pass-through)."""
        return self.sample.cop


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (4,) (w, x, y, z) quaternions (imufusion's Python API has no product)."""
    aw, ax, ay, az = (float(v) for v in a)
    bw, bx, by, bz = (float(v) for v in b)
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dtype=np.float32,
    )


def quat_to_euler_deg(quat_wxyz: np.ndarray) -> np.ndarray:
    """(3,) roll, pitch, yaw in degrees (Z-Y-X intrinsic, the aerospace sequence) of a (w, x, y, z) quaternion."""
    return np.asarray(imufusion.quaternion_to_euler(np.asarray(quat_wxyz, dtype=np.float64)), dtype=np.float64)


def tilt_quat_from_acc(acc: np.ndarray) -> np.ndarray:
    """(4,) (w, x, y, z) zero-yaw orientation whose gravity matches a static specific force ``acc`` (any unit).

    imufusion 1.3.3 has no "initialise from accelerometer" call and its start-up ramp lasts a fixed 3 s with
    acceleration rejection off, longer than the quiet standing that recordings begin with; so the first sample
    sets the tilt directly: roll = atan2(ay, az), pitch = atan2(-ax, hypot(ay, az)), q = Ry(pitch) * Rx(roll).
    """
    ax, ay, az = (float(v) for v in acc)
    roll = math.atan2(ay, az)
    pitch = math.atan2(-ax, math.hypot(ay, az))
    qx = np.array([math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0], dtype=np.float32)
    qy = np.array([math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0], dtype=np.float32)
    return quat_multiply(qy, qx)


def _bias_settings(cfg: OrientationConfig) -> imufusion.BiasSettings:
    """Bias settings whose per-update high-pass step equals dt / ``bias_time_constant_s`` at the nominal rate.

    imufusion's Bias fixes its cutoff in C (0.02 Hz in 1.3.3: step = 2*pi*0.02 / sample_rate per update) and
    counts samples, not seconds. We measure that constant with a probe update (so a library change cannot
    silently change our time constant), choose ``sample_rate`` to give our time constant, and set the
    stationary period to 0 because *we* decide when the foot is stationary (stance from pressure).
    """
    probe = imufusion.Bias()
    probe.set_settings(imufusion.BiasSettings(sample_rate=1.0, stationary_threshold=1e9, stationary_period=0.0))
    probe.update(np.ones(3))
    step_at_unit_rate = float(probe.get_offset()[0])  # = library constant c, step = c / sample_rate
    wanted_step = 1.0 / (cfg.sample_rate_hz * cfg.bias_time_constant_s)
    return imufusion.BiasSettings(
        sample_rate=step_at_unit_rate / wanted_step,
        stationary_threshold=cfg.bias_threshold_dps,
        stationary_period=0.0,
    )


class FootOrientationFilter:
    """Orientation of one foot from raw IMU in the IMU foot frame (no pressure needed: usable on any foot IMU).

    Fusion-shaped (STYLE R9): ``update()`` once per sample, read properties, ``reset()`` to clear.
    """

    def __init__(self, cfg: OrientationConfig) -> None:
        self.cfg = cfg
        self._nominal_dt_s = 1.0 / cfg.sample_rate_hz
        self._ahrs_settings = imufusion.AhrsSettings(
            sample_rate=cfg.sample_rate_hz,
            convention=imufusion.CONVENTION_NWU,
            gain=cfg.gain,
            gyroscope_range=cfg.gyroscope_range_dps,
            acceleration_rejection=cfg.acceleration_rejection_deg,
            magnetic_rejection=0.0,
            rejection_timeout=cfg.recovery_trigger_period_s,  # seconds; imufusion multiplies by sample_rate
        )
        self._bias_settings = _bias_settings(cfg)
        self.reset()

    def reset(self) -> None:
        """Forget orientation, bias, calibration and time."""
        self._ahrs = imufusion.Ahrs()
        self._ahrs.set_settings(self._ahrs_settings)
        self._bias = imufusion.Bias()
        self._bias.set_settings(self._bias_settings)
        self._last_t_s: float | None = None
        self._mount_inv_wxyz: np.ndarray | None = None  # inverse mounting tilt, set by calibrate()
        self._mount_matrix: np.ndarray | None = None  # IMU foot frame -> foot frame, (3, 3)
        self._quat = _IDENTITY_WXYZ.copy()
        self._acc_world = _ZERO3.copy()
        self._gyro = _ZERO3.copy()
        self._flags = OrientationFlag.INITIALISING

    @property
    def quat_wxyz(self) -> np.ndarray:
        """(4,) float32, foot frame -> world, (w, x, y, z)."""
        return self._quat

    @property
    def acc_world_g(self) -> np.ndarray:
        """(3,) float32, g, world-frame linear acceleration of the last update (gravity removed)."""
        return self._acc_world

    @property
    def gyro_dps(self) -> np.ndarray:
        """(3,) float32, deg/s, bias-corrected angular rate of the last update, foot frame."""
        return self._gyro

    @property
    def bias_dps(self) -> np.ndarray:
        """(3,) float32, deg/s, current gyro bias estimate, IMU foot frame."""
        return np.asarray(self._bias.get_offset(), dtype=np.float32)

    @property
    def flags(self) -> OrientationFlag:
        return self._flags

    @property
    def euler_deg(self) -> np.ndarray:
        """(3,) roll, pitch, yaw of :attr:`quat_wxyz`, degrees (Z-Y-X)."""
        return quat_to_euler_deg(self._quat)

    @property
    def initialised(self) -> bool:
        return self._last_t_s is not None

    def update(self, t_s: float, acc_g: np.ndarray, gyro_dps: np.ndarray, stance: bool) -> OrientationFlag:
        """Advance to one sample.

        Args:
            t_s: sample time, s (device/data time).
            acc_g: (3,) specific force, g, IMU foot frame.
            gyro_dps: (3,) angular rate, deg/s, IMU foot frame.
            stance: the foot is loaded and not rolling (enables bias re-estimation and heading hold).

        Returns:
            The flags of this update (also in :attr:`flags`).
        """
        acc = np.asarray(acc_g, dtype=np.float64)
        gyro = np.asarray(gyro_dps, dtype=np.float64)
        if not (math.isfinite(t_s) and np.isfinite(acc).all() and np.isfinite(gyro).all()):
            # Skip the sample entirely: the next good sample's dt spans it (NaN must never reach the AHRS).
            self._flags = (self._flags & OrientationFlag.CALIBRATED) | OrientationFlag.INVALID_INPUT
            return self._flags
        if self._last_t_s is None:
            self._start(t_s, acc)
            return self._flags
        dt_s = t_s - self._last_t_s
        if dt_s <= 0.0:
            self._flags = (self._flags & OrientationFlag.CALIBRATED) | OrientationFlag.STALE_TIME
            return self._flags
        self._last_t_s = t_s
        flags = self._flags & OrientationFlag.CALIBRATED
        if dt_s > self.cfg.max_gap_s:
            dt_s = self._nominal_dt_s  # the gyro between samples is unknown; gravity fixes tilt afterwards
            flags |= OrientationFlag.TIME_GAP
        if stance:
            gyro = np.asarray(self._bias.update(gyro), dtype=np.float64)
            flags |= self._hold_heading(gyro)
        else:
            gyro = gyro - self._bias.get_offset()
        self._ahrs.set_sample_period(dt_s)
        self._ahrs.update_no_magnetometer(gyro, acc)
        self._read_outputs(gyro, flags)
        return self._flags

    def _start(self, t_s: float, acc: np.ndarray) -> None:
        self._last_t_s = t_s
        norm = float(np.linalg.norm(acc))
        if _INIT_ACC_RANGE_G[0] <= norm <= _INIT_ACC_RANGE_G[1]:
            self._ahrs.set_quaternion(tilt_quat_from_acc(acc))
            self._ahrs.skip_startup()
            self._flags = OrientationFlag.NONE
        else:
            # Moving at the first sample: let imufusion's start-up ramp (high gain for 3 s) find gravity.
            self._flags = OrientationFlag.INITIALISING
        self._quat = self._output_quat()

    def _hold_heading(self, gyro: np.ndarray) -> OrientationFlag:
        """Remove the world-vertical component of a still, loaded foot's gyro in place (heading hold).

        While the foot is flat on the ground its heading cannot change, so any yaw rate left after the bias
        estimate is residual bias; integrating it is pure drift. Rotation above ``heading_hold_dps`` (pivoting
        on a loaded foot) is real and is kept. imufusion can only *set* a heading, which would also discard
        real pivots; the projection below is one dot product on imufusion's own gravity direction.
        """
        if float(np.linalg.norm(gyro)) >= self.cfg.heading_hold_dps:
            return OrientationFlag.NONE
        down = np.asarray(self._ahrs.get_gravity(), dtype=np.float64)  # world Z in the IMU frame (unit)
        if not float(down @ down) > 0.5:
            down = np.asarray(imufusion.quaternion_to_matrix(self._ahrs.get_quaternion()), np.float64)[2]
        gyro -= float(gyro @ down) * down
        return OrientationFlag.HEADING_HELD

    def _read_outputs(self, gyro: np.ndarray, flags: OrientationFlag) -> None:
        ahrs_flags = self._ahrs.get_flags()
        if ahrs_flags.startup:
            flags |= OrientationFlag.INITIALISING
        if ahrs_flags.acceleration_recovery:
            flags |= OrientationFlag.ACCELERATION_RECOVERY
        if ahrs_flags.overrange_recovery:
            flags |= OrientationFlag.OVERRANGE_RECOVERY
        if self._ahrs.get_internal_states().accelerometer_ignored:
            flags |= OrientationFlag.ACCELERATION_IGNORED
        self._flags = flags
        self._quat = self._output_quat()
        self._acc_world = np.asarray(self._ahrs.get_earth_acceleration(), dtype=np.float32)
        gyro32 = gyro.astype(np.float32)
        self._gyro = gyro32 if self._mount_matrix is None else self._mount_matrix @ gyro32

    def _output_quat(self) -> np.ndarray:
        q = np.asarray(self._ahrs.get_quaternion(), dtype=np.float32)
        return q if self._mount_inv_wxyz is None else quat_multiply(q, self._mount_inv_wxyz)

    def calibrate(self, remove_tilt: bool) -> None:
        """Standing calibration: heading := 0 (foot X = world forward), optionally capture the mounting tilt.

        Call only while the foot stands flat and faces forward. With ``remove_tilt`` the current roll/pitch
        (the sensor's tilt in the shoe) becomes the foot frame's zero, so a standing foot reads identity.
        """
        if self._last_t_s is None:
            return
        self._ahrs.set_heading(0.0)
        if remove_tilt:
            tilt = np.asarray(self._ahrs.get_quaternion(), dtype=np.float32)  # zero yaw now: pure tilt
            inv = tilt * np.array([1.0, -1.0, -1.0, -1.0], dtype=np.float32)
            self._mount_inv_wxyz = inv
            self._mount_matrix = np.asarray(imufusion.quaternion_to_matrix(tilt), np.float32)  # IMU->foot
        self._quat = self._output_quat()
        self._flags |= OrientationFlag.CALIBRATED
        log.debug("calibrated: bias %s dps, tilt removed %s", self.bias_dps, remove_tilt)


class OrientationFilter:
    """Both feet from :class:`InsoleSample`: stance from pressure, per-foot AHRS, standing calibration.

    Auto calibration: the first time both feet have stood loaded and still (|gyro| < ``heading_hold_dps``)
    for ``calibration_s`` of data time, :meth:`calibrate` runs once (if ``auto_calibrate``); it assumes the
    wearer stands with both feet facing forward, so each foot's toe direction becomes world X.
    """

    def __init__(self, cfg: OrientationConfig) -> None:
        self.cfg = cfg
        self._feet = (FootOrientationFilter(cfg), FootOrientationFilter(cfg))
        self.reset()

    def reset(self) -> None:
        """Forget both feet, the calibration and the quiet-standing timers."""
        for foot in self._feet:
            foot.reset()
        self._quiet_since_s: list[float | None] = [None, None]
        self._last_t_s: list[float | None] = [None, None]
        self._calibrated = False
        self.invalid_samples = 0  # samples whose IMU was skipped (non-finite or implausible)

    def foot(self, side: Side) -> FootOrientationFilter:
        """The filter of one foot (read its properties; do not update it directly)."""
        return self._feet[side.index]

    @property
    def calibrated(self) -> bool:
        """True once a standing calibration (auto or explicit) has run."""
        return self._calibrated

    def calibrate(self) -> bool:
        """Standing calibration now: both feet's heading -> 0 (world X = forward), mounting tilt captured.

        Returns:
            True when both feet had data (only those that had are calibrated otherwise).
        """
        for foot in self._feet:
            foot.calibrate(self.cfg.remove_mount_tilt)
        both = all(foot.initialised for foot in self._feet)
        self._calibrated = self._calibrated or both
        log.info("standing calibration %s", "done" if both else "partial (a foot has no data yet)")
        return both

    def update(self, sample: InsoleSample) -> FootState:
        """Advance the sample's foot; returns its orientation with the sample passed through."""
        foot = self._feet[sample.side.index]
        contact = math.isfinite(sample.force_n) and sample.force_n > self.cfg.contact_force_n
        if not sample.is_plausible():
            self.invalid_samples += 1
            foot.update(math.nan, _ZERO3, _ZERO3, False)  # sets INVALID_INPUT, holds the state
            return self._state(sample, foot, contact, False, valid=False)
        acc_g, gyro_dps = foot_frame_imu(sample)
        rate_dps = float(np.linalg.norm(gyro_dps - foot.bias_dps))
        stance = contact and rate_dps < self.cfg.stance_gyro_dps
        foot.update(sample.t_s, acc_g, gyro_dps, stance)
        self._track_quiet(sample, contact and rate_dps < self.cfg.heading_hold_dps)
        return self._state(sample, foot, contact, stance, valid=True)

    def _track_quiet(self, sample: InsoleSample, quiet: bool) -> None:
        i = sample.side.index
        self._last_t_s[i] = sample.t_s
        if not quiet:
            self._quiet_since_s[i] = None
            return
        if self._quiet_since_s[i] is None:
            self._quiet_since_s[i] = sample.t_s
        if self._calibrated or not self.cfg.auto_calibrate:
            return
        quiet_s = []
        for since, last in zip(self._quiet_since_s, self._last_t_s, strict=True):
            quiet_s.append(last - since if since is not None and last is not None else -1.0)
        if min(quiet_s) >= self.cfg.calibration_s:
            self.calibrate()

    @staticmethod
    def _state(
        sample: InsoleSample, foot: FootOrientationFilter, contact: bool, stance: bool, valid: bool
    ) -> FootState:
        return FootState(
            side=sample.side,
            t_s=sample.t_s,
            seq=sample.seq,
            quat_wxyz=foot.quat_wxyz,
            acc_world_g=foot.acc_world_g if valid else _ZERO3,
            gyro_dps=foot.gyro_dps if valid else _ZERO3,
            contact=contact,
            stance=stance,
            flags=foot.flags,
            sample=sample,
        )
