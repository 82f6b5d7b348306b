"""The pose contract: what the model stage hands to every sink.

Frames: the runtime world frame (right-handed, Z up, X forward at standing calibration, Y left), metres.
Joint order: :data:`edge.skeleton.JOINT_NAMES`. Sinks convert to their own conventions (Unity's left-handed
Y-up for VRChat/VMC, BVH's Y-up) in their own module, nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edge.skeleton import NUM_JOINTS


@dataclass(frozen=True, slots=True)
class PoseFrame:
    """One reconstructed full-body pose.

    Attributes:
        index: output frame number.
        t_s: device time of the frame, s.
        joints_m: (22, 3) float32 global joint positions (root included), m, runtime world frame.
        root_velocity_m_s: (3,) float32 root velocity, m/s, world frame.
        contact: (2,) bool, left/right foot in contact (from pressure).
        degraded: True when an insole was stale for this frame (the pose is a best effort).
        foot_rate_dps: (2,) float32 left/right angular speed of the foot (norm of the bias-corrected gyro),
            deg/s, at this frame; None where the producer has no insole IMU (the foot lock then never treats a
            foot as still).
        foot_track: (2, 7) float32 left/right foot odometry at this frame (edge.window SL_ODOMETRY: IMU position,
            m, that foot's odometry frame; zero velocity 0/1; trusted 0/1; epoch); None where the producer has none.
    """

    index: int
    t_s: float
    joints_m: np.ndarray
    root_velocity_m_s: np.ndarray
    contact: np.ndarray
    degraded: bool = False
    foot_rate_dps: np.ndarray | None = None
    foot_track: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.joints_m.shape != (NUM_JOINTS, 3):
            raise ValueError(f"PoseFrame.joints_m must be ({NUM_JOINTS}, 3), got {self.joints_m.shape}")

    @property
    def root_m(self) -> np.ndarray:
        """(3,) root (hips) position, m."""
        return self.joints_m[0]

    @property
    def root_yaw_rad(self) -> float:
        """Heading of the body about world Z, from the hip line (left hip - right hip is the body's +Y)."""
        left_minus_right = self.joints_m[1] - self.joints_m[5]
        return float(np.arctan2(-left_minus_right[0], left_minus_right[1]))
