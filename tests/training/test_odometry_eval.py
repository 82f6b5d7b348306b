"""Tests of s2m.odometry_eval: strides between fixed onsets, against the IMU point's truth."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from s2m.odometry_eval import category_group, take_strides

from edge.window import ODOMETRY_CHANNELS


def _track(onsets: list[tuple[int, float, bool, int]], frames: int, channels: int = ODOMETRY_CHANNELS) -> np.ndarray:
    """(F, 2, C) left-foot track: per (frame, odometry x m, trusted, epoch) a fixed run of 5 frames."""
    tr = np.zeros((frames, 2, channels), np.float32)
    flag = 6 if channels == ODOMETRY_CHANNELS else 3
    for frame, x, trusted, epoch in onsets:
        tr[frame:, 0, 0] = x
        tr[frame:, 0, 5] = epoch
        tr[frame : frame + 5, 0, flag] = 1.0
        tr[frame : frame + 5, 0, 4] = float(trusted)
    return tr


def test_strides_need_a_trusted_landing_of_the_same_epoch() -> None:
    frames = 60
    truth = np.zeros((frames, 2, 3))
    truth[:, 0, 0] = np.arange(frames) * 0.1  # the left IMU point walks 0.1 m per frame
    truth[:, 1, 0] = 0.3  # the right one stands
    # landings at frames 0, 10, 20 (untrusted: new epoch), 30, 40; odometry reads 1.02 m per 10 frames
    onsets = [(0, 0.0, False, 1), (10, 1.02, True, 1), (20, 2.04, False, 2), (30, 3.06, True, 2), (40, 4.08, True, 2)]
    strides, path = take_strides(_track(onsets, frames), truth)
    assert np.array(strides) == pytest.approx(np.array([(1.0, 1.02)] * 3), abs=1e-5)  # 0->10, 20->30, 30->40
    assert path == pytest.approx(5.9)
    # Before synth_v9 the zero-velocity flag (channel 3) is what fixed the position.
    old, _ = take_strides(_track(onsets, frames, channels=6), truth)
    assert np.array(old) == pytest.approx(np.array(strides))


def test_category_groups() -> None:
    assert [category_group(c) for c in ("walk+turn", "run + leap", "dance (salsa, continuous stepping)",
                                        "jump/hop in place", "run/jog (short excerpt)", "sports: soccer")] == [
        "walk", "run", "dance", "jump/hop", "run", "other"]  # fmt: skip


def test_a_real_mocap_run_is_measured_stride_by_stride(shared_dir: Path, tmp_path: Path) -> None:
    """CMU 127_31 (run + duck, 4 s) synthesised and through the runtime: the late landing of running contacts
    measures its strides against the mocap; without it only the few strides that reach stance are."""
    from s2m.dataset import align_take, runtime_frames
    from s2m.mocap import load_clip, read_manifest
    from s2m.odometry_eval import imu_points
    from s2m.synth import SynthConfig, synthesize, write_recording

    from edge.config import EdgeConfig

    mocap, name = shared_dir / "data" / "mocap", "cmu_asfamc_maxxgx/127_31.bvh"
    clip = load_clip(mocap / name, read_manifest(mocap)[name])
    rec = synthesize(clip, SynthConfig(mass_kg=70.0, seed=0))
    export = tmp_path / "run.txt"
    write_recording(rec, export)
    counts = {}
    for contact_zv in (True, False):
        base = EdgeConfig()
        cfg = dataclasses.replace(base, odometry=dataclasses.replace(base.odometry, contact_zv=contact_zv))
        take = align_take(clip, *runtime_frames(export, cfg, rec.imu_quat_wxyz, rec.rate_hz, rec.gyro_bias_dps), ahrs_from_truth=True)
        assert take is not None
        strides, _ = take_strides(take.foot_track, imu_points(take.joints, take.root_disp, cfg.odometry.imu_ankle_to_toe))
        a = np.array(strides)
        counts[contact_zv] = len(a)
        if contact_zv:
            assert np.median(np.abs(a[:, 1] / a[:, 0] - 1.0)) < 0.03
            assert abs(a[:, 1].sum() / a[:, 0].sum() - 1.0) < 0.03
    assert counts[True] >= 6 and counts[False] <= 2
