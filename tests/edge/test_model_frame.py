"""edge.model_frame: foot heading, window heading, yaw turns; a heading-frame model streams yaw-equivariantly."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from edge.model import MANIFEST_NAME, PoseModel, load_manifest
from edge.model_frame import (
    HEADING_CONTACT_N,
    MIRROR_CHANNEL_SIGN,
    MODEL_ACC_XY,
    MODEL_FORCE,
    foot_heading_rad,
    mirror_joints,
    mirror_model_channels,
    mirror_vectors,
    rotate_model_channels,
    rotate_z,
    window_heading_rad,
)
from edge.pose_stream import StreamingPoseEstimator
from edge.rotations import matrix_from_euler, quat_from_matrix
from edge.skeleton import JOINT_INDEX
from edge.window import FOOT_VECTOR_SIZE, IX_CONTACT, IX_FORCE, SL_QUAT, AlignedFrame
from tests.edge.test_model import TINY_RUN, TINY_WINDOW, tiny_model_dir  # noqa: F401 - shared fixture
from tests.edge.test_pose_stream import WINDOW
from tests.edge.test_pose_stream import _stream as stream_hops

RATE_HZ = WINDOW.rate_hz


def _yaw_quat(yaw_rad: np.ndarray) -> np.ndarray:
    """(...,) yaw -> (..., 4) pure-yaw quaternions (w, x, y, z)."""
    return np.stack([np.cos(yaw_rad / 2), 0 * yaw_rad, 0 * yaw_rad, np.sin(yaw_rad / 2)], axis=-1)


def test_foot_heading_is_the_zyx_yaw_whatever_the_pitch_and_roll() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        yaw, pitch, roll = rng.uniform(-math.pi, math.pi), rng.uniform(-1.2, 1.2), rng.uniform(-1.0, 1.0)
        q = quat_from_matrix(matrix_from_euler(np.array([yaw, pitch, roll]), "ZYX"))
        assert foot_heading_rad(q) == pytest.approx(yaw, abs=1e-9)


def test_window_heading_is_the_circular_mean_across_the_wrap() -> None:
    h = np.array([[math.pi - 0.1, -math.pi + 0.1], [math.pi - 0.05, -math.pi + 0.05]])  # (W=2, 2 feet)
    assert abs(math.remainder(float(window_heading_rad(h)) - math.pi, 2 * math.pi)) < 1e-12
    toe_out = np.array([[0.5 + 0.2, 0.5 - 0.2]] * 3)  # left foot out left, right out right, facing 0.5
    assert float(window_heading_rad(toe_out)) == pytest.approx(0.5)
    batch = np.stack([toe_out, toe_out + 1.0])  # (B, W, 2): leading axes broadcast
    np.testing.assert_allclose(window_heading_rad(batch), [0.5, 1.5])


def test_window_heading_from_contact_ignores_the_swing_feet() -> None:
    """A running foot in swing points backward (its X axis behind the knee): over the loaded frames only,
    the window heading is the stance feet's; a window without a loaded frame falls back to all frames."""
    W = 6
    heading = np.full((W, 2), 0.3)
    heading[3:, 0] = math.pi  # left foot in swing, pointing back
    channels = np.zeros((W, 50))
    channels[:3, MODEL_FORCE[0]] = 700.0  # left loaded while it pointed forward
    channels[:, MODEL_FORCE[1]] = 500.0  # right loaded throughout
    channels[3:, MODEL_FORCE[1]] = 20.0  # ... below the contact force: unloaded
    assert float(window_heading_rad(heading, channels)) == pytest.approx(0.3)
    assert abs(float(window_heading_rad(heading)) - 0.3) > 0.1  # all frames: pulled toward the swing foot
    airborne = np.zeros((W, 50))
    assert float(window_heading_rad(heading, airborne)) == pytest.approx(float(window_heading_rad(heading)))
    batch = np.stack([heading, heading + 1.0])  # (B, W, 2) and (B, W, 50)
    np.testing.assert_allclose(window_heading_rad(batch, np.stack([channels, channels])), [0.3, 1.3])


def test_rotate_model_channels_turns_world_acc_xy_only() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(7, 50)).astype(np.float32)
    y = rotate_model_channels(x, math.pi / 2)
    for ix, iy in MODEL_ACC_XY:
        np.testing.assert_allclose(y[:, ix], -x[:, iy], atol=1e-6)
        np.testing.assert_allclose(y[:, iy], x[:, ix], atol=1e-6)
    others = [c for c in range(50) if c not in sum(MODEL_ACC_XY, ())]
    np.testing.assert_array_equal(y[:, others], x[:, others])
    np.testing.assert_allclose(rotate_model_channels(y, -math.pi / 2), x, atol=1e-6)
    assert y.dtype == np.float32
    v = rng.normal(size=(4, 22, 3))
    np.testing.assert_allclose(rotate_z(rotate_z(v, 0.7), -0.7), v, atol=1e-12)
    np.testing.assert_array_equal(rotate_z(v, 0.7)[..., 2], v[..., 2])


def test_the_canonical_window_does_not_depend_on_the_world_yaw() -> None:
    """What the model sees is the same whichever way the insole world frame happens to point."""
    rng = np.random.default_rng(2)
    ch, heads = rng.normal(size=(20, 50)), rng.uniform(-0.4, 0.4, (20, 2)) + 1.0
    seen = rotate_model_channels(ch, -window_heading_rad(heads))
    for yaw in (0.3, -2.0, 3.1):
        turned_heads = np.angle(np.exp(1j * (heads + yaw)))  # headings come back wrapped
        turned = rotate_model_channels(rotate_model_channels(ch, yaw), -window_heading_rad(turned_heads))
        np.testing.assert_allclose(turned, seen, atol=1e-9)


def _frames(model: PoseModel, n: int, yaw: float) -> list[AlignedFrame]:
    """Aligned frames whose world (acc x/y and foot headings) is turned by ``yaw``; the same otherwise."""
    rng = np.random.default_rng(3)
    out = []
    for k in range(n):
        feet = np.zeros((2, FOOT_VECTOR_SIZE), np.float32)
        ch = model.norm.insole_mean + model.norm.insole_std * rng.normal(size=50)
        feet[:, :25] = rotate_model_channels(ch, yaw).reshape(2, 25)
        heading = 0.4 * math.sin(k / 6.0) + np.array([0.15, -0.15]) + yaw
        feet[:, SL_QUAT] = _yaw_quat(heading)
        feet[:, IX_CONTACT] = [(k // 10) % 2, 1 - (k // 10) % 2]
        out.append(AlignedFrame(index=k, t_s=k / RATE_HZ, feet=feet, stale=np.zeros(2, bool)))
    return out


def _poses(model_dir: Path, yaw: float, n: int = 3 * TINY_WINDOW) -> np.ndarray:
    """(F, 22, 3) streamed joints, m."""
    model = PoseModel(load_manifest(model_dir, rate_hz=RATE_HZ), dataclasses.replace(TINY_RUN), WINDOW)
    return np.stack([p.joints_m for p in stream_hops(StreamingPoseEstimator(model), _frames(model, n, yaw))])


@pytest.fixture
def heading_model_dir(tiny_model_dir: Path, tmp_path: Path) -> Path:  # noqa: F811
    dst = tmp_path / "heading_model"
    shutil.copytree(tiny_model_dir, dst)
    raw = json.loads((dst / MANIFEST_NAME).read_text(encoding="utf-8"))
    raw["canonical_heading"] = True
    (dst / MANIFEST_NAME).write_text(json.dumps(raw), encoding="utf-8")
    return dst


def test_heading_frame_model_streams_yaw_equivariantly(heading_model_dir: Path,
                                                      tiny_model_dir: Path) -> None:  # noqa: F811  # fmt: skip
    """Turn the insole world by 1 rad and the whole output (poses, history, root path) turns with it."""
    base = _poses(heading_model_dir, 0.0)
    turned = _poses(heading_model_dir, 1.0)
    assert len(base) > 2 * TINY_WINDOW
    np.testing.assert_allclose(turned, rotate_z(base, 1.0), atol=2e-4)
    # the same model without the heading frame is not equivariant: the check above can fail
    plain = _poses(tiny_model_dir, 0.0), _poses(tiny_model_dir, 1.0)
    assert np.abs(plain[1] - rotate_z(plain[0], 1.0)).max() > 1e-2


def test_contact_heading_model_ignores_where_unloaded_feet_point(heading_model_dir: Path) -> None:
    """Manifest ``heading_from_contact``: the stream's window heading comes from loaded frames only, so turning
    an unloaded foot around changes nothing; an all-frames heading model does see it (the check can fail)."""
    raw = json.loads((heading_model_dir / MANIFEST_NAME).read_text(encoding="utf-8"))
    contact_dir = heading_model_dir.parent / "contact_model"
    shutil.copytree(heading_model_dir, contact_dir)
    (contact_dir / MANIFEST_NAME).write_text(json.dumps({**raw, "heading_from_contact": True}), encoding="utf-8")

    def stream(model_dir: Path, flip_unloaded: bool) -> np.ndarray:
        model = PoseModel(load_manifest(model_dir, rate_hz=RATE_HZ), dataclasses.replace(TINY_RUN), WINDOW)
        frames = _frames(model, 3 * TINY_WINDOW, 0.0)
        if flip_unloaded:
            for fr in frames:
                for f in (0, 1):
                    if fr.feet[f, IX_FORCE] <= HEADING_CONTACT_N:
                        fr.feet[f, SL_QUAT] = _yaw_quat(foot_heading_rad(fr.feet[f, SL_QUAT]) + math.pi)
        return np.stack([p.joints_m for p in stream_hops(StreamingPoseEstimator(model), frames)])

    model = PoseModel(load_manifest(contact_dir, rate_hz=RATE_HZ), dataclasses.replace(TINY_RUN), WINDOW)
    assert model.heading_from_contact
    forces = np.stack([fr.feet[:, IX_FORCE] for fr in _frames(model, 3 * TINY_WINDOW, 0.0)])
    assert 0.1 < np.mean(forces <= HEADING_CONTACT_N) < 0.9  # both loaded and unloaded frames
    np.testing.assert_allclose(stream(contact_dir, True), stream(contact_dir, False), atol=1e-6)
    assert np.abs(stream(heading_model_dir, True) - stream(heading_model_dir, False)).max() > 1e-2


def test_mirror_image_swaps_the_feet_and_flips_acc_y_gyro_x_gyro_z() -> None:
    rng = np.random.default_rng(4)
    x = rng.normal(size=(6, 50)).astype(np.float32)
    m = mirror_model_channels(x)
    np.testing.assert_array_equal(m[:, :25], x[:, 25:] * MIRROR_CHANNEL_SIGN)
    np.testing.assert_array_equal(m[:, 25:], x[:, :25] * MIRROR_CHANNEL_SIGN)
    assert [int(c) for c in np.flatnonzero(MIRROR_CHANNEL_SIGN < 0)] == [17, 19, 21]  # acc y, gyro x, gyro z
    np.testing.assert_array_equal(mirror_model_channels(m), x)
    assert m.dtype == np.float32
    j = rng.normal(size=(3, 22, 3))
    mj = mirror_joints(j)
    for a, b in (("LeftFoot", "RightFoot"), ("RightHand", "LeftHand"), ("Head", "Head")):
        np.testing.assert_array_equal(mj[:, JOINT_INDEX[a]], j[:, JOINT_INDEX[b]] * [1.0, -1.0, 1.0])
    np.testing.assert_array_equal(mirror_joints(mj), j)
    np.testing.assert_array_equal(mirror_vectors(j[:, 0]), j[:, 0] * [1.0, -1.0, 1.0])
    # the mirror commutes with a yaw turn the other way: mirroring a heading-frame window is mirroring the world
    np.testing.assert_allclose(mirror_model_channels(rotate_model_channels(x, 0.8)),
                               rotate_model_channels(m, -0.8), atol=1e-6)  # fmt: skip


def _mirrored(frames: list[AlignedFrame]) -> list[AlignedFrame]:
    """The mirror image of aligned frames: feet swapped, model channels mirrored, headings negated."""
    out = []
    for fr in frames:
        feet = fr.feet[::-1].copy()
        feet[:, :25] = mirror_model_channels(fr.feet[:, :25].reshape(50)).reshape(2, 25)
        feet[:, SL_QUAT] = feet[:, SL_QUAT] * [1.0, -1.0, 1.0, -1.0]  # Y reflected: (w, x, y, z) -> (w, -x, y, -z)
        out.append(dataclasses.replace(fr, feet=feet, stale=fr.stale[::-1].copy()))
    return out


@pytest.mark.parametrize("heading_frame", [False, True])
def test_mirror_averaged_stream_is_exactly_mirror_equivariant(heading_frame: bool, heading_model_dir: Path,
                                                              tiny_model_dir: Path) -> None:  # noqa: F811  # fmt: skip
    """Mirror the insoles (feet swapped, the world reflected) and the whole output (poses, history, root path)
    is the mirror image of the first: the mirror average reads both the same way. Without it, it is not."""
    model_dir = heading_model_dir if heading_frame else tiny_model_dir

    def stream(run: object, mirror: bool) -> np.ndarray:
        model = PoseModel(load_manifest(model_dir, rate_hz=RATE_HZ), run, WINDOW)  # type: ignore[arg-type]
        frames = _frames(model, 3 * TINY_WINDOW, 0.3)
        est = StreamingPoseEstimator(model)
        poses = np.stack([p.joints_m for p in stream_hops(est, _mirrored(frames) if mirror else frames)])
        est.close()
        return poses

    both = dataclasses.replace(TINY_RUN, mirror_pose="on", mirror_root=True)
    base, mirrored = stream(both, False), stream(both, True)
    assert len(base) > 2 * TINY_WINDOW
    np.testing.assert_allclose(mirrored, mirror_joints(base), atol=2e-5)
    one = dataclasses.replace(TINY_RUN, mirror_pose="off", mirror_root=False)
    assert np.abs(stream(one, True) - mirror_joints(stream(one, False))).max() > 1e-2
