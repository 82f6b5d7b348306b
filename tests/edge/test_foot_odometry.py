"""Tests of edge.foot_odometry (ZUPT dead reckoning) and edge.root_fusion, on closed-form motions and real data.

Motions are world accelerations (g, gravity removed) at 100 Hz; a foot swings forward between stances.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.config import OdometryConfig
from edge.foot_odometry import FootIntegrator, is_still
from edge.root_fusion import RootFusion
from edge.skeleton import JOINT_INDEX
from edge.window import (
    FOOT_VECTOR_SIZE,
    IX_CONTACT,
    IX_TRACK_EPOCH,
    IX_TRACK_FIXED,
    IX_TRACK_TRUSTED,
    SL_FOOT_POS,
)

G = 9.80665
RATE_HZ = 100.0
CFG = OdometryConfig()


def _swing_acc(length_m: float, swing_s: float, bias_g: float = 0.0) -> np.ndarray:
    """(n, 3) world acc, g: a minimum-jerk forward swing of length_m over swing_s, plus a constant X bias."""
    n = round(swing_s * RATE_HZ)
    tau = (np.arange(n) + 0.5) / n
    acc = length_m / swing_s**2 * (60 * tau - 180 * tau**2 + 120 * tau**3)  # d2/dt2 of 10t^3 - 15t^4 + 6t^5
    out = np.zeros((n, 3))
    out[:, 0] = acc / G + bias_g
    return out


def _walk(integ: FootIntegrator, strides: list[tuple[float, float]], bias_g: float = 0.0,
          stance_s: float = 0.3, t0: float = 0.0) -> tuple[list, float]:  # fmt: skip
    """Stance, then per (length, swing time) a swing and a stance; returns the tracks and the end time."""
    t, tracks = t0, []
    for _ in range(round(stance_s * RATE_HZ)):
        tracks.append(integ.update(t, np.zeros(3), True, False, True))
        t += 1 / RATE_HZ
    for length, swing_s in strides:
        for a in _swing_acc(length, swing_s, bias_g):
            tracks.append(integ.update(t, a, False, False, True))
            t += 1 / RATE_HZ
        for _ in range(round(stance_s * RATE_HZ)):
            tracks.append(integ.update(t, np.full(3, bias_g) * [1, 0, 0], True, False, True))
            t += 1 / RATE_HZ
    return tracks, t


def test_strides_of_a_clean_swing_are_measured_to_a_millimetre() -> None:
    tracks, _ = _walk(FootIntegrator(CFG), [(1.4, 0.45), (1.2, 0.4), (0.8, 0.5)])
    x = tracks[-1].position_m[0]
    assert x == pytest.approx(3.4, abs=0.005)
    assert tracks[-1].zero_velocity and tracks[-1].trusted
    assert not tracks[0].trusted  # the first stance has no landing behind it


def test_linear_de_drift_removes_a_constant_accelerometer_bias() -> None:
    """0.05 g of bias (a 3 deg tilt error) would add 5 cm to a 0.45 s swing; the landing takes it out."""
    clean, _ = _walk(FootIntegrator(CFG), [(1.4, 0.45)] * 4)
    biased, _ = _walk(FootIntegrator(CFG), [(1.4, 0.45)] * 4, bias_g=0.05)
    assert biased[-1].position_m[0] == pytest.approx(clean[-1].position_m[0], abs=0.005)
    # what the de-drift removed at the first landing: just before it the biased foot ran 0.5 b g t^2 ahead
    # (t = 0.47 s of swing and settling: 5.4 cm; measured 5.3 cm), at it the two agree again
    land = next(i for i in range(round(0.3 * RATE_HZ) + 1, len(biased)) if biased[i].zero_velocity)
    assert 0.045 < biased[land - 1].position_m[0] - clean[land - 1].position_m[0] < 0.06
    assert abs(biased[land].position_m[0] - clean[land].position_m[0]) < 0.001


def test_a_landing_whose_swing_ended_far_from_rest_is_not_trusted() -> None:
    """The integrated velocity at a landing is the swing's error (the foot is at rest): beyond
    max_landing_error_m_s (2 m/s) the de-drift cannot be right, so the landing re-anchors (a new epoch)."""
    for bias_g, trusted in ((0.3, True), (0.6, False)):  # 0.45 s x bias x g = 1.3 / 2.6 m/s at the landing
        integ = FootIntegrator(CFG)
        tracks, t = _walk(integ, [(1.4, 0.45)])
        epoch = tracks[-1].epoch
        for a in _swing_acc(1.4, 0.45, bias_g):
            integ.update(t, a, False, False, True)
            t += 1 / RATE_HZ
        for _ in range(round(0.3 * RATE_HZ)):
            tr = integ.update(t, np.zeros(3), True, False, True)
            t += 1 / RATE_HZ
        assert tr.zero_velocity and tr.trusted is trusted and tr.epoch == epoch + (not trusted), bias_g


def test_over_long_swing_is_not_trusted_and_holds_position() -> None:
    cfg = dataclasses.replace(CFG, max_swing_s=0.3)
    tracks, _ = _walk(FootIntegrator(cfg), [(1.4, 0.45)])
    assert tracks[-1].zero_velocity and not tracks[-1].trusted
    assert tracks[-1].epoch == 2  # the first stance, then this landing: two untrusted landings
    tau = 0.3 / 0.45  # integration stopped 0.3 s into the swing (minimum jerk: x = L (10 tau^3 - 15 tau^4 + 6 tau^5))
    held_m = 1.4 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    assert tracks[-1].position_m[0] == pytest.approx(held_m, abs=0.1)  # one sample of timing either way
    assert tracks[-1].position_m[0] < 1.4 - 0.25  # not the whole stride
    # held bit for bit from where it stopped to the landing: what tells the root fusion that a swing is no longer
    # dead-reckoned (edge.root_fusion measures a swing only while its position moves)
    stance = round(0.3 * RATE_HZ)
    stopped = [tr.position_m for tr in tracks[stance + 31 : stance + 45]]
    assert all(np.array_equal(p, stopped[0]) for p in stopped)
    assert not np.array_equal(tracks[stance + 25].position_m, tracks[stance + 26].position_m)  # it moved before


def test_a_gap_breaks_trust_until_the_next_whole_swing() -> None:
    integ = FootIntegrator(CFG)
    tracks, t = _walk(integ, [(1.4, 0.45)])
    assert tracks[-1].trusted
    after_gap, t = _walk(integ, [(1.4, 0.45)], t0=t + 0.5)  # 0.5 s without data
    first_stance = round(0.3 * RATE_HZ)
    assert not any(tr.trusted for tr in after_gap[:first_stance])
    assert after_gap[-1].trusted


def test_a_restarted_device_clock_breaks_trust_like_a_gap_instead_of_freezing_the_track() -> None:
    """A bridge reboot restarts the device clock at 0: the track must go on at once, not wait (here 100 s)
    for the new clock to pass the old."""
    integ = FootIntegrator(CFG)
    tracks, _ = _walk(integ, [(1.4, 0.45)], t0=100.0)
    after, _ = _walk(integ, [(1.4, 0.45), (1.2, 0.4)], t0=0.0)
    first_stance = round(0.3 * RATE_HZ)
    assert not any(tr.trusted for tr in after[:first_stance])  # velocity unknown across the restart
    assert after[-1].trusted and after[-1].epoch == tracks[-1].epoch + 1
    assert after[-1].position_m[0] == pytest.approx(1.4 + 1.4 + 1.2, abs=0.01)  # both strides measured
    before = integ.update(0.0, np.zeros(3), True, False, True)  # 1 s back or less: a reordered sample, dropped
    np.testing.assert_array_equal(before.position_m, after[-1].position_m)


def test_mid_swing_stillness_instant_is_not_a_zero_velocity_update() -> None:
    """At full speed a foot neither turns nor accelerates for an instant: only lasting stillness counts."""
    integ = FootIntegrator(CFG)
    tracks, t = _walk(integ, [])
    v = 1.5
    p0 = tracks[-1].position_m[0]
    integ.v = [v, 0.0, 0.0]  # the foot leaves at 1.5 m/s (set directly: a closed-form cruise)
    integ.swing_s = 1e-9
    for _ in range(5):  # 50 ms of cruise that looks still, then moving again
        tr = integ.update(t, np.zeros(3), False, True, True)
        t += 1 / RATE_HZ
        assert not tr.zero_velocity
    assert tr.position_m[0] - p0 == pytest.approx(v * 0.05, abs=1e-3)
    still_n = math.ceil(CFG.still_settle_s * RATE_HZ) + 1
    for _ in range(still_n):
        tr = integ.update(t, np.zeros(3), False, True, True)
        t += 1 / RATE_HZ
    assert tr.zero_velocity  # lasting stillness (sitting, a foot held up) is


def test_zero_settle_times_still_need_a_still_or_stance_sample() -> None:
    """still_settle_s = 0 (allowed: one still sample is enough) must not make every sample zero velocity."""
    cfg = dataclasses.replace(CFG, still_settle_s=0.0, stance_settle_s=0.0)
    tracks, _ = _walk(FootIntegrator(cfg), [(1.4, 0.45)])
    assert tracks[-1].trusted and tracks[-1].position_m[0] == pytest.approx(1.4, abs=0.01)
    integ = FootIntegrator(cfg)
    integ.update(0.0, np.zeros(3), False, False, True)
    assert integ.update(0.01, np.zeros(3), False, True, True).zero_velocity  # one still sample: zero velocity


def test_loaded_heel_still_moving_does_not_land() -> None:
    """A heel loaded at 1 m/s decelerates hard: stance with > stance_acc_g is not zero velocity yet."""
    integ = FootIntegrator(CFG)
    _walk(integ, [])
    tr = integ.update(10.0, np.array([-0.5, 0.0, 0.0]), True, False, True)
    assert not tr.zero_velocity


def _run(integ: FootIntegrator, strides: int, stride_s: float = 0.7, mean_m_s: float = 2.0,
         contact_s: float = 0.2) -> list:  # fmt: skip
    """A running foot: forward velocity V (1 - cos(2 pi t / T)), at rest only at each t = k T, loaded for
    contact_s around it and never slower than 60 deg/s (no stance: |gyro| > stance limit). Stride = V T."""
    n_per = round(stride_s * RATE_HZ)
    tracks = []
    for i in range(strides * n_per + 1):
        t = i / RATE_HZ
        phase = 2 * math.pi * t / stride_s
        acc = np.array([mean_m_s * 2 * math.pi / stride_s * math.sin(phase) / G, 0.0, 0.0])
        gyro_dps = 60.0 + 200.0 * abs(math.sin(phase / 2))  # quietest at t = k T
        loaded = min(t % stride_s, stride_s - t % stride_s) <= contact_s / 2
        quietness = (gyro_dps / CFG.contact_gyro_dps) ** 2 + float(acc @ acc) / CFG.contact_acc_g**2
        tracks.append(integ.update(t, acc, False, False, True, quietness if loaded else None))
    return tracks


def _fixed_onsets(tracks: list) -> list:
    return [tr for prev, tr in itertools.pairwise(tracks) if tr.fixed and not prev.fixed]


def test_running_contact_without_stance_lands_at_its_quietest_sample() -> None:
    """A running foot never stands still: each contact's late zero-velocity update measures its stride."""
    tracks = _run(FootIntegrator(CFG), strides=6)
    assert not any(tr.zero_velocity for tr in tracks)
    onsets = _fixed_onsets(tracks)
    assert len(onsets) == 5  # every contact whose foot lifts within the recording
    assert not onsets[0].trusted  # the first contact has no whole swing behind it
    strides = [b.position_m[0] - a.position_m[0] for a, b in itertools.pairwise(onsets)]
    assert all(tr.trusted for tr in onsets[1:])
    assert strides == pytest.approx([1.4] * 4, abs=0.01)
    assert {tr.epoch for tr in onsets[1:]} == {onsets[0].epoch}


def test_running_track_is_fixed_for_fix_hold_s_after_the_foot_lifts() -> None:
    tracks = _run(FootIntegrator(CFG), strides=2)
    held = [i for i in range(1, len(tracks)) if tracks[i].fixed]
    first = next(i for i in held if not tracks[i - 1].fixed)
    run = held[held.index(first): held.index(first) + round(CFG.fix_hold_s * RATE_HZ) + 2]
    assert len([i for i in run if tracks[i].fixed]) == round(CFG.fix_hold_s * RATE_HZ)
    # The position there is the foot's, integrated from rest at the contact's middle (t = 0.7 s: x = V t - V T /
    # (2 pi) sin(2 pi t / T), from x(0.7) = 1.4 whatever the integration before).
    t = first / RATE_HZ
    x_true = 2.0 * t - 2.0 * 0.7 / (2 * math.pi) * math.sin(2 * math.pi * t / 0.7)
    x_at_rest = 2.0 * 0.7
    assert tracks[first].position_m[0] - tracks[70].position_m[0] == pytest.approx(x_true - x_at_rest, abs=0.005)


def test_running_needs_the_late_update_and_touches_are_not_steps() -> None:
    off = _run(FootIntegrator(dataclasses.replace(CFG, contact_zv=False)), strides=6)
    assert not any(tr.fixed or tr.trusted for tr in off)  # without it: one endless swing, never trusted
    touches = _run(FootIntegrator(CFG), strides=6, contact_s=0.06)  # 60 ms contacts < contact_min_s
    assert not any(tr.fixed for tr in touches)


def test_a_contact_that_reaches_stance_keeps_its_stance_landing() -> None:
    """Walking: the contact reaches zero velocity, so no late update moves its landing."""
    integ = FootIntegrator(CFG)
    t = 0.0
    for loaded_moving in range(3):  # a heel loaded while still decelerating, then stance
        integ.update(t, np.array([-0.5, 0.0, 0.0]), True, False, True, 5.0)
        t += 1 / RATE_HZ
    tracks = [integ.update(t + i / RATE_HZ, np.zeros(3), True, False, True, 0.0) for i in range(30)]
    assert tracks[-1].zero_velocity and tracks[-1].fixed
    lift = integ.update(t + 0.3, np.array([0.5, 0.0, 0.0]), False, False, True, None)
    assert not lift.fixed and lift.position_m[0] == pytest.approx(tracks[-1].position_m[0], abs=1e-3)


def test_a_contact_longer_than_the_kept_samples_gets_no_late_update_and_no_trust() -> None:
    """A loaded foot sliding for 4 s without stance (quietest at 2.9 s, then 0.49 m on): the samples after the
    kept 3 s were never integrated again, so the landing after it must not be trusted at a wrong place."""
    integ = FootIntegrator(CFG)
    tracks, t = _walk(integ, [(1.4, 0.45)])
    assert tracks[-1].trusted
    for i in range(400):
        acc = np.array([0.2 if 290 <= i < 340 else -0.2 if 340 <= i < 390 else 0.0, 0.0, 0.0])
        integ.update(t, acc, False, False, True, 0.0 if i == 290 else 5.0)
        t += 1 / RATE_HZ
    for i in range(31):  # the foot lifts, then stands
        tr = integ.update(t + i / RATE_HZ, np.zeros(3), i > 0, False, True, None)
    assert tr.zero_velocity and not tr.trusted and tr.epoch == tracks[-1].epoch + 1


def test_is_still_needs_both_quiet_gyro_and_acceleration() -> None:
    assert is_still(np.zeros(3), np.zeros(3), CFG)
    assert not is_still(np.array([0.1, 0, 0]), np.zeros(3), CFG)
    assert not is_still(np.zeros(3), np.array([0, 20.0, 0]), CFG)


# ---- root fusion ---------------------------------------------------------------------------------------------


def _pose(ankle_xy: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(22, 3) root-relative joints: each ankle at the given xy, its toe base 0.15 m ahead."""
    j = np.zeros((22, 3))
    for (ankle, toe), xy in zip((("LeftFoot", "LeftToeBase"), ("RightFoot", "RightToeBase")), ankle_xy, strict=True):
        j[JOINT_INDEX[ankle], :2] = xy
        j[JOINT_INDEX[toe], :2] = xy + [0.15, 0.0]
    return j


def _gait(frames: int, speed: float = 1.2, rate: float = 30.0, odo_offset=((0, 0), (0, 0))):
    """A walk at speed along X: per frame the true root, the pose and the feet vectors (odometry exact up to a
    constant per-foot offset, as each foot's odometry frame starts where that foot started)."""
    step_s = 0.55
    out = []
    for k in range(frames):
        t = k / rate
        root = np.array([speed * t, 0.0, 0.9])
        feet = np.zeros((2, FOOT_VECTOR_SIZE), np.float32)
        ankles = []
        for f in (0, 1):
            # foot f stands during its half of each 2-step cycle, then swings one stride ahead
            phase = (t / step_s + 0.5 * f) % 2.0
            cycle = math.floor((t / step_s + 0.5 * f) / 2.0)
            stand_x = (2 * cycle + 1 - 0.5 * f) * speed * step_s
            x = stand_x if phase < 1.0 else stand_x + (phase - 1.0) * 2 * speed * step_s
            lateral = 0.1 if f == 0 else -0.1
            ankles.append(np.array([x - 0.06 - root[0], lateral]))
            imu_world = np.array([x, lateral])
            feet[f, SL_FOOT_POS][:2] = imu_world + np.asarray(odo_offset[f])
            feet[f, IX_TRACK_FIXED] = phase < 1.0
            feet[f, IX_TRACK_TRUSTED] = phase < 1.0 and cycle >= 1
        out.append((root, _pose((ankles[0], ankles[1])), feet))
    return out


def test_fusion_removes_a_drifting_regressor_and_ignores_odometry_frame_offsets() -> None:
    cfg = dataclasses.replace(CFG, imu_ankle_to_toe=0.4)
    fusion = RootFusion(cfg, 30.0)
    frames = _gait(300, odo_offset=((3.0, -2.0), (-5.0, 1.0)))  # 10 s
    errors, regressor_errors = [], []
    for k, (root, joints, feet) in enumerate(frames):
        regressor = root + [0.1 * k / 30.0, 0.05 * k / 30.0, 0.0]  # drifts 10 cm/s forward, 5 cm/s sideways
        fused = fusion.update(regressor, joints, feet)
        errors.append(np.linalg.norm(fused[:2] - root[:2]))
        regressor_errors.append(np.linalg.norm(regressor[:2] - root[:2]))
        assert fused[2] == regressor[2]
    assert regressor_errors[-1] > 1.0
    assert max(errors[150:]) < 0.15  # the fused root stays within the lag of a 10 cm/s drift behind tau
    assert errors[-1] < 0.1 * regressor_errors[-1]


def test_fusion_re_anchors_on_a_new_epoch_even_when_no_untrusted_frame_is_seen() -> None:
    """The 30 Hz grid can step over a brief untrusted stance; the epoch still says the foot's frame moved
    (here by 10 m, as a diverged swing leaves it): the root must not follow."""
    fusion = RootFusion(CFG, 30.0)
    frames = _gait(240)
    out = []
    for k, (root, joints, feet) in enumerate(frames):
        if k >= 120:
            feet[0, SL_FOOT_POS][:2] += (10.0, -4.0)  # the left foot's odometry jumped ...
            feet[0, IX_TRACK_EPOCH] = 1.0  # ... and its epoch says so; every frame it shows is trusted
        out.append(fusion.update(root, joints, feet))
    err = np.linalg.norm(np.array(out)[:, :2] - np.array([r for r, _, _ in frames])[:, :2], axis=1)
    assert err.max() < 1e-3  # measured 6e-7 m: none of the 10.8 m jump leaks into the root


def test_fusion_without_trusted_stance_is_the_regressor() -> None:
    fusion = RootFusion(CFG, 30.0)
    for root, joints, feet in _gait(90):
        feet[:, IX_TRACK_TRUSTED] = 0.0  # every stance re-anchors: nothing pulls
        regressor = root + [0.3, 0.0, 0.0]
        np.testing.assert_allclose(fusion.update(regressor, joints, feet), regressor, atol=1e-9)


def test_fusion_follows_the_one_measured_foot_fully_while_the_other_is_only_anchored() -> None:
    """A foot that is only anchored holds the correction of its anchoring, which says nothing of the
    regressor's error since: it must not halve what the measured foot corrects (a start mid-walk, a re-anchor)."""
    fusion = RootFusion(dataclasses.replace(CFG, fusion_speed_scale=False), 30.0)  # c alone
    corrections = []
    for k, (root, joints, feet) in enumerate(_gait(60)):
        if k >= 12:
            feet[1, IX_TRACK_TRUSTED] = 0.0  # the right foot re-anchors at every stance from 0.4 s on
        fusion.update(root + [0.1 * k / 30.0, 0.0, 0.0], joints, feet)  # the regressor drifts 10 cm/s forward
        corrections.append(fusion.correction_m[0])
    # the left foot anchored at the end of its first stance (0.53 s) and was measured over its second
    # (1.1-1.65 s): 10 cm/s x 1.1 s of drift to remove, 0.3 s behind tau; averaged with the anchored-only right
    # foot the correction reached -0.066 m
    assert corrections[-1] == pytest.approx(-0.1 * (1.65 - 0.53), abs=0.015)


def test_fusion_root_path_does_not_zigzag_between_feet() -> None:
    """A regressor that is right already stays right: the two feet's anchors never pull it sideways."""
    fusion = RootFusion(CFG, 30.0)
    path = []
    for root, joints, feet in _gait(300, odo_offset=((0.7, 0.3), (-0.2, 0.9))):
        path.append(fusion.update(root, joints, feet)[:2])
    p = np.array(path)
    length = np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))
    assert length == pytest.approx(np.linalg.norm(p[-1] - p[0]), rel=0.01)


def _run_scaled(cfg: OdometryConfig, speed_factor: float, reach: float = 1.0, frames: int = 450):
    """A 15 s walk through a fusion whose regressor reads speed_factor x the true root steps, with the pose's
    feet at ``reach`` x their true distance from the root. -> (fused root errors m, speed scales) per frame."""
    fusion = RootFusion(cfg, 30.0)
    errors, scales = [], []
    for root, joints, feet in _gait(frames, odo_offset=((1.0, -2.0), (-3.0, 0.5))):
        joints = joints.copy()
        joints[:, :2] *= reach
        regressor = np.array([root[0] * speed_factor, root[1], root[2]])
        fused = fusion.update(regressor, joints, feet)
        errors.append(float(np.linalg.norm(fused[:2] - root[:2])))
        scales.append(fusion.speed_scale)
    return np.array(errors), np.array(scales)


def _drifting_fusion(weight: float, frames: list, move=None) -> np.ndarray:
    """(F, 2) fused root error, m, of c alone (no speed scale) at swing weight ``weight`` under a regressor drifting
    10 cm/s forward; ``move(k, feet, joints)`` may change frame k's feet vectors and pose first."""
    fusion = RootFusion(dataclasses.replace(CFG, fusion_speed_scale=False, fusion_swing_weight=weight), 30.0)
    errors = []
    for k, (root, joints, feet) in enumerate(frames):
        feet, joints = feet.copy(), joints.copy()
        if move is not None:
            move(k, feet, joints)
        errors.append(fusion.update(root + [0.1 * k / 30.0, 0.0, 0.0], joints, feet)[:2] - root[:2])
    return np.array(errors)


def test_a_swinging_foot_measures_the_regressors_error_at_its_weight() -> None:
    """With one foot in the air the mean held that foot at its last stance, half a step behind, so the drift was
    followed at half weight; its dead-reckoned swing measures it too (exact odometry and pose here)."""
    frames = _gait(450, odo_offset=((1.0, -2.0), (-3.0, 0.5)))
    errors = [_drifting_fusion(w, frames)[300:, 0] for w in (0.0, 0.5, 1.0)]
    # behind by at most 8.9 / 7.6 / 6.2 cm (what drifted before the first anchor, and the pull's lag, remain),
    # with a sawtooth of 16 / 8 / 0 mm
    assert [round(float(np.ptp(e)), 4) for e in errors] == pytest.approx([0.0163, 0.0081, 0.0], abs=5e-4)
    assert errors[0].max() - 0.01 > errors[1].max() > errors[2].max() + 0.01


def test_a_swing_is_measured_only_while_its_odometry_integrates() -> None:
    """Positions the odometry holds (it stopped integrating: a gap, an invalid sample) or reports past
    max_swing_s (a swing no longer dead-reckoned) must not move the root: a frozen left foot here, while the
    pose's foot swings on, would pull the root back by the stride it has not made."""
    frames = _gait(300, odo_offset=((1.0, -2.0), (-3.0, 0.5)))
    swing = [k for k in range(1, 300) if frames[k][2][0, IX_TRACK_FIXED] < 0.5 <= frames[k - 1][2][0, IX_TRACK_FIXED]]
    lift = swing[2]  # the left foot's third lift-off: both feet measured by then

    def hold(reach_m: float):
        def move(k: int, feet: np.ndarray, joints: np.ndarray) -> None:
            if lift <= k < lift + 20 and feet[0, IX_TRACK_FIXED] < 0.5:
                feet[0, SL_FOOT_POS] = frames[lift - 1][2][0, SL_FOOT_POS]  # held where it lifted, bit for bit
                joints[[JOINT_INDEX["LeftFoot"], JOINT_INDEX["LeftToeBase"]], 0] += reach_m  # the pose's swing

        return move

    held = _drifting_fusion(0.5, frames, hold(0.0))
    np.testing.assert_array_equal(held, _drifting_fusion(0.5, frames, hold(0.5)))  # the pose's swing says nothing
    measured = _drifting_fusion(0.5, frames)
    assert np.abs(measured[lift : lift + 15] - held[lift : lift + 15]).max() > 0.005  # a moving swing counts

    # the same swing stretched past max_swing_s (0.3 s here, 9 frames): its later positions, however far they
    # run, change nothing
    short = dataclasses.replace(CFG, fusion_speed_scale=False, max_swing_s=0.3)

    def run(runaway_m_s: float) -> np.ndarray:
        fusion, out = RootFusion(short, 30.0), []
        for k, (root, joints, feet) in enumerate(frames[: lift + 30]):
            feet = feet.copy()
            if k >= lift:  # the left foot stays in the air from here
                feet[0, IX_TRACK_FIXED] = feet[0, IX_TRACK_TRUSTED] = 0.0
                feet[0, SL_FOOT_POS][0] = frames[lift][2][0, SL_FOOT_POS][0] + (k - lift + 1) * (
                    0.01 if k - lift < 9 else runaway_m_s / 30.0
                )
            out.append(fusion.update(root, joints, feet)[:2])
        return np.array(out)

    np.testing.assert_array_equal(run(1.0), run(-3.0))
    # ... while the swing's last frame within it (9 frames after the fixed one, 0.3 s) still measures
    fusion_a, fusion_b = RootFusion(short, 30.0), RootFusion(short, 30.0)
    for k, (root, joints, feet) in enumerate(frames[: lift + 9]):
        feet_b = feet.copy()
        if k >= lift:
            feet[0, IX_TRACK_FIXED] = feet[0, IX_TRACK_TRUSTED] = feet_b[0, IX_TRACK_FIXED] = feet_b[0, IX_TRACK_TRUSTED] = 0.0
            feet_b[0, SL_FOOT_POS][0] = feet[0, SL_FOOT_POS][0] + (0.1 if k == lift + 8 else 0.0)
        a, b = fusion_a.update(root, joints, feet), fusion_b.update(root, joints, feet_b)
    assert abs(a[0] - b[0]) > 1e-3


def test_swing_weight_zero_holds_each_foot_at_its_last_stance() -> None:
    """w = 0: the swing's odometry, wherever it goes, changes nothing (the fusion before session 30)."""
    frames = _gait(300, odo_offset=((1.0, -2.0), (-3.0, 0.5)))

    def wander(k: int, feet: np.ndarray, joints: np.ndarray) -> None:
        for f in (0, 1):
            if feet[f, IX_TRACK_FIXED] < 0.5:
                feet[f, SL_FOOT_POS][:2] += (0.005 * k, -0.01 * k)  # within fusion_swing_max_m of each lift-off

    np.testing.assert_array_equal(_drifting_fusion(0.0, frames, wander), _drifting_fusion(0.0, frames))
    assert np.abs(_drifting_fusion(0.5, frames, wander) - _drifting_fusion(0.5, frames)).max() > 0.05


def test_a_swing_after_an_untrusted_stance_measures_too() -> None:
    """The swing's start velocity is known after any zero-velocity stance; only its frame's offset is not, and the
    anchor takes that. With every stance untrusted (each re-anchors) the swings alone pull the root."""
    frames = _gait(300)

    def untrusted(k: int, feet: np.ndarray, joints: np.ndarray) -> None:
        feet[:, IX_TRACK_TRUSTED] = 0.0

    off, on = _drifting_fusion(0.0, frames, untrusted), _drifting_fusion(0.5, frames, untrusted)
    drift = np.array([0.1 * k / 30.0 for k in range(300)])
    np.testing.assert_allclose(off[:, 0], drift, atol=1e-9)  # nothing pulls: the regressor's own drift
    assert on[-1, 0] < 0.9 * drift[-1]  # measured 0.81 of it: each swing takes back half of its own drift


def test_a_non_finite_swing_position_measures_nothing() -> None:
    frames = _gait(300, odo_offset=((1.0, -2.0), (-3.0, 0.5)))

    def nan_swing(k: int, feet: np.ndarray, joints: np.ndarray) -> None:
        if k >= 100 and feet[0, IX_TRACK_FIXED] < 0.5:
            feet[0, SL_FOOT_POS][0] = np.nan

    errors = _drifting_fusion(0.5, frames, nan_swing)
    assert np.all(np.isfinite(errors))
    assert np.abs(errors[250:, 0]).max() < 0.1  # the stances still pull

    # a position held across a non-finite one has not moved: frames 0 and 2 of a swing held, 1 NaN, while the
    # pose's foot reaches on
    swing = [k for k in range(1, 300) if frames[k][2][0, IX_TRACK_FIXED] < 0.5 <= frames[k - 1][2][0, IX_TRACK_FIXED]]
    lift = swing[2]

    def held_around_nan(reach_m: float):
        def move(k: int, feet: np.ndarray, joints: np.ndarray) -> None:
            if lift <= k < lift + 3:
                feet[0, SL_FOOT_POS] = frames[lift - 1][2][0, SL_FOOT_POS]
                feet[0, SL_FOOT_POS][0] = np.nan if k == lift + 1 else feet[0, SL_FOOT_POS][0]
                joints[[JOINT_INDEX["LeftFoot"], JOINT_INDEX["LeftToeBase"]], 0] += reach_m

        return move

    a, b = _drifting_fusion(0.5, frames, held_around_nan(0.0)), _drifting_fusion(0.5, frames, held_around_nan(0.5))
    np.testing.assert_array_equal(a[: lift + 3], b[: lift + 3])


def test_a_swing_measures_only_while_its_foot_is_unloaded() -> None:
    """A foot loaded but not fixed (rolling off its toes, or landed and not yet at zero velocity, or sliding) is
    still dead-reckoned, but through the impacts and the roll its integral is least sure: those frames hold c_f at
    what the unloaded ones measured. Here the left foot's swing is loaded for its first and last 3 frames, and
    its odometry there is shifted: nothing changes; shifted while unloaded, the root moves."""
    frames = _gait(300, odo_offset=((1.0, -2.0), (-3.0, 0.5)))
    swing = [k for k in range(1, 300) if frames[k][2][0, IX_TRACK_FIXED] < 0.5 <= frames[k - 1][2][0, IX_TRACK_FIXED]]
    lift = swing[2]
    land = next(k for k in range(lift, 300) if frames[k][2][0, IX_TRACK_FIXED] >= 0.5)
    loaded = set(range(lift, lift + 3)) | set(range(land - 3, land))

    def run(shift_m: float, shifted: set) -> np.ndarray:
        def move(k: int, feet: np.ndarray, joints: np.ndarray) -> None:
            feet[0, IX_CONTACT] = 1.0 if k in loaded or feet[0, IX_TRACK_FIXED] >= 0.5 else 0.0
            if k in shifted:
                feet[0, SL_FOOT_POS][0] += shift_m

        return _drifting_fusion(0.5, frames, move)

    np.testing.assert_array_equal(run(0.0, loaded), run(0.2, loaded))
    unloaded = set(range(lift + 3, land - 3))
    assert np.abs(run(0.2, unloaded) - run(0.0, unloaded)).max() > 0.005


def test_a_swing_that_strays_past_its_limit_is_taken_back_whole() -> None:
    """A diverging swing integral (a dance foot sliding or turning in the air ran one away by metres on
    synth_v12) must not pull the root: past fusion_swing_max_m its foot reverts to its lift-off value, and
    nothing later in that swing counts, however far it runs. Without the limit the runaway pulls."""
    frames = _gait(300, odo_offset=((1.0, -2.0), (-3.0, 0.5)))
    swing = [k for k in range(1, 300) if frames[k][2][0, IX_TRACK_FIXED] < 0.5 <= frames[k - 1][2][0, IX_TRACK_FIXED]]
    lift = swing[2]  # the left foot's third lift-off: both feet measured by then
    assert all(frames[k][2][0, IX_TRACK_FIXED] < 0.5 for k in range(lift, lift + 8))

    def run(jump_m: float, max_m: float) -> np.ndarray:
        cfg = dataclasses.replace(CFG, fusion_speed_scale=False, fusion_swing_max_m=max_m)
        fusion, out = RootFusion(cfg, 30.0), []
        for k, (root, joints, feet) in enumerate(frames):
            feet = feet.copy()
            if lift + 3 <= k < lift + 8:  # from the swing's 4th frame its odometry runs away
                feet[0, SL_FOOT_POS][0] += jump_m * (k - lift - 2)
            out.append(fusion.update(root + [0.1 * k / 30.0, 0.0, 0.0], joints, feet)[:2])
        return np.array(out)

    limit = CFG.fusion_swing_max_m
    gated, clean = run(2.0 * limit, limit), run(0.0, limit)
    np.testing.assert_array_equal(gated, run(-3.0 * limit, limit))  # past the limit, where it runs says nothing
    np.testing.assert_array_equal(gated[: lift + 3], clean[: lift + 3])
    # what the rest of the swing would have measured of the drifting regressor is lost: under a centimetre here
    assert np.abs(gated - clean).max() < 0.01
    assert np.abs(run(2.0 * limit, 1e9) - clean).max() > 0.1  # without the limit the runaway drags the root


def _left_swing(frames: list, nth: int = 2) -> tuple[int, int]:
    """(lift, land): the left foot's nth lift-off frame and its next fixed frame."""
    fixed = [f[2][0, IX_TRACK_FIXED] >= 0.5 for f in frames]
    lift = [k for k in range(1, len(frames)) if fixed[k - 1] and not fixed[k]][nth]
    return lift, next(k for k in range(lift, len(frames)) if fixed[k])


def _run_fusion(frames: list, move, cfg: OdometryConfig | None = None) -> tuple[np.ndarray, RootFusion]:
    """(F, 2) fused root xy under a regressor drifting 10 cm/s forward (no speed scale unless ``cfg`` says), with
    ``move(k, feet)`` changing frame k's feet vectors first; and the fusion after the last frame."""
    fusion = RootFusion(cfg or dataclasses.replace(CFG, fusion_speed_scale=False), 30.0)
    out = []
    for k, (root, joints, feet) in enumerate(frames):
        feet = feet.copy()
        move(k, feet)
        out.append(fusion.update(root + [0.1 * k / 30.0, 0.0, 0.0], joints, feet)[:2])
    return np.array(out), fusion


def test_a_creeping_runaway_is_taken_back_and_the_next_swing_measures_again() -> None:
    """A runaway that creeps past the limit (0.3 m a frame) was measured on its way: the revert takes that back.
    Coming back inside the limit later in the same swing it still counts for nothing, and the foot's next swing
    measures again."""
    frames = _gait(300, odo_offset=((1.0, -2.0), (-3.0, 0.5)))
    lift, land = _left_swing(frames)
    assert land - lift >= 12

    def creep(back: bool):
        def move(k: int, feet: np.ndarray) -> None:
            n = k - lift - 2
            if 1 <= n <= 5:  # 0.3, 0.6, ... 1.5 m: past the limit at the 4th
                feet[0, SL_FOOT_POS][0] += 0.3 * n
            elif back and 6 <= n and k < land:  # then back to 5 cm off for the rest of the swing
                feet[0, SL_FOOT_POS][0] += 0.05

        return move

    clean, _ = _run_fusion(frames, lambda k, feet: None)
    gated, _ = _run_fusion(frames, creep(False))
    returned, _ = _run_fusion(frames, creep(True))
    ungated, _ = _run_fusion(frames, creep(False), dataclasses.replace(CFG, fusion_speed_scale=False, fusion_swing_max_m=1e9))
    np.testing.assert_array_equal(gated, returned)  # back inside the limit: still nothing
    assert np.abs(ungated - clean).max() > 0.1
    # the revert sets the foot back: from the limit's frame the gated root moves back toward the clean one
    k_limit = lift + 2 + 4
    assert np.abs(gated[k_limit + 5] - clean[k_limit + 5]).max() < np.abs(gated[k_limit - 1] - clean[k_limit - 1]).max()
    assert np.abs(gated - clean)[land + 60 :].max() < 0.01
    # the next swing of that foot measures: a shift there moves the root
    lift2, land2 = _left_swing(frames, 3)

    def shift_next(k: int, feet: np.ndarray) -> None:
        creep(False)(k, feet)
        if lift2 + 3 <= k < land2:
            feet[0, SL_FOOT_POS][0] += 0.2

    shifted, _ = _run_fusion(frames, shift_next)
    assert np.abs(shifted[lift2:land2] - gated[lift2:land2]).max() > 0.005


def test_a_swing_frame_of_another_epoch_measures_nothing() -> None:
    """The odometry's epoch changed mid-swing (its frame re-based): the swing's positions no longer share the
    anchor's frame."""
    frames = _gait(300, odo_offset=((1.0, -2.0), (-3.0, 0.5)))
    lift, land = _left_swing(frames)

    def rebased(shift_m: float):
        def move(k: int, feet: np.ndarray) -> None:
            if lift + 3 <= k < land:
                feet[0, IX_TRACK_EPOCH] += 1.0
                feet[0, SL_FOOT_POS][0] += shift_m * (k - lift - 2)

        return move

    np.testing.assert_array_equal(_run_fusion(frames, rebased(0.0))[0][:land], _run_fusion(frames, rebased(0.05))[0][:land])


def test_non_numbers_in_a_feet_vector_measure_nothing_and_split_no_stance() -> None:
    """A position that is not a number on a stance frame skips that frame: the stance goes on (no extra stride of
    the speed scale). A fixed or contact flag that is not a number reads as the safe side (not fixed, loaded), an
    epoch that is not a number as unknown: nothing is measured, nothing crashes."""
    frames = _gait(300, odo_offset=((1.0, -2.0), (-3.0, 0.5)))
    fixed = [f[2][0, IX_TRACK_FIXED] >= 0.5 for f in frames]
    mid = next(k for k in range(120, 300) if all(fixed[k - 6 : k + 7]))
    scaled = dataclasses.replace(CFG, fusion_speed_scale=True)

    def scales(move) -> list:
        fusion, out = RootFusion(scaled, 30.0), []
        for k, (root, joints, feet) in enumerate(frames):
            feet = feet.copy()
            move(k, feet)
            fused = fusion.update(root * [0.9, 0.9, 1.0], joints, feet)  # a regressor 10 % slow
            assert np.all(np.isfinite(fused))
            out.append(fusion.speed_scale)
        return out

    def nan_at(ix):
        def move(k: int, feet: np.ndarray) -> None:
            if k == mid:
                feet[0, ix] = np.nan

        return move

    clean = scales(lambda k, feet: None)
    assert clean[-1] > 1.05  # strides were measured
    assert scales(nan_at(SL_FOOT_POS.start)) == clean  # the same strides, at the same frames
    lift, land = _left_swing(frames)
    clean_root, _ = _run_fusion(frames, lambda k, feet: None)
    for ix in (IX_TRACK_FIXED, IX_CONTACT, IX_TRACK_EPOCH):

        def in_swing(k: int, feet: np.ndarray, ix=ix) -> None:
            if lift + 3 <= k < land:
                feet[0, ix] = np.nan

        root, _ = _run_fusion(frames, in_swing)
        assert np.all(np.isfinite(root))
        if ix == IX_TRACK_FIXED:  # read as not fixed: the swing it is
            np.testing.assert_array_equal(root, clean_root)
    # a NaN contact flag on swing frames: loaded, so a shifted position there changes nothing
    def nan_contact(shift_m: float):
        def move(k: int, feet: np.ndarray) -> None:
            if lift + 3 <= k < land:
                feet[0, IX_CONTACT] = np.nan
                feet[0, SL_FOOT_POS][0] += shift_m

        return move

    np.testing.assert_array_equal(_run_fusion(frames, nan_contact(0.0))[0], _run_fusion(frames, nan_contact(0.2))[0])


def test_no_swing_is_measured_after_a_frame_without_a_pose_before_its_foots_next_fixed_frame() -> None:
    """A frame with a non-finite pose skips the feet: the swing's frame count and lift-off value are not known
    across it, so the rest of that swing waits for the foot's next stance."""
    frames = _gait(300, odo_offset=((1.0, -2.0), (-3.0, 0.5)))
    assert frames[150][2][0, IX_TRACK_FIXED] < 0.5  # the left foot swings at frame 150

    def run(shift_m: float) -> np.ndarray:
        fusion, out = RootFusion(dataclasses.replace(CFG, fusion_speed_scale=False), 30.0), []
        for k, (root, joints, feet) in enumerate(frames):
            feet, joints = feet.copy(), joints.copy()
            if k == 150:
                joints[0, 0] = np.nan
            if 150 < k and not any(f[2][0, IX_TRACK_FIXED] >= 0.5 for f in frames[150 : k + 1]):
                feet[0, SL_FOOT_POS][0] += shift_m * (k - 149)
            out.append(fusion.update(root, joints, feet)[:2])
        return np.array(out)

    np.testing.assert_array_equal(run(0.0), run(0.05))


def test_no_swing_is_measured_after_a_restart_before_its_foots_next_fixed_frame() -> None:
    """Frames were skipped: how long the foot has swung is not known, so its positions wait for its next stance."""
    frames = _gait(300, odo_offset=((1.0, -2.0), (-3.0, 0.5)))

    def run(shift_m: float) -> np.ndarray:
        fusion, out = RootFusion(dataclasses.replace(CFG, fusion_speed_scale=False), 30.0), []
        for k, (root, joints, feet) in enumerate(frames):
            feet = feet.copy()
            if k == 150:
                fusion.restart()
            after = 150 <= k and not any(f[2][0, IX_TRACK_FIXED] >= 0.5 for f in frames[150 : k + 1])
            if after:
                feet[0, SL_FOOT_POS][0] += shift_m * (k - 149)  # the left foot's swing after the restart
            out.append(fusion.update(root, joints, feet)[:2])
        return np.array(out)

    assert frames[150][2][0, IX_TRACK_FIXED] < 0.5  # the restart comes while the left foot swings
    np.testing.assert_array_equal(run(0.0), run(0.05))


def test_speed_scale_learns_a_regressor_that_reads_slow() -> None:
    """A regressor 10 % slow: each stride measures it, the scale goes to 1 / 0.9, and the root no longer falls
    behind between stances as it does with the first-order pull alone. (What it lost before the first foot's
    anchor, ~5 cm, no odometry can give back: the odometry only knows where the feet went since.)"""
    errors, scales = _run_scaled(CFG, 0.9)
    assert scales[-1] == pytest.approx(1 / 0.9, rel=0.01)
    plain, _ = _run_scaled(dataclasses.replace(CFG, fusion_speed_scale=False), 0.9)
    # 0.3 mm vs 9.7 mm of sawtooth (19 mm without the swing's measurement); at most 4.7 vs 9.1 cm behind
    assert np.ptp(errors[300:]) < 0.002 < 0.25 * np.ptp(plain[300:])
    assert errors[300:].max() < 0.05 < 0.6 * plain[300:].max()


def test_speed_scale_measures_no_stride_across_frames_that_were_never_emitted() -> None:
    """2 s of frames skipped (the worker dropped windows past the history): the regressor's root missed their
    steps while the feet walked on. The root catches up through c; a stride spanning the skip is no speed bias
    (it pinned the scale at its 1.25 limit and put the root 14 cm off for seconds after)."""
    frames = _gait(450, odo_offset=((1.0, -2.0), (-3.0, 0.5)))
    skip = range(200, 260)
    lost = frames[skip.stop][0][:2] - frames[skip.start][0][:2]
    fusion, errors, scales = RootFusion(CFG, 30.0), [], []
    for k, (root, joints, feet) in enumerate(frames):
        if k in skip:
            continue
        if k == skip.stop:
            fusion.restart()
        regressor = root - [*(lost if k >= skip.stop else (0.0, 0.0)), 0.0]
        errors.append(float(np.linalg.norm(fusion.update(regressor, joints, feet)[:2] - root[:2])))
        scales.append(fusion.speed_scale)
    assert max(scales) == pytest.approx(1.0, abs=0.01)
    assert max(errors[-120:]) < 0.01


def test_speed_scale_is_not_fooled_by_a_pose_that_under_reaches() -> None:
    """A pose whose feet reach 80 % as far from the root as they do: measured stance to stance at the same event
    of the gait the reach error cancels (over the swing alone it would read the root ~30 % fast)."""
    _, scales = _run_scaled(CFG, 1.0, reach=0.8)
    assert scales[-1] == pytest.approx(1.0, abs=0.01)


def test_speed_scale_stays_in_its_range_and_off_means_one() -> None:
    _, scales = _run_scaled(CFG, 0.5)
    assert scales.max() == pytest.approx(CFG.fusion_scale_max)
    # off: the estimate still runs (readable), but the root is not scaled: the errors of a scale held at 1
    errors_off, _ = _run_scaled(dataclasses.replace(CFG, fusion_speed_scale=False), 0.5)
    errors_plain, _ = _run_scaled(dataclasses.replace(CFG, fusion_speed_scale=False, fusion_scale_max=1.0), 0.5)
    np.testing.assert_allclose(errors_off, errors_plain)



def test_fusion_places_the_imu_on_the_turning_foot_between_ankle_and_toe() -> None:
    """The odometry tracks the insole IMU, imu_ankle_to_toe (0.4) of the way from the ankle to the toe base. A
    foot that turns 90 deg about its ankle in the air moves its IMU by 8.5 cm while the body stays: the root must
    stay too (read at the ankle alone, that IMU move pulled the root along)."""
    fusion = RootFusion(dataclasses.replace(CFG, fusion_tau_s=0.1), 30.0)  # a fast pull: an error would show
    root = np.array([0.0, 0.0, 0.9])
    ankle = np.array([0.1, 0.1])
    out = []
    for k in range(60):  # stance at 0 deg (0-14), swing turning to 90 deg (15-29), stance at 90 deg (30-59)
        heading = math.radians(90.0) * min(max(k - 15, 0), 15) / 15
        toe_dir = np.array([math.cos(heading), math.sin(heading)])
        joints = np.zeros((22, 3))
        joints[JOINT_INDEX["LeftFoot"], :2] = ankle
        joints[JOINT_INDEX["LeftToeBase"], :2] = ankle + 0.15 * toe_dir
        joints[JOINT_INDEX["RightFoot"], :2] = joints[JOINT_INDEX["RightToeBase"], :2] = (-0.1, -0.1)
        feet = np.zeros((2, FOOT_VECTOR_SIZE), np.float32)
        feet[0, SL_FOOT_POS][:2] = root[:2] + ankle + 0.06 * toe_dir  # the IMU, exact (0.4 x 0.15 m ahead)
        standing = not 15 <= k < 30
        feet[0, IX_TRACK_FIXED] = standing
        feet[0, IX_TRACK_TRUSTED] = standing and k > 0  # the first frame anchors
        out.append(fusion.update(root, joints, feet))
    assert np.abs(np.array(out)[:, :2]).max() < 1e-6


def test_speed_scale_measures_no_shuffle() -> None:
    """Regressor strides under 0.2 m (shuffling, turning on the spot) say nothing of its speed: a regressor at
    half speed whose strides are 0.165 m leaves the scale at 1 (at a walk's 0.66 m it pins the 1.25 limit)."""
    for speed, scale in ((0.3, 1.0), (1.2, CFG.fusion_scale_max)):
        fusion = RootFusion(CFG, 30.0)
        for root, joints, feet in _gait(450, speed=speed, odo_offset=((1.0, -2.0), (-3.0, 0.5))):
            fusion.update(np.array([0.5 * root[0], root[1], root[2]]), joints, feet)
        assert fusion.speed_scale == pytest.approx(scale, abs=1e-9), speed


def test_speed_scale_forgets_a_bias_the_regressor_no_longer_has() -> None:
    """15 s of a regressor 10 % slow, then 15 s of an exact one: the scale follows it back to 1 (strides weigh
    0.8 less at each later one; measured 1.0002 at the end, 1.05 with no forgetting)."""
    fusion, scales = RootFusion(CFG, 30.0), []
    frames = _gait(900, odo_offset=((1.0, -2.0), (-3.0, 0.5)))
    regressor = frames[0][0].copy()
    for k, (root, joints, feet) in enumerate(frames):
        if k:
            regressor = regressor + (root - frames[k - 1][0]) * [0.9 if k < 450 else 1.0, 1.0, 1.0]
        fusion.update(regressor, joints, feet)
        scales.append(fusion.speed_scale)
    assert scales[449] == pytest.approx(1 / 0.9, rel=0.01)
    assert scales[-1] == pytest.approx(1.0, abs=0.005)

# ---- real data -----------------------------------------------------------------------------------------------


def test_gaitmap_strides_at_100hz_match_the_mocap_reference(shared_dir: Path) -> None:
    """Real foot IMUs (gaitmap, resampled to the OpenGo's 100 Hz): the walk's distance within 3 %, strides
    within 7 % on average (measured: -0.9 % and 4.6 %, docs/odometry.md)."""
    from edge.odometry_report import gaitmap_strides, stride_figures

    folder = shared_dir / "data" / "insole" / "gaitmap"
    if not (folder / "position_sample.csv").is_file():
        pytest.skip(f"no gaitmap example under {folder}")
    fig = stride_figures(gaitmap_strides(folder, 100.0, CFG), "hz100")
    assert fig["hz100_strides"] >= 50
    assert abs(fig["hz100_distance_err_pct"]) < 3.0
    assert fig["hz100_abs_err_pct"] < 7.0


def test_gaitmap_whole_walk_ends_near_the_mocap(shared_dir: Path) -> None:
    """2 x 20 m with a turn, aligned at the first stride only: each foot's end within 3 % of the path, the mean
    of both feet's end errors within 2 %, at the native rate and at 100 Hz (measured 0.8 / 2.3 / 1.5 % and
    0.7 / 2.7 / 1.4 %, left / right / both: heading, docs/odometry.md)."""
    from edge.odometry_report import GAITMAP_RATE_HZ, gaitmap_walk

    folder = shared_dir / "data" / "insole" / "gaitmap"
    if not (folder / "position_sample.csv").is_file():
        pytest.skip(f"no gaitmap example under {folder}")
    for rate in (GAITMAP_RATE_HZ, 100.0):
        walks = gaitmap_walk(folder, rate, CFG)
        for name, walk in walks.items():
            assert walk.path_m > 35.0
            assert 100 * walk.end_error_m / walk.path_m < 3.0, (rate, name, walk.end_error_m)
        both = np.linalg.norm(np.mean([w.end_error_xy_m for w in walks.values()], axis=0))
        assert 100 * both / walks["left"].path_m < 2.0, (rate, both)


def test_decimation_to_100hz_is_the_exact_mean_over_each_period() -> None:
    """gaitmap's 204.8 Hz -> 100 Hz: each output is the signal's mean over its 10 ms period (a 7 Hz sine against
    its analytic mean). Averaging the 2 or 3 samples that fall in a period errs by up to 10 % of the amplitude
    here, and drifted the integrated heading of the real walk by about 6 deg."""
    from edge.odometry_report import GAITMAP_RATE_HZ, decimate

    f_hz, t = 7.0, np.arange(2048) / GAITMAP_RATE_HZ
    out = decimate(np.stack([np.sin(2 * np.pi * f_hz * t)] * 2, axis=1), 100.0)[1:, 0]  # the first period is half
    lo, hi = np.arange(1, len(out) + 1) / 100.0 - 0.005, np.arange(1, len(out) + 1) / 100.0 + 0.005
    exact = (np.cos(2 * np.pi * f_hz * lo) - np.cos(2 * np.pi * f_hz * hi)) / (2 * np.pi * f_hz * 0.01)
    assert np.max(np.abs(out - exact)) < 0.01


def test_moticon_walks_both_feet_travel_the_same_distance(moticon_exports: list[Path]) -> None:
    """Real OpenGo walks through the runtime pipeline: both feet's odometry agree within 3 % on the distance
    (measured 0.5-1.8 % since the standing calibration sets each gyro's bias; 0.3-5.8 % before, when the
    right foot's 2.5 deg/s yaw offset was half learned by the first step), with most strides trusted and
    stride lengths of a walk (0.8-2.0 m)."""
    from edge.odometry_report import moticon_walk

    for path in moticon_exports:
        w = moticon_walk(path)
        assert abs(w["left_right_distance_diff_pct"]) < 3.0, (path.name, w)
        for side in ("left", "right"):
            assert w[f"{side}_strides"] >= 5, (path.name, w)
            assert 0.8 < w[f"{side}_stride_m"] < 2.0, (path.name, w)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.05, 0.5), st.lists(st.floats(-16.0, 16.0), min_size=3, max_size=3),
                          st.booleans(), st.booleans(), st.booleans(), st.one_of(st.none(), st.floats(0.0, 50.0))),
                min_size=1, max_size=300))  # fmt: skip
def test_integrator_stays_finite_and_bounded_on_any_input(rows: list) -> None:
    """Any sample stream (time steps back, gaps, +-16 g, flickering flags and contacts, invalid samples): the position stays
    finite and within what max_swing_s of the wildest acceleration could cover."""
    integ = FootIntegrator(CFG)
    t = 0.0
    for dt, acc, stance, still, valid, quietness in rows:
        t += dt
        tr = integ.update(t, np.array(acc), stance, still, valid, quietness)
        assert np.all(np.isfinite(tr.position_m))
    bound = 0.5 * 16 * G * CFG.max_swing_s**2 * len(rows)
    assert np.all(np.abs(tr.position_m) <= bound)


def test_odometry_config_rejects_nonsense() -> None:
    from edge.errors import ConfigError

    for key, value in (("stance_acc_g", 0.0), ("still_settle_s", -1.0), ("fusion_tau_s", 0.0), ("imu_ankle_to_toe", 2.0),
                       ("contact_gyro_dps", 0.0), ("contact_min_s", -0.1), ("fix_hold_s", 0.0),
                       ("fusion_swing_weight", 1.5), ("fusion_swing_max_m", 0.0)):  # fmt: skip
        with pytest.raises(ConfigError, match=f"odometry.{key}"):
            dataclasses.replace(CFG, **{key: value})
