"""The Anny wrapper: frames on the identity pose, shapes and dtypes, rigid root motion, the
bone rotation convention, gradients. One model for the module (its first build takes ~1 min)."""

import os
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hoi_pipeline.human.anny_body import (  # noqa: E402
    ANNY_TO_OPENCV,
    MAIN_BONES,
    PHENOTYPES,
    BodyParams,
    get_body,
    world_to_camera,
)
from hoi_pipeline.human.ik import axis_angle  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def body():
    # Reuse the project's Anny cache unless told otherwise (read when anny is imported).
    os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / "cache" / "anny"))
    return get_body()


@pytest.fixture(scope="module")
def rest(body):
    with torch.no_grad():
        return body(body.identity_params())


def _keypoints(body, out) -> dict:
    return dict(zip(body.keypoint_names, out.keypoints[0].numpy().astype(np.float64)))


def _back_of_head(out, nose: np.ndarray) -> np.ndarray:
    vertices = out.vertices[0].numpy()
    head = vertices[(vertices[:, 2] > nose[2] - 0.03) & (np.abs(vertices[:, 0]) < 0.03)]
    return head[np.argmax(head[:, 1])]


def test_identity_pose_stands_along_z_facing_minus_y_left_on_plus_x(body, rest):
    kp = _keypoints(body, rest)
    assert kp["nose"][2] > kp["left_ankle"][2] + 1.0
    assert kp["nose"][2] > kp["left_hip"][2] > kp["left_knee"][2] > kp["left_ankle"][2]
    assert kp["nose"][1] < _back_of_head(rest, kp["nose"])[1] - 0.1
    assert kp["left_big_toe"][1] < kp["left_heel"][1] - 0.1
    assert kp["left_shoulder"][0] > 0.1 and kp["right_shoulder"][0] < -0.1
    # The pelvis (root bone head, spine05 joint) is at the origin.
    np.testing.assert_allclose(rest.joints[0, MAIN_BONES.index("spine05")].numpy(), 0.0, atol=1e-6)


def test_opencv_conversion_puts_up_at_minus_y_and_the_front_towards_the_camera(body, rest):
    R = ANNY_TO_OPENCV
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], [0.0, -1.0, 0.0])
    centre = np.array([0.0, -3.0, 0.0])  # in front of the body, looking along +Y
    t = -R @ centre
    kp = _keypoints(body, rest)
    points = np.stack([kp["nose"], kp["left_ankle"], _back_of_head(rest, kp["nose"]), kp["left_shoulder"]])
    nose, ankle, back, left = world_to_camera(points, R, t)
    assert nose[1] < ankle[1]  # up is -y
    assert nose[2] < back[2]  # the face is nearer than the back of the head
    assert left[0] > 0.0  # a person facing the camera has their left on the image's right
    as_torch = world_to_camera(torch.as_tensor(points), torch.as_tensor(R), torch.as_tensor(t))
    np.testing.assert_allclose(as_torch.numpy(), [nose, ankle, back, left], atol=1e-12)


def test_shapes_dtypes_and_identity_rotations(body):
    with torch.no_grad():
        out = body(body.identity_params(batch_size=2))
    assert out.vertices.shape == (2, 13718, 3) and out.vertices.dtype == torch.float32
    assert out.joints.shape == (2, len(MAIN_BONES), 3)
    assert out.keypoints.shape == (2, 23, 3) and len(body.keypoint_names) == 23
    assert out.bone_heads.shape == (2, 104, 3)
    assert out.bone_rotations.shape == (2, 104, 3, 3)
    assert body.faces.shape == (27420, 3) and body.faces.dtype == torch.int64
    identity = np.broadcast_to(np.eye(3), (2, 104, 3, 3))
    np.testing.assert_allclose(out.bone_rotations.numpy(), identity, atol=1e-5)
    np.testing.assert_allclose(out.joints.numpy(), out.bone_heads[:, body.main_bone_indices].numpy())


def test_numpy_float64_parameters_give_the_tensor_result(body, rest):
    p = body.identity_params()
    as_numpy = BodyParams(*(x.numpy().astype(np.float64) for x in
                            (p.root_rotation, p.root_translation, p.bone_rotations, p.phenotypes)))
    with torch.no_grad():
        out = body(as_numpy)
    np.testing.assert_allclose(out.vertices.numpy(), rest.vertices.numpy(), atol=1e-6)


def test_root_rotation_and_translation_move_the_body_rigidly(body, rest):
    R, t = axis_angle([0.0, 0.0, 1.0], np.pi / 2), np.array([0.5, -1.0, 0.9])
    p = body.identity_params()
    p.root_rotation, p.root_translation = torch.tensor(R[None]), torch.tensor(t[None])
    with torch.no_grad():
        out = body(p)
    np.testing.assert_allclose(out.vertices[0].numpy(), rest.vertices[0].numpy() @ R.T + t, atol=1e-4)


def test_a_knee_rotation_about_plus_x_flexes_that_knee_only(body, rest):
    rotations = np.tile(np.eye(3), (1, len(MAIN_BONES), 1, 1))
    flexion = axis_angle([1.0, 0.0, 0.0], np.pi / 2)
    rotations[0, MAIN_BONES.index("lowerleg01.L")] = flexion
    p = body.identity_params()
    p.bone_rotations = torch.tensor(rotations)
    with torch.no_grad():
        out = body(p)
    left, right = (MAIN_BONES.index(f"foot.{s}") for s in "LR")
    moved = (out.joints - rest.joints)[0].numpy()
    assert moved[left, 1] > 0.3 and moved[left, 2] > 0.3  # the ankle swings back and up
    np.testing.assert_allclose(moved[right], 0.0, atol=1e-5)
    # G_c = G_parent D_c: the foot below turns with the shin.
    foot = body.bone_index("foot.L")
    np.testing.assert_allclose(out.bone_rotations[0, foot].numpy(), flexion, atol=1e-5)


def test_gradients_reach_pose_shape_and_translation(body):
    roma = pytest.importorskip("roma")
    noise = torch.randn(1, len(MAIN_BONES), 3, generator=torch.Generator().manual_seed(0))
    rotvec = (0.1 * noise).requires_grad_()
    translation = torch.zeros(1, 3, requires_grad=True)
    phenotypes = torch.full((1, len(PHENOTYPES)), 0.5, requires_grad=True)
    p = BodyParams(torch.eye(3)[None], translation, roma.rotvec_to_rotmat(rotvec), phenotypes)
    out = body(p)
    (out.keypoints[..., 1].sum() + out.vertices.square().mean() + out.joints.sum()).backward()
    for grad in (rotvec.grad, translation.grad, phenotypes.grad):
        assert torch.isfinite(grad).all() and grad.abs().sum() > 0
    # Every main bone moves some keypoint or vertex.
    assert (rotvec.grad.abs().sum(-1) > 0).all()


def test_vertex_groups_are_where_their_names_say(body, rest):
    vertices = rest.vertices[0].numpy().astype(np.float64)
    heads = rest.bone_heads[0].numpy().astype(np.float64)
    groups = body.vertex_groups
    assert vertices[groups["left_hand"], 0].min() > 0.3 and vertices[groups["right_hand"], 0].max() < -0.3
    assert vertices[groups["left_foot"], 2].max() < heads[body.bone_index("lowerleg01.L"), 2]
    assert vertices[groups["left_foot"], 0].min() > 0.0 > vertices[groups["right_foot"], 0].max()
    assert np.abs(vertices[groups["seat"]].mean(axis=0)[:2]).max() < 0.1
    assert set(groups["left_hand"]) | set(groups["right_hand"]) <= set(groups["arms"])
    assert not set(groups["torso"]) & set(groups["arms"])
