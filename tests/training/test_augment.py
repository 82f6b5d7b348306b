"""Augmentation properties on a synthetic take (no shared data needed)."""

from __future__ import annotations

import numpy as np
import pytest
from s2m.augment import (
    MIRROR_INDEX,
    AugmentConfig,
    change_speed,
    mirror,
    random_augment,
    rotate_yaw,
    scale_body,
)
from s2m.bvh import BvhMotion, BvhSkeleton, forward_kinematics
from s2m.mocap import bone_lengths
from s2m.motion import MotionClip

from edge.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS

# A rough adult (metres), one offset per canonical joint; left = +X, facing +Z.
OFFSETS = np.array([
    [0, 0.93, 0], [0.09, 0, 0], [0, -0.42, 0], [0, -0.41, 0], [0, -0.07, 0.13], [-0.09, 0, 0], [0, -0.42, 0],
    [0, -0.41, 0], [0, -0.07, 0.13], [0, 0.1, 0], [0, 0.11, 0], [0, 0.2, 0], [0, 0.14, 0], [0, 0.09, 0],
    [0.03, 0.08, 0], [0.14, 0, 0], [0.29, 0, 0], [0.24, 0, 0], [-0.03, 0.08, 0], [-0.14, 0, 0], [-0.29, 0, 0],
    [-0.24, 0, 0],
])  # fmt: skip


@pytest.fixture(scope="module")
def clip() -> MotionClip:
    """A 3 s take at 120 Hz: walking-like sinusoids on every joint, root moving forward and turning."""
    t = np.arange(360) / 120.0
    rng = np.random.default_rng(1)
    amp, phase = rng.uniform(5, 30, (22, 3)), rng.uniform(0, 2 * np.pi, (22, 3))
    angles = amp * np.sin(2 * np.pi * 1.8 * t[:, None, None] + phase)  # (T, 22, 3) degrees
    angles[:, 0, 1] += 40 * t  # turning
    root = np.column_stack([0.3 * np.sin(t), 0.93 + 0.02 * np.sin(4 * np.pi * 1.8 * t), 1.3 * t])
    chans = [("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")] + [
        ("Zrotation", "Yrotation", "Xrotation")
    ] * 21
    offsets = OFFSETS.copy()
    offsets[0] = 0.0  # the root's place comes from its position channels
    skel = BvhSkeleton(JOINT_NAMES, PARENTS, offsets, tuple(chans))
    values = np.concatenate([root, angles.reshape(len(t), -1)], axis=1)
    pos = forward_kinematics(BvhMotion(skel, 1 / 120.0, values))
    pos[..., 1] -= pos[..., 1].min()
    return MotionClip("toy", "s0", "walk", 120.0, pos.astype(np.float32), "synthetic")


def _lengths(c: MotionClip) -> np.ndarray:
    return bone_lengths(c.positions_m.astype(np.float64))


def test_mirror_index_swaps_sides_keeps_spine() -> None:
    assert JOINT_NAMES[MIRROR_INDEX[JOINT_INDEX["LeftHand"]]] == "RightHand"
    assert MIRROR_INDEX[JOINT_INDEX["Spine3"]] == JOINT_INDEX["Spine3"]
    assert np.array_equal(MIRROR_INDEX[MIRROR_INDEX], np.arange(22))


def test_mirror_twice_is_identity(clip: MotionClip) -> None:
    np.testing.assert_array_equal(mirror(mirror(clip)).positions_m, clip.positions_m)


def test_mirror_reflects_x_and_swaps_left_right_bones(clip: MotionClip) -> None:
    m = mirror(clip)
    np.testing.assert_array_equal(m.positions_m[:, JOINT_INDEX["RightFoot"], 0], -clip.positions_m[:, 3, 0])
    np.testing.assert_allclose(_lengths(m), _lengths(clip)[:, MIRROR_INDEX[1:] - 1], atol=1e-6)
    assert (m.name, m.subject, m.fps) == (clip.name, clip.subject, clip.fps)


def test_rotate_yaw_keeps_bone_lengths_and_heights(clip: MotionClip) -> None:
    r = rotate_yaw(clip, 1.234)
    np.testing.assert_allclose(_lengths(r), _lengths(clip), atol=1e-5)
    np.testing.assert_allclose(r.positions_m[..., 1], clip.positions_m[..., 1], atol=1e-6)
    np.testing.assert_allclose(rotate_yaw(clip, 2 * np.pi).positions_m, clip.positions_m, atol=1e-5)
    assert not np.allclose(r.positions_m[..., 0], clip.positions_m[..., 0], atol=1e-2)


@pytest.mark.parametrize("factor", [0.7, 1.0, 1.3, 2.0])
def test_change_speed_keeps_path_and_bones_scales_duration(clip: MotionClip, factor: float) -> None:
    s = change_speed(clip, factor)
    assert s.fps == clip.fps and s.duration_s == pytest.approx(clip.duration_s / factor, abs=1.5 / clip.fps)
    np.testing.assert_allclose(np.ptp(_lengths(s), axis=0), 0, atol=1e-5)
    np.testing.assert_allclose(_lengths(s).mean(0), _lengths(clip).mean(0), atol=1e-5)
    src_t = np.arange(clip.num_frames) / clip.fps
    new_t = np.arange(s.num_frames) / s.fps * factor  # source time of each new frame
    for axis in range(3):  # the root follows the same path, at the new pace
        on_path = np.interp(new_t, src_t, clip.positions_m[:, 0, axis])
        np.testing.assert_allclose(s.positions_m[:, 0, axis], on_path, atol=1e-5)


def test_change_speed_rejects_non_positive(clip: MotionClip) -> None:
    with pytest.raises(ValueError, match="speed factor must be > 0"):
        change_speed(clip, 0.0)


def test_scale_body_scales_bones_keeps_floor(clip: MotionClip) -> None:
    s = scale_body(clip, 1.1)
    np.testing.assert_allclose(_lengths(s), 1.1 * _lengths(clip), rtol=1e-5)
    assert s.positions_m[..., 1].min() == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="size factor"):
        scale_body(clip, -1.0)


def test_random_augment_seeded_reproducible(clip: MotionClip) -> None:
    a = random_augment(clip, np.random.default_rng(7))
    b = random_augment(clip, np.random.default_rng(7))
    c = random_augment(clip, np.random.default_rng(8))
    np.testing.assert_array_equal(a.positions_m, b.positions_m)
    assert a.positions_m.shape != c.positions_m.shape or not np.allclose(a.positions_m, c.positions_m)
    assert a.positions_m[..., 1].min() == pytest.approx(0.0, abs=1e-3)  # resampling moves feet < 1 mm


def test_augment_config_rejects_bad_ranges() -> None:
    with pytest.raises(ValueError, match="speed_range"):
        AugmentConfig(speed_range=(1.2, 0.8))
    with pytest.raises(ValueError, match="mirror_prob"):
        AugmentConfig(mirror_prob=1.5)
