"""Evaluation metrics of Step2Motion (paper §4.2) plus drift, foot skating, jitter and gait timing, in numpy.

Conventions (every function): frames at ``fps`` Hz; joints ``(F, 22, 3)`` metres in the runtime world frame
(X forward, Y left, Z up), :data:`edge.skeleton.JOINT_NAMES` order; root displacement ``(F, 3)`` metres per
frame (row f = root(f) - root(f - 1), row 0 = 0 at a take's start); insole ``(F, 50)`` raw channels.

Pose metrics are *root aligned* (paper §4.2): each pose is made root-relative (the root joint subtracted)
before comparison, so the root itself never counts and MPJPE averages the J - 1 = 21 other joints.
- MPJPE (cm): mean over frames and the 21 non-root joints of |p_hat - p|.
- MPJPE_legs (cm): the same over the 8 leg joints (hip, knee, ankle, toe of each leg).
- MPJPE_legs, heading aligned (cm): MPJPE_legs after turning the take's predicted poses about Z by the one
  angle that fits them best (2-D Procrustes). Not a paper metric: the poses live in the insoles' AHRS world,
  whose heading the model must infer, and this says how much of MPJPE_legs is that one heading offset.
- MPJVE_legs (cm/s): mean over frame pairs and leg joints of |v_hat - v|, v = (p(f+1) - p(f)) * fps.
- MRPE (cm): mean over frames of |r_hat(f) - r(f)|, r(f) = sum_{i<=f} d(i) integrated over the whole take.
- root drift (%): horizontal |r_hat(F-1) - r(F-1)| over the horizontal path length of r, x 100; NaN for takes
  that travel less than ``min_distance_m`` (in-place dance would divide by ~0).
- foot skating (cm/s): mean over in-contact frame pairs (insole total force > 30 N on both frames, the runtime's
  ``orientation.contact_force_n``) of the horizontal speed of that foot's pivot, min(ankle, toe) speed.
- jitter (m/s^3): mean over frames and all 22 joints of the jerk magnitude |third difference| * fps^3.
- pooled over frames (:func:`pooled_over_frames`): the same pose errors and drift with the takes read as one
  recording (every frame weighs alike), besides the mean over takes.
- heel strikes: per foot, the peaks of the ankle's forward offset from the root along the body heading (Zeni
  et al. 2008, the foot is furthest ahead of the pelvis at heel strike); cadence and step times follow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import find_peaks

from edge.skeleton import JOINT_INDEX, LEFT_LEG_JOINTS, NUM_JOINTS, RIGHT_LEG_JOINTS
from edge.window import IX_FORCE, MODEL_CHANNELS_PER_FOOT

NON_ROOT_JOINTS: tuple[int, ...] = tuple(range(1, NUM_JOINTS))
LEG_JOINTS: tuple[int, ...] = LEFT_LEG_JOINTS + RIGHT_LEG_JOINTS
FOOT_JOINTS: tuple[tuple[int, int], ...] = (  # (ankle, toe) per foot, left then right
    (JOINT_INDEX["LeftFoot"], JOINT_INDEX["LeftToeBase"]),
    (JOINT_INDEX["RightFoot"], JOINT_INDEX["RightToeBase"]),
)
CONTACT_FORCE_N = 30.0  # = edge OrientationConfig.contact_force_n
FORCE_CHANNELS: tuple[int, int] = (IX_FORCE, MODEL_CHANNELS_PER_FOOT + IX_FORCE)


def root_aligned(joints_m: np.ndarray) -> np.ndarray:
    """(F, 22, 3) -> (F, 22, 3): every pose minus its own root joint."""
    return joints_m - joints_m[:, :1, :]


def joint_errors_cm(
    pred_m: np.ndarray, true_m: np.ndarray, joints: tuple[int, ...] = NON_ROOT_JOINTS
) -> np.ndarray:
    """(F, len(joints)) root-aligned Euclidean joint errors, cm."""
    diff = root_aligned(pred_m)[:, joints] - root_aligned(true_m)[:, joints]
    return np.linalg.norm(diff, axis=-1) * 100.0


def heading_aligned_legs_error_cm(pred_m: np.ndarray, true_m: np.ndarray) -> float:
    """MPJPE_legs (cm) after the best single rotation of the whole take's predicted poses about Z."""
    p = root_aligned(pred_m)[:, LEG_JOINTS].astype(np.float64)
    t = root_aligned(true_m)[:, LEG_JOINTS].astype(np.float64)
    ok = np.isfinite(p).all(axis=(1, 2)) & np.isfinite(t).all(axis=(1, 2))
    p, t = p[ok], t[ok]
    if not len(p):
        return math.nan
    # argmin_a sum |R(a) p - t|^2 over the XY components: a = atan2(sum p x t, sum p . t)
    a = math.atan2(float(np.sum(p[..., 0] * t[..., 1] - p[..., 1] * t[..., 0])),
                   float(np.sum(p[..., 0] * t[..., 0] + p[..., 1] * t[..., 1])))  # fmt: skip
    c, s = math.cos(a), math.sin(a)
    turned = np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1], p[..., 2]], axis=-1)
    return float(np.linalg.norm(turned - t, axis=-1).mean() * 100.0)


def joint_velocity_errors_cm_s(pred_m: np.ndarray, true_m: np.ndarray, fps: float,
                               joints: tuple[int, ...] = LEG_JOINTS) -> np.ndarray:  # fmt: skip
    """(F - 1, len(joints)) root-aligned joint velocity errors, cm/s (forward differences)."""
    v_pred = np.diff(root_aligned(pred_m)[:, joints], axis=0) * fps
    v_true = np.diff(root_aligned(true_m)[:, joints], axis=0) * fps
    return np.linalg.norm(v_pred - v_true, axis=-1) * 100.0


def root_positions_m(root_disp_m: np.ndarray) -> np.ndarray:
    """(F, 3) root trajectory from per-frame displacements: r(f) = sum_{i<=f} d(i), r starts at d(0)."""
    return np.cumsum(root_disp_m.astype(np.float64), axis=0)


def anchored_disp_m(pred_disp_m: np.ndarray, true_disp_m: np.ndarray) -> np.ndarray:
    """pred_disp_m with row 0 (the step into the take's first frame, which has none before it) the
    truth's: both trajectories start at one point, as a stream's reconstruction does (its row 0 is 0)."""
    return np.concatenate([true_disp_m[:1], pred_disp_m[1:]]).astype(np.float64)


def root_errors_cm(pred_disp_m: np.ndarray, true_disp_m: np.ndarray) -> np.ndarray:
    """(F,) accumulated root position error over the take, cm (the Fig. 6 curve; its mean is the MRPE)."""
    return np.linalg.norm(root_positions_m(pred_disp_m) - root_positions_m(true_disp_m), axis=-1) * 100.0


def horizontal_path_m(disp_m: np.ndarray) -> float:
    """Horizontal distance travelled (m) by a root whose per-frame displacements are ``disp_m`` (F, 3) m."""
    return float(np.linalg.norm(disp_m[:, :2].astype(np.float64), axis=-1).sum())


def root_drift_percent(
    pred_disp_m: np.ndarray, true_disp_m: np.ndarray, min_distance_m: float = 1.0
) -> float:
    """Horizontal end-of-take root error as % of the horizontal distance travelled; NaN below min_distance_m."""
    path_m = horizontal_path_m(true_disp_m)
    if path_m < min_distance_m:
        return math.nan
    end_err = root_positions_m(pred_disp_m)[-1, :2] - root_positions_m(true_disp_m)[-1, :2]
    return float(np.linalg.norm(end_err)) / path_m * 100.0


def global_joints_m(rel_joints_m: np.ndarray, root_disp_m: np.ndarray) -> np.ndarray:
    """(F, 22, 3) world joints: root-relative pose + the integrated root trajectory (starting at the origin)."""
    return rel_joints_m + root_positions_m(root_disp_m)[:, None, :]


def foot_contact(insole: np.ndarray, threshold_n: float = CONTACT_FORCE_N) -> np.ndarray:
    """(F, 2) bool, left/right: the insole's total force channel above threshold_n (N)."""
    return insole[:, list(FORCE_CHANNELS)] > threshold_n


def foot_skating_cm_s(world_joints_m: np.ndarray, contact: np.ndarray, fps: float) -> float:
    """Mean horizontal speed (cm/s) of each foot's pivot, min(ankle, toe), over its in-contact frame pairs.

    Args:
        world_joints_m: (F, 22, 3) global joints (root trajectory included).
        contact: (F, 2) bool per foot; a pair (f, f+1) counts when the foot is in contact on both.
    Returns:
        cm/s, NaN when no foot is ever in contact for two consecutive frames.
    """
    speeds = []
    for foot, (ankle, toe) in enumerate(FOOT_JOINTS):
        both = contact[:-1, foot] & contact[1:, foot]
        v = np.linalg.norm(np.diff(world_joints_m[:, [ankle, toe], :2], axis=0), axis=-1) * fps  # (F-1, 2)
        speeds.append(v.min(axis=1)[both])
    pooled = np.concatenate(speeds)
    return float(pooled.mean() * 100.0) if pooled.size else math.nan


def jitter_m_s3(world_joints_m: np.ndarray, fps: float) -> float:
    """Mean jerk magnitude over frames and joints, m/s^3 (third finite difference x fps^3); NaN if F < 4."""
    if world_joints_m.shape[0] < 4:
        return math.nan
    jerk = np.diff(world_joints_m.astype(np.float64), n=3, axis=0) * fps**3
    return float(np.linalg.norm(jerk, axis=-1).mean())


def heading_rad(joints_m: np.ndarray) -> np.ndarray:
    """(F,) body heading about Z from the hip line (left hip - right hip is the body's +Y), as edge.pose."""
    left_minus_right = joints_m[:, LEFT_LEG_JOINTS[0]] - joints_m[:, RIGHT_LEG_JOINTS[0]]
    return np.arctan2(-left_minus_right[:, 0], left_minus_right[:, 1])


def heel_strikes_s(joints_m: np.ndarray, fps: float, min_interval_s: float = 0.35,
                   prominence_m: float = 0.08, plateau_m: float = 0.005) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Heel-strike times (s from frame 0) of the (left, right) foot from a reconstructed pose sequence.

    Zeni's coordinate method: a foot strikes when its ankle is furthest ahead of the root along the body
    heading. Peaks must be ``prominence_m`` high (standing makes none) and ``min_interval_s`` apart (a stride
    is two steps, so this is loose). The heading is smoothed over 1 s to ignore the pelvis' own yaw swing.
    The strike is where the peak's plateau begins: the first frame before the peak from which the ankle stays
    within ``plateau_m`` of its height. Why: the last step of a walk ends a stop, where the ankle stays ahead
    of the root; its maximum then lies anywhere on a flat top (measured on a real walk: 3 mm of rise over
    the 0.4 s after the landing), while in steady gait the peak is sharp and this moves it by a frame at most.
    """
    rel = root_aligned(joints_m)
    yaw = heading_rad(rel)
    k = max(1, min(round(fps), len(yaw)))  # np.convolve 'same' returns max(len, k) samples
    c = np.convolve(np.cos(yaw), np.ones(k) / k, mode="same")
    s = np.convolve(np.sin(yaw), np.ones(k) / k, mode="same")
    fwd = np.stack([c, s], axis=1) / np.maximum(np.hypot(c, s), 1e-9)[:, None]  # (F, 2) unit heading
    out = []
    for ankle, _ in FOOT_JOINTS:
        ahead = np.einsum("fk,fk->f", rel[:, ankle, :2], fwd)
        peaks, _ = find_peaks(ahead, prominence=prominence_m, distance=max(1, int(min_interval_s * fps)))
        onsets = []
        for p in peaks:
            k = p
            while k > 0 and ahead[k - 1] >= ahead[p] - plateau_m:
                k -= 1
            onsets.append(k)
        out.append(np.asarray(onsets, dtype=np.float64) / fps)
    return out[0], out[1]


def cadence_spm(strikes_s: np.ndarray) -> float:
    """Steps per minute from the merged heel-strike times of both feet: 60 (n - 1) / span; NaN if n < 2."""
    t = np.sort(np.asarray(strikes_s, dtype=np.float64))
    if t.size < 2 or t[-1] <= t[0]:
        return math.nan
    return 60.0 * (t.size - 1) / (t[-1] - t[0])


def step_times_s(strikes_s: np.ndarray) -> np.ndarray:
    """(n - 1,) times between consecutive heel strikes of either foot, s."""
    return np.diff(np.sort(np.asarray(strikes_s, dtype=np.float64)))


def match_offsets_s(reference_s: np.ndarray, detected_s: np.ndarray, tolerance_s: float = 0.25) -> np.ndarray:
    """(n_matched,) detected - reference time of each reference event's nearest detection within tolerance."""
    if detected_s.size == 0:
        return np.zeros(0)
    idx = np.abs(detected_s[None, :] - reference_s[:, None]).argmin(axis=1)
    off = detected_s[idx] - reference_s
    return off[np.abs(off) <= tolerance_s]


@dataclass(frozen=True)
class Summary:
    """Mean and standard deviation (population, ddof 0) of per-take values, NaNs skipped; n counted values."""

    mean: float
    std: float
    n: int

    def __str__(self) -> str:
        return "n/a" if self.n == 0 else f"{self.mean:.1f}({self.std:.1f})"

    def as_dict(self) -> dict[str, float | int]:
        return {"mean": round(self.mean, 4), "std": round(self.std, 4), "n": self.n}


def summarize(values: list[float] | np.ndarray) -> Summary:
    """Summary over the finite entries of values."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return Summary(math.nan, math.nan, 0)
    return Summary(float(v.mean()), float(v.std()), int(v.size))


def take_metrics(pred_joints_m: np.ndarray, true_joints_m: np.ndarray, pred_disp_m: np.ndarray | None,
                 true_disp_m: np.ndarray, insole: np.ndarray, fps: float) -> dict[str, float]:  # fmt: skip
    """Every metric of one take (keys carry the unit). Without a displacement model the root-dependent
    metrics (MRPE, drift) are NaN and skating/jitter use the ground-truth root trajectory. The predicted
    root starts where the truth's does (:func:`anchored_disp_m`)."""
    if pred_disp_m is not None:
        pred_disp_m = anchored_disp_m(pred_disp_m, true_disp_m)
    disp = pred_disp_m if pred_disp_m is not None else true_disp_m
    world = global_joints_m(pred_joints_m, disp)
    nan = math.nan
    vel = joint_velocity_errors_cm_s(pred_joints_m, true_joints_m, fps)
    return {
        "mpjpe_cm": float(joint_errors_cm(pred_joints_m, true_joints_m).mean()),
        "mpjpe_legs_cm": float(joint_errors_cm(pred_joints_m, true_joints_m, LEG_JOINTS).mean()),
        "mpjpe_legs_heading_cm": heading_aligned_legs_error_cm(pred_joints_m, true_joints_m),
        "mpjve_legs_cm_s": float(vel.mean()) if vel.size else nan,
        "mrpe_cm": float(root_errors_cm(pred_disp_m, true_disp_m).mean()) if pred_disp_m is not None else nan,
        "drift_pct": root_drift_percent(pred_disp_m, true_disp_m) if pred_disp_m is not None else nan,
        "skating_cm_s": foot_skating_cm_s(world, foot_contact(insole), fps),
        "jitter_m_s3": jitter_m_s3(world, fps),
        "path_m": horizontal_path_m(true_disp_m),  # what the drift is a share of (and pooled_over_frames weighs)
    }


def pooled_over_frames(per_take: list[dict[str, Any]]) -> dict[str, float]:
    """The takes read as one recording: MPJPE_legs with every frame weighing alike, MPJVE_legs every velocity
    frame (F - 1 per take), and the drift as the summed end-of-take errors over the summed path (takes whose
    drift is defined). The per-take mean (:func:`summarize`) weighs a 1 s clip as much as a 10 s walk; the
    paper's metrics are means over a test set's frames. ``per_take``: take_metrics dicts with ``frames``."""
    frames = np.array([p["frames"] for p in per_take], np.float64)
    legs = np.array([p["mpjpe_legs_cm"] for p in per_take], np.float64)
    vel = np.array([p["mpjve_legs_cm_s"] for p in per_take], np.float64)
    drift = np.array([p["drift_pct"] for p in per_take], np.float64)
    path = np.array([p["path_m"] for p in per_take], np.float64)
    vf, ok = np.maximum(frames - 1, 0) * np.isfinite(vel), np.isfinite(drift)
    return {
        "frames": int(frames.sum()),
        "mpjpe_legs_cm": float((legs * frames).sum() / frames.sum()) if frames.sum() else math.nan,
        "mpjve_legs_cm_s": float((np.nan_to_num(vel) * vf).sum() / vf.sum()) if vf.sum() else math.nan,
        "drift_pct": float((drift[ok] * path[ok]).sum() / path[ok].sum()) if ok.any() else math.nan,
        "path_m": float(path[ok].sum()),
    }
