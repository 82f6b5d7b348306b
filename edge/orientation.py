"""Per-foot IMU orientation: the imufusion adapter (STYLE R8: the only module that imports ``imufusion``).

Frames and conventions (quaternions are (w, x, y, z) everywhere, STYLE R2):

- *IMU foot frame*: :func:`edge.samples.foot_frame_imu` output, right-handed, X toes, Y body-left, Z up (the
  Moticon sensor sits ~11 deg pitched in the shoe, MOTICON_FORMATS.md §4).
- *Foot frame*: the IMU foot frame corrected by the mounting tilt captured at standing calibration
  (``OrientationConfig.remove_mount_tilt``); identical to the IMU foot frame before calibration.
- *World frame*: Z up (gravity is -Z), X = forward after calibration, Y = left (imufusion's NWU convention,
  with "north" being whatever heading calibration called forward; there is no magnetometer).

Per update: the gyro is bias-corrected (imufusion ``Bias``, fed only once a loaded foot has been still for
``bias_settle_s``), its yaw component is removed while the loaded foot is still (heading hold), and
imufusion's ``Ahrs`` integrates it with gravity correction over the measured dt from ``t_s`` (never the wall
clock, STYLE R9).
Sensor faults never raise: non-finite samples are skipped (the state is held and flagged), dt <= 0 updates
nothing, long gaps are integrated over one nominal period from a tilt re-set by gravity (heading kept) and
flagged (STYLE R5), and so is a time stepping back by more than ``edge.samples.CLOCK_RESET_S`` (a restarted
device clock), which starts a new time base.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import imufusion
import numpy as np

from edge.config import OrientationConfig
from edge.rotations import quat_multiply  # re-exported: edge.orientation.quat_multiply stays public
from edge.samples import ACC_LIMIT_G, CLOCK_RESET_S, GYRO_LIMIT_DPS, InsoleSample, Side, foot_frame_imu

log = logging.getLogger(__name__)

_IDENTITY_WXYZ = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)
_ZERO3 = np.zeros(3, dtype=np.float32)
# Accelerometer magnitudes (g) we accept as "gravity dominated" for the first-sample tilt initialisation.
_INIT_ACC_RANGE_G = (0.7, 1.3)
# imufusion's no-magnetometer update zeroes the heading while its start-up ramp runs, and a gyro beyond its
# range restarts that ramp: once the heading is known, updates pass this "no magnetometer" to its full update
# instead (identical outside the ramp; a zero magnetometer is skipped).
_NO_MAGNETOMETER = [0.0, 0.0, 0.0]


class OrientationFlag(enum.IntFlag):
    """State bits of one foot's orientation (STYLE R5: state as data)."""

    NONE = 0
    INITIALISING = enum.auto()  # no valid sample yet, or imufusion's start-up ramp is running
    ACCELERATION_IGNORED = enum.auto()  # gravity correction skipped this update (swing / rejected)
    ACCELERATION_RECOVERY = enum.auto()  # imufusion forced gravity back in after a long rejection
    OVERRANGE_RECOVERY = enum.auto()  # gyro beyond range: imufusion is re-converging
    INVALID_INPUT = enum.auto()  # non-finite/implausible sample: state held, outputs are the last ones
    TIME_GAP = enum.auto()  # dt > max_gap_s, or < -CLOCK_RESET_S (clock restart): one nominal period integrated
    STALE_TIME = enum.auto()  # -CLOCK_RESET_S <= dt <= 0 (duplicate / out of order): nothing integrated
    HEADING_HELD = enum.auto()  # stance and still: yaw rate removed before integration
    CALIBRATED = enum.auto()  # a standing calibration has set heading (and mounting tilt)


@dataclass(frozen=True, slots=True)
class FootState:
    """One foot after orientation, for the resampler: orientation plus the sample's 25 channels.

    Attributes:
        side: which foot.
        t_s: device time of the sample, s.
        seq: the sample's sequence number.
        quat_wxyz: (4,) float32, unit (w, x, y, z), rotates foot-frame vectors into the world frame.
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

    # Pass-through of the sample's other channels, so the resampler needs only this object.
    @property
    def pressure_ncm2(self) -> np.ndarray:
        """(16,) float32, N/cm^2."""
        return self.sample.pressure_ncm2

    @property
    def force_n(self) -> float:
        """Total force, N."""
        return self.sample.force_n

    @property
    def cop(self) -> np.ndarray:
        """(2,) float32, normalised CoP."""
        return self.sample.cop


def quat_to_euler_deg(quat_wxyz: np.ndarray) -> np.ndarray:
    """(3,) float64 roll, pitch, yaw in degrees (Z-Y-X: yaw about world Z, then pitch, then roll)."""
    return np.asarray(imufusion.quaternion_to_euler(np.asarray(quat_wxyz, np.float64)), np.float64)


def tilt_quat_from_acc(acc: Sequence[float]) -> list[float]:
    """(w, x, y, z) zero-yaw orientation whose gravity matches a static specific force ``acc`` (any unit).

    imufusion 1.3.3 has no "initialise from accelerometer" call, and its start-up ramp lasts a fixed 3 s with
    acceleration rejection off: longer than the quiet standing recordings begin with (gaitmap walks after
    0.9 s). So the first sample sets the tilt: roll = atan2(ay, az), pitch = atan2(-ax, hypot(ay, az)),
    q = Ry(pitch) * Rx(roll).
    """
    ax, ay, az = (float(v) for v in acc)
    roll = math.atan2(ay, az)
    pitch = math.atan2(-ax, math.hypot(ay, az))
    qx = [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]
    qy = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
    return quat_multiply(qy, qx)


def _imu_plausible(acc: list[float], gyro: list[float]) -> bool:
    """Finite and within what the LSM6DSL can report (else a corrupted sample); plain floats for speed."""
    total = sum(acc) + sum(gyro)
    if not math.isfinite(total):
        return False
    return max(map(abs, acc)) <= ACC_LIMIT_G and max(map(abs, gyro)) <= GYRO_LIMIT_DPS


def _bias_settings(cfg: OrientationConfig) -> imufusion.BiasSettings:
    """Bias settings whose per-update high-pass step equals dt / ``bias_time_constant_s`` at the nominal rate.

    imufusion's Bias fixes its cutoff in C (0.02 Hz in 1.3.3: step = 2*pi*0.02 / sample_rate per update) and
    counts samples, not seconds. We measure that constant with a probe update (so a library change cannot
    silently change our time constant), choose ``sample_rate`` to give our time constant, and set the
    stationary period to 0 because the filter decides stillness itself, in data time (``_learn_bias``).
    """
    probe = imufusion.Bias()
    probe.set_settings(
        imufusion.BiasSettings(sample_rate=1.0, stationary_threshold=1e9, stationary_period=0.0)
    )
    probe.update(np.ones(3))
    step_at_unit_rate = float(probe.get_offset()[0])  # = library constant c, step = c / sample_rate
    wanted_step = 1.0 / (cfg.sample_rate_hz * cfg.bias_time_constant_s)
    return imufusion.BiasSettings(
        sample_rate=step_at_unit_rate / wanted_step,
        stationary_threshold=cfg.bias_threshold_dps,
        stationary_period=0.0,
    )


class FootOrientationFilter:
    """Orientation of one foot from raw IMU in the IMU foot frame (no pressure needed: any foot IMU works).

    Fusion-shaped (STYLE R9): ``update()`` once per sample, read properties, ``reset()`` to clear. The inner
    loop works on Python floats (imufusion accepts sequences): numpy's per-call overhead on 3-vectors would
    dominate the 200 updates/s budget on a Pi.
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
        self._bias_list = [0.0, 0.0, 0.0]
        self._still_s = 0.0  # data time the loaded foot has been still (bias learning gate)
        self._last_t_s: float | None = None
        self._mount_inv: list[float] | None = None  # inverse mounting tilt (w, x, y, z), set by calibrate()
        self._mount_matrix: np.ndarray | None = None  # (3, 3) IMU foot frame -> foot frame
        self._start_quat: np.ndarray | None = None  # set by start_at(): the first update starts from it
        self._quat = _IDENTITY_WXYZ.copy()
        self._acc_world = _ZERO3.copy()
        self._gyro = _ZERO3.copy()
        self._flags = OrientationFlag.INITIALISING
        self._heading_unknown = True  # the first start-up ramp runs (imufusion holds the heading at 0)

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
    def bias_dps(self) -> tuple[float, float, float]:
        """Current gyro bias estimate (x, y, z), deg/s, IMU foot frame."""
        b = self._bias_list
        return (b[0], b[1], b[2])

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

    def update(
        self, t_s: float, acc_g: Sequence[float], gyro_dps: Sequence[float], stance: bool
    ) -> OrientationFlag:
        """Advance to one sample.

        Args:
            t_s: sample time, s (device/data time).
            acc_g: (3,) specific force, g, IMU foot frame.
            gyro_dps: (3,) angular rate, deg/s, IMU foot frame.
            stance: the foot is loaded and not rolling (enables bias re-estimation and heading hold).

        Returns:
            The flags of this update (also in :attr:`flags`).
        """
        acc = [float(v) for v in acc_g]
        gyro = [float(v) for v in gyro_dps]
        calibrated = self._flags & OrientationFlag.CALIBRATED
        if not (math.isfinite(t_s) and math.isfinite(sum(acc)) and math.isfinite(sum(gyro))):
            # Skip the sample entirely: the next good sample's dt spans it (NaN must never reach the AHRS).
            self._flags = OrientationFlag(calibrated | OrientationFlag.INVALID_INPUT)
            return self._flags
        if self._last_t_s is None:
            self._start(t_s, acc)
            return self._flags
        dt_s = t_s - self._last_t_s
        if -CLOCK_RESET_S <= dt_s <= 0.0:  # a duplicate or reordered sample
            self._flags = OrientationFlag(calibrated | OrientationFlag.STALE_TIME)
            return self._flags
        self._last_t_s = t_s
        flags = int(calibrated)
        # A gap, or a restarted device clock (a new time base from here: the foot itself turned on meanwhile)
        if dt_s > self.cfg.max_gap_s or dt_s < 0.0:
            dt_s = self._nominal_dt_s  # the gyro between samples is unknown; gravity sets the tilt again
            flags |= OrientationFlag.TIME_GAP
            self._restart_tilt(acc)
        b = self._bias_list
        gyro = [gyro[0] - b[0], gyro[1] - b[1], gyro[2] - b[2]]
        if stance:
            self._learn_bias(gyro, dt_s, [gyro[0] + b[0], gyro[1] + b[1], gyro[2] + b[2]])
            flags |= self._hold_heading(gyro)
        else:
            self._still_s = 0.0
        self._ahrs.set_sample_period(dt_s)
        if self._heading_unknown:
            self._ahrs.update_no_magnetometer(gyro, acc)
        else:
            self._ahrs.update(gyro, acc, _NO_MAGNETOMETER)
        self._read_outputs(gyro, flags)
        return self._flags

    def _learn_bias(self, corrected: list[float], dt_s: float, raw: list[float]) -> None:
        """Feed imufusion's Bias once the loaded foot has been still for ``bias_settle_s`` of data time.

        Walking mid-stance rolls at a few deg/s for ~0.3 s; learning from it biases the gyro (measured on
        gaitmap: tilt errors x2). imufusion's own stationary timer counts samples it is fed and cannot see the
        swing phases we do not feed it, so the stillness timer lives here, in seconds from ``t_s``.
        """
        limit = self.cfg.bias_threshold_dps
        if max(map(abs, corrected)) >= limit:
            self._still_s = 0.0
            return
        self._still_s += dt_s
        if self._still_s >= self.cfg.bias_settle_s:
            self._bias.update(raw)
            self._bias_list = self._bias.get_offset().tolist()

    def start_at(self, quat_wxyz: Sequence[float], bias_dps: Sequence[float] | None = None) -> None:
        """Start from a known orientation (IMU foot frame -> world, w x y z) instead of the first sample's gravity.

        For data that begins mid-stride (a mocap clip cut from a longer take): its first samples hold motion
        as well as gravity, and imufusion's start-up ramp (gain 10 for 3 s) fuses that motion into the tilt.
        Measured on synthetic 3 s CMU walks: 12-30 deg of tilt error for the whole clip, against < 1 deg for
        clips that begin standing. A filter that has run since the wearer stood up, as on the Pi, holds the
        true orientation when such a clip would begin; this sets it. Only before the first update.

        ``bias_dps`` (x, y, z), deg/s, IMU foot frame: the gyro bias such a filter learned while the wearer
        stood (``_learn_bias``). Without it a clip cut mid-walk starts with no bias estimate and, as walking
        never holds a foot still for ``bias_settle_s``, integrates the whole bias in every swing (measured on
        synthetic 3 s walks with the OpenGo's 1.5 deg/s per-axis bias: each foot's heading wandered by 5-6 deg
        sd by the end; the real recordings begin standing, so the Pi would have learned it).

        Raises:
            RuntimeError: the filter has already started.
            ValueError: not a finite, non-zero 4-vector.
        """
        if self._last_t_s is not None:
            raise RuntimeError("start_at(): the filter has already started; reset() first")
        q = np.asarray(quat_wxyz, dtype=np.float64).reshape(-1)
        norm = float(np.linalg.norm(q)) if q.shape == (4,) else 0.0
        if not (math.isfinite(norm) and norm > 1e-6):
            raise ValueError(f"start_at(): expected a finite non-zero (w, x, y, z) quaternion, got {quat_wxyz!r}")
        if bias_dps is not None:
            self.set_bias(bias_dps)
        self._start_quat = (q / norm).astype(np.float32)

    def set_bias(self, bias_dps: Sequence[float]) -> None:
        """Replace the gyro bias estimate: (x, y, z), deg/s, IMU foot frame (learning goes on from it).

        Raises:
            ValueError: not a finite 3-vector.
        """
        b = np.asarray(bias_dps, dtype=np.float64)
        if b.shape != (3,) or not np.all(np.isfinite(b)):
            raise ValueError(f"set_bias(): expected a finite (x, y, z) gyro bias in deg/s, got {bias_dps!r}")
        self._bias.set_offset(b.astype(np.float32))
        self._bias_list = b.tolist()

    def _start(self, t_s: float, acc: list[float]) -> None:
        self._last_t_s = t_s
        if self._start_quat is not None:
            self._ahrs.set_quaternion(self._start_quat)
            self._ahrs.skip_startup()
            self._flags = OrientationFlag.NONE
            self._heading_unknown = False
            self._quat = self._output_quat()
            return
        norm = math.sqrt(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2])
        if _INIT_ACC_RANGE_G[0] <= norm <= _INIT_ACC_RANGE_G[1]:
            self._ahrs.set_quaternion(np.array(tilt_quat_from_acc(acc)))
            self._ahrs.skip_startup()
            self._flags = OrientationFlag.NONE
            self._heading_unknown = False
        else:
            # Moving at the first sample: let imufusion's start-up ramp (high gain for 3 s) find gravity.
            self._flags = OrientationFlag.INITIALISING
        self._quat = self._output_quat()

    def _restart_tilt(self, acc: list[float]) -> None:
        """After a gap the foot may have tilted by anything: set the tilt again as :meth:`_start` does,
        keeping the heading (without a magnetometer the best guess). Integrating on would leave the old tilt
        for ``recovery_trigger_period_s``: acceleration rejection ignores a gravity that disagrees by more
        than ``acceleration_rejection_deg``."""
        q = self._ahrs.get_quaternion()
        norm = math.sqrt(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2])
        if _INIT_ACC_RANGE_G[0] <= norm <= _INIT_ACC_RANGE_G[1]:
            w, x, y, z = q.tolist()
            half_yaw = 0.5 * math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
            heading = [math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw)]
            self._ahrs.set_quaternion(np.array(quat_multiply(heading, tilt_quat_from_acc(acc))))
        else:  # moving: imufusion's start-up ramp finds gravity (no rejection), from the held orientation
            self._ahrs.restart()
            self._ahrs.set_quaternion(q)

    def _hold_heading(self, gyro: list[float]) -> int:
        """Remove the world-vertical component of a still, loaded foot's gyro in place (heading hold).

        While the foot is flat on the ground its heading cannot change, so any yaw rate left after the bias
        estimate is residual bias; integrating it is pure drift. Rotation above ``heading_hold_dps`` (pivoting
        on a loaded foot) is real and is kept. imufusion can only *set* a heading, which would also discard
        real pivots; the projection below is one dot product on imufusion's own gravity direction.
        """
        gx, gy, gz = gyro
        if gx * gx + gy * gy + gz * gz >= self.cfg.heading_hold_dps**2:
            return 0
        ux, uy, uz = self._ahrs.get_gravity().tolist()  # world Z in the IMU frame (unit; 0 before 1st update)
        if ux * ux + uy * uy + uz * uz < 0.5:
            ux, uy, uz = imufusion.quaternion_to_matrix(self._ahrs.get_quaternion())[2].tolist()
        yaw_rate = gx * ux + gy * uy + gz * uz
        gyro[0], gyro[1], gyro[2] = gx - yaw_rate * ux, gy - yaw_rate * uy, gz - yaw_rate * uz
        return OrientationFlag.HEADING_HELD

    def _read_outputs(self, gyro: list[float], flags: int) -> None:
        ahrs_flags = self._ahrs.get_flags()
        if ahrs_flags.startup:
            flags |= OrientationFlag.INITIALISING
        else:
            self._heading_unknown = False
        if ahrs_flags.acceleration_recovery:
            flags |= OrientationFlag.ACCELERATION_RECOVERY
        if ahrs_flags.overrange_recovery:
            flags |= OrientationFlag.OVERRANGE_RECOVERY
        if self._ahrs.get_internal_states().accelerometer_ignored:
            flags |= OrientationFlag.ACCELERATION_IGNORED
        self._flags = OrientationFlag(flags)
        self._quat = self._output_quat()
        self._acc_world = self._ahrs.get_earth_acceleration()  # float32 (3,), a new array each call
        gyro32 = np.array(gyro, dtype=np.float32)
        self._gyro = gyro32 if self._mount_matrix is None else self._mount_matrix @ gyro32

    def _output_quat(self) -> np.ndarray:
        q = self._ahrs.get_quaternion()  # float32 (4,) (w, x, y, z), IMU foot frame -> world
        if self._mount_inv is None:
            return q
        return np.array(quat_multiply(q.tolist(), self._mount_inv), dtype=np.float32)

    def calibrate(self, remove_tilt: bool, rest_gyro_dps: Sequence[float] | None = None) -> None:
        """Standing calibration: heading := 0 (foot X = world forward), optionally capture the mounting tilt.

        Call only while the foot stands flat and faces forward. With ``remove_tilt`` the current roll/pitch
        (the sensor's tilt in the shoe) becomes the foot frame's zero, so a standing foot reads identity.
        ``rest_gyro_dps``: the mean raw gyro (IMU foot frame) over the quiet standing just before: the zero-rate
        offset, which becomes the bias estimate (:meth:`set_bias`).
        """
        if self._last_t_s is None:
            return
        if rest_gyro_dps is not None:
            self.set_bias(rest_gyro_dps)
        self._ahrs.set_heading(0.0)
        if remove_tilt:
            tilt = self._ahrs.get_quaternion()  # zero yaw now: pure tilt, IMU foot frame -> level
            w, x, y, z = tilt.tolist()
            self._mount_inv = [w, -x, -y, -z]
            self._mount_matrix = np.asarray(imufusion.quaternion_to_matrix(tilt), np.float32)  # IMU -> foot
        self._quat = self._output_quat()
        self._flags |= OrientationFlag.CALIBRATED
        log.debug("calibrated: bias %s dps, tilt removed %s", self.bias_dps, remove_tilt)


class OrientationFilter:
    """Both feet from :class:`InsoleSample`: stance from pressure, per-foot AHRS, standing calibration.

    Auto calibration: the first time both feet have stood loaded and still (|gyro| < ``calibration_gyro_dps``)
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
        self._quiet_gyro_sum = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]  # per foot: raw gyro summed since quiet_since
        self._quiet_n = [0, 0]
        self._last_t_s: list[float | None] = [None, None]
        self._calibrated = False
        self.invalid_samples = 0  # samples whose IMU was skipped (non-finite or beyond sensor range)

    def foot(self, side: Side) -> FootOrientationFilter:
        """The filter of one foot (read its properties; do not update it directly)."""
        return self._feet[side.index]

    @property
    def calibrated(self) -> bool:
        """True once a standing calibration (auto or explicit) has run."""
        return self._calibrated

    def calibrate(self) -> bool:
        """Standing calibration now: both feet's heading -> 0 (world X = forward), mounting tilt captured, and
        each foot that has stood quiet for at least half of ``calibration_s`` takes its mean raw gyro over that
        time as its bias.

        Why the bias: walking never holds a foot still for ``bias_settle_s``, so a bias not learned while
        standing is integrated in every swing (the OpenGo's zero-rate offsets are 1-3 deg/s per axis; at 1.5
        deg/s each foot's heading wandered by 5-6 deg sd over synthetic 3 s walks). imufusion's own learning
        (time constant ``bias_time_constant_s``) held 50-70 % of it by the first step of the real recordings,
        which begin with ~2 s of standing; the quiet window's mean holds all of it.

        Returns:
            True when both feet had data (only those that had are calibrated otherwise).
        """
        for i, foot in enumerate(self._feet):
            n, since, last = self._quiet_n[i], self._quiet_since_s[i], self._last_t_s[i]
            quiet_long = since is not None and last is not None and last - since >= 0.5 * self.cfg.calibration_s
            rest = [v / n for v in self._quiet_gyro_sum[i]] if quiet_long and n > 0 else None
            foot.calibrate(self.cfg.remove_mount_tilt, rest)
        both = all(foot.initialised for foot in self._feet)
        self._calibrated = self._calibrated or both
        log.info("standing calibration %s", "done" if both else "partial (a foot has no data yet)")
        return both

    def start_at(self, side: Side, quat_wxyz: Sequence[float], bias_dps: Sequence[float] | None = None) -> None:
        """One foot's known starting orientation and gyro bias (:meth:`FootOrientationFilter.start_at`)."""
        self._feet[side.index].start_at(quat_wxyz, bias_dps)

    def update(self, sample: InsoleSample) -> FootState:
        """Advance the sample's foot; returns its orientation with the sample passed through."""
        foot = self._feet[sample.side.index]
        force_n = sample.force_n
        contact = math.isfinite(force_n) and force_n > self.cfg.contact_force_n
        acc_g, gyro_dps = foot_frame_imu(sample)
        acc, gyro = acc_g.tolist(), gyro_dps.tolist()
        if not _imu_plausible(acc, gyro):
            self.invalid_samples += 1
            foot.update(math.nan, acc, gyro, False)  # sets INVALID_INPUT, holds the state
            return self._state(sample, foot, contact, False, valid=False)
        b = foot.bias_dps
        rate_sq = (gyro[0] - b[0]) ** 2 + (gyro[1] - b[1]) ** 2 + (gyro[2] - b[2]) ** 2
        stance = contact and rate_sq < self.cfg.stance_gyro_dps**2
        gap = foot.update(sample.t_s, acc, gyro, stance) & OrientationFlag.TIME_GAP  # no data is not quiet
        self._track_quiet(sample, contact and rate_sq < self.cfg.calibration_gyro_dps**2, gyro, bool(gap))
        return self._state(sample, foot, contact, stance, valid=True)

    def _track_quiet(self, sample: InsoleSample, quiet: bool, gyro_dps: list[float], gap: bool) -> None:
        i = sample.side.index
        self._last_t_s[i] = sample.t_s
        if not quiet:
            self._quiet_since_s[i] = None
            return
        since = self._quiet_since_s[i]
        if since is None or sample.t_s < since or gap:  # (or a restarted clock; a gap is not quiet standing)
            self._quiet_since_s[i] = sample.t_s
            self._quiet_gyro_sum[i], self._quiet_n[i] = [0.0, 0.0, 0.0], 0
        acc = self._quiet_gyro_sum[i]
        acc[0], acc[1], acc[2] = acc[0] + gyro_dps[0], acc[1] + gyro_dps[1], acc[2] + gyro_dps[2]
        self._quiet_n[i] += 1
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
