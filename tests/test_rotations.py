"""The one rotation convention and its conversions at the PyBullet and viser boundaries."""

from __future__ import annotations

import math

import numpy as np
import pybullet

from grasp_studio.grasp import Grasp
from grasp_studio.rotations import (
    matrix_to_pose7,
    matrix_to_wxyz,
    pose7_to_matrix,
    pose_to_pybullet,
    pybullet_to_pose7,
    wxyz_to_matrix,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
    yaw_matrix,
)


def random_grasp(rng: np.random.Generator) -> Grasp:
    return Grasp.from_directions(rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), 0.05)


def test_yaw_turns_x_toward_y() -> None:
    np.testing.assert_allclose(yaw_matrix(math.pi / 2) @ [1.0, 0, 0], [0, 1, 0], atol=1e-15)


def test_quaternion_orders_and_matrices_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        pose = random_grasp(rng).pose()
        wxyz = matrix_to_wxyz(pose[:3, :3])
        assert math.isclose(float(np.linalg.norm(wxyz)), 1.0)
        np.testing.assert_allclose(wxyz_to_matrix(wxyz), pose[:3, :3], atol=1e-12)
        np.testing.assert_array_equal(xyzw_to_wxyz(wxyz_to_xyzw(wxyz)), wxyz)
        np.testing.assert_allclose(pose7_to_matrix(matrix_to_pose7(pose)), pose, atol=1e-12)


def test_a_quaternion_is_normalised_before_it_becomes_a_matrix() -> None:
    # viser's camera reports a quaternion that is unit only to float32 precision.
    rotation = wxyz_to_matrix(np.array([0.3, -0.5, 0.2, 0.7]))
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(wxyz_to_matrix(matrix_to_wxyz(rotation)), rotation, atol=1e-12)


def test_identity_is_w_first() -> None:
    np.testing.assert_array_equal(matrix_to_wxyz(np.eye(3)), [1.0, 0, 0, 0])


def test_pybullet_boundary_speaks_pybullets_order() -> None:
    rng = np.random.default_rng(1)
    for _ in range(10):
        pose = random_grasp(rng).pose()
        position, xyzw = pose_to_pybullet(pose)
        matrix = np.asarray(pybullet.getMatrixFromQuaternion(xyzw)).reshape(3, 3)
        np.testing.assert_allclose(matrix, pose[:3, :3], atol=1e-6)
        np.testing.assert_allclose(
            pose7_to_matrix(pybullet_to_pose7(position, xyzw)), pose, atol=1e-12
        )
