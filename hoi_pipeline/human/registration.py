"""Registration of the Anny body to a body mesh of any topology (a BEHAVE SMPL-H fit, a scan): the
Anny pose, phenotypes and a similarity transform whose surface lies on the mesh's, so that a
dataset without Anny ground truth gets Anny joints and a body of the reconstruction's topology.

The mesh shares no vertices with Anny, so the fit is a Chamfer fit of surfaces: Adam over the
similarity (6D rotation, translation, log scale), the MAIN_BONES' axis-angle rotations and the
phenotypes (through a sigmoid, in [0, 1]), minimising the mean squared nearest-neighbour distance
between a fixed subset of Anny's vertices and area-uniform samples of the mesh, both ways, plus a
small prior on the bone rotations (the surface alone leaves a twist about a limb free). A cold
start is upright (Anny's up on ``up``), at the mesh's centroid, from four headings about the up
axis, and goes on from the one the rigid fit of the first steps prefers: a body's front and back
are alike to a coarse fit, and the pose fit cannot turn a body round. The rigid steps move the
rest body alone, so they pose Anny once. A warm start (``init``: the parameters of the previous
frame of a sequence) skips the headings and fits every parameter from there
(:func:`register_sequence`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

POSE_PRIOR = 1e-3
"""Weight of the mean squared axis-angle of the bone rotations (rad^2) against the squared
distances (m^2): a bone turned 0.3 rad costs as much as the surface 1 cm off."""

HEADINGS = 4
"""Headings about the up axis the rigid fit starts from (every 90 degrees)."""

WARM_FALLBACK = 1.5
"""register_sequence: a warm-started frame whose residual exceeds this factor times the previous
frame's is registered again from a cold start (the better of the two is kept)."""


@dataclass
class Registration:
    """An Anny body registered to a mesh, in the mesh's frame (metres).

    vertices: (13718, 3) float64, the registered Anny surface; joints: (len(MAIN_BONES), 3)
    float64, its MAIN_BONES heads. rotation (3, 3), translation (3,), scale: the similarity from
    Anny's world frame (Z up, facing -Y) to the mesh's frame, x = scale R x_anny + t.
    bone_rotations: (len(MAIN_BONES), 3, 3) local-ref rotations; phenotypes: (6,) in [0, 1].
    residual_cm: mean distance between the two surfaces' samples, both ways averaged, cm.
    axis_angle: (len(MAIN_BONES), 3) the bone rotations as the fit's axis-angle variables (rad).
    warm: whether the fit started from another registration's parameters (``init``).
    """

    vertices: np.ndarray
    joints: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    bone_rotations: np.ndarray
    phenotypes: np.ndarray
    residual_cm: float
    axis_angle: np.ndarray
    warm: bool = False

    def parameters(self) -> dict:
        """The fit's parameters without the posed body (a few hundred floats, not 13,718 vertices):
        rotation (3, 3), translation (3,), scale, axis_angle (J, 3), phenotypes (6,), float64,
        residual_cm, warm. :func:`pose_parameters` poses them again; ``init`` starts a fit from them."""
        return {"rotation": self.rotation, "translation": self.translation, "scale": self.scale,
                "axis_angle": self.axis_angle, "phenotypes": self.phenotypes, "residual_cm": self.residual_cm,
                "warm": self.warm}


def pose_parameters(params: dict, body=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The registered body of :meth:`Registration.parameters` in the mesh's frame: vertices
    (13718, 3), joints (len(MAIN_BONES), 3) (the Registration's, to float32 round-off) and
    keypoints (23, 3) (COCO-17 + 6 foot keypoints), float64 metres. body: an AnnyBody (default
    get_body())."""
    import torch

    from hoi_pipeline.geometry.rotation import axis_angle_to_matrix
    from hoi_pipeline.human.anny_body import get_body

    body = get_body() if body is None else body
    p = body.identity_params()
    p.bone_rotations = axis_angle_to_matrix(torch.as_tensor(params["axis_angle"], dtype=torch.float32))[None]
    p.phenotypes = torch.as_tensor(params["phenotypes"], dtype=torch.float32)[None]
    with torch.no_grad():
        out = body(p)
    R = np.asarray(params["rotation"], np.float64)
    s, t = float(params["scale"]), np.asarray(params["translation"], np.float64)
    to_mesh = lambda x: s * x[0].numpy().astype(np.float64) @ R.T + t  # noqa: E731
    return to_mesh(out.vertices), to_mesh(out.joints), to_mesh(out.keypoints)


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
                  samples: int = 2000, seed: int = 0, body=None, init: dict | None = None) -> Registration:
    """Fit Anny to a body mesh (module docstring).

    Args:
        vertices: (V, 3) float, metres, any frame; faces: (F, 3) int: the mesh, any topology.
        up: (3,) the frame's up direction (BEHAVE's camera: image up, -y).
        rigid_steps: Adam steps of the similarity alone, from each heading; pose_steps: then of
            every parameter.
        samples: mesh surface samples and Anny vertices compared.
        seed: seeds the samples. body: an AnnyBody (default: human.anny_body.get_body()).
        init: :meth:`Registration.parameters` of a body close to this one (the previous frame of a
            sequence): no headings, no rigid steps, ``pose_steps`` of every parameter from there.

    Runs on one torch thread (human.fitting.torch_threads): the tensors are small, and a second
    intra-op thread on a busy 2-core machine (load 8.6) made the fit 5x slower (63 s against 12.5 s).
    """
    from hoi_pipeline.human.fitting import torch_threads

    with torch_threads(1):
        return _register_body(vertices, faces, up, rigid_steps, pose_steps, samples, seed, body, init)


def _register_body(vertices, faces, up, rigid_steps, pose_steps, samples, seed, body, init) -> Registration:
    import torch
    from scipy.spatial import cKDTree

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

    target_tree = cKDTree(target_np)

    def chamfer(points):
        """Mean squared nearest-neighbour distance both ways. The neighbours are found by KD-tree
        outside the graph and the loss differentiates the matched pairs' distances: the gradient
        of the min, without torch.cdist's (2000 x 2000) backward, which cost half of every step."""
        ours = points[subset]
        mine = ours.detach().numpy()
        to_target = torch.as_tensor(target_tree.query(mine)[1])
        to_ours = torch.as_tensor(cKDTree(mine).query(target_np)[1])
        return (ours - target[to_target]).square().sum(-1).mean() + (ours[to_ours] - target).square().sum(-1).mean()

    def fit(variables, steps, lr):
        opt = torch.optim.Adam(list(variables.values()), lr=lr)
        for _ in range(steps):
            opt.zero_grad()
            verts, _ = pose(**variables)
            loss = chamfer(verts) + POSE_PRIOR * variables["aa"].square().mean()
            loss.backward()
            opt.step()

    def rigid(rest_vertices, variables, steps, lr):
        """The similarity alone on the rest body, posed once: rigid steps cost no Anny pass."""
        opt = torch.optim.Adam([variables["rot6"], variables["t"], variables["log_s"]], lr=lr)
        for _ in range(steps):
            opt.zero_grad()
            R = rotation_6d_to_matrix(variables["rot6"])
            loss = chamfer(torch.exp(variables["log_s"]) * rest_vertices @ R.T + variables["t"])
            loss.backward()
            opt.step()
        return float(loss.detach())

    if init is not None:
        best = (None, {
            "rot6": torch.tensor(matrix_to_rotation_6d(np.asarray(init["rotation"], np.float64)), dtype=torch.float32),
            "t": torch.tensor(np.asarray(init["translation"], np.float64), dtype=torch.float32),
            "log_s": torch.tensor(np.log(float(init["scale"])), dtype=torch.float32),
            "aa": torch.tensor(np.asarray(init["axis_angle"], np.float64), dtype=torch.float32),
            "pheno_logit": torch.logit(torch.tensor(np.asarray(init["phenotypes"], np.float64),
                                                    dtype=torch.float32).clamp(1e-4, 1 - 1e-4)),
        })
    else:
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
            loss = rigid(rest, variables, rigid_steps, 0.02)
            if best is None or loss < best[0]:
                best = (loss, variables)
    variables = {k: v.detach().clone().requires_grad_(True) for k, v in best[1].items()}
    fit(variables, pose_steps, 0.01)
    with torch.no_grad():
        verts, joints = pose(**variables)
        residual = surface_distance_m(verts.numpy().astype(np.float64), body.faces.numpy(),
                                      np.asarray(vertices, np.float64), np.asarray(faces, np.int64), seed)
        return Registration(
            vertices=verts.numpy().astype(np.float64), joints=joints.numpy().astype(np.float64),
            rotation=rotation_6d_to_matrix(variables["rot6"]).numpy().astype(np.float64),
            translation=variables["t"].numpy().astype(np.float64), scale=float(torch.exp(variables["log_s"])),
            bone_rotations=axis_angle_to_matrix(variables["aa"]).numpy().astype(np.float64),
            phenotypes=torch.sigmoid(variables["pheno_logit"]).numpy().astype(np.float64),
            residual_cm=100.0 * residual, axis_angle=variables["aa"].numpy().astype(np.float64),
            warm=init is not None)


RESIDUAL_SAMPLES = (10_000, 50_000)
"""surface_distance_m: points measured on each surface, and the denser samples of the other
surface they find their nearest neighbour among."""


def surface_distance_m(vertices_a, faces_a, vertices_b, faces_b, seed: int = 0) -> float:
    """Mean distance between two mesh surfaces, both ways averaged, metres: RESIDUAL_SAMPLES[0]
    area-uniform points of each surface to their nearest of RESIDUAL_SAMPLES[1] points of the
    other. The samples' spacing leaves a floor: two samplings of one body measure about 0.2 cm.

    Args:
        vertices_a (Va, 3), faces_a (Fa, 3), vertices_b (Vb, 3), faces_b (Fb, 3): the meshes, metres.
        seed: seeds the samples.
    """
    from scipy.spatial import cKDTree

    from hoi_pipeline.geometry.surface_sampling import sample_surface

    rng = np.random.default_rng(seed)
    n, dense = RESIDUAL_SAMPLES
    out = 0.0
    for (va, fa), (vb, fb) in (((vertices_a, faces_a), (vertices_b, faces_b)), ((vertices_b, faces_b), (vertices_a, faces_a))):
        points = sample_surface(va, fa, n, rng)
        out += 0.5 * float(cKDTree(sample_surface(vb, fb, dense, rng)).query(points)[0].mean())
    return out


def register_sequence(meshes, up=(0.0, -1.0, 0.0), pose_steps: int = 150, warm_steps: int = 75,
                      rigid_steps: int = 40, seed: int = 0, body=None) -> list[dict]:
    """Register the bodies of consecutive frames of one sequence: the first from a cold start
    (:func:`register_body`'s headings, ``pose_steps``), each next one warm-started from the one
    before with ``warm_steps``; a warm fit whose residual exceeds WARM_FALLBACK times the previous
    frame's is fitted again from a cold start and the better of the two kept.

    Args:
        meshes: [(vertices (V, 3), faces (F, 3))] in frame order, metres, one frame; any topology,
            frame to frame too.
        up: (3,) the frame's up direction. rigid_steps: a cold start's, per heading. seed: seeds
            every frame's samples. body: an AnnyBody.

    Returns:
        :meth:`Registration.parameters` per frame (``warm`` says how each was started).
    """
    from hoi_pipeline.human.anny_body import get_body

    body = get_body() if body is None else body
    out = []
    for vertices, faces in meshes:
        reg = None
        if out:
            reg = register_body(vertices, faces, up, pose_steps=warm_steps, seed=seed, body=body, init=out[-1])
            if reg.residual_cm > WARM_FALLBACK * out[-1]["residual_cm"]:
                cold = register_body(vertices, faces, up, rigid_steps, pose_steps, seed=seed, body=body)
                reg = cold if cold.residual_cm < reg.residual_cm else reg
        if reg is None:
            reg = register_body(vertices, faces, up, rigid_steps, pose_steps, seed=seed, body=body)
        out.append(reg.parameters())
    return out
