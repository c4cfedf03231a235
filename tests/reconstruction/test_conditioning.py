"""Per-cell conditioning: cell grid against the SDF grid and a naive per-cell computation,
projected extents against geometry/, feature sampling conventions, pose encoding, orders."""

import math

import numpy as np
import pytest
import torch

from hoi_pipeline.reconstruction import conditioning as C
from hoi_pipeline.geometry.boxes import box_corners
from hoi_pipeline.geometry.camera import intrinsics_matrix, project_points
from hoi_pipeline.geometry.rotation import axis_angle_to_matrix
from hoi_pipeline.geometry.sdf import grid_around_box


def _box(seed=0):
    rng = np.random.default_rng(seed)
    centre = np.array([0.1, -0.2, 2.5]) + rng.normal(0, 0.1, 3)
    dims = rng.uniform(0.3, 0.9, 3)
    R = axis_angle_to_matrix(rng.normal(0, 1.0, 3))
    return centre, dims, np.asarray(R, dtype=np.float64)


K_NP = intrinsics_matrix(300.0, 310.0, 160.0, 118.0)
IMAGE_SIZE = (320, 240)


def test_cube_side_is_largest_dim_times_padding():
    dims = torch.tensor([[0.2, 0.5, 0.3], [1.0, 0.1, 0.1]])
    assert torch.allclose(C.cube_side(dims, 1.1), torch.tensor([0.55, 1.1]))


@pytest.mark.parametrize("k", [2, 3, 4])
def test_cell_centres_match_naive_loop_and_the_sdf_grid(k):
    centre, dims, R = _box(k)
    padding = 1.2
    side = float(np.max(dims)) * padding
    got = C.cell_centres(torch.tensor(centre), torch.tensor(R), side, k).numpy()
    assert got.shape == (k ** 3, 3)
    naive = np.zeros((k, k, k, 3))
    for i in range(k):
        for j in range(k):
            for l in range(k):
                p = (np.array([i, j, l]) + 0.5) / k * side - side / 2
                naive[i, j, l] = R @ p + centre
    np.testing.assert_allclose(got, naive.reshape(-1, 3), atol=1e-12)
    # The shape prior's SDF grid at resolution k: same cube, same [i, j, k] <-> (x, y, z) order.
    grid = grid_around_box(dims, k, padding).points()  # (k, k, k, 3) box frame
    np.testing.assert_allclose(got, grid.reshape(-1, 3) @ R.T + centre, atol=1e-12)


def test_cell_centres_batch_and_float32():
    boxes = [_box(s) for s in range(3)]
    centre = torch.tensor(np.stack([b[0] for b in boxes]), dtype=torch.float32)
    R = torch.tensor(np.stack([b[2] for b in boxes]), dtype=torch.float32)
    side = C.cube_side(torch.tensor(np.stack([b[1] for b in boxes]), dtype=torch.float32), 1.1)
    got = C.cell_centres(centre, R, side, 3)
    assert got.shape == (3, 27, 3) and got.dtype == torch.float32
    for b in range(3):
        torch.testing.assert_close(got[b], C.cell_centres(centre[b], R[b], side[b], 3))


def test_cell_corners_and_rects_match_geometry_per_cell():
    k = 3
    centre, dims, R = _box(7)
    side = float(np.max(dims)) * 1.1
    t = lambda a: torch.tensor(a, dtype=torch.float64)  # noqa: E731
    corners = C.cell_corners(t(centre), t(R), side, k).numpy()
    rects = C.cell_rects(t(centre), t(R), side, k, t(K_NP)).numpy()
    centres = C.cell_centres(t(centre), t(R), side, k).numpy()
    assert corners.shape == (k ** 3, 8, 3) and rects.shape == (k ** 3, 4)
    for m in range(k ** 3):
        expect = box_corners(centres[m], np.full(3, side / k), R)  # corner order of boxes.py
        np.testing.assert_allclose(corners[m], expect, atol=1e-12)
        uv = project_points(expect, K_NP)
        np.testing.assert_allclose(rects[m], [*uv.min(0), *uv.max(0)], atol=1e-9)
    # The cells tile the cube: corners of all cells span exactly the cube's corners.
    cube = box_corners(centre, np.full(3, side), R)
    np.testing.assert_allclose(corners.reshape(-1, 3).min(0), cube.min(0), atol=1e-12)
    np.testing.assert_allclose(corners.reshape(-1, 3).max(0), cube.max(0), atol=1e-12)


def test_rects_stay_finite_when_the_box_crosses_the_camera_plane():
    rects = C.cell_rects(torch.tensor([0.0, 0.0, 0.1]), torch.eye(3), 1.0, 2, torch.tensor(K_NP))
    assert torch.isfinite(rects).all()
    feats = C.sample_cell_features(torch.ones(1, 2, 8, 8), rects[None].float(), IMAGE_SIZE)
    assert torch.isfinite(feats).all()


def _rects_inside(n=20, seed=0):
    g = torch.Generator().manual_seed(seed)
    lo = torch.rand(1, n, 2, generator=g) * torch.tensor([200.0, 150.0]) + 20
    size = torch.rand(1, n, 2, generator=g) * 60 + 1
    return torch.cat([lo, lo + size], -1)


def test_sampling_a_constant_map_returns_the_constant():
    fmap = torch.full((1, 5, 30, 40), 0.0) + torch.arange(5.0)[None, :, None, None]
    out = C.sample_cell_features(fmap, _rects_inside(), IMAGE_SIZE, n=3)
    assert out.shape == (1, 20, 5)
    torch.testing.assert_close(out, torch.arange(5.0).expand(1, 20, 5))


@pytest.mark.parametrize("stride", [1, 4, 8])
def test_sampling_uses_the_pixel_centre_convention_at_any_stride(stride):
    """A map whose value at each feature pixel is that pixel's image coordinate (u or v):
    bilinear samples of a linear function average to the rectangle's centre."""
    W, H = IMAGE_SIZE
    w, h = W // stride, H // stride
    u = stride * torch.arange(w, dtype=torch.float64) + (stride - 1) / 2
    v = stride * torch.arange(h, dtype=torch.float64) + (stride - 1) / 2
    fmap = torch.stack([u[None, :].expand(h, w), v[:, None].expand(h, w)])[None]
    rects = _rects_inside().double()
    out = C.sample_cell_features(fmap, rects, IMAGE_SIZE, n=4)
    centre = (rects[..., :2] + rects[..., 2:]) / 2
    torch.testing.assert_close(out, centre, atol=1e-9, rtol=0)


def test_sampling_outside_the_image_reads_zero_and_batches_are_separate():
    fmap = torch.stack([torch.ones(1, 10, 10), 2 * torch.ones(1, 10, 10)])  # (2, 1, 10, 10)
    rects = torch.tensor([[[-500.0, -500.0, -400.0, -400.0], [10.0, 10.0, 50.0, 50.0]]]).expand(2, 2, 4)
    out = C.sample_cell_features(fmap, rects, (100, 100))
    torch.testing.assert_close(out[..., 0], torch.tensor([[0.0, 1.0], [0.0, 2.0]]))


def test_fourier_features_layout():
    x = torch.tensor([[0.25, -0.5]])
    f = C.fourier_features(x, 2)
    assert f.shape == (1, C.fourier_dim(2, 2)) == (1, 10)
    ang = [math.pi * 0.25, 2 * math.pi * 0.25, -math.pi * 0.5, -2 * math.pi * 0.5]
    expect = [0.25, -0.5] + [math.sin(a) for a in ang] + [math.cos(a) for a in ang]
    torch.testing.assert_close(f[0], torch.tensor(expect))
    assert C.fourier_features(x, 3, include_input=False).shape == (1, 12)


def test_joint_distances_and_pose_features_match_naive():
    g = torch.Generator().manual_seed(1)
    centres = torch.randn(2, 8, 3, generator=g, dtype=torch.float64)
    joints = torch.randn(2, 5, 3, generator=g, dtype=torch.float64)
    d = C.joint_distances(centres, joints)
    assert d.shape == (2, 8, 5)
    for b in range(2):
        for m in range(8):
            for j in range(5):
                assert abs(d[b, m, j] - np.linalg.norm(centres[b, m] - joints[b, j])) < 1e-12
    p = C.pose_features(centres, joints, n_freqs=3, scale=2.0)
    assert p.shape == (2, 8, 5 * 7)
    torch.testing.assert_close(p[..., :5], d / 2.0)
    # sin block is (joint, frequency) joint-major: frequency 0 of joint j at 5 + 3 j.
    torch.testing.assert_close(p[..., 5:20:3], torch.sin(math.pi * d / 2.0))
    torch.testing.assert_close(p[..., 21:35:3], torch.cos(2 * math.pi * d / 2.0))


def test_object_conditions_shapes():
    centre, dims, R = _box(3)
    B, k = 2, 3
    t = lambda a: torch.tensor(np.stack([a] * B), dtype=torch.float32)  # noqa: E731
    img, pose = C.object_conditions(torch.ones(B, 6, 30, 40), IMAGE_SIZE, t(K_NP), t(centre), t(R),
                                    C.cube_side(t(dims), 1.1), k, torch.zeros(B, 4, 3), n_samples=2, pose_freqs=2)
    assert img.shape == (B, 27, 6) and pose.shape == (B, 27, 4 * 5)
    torch.testing.assert_close(img, torch.ones_like(img))  # the box projects inside the image


def test_object_conditions_read_each_cells_rectangle_and_its_centres_distances_to_the_joints():
    """The two inputs are wired to the right cells: image features sampled in each cell's own
    projected rectangle of a non-constant map, pose features of each cell's own centre against
    non-zero joints at a non-unit pose scale (each part is tested against a naive reference)."""
    centre, dims, R = _box(3)
    B, k = 2, 3
    t = lambda a: torch.tensor(np.stack([a] * B), dtype=torch.float32)  # noqa: E731
    g = torch.Generator().manual_seed(0)
    fmap = torch.randn(B, 6, 30, 40, generator=g)
    joints = torch.randn(B, 4, 3, generator=g) * 0.3 + t(centre)[:, None]
    side = C.cube_side(t(dims), 1.1)
    img, pose = C.object_conditions(fmap, IMAGE_SIZE, t(K_NP), t(centre), t(R), side, k, joints, n_samples=2,
                                    pose_freqs=2, pose_scale=0.5)
    rects = C.cell_rects(t(centre), t(R), side, k, t(K_NP))
    torch.testing.assert_close(img, C.sample_cell_features(fmap, rects, IMAGE_SIZE, 2))
    torch.testing.assert_close(pose, C.pose_features(C.cell_centres(t(centre), t(R), side, k), joints, 2, 0.5))
    assert not torch.allclose(img[:, 0], img[:, -1])  # opposite corner cells read other pixels
    assert not torch.allclose(pose, C.pose_features(C.cell_centres(t(centre), t(R), side, k), joints, 2, 1.0))


def test_orders():
    raster = C.generation_order("raster", 3, 2)
    assert raster.shape == (2, 27) and (raster == torch.arange(27)).all()
    a = C.generation_order("random", 3, 4, torch.Generator().manual_seed(5))
    b = C.generation_order("random", 3, 4, torch.Generator().manual_seed(5))
    c = C.generation_order("random", 3, 4, torch.Generator().manual_seed(6))
    assert (a == b).all() and not (a == c).all()
    assert (a.sort(1).values == torch.arange(27)).all()  # permutations
    assert not (a[0] == a[1]).all()  # one per row
    with pytest.raises(ValueError, match="Generator"):
        C.generation_order("random", 3, 1)
    with pytest.raises(ValueError, match="unknown"):
        C.generation_order("spiral", 3, 1)
    codes = torch.randint(0, 100, (4, 27), generator=torch.Generator().manual_seed(0))
    tokens = C.to_generation_order(codes, a)
    assert tokens[1, 3] == codes[1, a[1, 3]]
    assert (C.to_cell_order(tokens, a) == codes).all()
