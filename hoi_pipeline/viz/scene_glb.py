"""One frame's reconstruction as a glTF scene (GLB bytes): bodies, object meshes, 3D boxes and
the camera, each a named node, in the camera frame.

glTF is y up and looks down -z; our camera frame is OpenCV's (x right, y down, z forward,
docs/CONVENTIONS.md). The scene's root node ``camera_frame`` turns one into the other (180
degrees about x), so that Blender and any glTF viewer show the frame upright while every
node's own coordinates stay those of the camera frame, in metres.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from hoi_pipeline.geometry.boxes import BOX_EDGES, box_corners

OPENCV_TO_GLTF = np.diag([1.0, -1.0, -1.0, 1.0])
"""(4, 4) the root node's transform: OpenCV camera axes -> glTF's y up, -z forward."""

COLOURS = {
    "human_gt": (0.62, 0.62, 0.62, 1.0),
    "human_reconstructed": (0.25, 0.45, 0.85, 1.0),
    "object_gt": (0.35, 0.75, 0.35, 1.0),
    "object_reconstructed": (0.90, 0.45, 0.15, 1.0),
    "object_box_predicted": (0.90, 0.45, 0.15, 1.0),
    "object_box_gt": (0.35, 0.75, 0.35, 1.0),
    "camera": (0.1, 0.1, 0.1, 1.0),
}
"""RGBA in [0, 1] of each node the results page and the GLB export name."""


class MeshPart(NamedTuple):
    """A triangle mesh node: vertices (V, 3) camera frame, metres; faces (F, 3) int."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray


class BoxPart(NamedTuple):
    """A 3D box drawn by its 12 edges: centre (3,) m, dims (3,) m full sides, R (3, 3) box ->
    camera."""

    name: str
    centre: np.ndarray
    dims: np.ndarray
    R: np.ndarray


def camera_frustum(K: np.ndarray, image_size: tuple[int, int], depth: float = 0.3) -> np.ndarray:
    """The camera as 8 segments (apex to the 4 image corners, the corners' rectangle).

    Args:
        K: (3, 3) intrinsics in pixels. image_size: (W, H) pixels.
        depth: metres of the drawn rectangle in front of the camera.

    Returns:
        (8, 2, 3) float64 segment end points, camera frame, metres.
    """
    w, h = image_size
    pixels = np.array([[0.0, 0.0, 1.0], [w, 0.0, 1.0], [w, h, 1.0], [0.0, h, 1.0]])
    corners = depth * pixels @ np.linalg.inv(K).T
    apex = np.zeros(3)
    rays = [(apex, c) for c in corners]
    rim = [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    return np.array(rays + rim, dtype=np.float64)


def box_segments(centre, dims, R) -> np.ndarray:
    """(12, 2, 3) float64 edge end points of a box (geometry/boxes.py corner order), metres."""
    corners = box_corners(np.asarray(centre, np.float64), np.asarray(dims, np.float64), np.asarray(R, np.float64))
    return corners[np.asarray(BOX_EDGES)]


def simplified(part: MeshPart, max_faces: int) -> MeshPart:
    """The part with at most ``max_faces`` faces (quadric decimation, fast-simplification), so
    that a page carrying a hundred frames' bodies stays a few megabytes; unchanged if smaller."""
    import trimesh

    if len(part.faces) <= max_faces:
        return part
    mesh = trimesh.Trimesh(np.asarray(part.vertices, np.float64), np.asarray(part.faces, np.int64), process=False)
    small = mesh.simplify_quadric_decimation(face_count=max_faces)
    return MeshPart(part.name, np.asarray(small.vertices), np.asarray(small.faces))


def frame_scene(item: dict, gt_box: tuple, K: np.ndarray, image_size: tuple[int, int],
                max_faces: int | None = None) -> bytes:
    """The GLB scene of one scored frame: GT and reconstructed body, GT and reconstructed object,
    the box the object was decoded in and the GT box, the camera.

    Args:
        item: a frame item of evaluation.frame_scores.frame_items (camera frame, metres).
        gt_box: (centre (3,), dims (3,), R (3, 3)) of the GT object box.
        K: (3, 3) intrinsics, pixels; image_size: (W, H).
        max_faces: decimate each mesh to at most this many faces (None: as stored).
    """
    parts = [MeshPart("human_gt", item["gt_body"], item["gt_body_faces"]),
             MeshPart("human_reconstructed", item["pred_body"], item["pred_body_faces"]),
             MeshPart("object_gt", item["gt_vertices"], item["gt_faces"])]
    if item["pred"] is not None:
        parts.append(MeshPart("object_reconstructed", *item["pred"]))
    if max_faces is not None:
        parts = [simplified(part, max_faces) for part in parts]
    box_name = "object_box_gt" if item["box_mode"] == "gt" else "object_box_predicted"
    boxes = [BoxPart("object_box_gt", *gt_box)]
    if box_name != "object_box_gt":
        boxes.append(BoxPart(box_name, *item["box"]))
    return scene_glb(parts, boxes, K, image_size)


def scene_glb(meshes: Sequence[MeshPart], boxes: Sequence[BoxPart] = (), K: np.ndarray | None = None,
              image_size: tuple[int, int] | None = None) -> bytes:
    """The GLB bytes of one frame's scene.

    Args:
        meshes: triangle meshes (a part with no vertices is left out). Colours by name
            (COLOURS; other names grey).
        boxes: boxes drawn as line segments.
        K, image_size: the camera, drawn as a frustum node ``camera`` when both are given.

    Returns:
        A binary glTF 2.0 file: nodes named as the parts, under the root ``camera_frame``.
    """
    import trimesh

    scene = trimesh.Scene()
    scene.graph.update(frame_from=scene.graph.base_frame, frame_to="camera_frame", matrix=OPENCV_TO_GLTF)

    def colour(name):
        return np.array(COLOURS.get(name, (0.5, 0.5, 0.5, 1.0)))

    for part in meshes:
        if len(part.vertices) == 0:
            continue
        material = trimesh.visual.material.PBRMaterial(name=part.name, baseColorFactor=colour(part.name),
                                                       metallicFactor=0.0, roughnessFactor=0.8, doubleSided=True)
        mesh = trimesh.Trimesh(np.asarray(part.vertices, np.float64), np.asarray(part.faces, np.int64),
                               process=False, visual=trimesh.visual.TextureVisuals(material=material))
        scene.add_geometry(mesh, node_name=part.name, geom_name=part.name, parent_node_name="camera_frame")
    segments = [(b.name, box_segments(b.centre, b.dims, b.R)) for b in boxes]
    if K is not None and image_size is not None:
        segments.append(("camera", camera_frustum(np.asarray(K, np.float64), image_size)))
    for name, lines in segments:
        path = trimesh.load_path(lines)
        path.colors = np.tile((colour(name) * 255).astype(np.uint8), (len(path.entities), 1))
        scene.add_geometry(path, node_name=name, geom_name=name, parent_node_name="camera_frame")
    return scene.export(file_type="glb")
