import numpy as np
import pytest
import torch
import trimesh

from hoi_pipeline.geometry.sdf import (
    DegenerateMeshError,
    EmptyMeshError,
    denormalise_points,
    grid_around_box,
    normalise_points,
    signed_distance,
    truncate_sdf,
    unit_cube_normalisation,
    unit_sphere_normalisation,
)


def box_sdf(points, half):
    """Closed-form SDF of an axis-aligned box centred at the origin."""
    q = np.abs(points) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(-1), 0.0)


def test_grid_voxel_centres_and_index_order():
    grid = grid_around_box([0.2, 0.5, 0.3], resolution=10, padding=1.2, centre=(1.0, 2.0, 3.0))
    assert grid.side == pytest.approx(0.6) and grid.voxel_size == pytest.approx(0.06)
    points = grid.points()
    assert points.shape == (10, 10, 10, 3)
    np.testing.assert_allclose(points[0, 0, 0], np.array([1.0, 2.0, 3.0]) - 0.3 + 0.03)
    np.testing.assert_allclose(points[-1, -1, -1], np.array([1.0, 2.0, 3.0]) + 0.3 - 0.03)
    np.testing.assert_allclose(points[1, 0, 0] - points[0, 0, 0], [0.06, 0, 0])
    np.testing.assert_allclose(points[0, 0, 1] - points[0, 0, 0], [0, 0, 0.06])
    np.testing.assert_allclose(points.reshape(-1, 3).mean(0), grid.centre)


def test_box_sdf_matches_closed_form_exactly():
    # A box mesh is exact, so distances must match to round-off (libigl's raw fast-winding
    # output is off by the winding number's approximation error; see sdf.py).
    extents = np.array([0.4, 0.3, 0.5])
    mesh = trimesh.creation.box(extents=extents).subdivide()
    points = grid_around_box(extents, 12, 1.5).points().reshape(-1, 3)
    sdf = signed_distance(points, mesh.vertices, mesh.faces)
    np.testing.assert_allclose(sdf, box_sdf(points, extents / 2), atol=1e-12)


def test_sphere_sdf_within_half_a_voxel_and_the_mesh_tolerance():
    radius = 0.5
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    grid = grid_around_box([2 * radius] * 3, 16, 1.4)
    points = grid.points().reshape(-1, 3)
    sdf = signed_distance(points, mesh.vertices, mesh.faces)
    analytic = np.linalg.norm(points, axis=1) - radius
    # The polyhedron lies between its inscribed radius and the sphere.
    inscribed = np.abs((mesh.face_normals * mesh.triangles_center).sum(1)).min()
    assert np.abs(sdf - analytic).max() <= min(radius - inscribed, grid.voxel_size / 2) + 1e-12
    assert (np.sign(sdf) == np.sign(analytic))[np.abs(analytic) > radius - inscribed].all()


def test_open_topped_box_signs_by_winding_number():
    mesh = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    walls_and_bottom = mesh.faces[mesh.face_normals[:, 2] < 0.5]
    open_top = trimesh.Trimesh(mesh.vertices, walls_and_bottom, process=False)
    assert not open_top.is_watertight and len(open_top.faces) == 10
    inside_cavity = np.array([[0.0, 0.0, -0.3], [0.3, -0.3, -0.2], [0.0, 0.0, 0.0]])
    well_outside = np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, -2.0], [1.5, 1.5, 1.5]])
    points = np.concatenate([inside_cavity, well_outside])
    sdf = signed_distance(points, open_top.vertices, open_top.faces)
    assert (sdf[:3] < 0).all() and (sdf[3:] > 0).all()
    np.testing.assert_allclose(sdf[:3], [-0.2, -0.2, -0.5])


@pytest.mark.parametrize(
    "vertices, faces, error, message",
    [
        (np.zeros((0, 3)), np.zeros((0, 3), int), EmptyMeshError, "empty"),
        (np.eye(3), np.zeros((0, 3), int), EmptyMeshError, "empty"),
        ([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], [[0, 1, 2]], DegenerateMeshError, "non-finite"),
        ([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], DegenerateMeshError, "zero surface area"),
        (np.zeros((3, 3)), [[0, 1, 2]], DegenerateMeshError, "zero surface area"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1e30, 0, 0]], [[0, 1, 2]], DegenerateMeshError,
         r"zero surface area for its size \(0\.5 for an extent of 1e\+30\): .* or a vertex far from the rest"),
        (np.eye(3), [[0, 1, 3]], DegenerateMeshError, "face indices"),
    ],
)
def test_empty_and_degenerate_meshes_raise(vertices, faces, error, message):
    with pytest.raises(error, match=message):
        signed_distance(np.zeros((1, 3)), vertices, faces)


def test_truncation_numpy_and_torch():
    values = np.array([-1.0, -0.1, 0.0, 0.3])
    np.testing.assert_array_equal(truncate_sdf(values, 0.2), [-0.2, -0.1, 0.0, 0.2])
    expected = torch.tensor([-0.2, -0.1, 0.0, 0.2], dtype=torch.float64)
    torch.testing.assert_close(truncate_sdf(torch.tensor(values), 0.2), expected)


def test_unit_cube_normalisation_round_trip():
    vertices = np.random.default_rng(0).uniform([1, 2, 3], [1.5, 2.2, 4.0], size=(200, 3))
    normalisation = unit_cube_normalisation(vertices)
    normalised = normalise_points(vertices, normalisation)
    np.testing.assert_allclose((normalised.min(0) + normalised.max(0)) / 2, 0.0, atol=1e-12)
    assert np.ptp(normalised, axis=0).max() == pytest.approx(1.0)
    np.testing.assert_allclose(denormalise_points(normalised, normalisation), vertices, atol=1e-12)


def test_unit_sphere_normalisation_uses_the_area_weighted_centroid():
    # A box whose +x face is finely triangulated: the vertex mean moves towards +x, the
    # surface centroid does not.
    box = trimesh.creation.box(extents=(2.0, 1.0, 1.0))
    plus_x = box.face_normals[:, 0] > 0.5
    fine = trimesh.Trimesh(box.vertices, box.faces[plus_x]).subdivide().subdivide()
    mesh = trimesh.util.concatenate([trimesh.Trimesh(box.vertices, box.faces[~plus_x]), fine])
    mesh.apply_translation([5.0, 0.0, 0.0])
    assert mesh.vertices.mean(0)[0] > 5.2
    normalisation = unit_sphere_normalisation(mesh.vertices, mesh.faces)
    np.testing.assert_allclose(normalisation.centre, [5.0, 0.0, 0.0], atol=1e-12)
    assert normalisation.scale == pytest.approx(np.sqrt(1.0 + 0.25 + 0.25))
    normalised = normalise_points(torch.tensor(mesh.vertices), normalisation)
    assert torch.linalg.vector_norm(normalised, dim=1).max().item() == pytest.approx(1.0)



def test_box_signed_distance_matches_the_closed_form_inside_on_and_outside():
    from hoi_pipeline.geometry.sdf import box_signed_distance

    h = np.array([0.5, 0.2, 0.1])
    pts = np.array([[0, 0, 0], [0.5, 0, 0], [0.7, 0, 0], [0.8, 0.6, 0], [0.6, 0.3, 0.2], [0.45, 0.0, 0.05]])
    want = [-0.1, 0.0, 0.2, np.hypot(0.3, 0.4), np.linalg.norm([0.1, 0.1, 0.1]), -0.05]
    np.testing.assert_allclose(box_signed_distance(pts, h), want, atol=1e-12)
    # against a naive reference: distance to densely sampled box surface, sign from containment
    rng = np.random.default_rng(0)
    p = rng.uniform(-1, 1, (200, 3))
    u = np.linspace(-1, 1, 41)
    faces = []
    for axis in range(3):
        a, b = np.meshgrid(u, u, indexing="ij")
        for sign in (-1, 1):
            f = np.zeros((a.size, 3))
            others = [i for i in range(3) if i != axis]
            f[:, axis] = sign
            f[:, others[0]], f[:, others[1]] = a.ravel(), b.ravel()
            faces.append(f * h)
    surface = np.concatenate(faces)
    naive = np.linalg.norm(p[:, None] - surface[None], axis=-1).min(1)
    inside = (np.abs(p) <= h).all(1)
    naive = np.where(inside, -naive, naive)
    np.testing.assert_allclose(box_signed_distance(p, h), naive, atol=0.02)  # sampling step 0.025
