import numpy as np
import pytest
import torch
from scipy.linalg import orthogonal_procrustes
from scipy.spatial.transform import Rotation

from hoi_pipeline.geometry.procrustes import Similarity, apply_similarity, similarity_icp, similarity_procrustes


def test_recovers_a_known_similarity():
    rng = np.random.default_rng(0)
    source = rng.normal(size=(50, 3))
    truth = Similarity(1.7, Rotation.random(random_state=1).as_matrix(), np.array([0.3, -2.0, 5.0]))
    found = similarity_procrustes(source, apply_similarity(source, truth))
    assert found.scale == pytest.approx(truth.scale, abs=1e-6)
    np.testing.assert_allclose(found.rotation, truth.rotation, atol=1e-6)
    np.testing.assert_allclose(found.translation, truth.translation, atol=1e-6)


def test_never_returns_a_reflection():
    source = np.random.default_rng(2).normal(size=(30, 3))
    mirrored = source * [1.0, 1.0, -1.0]
    found = similarity_procrustes(source, mirrored)
    assert np.linalg.det(found.rotation) == pytest.approx(1.0)
    # An unconstrained orthogonal fit would be the (exact) reflection; ours must be worse.
    residual = np.linalg.norm(apply_similarity(source, found) - mirrored)
    assert residual > 1e-3


def test_noisy_fit_matches_scipy_rotation_and_least_squares_optimality():
    rng = np.random.default_rng(3)
    source = rng.normal(size=(100, 3))
    truth = Similarity(0.8, Rotation.random(random_state=4).as_matrix(), np.array([1.0, 2.0, 3.0]))
    target = apply_similarity(source, truth) + 0.01 * rng.normal(size=source.shape)
    found = similarity_procrustes(source, target)
    # scipy's orthogonal Procrustes on centred points gives the same rotation (no reflection here).
    rotation_t, _ = orthogonal_procrustes(source - source.mean(0), target - target.mean(0))
    np.testing.assert_allclose(found.rotation, rotation_t.T, atol=1e-10)
    best = np.sum((apply_similarity(source, found) - target) ** 2)
    for scale in (found.scale * 0.99, found.scale * 1.01):
        translation = target.mean(0) - scale * found.rotation @ source.mean(0)
        worse = Similarity(scale, found.rotation, translation)
        assert np.sum((apply_similarity(source, worse) - target) ** 2) > best


def test_apply_similarity_torch_matches_numpy():
    rotation = Rotation.random(random_state=5).as_matrix()
    transform = Similarity(2.0, rotation, np.array([0.0, 1.0, 0.0]))
    points = np.random.default_rng(6).normal(size=(7, 3))
    got = apply_similarity(torch.tensor(points), transform)
    np.testing.assert_allclose(got.numpy(), apply_similarity(points, transform), atol=1e-14)


def test_degenerate_inputs_are_errors():
    with pytest.raises(ValueError, match="coincide"):
        similarity_procrustes(np.ones((5, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="point sets"):
        similarity_procrustes(np.zeros((5, 3)), np.zeros((4, 3)))


def _asymmetric_surface(n: int, seed: int) -> np.ndarray:
    """n area-uniform points on a 1 m box with a smaller box on one corner (no symmetry)."""
    import trimesh

    from hoi_pipeline.geometry.surface_sampling import sample_surface

    corner = trimesh.transformations.translation_matrix((0.4, 0.2, 0.3))
    parts = [trimesh.creation.box((1.0, 0.5, 0.3)), trimesh.creation.box((0.3, 0.2, 0.4), transform=corner)]
    mesh = trimesh.util.concatenate(parts)
    return sample_surface(mesh.vertices, mesh.faces, n, np.random.default_rng(seed))


def test_icp_recovers_a_similarity_between_two_samplings_of_one_surface():
    truth = Similarity(1.05, Rotation.from_rotvec(np.deg2rad(8.0) * np.array([0.3, 0.9, 0.3]) / np.linalg.norm(
        [0.3, 0.9, 0.3])).as_matrix(), np.array([0.05, -0.03, 0.1]))
    source = _asymmetric_surface(3000, seed=1)
    target = apply_similarity(_asymmetric_surface(2500, seed=2), truth)  # other points: no correspondence
    found = similarity_icp(source, target)
    assert abs(found.scale - truth.scale) < 0.01
    angle = np.degrees(np.arccos(np.clip((np.trace(found.rotation.T @ truth.rotation) - 1) / 2, -1, 1)))
    assert angle < 0.5
    probe = _asymmetric_surface(500, seed=3)
    assert np.abs(apply_similarity(probe, found) - apply_similarity(probe, truth)).max() < 0.01  # metres


def test_icp_of_a_cloud_onto_its_own_transform_is_that_transform():
    truth = Similarity(0.9, Rotation.from_rotvec([0.05, -0.1, 0.08]).as_matrix(), np.array([0.2, 0.0, -0.1]))
    source = _asymmetric_surface(2000, seed=4)
    found = similarity_icp(source, apply_similarity(source, truth))
    np.testing.assert_allclose(found.rotation, truth.rotation, atol=1e-6)
    np.testing.assert_allclose([found.scale, *found.translation], [truth.scale, *truth.translation], atol=1e-6)


def test_icp_refuses_degenerate_inputs():
    with pytest.raises(ValueError, match="coincide"):
        similarity_icp(np.ones((5, 3)), np.random.default_rng(0).normal(size=(5, 3)))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        similarity_icp(np.ones((5, 2)), np.ones((5, 3)))
