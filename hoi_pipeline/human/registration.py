"""Registration of the Anny body to a body mesh of any topology (a BEHAVE SMPL-H fit, a scan): the
Anny pose, phenotypes and a similarity transform whose surface lies on the mesh's, so that a
dataset without Anny ground truth gets Anny joints and a body of the reconstruction's topology.

The mesh shares no vertices with Anny, so the fit is a Chamfer fit of surfaces: Adam over the
similarity (6D rotation, translation, log scale), the MAIN_BONES' axis-angle rotations and the
phenotypes (through a sigmoid, in [0, 1]), minimising the mean squared nearest-neighbour distance
between a fixed subset of Anny's vertices and area-uniform samples of the mesh, both ways, plus a
small prior on the bone rotations (the surface alone leaves a twist about a limb free). It starts
upright (Anny's up on ``up``), at the mesh's centroid, from four headings about the up axis, and
goes on from the one the rigid fit of the first steps prefers: a body's front and back are
alike to a coarse fit, and the pose fit cannot turn a body round.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

POSE_PRIOR = 1e-3
"""Weight of the mean squared axis-angle of the bone rotations (rad^2) against the squared
distances (m^2): a bone turned 0.3 rad costs as much as the surface 1 cm off."""

HEADINGS = 4
"""Headings about the up axis the rigid fit starts from (every 90 degrees)."""


@dataclass
class Registration:
    """An Anny body registered to a mesh, in the mesh's frame (metres).

    vertices: (13718, 3) float64, the registered Anny surface; joints: (len(MAIN_BONES), 3)
    float64, its MAIN_BONES heads. rotation (3, 3), translation (3,), scale: the similarity from
    Anny's world frame (Z up, facing -Y) to the mesh's frame, x = scale R x_anny + t.
    bone_rotations: (len(MAIN_BONES), 3, 3) local-ref rotations; phenotypes: (6,) in [0, 1].
    residual_cm: mean distance between the two surfaces' samples, both ways averaged, cm.
    """

    vertices: np.ndarray
    joints: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    bone_rotations: np.ndarray
    phenotypes: np.ndarray
    residual_cm: float


def _upright_frames(up: np.ndarray) -> list[np.ndarray]:
    """Rotations Anny -> mesh frame with Anny's +Z on ``up``, at HEADINGS headings about it."""
    z = up / np.linalg.norm(up)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x0 = helper - (helper @ z) * z
    x0 /= np.linalg.norm(x0)
    frames = []
    for k in range(HEADINGS):
        a = 2 * np.pi * k / HEADINGS
        x = np.cos(a) * x0 + np.sin(a) * np.cross(z, x0)
        frames.append(np.stack([x, np.cross(z, x), z], 1))
    return frames


def register_body(vertices, faces, up=(0.0, -1.0, 0.0), rigid_steps: int = 40, pose_steps: int = 150,
                  samples: int = 2000, seed: int = 0, body=None) -> Registration:
    """Fit Anny to a body mesh (module docstring).

    Args:
        vertices: (V, 3) float, metres, any frame; faces: (F, 3) int: the mesh, any topology.
        up: (3,) the frame's up direction (BEHAVE's camera: image up, -y).
        rigid_steps: Adam steps of the similarity alone, from each heading; pose_steps: then of
            every parameter.
        samples: mesh surface samples and Anny vertices compared.
        seed: seeds the samples. body: an AnnyBody (default: human.anny_body.get_body()).
    """
    import torch

    from hoi_pipeline.geometry.rotation import axis_angle_to_matrix, matrix_to_rotation_6d, rotation_6d_to_matrix
    from hoi_pipeline.geometry.surface_sampling import sample_surface
    from hoi_pipeline.human.anny_body import MAIN_BONES, get_body

    body = get_body() if body is None else body
    rng = np.random.default_rng(seed)
    target_np = sample_surface(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), samples, rng)
    target = torch.as_tensor(target_np, dtype=torch.float32)
    subset = torch.as_tensor(rng.choice(body.faces.max().item() + 1, samples, replace=False))
    identity = body.identity_params()

    def pose(rot6, t, log_s, aa, pheno_logit):
        params = identity.__class__(root_rotation=identity.root_rotation, root_translation=identity.root_translation,
                                    bone_rotations=axis_angle_to_matrix(aa)[None], phenotypes=torch.sigmoid(pheno_logit)[None])
        out = body(params)
        R = rotation_6d_to_matrix(rot6)
        to_mesh = lambda x: torch.exp(log_s) * x @ R.T + t  # noqa: E731
        return to_mesh(out.vertices[0]), to_mesh(out.joints[0])

    def chamfer(points):
        d = torch.cdist(points[subset], target)
        return d.min(1).values.square().mean() + d.min(0).values.square().mean()

    def fit(variables, steps, lr, with_pose):
        opt = torch.optim.Adam([v for v in variables.values() if v.requires_grad], lr=lr)
        for _ in range(steps):
            opt.zero_grad()
            verts, _ = pose(**variables)
            loss = chamfer(verts) + (POSE_PRIOR * variables["aa"].square().mean() if with_pose else 0.0)
            loss.backward()
            opt.step()
        return float(loss.detach())

    with torch.no_grad():
        rest = body(identity).vertices[0]
    rest_centre = rest.mean(0).numpy().astype(np.float64)
    best = None
    for frame in _upright_frames(np.asarray(up, np.float64)):
        variables = {
            "rot6": torch.tensor(matrix_to_rotation_6d(frame), dtype=torch.float32, requires_grad=True),
            "t": torch.tensor(target_np.mean(0) - frame @ rest_centre, dtype=torch.float32, requires_grad=True),
            "log_s": torch.zeros((), requires_grad=True),
            "aa": torch.zeros(len(MAIN_BONES), 3),
            "pheno_logit": torch.zeros(6),
        }
        loss = fit(variables, rigid_steps, 0.02, with_pose=False)
        if best is None or loss < best[0]:
            best = (loss, variables)
    variables = {k: v.detach().clone().requires_grad_(True) for k, v in best[1].items()}
    fit(variables, pose_steps, 0.01, with_pose=True)
    with torch.no_grad():
        verts, joints = pose(**variables)
        d = torch.cdist(verts, target)
        residual = 0.5 * (float(d.min(1).values.mean()) + float(d.min(0).values.mean()))
        return Registration(
            vertices=verts.numpy().astype(np.float64), joints=joints.numpy().astype(np.float64),
            rotation=rotation_6d_to_matrix(variables["rot6"]).numpy().astype(np.float64),
            translation=variables["t"].numpy().astype(np.float64), scale=float(torch.exp(variables["log_s"])),
            bone_rotations=axis_angle_to_matrix(variables["aa"]).numpy().astype(np.float64),
            phenotypes=torch.sigmoid(variables["pheno_logit"]).numpy().astype(np.float64),
            residual_cm=100.0 * residual)
