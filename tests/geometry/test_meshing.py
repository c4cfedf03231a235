import numpy as np
import pytest
import trimesh

from hoi_pipeline.geometry.meshing import NoSurfaceError, sdf_to_mesh
from hoi_pipeline.geometry.sdf import grid_around_box, signed_distance


def sphere_sdf(grid, centre, radius):
    return np.linalg.norm(grid.points() - centre, axis=-1) - radius


def signed_volume(vertices, faces):
    v = vertices[faces]
    return np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0


@pytest.mark.parametrize("level", [0.0, 0.02])
def test_sphere_sdf_gives_a_sphere_of_the_right_radius_in_metric_coordinates(level):
    centre, radius = np.array([1.0, -2.0, 0.5]), 0.3
    grid = grid_around_box([2 * radius] * 3, 32, 1.3, centre=centre)
    vertices, faces = sdf_to_mesh(sphere_sdf(grid, centre, radius), level, grid)
    assert vertices.dtype == np.float64 and faces.dtype == np.int64
    distances = np.linalg.norm(vertices - centre, axis=1)
    # Linear interpolation of a smooth SDF: a small fraction of a voxel.
    np.testing.assert_allclose(distances, radius + level, atol=0.05 * grid.voxel_size)
    # Outward winding: positive enclosed volume, close to the sphere's.
    sphere_volume = 4 / 3 * np.pi * (radius + level) ** 3
    assert signed_volume(vertices, faces) == pytest.approx(sphere_volume, rel=0.02)


def test_mesh_of_a_box_sdf_reproduces_the_box():
    extents = np.array([0.4, 0.2, 0.3])
    box = trimesh.creation.box(extents=extents)
    grid = grid_around_box(extents, 24, 1.2)
    sdf = signed_distance(grid.points().reshape(-1, 3), box.vertices, box.faces).reshape((24,) * 3)
    vertices, faces = sdf_to_mesh(sdf, 0.0, grid)
    np.testing.assert_allclose(vertices.min(0), -extents / 2, atol=grid.voxel_size / 2)
    np.testing.assert_allclose(vertices.max(0), extents / 2, atol=grid.voxel_size / 2)
    assert signed_volume(vertices, faces) == pytest.approx(np.prod(extents), rel=0.05)


@pytest.mark.parametrize(
    "values",
    [
        np.full((8, 8, 8), 0.1),
        np.full((8, 8, 8), -0.1),
        # Crosses zero, but one value is NaN.
        np.where(np.arange(512) == 100, np.nan, np.linspace(-1, 1, 512)).reshape(8, 8, 8),
    ],
    ids=["all positive", "all negative", "nan"],
)
def test_no_surface_is_an_error(values):
    grid = grid_around_box([1.0, 1.0, 1.0], 8, 1.2)
    with pytest.raises(NoSurfaceError):
        sdf_to_mesh(values, 0.0, grid)


def test_level_outside_the_values_is_no_surface_and_wrong_shape_is_an_error():
    grid = grid_around_box([1.0, 1.0, 1.0], 8, 1.2)
    sdf = sphere_sdf(grid, np.zeros(3), 0.3)
    with pytest.raises(NoSurfaceError):
        sdf_to_mesh(sdf, sdf.max() + 0.1, grid)
    with pytest.raises(ValueError, match="shape"):
        sdf_to_mesh(sdf[:-1], 0.0, grid)
