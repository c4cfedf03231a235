"""Closed-form limb inverse kinematics for the Anny body: lay a hand on a surface point, put an
ankle on a floor point; and the hand geometry that needs (the plane a hand rests on). No
iterations: one two-bone solve per limb, numpy float64.

Rotations follow the local-ref convention of hoi_pipeline/human/anny_body.py: G_c = G_parent D_c,
G_c the world rotation of bone c relative to the identity pose, every D_c in world-aligned axes.
"Reference" vectors are vectors of the identity pose (between points carried by one bone); a
bone maps them into the world by its G. They are read off a posed body: v = G_c^T (x - head_c).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from hoi_pipeline.human.anny_body import MAIN_BONES, AnnyBody, BodyOutput

ELBOW_MAX_FLEXION = np.deg2rad(150.0)
KNEE_MAX_FLEXION = np.deg2rad(150.0)
_MIN_FLEXION = np.deg2rad(3.0)  # keeps the bend plane, hence the pole, defined


@dataclass
class Skeleton:
    """One posed body, numpy float64 copies of a BodyOutput's fields (see their docs)."""

    bone_heads: np.ndarray  # (104, 3) world
    bone_rotations: np.ndarray  # (104, 3, 3) world, relative to the identity pose
    vertices: np.ndarray  # (V, 3) world

    @classmethod
    def from_output(cls, out: BodyOutput, index: int = 0) -> "Skeleton":
        def get(x) -> np.ndarray:
            return x[index].detach().cpu().numpy().astype(np.float64)

        return cls(get(out.bone_heads), get(out.bone_rotations), get(out.vertices))

    def moved(self, offset: np.ndarray) -> "Skeleton":
        """The same body translated by offset (3,) metres."""
        return Skeleton(self.bone_heads + offset, self.bone_rotations, self.vertices + offset)

    def reference(self, bone: int, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points carried by a bone -> reference vectors from its head."""
        return (points - self.bone_heads[bone]) @ self.bone_rotations[bone]

    def segment(self, chain: list[int]) -> np.ndarray:
        """(3,) reference vector from the head of chain[0] to that of chain[-1], chain being
        consecutive bones (each the parent of the next)."""
        heads = self.bone_heads
        return sum(self.reference(a, heads[b]) for a, b in zip(chain[:-1], chain[1:]))


def unit(v: np.ndarray) -> np.ndarray:
    """v / |v| along the last axis."""
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two (3,) vectors (np.cross costs ~20x more on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by angle (radians) about axis (3,), right-handed (Rodrigues)."""
    x, y, z = unit(np.asarray(axis, dtype=np.float64))
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def align_frames(u0: np.ndarray, v0: np.ndarray, u1: np.ndarray, v1: np.ndarray) -> np.ndarray:
    """(3, 3) rotation R with R u0 || u1 exactly and R v0 as close to v1 as that allows
    (the parts of v0, v1 orthogonal to u0, u1 are aligned). Inputs (3,), any length."""

    def basis(u, v):
        e1 = unit(u)
        e2 = unit(v - (v @ e1) * e1)
        return np.stack([e1, e2, cross(e1, e2)], axis=1)

    return basis(u1, v1) @ basis(u0, v0).T


def twist_swing(rotation: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split rotation (3, 3) into twist @ swing: twist about unit axis (3,), swing about an axis
    orthogonal to it."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    along = np.dot([x, y, z], axis)
    # Swing-twist on the inverse: R^T = S T with T the projection of its quaternion on the axis.
    q = np.array([*(-along * axis), w])
    if np.linalg.norm(q) < 1e-9:  # a half-turn about an orthogonal axis: no twist
        return np.eye(3), rotation
    twist = Rotation.from_quat(q / np.linalg.norm(q)).as_matrix().T
    return twist, twist.T @ rotation


def two_bone(
    root: np.ndarray,
    a0: np.ndarray,
    b0: np.ndarray,
    hinge: np.ndarray,
    target: np.ndarray,
    pole: np.ndarray,
    max_flexion: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two-bone chain (upper bone, hinge joint, lower bone) reaching for a target.

    root (3,) world position of the chain's root joint (shoulder, hip); a0 (3,) reference
    vector root -> hinge joint; b0 (3,) reference vector hinge joint -> end (wrist, ankle);
    hinge (3,) unit reference hinge axis orthogonal to a0, a positive rotation about it is
    flexion; target (3,) world position for the end; pole (3,) world direction the hinge joint
    should point to, seen from the root-target line. Flexion is clamped to [3 deg, max_flexion]
    (radians): an out-of-reach target gets a straight limb pointing at it.

    Returns G_upper (3, 3) world rotation of the upper bone relative to the identity pose,
    D_lower (3, 3) the lower bone's local-ref rotation (bones between them at identity), and
    end (3,) the world position the end reaches.
    """
    b_perp = b0 - (b0 @ hinge) * hinge
    # Angle, about the hinge, from the upper bone's direction to the lower bone's.
    reference_bend = np.arctan2(cross(a0, b_perp) @ hinge, a0 @ b_perp)
    distance = np.linalg.norm(target - root)
    # |a0 + rot(bend) b0|^2 = |a0|^2 + |b0|^2 + 2 |a0| |b_perp| cos(bend), as a0 is orthogonal
    # to the hinge.
    cos_bend = (distance**2 - a0 @ a0 - b0 @ b0) / (2.0 * np.linalg.norm(a0) * np.linalg.norm(b_perp))
    bend = np.clip(np.arccos(np.clip(cos_bend, -1.0, 1.0)), _MIN_FLEXION, max_flexion)
    d_lower = axis_angle(hinge, bend - reference_bend)
    reach = a0 + d_lower @ b0
    # The hinge joint's offset from the root-end line goes to the pole side.
    offset = a0 - (a0 @ unit(reach)) * unit(reach)
    g_upper = align_frames(reach, offset, target - root, pole)
    return g_upper, d_lower, root + g_upper @ reach


def _set(rotations: np.ndarray, bone: str, value: np.ndarray) -> None:
    rotations[MAIN_BONES.index(bone)] = value


def _arm_bones(body: AnnyBody, side: str) -> dict[str, int]:
    names = ("shoulder01", "upperarm01", "upperarm02", "lowerarm01", "lowerarm02", "wrist")
    return {name: body.bone_index(f"{name}.{side}") for name in names}


def arm_segments(body: AnnyBody, skeleton: Skeleton, side: str) -> tuple[np.ndarray, np.ndarray]:
    """(3,) reference vectors shoulder -> elbow and elbow -> wrist of one arm, metres."""
    bone = _arm_bones(body, side)
    upper = skeleton.segment([bone["upperarm01"], bone["upperarm02"], bone["lowerarm01"]])
    lower = skeleton.segment([bone["lowerarm01"], bone["lowerarm02"], bone["wrist"]])
    return upper, lower


HAND_GROUPS = {"L": "left_hand", "R": "right_hand"}
"""AnnyBody.vertex_groups of the hand of each side."""


def hand_frame(body: AnnyBody, bone_heads: np.ndarray, side: str) -> np.ndarray:
    """Orthonormal frame of a hand from one body's (104, 3) bone heads, 'L' or 'R' side.

    Returns (3, 3) columns: palm normal (out of the palm), finger direction (wrist to the
    middle knuckle), their cross product. Holds in whatever frame the heads are in.
    """
    def head(name: str) -> np.ndarray:
        return bone_heads[body.bone_index(f"{name}.{side}")]

    fingers = unit(head("finger3-1") - head("wrist"))
    across = head("finger2-1") - head("finger5-1")
    # The palm of a left hand faces fingers x thumb-side; a right hand is its mirror image.
    normal = unit(cross(fingers, across)) * (1.0 if side == "L" else -1.0)
    return np.stack([normal, fingers, cross(normal, fingers)], axis=1)


@functools.cache
def _palm_landmarks(body: AnnyBody) -> dict[str, tuple[int, np.ndarray]]:
    """Per side, found once on the mid-range body in the identity pose (vertex indices hold
    across phenotypes): the palm centre, the hand vertex sticking out furthest on the palm
    side near the middle of the palm; and the direction, in hand_frame coordinates, of the
    plane the hand rests on with its palm centre closest to it. The hand is not flat (curled
    fingers, thumb in front of the palm), so that plane is tilted from the palm normal."""
    import torch

    with torch.no_grad():
        out = body(body.identity_params())
    heads, verts = (x[0].cpu().numpy().astype(np.float64) for x in (out.bone_heads, out.vertices))
    pitch, roll = np.meshgrid(np.deg2rad(np.arange(-40.0, 41.0, 2.5)),
                              np.deg2rad(np.arange(-60.0, 61.0, 2.5)))
    directions = np.stack(
        [np.cos(pitch) * np.cos(roll), np.sin(pitch), np.cos(pitch) * np.sin(roll)], axis=-1
    ).reshape(-1, 3)
    landmarks = {}
    for side, group in HAND_GROUPS.items():
        indices = body.vertex_groups[group]
        frame = hand_frame(body, heads, side)
        wrist, knuckle = (heads[body.bone_index(f"{b}.{side}")] for b in ("wrist", "finger3-1"))
        middle = 0.5 * (wrist + knuckle)
        offset = verts[indices] - middle
        # Height above the palm, penalised by the distance from the palm's normal axis.
        lateral = np.linalg.norm(offset - np.outer(offset @ frame[:, 0], frame[:, 0]), axis=1)
        palm = int(indices[np.argmax(offset @ frame[:, 0] - 2.0 * lateral)])
        gap = ((verts[indices] - verts[palm]) @ frame @ directions.T).max(axis=0)
        landmarks[side] = palm, directions[np.argmin(gap)]
    return landmarks


def palm_vertex(body: AnnyBody, side: str) -> int:
    """Index of the vertex at the centre of the palm of one side."""
    return _palm_landmarks(body)[side][0]


def palm_plane(
    body: AnnyBody, bone_heads: np.ndarray, vertices: np.ndarray, side: str
) -> tuple[np.ndarray, float]:
    """Plane a hand rests on, from one posed body's (104, 3) bone heads and (V, 3) vertices
    (numpy, any frame). Returns its unit normal (3,) pointing out of the palm side and its
    height (metres) above the wrist joint along it: every hand vertex x has
    (x - wrist) . normal <= height, with equality where the hand touches."""
    normal = hand_frame(body, bone_heads, side) @ _palm_landmarks(body)[side][1]
    wrist = bone_heads[body.bone_index(f"wrist.{side}")]
    return normal, float(((vertices[body.vertex_groups[HAND_GROUPS[side]]] - wrist) @ normal).max())


@dataclass(frozen=True)
class Hand:
    """One hand's shape in its wrist's reference axes (metres), which no arm pose changes.

    side 'L' or 'R'; normal (3,) unit normal of the plane the hand rests on (out of the palm),
    at `height` above the wrist joint (palm_plane); fingers (3,) unit direction of the
    fingers; palm (3,) vector from the wrist joint to the palm centre.
    """

    side: str
    normal: np.ndarray
    height: float
    fingers: np.ndarray
    palm: np.ndarray


def hand_shape(body: AnnyBody, skeleton: Skeleton, side: str) -> Hand:
    """The Hand of one side of a posed body."""
    wrist = body.bone_index(f"wrist.{side}")
    head = skeleton.bone_heads[wrist]
    normal, height = palm_plane(body, skeleton.bone_heads, skeleton.vertices, side)
    fingers = hand_frame(body, skeleton.bone_heads, side)[:, 1]
    return Hand(
        side=side,
        normal=skeleton.reference(wrist, head + normal),
        height=height,
        fingers=skeleton.reference(wrist, head + fingers),
        palm=skeleton.reference(wrist, skeleton.vertices[palm_vertex(body, side)]),
    )


def hand_on_surface(
    hand: Hand,
    point: np.ndarray,
    normal: np.ndarray,
    finger_direction: np.ndarray,
    clearance: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where a hand must be to lie on a surface point (arguments as in solve_arm).

    The hand rests with its most protruding points (fingertips, palm heel, thumb) on a plane
    `clearance` metres off the surface, so that a flat surface is not penetrated, with its
    palm centre over the point. Returns G_hand (3, 3) the hand's world rotation relative to
    the identity pose, wrist (3,) the world position of the wrist joint, palm (3,) the world
    vector from the wrist joint to the palm centre.
    """
    g_hand = align_frames(hand.normal, hand.fingers, -normal, finger_direction)
    palm = g_hand @ hand.palm
    return g_hand, point - palm + (clearance + hand.height + palm @ normal) * normal, palm


@dataclass
class ArmSolution:
    """An arm laid on a surface point (solve_arm): the world positions its joints reach, and
    the world rotations (relative to the identity pose) that apply() turns into local-ref
    rotations of upperarm01, lowerarm01, lowerarm02 and wrist."""

    side: str
    shoulder: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    palm: np.ndarray  # the palm centre
    g_parent: np.ndarray  # shoulder01, which stays
    g_upper: np.ndarray
    d_elbow: np.ndarray
    g_hand: np.ndarray
    forearm: np.ndarray  # unit reference direction of the forearm, the twist axis

    def apply(self, rotations: np.ndarray) -> None:
        """Write the arm into (len(MAIN_BONES), 3, 3) local-ref rotations, in place."""
        # The forearm twist bone takes the hand's rotation about the forearm, the wrist what remains.
        d_twist, d_wrist = twist_swing((self.g_upper @ self.d_elbow).T @ self.g_hand, self.forearm)
        _set(rotations, f"upperarm01.{self.side}", self.g_parent.T @ self.g_upper)
        _set(rotations, f"lowerarm01.{self.side}", self.d_elbow)
        _set(rotations, f"lowerarm02.{self.side}", d_twist)
        _set(rotations, f"wrist.{self.side}", d_wrist)


def solve_arm(
    body: AnnyBody,
    skeleton: Skeleton,
    hand: Hand,
    point: np.ndarray,
    normal: np.ndarray,
    finger_direction: np.ndarray,
    pole: np.ndarray,
    clearance: float = 0.005,
) -> ArmSolution:
    """The arm that lays one hand on a surface point (see hand_on_surface).

    body: the AnnyBody; skeleton: the posed body (its shoulder stays); hand: the Hand of the
    arm's side; point (3,) world surface point; normal (3,) unit outward surface normal there,
    the palm faces against it; finger_direction (3,) world direction the fingers should point
    to, projected on the surface plane; pole (3,) world direction the elbow should point to;
    clearance metres between the hand's resting plane and the surface. The palm centre ends
    within ~1.5 cm of the point when the arm reaches it.
    """
    side = hand.side
    g_hand, wrist_target, palm = hand_on_surface(hand, point, normal, finger_direction, clearance)
    bone = _arm_bones(body, side)
    a0, b0 = arm_segments(body, skeleton, side)
    shoulder = skeleton.bone_heads[bone["upperarm01"]]
    g_upper, d_elbow, wrist = two_bone(
        shoulder,
        a0,
        b0,
        unit(cross(a0, b0)),  # the reference elbow is bent, which defines its hinge
        wrist_target,
        pole,
        ELBOW_MAX_FLEXION,
    )
    return ArmSolution(
        side=side,
        shoulder=shoulder,
        elbow=shoulder + g_upper @ a0,
        wrist=wrist,
        palm=wrist + palm,
        g_parent=skeleton.bone_rotations[bone["shoulder01"]],
        g_upper=g_upper,
        d_elbow=d_elbow,
        g_hand=g_hand,
        forearm=unit(b0),
    )


def leg_segments(body: AnnyBody, skeleton: Skeleton, side: str) -> tuple[np.ndarray, np.ndarray]:
    """(3,) reference vectors hip -> knee and knee -> ankle of one leg, metres."""
    bone = [body.bone_index(f"{name}.{side}") for name in
            ("upperleg01", "upperleg02", "lowerleg01", "lowerleg02", "foot")]
    return skeleton.segment(bone[:3]), skeleton.segment(bone[2:])


def place_foot(
    body: AnnyBody,
    skeleton: Skeleton,
    rotations: np.ndarray,
    side: str,
    ankle: np.ndarray,
    pole: np.ndarray,
    foot_rotation: np.ndarray,
) -> np.ndarray:
    """Leg rotations that put one ankle at a world point with the foot at a given orientation.

    skeleton: the body posed with `rotations`; rotations (len(MAIN_BONES), 3, 3) local-ref,
    updated in place for upperleg01, lowerleg01 and foot of side 'L' or 'R' (the hip does not
    move); ankle (3,) world target of the ankle joint; pole (3,) world direction the knee
    should point to; foot_rotation (3, 3) world rotation of the foot relative to the identity
    pose (a rotation about Z keeps the sole flat on the floor).

    Returns (3,) the world position the ankle reaches.
    """
    a0, b0 = leg_segments(body, skeleton, side)
    # The reference knee is almost straight: its hinge is the body's left-right axis, made
    # orthogonal to the thigh.
    hinge = unit(np.array([1.0, 0.0, 0.0]) - unit(a0)[0] * unit(a0))
    hip = skeleton.bone_heads[body.bone_index(f"upperleg01.{side}")]
    g_upper, d_knee, reached = two_bone(hip, a0, b0, hinge, ankle, pole, KNEE_MAX_FLEXION)
    g_parent = skeleton.bone_rotations[body.bone_index(f"pelvis.{side}")]
    _set(rotations, f"upperleg01.{side}", g_parent.T @ g_upper)
    _set(rotations, f"lowerleg01.{side}", d_knee)
    # lowerleg02 is a twist bone kept at the identity.
    _set(rotations, f"foot.{side}", (g_upper @ d_knee).T @ foot_rotation)
    return reached
