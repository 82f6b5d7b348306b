"""Kinematics for insole synthesis: resampling to the insole rate, whole-body COM, the sole frame of each foot.

World frame: the :class:`~s2m.motion.MotionClip` frame (metres, Y up, floor at y = 0). Nothing here depends on
which horizontal direction is "forward": the body-left direction of each foot comes from the skeleton
(shank x foot), so clips in any heading synthesise alike.

Foot frame (right-handed, both feet alike, as :func:`edge.samples.foot_frame_imu`): X toward the toes along
the sole, Y body-left, Z out of the sole (up when the foot is flat). It is built from the LeftFoot->LeftToeBase
segment (yaw, pitch), the static pitch of that segment in flat stance (removed so a flat foot has zero pitch)
and a damped roll from the shank/foot plane.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import butter, savgol_filter, sosfiltfilt

from edge.samples import Side
from edge.skeleton import JOINT_INDEX
from s2m.motion import MotionClip

log = logging.getLogger(__name__)

GRAVITY_M_S2 = 9.80665
UP = np.array([0.0, 1.0, 0.0])
# Fastest roll the sole frame may add per insole sample of its own (the rest is the foot axis turning): 10 deg
# at 100 Hz = 1000 deg/s, above a running foot's roll rate and half the insole gyro's range.
MAX_SOLE_ROLL_STEP_DEG = 10.0

# de Leva (1996) male segment mass fractions and COM position as a fraction of the segment from its proximal
# joint. Segments are approximated by the canonical joints (trunk split into pelvis/abdomen/thorax).
# (proximal joint, distal joint, mass fraction, COM fraction along proximal->distal; > 1 extrapolates)
_SEGMENTS: tuple[tuple[str, str, float, float], ...] = (
    ("Neck", "Head", 0.0694, 1.5),  # head + neck: COM above the head joint (skull base)
    ("Hips", "Spine", 0.1117, 0.0),  # pelvis
    ("Spine", "Spine1", 0.1633, 1.0),  # abdomen
    ("Spine3", "Neck", 0.1596, 0.5),  # thorax
    ("LeftArm", "LeftForeArm", 0.0271, 0.5772),
    ("LeftForeArm", "LeftHand", 0.0162, 0.4574),
    ("LeftForeArm", "LeftHand", 0.0061, 1.26),  # hand: ~7 cm beyond the wrist along the forearm
    ("RightArm", "RightForeArm", 0.0271, 0.5772),
    ("RightForeArm", "RightHand", 0.0162, 0.4574),
    ("RightForeArm", "RightHand", 0.0061, 1.26),
    ("LeftUpLeg", "LeftLeg", 0.1416, 0.4095),
    ("LeftLeg", "LeftFoot", 0.0433, 0.4459),
    ("LeftFoot", "LeftToeBase", 0.0137, 0.4415),
    ("RightUpLeg", "RightLeg", 0.1416, 0.4095),
    ("RightLeg", "RightFoot", 0.0433, 0.4459),
    ("RightFoot", "RightToeBase", 0.0137, 0.4415),
)

# Per foot: (hip, knee, ankle, toe base) joint names.
LEG_JOINTS: dict[Side, tuple[str, str, str, str]] = {
    Side.LEFT: ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"),
    Side.RIGHT: ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"),
}


@dataclass(frozen=True)
class FootTrack:
    """One foot's kinematics at the insole rate.

    Attributes:
        side: which foot.
        rotation: (T, 3, 3) world-from-foot rotation; columns are the foot X (toes), Y (body left), Z (sole
            normal) axes in world coordinates.
        ankle_m: (T, 3) ankle joint (LeftFoot / RightFoot), world metres.
        toe_m: (T, 3) toe-base joint (MTP), world metres.
        pitch_rad: (T,) sole pitch, + toe down (plantarflexion), 0 in flat stance.
        ankle_height_m: height of the ankle joint above the sole plane (flat-stance calibration), metres.
        foot_length_m: ankle -> toe-base distance along the sole, metres.
    """

    side: Side
    rotation: np.ndarray
    ankle_m: np.ndarray
    toe_m: np.ndarray
    pitch_rad: np.ndarray
    ankle_height_m: float
    foot_length_m: float
    sole_rotation: np.ndarray | None = None


@dataclass(frozen=True)
class BodyTrack:
    """Whole-body kinematics at the insole rate.

    Attributes:
        t_s: (T,) sample times, seconds from 0.
        rate_hz: sample rate of every array here.
        com_m: (T, 3) whole-body centre of mass, world metres.
        com_acc_m_s2: (T, 3) COM acceleration, world m/s^2.
        root_m: (T, 3) hips joint, world metres (for speed statistics).
        feet: left then right :class:`FootTrack`.
    """

    t_s: np.ndarray
    rate_hz: float
    com_m: np.ndarray
    com_acc_m_s2: np.ndarray
    root_m: np.ndarray
    feet: tuple[FootTrack, FootTrack]


def lowpass(x: np.ndarray, fs_hz: float, cutoff_hz: float) -> np.ndarray:
    """Zero-phase 4th-order Butterworth low-pass along axis 0 (returns x unchanged if too short)."""
    if cutoff_hz >= 0.45 * fs_hz or x.shape[0] < 8:
        return x.astype(np.float64)
    sos = butter(2, cutoff_hz, btype="low", fs=fs_hz, output="sos")
    padlen = min(3 * (2 * sos.shape[0] + 1), x.shape[0] - 1)
    return sosfiltfilt(sos, x.astype(np.float64), axis=0, padlen=padlen)


def resample(x: np.ndarray, fps: float, rate_hz: float, cutoff_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Low-pass at the source rate, then cubic-spline resample along axis 0.

    Args:
        x: (N, ...) samples at ``fps``.
    Returns:
        t_s: (T,) new sample times from 0 (T = floor(duration * rate) + 1), and (T, ...) resampled values.
    """
    n = x.shape[0]
    if n < 2:
        raise ValueError(f"need at least 2 frames to resample, got {n}")
    t_src = np.arange(n) / fps
    t_new = np.arange(int(np.floor(t_src[-1] * rate_hz + 1e-9)) + 1) / rate_hz
    spline = CubicSpline(t_src, lowpass(x, fps, cutoff_hz), axis=0)
    return t_new, spline(t_new)


def second_derivative(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """d^2x/dt^2 along axis 0 by central differences (edges one-sided), same shape as x."""
    dt = 1.0 / rate_hz
    return np.gradient(np.gradient(x, dt, axis=0), dt, axis=0)


def smooth_derivative(x: np.ndarray, rate_hz: float, window: int = 7, polyorder: int = 2) -> np.ndarray:
    """First time derivative along axis 0 by a Savitzky-Golay filter (local polynomial fit), same shape as x.

    A least-squares polynomial over ``window`` samples (70 ms at 100 Hz for 7) differentiates without the
    high-frequency gain of a raw finite difference (Savitzky & Golay 1964; scipy.signal.savgol_filter); it is
    zero-phase, and exact for polynomials up to ``polyorder``. Series shorter than the window fall back to
    :func:`numpy.gradient`.
    """
    window = min(window, x.shape[0] - (1 - x.shape[0] % 2))  # the longest odd window that fits
    if window <= polyorder:
        return np.gradient(x.astype(np.float64), 1.0 / rate_hz, axis=0)
    return savgol_filter(x.astype(np.float64), window, polyorder, deriv=1, delta=1.0 / rate_hz, axis=0,
                         mode="interp")  # fmt: skip


def still_weight(speed_m_s: np.ndarray, still_m_s: float, moving_m_s: float) -> np.ndarray:
    """(T,) 1 where a point is still (speed <= ``still_m_s``), 0 where it moves (>= ``moving_m_s``), linear between."""
    return np.clip((moving_m_s - speed_m_s) / max(moving_m_s - still_m_s, 1e-9), 0.0, 1.0)


def centre_of_mass(positions_m: np.ndarray) -> np.ndarray:
    """Whole-body COM from de Leva segment masses.

    Args:
        positions_m: (T, 22, 3) canonical joints.
    Returns:
        (T, 3) COM, same frame and unit.
    """
    com = np.zeros((positions_m.shape[0], 3))
    total = 0.0
    for prox, dist, mass, frac in _SEGMENTS:
        a = positions_m[:, JOINT_INDEX[prox]]
        b = positions_m[:, JOINT_INDEX[dist]]
        com += mass * (a + frac * (b - a))
        total += mass
    return com / total


def _normalise(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-9)


def _held_roll(x_axis: np.ndarray, target: np.ndarray, trust: np.ndarray, max_step_rad: float) -> np.ndarray:
    """Across axis (T, 3) of a frame whose long axis is ``x_axis`` (T, 3, unit): ``target`` where ``trust`` is 1.

    Each sample carries the previous across axis along with X (projection: no roll of its own), then turns it
    about X toward ``target`` (T, 3, unit, perpendicular to X) by ``trust`` (T,) in [0, 1] of the angle
    between them, at most ``max_step_rad`` per sample. Where trust is 1 and the target moves slower than the
    limit, the result is the target.
    """
    # A scalar loop (each sample depends on the last): plain floats run it 20x faster than numpy 3-vectors.
    out = np.empty_like(target)
    xs, ts, ws = x_axis.tolist(), target.tolist(), trust.tolist()
    y0, y1, y2 = ts[0]
    for t, ((x0, x1, x2), (t0, t1, t2), w) in enumerate(zip(xs, ts, ws)):
        d = y0 * x0 + y1 * x1 + y2 * x2
        y0, y1, y2 = y0 - d * x0, y1 - d * x1, y2 - d * x2
        n = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
        if n < 1e-6:
            y0, y1, y2 = t0, t1, t2
        else:
            y0, y1, y2 = y0 / n, y1 / n, y2 / n
        z0, z1, z2 = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0
        angle = w * math.atan2(t0 * z0 + t1 * z1 + t2 * z2, t0 * y0 + t1 * y1 + t2 * y2)
        angle = min(max(angle, -max_step_rad), max_step_rad)
        c, s = math.cos(angle), math.sin(angle)
        y0, y1, y2 = c * y0 + s * z0, c * y1 + s * z1, c * y2 + s * z2
        out[t] = (y0, y1, y2)
    return out


def _smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """0 below ``lo``, 1 above ``hi``, a C1 cubic in between."""
    u = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _flat_stance_mask(ankle: np.ndarray, toe: np.ndarray, rate_hz: float) -> np.ndarray:
    """(T,) frames where the foot is slow and low (flat stance candidates); never empty."""
    speed = np.linalg.norm(np.gradient(ankle, 1.0 / rate_hz, axis=0), axis=1)
    speed += np.linalg.norm(np.gradient(toe, 1.0 / rate_hz, axis=0), axis=1)
    low = toe[:, 1] <= np.percentile(toe[:, 1], 30) + 0.01
    mask = (speed < 0.3) & low
    if mask.sum() < 3:
        mask = speed <= np.percentile(speed, 20)
    return mask


def foot_track(
    side: Side,
    joints: dict[str, np.ndarray],
    rate_hz: float,
    roll_gain: float,
    inversion_per_pitch: float = 0.0,
    progression_offset_deg: float = 0.0,
) -> FootTrack:
    """Sole frame of one foot from its leg joints.

    Args:
        side: which foot.
        joints: joint name -> (T, 3) resampled world positions (hip, knee, ankle, toe of this side needed).
        rate_hz: sample rate.
        roll_gain: fraction of the shank-plane roll (about the sole X axis) given to the sole; the rest is
            absorbed by the subtalar joint. 0 keeps the sole level across.
        inversion_per_pitch: subtalar coupling, rad of inversion per rad of sole pitch.
        progression_offset_deg: the insole's long axis turned toe-out (about the sole normal, in the sole
            plane) from the ankle -> toe-base segment, for mocap whose segment is not the foot's long axis.
    """
    _, knee_name, ankle_name, toe_name = LEG_JOINTS[side]
    knee, ankle, toe = joints[knee_name], joints[ankle_name], joints[toe_name]
    seg = toe - ankle
    x_seg = _normalise(seg)
    y_seg = _normalise(np.cross(knee - ankle, seg))  # ankle (plantarflexion) axis, body left
    z_seg = np.cross(x_seg, y_seg)
    flat = _flat_stance_mask(ankle, toe, rate_hz)
    # The ankle->MTP segment points down even on a flat foot: rotate it toe-up by its flat-stance pitch.
    offset = float(np.median(np.arcsin(np.clip(-x_seg[flat, 1], -1.0, 1.0))))
    x_axis = np.cos(offset) * x_seg + np.sin(offset) * z_seg
    pitch = np.arcsin(np.clip(-x_axis[:, 1], -1.0, 1.0))  # + toe down
    y_level = _normalise(np.cross(UP, x_axis))
    z_level = np.cross(x_axis, y_level)
    y_anat = y_seg - np.sum(y_seg * x_axis, axis=1, keepdims=True) * x_axis
    plane_sine = np.linalg.norm(y_anat, axis=1)  # sine of the shank/foot angle: 0 when they line up
    y_anat = _normalise(y_anat)
    roll = np.arctan2(np.sum(y_anat * z_level, axis=1), np.sum(y_anat * y_level, axis=1))
    # Roll of the shank/foot plane from its flat-stance value, given to the sole as roll_gain * sin: about
    # roll_gain * roll while the foot is near flat, and continuous where that plane turns past 180 deg from
    # level, where a clipped linear gain would jump by its whole range.
    rel = np.angle(np.exp(1j * (roll - float(np.median(roll[flat])))))
    shank_roll = roll_gain * np.sin(rel)
    sign = 1.0 if side is Side.RIGHT else -1.0  # + roll lifts body-left: the medial edge of the right foot
    heel_inv = sign * inversion_per_pitch * np.maximum(-pitch, 0.0)
    push_inv = sign * inversion_per_pitch * np.maximum(pitch, 0.0)
    # Both references of that roll degenerate in swing: "level across" as the foot turns toward vertical (at
    # pitch p a heading turn d turns it by d * sin(p) about the foot's X; past vertical it is upside down), the
    # shank/foot plane as shank and foot line up. Either made the sole spin 20-180 deg in 10 ms in kicks,
    # pointed feet and fast toe-off, a roll no foot makes and beyond the 2000 deg/s gyro. The roll is trusted
    # where both are sound (the bones' sole normal within 30 deg of up, as for flat and loaded feet) and held
    # (carried along with X, no roll of its own) where either is not (beyond 60 deg).
    normal_up = np.cross(x_axis, y_anat)[:, 1]
    trust = _smoothstep(normal_up, np.cos(np.radians(60.0)), np.cos(np.radians(30.0))) * _smoothstep(
        plane_sine, 0.15, 0.35
    )

    def frame(r: np.ndarray) -> np.ndarray:
        r = np.clip(r, -0.45, 0.45)  # sole roll from level, rad
        target = np.cos(r)[:, None] * y_level + np.sin(r)[:, None] * z_level
        y_axis = _held_roll(x_axis, target, trust, np.radians(MAX_SOLE_ROLL_STEP_DEG))
        return np.stack([x_axis, y_axis, np.cross(x_axis, y_axis)], axis=-1)

    # Toe-out turns the left foot's X toward body left (+ about Z), the right foot's toward body right.
    turn = np.radians(progression_offset_deg) * (-sign)
    c, s = np.cos(turn), np.sin(turn)
    toe_out = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    rotation = frame(shank_roll + heel_inv + push_inv) @ toe_out
    sole_rotation = frame(shank_roll + heel_inv) @ toe_out
    horiz = seg - seg[:, 1:2] * UP
    ankle_height = float(np.median(ankle[flat, 1]))
    foot_length = float(np.median(np.linalg.norm(horiz[flat], axis=1)))
    return FootTrack(side, rotation, ankle, toe, pitch, ankle_height, foot_length, sole_rotation)


def body_track(
    clip: MotionClip,
    rate_hz: float,
    com_cutoff_hz: float,
    foot_cutoff_hz: float,
    roll_gain: float,
    inversion_per_pitch: float,
    progression_offset_deg: float = 0.0,
) -> BodyTrack:
    """Resample a clip to the insole rate and derive COM and both sole frames.

    Args:
        clip: the motion (any frame rate).
        rate_hz: insole rate (Moticon exports: 100 Hz).
        com_cutoff_hz: low-pass of the body joints before COM differentiation (mocap noise).
        foot_cutoff_hz: low-pass of the leg joints that drive the sole frames and the IMU.
        roll_gain, inversion_per_pitch, progression_offset_deg: see :func:`foot_track`.
    Values and their reasons: :class:`s2m.synth.SynthConfig`.
    """
    pos = clip.positions_m.astype(np.float64)
    t_s, body = resample(pos, clip.fps, rate_hz, com_cutoff_hz)
    com = centre_of_mass(body)
    com_acc = second_derivative(com, rate_hz)
    leg_names = sorted({n for names in LEG_JOINTS.values() for n in names})
    _, legs = resample(pos[:, [JOINT_INDEX[n] for n in leg_names]], clip.fps, rate_hz, foot_cutoff_hz)
    joints = {n: legs[:, i] for i, n in enumerate(leg_names)}
    coupling = (roll_gain, inversion_per_pitch, progression_offset_deg)
    feet = (
        foot_track(Side.LEFT, joints, rate_hz, *coupling),
        foot_track(Side.RIGHT, joints, rate_hz, *coupling),
    )
    log.debug(
        "%s: %d frames at %.0f Hz, COM mean height %.2f m", clip.name, t_s.size, rate_hz, com[:, 1].mean()
    )
    return BodyTrack(t_s, rate_hz, com, com_acc, body[:, JOINT_INDEX["Hips"]], feet)


def angular_rate_body(rotation: np.ndarray, rate_hz: float) -> np.ndarray:
    """Angular velocity in the rotating (foot) frame from a rotation sequence.

    Args:
        rotation: (T, 3, 3) world-from-body rotations.
    Returns:
        (T, 3) angular rate, rad/s, body axes: vee(R^T dR/dt).
    """
    r_dot = np.gradient(rotation, 1.0 / rate_hz, axis=0)
    omega = np.einsum("tji,tjk->tik", rotation, r_dot)
    return np.stack([omega[:, 2, 1] - omega[:, 1, 2], omega[:, 0, 2] - omega[:, 2, 0],
                     omega[:, 1, 0] - omega[:, 0, 1]], axis=1) * 0.5  # fmt: skip
