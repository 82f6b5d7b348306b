"""s2m.metrics: every metric against values computed by hand on tiny analytic motions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from s2m.metrics import (
    cadence_spm,
    foot_contact,
    foot_skating_cm_s,
    heading_aligned_legs_error_cm,
    heel_strikes_s,
    jitter_m_s3,
    joint_errors_cm,
    joint_velocity_errors_cm_s,
    match_offsets_s,
    pooled_over_frames,
    root_drift_percent,
    root_errors_cm,
    step_times_s,
    summarize,
    take_metrics,
)

FPS = 30.0


def _still(frames: int = 5) -> np.ndarray:
    rng = np.random.default_rng(0)
    pose = rng.normal(0.0, 0.3, (22, 3))
    return np.repeat(pose[None], frames, axis=0)


def test_mpjpe_one_joint_off_by_5cm_averages_over_21_joints() -> None:
    true = _still()
    pred = true.copy()
    pred[:, 1] += (0.03, 0.04, 0.0)  # |(3, 4, 0)| cm = 5 cm on one of the 21 non-root joints
    assert joint_errors_cm(pred, true).mean() == pytest.approx(5.0 / 21.0)


def test_mpjpe_root_offset_is_aligned_away() -> None:
    true = _still()
    assert joint_errors_cm(true + (0.5, -0.2, 1.0), true).max() == pytest.approx(0.0, abs=1e-9)


def test_mpjpe_legs_counts_only_the_eight_leg_joints() -> None:
    true = _still()
    pred = true.copy()
    pred[:, 3] += (0.0, 0.0, 0.08)  # LeftFoot, 8 cm
    pred[:, 13] += (1.0, 0.0, 0.0)  # Head: not a leg joint
    assert joint_errors_cm(pred, true, (1, 2, 3, 4, 5, 6, 7, 8)).mean() == pytest.approx(1.0)


def test_heading_aligned_legs_error_removes_one_heading_offset_and_nothing_else() -> None:
    true = _still()
    a = math.radians(20.0)
    turn = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    turned = true @ turn.T
    legs = (1, 2, 3, 4, 5, 6, 7, 8)
    assert joint_errors_cm(turned, true, legs).mean() > 1.0
    assert heading_aligned_legs_error_cm(turned, true) == pytest.approx(0.0, abs=1e-6)
    lifted = turned.copy()
    lifted[:, 3, 2] += 0.08  # LeftFoot 8 cm up: a heading cannot explain it
    assert heading_aligned_legs_error_cm(lifted, true) == pytest.approx(1.0, abs=1e-6)


def test_mpjve_joint_drifting_1cm_per_frame_is_30cm_s() -> None:
    true = _still(4)
    pred = true.copy()
    pred[:, 7, 0] += 0.01 * np.arange(4)  # RightFoot moves 1 cm/frame = 30 cm/s, the truth stands still
    err = joint_velocity_errors_cm_s(pred, true, FPS)
    assert err.shape == (3, 8)
    assert err[:, 6] == pytest.approx([30.0] * 3)  # RightFoot is the 7th leg joint
    assert err.mean() == pytest.approx(30.0 / 8)


def test_mrpe_integrates_a_constant_displacement_bias() -> None:
    true = np.zeros((4, 3))
    pred = true + (0.01, 0.0, 0.0)  # 1 cm/frame: the root is off by 1, 2, 3, 4 cm
    assert root_errors_cm(pred, true) == pytest.approx([1.0, 2.0, 3.0, 4.0])
    assert root_errors_cm(pred, true).mean() == pytest.approx(2.5)


def test_root_drift_is_end_error_over_path_length() -> None:
    true = np.zeros((11, 3))
    true[1:, 0] = 0.1  # 1 m straight ahead
    true[1:, 2] = 0.05 * (-1.0) ** np.arange(10)  # bobbing 5 cm up and down: not horizontal path
    pred = true.copy()
    pred[5, 1] = 0.05  # one sideways slip of 5 cm
    assert root_drift_percent(pred, true) == pytest.approx(5.0)
    assert math.isnan(root_drift_percent(pred, true * 0.5))  # 0.5 m travelled: below the 1 m floor


def test_foot_contact_thresholds_each_foot_force_channel() -> None:
    insole = np.zeros((3, 50))
    insole[:, 22] = (10.0, 31.0, 500.0)  # left total force
    insole[:, 47] = (40.0, 0.0, 30.0)  # right total force (30 N is not above the threshold)
    assert foot_contact(insole).tolist() == [[False, True], [True, False], [True, False]]


def test_foot_skating_uses_the_slower_of_ankle_and_toe_in_contact() -> None:
    world = np.zeros((4, 22, 3))
    world[:, 3, 0] = 0.01 * np.arange(4)  # left ankle slides 1 cm/frame = 30 cm/s, left toe pinned
    world[:, 7, 1] = world[:, 8, 1] = 0.02 * np.arange(4)  # right ankle and toe both slide 60 cm/s
    contact = np.array([[True, True]] * 3 + [[True, False]])
    # pairs: left 3 (pivot speed 0), right 2 (frames 0-1, 1-2: 60 cm/s) -> (0 * 3 + 60 * 2) / 5
    assert foot_skating_cm_s(world, contact, FPS) == pytest.approx(24.0)
    assert math.isnan(foot_skating_cm_s(world, np.zeros((4, 2), bool), FPS))


def test_jitter_of_a_cubic_is_its_constant_jerk() -> None:
    t = np.arange(6) / FPS
    world = np.zeros((6, 22, 3))
    world[..., 2] = (t**3)[:, None]  # jerk d^3/dt^3 t^3 = 6 m/s^3 for every joint
    assert jitter_m_s3(world, FPS) == pytest.approx(6.0, rel=1e-6)
    assert math.isnan(jitter_m_s3(world[:3], FPS))


def _walking_ankles(seconds: float = 6.0, step_hz: float = 1.8) -> np.ndarray:
    """Hips on +-Y, facing +X; ankles swing +-0.3 m forward in antiphase, one stride = 2 steps."""
    t = np.arange(int(seconds * FPS)) / FPS
    j = np.zeros((t.size, 22, 3))
    j[:, 1, 1], j[:, 5, 1] = 0.1, -0.1  # LeftUpLeg, RightUpLeg
    ph = 2 * np.pi * step_hz / 2 * t
    j[:, 3, 0], j[:, 7, 0] = 0.3 * np.cos(ph), -0.3 * np.cos(ph)
    return j


def test_heel_strikes_at_forward_peaks_give_the_cadence() -> None:
    left, right = heel_strikes_s(_walking_ankles(), FPS)
    # left peaks at t = k / 0.9 s, right half a stride later; cadence 1.8 steps/s = 108 steps/min
    assert np.diff(left) == pytest.approx([1 / 0.9] * (left.size - 1), abs=1.5 / FPS)
    assert cadence_spm(np.concatenate([left, right])) == pytest.approx(108.0, rel=0.03)


def test_heel_strikes_do_not_depend_on_the_walking_direction() -> None:
    """The walk turned about Z (facing +Y, or back-left): the ankles peak ahead along the body heading at the
    same times. A heading read backwards would find the feet furthest behind: half a stride off."""
    walk = _walking_ankles()
    ref = heel_strikes_s(walk, FPS)
    for deg in (90.0, 150.0):
        a = math.radians(deg)
        turn = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
        for got, want in zip(heel_strikes_s(walk @ turn.T, FPS), ref, strict=True):
            assert got.size == want.size > 3 and np.abs(got - want).max() <= 1.5 / FPS, deg


def test_heel_strike_of_a_stop_is_where_the_flat_top_begins() -> None:
    """A last step that ends a walk: the left ankle lands 0.3 m ahead at frame 45 and stays there, creeping
    3 mm further over the next 0.5 s (a settling pose). The strike is the landing, not the top's far end."""
    j = _walking_ankles(seconds=4.0)
    j[:, 7, 0] = 0.0  # the right foot stands
    x = 0.3 * np.sin(np.clip(np.arange(len(j)) - 30, 0, 15) / 15 * np.pi / 2)  # 0 -> 0.3 m over frames 30-45
    x[45:60] += np.linspace(0.0, 0.003, 15)
    x[60:] = 0.303
    j[:, 3, 0] = x - 0.2 * (np.arange(len(j)) > 100)  # later it steps back: the top ends
    left, right = heel_strikes_s(j, FPS)
    assert right.size == 0 and left.size == 1
    assert left[0] == pytest.approx(44 / FPS, abs=1.5 / FPS)  # plain argmax: frame 60 or later


def test_heel_strikes_none_while_standing() -> None:
    left, right = heel_strikes_s(_still(90), FPS)
    assert left.size == right.size == 0


def test_cadence_step_times_and_event_matching_by_hand() -> None:
    strikes = np.array([1.0, 0.5, 1.5, 2.0])
    assert cadence_spm(strikes) == pytest.approx(60.0 * 3 / 1.5)
    assert step_times_s(strikes) == pytest.approx([0.5, 0.5, 0.5])
    assert math.isnan(cadence_spm(np.array([1.0])))
    assert match_offsets_s(np.array([1.0, 2.0, 9.0]), np.array([1.1, 1.95])) == pytest.approx([0.1, -0.05])
    assert match_offsets_s(np.array([1.0, 2.0]), np.array([1.24, 2.26])) == pytest.approx([0.24])  # 0.25 s tolerance


def test_summarize_skips_nans_and_uses_population_std() -> None:
    s = summarize([1.0, 3.0, math.nan])
    assert (s.mean, s.std, s.n, str(s)) == (2.0, 1.0, 2, "2.0(1.0)")
    assert summarize([math.nan]).n == 0 and str(summarize([])) == "n/a"


def test_take_metrics_perfect_prediction_is_zero_error() -> None:
    j = _walking_ankles(2.0)
    disp = np.zeros((j.shape[0], 3))
    disp[1:, 0] = 0.04
    m = take_metrics(j, j, disp, disp, np.zeros((j.shape[0], 50)), FPS)
    assert (
        m["mpjpe_cm"] == m["mpjpe_legs_cm"] == m["mpjve_legs_cm_s"] == m["mrpe_cm"] == m["drift_pct"] == 0.0
    )
    assert math.isnan(m["skating_cm_s"])  # no force, no contact
    without = take_metrics(j, j, None, disp, np.zeros((j.shape[0], 50)), FPS)
    assert math.isnan(without["mrpe_cm"]) and without["jitter_m_s3"] == pytest.approx(m["jitter_m_s3"])


def test_take_metrics_anchor_the_predicted_root_at_the_take_start() -> None:
    """Row 0 of a take's displacement is 0 by convention (no frame before the take): a model's own row 0 (the
    torch reconstructor keeps it, the stream sets it to 0) must not shift the whole predicted trajectory."""
    j = _walking_ankles(2.0)
    disp = np.zeros((j.shape[0], 3))
    disp[1:, 0] = 0.04  # 1.2 m/s, 2.4 m over the take
    pred = disp.copy()
    pred[0] = (0.04, 0.0, 0.0)  # the model's displacement into frame 0: the same motion, one frame "earlier"
    m = take_metrics(j, j, pred, disp, np.zeros((j.shape[0], 50)), FPS)
    assert m["mrpe_cm"] == pytest.approx(0.0, abs=1e-9)
    assert m["drift_pct"] == pytest.approx(0.0, abs=1e-9)


def test_heel_strikes_of_a_clip_shorter_than_the_heading_smoothing() -> None:
    """Under 1 s of frames (the heading's smoothing window): no strike to find, and no shape error."""
    left, right = heel_strikes_s(_walking_ankles(seconds=0.5), FPS)
    assert left.size == right.size == 0


def test_take_metrics_report_each_error_of_a_prediction_wrong_in_one_known_way() -> None:
    """Hand values as in the tests of each metric: a leg joint 5 cm off, a foot drifting 1 cm/frame, a root
    0.5 m/s too fast (MRPE, drift, and the skating and jitter of the predicted world poses)."""
    n = 60
    true = _still(n)
    insole = np.zeros((n, 50))
    insole[:, 22] = 500.0  # the left foot loaded throughout
    walk = np.zeros((n, 3))
    walk[1:, 0] = 0.04  # the true root: 1.2 m/s along X, 2.36 m
    off = true.copy()
    off[:, 3] += (0.03, 0.04, 0.0)  # LeftFoot 5 cm off in every frame
    m = take_metrics(off, true, walk, walk, insole, FPS)
    assert m["mpjpe_cm"] == pytest.approx(5.0 / 21.0) and m["mpjpe_legs_cm"] == pytest.approx(5.0 / 8.0)
    assert m["mpjve_legs_cm_s"] == pytest.approx(0.0, abs=1e-9) and m["mrpe_cm"] == 0.0
    drifting = true.copy()
    drifting[:, 7, 0] += 0.01 * np.arange(n)  # RightFoot moves 1 cm/frame = 30 cm/s
    m = take_metrics(drifting, true, walk, walk, insole, FPS)
    assert m["mpjve_legs_cm_s"] == pytest.approx(30.0 / 8.0) and m["mpjpe_legs_cm"] == pytest.approx(29.5 / 8.0)
    fast = walk.copy()
    fast[1:, 0] = 0.05  # 1.5 m/s: the root is off by f cm at frame f
    m = take_metrics(true, true, fast, walk, insole, FPS)
    assert m["mpjpe_cm"] == 0.0 and m["mrpe_cm"] == pytest.approx(29.5)
    assert m["drift_pct"] == pytest.approx(100.0 * 0.01 / 0.04)
    assert m["skating_cm_s"] == pytest.approx(150.0)  # the standing foot rides the predicted root
    assert m["jitter_m_s3"] == pytest.approx(0.0, abs=1e-6)
    without = take_metrics(true, true, None, walk, insole, FPS)  # no displacement model: the true root
    assert without["skating_cm_s"] == pytest.approx(120.0) and math.isnan(without["drift_pct"])


def test_pooled_over_frames_weighs_every_frame_and_the_drift_by_path() -> None:
    """A 10-frame run clip at 40 cm/s and a 31-frame walk at 10 cm/s: the mean over takes says 25, the frames
    say (9 * 40 + 30 * 10) / 39; a 1 m take 10 % off and a 3 m take on target drift 2.5 % of the 4 m."""
    per = [{"frames": 10, "mpjpe_legs_cm": 6.0, "mpjve_legs_cm_s": 40.0, "drift_pct": 10.0, "path_m": 1.0},
           {"frames": 31, "mpjpe_legs_cm": 2.0, "mpjve_legs_cm_s": 10.0, "drift_pct": 0.0, "path_m": 3.0},
           {"frames": 5, "mpjpe_legs_cm": 1.0, "mpjve_legs_cm_s": math.nan, "drift_pct": math.nan, "path_m": 0.2}]  # fmt: skip
    p = pooled_over_frames(per)
    assert p["frames"] == 46 and p["mpjpe_legs_cm"] == pytest.approx((60.0 + 62.0 + 5.0) / 46.0)
    assert p["mpjve_legs_cm_s"] == pytest.approx((9 * 40.0 + 30 * 10.0) / 39.0)  # a NaN take adds no frames
    assert p["drift_pct"] == pytest.approx(2.5) and p["path_m"] == pytest.approx(4.0)  # drift undefined: left out
    assert math.isnan(pooled_over_frames([per[2]])["drift_pct"])
    n = 31
    walk = np.zeros((n, 3))
    walk[1:, 0] = 0.04  # 1.2 m/s for 30 frames: 1.2 m
    true = np.zeros((n, 22, 3))
    assert take_metrics(true, true, walk, walk, np.zeros((n, 50)), 30.0)["path_m"] == pytest.approx(1.2)
