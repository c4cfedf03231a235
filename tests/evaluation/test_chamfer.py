"""The one Chamfer and F-score implementation (evaluation/chamfer.py) on cases with known answers."""

import numpy as np
import pytest
import trimesh

from hoi_pipeline.evaluation.chamfer import (NORMALISED_FSCORES, chamfer_cm_and_fscore, chamfer_m, fscore_at,
                                             nearest_distances, normalised_fscores, normalised_scale,
                                             point_to_mesh_chamfer_cm)
from hoi_pipeline.geometry.surface_sampling import nearest_tree, sample_surface


def naive_nn(query, reference):
    return np.sqrt(((query[:, None, :] - reference[None, :, :]) ** 2).sum(-1)).min(1)


def test_chamfer_and_fscore_match_a_naive_reference():
    rng = np.random.default_rng(0)
    pred, gt = rng.normal(size=(300, 3)), rng.normal(size=(200, 3)) + 0.3
    expected = naive_nn(pred, gt).mean() + naive_nn(gt, pred).mean()
    assert chamfer_m(pred, gt) == pytest.approx(expected, rel=1e-12)
    threshold = 0.3
    precision = (naive_nn(pred, gt) <= threshold).mean()
    recall = (naive_nn(gt, pred) <= threshold).mean()
    expected_f = 2 * precision * recall / (precision + recall)
    assert fscore_at(pred, gt, threshold) == pytest.approx(expected_f)


def test_parallel_planes_at_distance_d_give_2d():
    d = 0.07
    xs, ys = np.meshgrid(np.linspace(0, 1, 20), np.linspace(0, 1, 20))
    plane = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    other = plane + [0.0, 0.0, d]
    assert chamfer_m(plane, other) == pytest.approx(2 * d)
    assert chamfer_m(plane, plane) == 0.0
    assert fscore_at(plane, other, d / 2) == 0.0
    assert fscore_at(plane, other, 2 * d) == 1.0


def test_the_one_pass_numbers_are_the_separate_ones_bit_for_bit_with_or_without_a_kept_tree():
    rng = np.random.default_rng(2)
    pred, gt = rng.normal(size=(500, 3)), rng.normal(size=(400, 3)) + 0.2
    both = chamfer_cm_and_fscore(pred, gt, 0.25)
    assert {k: both[k] for k in ("chamfer_cm", "fscore")} == {"chamfer_cm": 100.0 * chamfer_m(pred, gt),
                                                             "fscore": fscore_at(pred, gt, 0.25)}
    assert chamfer_cm_and_fscore(pred, gt, 0.25, nearest_tree(gt)) == both
    assert chamfer_cm_and_fscore(pred, gt, 0.25, nearest_tree(gt), normalised_scale(gt)) == both
    to_gt, to_pred = nearest_distances(pred, gt)
    np.testing.assert_allclose(to_gt, naive_nn(pred, gt), atol=1e-12)
    np.testing.assert_allclose(to_pred, naive_nn(gt, pred), atol=1e-12)


def test_the_normalised_fscore_counts_distances_in_twice_the_gt_radius_strictly_below_the_threshold():
    xs, ys = np.meshgrid(np.linspace(0, 1, 20), np.linspace(0, 1, 20))
    plane = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    assert normalised_scale(plane) == pytest.approx(2 * np.sqrt(0.5))  # corners are 0.707 from the centroid
    d = 0.02  # every nearest distance between the planes: 0.02 / 1.414 = 1.41 % of the unit
    f = chamfer_cm_and_fscore(plane + [0.0, 0.0, d], plane, 0.05)
    assert [f[k] for k in NORMALISED_FSCORES] == [0.0, 1.0, 1.0]
    assert f["fscore"] == 1.0
    # at the threshold exactly: HDM's normalised score does not count it, the metric one does
    at = np.array([0.02])
    assert normalised_fscores(at, at, 1.0)["fscore_normalised_2pct"] == 0.0
    assert fscore_at(np.zeros((1, 3)), np.array([[0.0, 0.0, 0.05]]), 0.05) == 1.0


def test_point_to_mesh_chamfer_has_no_sampling_floor():
    """Two planes 3 cm apart: every sample is exactly 3 cm from the other mesh, so the point-to-mesh
    Chamfer is 6 cm, while the point-to-point one of the same samples sits above it."""
    plane = trimesh.creation.box((1.0, 1.0, 1e-6))
    a = (np.asarray(plane.vertices), np.asarray(plane.faces))
    b = (a[0] + [0.0, 0.0, 0.03], a[1])
    exact = point_to_mesh_chamfer_cm(*a, *b, 2000, np.random.default_rng(0))
    assert exact == pytest.approx(6.0, abs=1e-4)
    rng = np.random.default_rng(0)
    p, q = sample_surface(*a, 2000, rng), sample_surface(*b, 2000, rng)
    assert 100.0 * chamfer_m(p, q) > exact + 0.1


def test_point_to_mesh_chamfer_is_exact_at_real_scale():
    rng = np.random.default_rng(0)
    inner = trimesh.creation.icosphere(subdivisions=4, radius=0.30)
    outer = trimesh.creation.icosphere(subdivisions=4, radius=0.32)
    assert point_to_mesh_chamfer_cm(inner.vertices, inner.faces, inner.vertices, inner.faces, 2000, rng) < 1e-6
    # Concentric spheres 2 cm apart: 2 cm each way (up to the polyhedra's facets).
    d = point_to_mesh_chamfer_cm(inner.vertices, inner.faces, outer.vertices, outer.faces, 2000, rng)
    assert d == pytest.approx(4.0, abs=0.1)


def test_kept_point_sets_give_the_brute_force_distances_bit_for_bit_in_any_query_order():
    from hoi_pipeline.evaluation.chamfer import PointSet, pair_distances

    rng = np.random.default_rng(5)
    for n, m in ((1, 7), (257, 1000), (3000, 2500)):
        pred, gt = rng.normal(size=(n, 3)), rng.normal(size=(m, 3)) * 0.5 + 0.1
        a, b = pair_distances(PointSet(pred), PointSet(gt))
        np.testing.assert_allclose(a, naive_nn(pred, gt), rtol=0, atol=1e-12)
        np.testing.assert_allclose(b, naive_nn(gt, pred), rtol=0, atol=1e-12)
        ref = nearest_distances(pred, gt)  # scipy queried in the input order
        assert np.array_equal(a, ref[0]) and np.array_equal(b, ref[1])
        for workers in (2, -1):
            assert np.array_equal(PointSet(pred, workers).distances_to(PointSet(gt)), ref[0])


def test_pair_numbers_of_kept_sets_are_the_one_pass_numbers():
    from hoi_pipeline.evaluation.chamfer import PointSet, pair_distances, pair_numbers

    rng = np.random.default_rng(6)
    pred, gt = rng.normal(size=(800, 3)) * 0.1, rng.normal(size=(600, 3)) * 0.1 + 0.02
    gt_set = PointSet(gt)
    assert pair_numbers(*pair_distances(PointSet(pred), gt_set), 0.05, normalised_scale(gt)) == \
        chamfer_cm_and_fscore(pred, gt, 0.05)
    tree = gt_set.tree
    pair_distances(PointSet(pred + 0.01), gt_set)
    assert gt_set.tree is tree  # built once, kept for the next pair


def test_chamfer_below_a_bound_is_the_chamfer_or_none_and_stops_early():
    from hoi_pipeline.evaluation.chamfer import PointSet, chamfer_cm_below

    rng = np.random.default_rng(7)
    pred, gt = rng.normal(size=(5000, 3)), rng.normal(size=(4000, 3)) + 0.3
    exact = 100.0 * (naive_nn(pred, gt).mean() + naive_nn(gt, pred).mean())
    assert chamfer_cm_below(PointSet(pred), PointSet(gt), exact + 1e-6) == 100.0 * chamfer_m(pred, gt)
    assert chamfer_cm_below(PointSet(pred), PointSet(gt), exact * (1 + 1e-9)) == pytest.approx(exact, rel=1e-12)
    assert chamfer_cm_below(PointSet(pred), PointSet(gt), exact) is None  # not below: equal
    assert chamfer_cm_below(PointSet(pred), PointSet(gt), exact * (1 - 1e-9)) is None

    class Counting(PointSet):
        """Counts the points queried against its tree."""
        queried = 0

        @property
        def tree(self):
            outer, tree = self, PointSet.tree.fget(self)

            class Tree:
                indices = tree.indices

                def query(self, x, workers=1):
                    outer.queried += len(x)
                    return tree.query(x, workers=workers)
            return Tree()

    # pred -> gt alone reaches the bound: gt's points are never queried against pred's tree
    near = Counting(pred)
    assert chamfer_cm_below(near, PointSet(pred + 10.0), 100.0) is None and near.queried == 0
    # pred -> gt is 0, gt -> pred ~4 m (half the points ~8 m off): the running sum passes 0.8 m
    # after two of the 8 shares
    near = Counting(pred)
    both = np.concatenate([pred, pred + [0.0, 0.0, 10.0]])
    assert chamfer_cm_below(near, PointSet(both), 80.0) is None
    assert near.queried == int(np.isin((np.arange(len(both)) // 64) % 8, (0, 1)).sum())
    assert chamfer_cm_below(PointSet(pred), PointSet(both), 600.0) == 100.0 * chamfer_m(pred, both)

    # analytic: two parallel unit planes 7 cm apart, Chamfer 14 cm
    xs, ys = np.meshgrid(np.linspace(0, 1, 30), np.linspace(0, 1, 30))
    plane = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    assert chamfer_cm_below(PointSet(plane), PointSet(plane + [0.0, 0.0, 0.07]), 15.0) == pytest.approx(14.0)
    assert chamfer_cm_below(PointSet(plane), PointSet(plane + [0.0, 0.0, 0.07]), 14.0 - 1e-9) is None
