"""The synthetic HOI dataset: shapes of the 20 BEHAVE categories and rendered interaction frames.

Everything is a pure function of the seed. Work items (ShapeSpec, FrameSpec) carry what a worker
needs by value, so they can run in any process of a dask cluster.

Splits never share shapes or people: shape seeds and frame seeds are drawn from streams keyed
by (seed, split), so the test split's shapes and phenotypes are unseen in training.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .categories import CATEGORY_NAMES, category, category_id
from .schema import EXTRA_SPLIT, SPLIT_IDS
from .viewpoints import CameraRig, WorldCameras, rig_viewpoint, sample_viewpoint, world_viewpoint

# Purposes of the seed streams: a stream is SeedSequence([seed, purpose, split, ...]).
_SHAPE_STREAM, _FRAME_STREAM, _ASSIGN_STREAM, _FALLBACK_STREAM = 11, 12, 13, 14


def shapes_per_split(train_per_category: int) -> dict[str, int]:
    """Shapes per category in each split: val and test get a quarter of train, at least one."""
    held_out = max(1, train_per_category // 4)
    return {"train": train_per_category, "val": held_out, "test": held_out}


@dataclass(frozen=True)
class ShapeSpec:
    category: str
    split: str
    index: int  # within (category, split)
    seed: int

    @property
    def shape_id(self) -> str:
        return f"{self.category}/{self.split}/{self.index:04d}"


def plan_shapes(seed: int, train_per_category: int) -> list[ShapeSpec]:
    """Every procedural shape of every split, in a fixed order (split, category, index)."""
    specs = []
    for split, n in shapes_per_split(train_per_category).items():
        for name in CATEGORY_NAMES:
            for i in range(n):
                ss = np.random.SeedSequence([seed, _SHAPE_STREAM, SPLIT_IDS[split], category_id(name), i])
                specs.append(ShapeSpec(name, split, i, int(ss.generate_state(1)[0])))
    return specs


def build_shape(spec: ShapeSpec) -> dict:
    """One procedural object: vertices (V, 3) float32 m and faces (F, 3) int32 in the canonical
    frame, its category id, split id, shape id and named contact points (canonical frame)."""
    from .objects import contact_regions, make_object

    mesh, params = make_object(spec.category, np.random.default_rng(spec.seed))
    contacts = contact_regions(spec.category, mesh, params)
    return {
        "vertices": np.asarray(mesh.vertices, np.float32),
        "faces": np.asarray(mesh.faces, np.int32),
        "category": category_id(spec.category),
        "split": SPLIT_IDS[spec.split],
        "shape_id": spec.shape_id,
        "contacts": {k: np.asarray(v, np.float64) for k, v in contacts.items()},
    }


def corpus_shapes(root: Path, up: str = "z", largest_side: float | None = None) -> list[dict]:
    """Shapes of an extra corpus (ShapeNetCore v2 layout if it looks like one, else any mesh
    folder, its files read with ``up`` as their up axis and scaled to ``largest_side`` metres
    unless that is None), as training material for the shape prior only (split EXTRA_SPLIT,
    never framed)."""
    from .shape_corpus import iter_mesh_folder, iter_shapenet, shapenet_layout

    root = Path(root)
    corpus = iter_shapenet(root) if shapenet_layout(root) == "v2" else iter_mesh_folder(root, up, largest_side)
    shapes = []
    for shape in corpus:
        shapes.append({
            "vertices": np.asarray(shape.mesh.vertices, np.float32),
            "faces": np.asarray(shape.mesh.faces, np.int32),
            "category": category_id(shape.label) if shape.label in CATEGORY_NAMES else -1,
            "split": EXTRA_SPLIT,
            "shape_id": f"extra/{shape.shape_id}",
            "contacts": {},
        })
    return shapes


@dataclass(frozen=True)
class FrameShape:
    """A shape a frame may use, by value: its row of the shapes table and its mesh."""

    shape_index: int
    vertices: np.ndarray
    faces: np.ndarray
    contacts: dict


@dataclass(frozen=True)
class FrameSpec:
    """One frame to synthesise. ``shapes`` holds the drawn shape first, then fallbacks of the same
    category and split, used only when no composition with the drawn one passes (a shape so
    shaped that every pose penetrates it)."""

    split: str
    index: int
    seed: int
    category: str
    shapes: tuple[FrameShape, ...]
    size: tuple[int, int]  # (W, H)
    max_tries: int  # per shape
    rig: CameraRig | None = None  # a fixed camera rig; None: orbit cameras (viewpoints.py)
    world: WorldCameras | None = None  # the world's variety of cameras (viewpoints.py); excludes rig
    light_elevation: tuple[float, float] = (25.0, 75.0)  # degrees, render.sample_light's range
    background_cells: int = 5  # rows of the background's tonal blob grid (render._background)
    appearance: str = "plain"  # materials, lights, backdrop and sensor effects (appearance.py APPEARANCES)
    interactions: str = "contact"  # the mix of interactions composed (scene.py INTERACTIONS, BEHAVE_MIX)


FALLBACK_SHAPES = 2


def plan_frames(seed: int, split: str, n: int, shapes: list[dict], size: tuple[int, int],
                max_tries: int, rig: CameraRig | None = None, world: WorldCameras | None = None,
                light_elevation: tuple[float, float] = (25.0, 75.0), background_cells: int = 5,
                appearance: str = "plain", interactions: str = "contact") -> list[FrameSpec]:
    """Frames of a split. Categories cycle through a seeded permutation so that every category
    appears once n >= 20; the shape is drawn from that category's shapes of the same split, and
    up to FALLBACK_SHAPES others of them (from their own stream) back it up. ``rig``: the fixed
    camera rig every frame is seen from; ``world``: the ranges of the world cameras; neither: orbit
    cameras (hoi_pipeline/data/viewpoints.py); the scenes are the same in every case.
    ``light_elevation``: (min, max) degrees of the light's elevation; ``background_cells``: rows of
    the background's grid of tonal blobs (hoi_pipeline/data/render.py); ``appearance``: the look's
    distribution, plain or varied (hoi_pipeline/data/appearance.py); ``interactions``: contact (the
    category's interaction only) or behave (also nearby, kick, kneel and lie; data/scene.py
    BEHAVE_MIX)."""
    if rig is not None and world is not None:
        raise ValueError("plan_frames: a rig or world cameras, not both")
    split_id = SPLIT_IDS[split]
    pools = {name: [i for i, s in enumerate(shapes) if s["split"] == split_id and s["category"] == category_id(name)]
             for name in CATEGORY_NAMES}
    assign = np.random.default_rng([seed, _ASSIGN_STREAM, split_id])
    order = assign.permutation(len(CATEGORY_NAMES))
    frames = []
    for i in range(n):
        name = CATEGORY_NAMES[order[i % len(order)]]
        if not pools[name]:
            raise ValueError(f"no {split} shapes of category {name}")
        pool = pools[name]
        k = pool[assign.integers(len(pool))]
        others = [j for j in pool if j != k]
        fallback = np.random.default_rng([seed, _FALLBACK_STREAM, split_id, i])
        picks = [k] + [others[j] for j in fallback.permutation(len(others))[:FALLBACK_SHAPES]]
        frame_seed = int(np.random.SeedSequence([seed, _FRAME_STREAM, split_id, i]).generate_state(1)[0])
        candidates = tuple(FrameShape(j, shapes[j]["vertices"], shapes[j]["faces"], shapes[j]["contacts"]) for j in picks)
        frames.append(FrameSpec(split, i, frame_seed, name, candidates, size, max_tries, rig, world,
                                tuple(light_elevation), background_cells, appearance, interactions))
    return frames


class FrameFailed(RuntimeError):
    """No acceptable scene composition was found for a frame within its tries."""


_FLOOR_HALF_SIDE = 6.0  # metres: the floor square reaches past every orbit and rig camera distance
# World cameras stand up to a few metres farther and look over the floor at a grazing angle.
_WORLD_FLOOR_HALF_SIDE = 20.0


def _floor_mesh(half_side: float = _FLOOR_HALF_SIDE) -> tuple[np.ndarray, np.ndarray]:
    """The floor square at z = 0 about the origin: vertices (4, 3) float64 m, faces (2, 3)."""
    s = half_side
    vertices = np.array([[-s, -s, 0.0], [s, -s, 0.0], [s, s, 0.0], [-s, s, 0.0]])
    return vertices, np.array([[0, 1, 2], [0, 2, 3]])


def _compose(spec: FrameSpec, rng: np.random.Generator):
    """The first accepted composition: (interaction, the FrameShape used, compositions tried)."""
    import trimesh

    from .scene import CompositionRejected, compose

    kind = category(spec.category).interaction
    reasons: dict[str, int] = {}
    attempts = 0
    for shape in spec.shapes:
        mesh = trimesh.Trimesh(shape.vertices, shape.faces, process=False)
        for _ in range(spec.max_tries):
            attempts += 1
            try:
                return (compose(mesh, kind, rng, contacts=shape.contacts, interactions=spec.interactions),
                        shape, attempts)
            except CompositionRejected as e:
                reasons[e.reason] = reasons.get(e.reason, 0) + 1
    tried = [s.shape_index for s in spec.shapes]
    raise FrameFailed(f"{spec.split} frame {spec.index} ({spec.category}, shapes {tried}): no acceptable "
                      f"composition in {spec.max_tries} tries per shape (rejections: {reasons})")


def _upright_box_rotation(root_rotation: np.ndarray) -> np.ndarray:
    """World rotation of a person's box: z up, y opposite the facing direction (an identity-rooted
    body faces -y), x completing a right-handed frame. A body facing up or down (lying, where the
    facing has under half its length in the floor's plane) gets x = its left (the root's x axis)
    in the floor's plane, as data/behave.py's registered_box_rotation takes the hips' left."""
    facing = root_rotation @ np.array([0.0, -1.0, 0.0])
    facing[2] = 0.0
    if np.linalg.norm(facing) < 0.5:
        left = root_rotation @ np.array([1.0, 0.0, 0.0])
        facing = np.array([left[1], -left[0], 0.0])  # left cross z: x = left once y = -facing
    facing /= max(np.linalg.norm(facing), 1e-9)
    y = -facing
    z = np.array([0.0, 0.0, 1.0])
    return np.stack([np.cross(y, z), y, z], axis=1)


@functools.cache
def _body_layout():
    """appearance.BodyLayout of the Anny mesh, from its identity pose (one per process)."""
    from hoi_pipeline.human.anny_body import MAIN_BONES, get_body

    from .appearance import body_layout

    body = get_body()
    out = body(body.identity_params())
    joints = dict(zip(MAIN_BONES, out.joints[0].detach().cpu().numpy().astype(np.float64)))
    return body_layout(out.vertices[0].detach().cpu().numpy(), body.faces.cpu().numpy(), body.vertex_groups, joints)


def _one_torch_thread() -> None:
    """Frames run one per worker: torch's own threads would only fight the other workers
    (measured: Anny forwards 15x slower with 2 threads on a loaded 2-core machine)."""
    import torch

    if torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def generate_frame(spec: FrameSpec) -> dict:
    """Synthesise one frame: compose the interaction, pick a camera, ray-cast it.

    Returns the schema's fields (hoi_pipeline/data/schema.py) plus ``attempts`` (compositions
    tried). Raises FrameFailed if no composition passes the contact and penetration tests.
    """
    from hoi_pipeline.human.anny_body import get_body, world_to_camera
    from hoi_pipeline.geometry.boxes import box_from_points
    from hoi_pipeline.geometry.camera import project_points

    from .appearance import apply_sensor, sample_look
    from .categories import INTERACTION_KINDS
    from .render import FLOOR, HUMAN, OBJECT, SceneMesh, render

    _one_torch_thread()
    rng = np.random.default_rng(spec.seed)
    inter, shape, attempts = _compose(spec, rng)
    body = get_body()
    out = body(inter.body)
    vertices_w = out.vertices[0].detach().cpu().numpy().astype(np.float64)
    joints_w = out.joints[0].detach().cpu().numpy().astype(np.float64)
    keypoints_w = out.keypoints[0].detach().cpu().numpy().astype(np.float64)
    R_wo, t_wo = inter.object_rotation, inter.object_translation
    object_w = shape.vertices.astype(np.float64) @ R_wo.T + t_wo

    target = 0.5 * (np.asarray(inter.body.root_translation[0], np.float64) + t_wo)
    if spec.world is not None:
        K, R_cw, t_cw = world_viewpoint(rng, target, vertices_w, object_w, spec.world, size=spec.size)
    elif spec.rig is None:
        K, R_cw, t_cw = sample_viewpoint(rng, target, size=spec.size)
    else:
        K, R_cw, t_cw = rig_viewpoint(rng, target, spec.rig, size=spec.size)
    floor_v, floor_f = _floor_mesh(_FLOOR_HALF_SIDE if spec.world is None else _WORLD_FLOOR_HALF_SIDE)
    look = sample_look(rng, spec.appearance, spec.size, spec.light_elevation, spec.background_cells,
                       _body_layout() if spec.appearance == "varied" else None)
    scene = [
        SceneMesh(vertices_w, body.faces.cpu().numpy(), HUMAN, look.human),
        SceneMesh(object_w, shape.faces, OBJECT, look.object),
        SceneMesh(floor_v, floor_f, FLOOR, look.floor),
    ]
    frame = render(scene, K, R_cw, t_cw, rng, size=spec.size, light=look.lights,
                   background_cells=spec.background_cells, background=look.background)
    # The camera's effects touch the image only: masks and depth are the ray cast's.
    image = frame.image if spec.appearance == "plain" else apply_sensor(frame.image, rng)

    def cam(points):
        return world_to_camera(points, R_cw, t_cw)

    obj_centre_c, obj_dims = box_from_points(shape.vertices.astype(np.float64), np.eye(3))
    R_box_w = _upright_box_rotation(np.asarray(inter.body.root_rotation[0], np.float64))
    human_centre_w, human_dims = box_from_points(vertices_w, R_box_w)
    object_R = R_cw @ R_wo
    object_t = R_cw @ t_wo + t_cw
    keypoints_c = cam(keypoints_w)
    return {
        "image": image,
        "depth": frame.depth,
        "human_mask": frame.human_mask,
        "object_mask": frame.object_mask,
        "object_mask_full": frame.object_mask_full,
        "visibility": np.float32(frame.visibility),
        "K": K, "R_cw": R_cw, "t_cw": t_cw,
        "category": np.int16(category_id(spec.category)),
        "shape_index": np.int32(shape.shape_index),
        "object_R": object_R, "object_t": object_t,
        "object_box_center": object_R @ obj_centre_c + object_t,
        "object_box_dims": obj_dims,
        "object_box_R": object_R,
        "human_box_center": R_cw @ human_centre_w + t_cw,
        "human_box_dims": human_dims,
        "human_box_R": R_cw @ R_box_w,
        "human_vertices": cam(vertices_w),
        "human_joints": cam(joints_w),
        "human_keypoints2d": project_points(keypoints_c, K),
        "human_keypoints3d": keypoints_c,
        "human_root_R": np.asarray(inter.body.root_rotation[0]),
        "human_root_t": np.asarray(inter.body.root_translation[0]),
        "human_bone_R": np.asarray(inter.body.bone_rotations[0]),
        "human_phenotypes": np.asarray(inter.body.phenotypes[0]),
        "interaction": np.int8(INTERACTION_KINDS.index(inter.kind)),
        "attempts": np.int16(attempts),
    }


def frame_sizes(size: tuple[int, int]) -> dict[str, int]:
    """Symbol sizes of the schema for synthetic frames of image size (W, H)."""
    from hoi_pipeline.human.anny_body import MAIN_BONES

    return {"W": size[0], "H": size[1], "V": 13718, "J": len(MAIN_BONES)}


def body_faces() -> np.ndarray:
    """(F, 3) int32 faces of the Anny body mesh (the topology of human_vertices)."""
    from hoi_pipeline.human.anny_body import get_body

    return get_body().faces.cpu().numpy().astype(np.int32)
