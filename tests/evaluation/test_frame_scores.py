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
