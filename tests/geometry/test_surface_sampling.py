import numpy as np
import pytest
import trimesh

from hoi_pipeline.geometry.surface_sampling import nearest_neighbour_distances, nearest_tree, sample_surface
from hoi_pipeline.geometry.sdf import EmptyMeshError, signed_distance


def naive_nn(query, reference):
    return np.sqrt(((query[:, None, :] - reference[None, :, :]) ** 2).sum(-1)).min(1)


def test_nearest_neighbours_match_a_naive_reference():
    rng = np.random.default_rng(0)
    pred, gt = rng.normal(size=(300, 3)), rng.normal(size=(200, 3)) + 0.3
    np.testing.assert_allclose(
        nearest_neighbour_distances(pred, gt), naive_nn(pred, gt), atol=1e-12
    )


def test_the_tuned_tree_gives_exactly_scipys_default_distances():
    """nearest_tree only trades leaf size and node boxes for speed: distances bit for bit."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(1)
    box = trimesh.creation.box((0.5, 0.4, 0.3))
    sphere = trimesh.creation.icosphere(3, radius=0.25)
    gt = sample_surface(box.vertices, box.faces, 5000, rng)
    pred = sample_surface(sphere.vertices, sphere.faces, 5000, rng) + [0.2, -0.1, 0.15]  # some cm off
    fast = nearest_tree(gt).query(pred)[0]
    assert np.array_equal(fast, cKDTree(gt).query(pred)[0])
    np.testing.assert_allclose(fast[:500], naive_nn(pred[:500], gt), atol=1e-12)


def test_sampling_is_seeded_and_on_the_surface():
    mesh = trimesh.creation.icosphere(subdivisions=2)
    a = sample_surface(mesh.vertices, mesh.faces, 1000, np.random.default_rng(1))
    b = sample_surface(mesh.vertices, mesh.faces, 1000, np.random.default_rng(1))
    c = sample_surface(mesh.vertices, mesh.faces, 1000, np.random.default_rng(2))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert np.abs(signed_distance(a, mesh.vertices, mesh.faces)).max() < 1e-12


def test_sampling_is_uniform_over_area():
    # Two disjoint triangles with areas 1 and 3 and a zero-area one between them.
    vertices = np.array(
        [[0, 0, 0], [1, 0, 0], [0, 2, 0], [5, 0, 0], [8, 0, 0], [5, 2, 0]]
        + [[9, 0, 0], [10, 0, 0], [11, 0, 0]],
        dtype=float,
    )
    faces = np.array([[0, 1, 2], [6, 7, 8], [3, 4, 5]])
    samples = sample_surface(vertices, faces, 40_000, np.random.default_rng(3))
    on_small = samples[:, 0] < 2
    assert on_small.mean() == pytest.approx(0.25, abs=0.01)
    assert not ((samples[:, 0] > 8.5) & (samples[:, 1] == 0)).any()
    # Uniform within a triangle: its centroid is the sample mean.
    np.testing.assert_allclose(samples[on_small].mean(0), vertices[:3].mean(0), atol=0.01)
    # And the fraction in a sub-triangle equals its area fraction: the corner triangle cut at
    # half of each edge holds a quarter of the area.
    corner = samples[on_small]
    assert ((corner[:, 0] + corner[:, 1] / 2) < 0.5).mean() == pytest.approx(0.25, abs=0.015)


def test_sampling_an_empty_mesh_is_an_error():
    with pytest.raises(EmptyMeshError):
        sample_surface(np.zeros((0, 3)), np.zeros((0, 3), int), 10, np.random.default_rng(0))
