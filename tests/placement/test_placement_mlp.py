"""hoi_pipeline.placement.placement_mlp: the body frame, the features and targets it gives, and the MLP's fit."""

from dataclasses import replace

import numpy as np
import pytest

from hoi_pipeline.placement import placement_mlp
from hoi_pipeline.human.fitting import heading_difference
from hoi_pipeline.geometry.procrustes import apply_similarity, Similarity
from hoi_pipeline.geometry.rotation import axis_angle_to_matrix
from stages.train_placement import Params as TrainPlacement, train_config


def _scene(n=5, seed=0):
    """Random camera-frame inputs: upright-ish human boxes, bodies, object boxes."""
    rng = np.random.default_rng(seed)
    up = np.array([0.0, -1.0, 0.0])  # camera y points down
    tilt = axis_angle_to_matrix(rng.normal(0, 0.15, (n, 3)))
    base = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # columns x, y, z: z = up (-y_cam)
    box_R = tilt @ axis_angle_to_matrix(up * rng.uniform(-np.pi, np.pi, (n, 1))) @ base
    # bodies facing up to 45 degrees off their box's heading (an Anny root faces -y, as a box does)
    root_R = axis_angle_to_matrix(box_R[:, :, 2] * rng.uniform(-0.8, 0.8, (n, 1))) @ box_R
    where = np.c_[rng.normal(0, 0.5, (n, 2)), rng.uniform(2.5, 4.0, n)]
    verts = where[:, None] + rng.normal(0, 0.3, (n, 40, 3))
    return {"box_R": box_R, "root_R": root_R, "verts": verts, "joints": verts[:, :21],
            "centre": where + rng.normal(0, 0.5, (n, 3)), "object_dims": rng.uniform(0.2, 1.0, (n, 3)),
            "object_R": axis_angle_to_matrix(rng.normal(0, 1, (n, 3))), "scores": rng.dirichlet(np.ones(20), n),
            "human_dims": rng.uniform(0.4, 1.8, (n, 3))}


def _features(s):
    origin, F = placement_mlp.body_frames(s["verts"], s["box_R"], s["root_R"])
    return placement_mlp.features(s["centre"], s["object_dims"], s["object_R"], s["scores"], s["joints"],
                              s["human_dims"], origin, F)


def test_the_body_frame_stands_on_the_box_up_axis_and_faces_where_the_body_faces():
    s = _scene()
    origin, F = placement_mlp.body_frames(s["verts"], s["box_R"], s["root_R"])
    np.testing.assert_allclose(F @ F.transpose(0, 2, 1), np.broadcast_to(np.eye(3), F.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(F), 1.0, atol=1e-12)
    np.testing.assert_allclose(F[:, :, 2], s["box_R"][:, :, 2], atol=1e-12)
    np.testing.assert_allclose(heading_difference(s["root_R"], F), 0.0, atol=1e-9)  # -y is the body's heading
    local = placement_mlp.to_frame(s["verts"], origin, F)
    np.testing.assert_allclose(placement_mlp.from_frame(local[:, 3], origin, F), s["verts"][:, 3], atol=1e-12)


def test_features_do_not_change_when_the_whole_scene_moves_rigidly():
    s = _scene()
    Q = axis_angle_to_matrix(np.array([0.3, -1.1, 0.4]))
    t = np.array([0.5, -0.2, 1.0])
    moved = {**s, "box_R": Q @ s["box_R"], "root_R": Q @ s["root_R"], "object_R": Q @ s["object_R"],
             **{k: s[k] @ Q.T + t for k in ("verts", "joints", "centre")}}
    a, b = _features(s), _features(moved)
    assert a.shape == (5, 12 + 20 + 3 * 21 + 3)
    np.testing.assert_allclose(a, b, atol=1e-5)


def _targets(s, centre, body, gt_body, gt_centre, box=None):
    """placement_mlp.targets with the scene's object box as both the predicted and (unless ``box``
    (R, dims) is given) the GT box."""
    origin, F = placement_mlp.body_frames(body, s["box_R"], s["root_R"])
    R, dims = box if box is not None else (s["object_R"], s["object_dims"])
    return origin, F, placement_mlp.targets(centre, s["object_R"], s["object_dims"], origin, F, body, gt_body, gt_centre,
                                        R, dims)


def test_targets_vanish_for_the_gt_and_undo_a_known_body_similarity():
    s = _scene()
    gt_body, gt_centre = s["verts"], s["centre"]
    _, _, Y = _targets(s, gt_centre, gt_body, gt_body, gt_centre)
    assert Y.shape == (5, placement_mlp.OUTPUTS)
    np.testing.assert_allclose(Y, 0, atol=1e-6)
    # the GT box written with its axes in another order is the same box: no dims factor, no turn
    turned = (s["object_R"][:, :, [1, 2, 0]], s["object_dims"][:, [1, 2, 0]])
    np.testing.assert_allclose(_targets(s, gt_centre, gt_body, gt_body, gt_centre, turned)[2][:, 3:], 0, atol=1e-6)
    # the reconstruction is the GT mapped by a similarity T: score maps it back by T^-1, so the
    # centre the object needs is T(gt centre) and the target moves gt_centre there; the box,
    # scaled by 1/1.1 and turned by T's rotation^-1 with the body, needs the factor 1.1 on its dims
    # and to be turned by T's rotation
    T = Similarity(1.1, axis_angle_to_matrix(np.array([0.1, 0.4, -0.2])), np.array([0.2, 0.1, -0.3]))
    body = apply_similarity(gt_body, T)
    origin, F, Y = _targets(s, gt_centre, body, gt_body, gt_centre)
    moved = placement_mlp.from_frame(placement_mlp.to_frame(gt_centre, origin, F) + Y[:, :3], origin, F)
    np.testing.assert_allclose(moved, apply_similarity(gt_centre, T), atol=1e-5)
    np.testing.assert_allclose(Y[:, 3:6], np.log(1.1), atol=1e-5)
    np.testing.assert_allclose(placement_mlp.turn_boxes(s["object_R"], Y[:, 6:], F), T.rotation @ s["object_R"], atol=1e-5)


def test_training_fits_a_learnable_offset_and_is_seeded():
    import torch

    rng = np.random.default_rng(1)
    X = rng.normal(0, 1, (600, 10)).astype(np.float32)
    Y = (0.1 * np.tanh(X[:, :3]) + 0.02 * X[:, 3:6]).astype(np.float32)
    cfg = replace(train_config(TrainPlacement()), hidden=32, epochs=30, eval_every=10, dropout=0.1, members=2)
    quiet = lambda m: None  # noqa: E731
    state, history = placement_mlp.train(X[:500], Y[:500], X[500:], Y[500:], cfg, seed=0, log=quiet)
    assert history["best_val"] < 0.3 * history["val_uncorrected"]
    assert [len(m["epochs"]) for m in history["members"]] == [3, 3]
    torch.rand(7)  # the global RNG moves on: training must not depend on it, nor move it
    before = torch.random.get_rng_state()
    state2, _ = placement_mlp.train(X[:500], Y[:500], X[500:], Y[500:], cfg, seed=0, log=quiet)
    assert torch.equal(torch.random.get_rng_state(), before)
    assert all(torch.equal(state[k], state2[k]) for k in state)
    other, _ = placement_mlp.train(X[:500], Y[:500], X[500:], Y[500:], cfg, seed=1, log=quiet)
    assert not torch.equal(state["members.0.0.weight"], other["members.0.0.weight"])
    assert not torch.equal(state["members.0.0.weight"], state["members.1.0.weight"])
    model = placement_mlp.build_model(10, 32, 0.1, 2)
    model.load_state_dict(state)
    model.eval()
    pred = placement_mlp.predict(model, X[500:])
    assert abs(np.linalg.norm(pred - Y[500:], axis=1).mean() * 100 - history["best_val"]) < 1e-4
    # the ensemble is the mean of its members
    singles = []
    for i in range(2):
        one = placement_mlp.build_model(10, 32, 0.1, 1).eval()
        one.load_state_dict({k.replace(f"members.{i}.", "members.0."): v for k, v in state.items()
                             if k.startswith(f"members.{i}.") or not k.startswith("members.")})
        singles.append(placement_mlp.predict(one, X[500:]))
    np.testing.assert_allclose(pred, np.mean(singles, axis=0), atol=1e-6)


def test_a_killed_training_run_keeps_its_finished_members_and_ends_with_the_same_bytes(tmp_path):
    """Every finished member is saved; a run killed while training member 2 of 3 and started
    again from that file trains only members 2 and 3 and ends with the weights and history of a
    run straight through."""
    import torch

    from tests.interrupt import kill_at

    torch.set_num_threads(1)
    rng = np.random.default_rng(2)
    X = rng.normal(0, 1, (300, 6)).astype(np.float32)
    Y = (0.1 * np.tanh(X[:, :3])).astype(np.float32)
    cfg = replace(train_config(TrainPlacement()), hidden=16, epochs=6, eval_every=2, dropout=0.1, members=3)

    def fit(log, state_path=None):
        return placement_mlp.train(X[:250], Y[:250], X[250:], Y[250:], cfg, seed=0, log=log, state_path=state_path)

    straight, straight_hist = fit(lambda m: None)
    path = tmp_path / "train_state.pt"
    kill_at(lambda log: fit(log, path), "placement member 1 epoch 4", path)  # member 0 saved
    logged = []
    resumed, hist = fit(logged.append, path)
    assert logged[0] == "placement: resuming with 1 of 3 members trained"
    assert not any(m.startswith("placement member 0 ") for m in logged)
    assert hist == straight_hist
    assert resumed.keys() == straight.keys()
    for k in straight:
        assert torch.equal(resumed[k], straight[k]), k


def _mirrored(s, perm):
    """The scene mirrored across the body's sagittal plane: S = F M F^T about the body-frame
    origin in the camera frame; rotations R -> S R M stay rotations; the joints trade sides."""
    M = np.diag([-1.0, 1.0, 1.0])
    origin, F = placement_mlp.body_frames(s["verts"], s["box_R"], s["root_R"])
    S = F @ M @ F.transpose(0, 2, 1)

    def point(p):
        return np.einsum("nij,n...j->n...i", S, p - origin[:, None] if p.ndim == 3 else p - origin) + (
            origin[:, None] if p.ndim == 3 else origin)

    def rot(R):
        return S @ R @ M

    return {**s, "verts": point(s["verts"]), "joints": point(s["joints"][:, perm]), "centre": point(s["centre"]),
            "box_R": rot(s["box_R"]), "root_R": rot(s["root_R"]), "object_R": rot(s["object_R"])}


def test_the_feature_mirror_gives_the_features_of_the_mirrored_scene():
    from hoi_pipeline.human.fitting import mirror_maps

    perm = mirror_maps().bones
    s = _scene(n=6, seed=3)
    m = _mirrored(s, perm)
    origin, F = placement_mlp.body_frames(s["verts"], s["box_R"], s["root_R"])
    origin_m, F_m = placement_mlp.body_frames(m["verts"], m["box_R"], m["root_R"])
    np.testing.assert_allclose(origin_m, origin, atol=1e-9)  # the frame lies in the mirror plane: kept
    np.testing.assert_allclose(F_m, F, atol=1e-9)
    index, sign = placement_mlp.feature_mirror(20, perm)
    X = _features(s)
    np.testing.assert_allclose(X[:, index] * sign, _features(m), atol=1e-5)
    np.testing.assert_array_equal((X[:, index] * sign)[:, index] * sign, X)  # an involution
    # the mirror image's GT centre is the mirror of the GT centre: its target is the mirrored offset
    gt = s["centre"] + np.array([0.3, -0.2, 0.1])
    gt_box = (axis_angle_to_matrix(np.array([0.2, -0.1, 0.3])) @ s["object_R"], s["object_dims"] * 1.2)
    _, _, Y = _targets(s, s["centre"], s["verts"], s["verts"], gt, gt_box)
    assert np.abs(Y[:, 6:]).min(axis=0).max() > 0.05  # the GT box is turned
    gt_m = _mirrored({**s, "centre": gt, "object_R": gt_box[0]}, perm)
    _, _, Y_m = _targets(m, m["centre"], m["verts"], m["verts"], gt_m["centre"], (gt_m["object_R"], gt_box[1]))
    mirror = np.r_[placement_mlp.OFFSET_MIRROR, placement_mlp.DIMS_MIRROR, placement_mlp.ROTATION_MIRROR]
    np.testing.assert_allclose(Y_m, Y * mirror, atol=1e-5)


def test_a_mirrored_model_gives_the_mirror_image_the_mirrored_offset_and_learns_with_it():
    from hoi_pipeline.human.fitting import mirror_maps

    index, sign = placement_mlp.feature_mirror(20, mirror_maps().bones)
    rng = np.random.default_rng(4)
    X = rng.normal(0, 1, (700, 98)).astype(np.float32)
    # an offset the mirror maps consistently: x odd in the centre's x, y and z even
    Y = np.c_[0.1 * np.tanh(X[:, 0]), 0.05 * X[:, 1] + 0.05 * np.abs(X[:, 0]), 0.05 * X[:, 3]].astype(np.float32)
    cfg = replace(train_config(TrainPlacement()), hidden=32, epochs=40, eval_every=10, dropout=0.1, members=2)
    state, history = placement_mlp.train(X[:600], Y[:600], X[600:], Y[600:], cfg, seed=0, log=lambda m: None,
                                     mirror=(index, sign))
    assert history["best_val"] < 0.3 * history["val_uncorrected"]
    config = {"n_features": 98, "hidden": 32, "dropout": 0.1, "members": 2, "dims_members": 0, "mirror": True,
              "categories": 20, "joints": 21}
    model = placement_mlp.load_model({"config": config, "state": {f"parts.centre.{k}": v for k, v in state.items()}})
    pred = placement_mlp.predict(model, X[600:])[:, :3]
    assert abs(np.linalg.norm(pred - Y[600:], axis=1).mean() * 100 - history["best_val"]) < 1e-4
    np.testing.assert_allclose(placement_mlp.predict(model, X[600:, index] * sign)[:, :3], pred * placement_mlp.OFFSET_MIRROR,
                               atol=1e-6)
    # standardised by the frames and their mirror images: the centre's x has mean 0
    assert abs(float(state["mean"][0])) < 1e-6


def test_the_box_placement_puts_its_parts_side_by_side_and_zeros_for_the_parts_it_has_not():
    import torch

    from hoi_pipeline.human.fitting import mirror_maps

    config = {"n_features": 98, "hidden": 16, "dropout": 0.0, "members": 2, "dims_members": 1,
              "rotation_members": 1, "mirror": True, "categories": 20, "joints": 21}
    torch.manual_seed(0)
    model = placement_mlp.build_placement(config).eval()
    X = np.random.default_rng(5).normal(0, 1, (9, 98)).astype(np.float32)
    out = placement_mlp.predict(model, X)
    assert out.shape == (9, placement_mlp.OUTPUTS)
    for part in placement_mlp.PARTS:
        np.testing.assert_allclose(out[:, part.cols], placement_mlp.predict(model.parts[part.name], X), atol=1e-12)
    index, sign = placement_mlp.feature_mirror(20, mirror_maps().bones)
    mirror = np.r_[placement_mlp.OFFSET_MIRROR, placement_mlp.DIMS_MIRROR, placement_mlp.ROTATION_MIRROR]
    np.testing.assert_allclose(placement_mlp.predict(model, X[:, index] * sign), out * mirror, atol=1e-6)
    again = placement_mlp.load_model({"config": config, "state": model.state_dict()})
    np.testing.assert_array_equal(placement_mlp.predict(again, X), out)
    centre_only = placement_mlp.build_placement({**config, "dims_members": 0, "rotation_members": 0}).eval()
    assert list(centre_only.parts) == ["centre"]
    only = placement_mlp.predict(centre_only, X)
    assert only.shape == (9, placement_mlp.OUTPUTS) and not only[:, 3:].any()


def test_the_body_mirror_refuses_features_of_other_joints():
    from hoi_pipeline.human.fitting import mirror_maps

    index, sign = placement_mlp.body_feature_mirror(20, 21)
    np.testing.assert_array_equal(index, placement_mlp.feature_mirror(20, mirror_maps().bones)[0])
    with pytest.raises(ValueError, match="21 MAIN_BONES joints, the features carry 24"):
        placement_mlp.body_feature_mirror(20, 24)
