"""The pelvis-IMU heading stage of the pose worker: poller readings -> HeadingFusion -> corrected poses.

Thin glue with the run's threading rules: :meth:`PelvisHeading.correct` runs on the pose worker thread once
per hop (before foot lock, so the lock pins feet in the corrected world); :meth:`request_calibration` comes
from the I/O thread when the insoles' world yaw was re-zeroed (standing calibration) and is applied at the
next hop; an estimator restart (gap, clock reset) resets the fusion with the trajectory.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

from edge.config import I2cConfig
from edge.heading_fusion import HeadingFusion, HeadingFusionStatus, HeadingState
from edge.i2c.devices import I2cPoller
from edge.pose import PoseFrame
from edge.pose_stream import StreamingPoseEstimator


class PelvisHeading:
    """Steers each hop's poses with the pelvis IMU of ``poller``; ``status`` is the newest fusion status."""

    def __init__(self, cfg: I2cConfig, poller: I2cPoller, estimator: StreamingPoseEstimator) -> None:
        self.fusion = HeadingFusion(cfg)
        self.poller = poller
        self.estimator = estimator
        self.status: HeadingFusionStatus | None = None
        self._calibrate = threading.Event()
        self._restarts = estimator.restarts

    def request_calibration(self) -> None:
        """The insole world heading was re-zeroed: re-capture the mount offset at the next hop."""
        self._calibrate.set()

    def correct(self, poses: list[PoseFrame], frame_read_s: Sequence[float | None]) -> list[PoseFrame]:
        if self._calibrate.is_set():
            self._calibrate.clear()
            self.fusion.calibrate()
        if self.estimator.restarts != self._restarts:  # the trajectory restarted: so does the heading
            self._restarts = self.estimator.restarts
            self.fusion.reset()
        known = None if any(t is None for t in frame_read_s) else [float(t) for t in frame_read_s if t is not None]
        result = self.fusion.update(poses, self.poller.drain_pelvis(), time.perf_counter(), known)
        self.status = result.status
        return result.frames

    @property
    def state_code(self) -> int:
        """For /loco/status/pelvis: 1 while the IMU steers the heading, 2 when it went stale, 0 before any."""
        if self.status is None or self.status.state is HeadingState.ABSENT:
            return 0
        return 2 if self.status.state is HeadingState.STALE else 1
