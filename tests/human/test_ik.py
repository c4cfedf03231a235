"""Closed-form limb IK: analytic two-bone cases, rotation helpers, and hands and feet of the
Anny body landing where they are sent."""

import os
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hoi_pipeline.human import ik  # noqa: E402
from hoi_pipeline.human.anny_body import MAIN_BONES, get_body  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
A0 = np.array([0.0, 0.0, -0.3])
B0 = np.array([0.0, -0.05, -0.28])  # slightly bent, towards -Y about +X
HINGE = np.array([1.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def body():
    os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / "cache" / "anny"))
    return get_body()


def _random_rotation(rng) -> np.ndarray:
    return ik.axis_angle(rng.normal(size=3), rng.uniform(0.2, 3.0))


def test_two_bone_reaches_a_reachable_target_with_the_joint_on_the_pole_side():
    root, target, pole = np.array([0.1, 0.2, 1.0]), np.array([0.3, -0.1, 0.7]), np.array([0.0, -1.0, 0.0])
    g_upper, d_lower, end = ik.two_bone(root, A0, B0, HINGE, target, pole, np.deg2rad(150))
    np.testing.assert_allclose(end, target, atol=1e-9)
    mid = root + g_upper @ A0
    np.testing.assert_allclose(mid + g_upper @ d_lower @ B0, target, atol=1e-9)
    assert np.isclose(np.linalg.norm(mid - root), np.linalg.norm(A0))
    line = ik.unit(target - root)
    offset = (mid - root) - ((mid - root) @ line) * line
    assert offset @ pole > 0
    np.testing.assert_allclose(d_lower @ HINGE, HINGE, atol=1e-12)  # a hinge rotation


def test_two_bone_points_a_straight_limb_at_an_unreachable_target():
    root, target = np.zeros(3), np.array([0.0, 0.0, -2.0])
    g_upper, d_lower, end = ik.two_bone(root, A0, B0, HINGE, target, np.array([0.0, -1.0, 0.0]), 2.6)
    assert np.linalg.norm(end) > 0.57  # nearly |A0| + |B0|
    np.testing.assert_allclose(ik.unit(end), [0.0, 0.0, -1.0], atol=1e-9)


def test_align_frames_and_twist_swing():
    rng = np.random.default_rng(0)
    for _ in range(20):
        u0, v0, u1, v1 = rng.normal(size=(4, 3))
        R = ik.align_frames(u0, v0, u1, v1)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(R @ ik.unit(u0), ik.unit(u1), atol=1e-12)
        assert (R @ v0 - (R @ v0 @ ik.unit(u1)) * ik.unit(u1)) @ v1 > 0
        rotation, axis = _random_rotation(rng), ik.unit(rng.normal(size=3))
        twist, swing = ik.twist_swing(rotation, axis)
        np.testing.assert_allclose(twist @ swing, rotation, atol=1e-9)
        np.testing.assert_allclose(twist @ axis, axis, atol=1e-9)  # twist: about the axis
        swing_axis = np.array([swing[2, 1] - swing[1, 2], swing[0, 2] - swing[2, 0],
                               swing[1, 0] - swing[0, 1]])
        assert abs(swing_axis @ axis) < 1e-9  # swing: about an orthogonal axis


def _posed(body, rotations):
    p = body.identity_params()
    p.bone_rotations = torch.tensor(rotations[None], dtype=torch.float32)
    with torch.no_grad():
        return ik.Skeleton.from_output(body(p))


def test_reach_hand_lays_each_palm_flat_on_a_table_top(body):
    rotations = np.tile(np.eye(3), (len(MAIN_BONES), 1, 1))
    skeleton = _posed(body, rotations)
    height, palms = 0.05, {}
    for side, x in (("L", 0.15), ("R", -0.15)):
        point = np.array([x, -0.35, height])
        arm = ik.solve_arm(body, skeleton, ik.hand_shape(body, skeleton, side), point,
                           np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0]),
                           np.array([np.sign(x), 0.5, -1.0]), clearance=0.005)
        arm.apply(rotations)
        assert np.linalg.norm(arm.palm - point) < 0.02
        palms[side] = arm.palm
    posed = _posed(body, rotations)
    for side, group in (("L", "left_hand"), ("R", "right_hand")):
        hand = posed.vertices[body.vertex_groups[group]]
        assert hand[:, 2].min() > height - 0.002  # nothing through the table top
        assert hand[:, 2].min() < height + 0.012  # and touching it
        # The skinned palm is where the solution said.
        np.testing.assert_allclose(posed.vertices[ik.palm_vertex(body, side)], palms[side], atol=0.01)


def test_place_foot_puts_the_ankle_on_target_with_a_flat_sole(body):
    rotations = np.tile(np.eye(3), (len(MAIN_BONES), 1, 1))
    skeleton = _posed(body, rotations)
    hip = skeleton.bone_heads[body.bone_index("upperleg01.L")]
    target = hip + np.array([0.0, -0.35, -0.55])
    flat = ik.axis_angle([0.0, 0.0, 1.0], 0.2)
    reached = ik.place_foot(body, skeleton, rotations, "L", target, np.array([0.0, -1.0, 0.2]), flat)
    np.testing.assert_allclose(reached, target, atol=1e-9)
    posed = _posed(body, rotations)
    np.testing.assert_allclose(posed.bone_heads[body.bone_index("foot.L")], target, atol=2e-3)
    np.testing.assert_allclose(posed.bone_rotations[body.bone_index("foot.L")], flat, atol=1e-4)
    knee = posed.bone_heads[body.bone_index("lowerleg01.L")]
    assert knee[1] < hip[1] - 0.1  # bent forwards, towards the pole


def test_palm_planes_support_the_hands(body):
    with torch.no_grad():
        out = body(body.identity_params())
    heads, vertices = (x[0].numpy().astype(np.float64) for x in (out.bone_heads, out.vertices))
    for side, group in (("L", "left_hand"), ("R", "right_hand")):
        indices = list(body.vertex_groups[group])
        normal, height = ik.palm_plane(body, heads, vertices, side)
        frame = ik.hand_frame(body, heads, side)
        np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-12)
        assert normal @ frame[:, 0] > 0.7  # out of the palm, tilted
        above = (vertices[indices] - heads[body.bone_index(f"wrist.{side}")]) @ normal - height
        assert above.max() <= 1e-9  # the hand lies on one side of its resting plane
        assert -0.02 < above[indices.index(ik.palm_vertex(body, side))] <= 0.0  # palm centre near it
