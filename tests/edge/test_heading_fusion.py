"""Pelvis-IMU heading fusion (edge/heading_fusion.py) on the simulated 10-minute walk and on unit cases.

Acceptance (issue 6, item 2): heading fusion cuts root yaw drift on a simulated 10-min walk with a gyro bias
by >= 50 % vs insoles alone. The simulation (tests/edge/heading_sim.py, runnable: ``python -m
tests.edge.heading_sim``) feeds a FakeBno055 through the real driver and poller; its docstring states the
error model and its basis.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from edge.heading_fusion import HeadingFusion, HeadingFusionResult, HeadingState, wrap_rad
from edge.i2c.bno055 import PelvisImuReading
from edge.i2c.devices import I2cConfig
from edge.pose import PoseFrame
from tests.edge import heading_sim as sim

DT = 1.0 / sim.RATE_HZ
MAX_STEP_M = 3.0 * DT  # 3 m/s: no walking step covers more per 30 Hz frame


@pytest.fixture(scope="module")
def nominal() -> sim.SimRun:
    return sim.simulate(bias_deg_s=0.05)


def _steps(frames: list[PoseFrame]) -> np.ndarray:
    root = np.array([f.joints_m[0, :2] for f in frames], dtype=np.float64)
    return np.asarray(np.linalg.norm(np.diff(root, axis=0), axis=1))


def _correction_deg(run: sim.SimRun) -> np.ndarray:
    """Per frame: output heading - input heading, deg (what the fusion added)."""
    pairs = zip(run.fused, run.insole, strict=True)
    return np.degrees([wrap_rad(f.root_yaw_rad - g.root_yaw_rad) for f, g in pairs])


def test_fusion_cuts_10_min_yaw_drift_by_more_than_half(nominal: sim.SimRun) -> None:
    ins, fus = sim.metrics(nominal.insole, nominal.truth), sim.metrics(nominal.fused, nominal.truth)
    assert nominal.truth.t_s[-1] >= 599.0 and len(nominal.fused) == len(nominal.insole) == 18000
    assert ins.final_yaw_err_deg > 20.0  # the simulated drift is real: 0.05 deg/s * 600 s + 1 % of the turns
    assert fus.final_yaw_err_deg <= 0.5 * ins.final_yaw_err_deg
    assert fus.rms_drift_deg <= 0.5 * ins.rms_drift_deg
    assert fus.rms_yaw_err_deg <= 0.5 * ins.rms_yaw_err_deg
    assert fus.final_pos_err_m <= 0.5 * ins.final_pos_err_m
    # Measured on this seed: final 3.1 vs 36.2 deg, RMS 2.9 vs 18.5 deg, end position 5.1 vs 35.7 m.
    assert fus.final_yaw_err_deg < 6.0 and fus.rms_yaw_err_deg < 4.5 and fus.final_pos_err_m < 10.0
    assert nominal.statuses[-1].state is HeadingState.TRACKING


@pytest.mark.slow
@pytest.mark.parametrize("bias_deg_s", [0.02, 0.1])
def test_fusion_cuts_drift_for_small_and_large_bias(bias_deg_s: float) -> None:
    run = sim.simulate(bias_deg_s=bias_deg_s, seed=3)
    ins, fus = sim.metrics(run.insole, run.truth), sim.metrics(run.fused, run.truth)
    assert fus.final_yaw_err_deg <= 0.5 * ins.final_yaw_err_deg
    # Frame-by-frame RMS also holds the pose model's own 2 deg hip noise, which no heading source removes: at
    # 0.02 deg/s that floor is close to half the insole error, so the bar is on the drift (10 s mean) here.
    assert fus.rms_drift_deg <= 0.5 * ins.rms_drift_deg


def test_imu_bus_errors_were_counted_and_retried(nominal: sim.SimRun) -> None:
    (stats,) = nominal.poller.stats()
    assert stats.errors > 50 and stats.reads > 29000 and stats.healthy  # 0.5 % of ~30000 reads failed
    assert nominal.fusion.frames_without_imu < 0.01 * len(nominal.fused)  # ... and hardly cost a frame


def test_trajectory_stays_continuous_and_keeps_step_lengths(nominal: sim.SimRun) -> None:
    ins, fus = _steps(nominal.insole), _steps(nominal.fused)
    assert fus.max() <= MAX_STEP_M
    np.testing.assert_allclose(fus, ins, atol=2e-4)  # rotating increments preserves every step's length
    z_in = np.array([f.joints_m[:, 2] for f in nominal.insole])
    np.testing.assert_allclose(np.array([f.joints_m[:, 2] for f in nominal.fused]), z_in, atol=1e-5)
    limbs_in = np.array([np.linalg.norm(f.joints_m - f.joints_m[0], axis=1) for f in nominal.insole[::97]])
    limbs_out = np.array([np.linalg.norm(f.joints_m - f.joints_m[0], axis=1) for f in nominal.fused[::97]])
    # A rigid rotation about the root (float32 positions 50 m from the origin: 5e-5 m).
    np.testing.assert_allclose(limbs_out, limbs_in, atol=5e-5)


def _gait_band_std_deg(corr_deg: np.ndarray) -> float:
    """Std of what a 3 s moving mean removes (anything at gait rate, ~0.9 Hz stride), deg."""
    smooth = np.convolve(corr_deg, np.ones(90) / 90, mode="same")
    return float(np.std((corr_deg - smooth)[90:-90]))


def test_heading_correction_has_no_gait_wobble(nominal: sim.SimRun) -> None:
    corr = _correction_deg(nominal)
    assert np.abs(np.diff(corr)).max() < 0.04  # deg per frame: 30 deg clamp * dt / tau = 0.033
    # IMU swing minus hip-line swing: +-11 deg (std 7.8) at the stride rate; first order at tau = 30 s leaves
    # 11 / (2 pi 0.9 Hz 30 s) = 0.065 deg amplitude (measured std 0.043 deg): > 150x attenuated.
    assert _gait_band_std_deg(corr) < 0.06


def test_noisy_imu_does_not_inject_hip_swing() -> None:
    imu = sim.ImuModel(noise_deg=3.0, swing_deg=15.0, swing_phase_deg=120.0)
    run = sim.simulate(bias_deg_s=0.05, duration_s=120.0, imu=imu, seed=5)
    corr = _correction_deg(run)
    # IMU-vs-hip difference: +-20 deg swing (std 14 deg) + 3 deg white noise; output: measured std 0.08 deg.
    assert _gait_band_std_deg(corr) < 0.12
    assert np.abs(np.diff(corr)).max() < 0.04


def test_imu_going_stale_mid_walk_holds_flags_and_recovers() -> None:
    imu = sim.ImuModel(dropout_s=(120.0, 150.0))
    run = sim.simulate(bias_deg_s=0.05, duration_s=300.0, imu=imu, seed=7)
    t = np.array(run.hop_times_s)
    during = [s for s, ti in zip(run.statuses, t, strict=True) if 121.0 <= ti <= 150.0]
    assert during and all(s.state is HeadingState.STALE and s.stale for s in during)
    assert all(s.frames_without_imu == sim.HOP for s in during)
    assert len({s.correction_rad for s in during}) == 1  # frozen: the poses pass through a constant rotation
    assert run.statuses[-1].state is HeadingState.TRACKING
    (stats,) = run.poller.stats()
    assert stats.errors >= 3 and stats.inits >= 2 and stats.healthy  # unplugged -> counted -> re-initialised
    assert _steps(run.fused).max() <= MAX_STEP_M
    assert np.abs(np.diff(_correction_deg(run))).max() < 0.04  # no jump when the IMU comes back
    ins, fus = sim.metrics(run.insole, run.truth), sim.metrics(run.fused, run.truth)
    assert fus.final_yaw_err_deg <= 0.5 * ins.final_yaw_err_deg


# ------------------------------------------------------------------------------------------------ unit cases


def _circle_frames(n: int, yaw_rate_deg_s: float, drift_deg_s: float) -> tuple[list[PoseFrame], np.ndarray]:
    """Walking a circle (yaw crosses +-180 deg repeatedly) seen in a world frame drifting at drift_deg_s."""
    t = np.arange(n) * DT
    heading = np.radians(yaw_rate_deg_s) * t
    drift = np.radians(drift_deg_s) * t
    speed = np.full(n, 1.2)
    phase = 2 * np.pi * 0.9 * t
    step = np.stack([np.cos(heading + drift), np.sin(heading + drift)], axis=1) * 1.2 * DT
    root = np.zeros((n, 3))
    root[:, :2] = np.cumsum(step, axis=0)
    root[:, 2] = 0.95
    joints = sim.skeleton(root, heading + drift, heading + drift, phase, speed)
    frames = [PoseFrame(i, float(t[i]), joints[i].astype(np.float32), np.zeros(3, np.float32),
                        np.array([True, False])) for i in range(n)]  # fmt: skip
    return frames, heading


def _reading(t_s: float, heading_rad: float, epoch: int = 1, calib_sys: int = 3) -> PelvisImuReading:
    h = wrap_rad(heading_rad)
    quat = np.array([math.cos(h / 2), 0.0, 0.0, math.sin(h / 2)])
    return PelvisImuReading(t_s, quat, h, np.zeros(3), calib_sys, 3, 3, 3, epoch)


def _run(
    fusion: HeadingFusion,
    frames: list[PoseFrame],
    imu_heading: np.ndarray,
    epoch_from: int | None = None,
    host_offset_s: float = 50.0,
) -> list[HeadingFusionResult]:
    """Hop by hop, one IMU reading per frame (at the frame's read time), no lag."""
    results = []
    for start in range(0, len(frames), sim.HOP):
        hop = frames[start : start + sim.HOP]
        readings = [_reading(f.t_s + host_offset_s, float(imu_heading[start + k]),
                             epoch=2 if epoch_from is not None and start + k >= epoch_from else 1)
                    for k, f in enumerate(hop)]  # fmt: skip
        results.append(fusion.update(hop, readings, now_s=hop[-1].t_s + host_offset_s,
                                     frame_read_s=[f.t_s + host_offset_s for f in hop]))  # fmt: skip
    return results


def test_wrap_rad() -> None:
    assert wrap_rad(math.pi) == pytest.approx(-math.pi)
    assert wrap_rad(3 * math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
    assert wrap_rad(-0.2) == pytest.approx(-0.2)


def test_wrap_around_180_deg_is_continuous() -> None:
    frames, heading = _circle_frames(1800, yaw_rate_deg_s=40.0, drift_deg_s=0.5)  # 60 s: 6.7 full circles
    fusion = HeadingFusion(I2cConfig(heading_tau_s=3.0))
    results = _run(fusion, frames, heading + math.radians(179.5))  # mount offset right at the wrap
    out = [f for r in results for f in r.frames]
    corr = np.degrees([wrap_rad(f.root_yaw_rad - g.root_yaw_rad) for f, g in zip(out, frames, strict=True)])
    assert np.abs(np.diff(corr)).max() < 1.0  # never a 360 deg flip
    err_end = math.degrees(wrap_rad(out[-1].root_yaw_rad - heading[-1]))
    assert abs(err_end) < 3.0  # drift was 30 deg; lag 0.5 deg/s * 3 s = 1.5 deg
    np.testing.assert_allclose(_steps(out), _steps(frames), atol=1e-5)


def test_capture_averages_across_the_wrap() -> None:
    frames, heading = _circle_frames(90, yaw_rate_deg_s=0.0, drift_deg_s=0.0)
    jitter = np.where(np.arange(90) % 2 == 0, 1.0, -1.0) * math.radians(1.0)
    fusion = HeadingFusion(I2cConfig())
    results = _run(fusion, frames, heading + math.pi + jitter)  # d alternates 179 / -179 deg
    assert results[-1].status.state is HeadingState.TRACKING
    assert results[-1].status.offset_rad is not None
    assert abs(wrap_rad(results[-1].status.offset_rad - math.pi)) < math.radians(0.5)  # not 0
    assert abs(results[-1].status.correction_rad) < math.radians(0.5)


def test_absent_imu_passes_frames_through_unchanged() -> None:
    frames, _ = _circle_frames(30, yaw_rate_deg_s=10.0, drift_deg_s=0.0)
    fusion = HeadingFusion(I2cConfig())
    result = fusion.update(frames, [], now_s=100.0)
    assert all(a is b for a, b in zip(result.frames, frames, strict=True))
    assert result.status.state is HeadingState.ABSENT and result.status.stale
    assert result.status.imu_age_s is None and result.status.frames_without_imu == 30


def test_large_imu_jump_moves_heading_slowly_without_position_jump() -> None:
    frames, heading = _circle_frames(900, yaw_rate_deg_s=0.0, drift_deg_s=0.0)
    imu = heading.copy()
    imu[300:] += math.radians(90.0)  # e.g. a magnet taped to the belt
    fusion = HeadingFusion(I2cConfig(heading_tau_s=10.0, heading_max_step_deg=30.0))
    out = [f for r in _run(fusion, frames, imu) for f in r.frames]
    corr = np.degrees([wrap_rad(f.root_yaw_rad - g.root_yaw_rad) for f, g in zip(out, frames, strict=True)])
    assert np.abs(np.diff(corr)).max() <= 30.0 * DT / 10.0 + 1e-3  # clamp: 0.1 deg per frame at most
    np.testing.assert_allclose(_steps(out), _steps(frames), atol=1e-5)


def test_one_unusable_pose_passes_through_and_leaves_the_rest_finite() -> None:
    frames, heading = _circle_frames(600, yaw_rate_deg_s=10.0, drift_deg_s=1.0)
    bad = frames[400].joints_m.copy()
    bad[:] = np.nan
    frames[400] = dataclasses.replace(frames[400], joints_m=bad)
    out = [f for r in _run(HeadingFusion(I2cConfig()), frames, heading) for f in r.frames]
    finite = [bool(np.isfinite(f.joints_m).all()) for f in out]
    assert finite.count(False) == 1 and not finite[400]  # that pose only, not every pose after it


def test_new_epoch_in_imu_mode_recaptures_keeping_the_correction() -> None:
    frames, heading = _circle_frames(1200, yaw_rate_deg_s=0.0, drift_deg_s=1.0)
    imu = heading.copy()
    imu[600:] += math.radians(70.0)  # chip re-initialised: IMU mode restarts its heading elsewhere
    fusion = HeadingFusion(I2cConfig(pelvis_mode="imu", heading_tau_s=5.0))
    results = _run(fusion, frames, imu, epoch_from=600)
    corr = np.array([r.status.correction_rad for r in results])
    assert np.degrees(np.abs(np.diff(corr))).max() < 1.0
    assert fusion.captures == 2
    assert results[-1].status.state is HeadingState.TRACKING


def test_new_epoch_in_ndof_mode_keeps_the_reference() -> None:
    frames, heading = _circle_frames(600, yaw_rate_deg_s=0.0, drift_deg_s=0.0)
    fusion = HeadingFusion(I2cConfig(pelvis_mode="ndof"))
    _run(fusion, frames, heading + 0.3, epoch_from=300)
    assert fusion.captures == 1


def test_calibrate_zeroes_the_correction_and_recaptures() -> None:
    frames, heading = _circle_frames(600, yaw_rate_deg_s=0.0, drift_deg_s=2.0)
    fusion = HeadingFusion(I2cConfig(heading_tau_s=2.0))
    results = _run(fusion, frames, heading)
    assert abs(results[-1].status.correction_rad) > math.radians(5.0)
    fusion.calibrate()
    assert fusion.correction_rad == 0.0
    more = [dataclasses.replace(f, index=f.index + 600, t_s=f.t_s + 20.0) for f in frames[:30]]
    result = fusion.update(more, [_reading(f.t_s + 50.0, 0.0) for f in more], now_s=more[-1].t_s + 50.0,
                           frame_read_s=[f.t_s + 50.0 for f in more])  # fmt: skip
    assert result.status.state is HeadingState.CAPTURING and result.status.correction_rad == 0.0


def test_readings_below_min_calibration_are_ignored() -> None:
    frames, _ = _circle_frames(30, yaw_rate_deg_s=0.0, drift_deg_s=0.0)
    fusion = HeadingFusion(I2cConfig(heading_min_calib_sys=2))
    readings = [_reading(f.t_s, 0.0, calib_sys=1) for f in frames]
    result = fusion.update(frames, readings, now_s=frames[-1].t_s)
    assert fusion.readings_rejected == 30 and result.status.state is HeadingState.ABSENT


def test_frame_read_times_must_match_frames() -> None:
    frames, _ = _circle_frames(5, yaw_rate_deg_s=0.0, drift_deg_s=0.0)
    with pytest.raises(ValueError, match="5 frames"):
        HeadingFusion(I2cConfig()).update(frames, [], now_s=0.0, frame_read_s=[0.0])


def test_new_epoch_during_the_capture_in_imu_mode_restarts_the_capture() -> None:
    """A re-init in the capture window must not average two heading references into the mount offset."""
    frames, heading = _circle_frames(900, yaw_rate_deg_s=0.0, drift_deg_s=0.0)
    imu = heading + 0.5
    imu[30:] = heading[30:] - 1.0  # re-initialised 1 s into the 2 s capture: IMU mode restarts its heading
    fusion = HeadingFusion(I2cConfig(pelvis_mode="imu", heading_tau_s=5.0))
    results = _run(fusion, frames, imu, epoch_from=30)
    assert fusion.captures == 1 and results[-1].status.state is HeadingState.TRACKING
    corr = np.degrees([abs(r.status.correction_rad) for r in results])
    assert corr.max() < 0.1  # no drift was simulated: nothing to correct
