"""Positions -> rotations -> FK roundtrip, twist choices, rest-pose fitting and the shared solver."""

from __future__ import annotations

import numpy as np
import pytest

from edge import kinematics as k
from edge.pose import PoseFrame
from edge.rotations import matrix_from_euler, normalize
from edge.skeleton import JOINT_INDEX as J
from edge.skeleton import PARENTS


def _random_pose(n: int, seed: int, rest: k.RestPose) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    local = matrix_from_euler(rng.uniform(-0.8, 0.8, size=(n, 22, 3)), "ZYX")
    return local, k.forward_kinematics(local, rest.offsets_c, rng.normal(size=(n, 3)))


def test_solve_rotations_fk_roundtrip_reproduces_positions() -> None:
    rest = k.RestPose.default()
    _, pos = _random_pose(300, 0, rest)
    glob = k.solve_rotations(pos, rest)
    again = k.forward_kinematics(k.local_rotations(glob), rest.offsets_c, pos[:, 0])
    assert np.abs(again - pos).max() < 1e-9
    np.testing.assert_allclose(np.linalg.det(glob), 1.0, atol=1e-9)


def test_solve_rotations_tpose_is_identity_and_single_frame_matches_batch() -> None:
    rest = k.RestPose.default()
    np.testing.assert_allclose(
        k.solve_rotations(rest.tpose_positions_c(), rest), np.broadcast_to(np.eye(3), (22, 3, 3)), atol=1e-12
    )
    _, pos = _random_pose(3, 1, rest)
    np.testing.assert_allclose(k.solve_rotations(pos[1], rest), k.solve_rotations(pos, rest)[1], atol=1e-12)


def test_thigh_twist_follows_the_knee_plane() -> None:
    rest = k.RestPose.default()
    local = np.broadcast_to(np.eye(3), (22, 3, 3)).copy()
    local[J["LeftUpLeg"]] = matrix_from_euler(np.array([0.0, 0.7, 0.0]), "ZYX")  # thigh turned out 40 deg
    local[J["LeftLeg"]] = matrix_from_euler(np.array([0.0, 0.0, 1.0]), "ZYX")  # knee bent 57 deg
    pos = k.forward_kinematics(local, rest.offsets_c, np.zeros(3))
    glob = k.solve_rotations(pos, rest)
    np.testing.assert_allclose(
        glob[J["LeftUpLeg"]], local[J["LeftUpLeg"]], atol=1e-9
    )  # the hinge fixes twist
    np.testing.assert_allclose(k.local_rotations(glob)[J["LeftLeg"]], local[J["LeftLeg"]], atol=1e-9)


def test_rest_pose_estimator_recovers_scaled_skeleton() -> None:
    rest = k.RestPose.default()
    big = k.RestPose(rest.offsets_c * 1.1)
    est = k.RestPoseEstimator(max_frames=20)
    _, pos = _random_pose(40, 2, big)
    for p in pos:
        est.update(p)
    assert est.frames == 20
    np.testing.assert_allclose(est.rest.lengths_m, big.lengths_m, atol=1e-9)
    assert est.rest.stature_m() == pytest.approx(rest.stature_m() * 1.1 - 0.1 * k.HEAD_TOP_M)
    assert 1.6 < rest.stature_m() < 1.8


def test_frame_conversions_are_consistent() -> None:
    v = np.array([1.0, 2.0, 3.0])  # runtime: 1 m forward, 2 m left, 3 m up
    np.testing.assert_allclose(k.runtime_to_canonical(v), [2.0, 3.0, 1.0])
    np.testing.assert_allclose(k.canonical_to_runtime(k.runtime_to_canonical(v)), v)
    np.testing.assert_allclose(k.canonical_to_unity(k.runtime_to_canonical(v)), [-2.0, 3.0, 1.0])  # left = -X
    rot = matrix_from_euler(np.array([0.3, -0.2, 0.9]), "ZYX")
    u = k.canonical_to_unity_rotation(rot)
    np.testing.assert_allclose(u @ k.canonical_to_unity(v), k.canonical_to_unity(rot @ v), atol=1e-12)


def test_pose_solver_skips_nan_and_solves_each_frame_once() -> None:
    rest = k.RestPose.default()
    joints = k.canonical_to_runtime(rest.tpose_positions_c()).astype(np.float32)
    pose = PoseFrame(0, 0.0, joints, np.zeros(3, np.float32), np.array([True, True]))
    solver = k.PoseSolver()
    first = solver.solve(pose)
    assert first is not None and solver.solve(pose) is first and solver.estimator.frames == 1
    bad = joints.copy()
    bad[3, 1] = np.nan
    assert solver.solve(PoseFrame(1, 0.1, bad, np.zeros(3, np.float32), np.array([True, True]))) is None
    assert solver.estimator.frames == 1


def test_bone_directions_are_exact_even_when_lengths_differ() -> None:
    rest = k.RestPose.default()
    _, pos = _random_pose(1, 3, rest)
    stretched = pos[0].copy()
    stretched[J["LeftFoot"]] = stretched[J["LeftLeg"]] + 1.2 * (pos[0, J["LeftFoot"]] - pos[0, J["LeftLeg"]])
    glob = k.solve_rotations(stretched, rest)
    bone = glob[J["LeftLeg"]] @ rest.offsets_c[J["LeftFoot"]]
    np.testing.assert_allclose(
        normalize(bone), normalize(stretched[J["LeftFoot"]] - stretched[J["LeftLeg"]]), atol=1e-9
    )
    assert PARENTS[J["LeftFoot"]] == J["LeftLeg"]


def test_pose_solver_prepare_solves_a_hop_at_once_like_one_by_one() -> None:
    rest = k.RestPose.default()
    _, pos_c = _random_pose(6, 3, rest)
    joints = k.canonical_to_runtime(pos_c).astype(np.float32)
    poses = [
        PoseFrame(i, i / 30, joints[i], np.zeros(3, np.float32), np.array([True, False])) for i in range(6)
    ]
    bad = joints[2].copy()
    bad[0, 0] = np.inf
    poses[2] = PoseFrame(2, 2 / 30, bad, np.zeros(3, np.float32), np.array([True, False]))
    frozen = k.PoseSolver(rest_frames=0)  # rest pose = the default: batch and single solves see the same rest
    frozen.prepare(poses)
    assert frozen.estimator.frames == 0
    prepared = [frozen.solve(p) for p in poses]
    assert prepared[2] is None
    single = k.PoseSolver(rest_frames=0)
    for p, got in zip(poses, prepared):
        want = single.solve(p)
        if want is None:
            assert got is None
            continue
        assert got is not None
        np.testing.assert_allclose(got.global_rot_c, want.global_rot_c, atol=1e-12)
    assert prepared[0] is frozen.solve(poses[0])  # a lookup, not a new solve
