"""Foot odometry: each insole's IMU dead-reckoned between zero-velocity stances (foot-mounted INS with ZUPT).

Why: the displacement regressor reads a window of IMU features and has no memory of where a foot landed, so its
root path drifts (9 % of the distance on held-out walks). A foot on the floor does not move, and the insole
says when it is on the floor; between two stances its world acceleration, integrated twice, gives the stride
(Foxlin 2005, "Pedestrian tracking with shoe-mounted inertial sensors"; Skog et al. 2010 on zero-velocity
detection). The error is reset every step instead of growing with the walk.

Per foot, at the sensor rate (100 Hz, before resampling: integrating 30 Hz point samples of the swing's
acceleration reads strides 11 % off on the gaitmap walk, 4.5 % at 100 Hz):

- *zero velocity*: the orientation stage's stance (loaded and |gyro| < ``orientation.stance_gyro_dps``) with
  |world acc| < ``stance_acc_g`` for ``stance_settle_s`` (a heel touching down at 1 m/s is loaded before it has
  stopped: landing there took half a metre off a synthetic dance stride), or an
  unloaded foot that has been still (|gyro| < ``still_gyro_dps`` and |world acc| < ``still_acc_g``) for
  ``still_settle_s``: sitting, feet in the air. Mid-swing passes through both limits for an instant at full
  speed (no rotation, no acceleration: 1.5 m/s), so stillness needs time. The velocity is 0 and the position
  held.
- *swing*: velocity and position integrated from the world acceleration (gravity removed, trapezoidal).
- *landing* (zero velocity again after a swing): the velocity the integration reached is all error, and if it
  grew linearly over the swing (a tilt or bias error does) the position carries half of it times the swing's
  duration: that much is taken back (linear de-drift), then the velocity is zeroed.
- *running contact*: a running foot in contact keeps turning (50-100 deg/s at 1-5 g on the synthetic runs) and
  never meets the stance limits, yet its sensor point nearly stops once per contact (0.1-0.3 m/s). A loaded
  contact of at least ``contact_min_s`` without a zero-velocity stance gets one late: when the foot lifts, its
  quietest sample (least ``(|gyro| / contact_gyro_dps)^2 + (|world acc| / contact_acc_g)^2``, gaitmap's
  minimum-velocity event) is taken as the landing, and the samples since are integrated again from zero
  velocity there. The track is then *fixed* (as good as a stance's) for ``fix_hold_s``.
- *untrusted track*: a swing longer than ``max_swing_s`` (jumps, a foot in the air without stillness), a
  landing whose velocity error exceeds ``max_landing_error_m_s`` (no real landing), a gap in the data or an
  implausible sample: the integration stops (position held) and the landing after it is
  flagged untrusted, so the root fusion re-anchors that foot instead of pulling the root to a wrong place.

Position: world frame of this foot's AHRS (X forward, Y left, Z up), metres, from wherever the foot was at its
first sample (0, 0, 0). Vertical is integrated too but no consumer trusts it (the floor is known in stance).

Fusion-shaped stateful stage (STYLE R9): ``FootOdometry(cfg, stance_gyro_dps)``, ``update(state) ->
FootTrack``, ``reset()``; time from the samples' device times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from edge.config import OdometryConfig
from edge.orientation import FootState, OrientationFlag
from edge.samples import CLOCK_RESET_S

STANDARD_GRAVITY_M_S2 = 9.80665
# A longer gap between a foot's samples leaves its velocity unknown: the track is not trusted across it.
MAX_GAP_S = 0.25
# A contact of more than this many samples (3 s at 100 Hz) without standing still is not running: it gets no
# late zero-velocity update (its samples are not all kept: the bound keeps memory fixed).
MAX_CONTACT_SAMPLES = 300


@dataclass(frozen=True, slots=True)
class FootTrack:
    """One foot's odometry after one sample.

    Attributes:
        position_m: (3,) float64, m, world frame of the foot's AHRS, since its first sample.
        zero_velocity: the foot is taken as not moving (stance or still) at this sample.
        trusted: the position is fixed and the track since the foot's previous landing was integrated whole (no
            over-long swing, gap or invalid sample); False also before the first swing has landed.
        epoch: untrusted landings so far: positions of one epoch share one frame offset, a new epoch does not.
        fixed: the position is as good as a stance's: at zero velocity, or within ``fix_hold_s`` after a running
            contact's late zero-velocity update. What the root fusion and the stride tracker read.
    """

    position_m: np.ndarray
    zero_velocity: bool
    trusted: bool
    epoch: int = 0
    fixed: bool = False


class FootIntegrator:
    """Strapdown integration of one foot between zero-velocity updates (floats: 200 updates/s on a Pi).

    Any foot IMU works: :meth:`update` takes the world acceleration and the two zero-velocity cues, so a
    recording without pressure (the gaitmap walk) is checked with a gyro/acc stance instead."""

    def __init__(self, cfg: OdometryConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self.p = [0.0, 0.0, 0.0]  # position, m
        self.v = [0.0, 0.0, 0.0]  # velocity, m/s
        self.a = [0.0, 0.0, 0.0]  # last world acceleration, m/s^2
        self.t_s: float | None = None
        self.swing_s = 0.0  # time since the last zero-velocity sample, s
        self.swing_ok = False  # the current swing (or stance after it) is integrated whole
        self.landed_ok = False  # the last landing came after a whole swing
        self.still_s = 0.0  # data time the unloaded foot has looked still, s
        self.epoch = 0  # untrusted landings so far
        self.stance_s = 0.0  # data time the foot has been in (acceleration-gated) stance, s
        # The current contact's samples after integration, for a late zero-velocity update: (quietness, t_s,
        # swing_s, swing_ok, p, v, a). Empty outside a contact and once the contact reached zero velocity.
        self.contact: list[tuple[float, float, float, bool, list[float], list[float], list[float]]] = []
        self.contact_zv = False  # the current contact has had a zero-velocity stance
        self.fixed_until_s = -math.inf  # device time a late update keeps the track fixed until, s

    def update(self, t_s: float, acc_world_g: np.ndarray, stance: bool, still: bool, valid: bool,
               quietness: float | None = None) -> FootTrack:  # fmt: skip
        """One sample.

        Args:
            t_s: device time, s.
            acc_world_g: (3,) world acceleration, gravity removed, g.
            stance: loaded and not rolling (the orientation stage's stance).
            still: :func:`is_still` holds for this sample.
            valid: False for a sample the orientation stage skipped (non-finite or beyond sensor range).
            quietness: the loaded foot's :func:`contact_quietness`; None when the foot is not loaded (or the
                recording has no pressure): no running-contact update.
        """
        a = [float(acc_world_g[i]) * STANDARD_GRAVITY_M_S2 for i in range(3)]
        if self.t_s is None or not (valid and math.isfinite(t_s) and all(map(math.isfinite, a))):
            if self.t_s is None and valid and math.isfinite(t_s):
                self.t_s, self.a = t_s, a if all(map(math.isfinite, a)) else [0.0, 0.0, 0.0]
            self._break()
            return self._track(False)
        dt = t_s - self.t_s
        if -CLOCK_RESET_S <= dt <= 0.0:  # a duplicate or reordered sample
            return self._track(stance)
        if dt < 0.0:  # the device clock restarted: a new time base from here, the track broken as by a gap
            self.t_s, self.a, self.still_s, self.stance_s, self.fixed_until_s = t_s, a, 0.0, 0.0, -math.inf
            self._break()
            return self._track(False)
        self.t_s = t_s
        self.still_s = self.still_s + dt if still else 0.0
        quiet = a[0] ** 2 + a[1] ** 2 + a[2] ** 2 < (self.cfg.stance_acc_g * STANDARD_GRAVITY_M_S2) ** 2
        self.stance_s = self.stance_s + dt if stance and quiet else 0.0
        settled = 0.0 < self.stance_s >= self.cfg.stance_settle_s
        zero_velocity = settled or 0.0 < self.still_s >= self.cfg.still_settle_s
        if dt > MAX_GAP_S:
            self._break()
            self.a = a
            return self._track(zero_velocity)
        in_contact = quietness is not None and self.cfg.contact_zv
        if not in_contact and self.contact:  # the foot lifted: its contact never stood still
            self._late_landing()
        if zero_velocity or not in_contact:
            self.contact.clear()
        self.contact_zv = in_contact and (zero_velocity or self.contact_zv)
        if zero_velocity:
            if self.swing_s > 0.0:
                self._land(self.p, self.v, self.swing_s, self.swing_ok)
            self.v = [0.0, 0.0, 0.0]
            self.swing_s = 0.0
            self.swing_ok = True
        else:
            self.swing_s += dt
            if self.swing_ok and self.swing_s > self.cfg.max_swing_s:
                self.swing_ok = False  # the double integral drifts without bound: stop and hold
            if self.swing_ok:
                _trapezoid(self.p, self.v, self.a, a, dt)
            # one more than kept for the search: a contact with more than MAX_CONTACT_SAMPLES is not running
            if in_contact and not self.contact_zv and len(self.contact) <= MAX_CONTACT_SAMPLES:
                self.contact.append((float(quietness), t_s, self.swing_s, self.swing_ok, self.p[:], self.v[:], a))
        self.a = a
        return self._track(zero_velocity)

    def _land(self, p: list[float], v: list[float], swing_s: float, swing_ok: bool) -> None:
        """A landing at position ``p`` (de-drifted in place when trusted) after a swing of ``swing_s`` whose
        integration reached velocity ``v``."""
        ok = swing_ok and v[0] ** 2 + v[1] ** 2 + v[2] ** 2 <= self.cfg.max_landing_error_m_s**2
        if ok:  # linear de-drift: the velocity error grew over the swing, its mean was v/2
            for i in range(3):
                p[i] -= v[i] * swing_s * 0.5
        self.landed_ok = ok
        self.epoch += 0 if ok else 1

    def _late_landing(self) -> None:
        """Zero velocity at the finished contact's quietest sample, then the samples since integrated again."""
        samples, self.contact = self.contact, []
        if samples[-1][1] - samples[0][1] < self.cfg.contact_min_s:
            return  # a touch, not a step
        if len(samples) > MAX_CONTACT_SAMPLES:
            return  # not running, and the samples after the kept ones could not be integrated again
        k = min(range(len(samples)), key=lambda j: samples[j][0])
        _, t_prev, swing_s, swing_ok, p, v, a_prev = samples[k]
        p = p[:]
        self._land(p, v, swing_s, swing_ok)
        v = [0.0, 0.0, 0.0]
        self.swing_s = samples[-1][1] - samples[k][1]
        if self.swing_s > self.cfg.max_swing_s:  # a long contact after its quietest sample: hold from there
            self.p, self.v, self.swing_ok = p, v, False
            return
        self.fixed_until_s = samples[-1][1] + self.cfg.fix_hold_s
        for _, t_j, _, _, _, _, a_j in samples[k + 1 :]:
            _trapezoid(p, v, a_prev, a_j, t_j - t_prev)
            t_prev, a_prev = t_j, a_j
        self.p, self.v, self.swing_ok = p, v, True

    def _break(self) -> None:
        """Velocity unknown from here: no integration until the foot is at zero velocity again."""
        self.v = [0.0, 0.0, 0.0]
        self.swing_ok = self.landed_ok = False
        self.swing_s = max(self.swing_s, 1e-9)  # the next zero-velocity sample is a landing (untrusted)
        self.contact.clear()

    def _track(self, zero_velocity: bool) -> FootTrack:
        fixed = zero_velocity or (self.t_s is not None and self.t_s < self.fixed_until_s)
        return FootTrack(np.array(self.p), zero_velocity, fixed and self.landed_ok, self.epoch, fixed)


def _trapezoid(p: list[float], v: list[float], a_prev: list[float], a: list[float], dt: float) -> None:
    """One trapezoidal step of velocity and position (m/s, m; in place) over dt s from a_prev to a (m/s^2)."""
    for i in range(3):
        v_new = v[i] + 0.5 * (a_prev[i] + a[i]) * dt
        p[i] += 0.5 * (v[i] + v_new) * dt
        v[i] = v_new


def contact_quietness(acc_world_g: np.ndarray, gyro_dps: np.ndarray, cfg: OdometryConfig) -> float:
    """How far a loaded foot is from standing still: (|gyro| / contact_gyro_dps)^2 + (|world acc| / contact_acc_g)^2."""
    return float(np.dot(gyro_dps, gyro_dps)) / cfg.contact_gyro_dps**2 + float(
        np.dot(acc_world_g, acc_world_g)
    ) / cfg.contact_acc_g**2


def is_still(acc_world_g: np.ndarray, gyro_dps: np.ndarray, cfg: OdometryConfig) -> bool:
    """One sample within the stillness limits: (3,) world acc in g and (3,) gyro in deg/s both small."""
    acc_sq = float(np.dot(acc_world_g, acc_world_g))
    gyro_sq = float(np.dot(gyro_dps, gyro_dps))
    return gyro_sq < cfg.still_gyro_dps**2 and acc_sq < cfg.still_acc_g**2


class FootOdometry:
    """Both feet: zero-velocity detection on the orientation stage's output, one integrator per foot."""

    def __init__(self, cfg: OdometryConfig) -> None:
        self.cfg = cfg
        self._feet = (FootIntegrator(cfg), FootIntegrator(cfg))

    def reset(self) -> None:
        for foot in self._feet:
            foot.reset()

    def update(self, state: FootState) -> FootTrack:
        """Advance the state's foot by one sample; returns its track."""
        valid = not state.flags & OrientationFlag.INVALID_INPUT
        foot = self._feet[state.side.index]
        quietness = contact_quietness(state.acc_world_g, state.gyro_dps, self.cfg) if state.contact else None
        still = is_still(state.acc_world_g, state.gyro_dps, self.cfg)
        return foot.update(state.t_s, state.acc_world_g, state.stance, still, valid, quietness)
