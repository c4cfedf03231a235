"""Anny body model wrapper: body parameters -> posed mesh, joints and keypoints in the world frame.

World frame (docs/CONVENTIONS.md): Z up, metres. A body whose root rotation is the identity
faces -Y and has its left side on +X. The feet of the identity pose lie 0.8-0.9 m below the
pelvis; nothing puts the body on the floor here, the scene composer does
(hoi_pipeline/data/scene.py).

Pose parameterisation ("local-ref", Anny's): every bone carries a rotation D_c expressed in
world-aligned axes and applied about the bone's head, after its parent's. The identity pose is
Anny's reference A-pose (arms 45 deg down, forearms bent forward, feet flat), with the root
bone (pelvis centre) at the origin. In terms of G_c, the world rotation of a bone relative to
its orientation in the identity pose: G_c = G_parent D_c, G_root = root_rotation, and a vector
v between points carried by bone c in the identity pose becomes G_c v. Only the MAIN_BONES are
exposed; every other bone (twist, fingers, toes, eyes) keeps the identity.

Anny is built once per process and (device, dtype, skinning) by get_body(); its first
construction builds a cache under ANNY_CACHE_DIR (about a minute), later ones take ~1 s.
Heavy imports (torch, anny) happen inside functions so that importing this module is cheap.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

PHENOTYPES: tuple[str, ...] = ("gender", "age", "muscle", "weight", "height", "proportions")
"""Anny phenotype names, in the column order of BodyParams.phenotypes; each in [0, 1].
gender 0 = male, 1 = female; age 1/3 = child, 2/3 = young adult, 1 = old."""

MAIN_BONES: tuple[str, ...] = (
    "spine05",  # lower spine at the pelvis centre: bends the whole trunk
    "spine03",  # mid spine
    "spine01",  # upper spine (chest)
    "neck01",
    "head",
    "clavicle.L",
    "upperarm01.L",  # shoulder joint
    "lowerarm01.L",  # elbow
    "lowerarm02.L",  # forearm twist (pronation / supination), mid-forearm
    "wrist.L",
    "clavicle.R",
    "upperarm01.R",
    "lowerarm01.R",
    "lowerarm02.R",
    "wrist.R",
    "upperleg01.L",  # hip joint
    "lowerleg01.L",  # knee
    "foot.L",  # ankle
    "upperleg01.R",
    "lowerleg01.R",
    "foot.R",
)
"""Bones whose local-ref rotations are parameters, in the order of BodyParams.bone_rotations
and of BodyOutput.joints. The joint of a bone is its head: spine05 = pelvis centre,
upperarm01 = shoulder, lowerarm01 = elbow, wrist = wrist, upperleg01 = hip, lowerleg01 = knee,
foot = ankle."""

ANNY_TO_OPENCV = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Rotation R_cw of a camera looking along world +Y with world up (+Z) as image up:
(x, y, z) -> (x, -z, y). Such a camera placed at -Y sees the front of an identity-rooted body."""

_HAND_BONE_PREFIXES = ("wrist", "metacarpal", "finger")
_ARM_BONE_PREFIXES = ("upperarm", "lowerarm") + _HAND_BONE_PREFIXES
_SEAT_BONES = ("spine05", "pelvis", "upperleg01", "upperleg02")
_TORSO_BONES = ("spine05", "spine04", "spine03", "spine02", "spine01", "clavicle", "shoulder01")
_FOOT_BONE_PREFIXES = ("foot", "toe")


def world_to_camera(points: Any, R_cw: Any, t_cw: Any) -> Any:
    """Camera-frame points x_cam = R_cw @ x_world + t_cw (numpy arrays or torch tensors).

    points (..., N, 3) metres in the world frame; R_cw (..., 3, 3); t_cw (..., 3) metres.
    Returns (..., N, 3) in the camera frame (OpenCV: x right, y down, z forward). Leading
    dimensions broadcast; differentiable for tensors.
    """
    return points @ R_cw.swapaxes(-1, -2) + t_cw[..., None, :]


@dataclass
class BodyParams:
    """Parameters of B bodies; numpy arrays or torch tensors (float).

    root_rotation: (B, 3, 3) world rotation of the root (pelvis) bone.
    root_translation: (B, 3) world position of the root bone's head (pelvis centre), metres.
    bone_rotations: (B, len(MAIN_BONES), 3, 3) local-ref rotations of MAIN_BONES.
    phenotypes: (B, len(PHENOTYPES)) values in [0, 1].
    """

    root_rotation: Any
    root_translation: Any
    bone_rotations: Any
    phenotypes: Any


@dataclass
class BodyOutput:
    """Posed bodies, torch tensors in the world frame (metres).

    vertices: (B, 13718, 3) posed mesh vertices.
    joints: (B, len(MAIN_BONES), 3) heads of MAIN_BONES.
    keypoints: (B, 23, 3) COCO-17 keypoints then the six foot keypoints (AnnyBody.keypoint_names).
    bone_heads: (B, 104, 3) posed heads of all Anny bones (AnnyBody.bone_names order).
    bone_rotations: (B, 104, 3, 3) world rotation of every bone relative to its orientation in
        the identity pose (G above).
    """

    vertices: Any
    joints: Any
    keypoints: Any
    bone_heads: Any
    bone_rotations: Any


class AnnyBody:
    """Anny with the main-bone parameterisation; construct through get_body().

    Attributes: faces (27420, 3) int64 tensor (watertight triangle mesh); bone_names (104);
    main_bone_indices (len(MAIN_BONES),) indices into bone_names; keypoint_names (23);
    vertex_groups: name -> int64 numpy array of vertex indices, grouped by the bone that weighs
    most on each vertex: 'arms' (both, from the shoulder joints down, hands included),
    'left_hand' / 'right_hand' (wrist, palm, fingers), 'seat' (buttocks
    and thighs), 'torso' (trunk, without arms, neck and head), 'left_foot' / 'right_foot'.
    """

    def __init__(self, device: str = "cpu", dtype: Any = None, skinning: str = "lbs"):
        import anny
        import torch

        dtype = torch.float32 if dtype is None else dtype
        # "lbs" is plain torch (no kernel compilation, deterministic); "warp_lbs" is faster from
        # batch ~16 up and lighter on GPU memory.
        model = anny.Anny(pose_parameterization="local-ref", skinning_method=skinning)
        self.model = model.to(device=device, dtype=dtype)
        if list(self.model.phenotype_labels) != list(PHENOTYPES):
            raise RuntimeError(
                f"anny phenotypes {self.model.phenotype_labels} differ from {PHENOTYPES}"
            )
        self.keypoint_regressor = anny.KeypointsRegressor.coco(self.model)
        self.keypoint_names: tuple[str, ...] = tuple(self.keypoint_regressor.labels)
        self.bone_names: tuple[str, ...] = tuple(self.model.bone_labels)
        self.device = torch.device(device)
        self.dtype = dtype
        self.faces = self.model.faces.to(device=device, dtype=torch.int64)
        self.main_bone_indices = torch.tensor(
            [self.bone_names.index(b) for b in MAIN_BONES], device=device
        )
        self.vertex_groups = self._vertex_groups()

    def bone_index(self, name: str) -> int:
        """Index of an Anny bone in bone_names (and in BodyOutput's 104-bone arrays)."""
        return self.bone_names.index(name)

    def identity_params(self, batch_size: int = 1) -> BodyParams:
        """Identity pose at the world origin with mid-range (0.5) phenotypes, as tensors."""
        import torch

        eye = torch.eye(3, dtype=self.dtype, device=self.device)
        return BodyParams(
            root_rotation=eye.expand(batch_size, 3, 3).clone(),
            root_translation=torch.zeros(batch_size, 3, dtype=self.dtype, device=self.device),
            bone_rotations=eye.expand(batch_size, len(MAIN_BONES), 3, 3).clone(),
            phenotypes=torch.full(
                (batch_size, len(PHENOTYPES)), 0.5, dtype=self.dtype, device=self.device
            ),
        )

    def __call__(self, params: BodyParams) -> BodyOutput:
        """Pose B bodies; differentiable with respect to every tensor in params."""
        import torch

        def tensor(x: Any) -> Any:
            return torch.as_tensor(x, dtype=self.dtype, device=self.device)

        root_rotation = tensor(params.root_rotation)
        bone_rotations = tensor(params.bone_rotations)
        batch_size = bone_rotations.shape[0]
        pose = torch.eye(4, dtype=self.dtype, device=self.device).repeat(
            batch_size, len(self.bone_names), 1, 1
        )
        pose[:, 0, :3, :3] = root_rotation
        pose[:, 0, :3, 3] = tensor(params.root_translation)
        pose[:, self.main_bone_indices, :3, :3] = bone_rotations
        out = self.model(pose_parameters=pose, phenotype_kwargs=tensor(params.phenotypes))
        bone_poses = out["bone_poses"]
        # Bone orientations of the identity pose: Anny's reference orientations when it has
        # them (they differ from the rest orientations of the phenotype's rest mesh).
        reference = self.model.reference_bone_orientations
        if reference is None:
            reference = out["rest_bone_poses"][..., :3, :3]
        bone_heads = bone_poses[..., :3, 3]
        return BodyOutput(
            vertices=out["vertices"],
            joints=bone_heads[:, self.main_bone_indices],
            keypoints=self.keypoint_regressor(out),
            bone_heads=bone_heads,
            bone_rotations=bone_poses[..., :3, :3] @ reference.transpose(-1, -2),
        )

    def _dominant_bones(self) -> Any:
        weights = self.model.vertex_bone_weights
        indices = self.model.vertex_bone_indices
        return indices.gather(1, weights.argmax(1, keepdim=True))[:, 0].long()

    def _vertex_groups(self) -> dict[str, np.ndarray]:
        dominant = self._dominant_bones().cpu().numpy()

        def group(keep) -> np.ndarray:
            bones = [i for i, name in enumerate(self.bone_names) if keep(name)]
            return np.flatnonzero(np.isin(dominant, bones))

        def base(name: str) -> str:
            return name.split(".")[0]

        def side_group(prefixes: tuple[str, ...], side: str):
            return group(lambda n: n.endswith("." + side) and n.startswith(prefixes))

        return {
            "arms": group(lambda n: n.startswith(_ARM_BONE_PREFIXES)),
            "left_hand": side_group(_HAND_BONE_PREFIXES, "L"),
            "right_hand": side_group(_HAND_BONE_PREFIXES, "R"),
            "seat": group(lambda n: base(n) in _SEAT_BONES),
            "torso": group(lambda n: base(n) in _TORSO_BONES),
            "left_foot": side_group(_FOOT_BONE_PREFIXES, "L"),
            "right_foot": side_group(_FOOT_BONE_PREFIXES, "R"),
        }


@functools.cache
def get_body(device: str = "cpu", skinning: str = "lbs") -> AnnyBody:
    """The process-wide float32 AnnyBody for a device and skinning method ('lbs' or 'warp_lbs')."""
    return AnnyBody(device=device, skinning=skinning)
