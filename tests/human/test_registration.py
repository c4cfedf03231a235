"""Registration of Anny to a body mesh of another topology (human/registration.py): a posed Anny
body of known joints, turned into a camera frame and subdivided (four times the faces, no vertex
shared by index with Anny's), is recovered from its surface alone."""

import numpy as np
import pytest
import torch
import trimesh

from hoi_pipeline.geometry.rotation import axis_angle_to_matrix
from hoi_pipeline.human.anny_body import MAIN_BONES, get_body
from hoi_pipeline.human.registration import register_body

pytestmark = pytest.mark.slow  # a few hundred Anny forward and backward passes


def test_a_posed_body_of_another_topology_is_registered_to_its_joints():
    body = get_body()
    p = body.identity_params()
    aa = np.zeros((len(MAIN_BONES), 3))
    for name, v in {"upperleg01.L": (0.5, 0, 0), "lowerleg01.L": (-0.6, 0, 0), "upperarm01.R": (0, 0.4, 0.3),
                    "lowerarm01.R": (0.5, 0, 0), "spine03": (0.15, 0, 0)}.items():
        aa[MAIN_BONES.index(name)] = v
    p.bone_rotations = torch.as_tensor(axis_angle_to_matrix(aa), dtype=torch.float32)[None]
    p.phenotypes = torch.tensor([[0.3, 0.6, 0.5, 0.4, 0.7, 0.5]])
    out = body(p)
    V, J = (out.vertices[0].detach().numpy().astype(np.float64), out.joints[0].detach().numpy().astype(np.float64))
    yaw = np.deg2rad(40.0)  # a heading none of the registration's starts has
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    A = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]) @ Rz  # Anny's up -> the camera's -y
    t = np.array([0.1, 0.2, 3.0])
    mesh = trimesh.Trimesh(V @ A.T + t, body.faces.numpy(), process=False).subdivide()
    assert len(mesh.vertices) != len(V)

    reg = register_body(mesh.vertices, mesh.faces, up=(0.0, -1.0, 0.0))
    errors = np.linalg.norm(reg.joints - (J @ A.T + t), axis=1)
    assert errors.mean() < 0.035 and errors.max() < 0.07  # metres
    assert reg.residual_cm < 2.0
    facing = reg.rotation @ np.array([0.0, -1.0, 0.0])  # Anny faces -Y
    assert facing @ (A @ np.array([0.0, -1.0, 0.0])) > np.cos(np.deg2rad(20))  # front is front
    assert reg.vertices.shape == V.shape and np.all((0 <= reg.phenotypes) & (reg.phenotypes <= 1))
