"""Insole IMU synthesis: specific force and angular rate at the insole's IMU, in each insole's own axes.

Chain (per foot): world kinematics of the sensor's point on the sole (lever arm from the ankle / MTP joints,
smooth Savitzky-Golay derivatives, velocity held at zero while the sole point stands still on the floor)
-> specific force R^T (a - g) and angular rate in the right-handed foot frame (X toes, Y body left, Z up) -> in-shoe mounting
(about 11° toe-down pitch plus a small random roll, MOTICON_FORMATS.md §4: a flat foot reads acc X ≈ -0.19 g)
-> heel-strike impact transients -> bias, bias drift, white noise -> saturation -> the insole's own
(left-mirrored) axes via :func:`edge.samples.sensor_frame_imu` -> quantisation (1/2048 g, 0.07 deg/s).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from edge.samples import ACC_LIMIT_G, Side, sensor_frame_imu
from s2m.synth_force import IMU_XY_NORM, InsoleLayout, sole_points
from s2m.synth_kinematics import (
    GRAVITY_M_S2,
    FootTrack,
    angular_rate_body,
    lowpass,
    smooth_derivative,
    still_weight,
)

log = logging.getLogger(__name__)

ACC_STEP_G = 1.0 / 2048.0
GYRO_STEP_DPS = 0.07
GYRO_FULL_SCALE_DPS = 2000.0


@dataclass(frozen=True)
class ImuParams:
    """Sensor model (values near the LSM6DSL and the real OpenGo recordings at rest).

    Attributes:
        tilt_deg: in-shoe pitch of the sensor, + toe down; spread_deg: per-insole random spread of the tilt,
            and std of the random mounting roll.
        acc_noise_g, gyro_noise_dps: white noise std per sample (real rest recordings: ~3 mg, ~0.1-0.4 dps).
        acc_bias_g, gyro_bias_dps: std of the constant per-insole bias (real rest gyro bias up to ~3.4 dps).
        acc_drift_g_rt_s, gyro_drift_dps_rt_s: random-walk bias drift per sqrt(second).
        impact_freq_hz, impact_damping: natural frequency and damping ratio of the heel on the shoe sole + heel
            pad (spring-damper; heel-pad/shoe stiffness ~50-150 kN/m under ~4-5 kg of foot and shank gives
            15-30 Hz, heel pads and EVA soles are strongly damped, zeta ~0.3-0.5: Aerts et al. 1995,
            Gefen 2001, Shorten 1993); see :func:`impact_pulse`.
        impact_transmission: fraction of the heel deceleration seen at the midfoot IMU. The IMU sits ~6 cm in
            front of the ankle, the heel contact ~4-5 cm behind it: a foot pivoting about the ankle moves the
            midfoot opposite to the heel, so only the part that also stops the shank reaches the IMU. 0.25 is a
            geometric guess, not a measured value (see docs/realism.md for its sensitivity).
        still_m_s, moving_m_s: speed band of the stance velocity hold (:func:`ideal_imu`): the sensor point's
            velocity is set to 0 below ``still_m_s`` and kept above ``moving_m_s`` (linear blend between). A
            planted foot does not move; what the mocap shows there is marker / joint-angle noise (CMU walks:
            ~0.5-1.2 mm rms second difference at 120 Hz in stance, i.e. 1-3 g if differentiated raw).
            Swing speeds are 1-5 m/s, heel and toe rockers ~0.3 m/s at the sensor.
        savgol_window, savgol_order: Savitzky-Golay window (samples) and polynomial order of each derivative.
            3 (a central difference: the foot low-pass before it is the smoothing) is chosen on paired real data,
            gaitmap's shoe markers through this chain against its shoe IMUs (:mod:`s2m.imu_paired`): each wider
            window agrees less, mean-cycle acc X / Y / Z corr 0.98 / 0.83 / 0.94 at 3, 0.95 / 0.72 / 0.87 at 7 (the
            window until session 33), 0.93 / 0.69 / 0.82 at 9.
    """

    tilt_deg: float = 11.0
    spread_deg: float = 1.5
    acc_noise_g: float = 0.003
    gyro_noise_dps: float = 0.15
    acc_bias_g: float = 0.008
    gyro_bias_dps: float = 1.5
    acc_drift_g_rt_s: float = 0.0003
    gyro_drift_dps_rt_s: float = 0.03
    impact_freq_hz: float = 20.0
    impact_damping: float = 0.4
    impact_transmission: float = 0.25
    still_m_s: float = 0.1
    moving_m_s: float = 0.4
    savgol_window: int = 3
    savgol_order: int = 2


def mounting_rotation(tilt_deg: float, roll_deg: float) -> np.ndarray:
    """(3, 3) foot-from-sensor rotation: pitch ``tilt_deg`` about foot Y (toe down), then roll about X."""
    p, r = np.radians(tilt_deg), np.radians(roll_deg)
    pitch = np.array([[np.cos(p), 0.0, np.sin(p)], [0.0, 1.0, 0.0], [-np.sin(p), 0.0, np.cos(p)]])
    roll = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(r), -np.sin(r)], [0.0, np.sin(r), np.cos(r)]])
    return pitch @ roll


def ideal_imu(
    foot: FootTrack, layout: InsoleLayout, rate_hz: float, params: ImuParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free IMU in the right-handed foot frame, at the sensor's point on the sole.

    The sensor point is ``IMU_XY_NORM`` on the insole, placed by :func:`s2m.synth_force.sole_points` (lever arm
    from the ankle, toes hinged at the MTP); :func:`imu_at_point` differentiates it.

    Args:
        params: sensor model (derivative window, stance speed band); None uses :class:`ImuParams` defaults.
    Returns:
        acc_g: (T, 3) specific force R^T (a - g_vec), g, foot axes; +1 g on Z when flat at rest.
        gyro_dps: (T, 3) angular rate, deg/s, foot axes.
    """
    imu_pos = sole_points(foot, layout, np.array([IMU_XY_NORM]))[:, 0, :]  # (T, 3) world m
    return imu_at_point(imu_pos, foot.rotation, rate_hz, params)


def imu_at_point(
    point_m: np.ndarray, rotation: np.ndarray, rate_hz: float, params: ImuParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free IMU of a body point: what a sensor fixed to the body, aligned with its axes, reads.

    The point is differentiated twice with Savitzky-Golay derivatives. Between the two, its velocity is scaled
    by ``1 - w``, w = :func:`still_weight` of its speed: a sole point standing on the floor has zero velocity
    (the zero-velocity condition of foot-mounted inertial navigation, Foxlin 2005, Skog et al. 2010), so stance
    reads gravity only instead of differentiated mocap noise, while swing and the rockers keep their kinematics.

    Args:
        point_m: (T, 3) world position of the sensor, m, Y up.
        rotation: (T, 3, 3) world-from-body rotations.
        params: sensor model (derivative window, stance speed band); None uses :class:`ImuParams` defaults.
    Returns:
        acc_g: (T, 3) specific force R^T (a - g_vec), g, body axes; +1 g on the body axis that points up at rest.
        gyro_dps: (T, 3) angular rate, deg/s, body axes.
    """
    p = params or ImuParams()
    vel = smooth_derivative(point_m, rate_hz, p.savgol_window, p.savgol_order)  # (T, 3) m/s
    still = still_weight(np.linalg.norm(vel, axis=1), p.still_m_s, p.moving_m_s)
    vel = vel * (1.0 - still)[:, None]
    accel = smooth_derivative(vel, rate_hz, p.savgol_window, p.savgol_order)  # (T, 3) m/s^2
    specific = accel + np.array([0.0, GRAVITY_M_S2, 0.0])
    acc = np.einsum("tji,tj->ti", rotation, specific) / GRAVITY_M_S2
    gyro = np.degrees(angular_rate_body(rotation, rate_hz))
    return acc, gyro


def impact_pulse(v0_m_s: float, rate_hz: float, params: ImuParams, t0_frac: float = 0.5) -> np.ndarray:
    """Deceleration of a heel that lands at ``v0_m_s`` on a damped spring (shoe sole + heel pad), per sample.

    The heel (effective mass of foot and shank) hits a linear spring-damper of natural frequency
    ``impact_freq_hz`` and damping ratio ``impact_damping``: x'' + 2ζω x' + ω² x = 0, x(0) = 0, x'(0) = v0. The
    contact pushes only (unilateral): the pulse ends when the spring-damper force k x + c x' first returns to 0.
    Its integral is the arrested velocity (v0 plus the small rebound), whatever the stiffness; the IMU reports it
    averaged over each sample period (the sensor's anti-alias filter), starting ``t0_frac`` of a period into the
    first sample.

    Returns:
        (S,) deceleration in m/s^2 (positive: opposing the landing velocity), one value per sample from the strike.
    """
    w = 2.0 * np.pi * params.impact_freq_hz
    z = params.impact_damping
    wd = w * np.sqrt(max(1.0 - z * z, 1e-6))
    fine = 40  # sub-steps per sample
    dt = 1.0 / (rate_hz * fine)
    t = np.arange(int(np.ceil(2.0 / params.impact_freq_hz * rate_hz * fine))) * dt
    env = np.exp(-z * w * t)
    x = v0_m_s / wd * env * np.sin(wd * t)
    v = v0_m_s * env * (np.cos(wd * t) - z * w / wd * np.sin(wd * t))
    force = w * w * x + 2.0 * z * w * v  # per unit mass
    stop = np.flatnonzero(force[1:] <= 0.0)
    force = force[: stop[0] + 1] if stop.size else force
    lead = round(t0_frac * fine)
    padded = np.concatenate([np.zeros(lead), force])
    padded = np.concatenate([padded, np.zeros(-padded.size % fine)])
    return padded.reshape(-1, fine).mean(axis=1)


def impact_transients(
    n: int,
    strikes: np.ndarray,
    heel_velocity_m_s: np.ndarray,
    rotation: np.ndarray,
    rate_hz: float,
    params: ImuParams,
    mocap_cutoff_hz: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Heel-strike transients in foot axes: (n, 3) acc [g] and (n, 3) gyro [deg/s] to add.

    The low-passed mocap leaves the heel still moving when it reaches the floor; the shoe arrests that velocity
    within a few milliseconds (:func:`impact_pulse`). The deceleration acts against the heel's world velocity
    at touchdown (vertical and fore-aft alike), reaches the midfoot IMU scaled by ``impact_transmission`` and
    is expressed in the foot frame of each sample.

    The smoothed mocap trajectory itself still brings the foot to rest, only spread over tens of milliseconds.
    With ``mocap_cutoff_hz`` (the low-pass the foot kinematics went through) only the part of the pulse that
    low-pass removed is added (pulse minus its own zero-phase low-pass at that cut-off): the impact then
    sharpens the touchdown deceleration without stopping the foot a second time (net velocity change ~0).

    Args:
        strikes: (K,) sample indices of heel strikes.
        heel_velocity_m_s: (K, 3) world velocity of the heel at touchdown (m/s; its magnitude is capped at 2).
        rotation: (n, 3, 3) world-from-foot rotations.
        mocap_cutoff_hz: cut-off of the foot kinematics' low-pass; None adds the whole pulse.
    """
    world = np.zeros((n, 3))  # m/s^2
    for k, vel in zip(strikes, heel_velocity_m_s, strict=True):
        speed = float(np.linalg.norm(vel))
        if speed < 1e-6 or k >= n:
            continue
        speed_c = min(speed, 2.0)
        pulse = impact_pulse(speed_c, rate_hz, params) * params.impact_transmission
        end = min(n, k + pulse.size)
        world[k:end] -= np.outer(pulse[: end - k], vel / speed)  # (S, 3) opposing the landing velocity
    if mocap_cutoff_hz is not None:
        world = world - lowpass(world, rate_hz, mocap_cutoff_hz)
    acc = np.einsum("tji,tj->ti", rotation, world) / GRAVITY_M_S2
    return acc, np.zeros((n, 3))


def _bias(n: int, rate_hz: float, const_std: float, drift: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) constant bias plus a random walk."""
    walk = np.cumsum(rng.normal(0.0, drift / np.sqrt(rate_hz), (n, 3)), axis=0)
    return rng.normal(0.0, const_std, (1, 3)) + walk


def sensor_imu(
    side: Side,
    acc_foot_g: np.ndarray,
    gyro_foot_dps: np.ndarray,
    rate_hz: float,
    params: ImuParams,
    rng: np.random.Generator | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Foot-frame IMU -> what the insole exports (its own axes, noisy, quantised).

    Args:
        acc_foot_g, gyro_foot_dps: (T, 3) foot-frame values (impacts already added).
        rng: source of mounting spread, bias, drift and noise; None gives the ideal tilted sensor.
    Returns:
        acc_g (T, 3) in g and gyro_dps (T, 3) in deg/s, insole axes, quantised;
        mount (3, 3) the foot-from-sensor rotation drawn (the runtime's IMU axes, before the left foot's
        export mirroring, are ``foot @ mount``);
        gyro_bias_dps (T, 3) the gyro's bias (constant + drift) in those runtime IMU axes, deg/s (zeros when
        ideal).
    """
    n = acc_foot_g.shape[0]
    if rng is None:
        mount = mounting_rotation(params.tilt_deg, 0.0)
        acc, gyro = acc_foot_g @ mount, gyro_foot_dps @ mount
        gyro_bias = np.zeros((n, 3))
    else:
        mount = mounting_rotation(
            params.tilt_deg + rng.normal(0, params.spread_deg), rng.normal(0, params.spread_deg)
        )
        acc = acc_foot_g @ mount + _bias(n, rate_hz, params.acc_bias_g, params.acc_drift_g_rt_s, rng)
        gyro_bias = _bias(n, rate_hz, params.gyro_bias_dps, params.gyro_drift_dps_rt_s, rng)
        gyro = gyro_foot_dps @ mount + gyro_bias
        acc = acc + rng.normal(0.0, params.acc_noise_g, (n, 3))
        gyro = gyro + rng.normal(0.0, params.gyro_noise_dps, (n, 3))
    acc = np.clip(acc, -ACC_LIMIT_G, ACC_LIMIT_G - ACC_STEP_G)
    gyro = np.clip(gyro, -GYRO_FULL_SCALE_DPS, GYRO_FULL_SCALE_DPS)
    acc_s, gyro_s = sensor_frame_imu(side, acc, gyro)
    acc_q = np.round(acc_s.astype(np.float64) / ACC_STEP_G) * ACC_STEP_G
    gyro_q = np.round(gyro_s.astype(np.float64) / GYRO_STEP_DPS) * GYRO_STEP_DPS
    return acc_q + 0.0, gyro_q + 0.0, mount, gyro_bias
