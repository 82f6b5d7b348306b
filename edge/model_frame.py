"""The heading-canonical model frame: each window is turned about Z to its feet's mean heading.

Why: the insole world frame's yaw is arbitrary (each foot AHRS starts at its own heading, and drifts), so a
model fed world-frame accelerations must learn to be yaw-equivariant (the paper trains with random yaw). The
feet already say which way the body faces: in stance a foot points along the walking direction, and the
mean over both feet cancels the toe-out. Turning every window so that this mean heading is +X removes yaw
from what the model must learn; its outputs (root-relative joints, root displacement) are turned back.

Heading of a foot: the direction of its X axis (heel -> toe) projected on the floor, atan2 of the rotated
X axis's (x, y): the ZYX yaw of its orientation. Window heading: the circular mean over the window's frames
and both feet; for a model trained with ``data.heading_from_contact`` (manifest ``heading_from_contact``),
over the frames where that foot is loaded (total force above :data:`HEADING_CONTACT_N`), all frames if no
foot is loaded in the window. Why: a foot on the ground points along the way the body goes; a running
foot in swing does not. It pitches past vertical behind the knee, toes down and back, and its X axis then
points backward. Averaged over all frames, a 2 s running window's heading sat 18.5 deg (median) off the
direction of travel on the held-out runs, and over its loaded frames 7.4 deg (walks 6.9 -> 4.7 deg).
One implementation, used by the runtime (``edge.pose_stream``), by training (``s2m.data``) and by
evaluation, so the three turn windows identically (STYLE R11).
"""

from __future__ import annotations

import numpy as np

from edge.skeleton import MIRROR_INDEX
from edge.window import IX_FORCE, MODEL_CHANNELS_PER_FOOT, SL_ACC_WORLD, SL_GYRO

# A foot whose total force is above this counts as on the ground for the window heading (N). Part of the
# model's frame, so a constant, not the runtime's contact setting: the same as OrientationConfig's default.
HEADING_CONTACT_N = 30.0
# Each foot's total force among the 50 model channels, left then right.
MODEL_FORCE: tuple[int, int] = (IX_FORCE, MODEL_CHANNELS_PER_FOOT + IX_FORCE)

# (x, y) column pairs of each foot's world-frame acceleration in the 50 model channels: the only channels
# that turn with yaw (the gyro is in the foot frame; pressure, force and CoP are scalars or foot-frame).
MODEL_ACC_XY: tuple[tuple[int, int], ...] = tuple(
    (f * MODEL_CHANNELS_PER_FOOT + SL_ACC_WORLD.start, f * MODEL_CHANNELS_PER_FOOT + SL_ACC_WORLD.start + 1)
    for f in (0, 1)
)


def foot_heading_rad(quat_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) foot -> world quaternions (w, x, y, z) -> (...) heading of the foot's X axis, rad (CCW about Z)."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


def window_heading_rad(foot_heading: np.ndarray, channels: np.ndarray | None = None) -> np.ndarray:
    """(..., W, 2) per-frame heading of each foot, rad -> (...) the window's circular mean heading, rad.

    Args:
        foot_heading: (..., W, 2) rad, left then right.
        channels: (..., W, 50) the window's model channels (raw units: force in N). Given, only the frames
            where a foot is loaded count, for that foot; a window without any loaded frame uses all frames.
            None: all frames (a model trained without ``data.heading_from_contact``).

    A window whose feet point every way (a spin) has a short mean vector and an arbitrary but deterministic
    heading: the same window is turned the same way in training and on the Pi.
    """
    h = np.asarray(foot_heading, dtype=np.float64)
    s, c = np.sin(h), np.cos(h)
    all_s, all_c = s.sum(axis=(-2, -1)), c.sum(axis=(-2, -1))
    if channels is None:
        return np.arctan2(all_s, all_c)
    loaded = np.asarray(channels)[..., list(MODEL_FORCE)] > HEADING_CONTACT_N  # (..., W, 2)
    any_loaded = loaded.any(axis=(-2, -1))
    return np.where(any_loaded, np.arctan2((s * loaded).sum(axis=(-2, -1)), (c * loaded).sum(axis=(-2, -1))),
                    np.arctan2(all_s, all_c))  # fmt: skip


def rotate_z(v: np.ndarray, angle_rad: np.ndarray | float) -> np.ndarray:
    """(..., 3) vectors turned about Z by angle (broadcast against ``v``'s leading axes), same dtype."""
    a = np.asarray(angle_rad, dtype=np.float64)
    a = a.reshape(a.shape + (1,) * (v.ndim - 1 - a.ndim))
    c, s = np.cos(a), np.sin(a)
    out = np.array(v, copy=True)
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    return out


def rotate_model_channels(insole: np.ndarray, angle_rad: np.ndarray | float) -> np.ndarray:
    """(..., 50) model channels (edge.window layout) with both feet's world acc turned about Z by angle."""
    a = np.asarray(angle_rad, dtype=np.float64)
    a = a.reshape(a.shape + (1,) * (insole.ndim - 1 - a.ndim))
    c, s = np.cos(a), np.sin(a)
    out = np.array(insole, copy=True)
    for ix, iy in MODEL_ACC_XY:
        out[..., ix] = c * insole[..., ix] - s * insole[..., iy]
        out[..., iy] = s * insole[..., ix] + c * insole[..., iy]
    return out


# --- the left/right mirror image (edge.pose_stream's mirror average) ------------------------------------------
# Walking is left/right symmetric, and the dataset holds every take also mirrored, but a trained model is only
# roughly mirror-equivariant: on the held-out test walks the displacement regressor alone drifts 2.3 % on the
# takes as recorded and 2.8 % on their mirror images. Reading a window twice, as it is and mirrored, and
# mirroring the second answer back before averaging cancels the part of the error that is not symmetric.
#
# The mirror reflects the frame's Y (Z up, X along the heading in a heading-canonical window) and swaps the feet.
# Per foot, in the edge.window layout: world acc (x, y, z) -> (x, -y, z); the gyro, a rate about the
# right-handed foot frame's axes (edge.samples: X toes, Y left, Z up), -> (-x, y, -z), as an axial vector's
# components do under a reflection of Y; pressure cells, force and CoP keep their values, because each insole
# reports them in its own frame, and the two insoles are mirror images with the same cell numbers
# (MOTICON_FORMATS.md §3-4). Checked against the synthesis: a mocap walk and its mirrored mocap give channels
# that these signs map onto each other (tests/training/test_model_frame_mirror.py).
MIRROR_CHANNEL_SIGN: np.ndarray = np.ones(MODEL_CHANNELS_PER_FOOT, dtype=np.float32)
MIRROR_CHANNEL_SIGN[[SL_ACC_WORLD.start + 1, SL_GYRO.start, SL_GYRO.start + 2]] = -1.0
MIRROR_CHANNEL_SIGN.flags.writeable = False


def mirror_model_channels(insole: np.ndarray) -> np.ndarray:
    """(..., 50) model channels (raw units, edge.window layout) -> those of the mirror image: feet swapped,
    acc Y, gyro X and gyro Z negated."""
    x = np.asarray(insole)
    feet = x.reshape(*x.shape[:-1], 2, MODEL_CHANNELS_PER_FOOT)[..., ::-1, :] * MIRROR_CHANNEL_SIGN
    return feet.reshape(x.shape).astype(x.dtype, copy=False)


def mirror_joints(joints_m: np.ndarray) -> np.ndarray:
    """(..., 22, 3) joint positions -> the mirror image's: Y negated, each Left* joint swapped with its Right* twin."""
    out = np.array(np.asarray(joints_m)[..., list(MIRROR_INDEX), :], copy=True)
    out[..., 1] *= -1.0
    return out


def mirror_vectors(v: np.ndarray) -> np.ndarray:
    """(..., 3) vectors (e.g. the root's displacement) -> the mirror image's: Y negated."""
    out = np.array(v, copy=True)
    out[..., 1] *= -1.0
    return out
