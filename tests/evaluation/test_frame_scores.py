"""score's numbers of one frame (evaluation/frame_scores.py) on a frame built by hand."""

import numpy as np
import pytest

from hoi_pipeline.evaluation import behave_protocol
from hoi_pipeline.evaluation.frame_scores import score_frame


def test_score_frame_aligns_the_object_with_the_body_procrustes_only_in_predicted_mode():
    import trimesh

    from hoi_pipeline.geometry.procrustes import Similarity, apply_similarity
    from hoi_pipeline.geometry.rotation import axis_angle_to_matrix

    body = trimesh.creation.icosphere(2, radius=0.3)
    gt_body = np.asarray(body.vertices) * [1.0, 2.5, 0.8] + [0.0, 0.0, 3.0]
    obj = trimesh.creation.box((0.4, 0.3, 0.2))
    gt_obj = np.asarray(obj.vertices) + [0.5, 0.2, 3.0]
    off = Similarity(1.2, axis_angle_to_matrix(np.array([0.1, 0.3, -0.2])), np.array([0.2, -0.1, 0.4]))
    item = {"index": 0, "box_mode": "predicted", "gt_vertices": gt_obj, "gt_faces": obj.faces,
            "gt_body": gt_body, "pred_body": apply_similarity(gt_body, off), "gt_body_faces": body.faces,
            "pred_body_faces": body.faces,
            "pred": (apply_similarity(gt_obj, off), obj.faces), "pred_error": "", "others": [],
            "box": (np.array([0.5, 0.2, 3.0]), np.array([0.4, 0.3, 0.2]), np.eye(3)),
            "mean": None, "mean_error": "no train shape", "up": np.array([0.0, -1.0, 0.0])}
    r = score_frame(item, 5000, 0.05, 0)
    noise = score_frame({**item, "pred": (gt_obj, obj.faces), "box_mode": "gt"}, 5000, 0.05, 0)["object_chamfer_cm"]
    assert r["object_chamfer_cm"] == pytest.approx(noise, abs=0.05)  # the body alignment undid the offset
    body_noise = behave_protocol.mesh_distance((gt_body, body.faces), (gt_body, body.faces), np.random.default_rng([0, 0]),
                                       None, 5000)["chamfer_cm"]
    assert r["human_chamfer_cm"] == pytest.approx(body_noise, abs=1e-3) and r["object_fscore"] > 0.99
    assert r["box_chamfer_cm"] > 10.0  # the box given in the GT frame is moved by the alignment too
    assert "category mean: no train shape" in r["error"]
    gt_mode = score_frame({**item, "box_mode": "gt"}, 5000, 0.05, 0)
    assert gt_mode["object_chamfer_cm"] > 20.0  # no alignment with GT bodies
    assert gt_mode["box_chamfer_cm"] < 2.0


def _frame(seed: int, box_mode: str):
    """A frame built by hand: a GT object and body, a selected sample, others (one of them the
    selected sample's mesh again, one degenerate), the box and a category mean."""
    import trimesh

    from hoi_pipeline.geometry.procrustes import Similarity, apply_similarity
    from hoi_pipeline.geometry.rotation import axis_angle_to_matrix

    rng = np.random.default_rng(seed)
    body = trimesh.creation.icosphere(2, radius=0.3)
    gt_body = np.asarray(body.vertices) * [1.0, 2.5, 0.8] + [0.0, 0.0, 3.0]
    off = Similarity(1.1, axis_angle_to_matrix(rng.normal(size=3) * 0.2), rng.normal(size=3) * 0.1)
    pred_body = apply_similarity(gt_body + rng.normal(size=gt_body.shape) * 0.01, off)
    gt = trimesh.creation.capsule(0.3, 0.15)
    gt_v = np.asarray(gt.vertices) + [0.5, 0.2, 3.0]

    def sample_mesh(k):
        m = trimesh.creation.icosphere(2, radius=0.2 + 0.03 * k)
        v = np.asarray(m.vertices) * (1 + rng.normal(size=3) * 0.1) + [0.5, 0.2, 3.0] + rng.normal(size=3) * 0.03
        return apply_similarity(v, off), np.asarray(m.faces)

    pred = sample_mesh(0)
    degenerate = (np.zeros((3, 3)), np.array([[0, 1, 2]]))
    others = [sample_mesh(k) for k in range(1, 4)] + [pred, degenerate]
    mean = trimesh.creation.box((0.3, 0.3, 0.5))
    return {"index": seed, "box_mode": box_mode, "gt_vertices": gt_v, "gt_faces": np.asarray(gt.faces),
            "gt_body": gt_body, "pred_body": pred_body, "gt_body_faces": body.faces, "pred_body_faces": body.faces,
            "pred": pred, "pred_error": "", "others": others,
            "box": (np.array([0.5, 0.2, 3.0]), np.array([0.3, 0.3, 0.6]), np.eye(3)),
            "mean": (apply_similarity(np.asarray(mean.vertices) + [0.5, 0.2, 3.0], off), np.asarray(mean.faces)),
            "mean_error": "", "up": np.array([0.0, -1.0, 0.0])}


@pytest.mark.parametrize("box_mode", ["predicted", "gt"])
def test_score_frame_gives_the_pair_by_pair_reference_numbers(box_mode):
    from hoi_pipeline.evaluation.frame_scores import NUMBERS, score_frame_reference

    for seed in range(3):
        item = _frame(seed, box_mode)
        ours, ref = score_frame(item, 3000, 0.05, 4), score_frame_reference(item, 3000, 0.05, 4)
        assert ours["error"] == ref["error"] and "object (other sample)" in ours["error"]
        for k in NUMBERS:
            assert np.isfinite(ref[k]) and abs(ours[k] - ref[k]) <= 1e-12, (k, ours[k], ref[k])
        assert ours["object_oracle_chamfer_cm"] <= ours["object_chamfer_cm"]
        # an oracle whose best is a later sample: the selected one moved away
        far = {**item, "pred": (item["pred"][0] + [0.0, 0.0, 0.3], item["pred"][1])}
        ours, ref = score_frame(far, 3000, 0.05, 4), score_frame_reference(far, 3000, 0.05, 4)
        assert ours == ref and ours["object_oracle_chamfer_cm"] < ours["object_chamfer_cm"] - 5.0


def test_score_frame_failures_are_the_reference_failures():
    from hoi_pipeline.evaluation.frame_scores import score_frame_reference

    item = _frame(0, "predicted")
    degenerate = item["others"][-1]
    for changed in ({"pred": degenerate}, {"pred": None, "pred_error": "no surface"},
                    {"mean": None, "mean_error": "no train shape"}, {"pred_body": item["pred_body"][:10]}):
        case = {**item, **changed}
        ours, ref = score_frame(case, 2000, 0.05, 1), score_frame_reference(case, 2000, 0.05, 1)
        assert ours["error"] == ref["error"] and ours["error"]
        assert {k: v for k, v in ours.items() if k != "error"}.__repr__() == \
            {k: v for k, v in ref.items() if k != "error"}.__repr__()  # NaN where the reference has NaN


def test_a_frame_surface_samples_and_scores_each_mesh_once():
    from hoi_pipeline.evaluation.frame_scores import FrameSurface

    item = _frame(1, "gt")
    surface = FrameSurface((item["gt_vertices"], item["gt_faces"]), [0, 1], 2000, 0.05)
    first = surface.distance(item["pred"])
    gt_tree = surface.gt.tree
    copy = (item["pred"][0].copy(), item["pred"][1].copy())
    assert surface.distance(copy) is first and len(surface._preds) == 1
    assert surface.chamfer_cm_below(copy, first["chamfer_cm"] + 1.0) == first["chamfer_cm"]
    assert surface.chamfer_cm_below(copy, first["chamfer_cm"]) is None
    surface.distance(item["others"][0])
    assert surface.gt.tree is gt_tree and len(surface._preds) == 2
    ref = behave_protocol.mesh_distance(item["others"][0], (item["gt_vertices"], item["gt_faces"]),
                                        np.random.default_rng([0, 1]), None, 2000, 0.05)
    assert surface.distance(item["others"][0]) == ref
