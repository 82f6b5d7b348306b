"""Foot lock: pressure contact pins the stance foot, a two-bone IK keeps the leg's bone lengths.

Fusion-shaped stateful stage (STYLE R9): ``FootLock(cfg)``, ``update(pose) -> PoseFrame`` once per frame
(time from ``pose.t_s``), ``reset()``; state readable through :attr:`weight` and :attr:`correction_m`.
Runtime world frame (X forward, Y left, Z up), metres.

Per foot:

- *contact onset*: the ankle and toe are pinned where they are shown (prediction + any correction still
  fading out, so a quick re-contact does not jump). For the first ``settle_s`` of contact the pins follow the
  foot as shown: the insole's contact edge comes before the smoothed prediction has brought the foot down, and
  a pin set at the edge would plant it short.
- *stance*: while the foot is flat, ankle and toe are held on their pins. As the heel lifts (the ankle rising
  vs the toe by up to ``heel_lift_m`` since onset) the ankle is released to turn about the pinned toe as
  predicted, so push-off rolls over the toes instead of dragging them. The pins creep
  toward the prediction with time constant ``follow_tau_s`` (a long stance follows a real shuffle or turn)
  and are dragged along once more than ``max_correction_m`` away.
- *toe-off* (contact ends): the last correction fades out over ``blend_out_s`` (smoothstep).
- *still* (zero-velocity stance, as inertial mocap's ZUPT): while the foot is loaded and its gyro
  (``pose.foot_rate_dps``) has stayed below ``still_gyro_dps`` for ``still_settle_s``, the insole says the foot
  is not moving. The pins then stop creeping toward the prediction and the heel-lift pivot is held where it
  was, and they are not dragged beyond ``max_correction_m`` either, so a model that draws steps in quiet
  standing (seen on the real walks' final stances) cannot walk the feet away; the leg IK takes the difference.

Body share (``body_share``, 0..1, default 0): that fraction of the stance feet's horizontal correction (their
mean in double support; still feet left out) moves the whole body instead, accumulated as an offset every later
frame keeps, as mocap clean-up tools let the root follow a planted foot. The pose itself (root-relative) is then
unchanged by it and the root trajectory gains the stance foot's odometry; only the rest goes through the leg
IK. Off by default: the odometry is the model's stride, shorter than the displacement regressor's path on the
real walks, and it bent their steps.

The corrected ankle is reached by analytic two-bone IK from the predicted hip: thigh and shin keep this
frame's predicted lengths, the knee stays in the predicted knee plane; an unreachable target is clamped to the
stretched leg (the toe then moves with the ankle). Thigh and shin keep their lengths exactly; the foot keeps
the length it had at contact onset while flat (the prediction's while the heel is up). Frames with non-finite
joints pass through untouched (the sinks skip and count them). A gap of more than 0.5 s in pose time, or time
going back (a device clock reset), starts the feet over: the insoles did not see what they did meanwhile.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from edge.config import FootLockConfig
from edge.pose import PoseFrame
from edge.skeleton import JOINT_INDEX

log = logging.getLogger(__name__)

# (hip, knee, ankle, toe) joint indices per foot, left then right.
LEGS: tuple[tuple[int, int, int, int], ...] = tuple(
    tuple(JOINT_INDEX[f"{side}{part}"] for part in ("UpLeg", "Leg", "Foot", "ToeBase"))  # type: ignore[misc]
    for side in ("Left", "Right")
)
_FORWARD = np.array([1.0, 0.0, 0.0])
_UP = np.array([0.0, 0.0, 1.0])
_HORIZONTAL = np.array([1.0, 1.0, 0.0])
_RESTART_GAP_S = 0.5  # a longer gap in pose time (or time going back) forgets the feet, as PoseSmoother does


def two_bone_ik(
    hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, target: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """New (knee, ankle) (3,) reaching ``target`` from ``hip`` with |hip-knee| and |knee-ankle| kept.

    The knee bends the way the given knee bends off the given hip-ankle line (its bend direction, made
    perpendicular to the new hip-target line); a target out of reach is clamped to the nearest reachable point
    on the hip-target line.
    """  # fmt: skip
    l1, l2 = float(np.linalg.norm(knee - hip)), float(np.linalg.norm(ankle - knee))
    v = target - hip
    dist = float(np.linalg.norm(v))
    u = v / dist if dist > 1e-9 else (ankle - hip) / max(float(np.linalg.norm(ankle - hip)), 1e-9)
    dist = min(max(dist, abs(l1 - l2) + 1e-6), l1 + l2 - 1e-6)
    leg = ankle - hip
    axis = leg / max(float(np.linalg.norm(leg)), 1e-9)
    bend = (knee - hip) - float(np.dot(knee - hip, axis)) * axis  # the predicted knee's bend direction
    if float(np.linalg.norm(bend)) < 1e-6:  # straight predicted leg: bend forward
        bend = _FORWARD
    pole = bend - float(np.dot(bend, u)) * u
    if float(np.linalg.norm(pole)) < 1e-6:
        pole = _FORWARD - float(np.dot(_FORWARD, u)) * u
    if float(np.linalg.norm(pole)) < 1e-6:  # the target straight ahead too: the knee bends up
        pole = _UP - float(np.dot(_UP, u)) * u
    pole /= max(float(np.linalg.norm(pole)), 1e-9)
    x = (l1 * l1 - l2 * l2 + dist * dist) / (2.0 * dist)
    h = math.sqrt(max(l1 * l1 - x * x, 0.0))
    return hip + x * u + h * pole, hip + dist * u


def _smoothstep(w: float) -> float:
    return w * w * (3.0 - 2.0 * w)


@dataclasses.dataclass
class _Foot:
    pin_ankle: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    pin_toe: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    lift0_m: float = 0.0  # ankle height above the toe at onset
    in_contact: bool = False
    weight: float = 0.0  # 1 in stance, fading to 0 after toe-off
    release: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((2, 3)))  # ankle/toe at toe-off
    correction: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((2, 3)))  # applied this frame
    pivot: float = 0.0  # heel-lift share of the ankle target (0 flat .. 1 turning about the toe)
    still_s: float = 0.0  # data time the loaded foot has read below still_gyro_dps
    contact_s: float = 0.0  # data time since contact onset
    # the correction shown at contact onset, (ankle, toe) x 3, m
    onset_shown: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((2, 3)))


class FootLock:
    """Pins stance feet from pressure contact (see the module docstring)."""

    def __init__(self, cfg: FootLockConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self._feet = [_Foot(), _Foot()]
        self._t_s: float | None = None
        self._body_offset_m = np.zeros(3)  # (3,) horizontal translation the body share has added, m
        self.passed_through = 0  # non-finite frames returned unchanged

    @property
    def weight(self) -> np.ndarray:
        """(2,) left/right pin weight: 1 in stance, fading to 0 over ``blend_out_s`` after toe-off."""
        return np.array([f.weight for f in self._feet])

    @property
    def still(self) -> np.ndarray:
        """(2,) bool left/right foot held as still (zero-velocity stance) in the last frame."""
        return np.array([self._is_still(f) for f in self._feet])

    def _is_still(self, foot: _Foot) -> bool:
        return self.cfg.still_gyro_dps > 0.0 and foot.in_contact and foot.still_s >= self.cfg.still_settle_s

    @property
    def correction_m(self) -> np.ndarray:
        """(2, 2, 3) [foot, (ankle, toe)] translations applied in the last frame (before IK), m, world frame."""
        return np.stack([f.correction for f in self._feet])

    def update(self, pose: PoseFrame) -> PoseFrame:
        """The pose with stance feet pinned (a new frame; ``pose`` is not modified)."""
        joints = np.asarray(pose.joints_m, dtype=np.float64)
        if not self.cfg.enabled:
            return pose
        if not np.all(np.isfinite(joints)):
            self.passed_through += 1
            return pose
        dt = 0.0 if self._t_s is None else pose.t_s - self._t_s
        if not 0.0 <= dt <= _RESTART_GAP_S:  # the insoles' contact history no longer holds: start over
            self._feet, dt = [_Foot(), _Foot()], 0.0
        self._t_s = pose.t_s
        joints = joints + self._body_offset_m  # the body where earlier stances put it
        rate = pose.foot_rate_dps
        corrections = [self._correction(foot, joints, LEGS[side], bool(pose.contact[side]), dt,
                                        math.inf if rate is None else float(rate[side]))
                       for side, foot in enumerate(self._feet)]  # fmt: skip
        # Body share: the horizontal part of the stance feet's mean correction moves the whole body (root
        # included), so the pose itself is kept and only the remainder bends the legs. A still foot has no say:
        # when the insole reads it motionless, what the model moved is the leg, not the body.
        stance = [d for d, foot in zip(corrections, self._feet) if foot.in_contact and not self._is_still(foot)]
        if stance and self.cfg.body_share > 0.0:
            shift = self.cfg.body_share * np.mean([d[1] for d in stance], axis=0) * _HORIZONTAL
            self._body_offset_m = self._body_offset_m + shift
            joints = joints + shift
            for d, foot in zip(corrections, self._feet):
                if foot.in_contact:
                    d -= shift
                    foot.release = d
        out = joints.copy()
        for side, foot in enumerate(self._feet):
            d = corrections[side]
            foot.correction = d
            if np.any(d != 0.0):
                hip, knee, ankle, toe = LEGS[side]
                target = joints[ankle] + d[0]
                out[knee], out[ankle] = two_bone_ik(joints[hip], joints[knee], joints[ankle], target)
                out[toe] = joints[toe] + d[1] + (out[ankle] - target)  # follows the ankle if it fell short
        return dataclasses.replace(pose, joints_m=out.astype(np.float32))

    def _correction(self, foot: _Foot, joints: np.ndarray, leg: tuple[int, ...], contact: bool, dt: float,
                    rate_dps: float) -> np.ndarray:  # fmt: skip
        """(2, 3) ankle and toe translations of this foot for this frame; updates the foot's pin state."""  # fmt: skip
        ankle, toe = joints[leg[2]], joints[leg[3]]
        cfg = self.cfg
        onset = contact and not foot.in_contact
        if onset:  # pin where the foot is shown now
            foot.onset_shown = foot.correction.copy() if foot.weight > 0.0 else np.zeros((2, 3))
            foot.contact_s = 0.0
            foot.pivot = 0.0
        elif contact:
            foot.contact_s += dt
        foot.in_contact = contact
        foot.still_s = foot.still_s + dt if contact and rate_dps < cfg.still_gyro_dps else 0.0
        if onset or (contact and foot.contact_s <= cfg.settle_s and not self._is_still(foot)):
            # Landing: the pins follow the foot as shown until it has settled. The contact edge comes from the
            # insole, the foot's arrival from a smoothed prediction that lags it (One Euro at heel-strike speed:
            # a few cm); pinning at the edge would plant the foot short and the body share would pull the body
            # back, drawing a step on the other foot.
            shown = foot.onset_shown
            foot.pin_ankle, foot.pin_toe = ankle + shown[0], toe + shown[1]
            foot.lift0_m = float(ankle[2] - toe[2])
        if not contact:
            if foot.weight > 0.0:
                foot.weight = max(foot.weight - (dt / cfg.blend_out_s if cfg.blend_out_s > 0 else 1.0), 0.0)
            return _smoothstep(foot.weight) * foot.release
        still = self._is_still(foot)
        if cfg.follow_tau_s > 0.0 and dt > 0.0 and not still:
            a = 1.0 - math.exp(-dt / cfg.follow_tau_s)
            foot.pin_ankle += a * (ankle - foot.pin_ankle)
            foot.pin_toe += a * (toe - foot.pin_toe)
        # Flat foot: both joints on their pins. Heel lifting: the toe stays, the ankle turns about it as predicted.
        # A still foot keeps the pivot it had: its heel is not rising, whatever the prediction shows.
        if not still:
            foot.pivot = min(max((float(ankle[2] - toe[2]) - foot.lift0_m) / cfg.heel_lift_m, 0.0), 1.0)
        s = foot.pivot
        ankle_target = (1.0 - s) * foot.pin_ankle + s * (foot.pin_toe + (ankle - toe))
        d = np.stack([ankle_target - ankle, foot.pin_toe - toe])
        size = float(np.max(np.linalg.norm(d, axis=1)))
        if size > cfg.max_correction_m and not still:  # drag the pins along (a still foot's pin is right)
            scale = cfg.max_correction_m / size
            foot.pin_ankle = ankle + (foot.pin_ankle - ankle) * scale
            foot.pin_toe = toe + (foot.pin_toe - toe) * scale
            d = d * scale
        foot.weight, foot.release = 1.0, d
        return d
