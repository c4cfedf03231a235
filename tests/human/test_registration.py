"""Registration of Anny to a body mesh of another topology (human/registration.py): a posed Anny
body of known joints, turned into a camera frame and subdivided (four times the faces, no vertex
shared by index with Anny's), is recovered from its surface alone; the next frame of a sequence
from the previous frame's fit (a warm start)."""

import numpy as np
import pytest
import trimesh

from hoi_pipeline.human.anny_body import get_body
from hoi_pipeline.human.registration import pose_parameters, register_body, register_sequence, surface_distance_m

from tests.bodies import posed_anny

pytestmark = pytest.mark.slow  # a few hundred Anny forward and backward passes

BONES = {"upperleg01.L": (0.5, 0, 0), "lowerleg01.L": (-0.6, 0, 0), "upperarm01.R": (0, 0.4, 0.3),
         "lowerarm01.R": (0.5, 0, 0), "spine03": (0.15, 0, 0)}


def posed_mesh(bones: dict, yaw_deg: float, t) -> tuple[trimesh.Trimesh, np.ndarray, np.ndarray]:
    """A posed Anny body turned by yaw about its up, Anny's up on the camera's -y, at t, subdivided:
    the mesh, its joints (len(MAIN_BONES), 3) and the rotation A (Anny's world -> camera)."""
    V, J, faces = posed_anny(bones, (0.3, 0.6, 0.5, 0.4, 0.7, 0.5))
    yaw = np.deg2rad(yaw_deg)  # a heading none of the registration's starts has
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    A = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]) @ Rz  # Anny's up -> the camera's -y
    mesh = trimesh.Trimesh(V @ A.T + t, faces, process=False).subdivide()
    assert len(mesh.vertices) != len(V)
    return mesh, J @ A.T + t, A


def test_a_posed_body_of_another_topology_is_registered_to_its_joints():
    mesh, joints, A = posed_mesh(BONES, 40.0, np.array([0.1, 0.2, 3.0]))
    reg = register_body(mesh.vertices, mesh.faces, up=(0.0, -1.0, 0.0))
    errors = np.linalg.norm(reg.joints - joints, axis=1)
    assert errors.mean() < 0.035 and errors.max() < 0.07  # metres
    assert reg.residual_cm < 1.5 and not reg.warm
    facing = reg.rotation @ np.array([0.0, -1.0, 0.0])  # Anny faces -Y
    assert facing @ (A @ np.array([0.0, -1.0, 0.0])) > np.cos(np.deg2rad(20))  # front is front
    assert reg.vertices.shape == (13718, 3) and np.all((0 <= reg.phenotypes) & (reg.phenotypes <= 1))
    # its parameters pose the same body again, and the residual is the surfaces' distance
    vertices, again, keypoints = pose_parameters(reg.parameters())
    np.testing.assert_allclose(vertices, reg.vertices, atol=1e-5)
    np.testing.assert_allclose(again, reg.joints, atol=1e-5)
    assert keypoints.shape == (23, 3)
    faces = get_body().faces.numpy()
    assert surface_distance_m(reg.vertices, faces, mesh.vertices, mesh.faces) * 100 == pytest.approx(reg.residual_cm)
    moved = reg.vertices + [0.02, 0.0, 0.0]  # 2 cm off along x: farther than the fit, not more than 2 cm
    assert reg.residual_cm / 100 < surface_distance_m(moved, faces, mesh.vertices, mesh.faces) < 0.02


def test_the_next_frame_of_a_sequence_is_warm_started_from_the_last():
    first, _, _ = posed_mesh(BONES, 40.0, np.array([0.1, 0.2, 3.0]))
    moved = {**BONES, "lowerleg01.L": (-0.9, 0, 0), "upperarm01.L": (0.3, 0, -0.3), "upperleg01.R": (0.2, 0, 0)}
    second, joints, _ = posed_mesh(moved, 52.0, np.array([0.15, 0.2, 2.95]))
    regs = register_sequence([(first.vertices, first.faces), (second.vertices, second.faces)],
                             up=(0.0, -1.0, 0.0), pose_steps=150, warm_steps=75)
    assert [r["warm"] for r in regs] == [False, True]
    _, got, _ = pose_parameters(regs[1])
    errors = np.linalg.norm(got - joints, axis=1)
    assert errors.mean() < 0.035 and errors.max() < 0.07 and regs[1]["residual_cm"] < 1.5
