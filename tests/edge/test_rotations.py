"""Rotation helpers against SciPy (oracle), and Unity's Euler convention from its definition."""

from __future__ import annotations

import numpy as np
import pytest

import edge.orientation
from edge import rotations as r

Rotation = pytest.importorskip("scipy.spatial.transform").Rotation


@pytest.mark.parametrize("order", ["ZYX", "YXZ", "XYZ", "ZXY", "XZY", "YZX"])
def test_euler_from_matrix_matches_scipy_and_roundtrips(order: str) -> None:
    m = Rotation.random(200, random_state=3).as_matrix()
    e = r.euler_from_matrix(m, order)
    np.testing.assert_allclose(r.matrix_from_euler(e, order), m, atol=1e-12)
    np.testing.assert_allclose(e, Rotation.from_matrix(m).as_euler(order), atol=1e-9)  # intrinsic upper-case


def test_euler_from_matrix_gimbal_lock_still_roundtrips() -> None:
    m = r.matrix_from_euler(np.array([[0.3, np.pi / 2, -0.4], [1.0, -np.pi / 2, 0.2]]), "ZYX")
    np.testing.assert_allclose(r.matrix_from_euler(r.euler_from_matrix(m, "ZYX"), "ZYX"), m, atol=1e-9)


def test_unity_euler_deg_inverts_quaternion_euler_definition() -> None:
    # Unity: Quaternion.Euler(x, y, z) rotates z about Z, then x about X, then y about Y.
    x, y, z = 30.0, 200.0, -45.0
    rx, ry, rz = (r.axis_rotations(a, np.deg2rad(v)) for a, v in ((0, x), (1, y), (2, z)))
    np.testing.assert_allclose(r.unity_euler_deg(ry @ rx @ rz), [x, y % 360, z % 360], atol=1e-9)


def test_quat_from_matrix_matches_scipy_with_w_positive() -> None:
    rot = Rotation.random(500, random_state=4)
    q = r.quat_from_matrix(rot.as_matrix())
    ref = rot.as_quat()[:, [3, 0, 1, 2]]
    ref *= np.sign(ref[:, :1])
    np.testing.assert_allclose(q, ref, atol=1e-12)
    np.testing.assert_allclose(r.matrix_from_quat(q), rot.as_matrix(), atol=1e-12)


def test_quat_multiply_matches_scipy_and_orientation_reexports_it() -> None:
    a, b = Rotation.random(2, random_state=5)
    q = r.quat_multiply(a.as_quat()[[3, 0, 1, 2]], b.as_quat()[[3, 0, 1, 2]])
    np.testing.assert_allclose(r.matrix_from_quat(np.array(q)), (a * b).as_matrix(), atol=1e-12)
    assert edge.orientation.quat_multiply is r.quat_multiply


def test_shortest_arc_kabsch_and_frame_rotation_map_their_vectors() -> None:
    rng = np.random.default_rng(6)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    rot = r.shortest_arc(a, b)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", rot, r.normalize(a)), r.normalize(b), atol=1e-12)
    flip = r.shortest_arc(np.array([[0.0, 1, 0]]), np.array([[0.0, -1, 0]]))[0]
    np.testing.assert_allclose(flip @ [0, 1, 0], [0, -1, 0], atol=1e-12)
    assert np.linalg.det(flip) == pytest.approx(1.0)
    true = Rotation.random(random_state=7).as_matrix()
    pts = rng.normal(size=(4, 3))
    np.testing.assert_allclose(r.kabsch(pts, pts @ true.T), true, atol=1e-12)
    f = r.frame_rotation(b[0], a[0], np.array([0.0, -1, 0]), np.array([1.0, 0, 0]))
    np.testing.assert_allclose(f @ [0, -1, 0], r.normalize(b[0]), atol=1e-12)
    assert np.linalg.det(f) == pytest.approx(1.0)


def test_cross_and_norm_match_numpy() -> None:
    a, b = np.random.default_rng(8).normal(size=(2, 7, 3))
    np.testing.assert_allclose(r.cross(a, b), np.cross(a, b), atol=1e-15)
    np.testing.assert_allclose(r.norm(a), np.linalg.norm(a, axis=-1), atol=1e-15)
