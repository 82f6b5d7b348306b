"""Per-clip augmentation on the canonical skeleton (numpy, seeded): mirror, yaw, playback speed, body size.

Every function takes and returns a :class:`~s2m.motion.MotionClip` (metres, Y-up, floor y = 0) and
keeps name, subject, category and source, so that subject splits still hold for augmented clips.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from edge.skeleton import MIRROR_INDEX as SKELETON_MIRROR_INDEX
from s2m.mocap import resample_positions
from s2m.motion import MotionClip

log = logging.getLogger(__name__)


MIRROR_INDEX = np.asarray(SKELETON_MIRROR_INDEX)  # each joint's left/right twin (edge.skeleton)


def _with_positions(clip: MotionClip, positions_m: np.ndarray, fps: float | None = None) -> MotionClip:
    return dataclasses.replace(
        clip, positions_m=positions_m.astype(np.float32), fps=clip.fps if fps is None else fps
    )


def mirror(clip: MotionClip) -> MotionClip:
    """Left/right mirror: reflect X (x → -x) and swap every Left* joint with its Right* twin."""
    pos = clip.positions_m[:, MIRROR_INDEX].copy()
    pos[..., 0] *= -1.0
    return _with_positions(clip, pos)


def rotate_yaw(clip: MotionClip, angle_rad: float) -> MotionClip:
    """Rotate about the vertical (Y) axis through the first frame's Hips, by ``angle_rad`` (right-handed)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    pos = clip.positions_m.astype(np.float64)
    pivot = np.array([pos[0, 0, 0], 0.0, pos[0, 0, 2]])
    return _with_positions(clip, (pos - pivot) @ rot.T + pivot)


def change_speed(clip: MotionClip, factor: float) -> MotionClip:
    """Play ``factor`` times faster (> 1 faster, < 1 slower) at the same fps; the path is unchanged.

    The duration becomes duration / factor; bone lengths are kept (see :func:`s2m.mocap.resample_positions`).
    """
    if factor <= 0:
        raise ValueError(f"{clip.name}: speed factor must be > 0, got {factor}")
    pos = resample_positions(clip.positions_m.astype(np.float64), clip.fps * factor, clip.fps)
    return _with_positions(clip, pos)


def scale_body(clip: MotionClip, factor: float) -> MotionClip:
    """Scale body size (and with it stride and root path) by ``factor`` about the floor point under the
    first frame's Hips; the floor stays at y = 0 and every bone length is multiplied by ``factor``."""
    if factor <= 0:
        raise ValueError(f"{clip.name}: size factor must be > 0, got {factor}")
    pos = clip.positions_m.astype(np.float64)
    pivot = np.array([pos[0, 0, 0], 0.0, pos[0, 0, 2]])
    return _with_positions(clip, (pos - pivot) * factor + pivot)


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges for :func:`random_augment` (uniform draws).

    Attributes:
        mirror_prob: probability of a left/right mirror.
        yaw_range_rad: (low, high) yaw rotation, radians.
        speed_range: (low, high) playback-speed factor.
        size_range: (low, high) body-size factor.
    """

    mirror_prob: float = 0.5
    yaw_range_rad: tuple[float, float] = (-np.pi, np.pi)
    speed_range: tuple[float, float] = (0.8, 1.25)
    size_range: tuple[float, float] = (0.9, 1.1)

    def __post_init__(self) -> None:
        if not 0.0 <= self.mirror_prob <= 1.0:
            raise ValueError(f"mirror_prob must be in [0, 1], got {self.mirror_prob}")
        for name in ("yaw_range_rad", "speed_range", "size_range"):
            low, high = getattr(self, name)
            if low > high or (name != "yaw_range_rad" and low <= 0):
                raise ValueError(
                    f"{name} must be (low, high) with low <= high (and > 0 for factors), got {low, high}"
                )


def random_augment(
    clip: MotionClip, rng: np.random.Generator, config: AugmentConfig | None = None
) -> MotionClip:
    """One random augmentation: mirror (maybe), yaw, speed, size, drawn from ``rng`` in that order."""
    cfg = config or AugmentConfig()
    out = mirror(clip) if rng.random() < cfg.mirror_prob else clip
    yaw, speed, size = (rng.uniform(*r) for r in (cfg.yaw_range_rad, cfg.speed_range, cfg.size_range))
    out = scale_body(change_speed(rotate_yaw(out, yaw), speed), size)
    log.debug("%s: yaw %.2f rad, speed x%.2f, size x%.2f", clip.name, yaw, speed, size)
    return out
