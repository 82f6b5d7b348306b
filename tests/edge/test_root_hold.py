"""The root hold of edge.pose_stream (odometry.hold_still_s / hold_airborne_s) without a model pass."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from edge.config import OdometryConfig
from edge.pose_stream import StreamingPoseEstimator
from edge.window import FOOT_VECTOR_SIZE, IX_CONTACT, IX_TRACK_FIXED, InsoleWindow


def _estimator(odometry: OdometryConfig) -> StreamingPoseEstimator:
    """An estimator over a stand-in model: only what __init__ and the hold read (no model pass runs here)."""
    cfg = SimpleNamespace(hop_frames=5, lookahead_frames=5, mirror_pose="off")
    model = SimpleNamespace(manifest=SimpleNamespace(rate_hz=30.0), window_frames=20, cfg=cfg)
    return StreamingPoseEstimator(model, odometry)  # type: ignore[arg-type]


def test_a_hold_shorter_than_a_frame_holds_instead_of_turning_off() -> None:
    """hold_still_s = 0.01 s at 30 Hz is less than a frame: it holds from the first fixed frame on; 0 = off."""
    feet = np.zeros((20, 2, FOOT_VECTOR_SIZE), np.float32)
    feet[..., IX_CONTACT] = feet[..., IX_TRACK_FIXED] = 1.0  # standing: both loaded, at zero velocity
    window = InsoleWindow(t_s=np.arange(20) / 30.0, feet=feet, stale=np.zeros((20, 2), bool))
    contact = feet[..., IX_CONTACT] > 0.5
    est = _estimator(OdometryConfig(hold_still_s=0.01, hold_airborne_s=0.01))
    assert est._holding(window, contact, 0, 20).all()
    off = _estimator(OdometryConfig(hold_still_s=0.0, hold_airborne_s=0.0))
    assert not off._holding(window, contact, 0, 20).any()


def test_a_non_finite_regressor_step_does_not_poison_the_root() -> None:
    """The root is a running sum of the regressor's steps: one NaN step would make every later root NaN (and
    the sinks skip non-finite poses: the output would stop for good). Such a step counts as no motion."""
    feet = np.zeros((20, 2, FOOT_VECTOR_SIZE), np.float32)
    window = InsoleWindow(t_s=np.arange(20) / 30.0, feet=feet, stale=np.zeros((20, 2), bool))
    est = _estimator(OdometryConfig(fusion=False))
    est._root_m = np.zeros(3)
    disp = np.full((20, 3), 0.01)
    disp[3] = np.nan
    frames = est._emit(window, np.zeros((20, 22, 3), np.float32), disp, 0, 20)
    roots = np.array([f.joints_m[0] for f in frames])
    assert np.all(np.isfinite(roots)) and np.all(np.isfinite(est._root_m))
    assert np.allclose(roots[-1, :2], 0.19)  # 19 finite steps of 1 cm
    assert est.nonfinite_steps == 1
