"""Pose priors and phenotype sampling: valid rotations, seeded, and poses that look like their
names (sitting thighs horizontal, a forward lean that leaves the feet alone)."""

import os
from pathlib import Path

import numpy as np
import pytest

from hoi_pipeline.human import poses
from hoi_pipeline.human.anny_body import MAIN_BONES, PHENOTYPES, BodyParams

REPO = Path(__file__).resolve().parents[2]
ALL_STYLES = [(kind, style) for kind, styles in poses.STYLES.items() for style in styles]


@pytest.fixture(scope="module")
def body():
    pytest.importorskip("torch")
    from hoi_pipeline.human.anny_body import get_body

    os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / "cache" / "anny"))
    return get_body()


def _joints(body, pose):
    import torch

    p = BodyParams(pose.root_rotation[None], np.zeros((1, 3)), pose.bone_rotations[None],
                   np.full((1, len(PHENOTYPES)), 0.5))
    with torch.no_grad():
        out = body(p)
    return {name: out.joints[0, i].numpy() for i, name in enumerate(MAIN_BONES)}, out


@pytest.mark.parametrize("kind, style", ALL_STYLES)
def test_poses_are_rotations_and_seeded(kind, style):
    pose = poses.sample_pose(kind, style, np.random.default_rng(3))
    R = np.concatenate([pose.root_rotation[None], pose.bone_rotations])
    assert pose.bone_rotations.shape == (len(MAIN_BONES), 3, 3)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    assert set(pose.hands) <= {"L", "R"} and (pose.kind, pose.style) == (kind, style)
    again = poses.sample_pose(kind, style, np.random.default_rng(3))
    np.testing.assert_array_equal(pose.bone_rotations, again.bone_rotations)
    other = poses.sample_pose(kind, style, np.random.default_rng(4))
    assert not np.allclose(pose.bone_rotations, other.bone_rotations)


def test_phenotypes_lie_in_their_ranges():
    rng = np.random.default_rng(0)
    samples = np.stack([poses.sample_phenotypes(rng) for _ in range(200)])
    low, high = np.array([poses.PHENOTYPE_RANGES[n] for n in PHENOTYPES]).T
    assert samples.shape == (200, len(PHENOTYPES))
    assert (samples >= low).all() and (samples <= high).all()


def test_unknown_style_is_refused():
    with pytest.raises(ValueError, match="style"):
        poses.sample_pose("sit", "front", np.random.default_rng(0))


def test_sitting_has_thighs_forward_and_shins_down(body):
    for seed in range(3):
        j, _ = _joints(body, poses.sample_pose("sit", "thighs", np.random.default_rng(seed)))
        for side in "LR":
            hip, knee, ankle = j[f"upperleg01.{side}"], j[f"lowerleg01.{side}"], j[f"foot.{side}"]
            assert knee[1] < hip[1] - 0.3 and abs(knee[2] - hip[2]) < 0.15  # thigh ~horizontal
            assert ankle[2] < knee[2] - 0.3  # shin ~vertical


def test_lean_forward_bends_the_trunk_and_keeps_the_legs(body):
    pose = poses.sample_pose("push", "two_hands", np.random.default_rng(0))
    leaned = poses.lean_forward(pose, np.deg2rad(30.0))
    before, out_before = _joints(body, pose)
    after, out_after = _joints(body, leaned)
    assert after["head"][1] < before["head"][1] - 0.2  # the head goes forward
    for side in "LR":
        foot = MAIN_BONES.index(f"foot.{side}")
        knee = body.bone_index(f"lowerleg01.{side}")
        np.testing.assert_allclose(out_after.bone_rotations[0, knee].numpy(),
                                   out_before.bone_rotations[0, knee].numpy(), atol=1e-5)
        np.testing.assert_allclose(leaned.bone_rotations[foot], pose.bone_rotations[foot])
