import math

import numpy as np
import pytest
import torch
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from hoi_pipeline.geometry.boxes import (
    BOX_EDGES,
    Box,
    allocentric_to_egocentric,
    box_corners,
    box_from_points,
    box_in_axis_order,
    box_iou_3d,
    box_iou_3d_monte_carlo,
    decode_box_centre,
    egocentric_to_allocentric,
    encode_box_centre,
    metric_from_virtual_depth,
    points_in_box,
    ray_rotation,
    rotation_error_deg,
    virtual_from_metric_depth,
)
from hoi_pipeline.geometry.camera import behave_k1_intrinsics, intrinsics_matrix, resize_intrinsics
from hoi_pipeline.geometry.rotation import axis_angle_to_matrix, geodesic_angle


def rot_z(angle):
    return axis_angle_to_matrix(np.array([0.0, 0.0, angle]))


def random_rotation(seed, n=None):
    return Rotation.random(n, random_state=seed).as_matrix()


# --- corners -----------------------------------------------------------------------------------

def test_corner_order_is_the_documented_one():
    corners = box_corners(np.zeros(3), np.array([2.0, 4.0, 6.0]), np.eye(3))
    expected = [
        [-1, -2, -3], [1, -2, -3], [1, 2, -3], [-1, 2, -3],
        [-1, -2, 3], [1, -2, 3], [1, 2, 3], [-1, 2, 3],
    ]
    np.testing.assert_array_equal(corners, expected)


def test_bottom_face_counter_clockwise_from_above_and_top_above_bottom():
    corners = box_corners(np.zeros(3), np.array([1.0, 1.0, 1.0]), np.eye(3))
    x, y = corners[:4, 0], corners[:4, 1]
    signed_area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert signed_area > 0
    np.testing.assert_array_equal(corners[4:, :2], corners[:4, :2])
    assert (corners[4:, 2] > corners[:4, 2]).all()


def test_corners_of_rotated_box_have_its_volume_and_edges():
    dims = np.array([0.3, 0.5, 0.8])
    corners = box_corners(np.array([1.0, -2.0, 3.0]), dims, random_rotation(0))
    assert ConvexHull(corners).volume == pytest.approx(np.prod(dims), rel=1e-12)
    edge_lengths = np.linalg.norm(corners[BOX_EDGES[:, 1]] - corners[BOX_EDGES[:, 0]], axis=1)
    np.testing.assert_allclose(np.sort(edge_lengths), np.sort(np.repeat(dims, 4)), rtol=1e-12)
    np.testing.assert_allclose(corners.mean(0), [1.0, -2.0, 3.0], atol=1e-15)


def test_corners_torch_batched_match_numpy():
    rng = np.random.default_rng(0)
    centres, dims = rng.normal(size=(4, 3)), rng.uniform(0.1, 1, size=(4, 3))
    rotations = Rotation.random(4, random_state=1).as_matrix()
    expected = box_corners(centres, dims, rotations)
    got = box_corners(torch.tensor(centres), torch.tensor(dims), torch.tensor(rotations))
    assert isinstance(got, torch.Tensor) and got.shape == (4, 8, 3)
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-14)
    single = box_corners(centres[2], dims[2], rotations[2])
    np.testing.assert_allclose(expected[2], single, atol=1e-15)


def test_points_in_box():
    box = Box(np.array([1.0, 0.0, 0.0]), np.array([2.0, 1.0, 1.0]), rot_z(math.pi / 2))
    # Rotated by 90 deg about z: the long side now runs along y.
    points = np.array([[1.0, 0.9, 0.0], [1.9, 0.0, 0.0], [1.0, 0.0, 0.49]])
    np.testing.assert_array_equal(points_in_box(points, *box), [True, False, True])


def test_box_from_points_recovers_a_box_from_its_corners():
    rotation = random_rotation(2)
    centre, dims = np.array([0.2, -0.4, 2.0]), np.array([0.5, 0.2, 0.9])
    points = np.concatenate([box_corners(centre, dims, rotation), centre + 0.01 * np.eye(3)])
    got_centre, got_dims = box_from_points(points, rotation)
    np.testing.assert_allclose(got_centre, centre, atol=1e-12)
    np.testing.assert_allclose(got_dims, dims, atol=1e-12)


def test_box_in_axis_order_finds_the_description_of_the_box_closest_to_the_reference():
    import itertools

    rotation, dims, centre = random_rotation(5), np.array([0.5, 0.2, 0.9]), np.array([0.1, 0.2, 2.0])
    # every one of the 24 descriptions of the same box, seen from a reference turned 20 degrees
    reference = rotation @ axis_angle_to_matrix(np.radians(20.0) * np.array([0.6, 0.0, 0.8]))
    seen = 0
    for order in itertools.permutations(range(3)):
        for signs in itertools.product((-1.0, 1.0), repeat=3):
            other = rotation[:, list(order)] * np.array(signs)
            if np.linalg.det(other) < 0:
                continue
            seen += 1
            got_R, got_dims = box_in_axis_order(reference, other, dims[list(order)])
            np.testing.assert_allclose(got_R, rotation, atol=1e-12)
            np.testing.assert_allclose(got_dims, dims, atol=1e-12)
            # the same box: the same corners, as a set
            a = box_corners(centre, got_dims, got_R)
            b = box_corners(centre, dims[list(order)], other)
            assert np.allclose(np.sort(a, axis=0), np.sort(b, axis=0))
    assert seen == 24
    # a reference 90 degrees off about z takes the axes in its own order
    about_z = axis_angle_to_matrix(np.array([0.0, 0.0, np.pi / 2]))
    got_R, got_dims = box_in_axis_order(rotation @ about_z, rotation, dims)
    np.testing.assert_allclose(got_R, rotation @ about_z, atol=1e-12)
    np.testing.assert_allclose(got_dims, dims[[1, 0, 2]], atol=1e-12)


# --- IoU ---------------------------------------------------------------------------------------

def test_iou_of_identical_boxes_is_one():
    box = Box(np.array([0.1, 0.2, 3.0]), np.array([0.4, 0.5, 0.6]), random_rotation(3))
    assert box_iou_3d(box, box) == pytest.approx(1.0, abs=1e-9)
    axis_aligned = Box(np.zeros(3), np.ones(3), np.eye(3))
    assert box_iou_3d(axis_aligned, axis_aligned) == pytest.approx(1.0, abs=1e-9)


def test_iou_of_disjoint_and_touching_boxes_is_zero():
    a = Box(np.zeros(3), np.ones(3), np.eye(3))
    assert box_iou_3d(a, Box(np.array([3.0, 0.0, 0.0]), np.ones(3), random_rotation(4))) == 0.0
    assert box_iou_3d(a, Box(np.array([1.0, 0.0, 0.0]), np.ones(3), np.eye(3))) == 0.0
    assert box_iou_3d(a, Box(np.array([1.0, 1.0, 1.0]), np.ones(3), np.eye(3))) == 0.0


def test_iou_analytic_cases():
    a = Box(np.zeros(3), np.array([1.0, 2.0, 3.0]), np.eye(3))
    shifted = Box(np.array([0.5, 0.0, 1.0]), np.array([1.0, 2.0, 3.0]), np.eye(3))
    overlap = 0.5 * 2.0 * 2.0
    assert box_iou_3d(a, shifted) == pytest.approx(overlap / (2 * 6.0 - overlap), rel=1e-12)
    inner = Box(np.array([0.1, 0.2, 0.3]), np.array([0.5, 0.5, 0.5]), random_rotation(5))
    assert box_iou_3d(a, inner) == pytest.approx(0.125 / 6.0, rel=1e-12)
    # A unit cube and the same cube turned 45 deg about z intersect in an octagonal prism of
    # area 2 (sqrt 2 - 1).
    cube = Box(np.zeros(3), np.ones(3), np.eye(3))
    turned = Box(np.zeros(3), np.ones(3), rot_z(math.pi / 4))
    octagon = 2.0 * (math.sqrt(2.0) - 1.0)
    assert box_iou_3d(cube, turned) == pytest.approx(octagon / (2.0 - octagon), rel=1e-12)


def test_iou_matches_monte_carlo_on_random_boxes():
    rng = np.random.default_rng(6)
    for seed in range(15):
        a = Box(rng.normal(scale=0.1, size=3), rng.uniform(0.2, 1.0, 3), random_rotation(seed))
        b = Box(
            a.centre + rng.normal(scale=0.2, size=3),
            rng.uniform(0.2, 1.0, 3),
            random_rotation(100 + seed),
        )
        exact = box_iou_3d(a, b)
        estimate = box_iou_3d_monte_carlo(a, b, rng, n_samples=50_000)
        assert exact == pytest.approx(estimate, abs=0.01), seed
        assert box_iou_3d(b, a) == pytest.approx(exact, abs=1e-12)


# --- allocentric / egocentric ----------------------------------------------------------------

def test_ray_rotation_turns_optical_axis_onto_ray_minimally():
    rays = np.array([[0.3, -0.2, 1.0], [-2.0, 1.0, 0.5], [0.0, 0.0, 4.0]])
    rotations = ray_rotation(rays)
    units = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    np.testing.assert_allclose(rotations[..., 2], units, atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(rotations), 1.0, atol=1e-12)
    np.testing.assert_allclose(rotations.swapaxes(-1, -2) @ rotations, [np.eye(3)] * 3, atol=1e-12)
    np.testing.assert_allclose(rotations[2], np.eye(3), atol=1e-15)
    # The smallest rotation has its axis along z x ray, and its angle is the angle z-ray.
    axes = np.cross([0.0, 0.0, 1.0], rays[:2])
    np.testing.assert_allclose(np.einsum("nij,nj->ni", rotations[:2], axes), axes, atol=1e-12)
    angles = geodesic_angle(np.eye(3), rotations)
    np.testing.assert_allclose(angles, np.arccos(units[:, 2]), atol=1e-12)


def test_allocentric_egocentric_round_trip_numpy_and_torch():
    rotations = Rotation.random(6, random_state=7).as_matrix()
    centres = np.random.default_rng(8).normal(size=(6, 3)) + [0.0, 0.0, 4.0]
    ego = allocentric_to_egocentric(rotations, centres)
    np.testing.assert_allclose(egocentric_to_allocentric(ego, centres), rotations, atol=1e-12)
    ego_torch = allocentric_to_egocentric(
        torch.tensor(rotations, dtype=torch.float32), torch.tensor(centres, dtype=torch.float32)
    )
    np.testing.assert_allclose(ego_torch.numpy(), ego, atol=1e-5)


def test_same_allocentric_rotation_keeps_orientation_relative_to_the_ray():
    # The box axis that faces the camera (allocentric -z) points back along the ray wherever
    # the box is in the image.
    for centre in ([0.0, 0.0, 3.0], [1.5, -0.8, 2.0], [-2.0, 1.0, 1.0]):
        ego = allocentric_to_egocentric(np.eye(3), np.array(centre))
        towards_camera = -np.array(centre) / np.linalg.norm(centre)
        np.testing.assert_allclose(ego @ [0.0, 0.0, -1.0], towards_camera, atol=1e-12)


# --- virtual depth and centre -------------------------------------------------------------------

def test_virtual_depth_round_trip():
    z_virtual = virtual_from_metric_depth(2.7, 600.0)
    assert metric_from_virtual_depth(z_virtual, 600.0) == pytest.approx(2.7)
    assert metric_from_virtual_depth(3.0, 512.0) == pytest.approx(3.0)


def test_virtual_depth_does_not_depend_on_the_original_image_resolution():
    centre = np.array([0.3, 0.1, 2.5])
    net_size = (512, 384)
    targets = []
    for original_size in ((2048, 1536), (1024, 768), (640, 480)):
        K_original = behave_k1_intrinsics(*original_size)
        K_net = resize_intrinsics(K_original, original_size, net_size)
        uv, z_virtual = encode_box_centre(centre, K_net)
        targets.append(np.r_[uv, z_virtual])
        np.testing.assert_allclose(decode_box_centre(uv, z_virtual, K_net), centre, atol=1e-12)
    np.testing.assert_allclose(targets, np.broadcast_to(targets[0], (3, 3)), rtol=1e-12)


def test_virtual_depth_is_the_same_for_the_same_image_from_another_focal():
    # A fronto-parallel (flat) box seen at depth z with focal f gives exactly the image of the
    # same box at depth z f2/f seen with focal f2: its virtual depth must be the same.
    dims = np.array([0.4, 0.3, 0.0])
    results = []
    for focal, depth in ((500.0, 2.0), (1000.0, 4.0)):
        K = intrinsics_matrix(focal, focal, 256.0, 192.0)
        centre = np.array([0.2, -0.1, depth])
        corners_px = (K @ box_corners(centre, dims, np.eye(3)).T).T
        uv, z_virtual = encode_box_centre(centre, K)
        results.append((corners_px[:, :2] / corners_px[:, 2:], uv, z_virtual))
    np.testing.assert_allclose(results[0][0], results[1][0], rtol=1e-12)
    np.testing.assert_allclose(results[0][1], results[1][1], rtol=1e-12)
    assert results[0][2] == pytest.approx(results[1][2], rel=1e-12)


def test_encode_decode_centre_batched_torch():
    K = torch.tensor(behave_k1_intrinsics(512, 384)).expand(5, 3, 3)
    centres = torch.tensor(np.random.default_rng(9).normal(size=(5, 3)) + [0.0, 0.0, 3.0])
    uv, z_virtual = encode_box_centre(centres, K)
    assert uv.shape == (5, 2) and z_virtual.shape == (5,)
    torch.testing.assert_close(decode_box_centre(uv, z_virtual, K), centres)


# --- rotation error with symmetry --------------------------------------------------------------

def test_rotation_error_without_symmetry_is_the_geodesic_angle():
    gt = random_rotation(10)
    pred = gt @ axis_angle_to_matrix(np.array([0.1, 0.2, 0.0]))
    expected = math.degrees(math.hypot(0.1, 0.2))
    assert rotation_error_deg(pred, gt) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    "turn_deg, expected",
    [
        (180.0, {"none": 180.0, "z2": 0.0, "z4": 0.0, "zinf": 0.0, "full": 0.0}),
        (90.0, {"none": 90.0, "z2": 90.0, "z4": 0.0, "zinf": 0.0, "full": 0.0}),
        (30.0, {"none": 30.0, "z2": 30.0, "z4": 30.0, "zinf": 0.0, "full": 0.0}),
        (135.0, {"none": 135.0, "z2": 45.0, "z4": 45.0, "zinf": 0.0, "full": 0.0}),
    ],
)
def test_rotation_error_modulo_symmetry_about_box_z(turn_deg, expected):
    gt = random_rotation(11)
    pred = gt @ rot_z(math.radians(turn_deg))
    for symmetry, error in expected.items():
        assert rotation_error_deg(pred, gt, symmetry) == pytest.approx(error, abs=1e-9), symmetry


def test_rotation_error_symmetric_objects_still_see_tilt():
    gt = random_rotation(12)
    tilt = axis_angle_to_matrix(np.array([math.radians(10.0), 0.0, 0.0]))
    tilted = gt @ rot_z(math.radians(180.0)) @ tilt
    assert rotation_error_deg(tilted, gt, "z2") == pytest.approx(10.0, abs=1e-9)
    assert rotation_error_deg(tilted, gt, "zinf") == pytest.approx(10.0, abs=1e-9)
    assert rotation_error_deg(tilted, gt, "full") == 0.0


def test_rotation_error_zinf_is_the_minimum_over_all_turns_about_z():
    preds, gts = random_rotation(13, n=5), random_rotation(14, n=5)
    turns = axis_angle_to_matrix(np.linspace(0.0, 2 * math.pi, 3601)[:, None] * np.eye(3)[2])
    brute = np.degrees(geodesic_angle(preds[:, None], gts[:, None] @ turns[None]).min(axis=1))
    np.testing.assert_allclose(rotation_error_deg(preds, gts, "zinf"), brute, atol=0.01)


def test_rotation_error_torch_batched_and_unknown_symmetry():
    preds, gts = random_rotation(15, n=4), random_rotation(16, n=4)
    for symmetry in ("none", "z2", "z4", "zinf", "full"):
        got = rotation_error_deg(torch.tensor(preds), torch.tensor(gts), symmetry)
        assert got.shape == (4,)
        expected = rotation_error_deg(preds, gts, symmetry)
        np.testing.assert_allclose(got.numpy(), expected, atol=1e-10)
    with pytest.raises(ValueError, match="unknown symmetry"):
        rotation_error_deg(preds, gts, "mirror")
