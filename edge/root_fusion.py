"""Root fusion: the root trajectory follows the feet's odometry on long time scales, the regressor on short.

Why: the displacement regressor sees one window of IMU features at a time, so its errors add up over a walk
(its drift). The foot odometry (:mod:`edge.foot_odometry`) knows where each foot stands, with an error that
is reset every step. A foot standing still at world position P, with the pose saying that its IMU sits at J
from the root, puts the root at P - J: one measurement per stance foot per frame, independent of the
regressor's history.

Model, per frame, horizontal (X, Y) only (the height comes from the floor, edge.pose_stream):

- fused root = regressor root R + correction c.
- per foot f whose track is fixed (in stance, or just after a running contact's late zero-velocity update): its
  odometry position P_f and the pose's IMU point J_f (``imu_ankle_to_toe`` of the way from the ankle joint to the
  toe base) put the root at m_f = P_f - J_f, up to the unknown offset
  between the foot's odometry frame and the world: so each foot keeps its own estimate of the regressor's error,
  c_f = m_f - R - b_f, with b_f set (re-anchored) whenever its track is not trusted (its first stance, a
  landing after an over-long swing or a gap) or its odometry epoch changed (an untrusted stance the 30 Hz
  frames stepped over), such that c_f = c then: an untrusted stance moves nothing. Between its stances c_f is
  held, or measured by its swing (below).
- c follows the mean of the measured feet's c_f: ``c += (mean_f c_f - c) * min(1, dt / tau)``, ``tau =
  fusion_tau_s``. Averaging the two feet's held estimates, rather than following whichever foot stands, keeps
  the small constant difference between their anchors from pulling the root sideways at every step (it did:
  the real walks' root path was 50 % longer than its start-to-end distance). A foot counts once a trusted stance
  or its swing has measured it since its anchor: one that is only anchored holds the c of its anchoring, which says nothing
  of the regressor's error since, and would halve the first foot's correction until its own next stance (at a
  start, and after every re-anchoring: on the 1 s held-out runs drift 9.3 -> 8.8 %, the walks unchanged).
  With no foot measured c holds. The regressor fills what no foot measures (running flight before a foot's first
  contact, a foot whose integration stopped; in a jump within ``max_swing_s`` both feet's swings still measure).
- Swing (``fusion_swing_weight`` w): a foot in the air after a fixed frame is still dead-reckoned from that
  frame's known zero velocity, in the same epoch, so its odometry and the pose's swinging foot measure c_f too,
  less well (the AHRS's tilt error under swing accelerations leaks gravity into the integral until the landing
  de-drifts it; the pose's swing foot is less sure than its stance foot). Its c_f moves w of the way from the
  value it held at lift-off to that measurement: c_f = c_lift + w (m_f - R - b_f - c_lift). Why: with one foot
  in the air, the mean above held that foot at its last stance, half a step behind: the regressor's error
  built up since was followed at half weight. Measured (w = 0 / 0.5 / 1): drift on the validation walks 2.55 /
  2.45 / 2.45 % (MRPE 6.34 / 6.18 / 6.27 cm), on the held-out synthetic walks 1.32 / 1.17 / 1.11 %; the real
  walks' fused path sways (path over start-to-end distance, mean of three) 2.4 / 2.0 / 2.7 %: 0.5 was chosen on
  the validation walks and the real walks (docs/results/ablation.md, Session 30). Only while the foot is
  unloaded (its contact flag off): a foot loaded but not fixed is rolling off its toes, or has landed and not
  yet settled to zero velocity, or slides; through the roll and the impacts its integral is least sure, and
  those frames hold c_f at what the unloaded ones measured (session 31: validation walks 2.45 -> 2.37 %, MRPE
  6.18 -> 5.96 cm; held-out walks 1.17 -> 1.09 %; the runs, whose contacts are all loaded, +0.02 %; with it
  validation would take a larger w, 0.5 / 0.75 / 1: 2.37 / 2.32 / 2.29 %, but the real walks sway 2.0 / 2.3 /
  2.8 %, so 0.5 stays; the cost: the estimate steps at the stance's first fixed frame instead of through the
  landing, the raw stream's contact-foot skating 40.1 -> 40.8 cm/s). Only while it integrates: within ``max_swing_s`` of the foot's last fixed frame, its position moving (the odometry holds
  a foot's position, bit for bit, wherever it stops integrating: a gap, an invalid sample, an over-long
  swing or contact; a contact over-long after its quietest sample first steps back to that sample, which the
  frame count keeps out). A swing after an untrusted stance (a foot's first) measures too: its start velocity is
  known, only its frame's offset is not, and the anchor takes that. A swing whose measured change since
  lift-off (m_f - R - b_f - c_lift) grows past ``fusion_swing_max_m`` is a diverging integral, not the
  regressor's error (a dance foot that slides or pivots while its odometry reckons it in the air: on one
  synth_v12 dance take such swings ran away by metres, drift 5.6 -> 20.7 %): its c_f and measured flag go back to
  their lift-off values and the rest of that swing measures nothing. 1 m never fires on the held-out
  locomotion or validation walks (their swings stay within 0.4 m); 0.25 and 0.5 m also cut dance swings that
  helped (measured before the unloaded rule: test dance MRPE 30.8 -> 32.1 / 31.2 cm on synth_v10, 1 m: 30.1;
  with it the synth_v12 dance still needs the limit: 39.8 -> 37.6 cm). What a swing within the limit pulled
  before a landing the odometry then rejects stays: a causal filter cannot take it back (w, tau and the limit
  bound it). After a frame without a finite pose or regressor root, or a ``restart()``, no swing is measured
  before the foot's next fixed frame.
- Speed scale (``fusion_speed_scale``): the regressor's horizontal steps are scaled by s before the above, so R is
  the scaled path. Why: the regressor's error is mostly a speed bias along the track (held-out walks read 1-6 %
  short, runs 4-5 % long), and c only removes what has built up by the next stance; between stances, and after
  a take's last one, the bias builds again. Each stride of a foot measures it: from the first fixed frame of one
  stance to the first of its next (same epoch, trusted), the root moved Δm = Δ(P_f - J_f) while the regressor
  moved ΔR (unscaled). Both ends at the same event of the gait, so an error of the pose's foot reach cancels
  (measured from the end of one stance to the start of the next, over the swing alone, the real walks read
  s = 1.15-1.25 where the feet's odometry says 0.98-1.06: the root moves ~0.7 m in a swing, the small
  difference of the feet's 1.4 m stride and their reach about the root). and s = (Σ Δm·ΔR + k) / (Σ |ΔR|² + k) over the strides, each earlier one weighed down by
  ``fusion_scale_forget`` per stride, k = ``fusion_scale_prior_m``² (s = 1 until strides outweigh it), clamped
  to [``fusion_scale_min``, ``fusion_scale_max``]. A scalar on the regressor's own steps cannot pull the path sideways.

The correction only moves the root trajectory (every joint with it); the root-relative pose is the model's.
Fusion-shaped (STYLE R9): ``RootFusion(cfg, rate_hz)``, ``update(root_m, joints_rel_m, feet) -> root_m``,
``reset()``, ``restart()`` (frames were skipped); :attr:`correction_m` (all that is added to the regressor's
root: the scaling's part and c) and :attr:`speed_scale` are readable.
"""

from __future__ import annotations

import math

import numpy as np

from edge.config import OdometryConfig
from edge.skeleton import JOINT_INDEX
from edge.window import IX_CONTACT, IX_TRACK_EPOCH, IX_TRACK_FIXED, IX_TRACK_TRUSTED, SL_FOOT_POS

# (ankle, toe base) joint indices per foot, left then right (the feet's order in edge.window).
_MIN_STRIDE_M = 0.2  # shorter regressor strides (shuffling, turning on the spot) say nothing of a speed bias
_FEET = tuple((JOINT_INDEX[f"{side}Foot"], JOINT_INDEX[f"{side}ToeBase"]) for side in ("Left", "Right"))


class RootFusion:
    """Complementary filter of the regressor's root path and the stance feet's odometry (module doc)."""

    def __init__(self, cfg: OdometryConfig, rate_hz: float) -> None:
        self.cfg = cfg
        self.gain = min(1.0, 1.0 / (rate_hz * cfg.fusion_tau_s))
        self.max_swing_frames = cfg.max_swing_s * rate_hz  # a longer swing is no longer dead-reckoned
        self.reset()

    def reset(self) -> None:
        """Forget the correction and the feet's anchors."""
        self._c = np.zeros(2)  # correction, m, added to the regressor's root (x, y)
        self._anchor: list[np.ndarray | None] = [None, None]  # per foot b_f, m
        self._foot_c = [np.zeros(2), np.zeros(2)]  # per foot c_f, m (held or swing-measured between its stances)
        self._epoch: list[int | None] = [-1, -1]  # per foot: the odometry epoch its anchor belongs to
        self._measured = [False, False]  # per foot: a trusted stance or its swing has measured c_f since its anchor
        self._scale = 1.0  # speed scale s of the regressor's horizontal steps
        self._scale_sums = np.zeros(2)  # forgotten sums of (Δm·ΔR, |ΔR|²) over strides, m²
        self._scaled_m = np.zeros(2)  # (s - 1) x the regressor's steps so far, m: the scaling's part
        self._last_root: np.ndarray | None = None  # the regressor's previous horizontal root, m
        # per foot: (m_f, regressor root, epoch) at its last stance's first fixed frame; was the previous frame fixed
        self._last_fixed: list[tuple[np.ndarray, np.ndarray, int | None] | None] = [None, None]
        self._was_fixed = [False, False]
        self._restart_swing()

    def _restart_swing(self) -> None:
        """No swing measurement until each foot's next fixed frame."""
        self._swing_frames = [math.inf, math.inf]  # per foot: frames since its last fixed one
        # per foot: (c_f, measured) at lift-off, m; None before the swing's first measurement
        self._lift: list[tuple[np.ndarray, bool] | None] = [None, None]
        self._swing_rejected = [False, False]  # per foot: this swing strayed past fusion_swing_max_m
        self._last_pos: list[np.ndarray | None] = [None, None]  # per foot: odometry xy of the previous frame, m

    def restart(self) -> None:
        """The next frame does not follow the last one (frames in between were never emitted: the regressor's
        root missed their steps while the feet moved on): no stride of the speed scale spans the gap, and no swing
        is measured before its foot's next fixed frame (how long it has swung is not known)."""
        self._last_fixed = [None, None]
        self._restart_swing()

    @property
    def correction_m(self) -> np.ndarray:
        """(2,) horizontal correction now added to the regressor's root (speed scaling + c), m."""
        return self._scaled_m + self._c

    @property
    def speed_scale(self) -> float:
        """The speed scale s now applied to the regressor's horizontal steps."""
        return self._scale

    def _measure_stride(self, f: int, m_f: np.ndarray, root: np.ndarray, epoch: int | None, trusted: bool) -> None:
        """Foot f fixed at m_f (its root estimate, m) with the unscaled regressor root at ``root``: at the first
        fixed frame of a stance, one stride of the speed scale, from the first fixed frame of its last stance."""
        if self._was_fixed[f]:
            return
        last = self._last_fixed[f]
        if trusted and epoch is not None and last is not None and last[2] == epoch:
            dm, dr = m_f - last[0], root - last[1]
            if float(dr @ dr) >= _MIN_STRIDE_M**2:
                self._scale_sums = self._scale_sums * self.cfg.fusion_scale_forget + [float(dm @ dr), float(dr @ dr)]
                k = self.cfg.fusion_scale_prior_m**2
                s = (self._scale_sums[0] + k) / (self._scale_sums[1] + k)
                self._scale = float(np.clip(s, self.cfg.fusion_scale_min, self.cfg.fusion_scale_max))
        self._last_fixed[f] = (m_f, root, epoch)

    def _measure_swing(self, f: int, offset: np.ndarray, epoch: int | None, moving: bool, loaded: bool) -> None:
        """Foot f not fixed, with m_f - R = ``offset`` (m): while it is unloaded and its odometry integrates,
        c_f moves ``fusion_swing_weight`` of the way from its lift-off value to the swing's measurement (module
        doc); ``loaded``: the frame's contact flag (a foot rolling off, or landed but not yet fixed)."""
        self._swing_frames[f] += 1
        anchor = self._anchor[f]
        w = self.cfg.fusion_swing_weight
        if (w <= 0.0 or anchor is None or epoch != self._epoch[f] or not moving or loaded or self._swing_rejected[f]
                or self._swing_frames[f] > self.max_swing_frames):  # fmt: skip
            return
        if self._lift[f] is None:
            self._lift[f] = (self._foot_c[f].copy(), self._measured[f])
        lift_c, lift_measured = self._lift[f]
        change = offset - anchor - lift_c  # the regressor's error since lift-off, as this swing sees it
        if float(change @ change) > self.cfg.fusion_swing_max_m**2:  # a diverging integral: take back all of it
            self._foot_c[f], self._measured[f] = lift_c.copy(), lift_measured
            self._swing_rejected[f] = True
            return
        self._foot_c[f] = lift_c + w * change
        self._measured[f] = True

    def update(self, root_m: np.ndarray, joints_rel_m: np.ndarray, feet: np.ndarray) -> np.ndarray:
        """One frame.

        Args:
            root_m: (3,) the regressor's root position, m, runtime world frame.
            joints_rel_m: (22, 3) the frame's root-relative joints, m, same frame.
            feet: (2, 37) the frame's per-foot vectors (edge.window layout: odometry position and flags).
        Returns:
            (3,) float64 fused root position, m (z unchanged).
        """
        fused = np.array(root_m, dtype=np.float64)
        if np.all(np.isfinite(joints_rel_m)) and np.all(np.isfinite(fused)):
            root = fused[:2].copy()  # the regressor's, unscaled
            if self.cfg.fusion_speed_scale and self._last_root is not None:
                self._scaled_m += (self._scale - 1.0) * (root - self._last_root)
            self._last_root = root
            fused[:2] += self._scaled_m  # R: the scaled regressor path
            for f, (ankle, toe) in enumerate(_FEET):
                rel = joints_rel_m[ankle, :2] + self.cfg.imu_ankle_to_toe * (joints_rel_m[toe, :2] - joints_rel_m[ankle, :2])
                pos = feet[f, SL_FOOT_POS][:2].astype(np.float64)
                m_f = pos - rel
                offset = m_f - fused[:2]  # m_f - R
                raw_epoch = float(feet[f, IX_TRACK_EPOCH])
                epoch = math.floor(raw_epoch) if math.isfinite(raw_epoch) else None  # None: unknown, matches none
                anchor, last_pos, finite = self._anchor[f], self._last_pos[f], bool(np.all(np.isfinite(pos)))
                if finite:  # a non-finite position neither measures nor makes the next one look moved
                    self._last_pos[f] = pos
                # a flag that is not a number reads as the safe side: not fixed, loaded (nothing measured)
                fixed, loaded = bool(feet[f, IX_TRACK_FIXED] >= 0.5), not bool(feet[f, IX_CONTACT] < 0.5)
                if fixed and not finite:  # a stance frame without a position: it measures nothing, the stance goes on
                    continue
                if not fixed:  # in the air
                    self._was_fixed[f] = False
                    moving = finite and last_pos is not None and bool(np.any(pos != last_pos))
                    self._measure_swing(f, offset, epoch, moving, loaded)
                    continue
                self._swing_frames[f], self._lift[f], self._swing_rejected[f] = 0, None, False
                trusted = feet[f, IX_TRACK_TRUSTED] >= 0.5
                self._measure_stride(f, m_f, root, epoch, trusted)
                self._was_fixed[f] = True
                if not trusted or anchor is None or epoch is None or epoch != self._epoch[f]:
                    self._epoch[f] = epoch
                    self._anchor[f] = offset - self._c
                    self._foot_c[f] = self._c.copy()
                    self._measured[f] = False
                else:
                    self._foot_c[f] = offset - anchor
                    self._measured[f] = True
            measured = [c for c, m in zip(self._foot_c, self._measured, strict=True) if m]
            if measured:
                self._c += (np.mean(measured, axis=0) - self._c) * self.gain
        else:
            self._last_root = None  # a frame without a root: the next step is not a step of the regressor's
            self._restart_swing()  # nor is the swing's frame count, or the lift-off value, known across it
        fused[:2] += self._c
        return fused
