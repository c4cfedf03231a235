"""Interaction pose priors and phenotype sampling for synthetic humans.

sample_pose() builds a whole-body pose for an interaction kind and style from rotations of the
MAIN_BONES of hoi_pipeline/human/anny_body.py (local-ref: world-aligned axes, about each bone's
head), with random variation drawn from a numpy Generator. The poses stand on their own (arms
where the interaction puts them, roughly) and are refined by the scene composer
(hoi_pipeline/data/scene.py), which moves the contact limbs onto the object by inverse
kinematics (hoi_pipeline/human/ik.py).

Axes of the rotations (body facing -Y, left on +X, verified against Anny): about +X, a bend
forward of the spine or head, a knee flexion, a hip or shoulder extension (so flexion, thigh or
arm forward, is about -X); about +Y for the left arm, adduction (towards the body); about -Y for
the left leg, abduction; about +Y for the spine, a bend to the left. The right side mirrors the
left: rotation vector (x, y, z) -> (x, -y, -z).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hoi_pipeline.human.anny_body import MAIN_BONES, PHENOTYPES
from hoi_pipeline.human.ik import axis_angle

STYLES: dict[str, tuple[str, ...]] = {
    "sit": ("thighs", "armrests"),  # hands on the thighs, or on the chair's armrests
    "carry": ("front", "side", "back"),  # two hands in front, one hand at the side, backpack
    "push": ("two_hands", "one_hand"),  # hands on a table top, leaning on it
    "touch": ("one_hand", "two_hands"),  # reaching forward to a monitor or keyboard
    "hold_ball": ("front",),  # both hands on a large ball in front
    "mat": ("stand", "hold", "kneel", "lie_back", "lie_front"),  # standing, kneeling or lying on a
    # flat mat, or holding a rolled mat in front
    "nearby": ("stand", "walk", "look"),  # no contact: the object on the floor near the person
    "kick": ("left_foot", "right_foot"),  # a ball on the floor touched by the named foot
}
"""Interaction kinds and their styles. nearby, kick and the mat's kneel and lie_* are composed
only with scene.compose(interactions='behave'); the order of the kinds and of the styles already
there is fixed (scene.choose_style draws from it)."""

KINDS: tuple[str, ...] = tuple(STYLES)

PHENOTYPE_RANGES: dict[str, tuple[float, float]] = {
    "gender": (0.0, 1.0),  # male .. female
    "age": (0.6, 0.95),  # adults: 2/3 is Anny's young adult, 1 old
    "muscle": (0.2, 0.8),
    "weight": (0.2, 0.8),
    # Anny's height spans 1.2-2.4 m; this range gives adults of about 1.5-1.95 m.
    "height": (0.25, 0.55),
    "proportions": (0.2, 0.8),
}
"""Uniform sampling range of each phenotype, within Anny's [0, 1]."""

# Elbow flexion axis and forearm direction of the left arm in the identity pose (its forearm
# is bent forward there), of the mid-range body.
_LEFT_ELBOW_HINGE = np.array([-0.743, -0.047, -0.667])
_LEFT_FOREARM = np.array([0.511, -0.684, -0.521])


@dataclass(frozen=True)
class Pose:
    """A body pose, numpy float64.

    kind, style: from STYLES. hands: the sides ('L', 'R') whose hands touch the object.
    root_rotation (3, 3): world rotation of the pelvis (a tilt: the body faces -Y; lying, a
    quarter turn about X: face up with the head towards +Y, or face down with the head towards -Y).
    bone_rotations (len(MAIN_BONES), 3, 3): local-ref rotations of MAIN_BONES.
    """

    kind: str
    style: str
    hands: tuple[str, ...]
    root_rotation: np.ndarray
    bone_rotations: np.ndarray


def sample_phenotypes(rng: np.random.Generator) -> np.ndarray:
    """(len(PHENOTYPES),) phenotype values, uniform within PHENOTYPE_RANGES."""
    low, high = np.array([PHENOTYPE_RANGES[name] for name in PHENOTYPES]).T
    return rng.uniform(low, high)


def sample_pose(kind: str, style: str, rng: np.random.Generator) -> Pose:
    """A random pose of one interaction style. Raises ValueError for an unknown kind or style."""
    if style not in STYLES.get(kind, ()):
        raise ValueError(f"unknown interaction {kind!r} / style {style!r}; known: {STYLES}")
    builder = _PoseBuilder(rng)
    hands = _BUILDERS[kind](builder, style)
    return Pose(kind, style, hands, builder.root, builder.rotations())


def lean_forward(pose: Pose, angle: float) -> Pose:
    """The pose bent forward by angle radians more, half at the hips (the pelvis pitches, the
    legs keep their world orientation) and half in the spine."""
    builder = _PoseBuilder(None)
    builder.root = pose.root_rotation
    builder.bones = dict(zip(MAIN_BONES, pose.bone_rotations))
    builder.bend(np.rad2deg(angle))
    return Pose(pose.kind, pose.style, pose.hands, builder.root, builder.rotations())


class _PoseBuilder:
    """Accumulates bone rotations (degrees in, matrices out); left-side values are mirrored for
    the right side by the helpers that take a side."""

    def __init__(self, rng: np.random.Generator | None):
        self.rng = rng
        self.root = np.eye(3)
        self.bones = {name: np.eye(3) for name in MAIN_BONES}

    def jitter(self, mean: float, spread: float) -> float:
        return mean + spread * self.rng.uniform(-1.0, 1.0)

    def rotate(self, bone: str, rotvec_deg, side: str | None = None) -> None:
        """Compose a rotation (rotation vector, degrees, of the left side when side is given)
        after the bone's current one."""
        v = np.deg2rad(np.asarray(rotvec_deg, dtype=np.float64))
        if side == "R":
            v = v * np.array([1.0, -1.0, -1.0])
        name = bone if side is None else f"{bone}.{side}"
        if np.linalg.norm(v) > 0:
            self.bones[name] = axis_angle(v, np.linalg.norm(v)) @ self.bones[name]

    def arm(self, side: str, flexion: float, adduction: float, elbow: float, twist: float = 0.0):
        """Shoulder flexion (arm forward) and adduction (towards the body, the identity arm
        being 45 deg down), elbow flexion from the identity pose's ~40 deg, forearm twist
        (about the forearm), all in degrees."""
        # Adduction first (in the frontal plane), then flexion (in the sagittal plane).
        self.rotate("upperarm01", [0.0, adduction, 0.0], side)
        self.rotate("upperarm01", [-flexion, 0.0, 0.0], side)
        self.rotate("lowerarm01", _LEFT_ELBOW_HINGE * elbow, side)
        self.rotate("lowerarm02", _LEFT_FOREARM * twist, side)

    def relaxed_arm(self, side: str) -> None:
        self.arm(side, self.jitter(5, 8), self.jitter(36, 5), self.jitter(-10, 10))

    def trunk(self, bend: float, side_bend: float = 0.0) -> None:
        """Forward bend (degrees) of the spine, spread over its three main bones."""
        for bone, share in (("spine05", 0.3), ("spine03", 0.4), ("spine01", 0.3)):
            self.rotate(bone, [share * bend, share * side_bend, 0.0])

    def head(self) -> None:
        self.rotate("neck01", [self.jitter(3, 6), self.jitter(0, 4), self.jitter(0, 8)])
        self.rotate("head", [self.jitter(3, 8), self.jitter(0, 4), self.jitter(0, 12)])

    def standing(self) -> None:
        """Legs under the body, knees a little bent, feet flat and turned out a little."""
        for side in ("L", "R"):
            self.rotate("upperleg01", [0.0, -self.jitter(0, 2.5), 0.0], side)
            self.rotate("upperleg01", [self.jitter(0, 6), 0.0, 0.0], side)
            self.rotate("lowerleg01", [self.jitter(6, 6), 0.0, 0.0], side)
            self.flat_foot(side, self.jitter(6, 6))

    def bend(self, angle: float) -> None:
        """Bend forward by angle degrees: half at the hips (the pelvis pitches forward, the
        thighs turn back to keep their world orientation), half in the spine."""
        pitch = axis_angle([1.0, 0.0, 0.0], np.deg2rad(0.5 * angle))
        for side in ("L", "R"):
            thigh = f"upperleg01.{side}"
            self.bones[thigh] = (pitch @ self.root).T @ self.root @ self.bones[thigh]
        self.root = pitch @ self.root
        self.trunk(0.5 * angle)

    def sitting(self) -> None:
        """Thighs forward (hips ~90 deg), knees ~90 deg, pelvis tilted back a little."""
        tilt = self.jitter(6, 6)
        self.root = axis_angle([1.0, 0.0, 0.0], np.deg2rad(-tilt)) @ self.root
        spread = self.jitter(3, 4)
        for side in ("L", "R"):
            # Spread first (in the frontal plane), then flexion.
            self.rotate("upperleg01", [0.0, -spread, 0.0], side)
            self.rotate("upperleg01", [-(self.jitter(90, 8) - tilt), 0.0, 0.0], side)
            self.rotate("lowerleg01", [self.jitter(90, 12), 0.0, 0.0], side)
            self.flat_foot(side, self.jitter(8, 8))
        self.trunk(tilt + self.jitter(5, 8))

    def flat_foot(self, side: str, yaw_out: float) -> None:
        """Foot flat on the floor (world orientation = the identity pose's, turned outwards by
        yaw_out degrees), whatever the leg above it."""
        leg = self.root @ self.bones[f"upperleg01.{side}"] @ self.bones[f"lowerleg01.{side}"]
        sign = 1.0 if side == "L" else -1.0
        self.bones[f"foot.{side}"] = leg.T @ axis_angle([0.0, 0.0, 1.0], np.deg2rad(sign * yaw_out))

    def rotations(self) -> np.ndarray:
        return np.stack([self.bones[name] for name in MAIN_BONES])


def _sit(b: _PoseBuilder, style: str) -> tuple[str, ...]:
    b.sitting()
    b.head()
    for side in ("L", "R"):
        if style == "thighs":
            b.arm(side, b.jitter(30, 10), b.jitter(30, 6), b.jitter(35, 15), b.jitter(30, 20))
        else:  # armrests: forearms forward, about horizontal
            b.arm(side, b.jitter(10, 8), b.jitter(35, 5), b.jitter(50, 10))
    return ("L", "R") if style == "armrests" else ()


def _carry(b: _PoseBuilder, style: str) -> tuple[str, ...]:
    b.head()
    if style == "front":
        b.standing()
        b.trunk(-b.jitter(5, 5))  # leaning back against the load
        for side in ("L", "R"):
            b.arm(side, b.jitter(35, 12), b.jitter(20, 8), b.jitter(45, 15))
        return ("L", "R")
    if style == "side":
        side = "L" if b.rng.random() < 0.5 else "R"
        other = "R" if side == "L" else "L"
        b.standing()
        # Leaning away from the load.
        b.trunk(b.jitter(0, 3), (1.0 if side == "R" else -1.0) * b.jitter(6, 4))
        b.arm(side, b.jitter(0, 5), b.jitter(28, 4), b.jitter(-25, 8))
        b.relaxed_arm(other)
        return (side,)
    # back: a backpack; hands free or on the straps at the chest
    b.standing()
    b.trunk(b.jitter(6, 5))
    straps = b.rng.random() < 0.5
    for side in ("L", "R"):
        if straps:
            b.arm(side, b.jitter(15, 8), b.jitter(30, 5), b.jitter(85, 10))
        else:
            b.relaxed_arm(side)
    return ()


def _reach_forward(b: _PoseBuilder, sides: tuple[str, ...], lean: float, flexion: float) -> None:
    b.standing()
    b.bend(lean)
    b.head()
    for side in ("L", "R"):
        if side in sides:
            b.arm(side, b.jitter(flexion, 12), b.jitter(25, 8), b.jitter(-15, 10))
        else:
            b.relaxed_arm(side)


def _push(b: _PoseBuilder, style: str) -> tuple[str, ...]:
    sides = ("L", "R") if style == "two_hands" else ("L" if b.rng.random() < 0.5 else "R",)
    _reach_forward(b, sides, b.jitter(20, 10), 60.0)
    return sides


def _touch(b: _PoseBuilder, style: str) -> tuple[str, ...]:
    sides = ("L", "R") if style == "two_hands" else ("L" if b.rng.random() < 0.5 else "R",)
    _reach_forward(b, sides, b.jitter(10, 10), 55.0)
    return sides


def _hold_ball(b: _PoseBuilder, style: str) -> tuple[str, ...]:
    b.standing()
    b.trunk(-b.jitter(2, 4))
    b.head()
    for side in ("L", "R"):
        b.arm(side, b.jitter(40, 10), b.jitter(10, 8), b.jitter(30, 15))
    return ("L", "R")


def _mat(b: _PoseBuilder, style: str) -> tuple[str, ...]:
    if style in ("kneel", "lie_back", "lie_front"):
        return _mat_floor(b, style)
    b.standing()
    b.trunk(b.jitter(2, 4))
    b.head()
    for side in ("L", "R"):
        if style == "hold":
            b.arm(side, b.jitter(30, 10), b.jitter(25, 8), b.jitter(45, 15), b.jitter(-40, 20))
        else:
            b.relaxed_arm(side)
    return ("L", "R") if style == "hold" else ()


def _kneel(b: _PoseBuilder) -> None:
    """Kneeling upright or sitting back a little: the shins about horizontal behind the knees,
    the feet stretched back along them (insteps down), the trunk upright."""
    lean = b.jitter(15, 15)  # thighs forward of vertical, degrees
    spread = b.jitter(4, 4)
    for side in ("L", "R"):
        b.rotate("upperleg01", [0.0, -spread, 0.0], side)
        b.rotate("upperleg01", [-lean, 0.0, 0.0], side)
        # The shin pitched 90 deg (+-4) from the vertical: horizontal, backwards.
        b.rotate("lowerleg01", [lean + b.jitter(90, 4), 0.0, 0.0], side)
        _pointed_foot(b, side, b.jitter(180, 6))
    b.trunk(b.jitter(0.5 * lean, 6))
    b.head()
    for side in ("L", "R"):
        if b.rng.random() < 0.5:
            b.relaxed_arm(side)
        else:  # hands on the thighs
            b.arm(side, b.jitter(25, 8), b.jitter(30, 6), b.jitter(40, 15))


def _pointed_foot(b: _PoseBuilder, side: str, pitch: float) -> None:
    """The foot's world orientation pitched `pitch` degrees about +X from the identity pose's
    (90: toes down, 180: toes back, sole up), whatever the leg above it."""
    leg = b.root @ b.bones[f"upperleg01.{side}"] @ b.bones[f"lowerleg01.{side}"]
    b.bones[f"foot.{side}"] = leg.T @ axis_angle([1.0, 0.0, 0.0], np.deg2rad(pitch))


def _lying(b: _PoseBuilder, face_up: bool) -> None:
    """Lying flat: the pelvis a quarter turn about X (face up, head towards +Y; or face down,
    head towards -Y), legs about straight, arms along the body or out to the sides, the head
    turned to one side when face down."""
    b.root = axis_angle([1.0, 0.0, 0.0], np.deg2rad(-90.0 if face_up else 90.0))
    spread = b.jitter(5, 4)
    for side in ("L", "R"):
        b.rotate("upperleg01", [0.0, -spread, 0.0], side)
        b.rotate("lowerleg01", [b.jitter(4, 4), 0.0, 0.0], side)
        b.rotate("foot", [b.jitter(15, 10) if face_up else b.jitter(70, 8), 0.0, 0.0], side)
        if face_up:
            b.arm(side, b.jitter(0, 6), b.jitter(25, 20), b.jitter(-15, 10))
        else:  # the arms straight and a little up off the floor beside the body
            b.arm(side, -b.jitter(10, 5), b.jitter(25, 15), b.jitter(-35, 5))
    if face_up:
        b.head()
    else:  # the cheek to the mat
        b.rotate("neck01", [b.jitter(-10, 5), 0.0, (1 if b.rng.random() < 0.5 else -1) * b.jitter(60, 15)])


def _mat_floor(b: _PoseBuilder, style: str) -> tuple[str, ...]:
    if style == "kneel":
        _kneel(b)
    else:
        _lying(b, style == "lie_back")
    return ()


def _nearby(b: _PoseBuilder, style: str) -> tuple[str, ...]:
    """Standing, mid-stride or looking down and aside, hands free."""
    if style == "walk":
        lead = "L" if b.rng.random() < 0.5 else "R"
        for side in ("L", "R"):
            forward = side == lead
            b.rotate("upperleg01", [0.0, -b.jitter(0, 2.5), 0.0], side)
            b.rotate("upperleg01", [-b.jitter(18, 6) if forward else b.jitter(12, 5), 0.0, 0.0], side)
            b.rotate("lowerleg01", [b.jitter(8, 6) if forward else b.jitter(20, 8), 0.0, 0.0], side)
            b.flat_foot(side, b.jitter(6, 6))
            # The arms swing against the legs.
            b.arm(side, -b.jitter(12, 6) if forward else b.jitter(15, 6), b.jitter(36, 5), b.jitter(0, 10))
        b.trunk(b.jitter(3, 3))
        b.head()
        return ()
    b.standing()
    b.trunk(b.jitter(2, 4))
    for side in ("L", "R"):
        b.relaxed_arm(side)
    b.head()
    if style == "look":  # at the floor beside: the neck bent down and turned
        b.rotate("neck01", [b.jitter(20, 10), 0.0, b.jitter(0, 40)])
        b.rotate("head", [b.jitter(15, 8), 0.0, 0.0])
    return ()


def _kick(b: _PoseBuilder, style: str) -> tuple[str, ...]:
    """Standing on one leg, the other (style: its foot) a little forward and bent, about to kick or
    resting its foot against a ball; the arms a little out for balance."""
    side = "L" if style == "left_foot" else "R"
    b.standing()
    b.rotate("upperleg01", [-b.jitter(20, 8), 0.0, 0.0], side)
    b.rotate("lowerleg01", [b.jitter(20, 8), 0.0, 0.0], side)
    b.flat_foot(side, b.jitter(6, 6))
    b.trunk(b.jitter(4, 4))
    b.head()
    b.rotate("neck01", [b.jitter(15, 8), 0.0, 0.0])  # looking at the ball
    for arm in ("L", "R"):
        b.arm(arm, b.jitter(10, 10), b.jitter(25, 8), b.jitter(10, 10))
    return ()


_BUILDERS = {
    "sit": _sit,
    "carry": _carry,
    "push": _push,
    "touch": _touch,
    "hold_ball": _hold_ball,
    "mat": _mat,
    "nearby": _nearby,
    "kick": _kick,
}
