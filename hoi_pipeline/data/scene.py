"""Compose one synthetic human-object interaction in the world frame.

compose() takes an object mesh in its canonical frame (docs/CONVENTIONS.md: Z up, front towards
-Y, centred on its AABB centre, metres), the interaction kind of its category
(hoi_pipeline/human/poses.py: KINDS) and a numpy Generator, and returns an Interaction: Anny
body parameters, the body's posed vertices, and the object's world pose
(v_world = R @ v_canonical + t, R a rotation about Z). World frame: Z up, floor at z = 0; the
body faces -Y with its pelvis near x = y = 0; the object rests on the floor unless carried.

How: a pose prior for the kind's style (poses.py) is posed once, the object is placed relative
to the body (or the body on the object, for sitting), the feet are planted on the floor and the
contact limbs are moved onto the object by closed-form IK (hoi_pipeline/human/ik.py); a final
forward pass gives the mesh, on which contact and interpenetration are measured. A composition
whose contact is farther than CONTACT_THRESHOLD, or whose body sinks deeper than
PENETRATION_THRESHOLD into the object (or below the floor), raises CompositionRejected.

Interaction mixes (compose's `interactions`, INTERACTIONS): 'contact' composes the category's
kind, the object always touching the body; 'behave' also, at the shares of BEHAVE_MIX, 'nearby'
(the object resting on the floor 0.3-1.5 m from a standing, walking or looking person, who
stays NEARBY_CLEARANCE clear of it), 'kick' (a ball on the floor against one foot, the other
planted) and the flat mat's 'kneel' (knees and shins on it) and 'lie_back' / 'lie_front' (the
trunk on it). Interaction.kind is then 'nearby' or 'kick' where the category's kind is not
composed (hoi_pipeline/data/categories.py INTERACTION_KINDS); kneeling and lying stay 'mat'.

Contact points (optional): a dict of named points in the object's canonical frame, as
hoi_pipeline/data/objects.py's contact_regions gives them, each snapped to the surface. Used:
'seat' (top of the seat), 'left_armrest' / 'right_armrest' (tops of the armrests; each hand
takes the one on its side, whatever the names' convention), 'left_grip' / 'right_grip' (the
left hand at canonical -X, the right at +X: a person at the front, -Y, facing the object; for
two-handed carrying, balls and rolled mats), 'top_handle' or else 'handle' (one-handed carry),
'left_strap' / 'right_strap' (marks a backpack: worn, its -Y side on the back), 'screen'
(front of a monitor), 'left_hand' / 'right_hand' (keyboard keys). Tables use none (hands go
near the front edge). Missing points are found on the mesh by ray casting from its bounding
box.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from hoi_pipeline.human import ik
from hoi_pipeline.human.anny_body import AnnyBody, BodyParams, get_body
from hoi_pipeline.human.poses import STYLES, lean_forward, sample_phenotypes, sample_pose

CONTACT_THRESHOLD = 0.03
"""Metres: the farthest a required contact part (hand, buttocks, back, feet) may be from the
object surface."""
PENETRATION_THRESHOLD = 0.02
"""Metres: the deepest any body vertex may be inside the object (or below the floor)."""
NEARBY_CLEARANCE = 0.1
"""Metres: the nearest a body vertex may come to the object in a 'nearby' interaction (the gap
drawn is 0.3-1.5 m; this guards the no-contact promise)."""

INTERACTIONS = ("contact", "behave")
"""compose()'s interaction mixes: 'contact' composes the category's kind only (the object
always touches the body); 'behave' also the no-contact and foot / floor interactions of BEHAVE
at the shares of BEHAVE_MIX."""

BEHAVE_MIX: dict[str, tuple[tuple[str, str | None, float], ...]] = {
    "any": (("nearby", None, 0.15),),
    "hold_ball": (("kick", None, 0.30),),
    "mat_flat": (("mat", "kneel", 0.20), ("mat", "lie_back", 0.10), ("mat", "lie_front", 0.10)),
}
"""interactions='behave': the share of a composition's draws that goes to each (kind, style)
(None: a style of STYLES[kind], uniform), one uniform draw against the cumulative shares: 'any'
for every object, then the object's own ('hold_ball': the balls; 'mat_flat': a mat lying flat,
thinner than 5 cm); the rest is the category's kind as in 'contact' (choose_style). So a ball
is 15 % nearby, 30 % kicked, 55 % held; a flat mat 15 % nearby, 20 % knelt on, 20 % lain on
(back or front), 45 % stood on; every other object 15 % nearby. The shares are of the
compositions drawn; those of the accepted frames follow each style's acceptance rate."""
_NEARBY_GAP = (0.3, 1.5)  # metres, body to object surface, drawn uniformly

_HAND_CLEARANCE = 0.004  # hand resting plane to the surface
_BODY_CLEARANCE = 0.01  # trunk to the object it must not touch (tables, held objects)
_SINK = 0.005  # buttocks into the seat, feet on the mat: soft contact
_KNEE_PAST_EDGE = 0.08  # knee joint ahead of the seat's front edge (the calf is behind it)
_MAX_LEAN = np.deg2rad(85.0)
_MAX_CROUCH = 0.6  # metres the pelvis may drop to reach low objects
_MAX_SHIN_TILT = np.deg2rad(40.0)  # forward, with the sole flat: the ankle's dorsiflexion
_CANDIDATES = 8  # random contact points tried for one that the hand reaches
_ARM_CLEARANCE = 0.045  # arm bone axes to the object: about the elbow's radius
_X, _Y, _Z = np.eye(3)
_GRIPS = {"L": "left_grip", "R": "right_grip"}


class CompositionRejected(Exception):
    """A composed interaction failed its contact or interpenetration test, or could not be
    composed. reason: 'contact', 'penetration', 'floor', 'clearance' (a 'nearby' body nearer
    than NEARBY_CLEARANCE to the object; tests on the posed mesh), 'reach' (a hand could not
    reach its contact point) or 'geometry' (the object offers no place for the contact);
    contact and penetration in metres (nan when not measured)."""

    def __init__(self, kind: str, style: str, reason: str, message: str,
                 contact: float = float("nan"), penetration: float = float("nan")):
        super().__init__(f"{kind}/{style}: {reason}: {message}")
        self.kind, self.style, self.reason = kind, style, reason
        self.contact, self.penetration = contact, penetration


@dataclass(frozen=True)
class Interaction:
    """One composed interaction, world frame, metres.

    body: BodyParams of one body (numpy, batch of one) for hoi_pipeline.human.anny_body.
    vertices: (13718, 3) float32 posed body vertices.
    object_rotation (3, 3), object_translation (3,): v_world = R @ v_canonical + t.
    contact: the largest, over the required contact parts, of each part's distance to the
    object surface; penetration: depth of the deepest body vertex inside the object.
    """

    kind: str
    style: str
    body: BodyParams
    vertices: np.ndarray
    object_rotation: np.ndarray
    object_translation: np.ndarray
    contact: float
    penetration: float


def choose_style(kind: str, extents: np.ndarray, contacts: dict, rng: np.random.Generator) -> str:
    """A style of STYLES[kind] the object allows. extents (3,): its canonical AABB sides, metres;
    contacts: its named points (module docstring). Carrying: a backpack (straps) is mostly worn
    ('back'), else carried by its handle ('side'); an object with a handle mostly by it, else
    with two hands ('front'), as is an object without one."""
    if kind == "sit":
        armrests = {"left_armrest", "right_armrest"} <= contacts.keys()
        return "armrests" if armrests and rng.random() < 0.5 else "thighs"
    if kind == "carry":
        handle = bool({"handle", "top_handle"} & contacts.keys())
        if {"left_strap", "right_strap"} <= contacts.keys():
            return "back" if rng.random() < 0.7 or not handle else "side"
        return "side" if handle and rng.random() < 0.7 else "front"
    if kind == "mat":
        return "stand" if extents[2] < 0.05 else "hold"
    if kind not in STYLES:
        raise ValueError(f"unknown interaction kind {kind!r}; known: {tuple(STYLES)}")
    styles = STYLES[kind]
    return styles[rng.integers(len(styles))]


def choose_interaction(kind: str, extents: np.ndarray, contacts: dict, rng: np.random.Generator,
                       interactions: str = "contact") -> tuple[str, str]:
    """(kind, style) to compose for an object of interaction kind `kind` (its category's):
    interactions='contact' is choose_style() alone (the same draws); 'behave' first draws one
    uniform number against BEHAVE_MIX's shares, then the style where the mix names none.
    extents (3,): the canonical AABB sides, metres; contacts: named points (module docstring)."""
    if interactions not in INTERACTIONS:
        raise ValueError(f"unknown interactions {interactions!r}; known: {INTERACTIONS}")
    if interactions == "contact":
        return kind, choose_style(kind, extents, contacts, rng)
    own = {"hold_ball": "hold_ball", "mat": "mat_flat" if extents[2] < 0.05 else None}.get(kind)
    u, cumulative = rng.random(), 0.0
    for mixed, style, share in BEHAVE_MIX["any"] + BEHAVE_MIX.get(own, ()):
        cumulative += share
        if u < cumulative:
            return mixed, STYLES[mixed][rng.integers(len(STYLES[mixed]))] if style is None else style
    return kind, choose_style(kind, extents, contacts, rng)


def compose(
    mesh,
    kind: str,
    rng: np.random.Generator,
    contacts: dict[str, np.ndarray] | None = None,
    style: str | None = None,
    body: AnnyBody | None = None,
    interactions: str = "contact",
) -> Interaction:
    """Compose a person interacting with an object.

    mesh: trimesh.Trimesh in the object's canonical frame, best a watertight solid (fast exact
    inside test; open or overlapping parts fall back to a winding number); kind: an
    interaction kind (the category's, or one of BEHAVE_MIX's to compose it directly);
    contacts: named canonical points (module docstring); style: one of STYLES[kind], None to let
    choose_interaction() pick the kind and style for `interactions` (INTERACTIONS); body: the
    AnnyBody (default get_body()). Raises CompositionRejected (with its reason) when the result
    fails the contact, clearance or penetration test.
    """
    contacts = {} if contacts is None else contacts
    extents = np.asarray(mesh.extents, dtype=np.float64)
    if style is None:
        kind, style = choose_interaction(kind, extents, contacts, rng, interactions)
    composer = _Composer(get_body() if body is None else body, mesh, kind, style, contacts, rng)
    _PLACERS[(kind, style)](composer)
    return composer.finish()


def _yaw(angle: float) -> np.ndarray:
    return ik.axis_angle(_Z, angle)


def _outwards(side: str) -> np.ndarray:
    """World direction away from the body's midline on the side of a limb."""
    return _X if side == "L" else -_X


class _Surface:
    """Distance, depth and ray queries against the object mesh at a world pose (R, t)."""

    def __init__(self, mesh):
        import igl

        self._igl = igl
        self.V = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        self.F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        self.face_normals = np.asarray(mesh.face_normals, dtype=np.float64)
        self.lo, self.hi = np.asarray(mesh.bounds, dtype=np.float64)
        self._tree = igl.AABB()
        self._tree.init(self.V, self.F)
        # Inside test: the pseudonormal sign is exact and fast on a watertight solid; a winding
        # number also handles open or overlapping parts, 5-10x slower.
        self._winding = None
        if not mesh.is_watertight:
            self._winding = igl.FastWindingNumberBVH()
            self._winding.init(self.V, self.F, 2)
        self.R, self.t = np.eye(3), np.zeros(3)

    def place(self, R: np.ndarray, t: np.ndarray) -> None:
        self.R, self.t = np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64)

    def world(self, p: np.ndarray) -> np.ndarray:
        return p @ self.R.T + self.t

    def local(self, p: np.ndarray) -> np.ndarray:
        return (p - self.t) @ self.R

    def world_corners(self) -> np.ndarray:
        """(8, 3) world corners of the canonical bounding box."""
        corners = np.array(np.meshgrid(*zip(self.lo, self.hi), indexing="ij")).reshape(3, -1).T
        return self.world(corners)

    def cast_local(self, origins: np.ndarray, direction: np.ndarray):
        """First hits of rays from (N, 3) canonical origins along one canonical unit direction:
        distances (N,) (inf where missed), points (N, 3), outward unit normals (N, 3)."""
        directions = np.broadcast_to(direction, origins.shape).copy()
        faces, dist, _ = self._tree.intersect_ray_first(self.V, self.F, origins, directions)
        hit = faces >= 0
        dist = np.where(hit, dist, np.inf)
        points = origins + np.where(hit, dist, 0.0)[:, None] * directions
        return dist, points, self.face_normals[np.where(hit, faces, 0)]

    def hit_local(self, origin: np.ndarray, direction: np.ndarray):
        """(point, normal) canonical of one ray's first hit, None when it misses."""
        dist, points, normals = self.cast_local(origin[None], direction)
        return (points[0], normals[0]) if np.isfinite(dist[0]) else None

    def clearing_shift(self, points: np.ndarray, direction: np.ndarray, gap: float) -> float:
        """Smallest shift (m) of the object along a world unit direction that leaves (N, 3)
        world points at least gap metres from it along that direction (0 if they already are):
        points ahead must have room, points inside must get out of it."""
        local, u = self.local(points), direction @ self.R
        ahead, _, _ = self.cast_local(local, u)
        shift = gap - ahead.min(initial=np.inf)
        inside = self.depth(points) > 0.0
        if inside.any():
            exit_, _, _ = self.cast_local(local[inside], -u)
            shift = max(shift, float(exit_[np.isfinite(exit_)].max(initial=0.0)) + gap)
        return max(0.0, float(shift))

    def rise(self, point: np.ndarray, normal: np.ndarray, fingers: np.ndarray) -> float:
        """How far (m) the surface rises above its tangent plane at a world point, over a hand's
        footprint there (fingers along `fingers`): 0 on flat or convex ground, more in a hole
        or against a step, where a flat hand would sink in."""
        along = ik.unit(fingers - (fingers @ normal) * normal)
        across = ik.cross(normal, along)
        grid = np.array([(f, a) for f in (-0.03, 0.04, 0.1) for a in (-0.04, 0.0, 0.04)])
        above = point + 0.1 * normal + grid[:, :1] * along + grid[:, 1:] * across
        dist, _, _ = self.cast_local(self.local(above), -normal @ self.R)
        return max(0.0, 0.1 - float(dist.min()))

    def room(self, points: np.ndarray, direction: np.ndarray) -> float:
        """Smallest distance (m) from (N, 3) world points along a world unit direction to the
        object, inf when no ray hits."""
        dist, _, _ = self.cast_local(self.local(points), direction @ self.R)
        return float(dist.min(initial=np.inf))

    def snap_local(self, p: np.ndarray):
        """Closest canonical surface point to canonical p (3,) and its outward face normal."""
        _, faces, closest = self._tree.squared_distance(self.V, self.F, p[None].astype(np.float64))
        return closest[0], self.face_normals[faces[0]]

    def near(self, points: np.ndarray, margin: float) -> np.ndarray:
        """Boolean mask of (N, 3) world points within margin of the bounding box."""
        q = self.local(points)
        return np.all((q > self.lo - margin) & (q < self.hi + margin), axis=1)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distances (m) from world points to the surface, negative inside."""
        local = self.local(points)
        if self._winding is None:
            pseudonormal = self._igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL
            return self._igl.signed_distance(local, self.V, self.F, sign_type=pseudonormal)[0]
        distance = np.sqrt(self._tree.squared_distance(self.V, self.F, local)[0])
        return np.where(self._winding.winding_number(local) > 0.5, -distance, distance)

    def rough_signed_distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distances (m), the sign from the normal of the closest face: exact away
        from the surface's edges and vertices, cheaper than signed_distance for a few points."""
        local = self.local(points)
        d2, faces, closest = self._tree.squared_distance(self.V, self.F, local)
        outside = np.einsum("ij,ij->i", local - closest, self.face_normals[faces]) >= 0.0
        return np.where(outside, 1.0, -1.0) * np.sqrt(d2)

    def depth(self, points: np.ndarray) -> np.ndarray:
        """(N,) depth (m) of world points inside the object, 0 outside."""
        depth = np.zeros(len(points))
        near = self.near(points, 0.0)  # only points in the bounding box can be inside
        if near.any():
            depth[near] = np.maximum(-self.signed_distance(points[near]), 0.0)
        return depth


class _Composer:
    """Working state of one composition: the pose being built and the object's placement."""

    def __init__(self, body: AnnyBody, mesh, kind: str, style: str, contacts: dict, rng):
        self.body, self.kind, self.style, self.rng = body, kind, style, rng
        self.contacts = {k: np.asarray(v, dtype=np.float64) for k, v in contacts.items()}
        self.surface = _Surface(mesh)
        self.extents = self.surface.hi - self.surface.lo
        self.pose = sample_pose(kind, style, rng)
        self.phenotypes = sample_phenotypes(rng)
        self.rotations = self.pose.bone_rotations.copy()
        self.translation = np.zeros(3)
        self.required: list[str] = []  # vertex groups that must touch the object
        self.groups: dict[str, np.ndarray] = dict(body.vertex_groups)  # and placers' own groups
        self.clearance: float | None = None  # the least body-object distance, m ('nearby')
        self.after_posing: Callable[[ik.Skeleton], None] | None = None
        self.skeleton = self.forward()
        self.hands = {side: ik.hand_shape(body, self.skeleton, side) for side in ("L", "R")}

    # --- body -----------------------------------------------------------------------------

    def params(self) -> BodyParams:
        return BodyParams(
            self.pose.root_rotation[None],
            self.translation[None],
            self.rotations[None],
            self.phenotypes[None],
        )

    def forward(self) -> ik.Skeleton:
        import torch

        with torch.no_grad():
            return ik.Skeleton.from_output(self.body(self.params()))

    def repose(self, pose) -> None:
        """Switch to another pose of the same style (the limbs solved so far are lost)."""
        self.pose = pose
        self.rotations = pose.bone_rotations.copy()
        self.skeleton = self.forward()

    def move(self, offset) -> None:
        offset = np.asarray(offset, dtype=np.float64)
        self.translation = self.translation + offset
        self.skeleton = self.skeleton.moved(offset)

    def head(self, bone: str) -> np.ndarray:
        return self.skeleton.bone_heads[self.body.bone_index(bone)]

    def group(self, name: str) -> np.ndarray:
        return self.skeleton.vertices[self.body.vertex_groups[name]]

    def trunk_vertices(self) -> np.ndarray:
        """Vertices of the head, trunk and legs: what keeps clear of an object the hands reach."""
        return np.delete(self.skeleton.vertices, self.body.vertex_groups["arms"], axis=0)

    def arm(self, side: str, point, normal, fingers, pole) -> ik.ArmSolution:
        """The arm laying a hand on a world surface point (ik.solve_arm)."""
        return ik.solve_arm(self.body, self.skeleton, self.hands[side], point, normal, fingers,
                            pole, _HAND_CLEARANCE)

    def commit(self, solution: ik.ArmSolution, point: np.ndarray) -> None:
        """Take an arm solution; rejects ('reach') when its hand falls short of the point."""
        # The palm centre lies up to ~1.5 cm off the point by construction (ik.palm_plane).
        miss = np.linalg.norm(solution.palm - point)
        if miss > CONTACT_THRESHOLD:
            self.reject("reach", f"{solution.side} hand {miss:.3f} m short of its contact point")
        solution.apply(self.rotations)

    def reach(self, side: str, point, normal, fingers, pole) -> None:
        """Lay a hand on a world surface point."""
        self.commit(self.arm(side, point, normal, fingers, pole), point)

    def reach_one_of(self, side: str, name: str, candidate: Callable[[], tuple | None], fingers):
        """Lay a hand on the first of: the named contact point, _CANDIDATES random candidate()
        (canonical point, normal), that it reaches with the arm clear of the object (its bone
        axes _ARM_CLEARANCE outside; the elbow out and down or, failing that, further out) and
        with room for a flat hand (rise under 1 cm); else the first it reaches with room for
        the hand; else the first it reaches; else the nearest. Fingers along `fingers`
        (world). Rejects ('geometry') when there is none."""
        named = [self.surface.snap_local(self.contacts[name])] if name in self.contacts else []
        found = named + [hit for hit in (candidate() for _ in range(_CANDIDATES)) if hit is not None]
        if not found:
            self.reject("geometry", f"no surface point for the {side} hand")
        poles = (_elbow_pole(side), ik.unit(_outwards(side) + 0.2 * _Y - 0.3 * _Z))
        points = [self.world_contact(*hit) for hit in found for _ in poles]
        arms = [self.arm(side, p, n, fingers, pole) for (p, n), pole in zip(points, poles * len(found))]
        misses = np.array([np.linalg.norm(a.palm - p) for a, (p, _) in zip(arms, points)])
        # Axis points of the upper arm and of the forearm short of the wrist, all arms at once.
        t = np.array([0.35, 0.7, 1.0])[:, None]
        axes = np.concatenate([np.concatenate([a.shoulder + t * (a.elbow - a.shoulder),
                                               a.elbow + 0.75 * t * (a.wrist - a.elbow)]) for a in arms])
        axis_distances = self.surface.rough_signed_distance(axes).reshape(len(arms), -1)
        clear = axis_distances.min(axis=1) >= _ARM_CLEARANCE
        fits = np.array([self.surface.rise(p, n, fingers) < 0.01 for p, n in points])
        reaches = misses <= 0.02
        for good in (reaches & clear & fits, reaches & fits, reaches):
            if good.any():
                best = int(np.argmax(good))
                break
        else:
            best = int(np.argmin(misses))
        self.commit(arms[best], points[best][0])

    def wrist_for(self, side: str, point, normal, fingers) -> np.ndarray:
        """(3,) world position of the wrist joint with the hand laid on a world surface point."""
        return ik.hand_on_surface(self.hands[side], point, normal, fingers, _HAND_CLEARANCE)[1]

    def arm_length(self, side: str) -> float:
        """Shoulder to wrist with the arm straight, metres."""
        return float(sum(np.linalg.norm(v) for v in ik.arm_segments(self.body, self.skeleton, side)))

    def feet_targets(self, ground: Callable[[np.ndarray], float] | None = None):
        """(lift, ankles): the vertical move (m) that stands the body on its straighter leg,
        both soles flat on the ground (z = 0, or ground(xy) -> z), and each side's world ankle
        target after that move."""
        ankles = {}
        for side, group in (("L", "left_foot"), ("R", "right_foot")):
            ankle = self.head(f"foot.{side}")
            floor = 0.0 if ground is None else ground(ankle)
            ankles[side] = np.array([ankle[0], ankle[1], floor + ankle[2] - self.group(group)[:, 2].min()])
        # A leg can bend to lift its foot, not stretch past straight: the higher need rules.
        lift = max(target[2] - self.head(f"foot.{side}")[2] for side, target in ankles.items())
        return lift, ankles

    def plant_feet(self, drop: float = 0.0, ground: Callable[[np.ndarray], float] | None = None):
        """Stand the body on the ground (feet_targets), the pelvis lowered by drop metres more
        (knees bending), as far as the knees bend."""
        lift, ankles = self.feet_targets(ground)
        for side, ankle in ankles.items():
            thigh, shin = (np.linalg.norm(v) for v in ik.leg_segments(self.body, self.skeleton, side))
            hip = self.head(f"upperleg01.{side}") + (lift - drop) * _Z
            # A sole stays flat only while the shin leans forward less than _MAX_SHIN_TILT: in
            # a deep crouch the foot steps forward, to where the shin leans that much.
            heading = self.foot_heading(side)
            rise = ankle[2] + shin * np.cos(_MAX_SHIN_TILT) - hip[2]
            ahead = -shin * np.sin(_MAX_SHIN_TILT) + np.sqrt(max(thigh**2 - rise**2, 0.0))
            ankle += max(0.0, ahead - (ankle - hip)[:2] @ heading[:2]) * heading
            # The knee bends only so far: no lower than that.
            closest = np.sqrt(thigh**2 + shin**2 + 2 * thigh * shin * np.cos(ik.KNEE_MAX_FLEXION))
            level = np.linalg.norm((hip - ankle)[:2])
            drop -= max(0.0, np.sqrt(max(closest**2 - level**2, 0.0)) + 0.01 - (hip[2] - ankle[2]))
        self.move(_Z * (lift - max(drop, 0.0)))
        for side, ankle in ankles.items():
            self.place_foot(side, ankle)

    def foot_heading(self, side: str) -> np.ndarray:
        """(3,) horizontal unit direction the foot points to (toes)."""
        toes = self.skeleton.bone_rotations[self.body.bone_index(f"foot.{side}")] @ -_Y
        return ik.unit(np.array([toes[0], toes[1], 0.0]))

    def place_foot(self, side: str, ankle: np.ndarray) -> None:
        """Ankle to a world point, sole flat with the foot's current heading, knee forward."""
        heading = self.foot_heading(side)
        flat = _yaw(np.arctan2(-heading[0], -heading[1]))
        ik.place_foot(self.body, self.skeleton, self.rotations, side, ankle,
                      flat @ -_Y + 0.2 * _outwards(side), flat)

    # --- object ---------------------------------------------------------------------------

    def rest_object(self, R: np.ndarray, xy) -> None:
        """Object at a yaw R with its bounding box centre over xy, resting on the floor."""
        self.surface.place(R, np.array([xy[0], xy[1], -self.surface.lo[2]]))

    def named_or(self, name: str | None, fallback: Callable[[], tuple | None]):
        """(point, normal), canonical: a named contact point snapped to the surface, or the
        fallback's; raises CompositionRejected when neither exists."""
        found = self.surface.snap_local(self.contacts[name]) if name in self.contacts else fallback()
        if found is None:
            self.reject("geometry", f"no surface point for {name!r}")
        return found

    def hit_from_above(self, x: float, y: float):
        top = np.array([x, y, self.surface.hi[2] + 1.0])
        return self.surface.hit_local(top, -_Z)

    def world_contact(self, point, normal):
        return self.surface.world(point), self.surface.R @ normal

    def reject(self, reason: str, message: str, contact=float("nan"), penetration=float("nan")):
        raise CompositionRejected(self.kind, self.style, reason, message, contact, penetration)

    # --- result ---------------------------------------------------------------------------

    def finish(self) -> Interaction:
        skeleton = self.forward()
        if self.after_posing is not None:
            self.after_posing(skeleton)
        vertices = skeleton.vertices
        surface = self.surface
        # One signed-distance query for all that matters: vertices in the bounding box (depth)
        # and those of the contact parts that may be within the threshold of the surface.
        near = np.flatnonzero(surface.near(vertices, CONTACT_THRESHOLD + 0.01))
        signed = np.full(len(vertices), np.inf)
        signed[near] = surface.signed_distance(vertices[near])
        contact = max((float(np.abs(signed[self.groups[name]]).min())
                       for name in self.required), default=0.0)
        penetration = max(0.0, -float(signed.min()))
        below_floor = -float(vertices[:, 2].min())
        if contact > CONTACT_THRESHOLD:
            self.reject("contact", f"contact {contact:.3f} m", contact, penetration)
        if penetration > PENETRATION_THRESHOLD:
            self.reject("penetration", f"penetration {penetration:.3f} m", contact, penetration)
        if below_floor > PENETRATION_THRESHOLD:
            self.reject("floor", f"body {below_floor:.3f} m below the floor", contact, penetration)
        if self.clearance is not None:
            gap = _gap(surface, vertices, self.clearance)
            if gap < self.clearance:
                self.reject("clearance", f"body {gap:.3f} m from the object", contact, penetration)
        return Interaction(
            kind=self.kind,
            style=self.style,
            body=self.params(),
            vertices=vertices.astype(np.float32),
            object_rotation=surface.R,
            object_translation=surface.t,
            contact=contact,
            penetration=penetration,
        )


# --- placements, one per (kind, style) ------------------------------------------------------


def _elbow_pole(side: str) -> np.ndarray:
    """Elbows out, back and down."""
    return ik.unit(0.6 * _outwards(side) + 0.5 * _Y - 0.8 * _Z)


def _person_side_x(side: str) -> float:
    """Sign of canonical x on the person's `side` for an object used from its front."""
    return -1.0 if side == "L" else 1.0


def _slide_to(c: _Composer, points: np.ndarray, direction: np.ndarray, gap: float) -> None:
    """Slide the object along -direction until `points` are `gap` metres from it, rays cast
    from them along direction (m)."""
    room = c.surface.room(points, direction)
    if not np.isfinite(room):
        c.reject("geometry", "the object is not in front of the body part it must meet")
    c.surface.place(c.surface.R, c.surface.t - (room - gap) * direction)


def _band(points: np.ndarray, low: float, high: float) -> np.ndarray:
    return points[(points[:, 2] > low) & (points[:, 2] < high)]


def _shoulders(c: _Composer, sides=("L", "R")) -> np.ndarray:
    return np.mean([c.head(f"upperarm01.{s}") for s in sides], axis=0)


def _seat_front(c: _Composer, seat: np.ndarray, x: float) -> float:
    """World y of the seat's front edge at world x: where, going forward (-Y) from the seat
    point, the surface first drops 3 cm below the seat."""
    steps = seat[1] - np.arange(0.0, 0.8, 0.01)
    above = np.stack([np.full_like(steps, x), steps, np.full_like(steps, seat[2] + 0.3)], axis=1)
    dist, points, _ = c.surface.cast_local(c.surface.local(above), -_Z @ c.surface.R)
    on_seat = np.isfinite(dist) & (c.surface.world(points)[:, 2] > seat[2] - 0.03)
    return float(steps[np.argmin(on_seat)] if not on_seat.all() else steps[-1])


def _sit(c: _Composer) -> None:
    rng, surface = c.rng, c.surface
    c.rest_object(np.eye(3), (0.0, 0.0))  # a chair faces -Y, like the person sitting on it
    seat = surface.world(c.named_or("seat", lambda: c.hit_from_above(0.0, 0.0))[0])
    # Buttocks: seat-part vertices behind the hip joints; their lowest ones go on the seat point.
    part = c.group("seat")
    hips = 0.5 * (c.head("upperleg01.L") + c.head("upperleg01.R"))
    buttocks = part[part[:, 1] > hips[1]]
    bottom = buttocks[buttocks[:, 2] < buttocks[:, 2].min() + 0.02]
    c.move([
        seat[0] - hips[0],
        seat[1] - bottom[:, 1].mean() + rng.uniform(-0.03, 0.03),
        seat[2] - bottom[:, 2].min() - _SINK,
    ])
    # Sit back towards the backrest, if any, but not into it.
    trunk = np.concatenate([c.group("torso"), c.group("seat")])
    back = trunk[(trunk[:, 2] > seat[2] + 0.05) & (trunk[:, 1] > c.head("root")[1])]
    room = surface.room(back, _Y)
    if np.isfinite(room):
        c.move(_Y * min(room - _BODY_CLEARANCE, rng.uniform(0.0, 0.15)))
    # The calves hang in front of the seat: the knees well past its front edge.
    knees = [c.head(f"lowerleg01.{side}") for side in ("L", "R")]
    edge = min(_seat_front(c, seat, knee[0]) for knee in knees)
    c.move(-_Y * max(0.0, max(k[1] for k in knees) - (edge - _KNEE_PAST_EDGE)))
    for side, foot in (("L", "left_foot"), ("R", "right_foot")):
        # Knees stay; the shin swings about the knee until the sole reaches the floor.
        knee = c.head(f"lowerleg01.{side}")
        shin = np.linalg.norm(ik.leg_segments(c.body, c.skeleton, side)[1])
        drop = knee[2] - (c.head(f"foot.{side}")[2] - c.group(foot)[:, 2].min())
        swing = np.arccos(min(drop / shin, 1.0)) * (1.0 if rng.random() < 0.75 else -1.0)
        c.place_foot(side, knee + shin * np.array([0.0, -np.sin(swing), -np.cos(swing)]))
    c.required = ["seat"]
    part = c.group("seat")
    for side in ("L", "R"):
        if c.style == "armrests":
            armrests = [c.contacts[n] for n in ("left_armrest", "right_armrest") if n in c.contacts]
            if len(armrests) < 2:
                c.reject("geometry", "no armrest points")
            # The chair faces -Y like the person: the left hand takes the +X armrest.
            on_side = [p for p in armrests if (p[0] > 0) == (side == "L")]
            point, normal = c.world_contact(*surface.snap_local(on_side[0] if on_side else armrests[0]))
            # Forearm along the armrest: the elbow back and down.
            c.reach(side, point, normal, -_Y, ik.unit(0.3 * _outwards(side) + _Y - 0.5 * _Z))
            c.required.append(ik.HAND_GROUPS[side])
        else:  # hands on the top of the thighs
            hip, knee = c.head(f"upperleg01.{side}"), c.head(f"lowerleg01.{side}")
            on = hip + rng.uniform(0.45, 0.75) * (knee - hip)
            near = part[np.linalg.norm(part[:, :2] - on[:2], axis=1) < 0.04]
            point = np.array([on[0], on[1], near[:, 2].max()])
            fingers = ik.unit(knee - hip) - 0.3 * _outwards(side)
            c.reach(side, point, _Z, fingers, ik.unit(_outwards(side) + 0.8 * _Y - 0.3 * _Z))


def _carry_front(c: _Composer) -> None:
    rng, surface = c.rng, c.surface
    c.plant_feet()
    height = c.extents[2]
    # Held at the height where the hands reach its sides with the elbows a little bent.
    arm = min(c.arm_length(s) for s in ("L", "R"))
    centre_z = max(height / 2 + 0.05, _shoulders(c)[2] - rng.uniform(0.55, 0.75) * arm)
    centre = 0.5 * (surface.lo + surface.hi)
    R = _yaw(np.pi + rng.uniform(-0.15, 0.15))  # front towards the person
    surface.place(R, np.array([0.0, -3.0, centre_z]) - R @ centre)
    _slide_to(c, _band(c.trunk_vertices(), centre_z - height / 2, centre_z + height / 2),
              -_Y, rng.uniform(0.01, 0.08))
    for side in ("L", "R"):
        sign = _person_side_x(side)

        def side_hit():
            # Nearer the person's end of the sides, where the forearms stay outside the object.
            y = surface.lo[1] + rng.uniform(0.08, 0.7) * c.extents[1]
            z = centre[2] + rng.uniform(-0.3, 0.1) * height
            x = (surface.hi[0] if sign > 0 else surface.lo[0]) + sign
            return surface.hit_local(np.array([x, y, z]), -sign * _X)

        c.reach_one_of(side, _GRIPS[side], side_hit, ik.unit(-_Y - 0.3 * _Z))
    c.required = list(ik.HAND_GROUPS.values())


def _carry_side(c: _Composer) -> None:
    rng, surface = c.rng, c.surface
    side = c.pose.hands[0]
    out = _outwards(side)
    c.plant_feet()
    # Carried with its long side along the walking direction, its broad face to the leg.
    R = _yaw((np.pi / 2 if c.extents[0] > c.extents[1] else 0.0) + np.pi * rng.integers(2))
    surface.place(R, np.zeros(3))
    half_width = np.ptp(surface.world_corners()[:, 0]) / 2
    name = "top_handle" if "top_handle" in c.contacts else "handle"
    handle = c.named_or(name, lambda: c.hit_from_above(0.0, 0.0))[0]
    hip = c.head(f"upperleg01.{side}")
    legs = _band(c.trunk_vertices(), 0.0, hip[2] + 0.1)
    # The hand's middle (1.5 cm off its palm) over the object's middle, clear of the leg.
    hand_x = (legs @ out).max() + half_width + rng.uniform(0.02, 0.05) - 0.015
    _hang_hand(c, side, hand_x - c.head(f"upperarm01.{side}") @ out, rng.uniform(-0.05, 0.05))
    hand_group = ik.HAND_GROUPS[side]

    def hang_object(skeleton: ik.Skeleton) -> None:
        hand = skeleton.vertices[c.body.vertex_groups[hand_group]]
        below = hand.mean(axis=0) - R @ handle
        surface.place(R, np.array([below[0], below[1], hand[:, 2].min() - 0.2 - (R @ handle)[2]]))
        _slide_to(c, hand, -_Z, _HAND_CLEARANCE)
        if surface.t[2] + surface.lo[2] < 0.01:
            c.reject("geometry", "the carried object reaches the floor")

    c.after_posing = hang_object
    c.required = [hand_group]


def _hang_hand(c: _Composer, side: str, outwards: float, forward: float) -> None:
    """Let one arm hang: palm towards the body, fingers down, the wrist almost the arm's length
    below the shoulder (the palm 16 cm above the floor at least) and offset from it by
    `outwards` and `forward` metres (world)."""
    out = _outwards(side)
    fingers = ik.unit(-_Z - 0.2 * _Y)
    # The wrist's offset from the palm centre for this hand orientation.
    to_wrist = c.wrist_for(side, np.zeros(3), out, fingers)
    lateral = outwards + to_wrist @ out
    shoulder = c.head(f"upperarm01.{side}")
    drop = np.sqrt(max((0.93 * c.arm_length(side)) ** 2 - lateral**2 - forward**2, 0.01))
    # Crouched low, the elbow bends to keep the hand off the floor.
    drop = min(drop, shoulder[2] - to_wrist[2] - 0.16)
    wrist = shoulder + lateral * out - forward * _Y - drop * _Z
    c.reach(side, wrist - to_wrist, out, fingers, ik.unit(0.3 * out + _Y))


def _carry_back(c: _Composer) -> None:
    surface = c.surface
    c.plant_feet()
    R = np.eye(3)  # worn facing -Y: the back panel (canonical -Y, with the straps) on the back
    top = _shoulders(c)[2] - c.rng.uniform(0.0, 0.12)
    surface.place(R, np.array([0.0, 3.0, top - surface.hi[2]]))
    bottom = top - c.extents[2]
    trunk = _band(c.trunk_vertices(), bottom, top)
    _slide_to(c, trunk[trunk[:, 1] > c.head("root")[1]], _Y, 0.003)
    c.required = ["torso"]


def _reach(c: _Composer) -> None:
    """push, touch: standing at the object's front, hands on its top or front surface, bent
    at the hips and spine (and crouched) as far as the hands' height needs."""
    rng, surface, ext = c.rng, c.surface, c.extents
    sides = c.pose.hands
    c.rest_object(_yaw(np.pi + rng.uniform(-0.1, 0.1)), (0.0, 0.0))  # front towards the person
    on_front = c.kind == "touch" and ext[2] > 0.15  # a screen: hands on its front
    width = min(ext[0], 0.6)
    screen = c.contacts.get("screen")
    targets = []  # (side, canonical point, canonical normal, world finger direction)
    for side in sides:
        if len(sides) == 2:
            x = _person_side_x(side) * rng.uniform(0.1, 0.45) * width
        else:
            x = rng.uniform(-0.2, 0.2) * width

        def hit():
            if not on_front:
                return c.hit_from_above(x, surface.lo[1] + rng.uniform(0.05, min(0.25, 0.5 * ext[1])))
            if screen is None:
                middle, z = 0.0, surface.lo[2] + rng.uniform(0.4, 0.85) * ext[2]
            else:
                middle, z = screen[0], screen[2] + rng.uniform(-0.3, 0.3) * (surface.hi[2] - screen[2])
            return surface.hit_local(np.array([middle + x, surface.lo[1] - 1.0, z]), _Y)

        # Keys for typing (named like the hands' vertex groups); a table's grips (its side
        # edges) are not where a push goes.
        name = ik.HAND_GROUPS[side] if c.kind == "touch" else None
        targets.append((side, *c.named_or(name, hit), _Z if on_front else -_Y))
    c.plant_feet()

    def wrists() -> list[np.ndarray]:
        return [c.wrist_for(side, *c.world_contact(p, n), f) for side, p, n, f in targets]

    # Arm geometry: the wrist `reach` from the shoulder, below the horizontal by an elevation
    # angle; the trunk bends (about the pelvis, roughly) until the shoulders are that high above
    # the lowest wrist, and the legs crouch when bending is not enough.
    reach = rng.uniform(0.8, 0.92) * min(c.arm_length(s) for s in sides)
    elevation = rng.uniform(np.deg2rad(30.0), np.deg2rad(80.0))
    wanted = min(w[2] for w in wrists()) + reach * np.sin(elevation)
    pelvis = c.head("root")
    arm = _shoulders(c, sides) - pelvis
    length, bent = np.hypot(arm[1], arm[2]), np.arctan2(-arm[1], arm[2])
    total = np.clip(np.arccos(np.clip((wanted - pelvis[2]) / length, -1.0, 1.0)), 0.0, _MAX_LEAN)
    c.repose(lean_forward(c.pose, total - bent))
    lift, _ = c.feet_targets()
    c.plant_feet(drop=np.clip(_shoulders(c, sides)[2] + lift - wanted, 0.0, _MAX_CROUCH))
    # Object ahead, as near as the farthest wrist needs to be `reach` from its shoulder, and
    # no nearer to the trunk and legs than the clearance.
    ahead = -np.inf
    for (side, _, _, _), wrist in zip(targets, wrists()):
        offset = c.head(f"upperarm01.{side}") - wrist
        level = max(reach**2 - offset[0] ** 2 - offset[2] ** 2, 0.05**2)
        ahead = max(ahead, offset[1] - np.sqrt(level))
    surface.place(surface.R, surface.t + ahead * _Y)
    shift = surface.clearing_shift(c.trunk_vertices()[::2], -_Y, _BODY_CLEARANCE)
    surface.place(surface.R, surface.t - shift * _Y)
    for side, point, normal, fingers in targets:
        c.reach(side, *c.world_contact(point, normal), fingers, _elbow_pole(side))
    for side in {"L", "R"} - set(sides):  # a free arm hangs, whatever the bend
        _hang_hand(c, side, rng.uniform(0.0, 0.08), rng.uniform(-0.05, 0.1))
    c.required = [ik.HAND_GROUPS[s] for s in sides]


def _hold_ball(c: _Composer) -> None:
    rng, surface = c.rng, c.surface
    c.plant_feet()
    radius = c.extents.max() / 2
    centre_z = max(radius + 0.05, min(c.head("root")[2] + rng.uniform(0.1, 0.4), _shoulders(c)[2] - 0.05))
    named = set(_GRIPS.values()) <= c.contacts.keys()
    R = _yaw(np.pi if named else rng.uniform(0.0, 2 * np.pi))
    centre = 0.5 * (surface.lo + surface.hi)
    surface.place(R, np.array([0.0, -3.0, centre_z]) - R @ centre)
    _slide_to(c, _band(c.trunk_vertices(), centre_z - 0.8 * radius, centre_z + 0.8 * radius),
              -_Y, rng.uniform(0.01, 0.06))
    for side in ("L", "R"):
        def side_hit():
            # On the ball's side, from somewhat ahead of its centre to well behind it.
            angle = rng.uniform(-0.3, 1.0)
            d = np.cos(angle) * _outwards(side) + np.sin(angle) * _Y + rng.uniform(-0.25, 0.25) * _Z
            d = ik.unit(d)
            d = d @ surface.R  # canonical
            return surface.hit_local(centre + 2.0 * radius * d, -d)

        c.reach_one_of(side, _GRIPS[side], side_hit, ik.unit(-_Y + 0.6 * _Z))
    c.required = list(ik.HAND_GROUPS.values())


def _mat_stand(c: _Composer) -> None:
    rng, surface, ext = c.rng, c.surface, c.extents
    # Long side along the facing direction.
    R = _yaw((np.pi / 2 if ext[0] > ext[1] else 0.0) + np.pi * rng.integers(2))
    c.rest_object(R, (rng.uniform(-0.1, 0.1) * ext[:2].min(), rng.uniform(-0.25, 0.25) * ext[:2].max()))

    def ground(ankle: np.ndarray) -> float:
        above = surface.local(np.array([[ankle[0], ankle[1], 5.0]]))
        dist, points, _ = surface.cast_local(above, -_Z @ surface.R)
        return float(surface.world(points)[0, 2]) - _SINK if np.isfinite(dist[0]) else 0.0

    c.plant_feet(ground=ground)
    c.required = ["left_foot", "right_foot"]


def _mat_hold(c: _Composer) -> None:
    rng, surface, ext = c.rng, c.surface, c.extents
    c.plant_feet()
    # A rolled mat held across the body, hands under it.
    R = _yaw((np.pi / 2 if ext[1] > ext[0] else 0.0) + np.pi * rng.integers(2))
    length, height = ext[:2].max(), ext[2]
    arm = min(c.arm_length(s) for s in ("L", "R"))
    # Hands under it, the wrists a little lower than the palms.
    centre_z = max(height / 2 + 0.05, _shoulders(c)[2] - height / 2 - rng.uniform(0.45, 0.65) * arm)
    centre = 0.5 * (surface.lo + surface.hi)
    surface.place(R, np.array([0.0, -3.0, centre_z]) - R @ centre)
    _slide_to(c, _band(c.trunk_vertices(), centre_z - height / 2, centre_z + height / 2),
              -_Y, rng.uniform(0.01, 0.05))
    centre = surface.world(centre)
    for side in ("L", "R"):
        def under():
            x = _outwards(side)[0] * rng.uniform(0.1, 0.4) * length
            below = surface.local(np.array([centre[0] + x, centre[1], -1.0]))
            return surface.hit_local(below, _Z @ surface.R)

        c.reach_one_of(side, _GRIPS[side], under, -_Y)
    c.required = list(ik.HAND_GROUPS.values())


def _gap(surface: _Surface, points: np.ndarray, margin: float = np.inf) -> float:
    """Least distance (m) from (N, 3) world points to the object surface, over the points within
    `margin` of its bounding box (inf when there are none): the points are outside it."""
    near = points if not np.isfinite(margin) else points[surface.near(points, margin)]
    if not len(near):
        return float("inf")
    d2, _, _ = surface._tree.squared_distance(surface.V, surface.F, surface.local(near))
    return float(np.sqrt(d2.min()))


def _nearby(c: _Composer) -> None:
    """The object resting on the floor (chairs and tables stand), 0.3-1.5 m from the body at a
    random bearing and turn; the person standing, walking or looking, touching nothing."""
    rng, surface = c.rng, c.surface
    c.plant_feet()
    c.skeleton = c.forward()
    R = _yaw(rng.uniform(0.0, 2 * np.pi))
    bearing = rng.uniform(0.0, 2 * np.pi)
    gap = rng.uniform(*_NEARBY_GAP)
    toward = np.array([np.cos(bearing), np.sin(bearing), 0.0])
    points = c.skeleton.vertices[::3]
    root = c.head("root")
    # The gap measured is at most the centre distance change: step the centre until it is met.
    distance = gap + 0.5 * np.linalg.norm(c.extents[:2]) + 0.3
    for _ in range(6):
        c.rest_object(R, root[:2] + distance * toward[:2])
        measured = _gap(surface, points)
        if abs(measured - gap) < 0.01:
            break
        distance += gap - measured
    c.clearance = NEARBY_CLEARANCE


def _kick(c: _Composer) -> None:
    """A ball on the floor touched by one foot (style), the sole lifted off the floor up to
    60 % of the ball's radius, the other foot planted; the ball slid onto the body from ahead of
    the kicking foot until the first body point touches it (the toes, or else the foot is
    rejected for contact)."""
    rng = c.rng
    side = "L" if c.style == "left_foot" else "R"
    other = "R" if side == "L" else "L"
    radius = c.extents.max() / 2
    lift, ankles = c.feet_targets()
    c.move(_Z * lift)
    c.place_foot(other, ankles[other])
    heading = c.foot_heading(side)
    # The kicking ankle ahead of where it stands, its sole lifted off the floor.
    ankle = ankles[side] + heading * rng.uniform(0.05, 0.2) + _Z * radius * rng.uniform(0.1, 0.6)
    c.place_foot(side, ankle)
    c.skeleton = c.forward()
    foot = c.group(f"{'left' if side == 'L' else 'right'}_foot")
    toe = foot[np.argmax(foot @ heading)]
    across = ik.cross(_Z, heading)
    c.rest_object(_yaw(rng.uniform(0.0, 2 * np.pi)),
                  (toe + heading * (radius + 0.5) + across * rng.uniform(-0.3, 0.3) * radius)[:2])
    _slide_to(c, c.skeleton.vertices, heading, _SINK / 2)
    c.required = [f"{'left' if side == 'L' else 'right'}_foot"]


def _joint_region(c: _Composer, bones: tuple[str, ...], radius: float) -> np.ndarray:
    """Indices of the body vertices within `radius` metres of any of the bones' heads."""
    heads = np.stack([c.head(b) for b in bones])
    d = np.linalg.norm(c.skeleton.vertices[:, None] - heads[None], axis=2).min(axis=1)
    return np.flatnonzero(d < radius)


def _on_mat(c: _Composer, resting: np.ndarray) -> None:
    """Lay a flat mat under the body (its long side along the body, lengthwise, at a random
    offset) and lower the body until its `resting` vertices (indices) sink _SINK into the mat's
    top; the rest of the body keeps clear of the floor (tested in finish)."""
    rng, surface, ext = c.rng, c.surface, c.extents
    R = _yaw((np.pi / 2 if ext[0] > ext[1] else 0.0) + np.pi * rng.integers(2))
    points = c.skeleton.vertices[resting]
    middle = 0.5 * (points.min(axis=0) + points.max(axis=0))
    room = max(0.0, ext[:2].max() - np.ptp(points[:, 1]) - 0.1) / 2
    c.rest_object(R, (middle[0] + rng.uniform(-0.1, 0.1) * ext[:2].min(), middle[1] + rng.uniform(-room, room)))
    top = surface.t[2] + surface.hi[2]
    c.move(_Z * (top - _SINK - points[:, 2].min()))


def _mat_kneel(c: _Composer) -> None:
    """Kneeling on a flat mat: the knees and shins on it."""
    c.skeleton = c.forward()
    knees = _joint_region(c, ("lowerleg01.L", "lowerleg01.R"), 0.09)
    legs = np.concatenate([knees, c.groups["left_foot"], c.groups["right_foot"]])
    _on_mat(c, legs)
    c.groups["knees"] = knees
    c.required = ["knees"]


def _mat_lie(c: _Composer) -> None:
    """Lying on a flat mat, on the back or the front: the trunk on it."""
    c.skeleton = c.forward()
    trunk = np.concatenate([c.groups["torso"], c.groups["seat"]])
    _on_mat(c, np.arange(len(c.skeleton.vertices)))
    c.groups["trunk"] = trunk
    c.required = ["trunk"]


_PLACERS: dict[tuple[str, str], Callable[[_Composer], None]] = {
    ("sit", "thighs"): _sit,
    ("sit", "armrests"): _sit,
    ("carry", "front"): _carry_front,
    ("carry", "side"): _carry_side,
    ("carry", "back"): _carry_back,
    ("push", "two_hands"): _reach,
    ("push", "one_hand"): _reach,
    ("touch", "one_hand"): _reach,
    ("touch", "two_hands"): _reach,
    ("hold_ball", "front"): _hold_ball,
    ("mat", "stand"): _mat_stand,
    ("mat", "hold"): _mat_hold,
    ("mat", "kneel"): _mat_kneel,
    ("mat", "lie_back"): _mat_lie,
    ("mat", "lie_front"): _mat_lie,
    **{("nearby", style): _nearby for style in STYLES["nearby"]},
    ("kick", "left_foot"): _kick,
    ("kick", "right_foot"): _kick,
}
