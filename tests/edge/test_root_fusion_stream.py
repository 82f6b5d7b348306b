"""edge.pose_stream's use of edge.root_fusion across stream restarts (tiny exported model)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edge.config import OdometryConfig
from edge.pose_stream import StreamingPoseEstimator
from edge.window import FOOT_VECTOR_SIZE, InsoleWindow
from tests.edge.test_model import TINY_WINDOW, tiny_model_dir  # noqa: F401 - shared fixture
from tests.edge.test_pose_stream import _estimator

RATE_HZ = 30.0


def _window_at(first_frame: int) -> InsoleWindow:
    feet = np.zeros((TINY_WINDOW, 2, FOOT_VECTOR_SIZE), np.float32)
    t_s = (first_frame + np.arange(TINY_WINDOW)) / RATE_HZ
    return InsoleWindow(t_s=t_s, feet=feet, stale=np.zeros((TINY_WINDOW, 2), bool))


def test_a_restart_that_skips_frames_restarts_the_fusions_stride_measurement(tiny_model_dir: Path) -> None:  # noqa: F811
    model = _estimator(tiny_model_dir).model
    est = StreamingPoseEstimator(model, OdometryConfig())
    assert est.fusion is not None
    calls = []
    est.fusion.restart = lambda: calls.append(est.windows_run)  # type: ignore[method-assign]
    est.update(_window_at(0))
    est.update(_window_at(model.cfg.hop_frames))
    assert calls == []  # the stream's start and a continued hop: nothing skipped
    est.update(_window_at(100))  # shares no frame with the last window: frames in between never emitted
    assert calls == [2]
