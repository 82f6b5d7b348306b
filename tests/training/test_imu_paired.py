"""The kinematics -> IMU chain against paired real data (gaitmap): frames, lever-arm fit, figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from s2m.imu_paired import (
    GAITMAP_RELPATH,
    SWEEP_WINDOWS,
    cycle_waveforms,
    evaluate_paired,
    fit_lever_arm,
    marker_body_frames,
    paired_feet,
)
from s2m.synth_imu import ImuParams, imu_at_point
from s2m.synth_kinematics import angular_rate_body

from edge.samples import Side

RATE = 100.0


def _markers(heel_lab_mm: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, lateral: float) -> np.ndarray:
    """(T, 3, 3) TOE / FCC / FM5 in a Z-up lab (mm): a 20 cm foot, FM5 ``lateral`` mm to its left (+) or right."""
    out = np.empty((len(yaw), 3, 3))
    for t, (a, p) in enumerate(zip(yaw, pitch, strict=True)):
        rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        ry = np.array([[np.cos(p), 0, -np.sin(p)], [0, 1, 0], [np.sin(p), 0, np.cos(p)]])  # + p: toe up
        r = rz @ ry
        out[t, 0] = heel_lab_mm[t] + r @ [200.0, 0.0, 0.0]
        out[t, 1] = heel_lab_mm[t]
        out[t, 2] = heel_lab_mm[t] + r @ [150.0, lateral, 0.0]
    return out


@pytest.mark.parametrize("lateral", [40.0, -40.0])  # FM5 on the left (left foot) or right (right foot)
def test_marker_body_frames_point_x_to_the_toes_and_z_up_on_either_foot(lateral: float) -> None:
    heel = np.tile([1000.0, 2000.0, 50.0], (3, 1))
    heel_m, rot = marker_body_frames(_markers(heel, np.radians([0.0, 90.0, 0.0]), np.zeros(3), lateral))
    np.testing.assert_allclose(heel_m[0], [1.0, 0.05, -2.0])  # lab (x, y, z) -> world (x, z, -y), m
    np.testing.assert_allclose(rot[0, :, 0], [1.0, 0.0, 0.0], atol=1e-12)  # toes along lab +x
    np.testing.assert_allclose(rot[0, :, 2], [0.0, 1.0, 0.0], atol=1e-12)  # up, whichever side FM5 is on
    np.testing.assert_allclose(rot[1, :, 0], [0.0, 0.0, -1.0], atol=1e-12)  # lab +y is world -z
    np.testing.assert_allclose(np.linalg.det(rot), 1.0)


def test_fit_lever_arm_recovers_a_known_sensor_position() -> None:
    """A swinging, pitching foot; the IMU 6 cm in front of, 5 cm beside and 2 cm above the heel marker, read by
    the chain itself (no stance hold: the foot never stands still): the fit finds that point to 1 mm."""
    t = np.arange(400) / RATE
    heel = np.stack([300.0 * t + 80.0 * np.sin(2 * np.pi * t), np.zeros_like(t), 60 + 40 * np.sin(3 * t)], 1)
    _, rot = marker_body_frames(_markers(heel, 0.2 * np.sin(t), 0.6 * np.sin(2 * np.pi * 0.9 * t), 40.0))
    heel_m = np.stack([heel[:, 0], heel[:, 2], -heel[:, 1]], 1) / 1000.0
    lever = np.array([0.06, 0.05, 0.02])
    params = ImuParams(still_m_s=-1.0, moving_m_s=-0.5)
    acc, gyro = imu_at_point(heel_m + np.einsum("tij,j->ti", rot, lever), rot, RATE, params)
    np.testing.assert_allclose(fit_lever_arm(heel_m, rot, acc, RATE, params), lever, atol=1e-3)
    np.testing.assert_allclose(np.radians(gyro), angular_rate_body(rot, RATE))


def test_cycle_waveforms_cut_at_contacts_and_skip_implausible_cycles() -> None:
    signal = np.arange(1000, dtype=float)[:, None]
    cycles = cycle_waveforms(signal, np.array([100, 200, 230, 400, 900]))  # cycles of 100, 30, 170, 500 rows
    assert cycles.shape == (2, 101, 1)
    np.testing.assert_allclose(cycles[0, [0, 50, 100], 0], [100.0, 150.0, 200.0])
    np.testing.assert_allclose(cycles[1, [0, 100], 0], [230.0, 400.0])


def test_paired_gaitmap_walk_reads_like_its_real_imu(shared_dir: Path) -> None:
    """Measured with the shipped chain (16 Hz, window 3): mean-cycle acc X 0.98 / 0.98, acc Z 0.95 / 0.93, gyro Y
    1.00 / 1.00 (left / right); the IMU 6-7 cm in front of the heel marker on the shoe's lateral side. The
    window sweep is the evidence behind the default window: every acc axis agrees less as the window grows."""
    out = evaluate_paired(shared_dir, 16.0, ImuParams())
    feet = paired_feet(shared_dir / GAITMAP_RELPATH, 16.0)  # cycles cut at gaitmap's initial contacts, in rows
    assert list(feet[Side.LEFT].initial_contacts[:2]) == [321, 428]
    assert list(feet[Side.RIGHT].initial_contacts[:2]) == [268, 373]
    for foot, side in (("left", 1.0), ("right", -1.0)):
        fig = out[foot]
        assert fig["cycles"] >= 25 and fig["gyro_y_cycle_corr"] > 0.99 and fig["gyro_y_sample_corr"] > 0.99
        assert fig["acc_x_cycle_corr"] > 0.96 and fig["acc_z_cycle_corr"] > 0.9 and fig["acc_y_cycle_corr"] > 0.75
        assert 3.0 < fig["lever_x_cm"] < 10.0 and 2.0 < side * fig["lever_y_cm"] < 10.0 and abs(fig["lever_z_cm"]) < 4
    sweep = out["window_sweep"]
    assert list(sweep) == [str(w) for w in SWEEP_WINDOWS]
    for axis in ("acc_x", "acc_y", "acc_z"):
        corr = [sweep[str(w)][axis] for w in SWEEP_WINDOWS]
        assert corr == sorted(corr, reverse=True), (axis, corr)
