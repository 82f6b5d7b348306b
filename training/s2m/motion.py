"""The training side's motion contract: one take on the canonical 22-joint skeleton.

Joint order is :data:`edge.skeleton.JOINT_NAMES` (stated once, in the runtime).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MotionClip:
    """A mocap take mapped to the canonical skeleton.

    Attributes:
        name: file stem of the source take (e.g. ``"35_01"``).
        subject: subject id used for splits (never two splits for one subject); ``"li2018"`` etc. when unknown.
        category: motion category from the mocap manifest (e.g. ``"walk"``, ``"run"``, ``"dance"``).
        fps: frame rate, Hz.
        positions_m: (T, 22, 3) float32 global joint positions, metres, Y-up, +Z forward, floor at y = 0.
        source: path of the source file (provenance).
    """

    name: str
    subject: str
    category: str
    fps: float
    positions_m: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        if self.positions_m.ndim != 3 or self.positions_m.shape[1:] != (22, 3):
            raise ValueError(f"{self.name}: positions_m must be (T, 22, 3), got {self.positions_m.shape}")
        if self.fps <= 0:
            raise ValueError(f"{self.name}: fps must be > 0, got {self.fps}")

    @property
    def num_frames(self) -> int:
        return int(self.positions_m.shape[0])

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps
