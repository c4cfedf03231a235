import numpy as np
import pytest
import torch

from hoi_pipeline.geometry.camera import (
    backproject,
    behave_k1_intrinsics,
    crop_intrinsics,
    intrinsics_matrix,
    look_at,
    pixel_rays,
    project_points,
    resize_intrinsics,
)

K = intrinsics_matrix(600.0, 610.0, 320.5, 239.5)


def test_project_analytic_and_backproject_round_trip():
    points = np.array([[0.0, 0.0, 2.0], [0.5, -0.25, 2.0], [1.0, 1.0, 4.0]])
    uv = project_points(points, K)
    np.testing.assert_allclose(uv[0], [320.5, 239.5])
    np.testing.assert_allclose(uv[1], [320.5 + 150.0, 239.5 - 76.25])
    np.testing.assert_allclose(backproject(uv, points[:, 2], K), points, atol=1e-12)


def test_project_torch_with_per_image_intrinsics():
    points = torch.rand(2, 5, 3, dtype=torch.float64)
    points[..., 2] += 1.0
    Ks = torch.tensor(np.stack([K, 2.0 * K - np.diag([0.0, 0.0, 1.0])]))
    uv = project_points(points, Ks[:, None])
    assert uv.shape == (2, 5, 2)
    np.testing.assert_allclose(uv[1].numpy(), project_points(points[1].numpy(), Ks[1].numpy()))
    torch.testing.assert_close(backproject(uv, points[..., 2], Ks[:, None]), points)


def test_backproject_broadcasts_a_scalar_depth():
    points = backproject(np.array([[320.5, 239.5], [920.5, 239.5]]), 1.0, K)
    np.testing.assert_allclose(points, [[0, 0, 1], [1, 0, 1]])


def test_pixel_rays_at_pixel_centres():
    rays = pixel_rays(K, height=4, width=6)
    assert rays.shape == (2, 4, 6) and rays.dtype == np.float32
    row, column = 3, 5
    expected = backproject(np.array([column, row], dtype=float), 1.0, K)[:2]
    np.testing.assert_allclose(rays[:, row, column], expected, rtol=1e-6)
    assert (np.diff(rays[0], axis=1) > 0).all() and (np.diff(rays[0], axis=0) == 0).all()
    assert (np.diff(rays[1], axis=0) > 0).all() and (np.diff(rays[1], axis=1) == 0).all()


def test_resize_maps_pixel_centres_like_image_resizing():
    point = np.array([0.3, -0.2, 1.7])
    uv = project_points(point, K)
    scale_x, scale_y = 0.25, 0.5
    resized = resize_intrinsics(K, (640, 480), (160, 240))
    np.testing.assert_allclose(
        project_points(point, resized),
        [scale_x * (uv[0] + 0.5) - 0.5, scale_y * (uv[1] + 0.5) - 0.5],
    )
    # The left edge of the image (u = -0.5) stays the left edge.
    image_corner = backproject(np.array([-0.5, -0.5]), 1.0, K)
    assert project_points(image_corner, resized) == pytest.approx([-0.5, -0.5])
    np.testing.assert_allclose(resize_intrinsics(K, (640, 480), (640, 480)), K)


def test_crop_then_resize_intrinsics():
    cropped = crop_intrinsics(K, 100, 50)
    point = np.array([0.1, 0.2, 3.0])
    np.testing.assert_allclose(project_points(point, cropped), project_points(point, K) - [100, 50])
    torch.testing.assert_close(crop_intrinsics(torch.tensor(K), 100, 50), torch.tensor(cropped))


def test_behave_k1_intrinsics():
    expected = intrinsics_matrix(979.784, 979.840, 1018.952, 779.486)
    np.testing.assert_allclose(behave_k1_intrinsics(), expected)
    half = behave_k1_intrinsics(1024, 768)
    np.testing.assert_allclose(half[[0, 1], [0, 1]], [489.892, 489.920])
    np.testing.assert_allclose(half[[0, 1], [2, 2]], [0.5 * 1019.452 - 0.5, 0.5 * 779.986 - 0.5])


def test_look_at_is_an_opencv_camera_with_world_z_up():
    eye, target = np.array([1.0, -3.0, 1.2]), np.array([0.0, 0.0, 0.8])
    R_cw, t_cw = look_at(eye, target)
    np.testing.assert_allclose(R_cw @ R_cw.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R_cw) == pytest.approx(1.0)
    np.testing.assert_allclose(R_cw @ eye + t_cw, 0.0, atol=1e-12)
    target_cam = R_cw @ target + t_cw
    np.testing.assert_allclose(target_cam[:2], 0.0, atol=1e-12)
    assert target_cam[2] > 0
    # World up goes up in the image (-y in OpenCV) and, looking towards +Y, world +X is right.
    above = R_cw @ (target + [0.0, 0.0, 0.1]) + t_cw
    assert above[1] < 0
    R_front, _ = look_at([0.0, -3.0, 1.0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(R_front, [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)


def test_look_at_straight_down_the_up_axis_is_an_error():
    with pytest.raises(ValueError, match="parallel"):
        look_at([0.0, 0.0, 3.0], [0.0, 0.0, 0.0])
