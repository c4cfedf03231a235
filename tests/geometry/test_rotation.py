import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from hoi_pipeline.geometry.rotation import (
    axis_angle_to_matrix,
    geodesic_angle,
    matrix_to_rotation_6d,
    heading_angle,
    mean_rotation,
    rotation_6d_to_matrix,
)


def random_rotations(n, seed=0):
    return Rotation.random(n, random_state=seed).as_matrix()


def test_6d_round_trip_numpy_and_torch():
    rotations = random_rotations(50)
    back = rotation_6d_to_matrix(matrix_to_rotation_6d(rotations))
    np.testing.assert_allclose(back, rotations, atol=1e-12)
    batched = torch.tensor(rotations.reshape(5, 10, 3, 3), dtype=torch.float32)
    back_torch = rotation_6d_to_matrix(matrix_to_rotation_6d(batched))
    assert back_torch.dtype == torch.float32 and back_torch.shape == (5, 10, 3, 3)
    torch.testing.assert_close(back_torch, batched, atol=1e-5, rtol=0)


def test_6d_layout_is_first_two_columns():
    rotation = random_rotations(1)[0]
    expected = np.r_[rotation[:, 0], rotation[:, 1]]
    np.testing.assert_array_equal(matrix_to_rotation_6d(rotation), expected)


def test_6d_gram_schmidt_of_arbitrary_vectors():
    d6 = np.random.default_rng(1).normal(size=(100, 6)) * 3.0
    rotations = rotation_6d_to_matrix(d6)
    identity = [np.eye(3)] * 100
    np.testing.assert_allclose(rotations.swapaxes(-1, -2) @ rotations, identity, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-12)
    first = d6[:, :3] / np.linalg.norm(d6[:, :3], axis=1, keepdims=True)
    np.testing.assert_allclose(rotations[:, :, 0], first, atol=1e-12)
    # The second column stays in the plane of the two input vectors.
    normal = np.cross(d6[:, :3], d6[:, 3:])
    np.testing.assert_allclose((rotations[:, :, 1] * normal).sum(1), 0.0, atol=1e-9)


def test_6d_gradcheck():
    generator = torch.Generator().manual_seed(0)
    d6 = torch.randn(4, 6, dtype=torch.float64, generator=generator, requires_grad=True)
    assert torch.autograd.gradcheck(rotation_6d_to_matrix, (d6,))


def test_axis_angle_matches_scipy():
    rng = np.random.default_rng(2)
    axis_angles = np.concatenate(
        [rng.normal(size=(50, 3)), 1e-5 * rng.normal(size=(5, 3)), [[0.0, 0.0, math.pi]]]
    )
    expected = Rotation.from_rotvec(axis_angles).as_matrix()
    np.testing.assert_allclose(axis_angle_to_matrix(axis_angles), expected, atol=1e-12)


def test_axis_angle_analytic_quarter_turn_about_z():
    rotation = axis_angle_to_matrix(np.array([0.0, 0.0, math.pi / 2]))
    np.testing.assert_allclose(rotation @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


def test_axis_angle_gradient_is_finite_and_right_at_zero():
    zero = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    rotation = axis_angle_to_matrix(zero)
    torch.testing.assert_close(rotation, torch.eye(3, dtype=torch.float64))
    # d R / d w_z at 0 is the generator of rotations about z.
    (gradient,) = torch.autograd.grad(rotation[1, 0], zero)
    torch.testing.assert_close(gradient, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
    tiny = torch.tensor([1e-4, -2e-4, 3e-4], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (tiny,))


@pytest.mark.parametrize("angle", [0.0, 1e-7, 0.3, 2.0, math.pi - 1e-7, math.pi])
def test_geodesic_angle_of_rotations_about_an_axis(angle):
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    base = random_rotations(1, seed=3)[0]
    rotation = base @ axis_angle_to_matrix(angle * axis)
    measured = geodesic_angle(base, rotation)
    # arccos((tr - 1) / 2) would be off by ~1e-8 at 1e-7 rad; the atan2 form is exact-ish.
    assert measured == pytest.approx(angle, abs=1e-12)
    assert geodesic_angle(rotation, base) == pytest.approx(angle, abs=1e-12)


def test_geodesic_angle_batched_matches_scipy_and_torch():
    a, b = random_rotations(20, seed=4), random_rotations(20, seed=5)
    expected = (Rotation.from_matrix(a).inv() * Rotation.from_matrix(b)).magnitude()
    np.testing.assert_allclose(geodesic_angle(a, b), expected, atol=1e-12)
    got = geodesic_angle(torch.tensor(a), torch.tensor(b))
    torch.testing.assert_close(got, torch.tensor(expected))


def test_geodesic_angle_gradient_finite_at_identity():
    rotation = torch.eye(3, dtype=torch.float64, requires_grad=True)
    angle = geodesic_angle(rotation, torch.eye(3, dtype=torch.float64))
    (gradient,) = torch.autograd.grad(angle, rotation)
    assert torch.isfinite(gradient).all()


def test_mean_rotation_of_two_rotations_is_the_geodesic_midpoint():
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    Ra, Rb = axis_angle_to_matrix(axis * 0.2), axis_angle_to_matrix(axis * 1.0)
    np.testing.assert_allclose(mean_rotation(Ra, Rb), axis_angle_to_matrix(axis * 0.6), atol=1e-12)
    np.testing.assert_allclose(mean_rotation(Rb, Ra), mean_rotation(Ra, Rb), atol=1e-12)



def test_heading_angle_is_the_signed_turn_about_up_whatever_the_vertical_parts():
    rng = np.random.default_rng(3)
    up = rng.normal(size=(6, 3))
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    a = rng.normal(size=(6, 3))
    theta = rng.uniform(-3.1, 3.1, 6)
    b = (axis_angle_to_matrix(up * theta[:, None]) @ a[..., None])[..., 0]
    # lengths and components along up do not matter
    np.testing.assert_allclose(heading_angle(a * 3 + up * 2, b - up * 5, up), theta, atol=1e-9)
    np.testing.assert_allclose(heading_angle(b, a, up), -theta, atol=1e-9)
    z = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(heading_angle([1.0, 0, 0], [0, 1.0, 0], z), np.pi / 2)  # counter-clockwise from +z
    np.testing.assert_allclose(abs(heading_angle([1.0, 0, 0], [-1.0, 0, 0.3], z)), np.pi)
