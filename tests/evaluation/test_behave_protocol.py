"""The BEHAVE scoring protocol on cases with known answers."""

import numpy as np
import pytest
import trimesh

from hoi_pipeline.geometry.boxes import box_corners
from hoi_pipeline.geometry.procrustes import Similarity, apply_similarity
from hoi_pipeline.geometry.rotation import axis_angle_to_matrix
from hoi_pipeline.evaluation.behave_protocol import GTSurface, alignment_kind, body_alignment, box_mesh, mesh_distance
from hoi_pipeline.evaluation.report import report_markdown
from hoi_pipeline.evaluation.summary import summarise


def test_body_alignment_undoes_a_similarity_and_moves_the_object_with_it():
    rng = np.random.default_rng(0)
    gt_body = rng.normal(size=(500, 3))
    R = axis_angle_to_matrix(np.array([0.2, -0.4, 0.3]))
    truth = Similarity(1.3, R, np.array([0.5, -0.1, 2.0]))
    inverse = Similarity(1 / 1.3, R.T, -(R.T @ truth.translation) / 1.3)
    pred_body = apply_similarity(gt_body, inverse)  # the reconstruction, off by a similarity
    found = body_alignment(pred_body, gt_body)
    np.testing.assert_allclose(apply_similarity(pred_body, found), gt_body, atol=1e-9)

    sphere = trimesh.creation.icosphere(3, radius=0.2)
    gt_obj = (np.asarray(sphere.vertices), np.asarray(sphere.faces))
    pred_obj = (apply_similarity(gt_obj[0], inverse), gt_obj[1])
    aligned = mesh_distance(pred_obj, gt_obj, np.random.default_rng(1), transform=found)
    unaligned = mesh_distance(pred_obj, gt_obj, np.random.default_rng(1))
    # two samplings of the same surface differ by sampling noise alone (~0.7 cm at 10k points here)
    noise = mesh_distance(gt_obj, gt_obj, np.random.default_rng(1))["chamfer_cm"]
    assert aligned["chamfer_cm"] == pytest.approx(noise, abs=0.05)
    assert unaligned["chamfer_cm"] > 10 * noise
    assert aligned["fscore"] == pytest.approx(1.0)


def test_chamfer_of_offset_planes_is_twice_the_gap():
    plane = trimesh.creation.box((1.0, 1.0, 1e-6))
    a = (np.asarray(plane.vertices), np.asarray(plane.faces))
    b = (a[0] + [0.0, 0.0, 0.03], a[1])
    d = mesh_distance(a, b, np.random.default_rng(0), n=20_000)
    assert d["chamfer_cm"] == pytest.approx(6.0, abs=0.15)  # 3 cm each way, summed


def test_bodies_of_different_topologies_are_aligned_by_icp():
    """An SMPL-like GT body against an Anny-like reconstruction: no vertex correspondence, so the
    similarity comes from the surfaces (a body-sized asymmetric blob, refined to other vertices)."""
    blob = trimesh.creation.icosphere(3, radius=1.0)
    gt_body = np.asarray(blob.vertices) * [0.25, 0.15, 0.85] + [0.0, 0.0, 3.0]
    gt_body[gt_body[:, 0] > 0.1] += [0.05, 0.1, 0.0]  # an arm forward: no symmetry to slide along
    finer = trimesh.Trimesh(gt_body, blob.faces, process=False).subdivide()  # other vertices, same surface
    R = axis_angle_to_matrix(np.array([0.05, -0.08, 0.04]))
    off = Similarity(1.04, R, np.array([0.06, -0.03, 0.12]))
    pred_body = apply_similarity(np.asarray(finer.vertices), off)
    assert alignment_kind(pred_body, gt_body) == "icp" and alignment_kind(gt_body, gt_body) == "vertex"
    found = body_alignment(pred_body, gt_body, finer.faces, blob.faces)
    residual = np.linalg.norm(apply_similarity(pred_body, found) - np.asarray(finer.vertices), axis=1)
    before = np.linalg.norm(pred_body - np.asarray(finer.vertices), axis=1)
    # the offset moved the body by 27-43 cm; ICP on surface samples undoes it to the millimetres
    # that two samplings of one surface allow
    assert before.min() > 0.1 and residual.mean() < 0.005 and residual.max() < 0.01


def test_box_mesh_is_a_closed_outward_box():
    R = axis_angle_to_matrix(np.array([0.0, 0.0, 0.7]))
    v, f = box_mesh(np.array([1.0, 2.0, 3.0]), np.array([0.4, 0.2, 0.1]), R)
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.volume == pytest.approx(0.008, rel=1e-9)  # > 0: the faces wind outward
    # the box is where it was asked for: corners against geometry/boxes', centre, turned by R
    corners = box_corners(np.array([1.0, 2.0, 3.0]), np.array([0.4, 0.2, 0.1]), R)
    np.testing.assert_allclose(np.sort(v, 0), np.sort(corners, 0), atol=1e-12)
    np.testing.assert_allclose(m.center_mass, [1.0, 2.0, 3.0], atol=1e-12)
    local = (v - [1.0, 2.0, 3.0]) @ R  # back in the box frame: the half-extents along each axis
    np.testing.assert_allclose(np.abs(local), np.tile([0.2, 0.1, 0.05], (8, 1)), atol=1e-12)
    outward = (m.triangles_center - [1.0, 2.0, 3.0]) * m.face_normals
    assert (outward.sum(1) > 0).all()


def test_summarise_splits_by_visibility_and_category_and_counts_failures():
    rows = [
        {"chamfer_cm": 2.0, "visibility": 0.9, "category": "stool"},
        {"chamfer_cm": 4.0, "visibility": 0.5, "category": "stool"},
        {"chamfer_cm": 9.0, "visibility": 0.1, "category": "yogaball"},
        {"chamfer_cm": None, "visibility": 0.2, "category": "yogaball"},
    ]
    s = summarise(rows)
    assert s["mean"] == pytest.approx(5.0) and s["std"] == pytest.approx(np.std([2, 4, 9]))
    assert s["vis_ge_30"] == pytest.approx(3.0) and s["vis_lt_30"] == pytest.approx(9.0)
    assert s["failed"] == 1 and s["by_category"]["stool"]["mean"] == pytest.approx(3.0)
    md = report_markdown("t", "gt", {"ours": s, "box": s}, human=summarise([{"chamfer_cm": 4.5, "visibility": 1.0,
                                                                             "category": "stool"}]))
    assert "| ours | 5.0 ± 2.9 | 3.0 | 9.0 | 1 |" in md
    assert "| stool | 3.0 ± 1.0 | 3.0 ± 1.0 |" in md and "| yogaball | 9.0 ± 0.0 | 9.0 ± 0.0 |" in md
    assert "Human Chamfer (cm): 4.5 ± 0.0" in md


def test_the_shared_gt_samples_give_exactly_the_numbers_of_scoring_mesh_distance():
    gt = trimesh.creation.icosphere(2, radius=0.3)
    gt = (np.asarray(gt.vertices) + [0.0, 0.0, 2.0], np.asarray(gt.faces))
    t = Similarity(0.9, axis_angle_to_matrix(np.array([0.0, 0.4, 0.1])), np.array([0.05, 0.0, 0.1]))
    surface = GTSurface(*gt, [3, 7], 4000, 0.05)
    for pred, transform in ((trimesh.creation.box((0.5, 0.4, 0.3)), None), (trimesh.creation.capsule(0.3, 0.2), t),
                            (trimesh.creation.icosphere(1, radius=0.25), t)):
        pred = (np.asarray(pred.vertices) + [0.0, 0.1, 2.0], np.asarray(pred.faces))
        ours = surface.distance(pred, transform)
        ref = mesh_distance(pred, gt, np.random.default_rng([3, 7]), transform, 4000, 0.05)
        assert ours["chamfer_cm"] == pytest.approx(ref["chamfer_cm"], rel=1e-12)
        assert ours["fscore"] == pytest.approx(ref["fscore"], rel=1e-12)
        assert ours == ref  # bit for bit


def test_a_registered_gt_body_is_named_registered_and_other_topologies_icp():
    from hoi_pipeline.data.behave import REGISTRATION_RESIDUAL
    from hoi_pipeline.evaluation.behave_protocol import score_alignment

    pred = np.zeros((2, 13718, 3))
    synthetic = {"human_vertices": np.zeros((2, 13718, 3))}
    assert score_alignment(pred, synthetic) == "vertex"
    assert score_alignment(pred, {**synthetic, REGISTRATION_RESIDUAL: np.ones(2)}) == "registered"
    assert score_alignment(pred, {"human_vertices": np.zeros((2, 6890, 3)), REGISTRATION_RESIDUAL: np.ones(2)}) == "icp"


def test_the_other_box_mode_command_is_none_off_behave(tmp_path):
    import json

    from hoi_pipeline.evaluation.behave_protocol import other_box_mode_command

    folder = tmp_path / "dataset" / "abc"
    folder.mkdir(parents=True)
    (folder / "manifest.json").write_text(json.dumps({"stage": "dataset", "params": {"source": "synthetic"}, "inputs": {}}))
    assert other_box_mode_command({"dataset": folder}, {"protocol": "behave"}, "gt") is None
