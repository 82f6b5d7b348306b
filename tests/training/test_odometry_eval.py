"""Tests of s2m.odometry_eval: strides between fixed onsets, against the IMU point's truth."""

from __future__ import annotations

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
