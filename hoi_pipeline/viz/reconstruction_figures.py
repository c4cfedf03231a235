"""Pictures of reconstructions: meshes rendered over the image in its own camera, a prediction and
its GT from three angles, score's Fig.-4-like figure of a frame, and a side view of bodies.
Images are (H, W, 3) uint8 RGB; meshes (vertices (V, 3) float, faces (F, 3) int), camera frame,
metres."""

from __future__ import annotations

from pathlib import Path

import numpy as np

PRED_COLOUR = (0.2, 0.35, 0.95)  # blue
GT_COLOUR = (0.9, 0.2, 0.2)  # red


def overlay_meshes(image: np.ndarray, K: np.ndarray, meshes: list) -> np.ndarray:
    """``image`` with ``meshes`` (data.render.SceneMesh, camera frame) rendered in its camera
    (intrinsics K (3, 3)) and blended in (0.65 the render where a mesh is hit)."""
    from hoi_pipeline.data.render import Light, render

    H, W = image.shape[:2]
    r = render(meshes, K, np.eye(3), np.zeros(3), np.random.default_rng(0), size=(W, H),
               light=Light(direction=(0.3, -0.8, -0.5)), shadows=False)
    hit = r.instance > 0
    pic = image.copy()
    pic[hit] = (0.35 * image[hit] + 0.65 * r.image[hit]).astype(np.uint8)
    return pic


def three_views(pred, gt, size: int, up=(0.0, -1.0, 0.0)) -> list[np.ndarray]:
    """Pred (blue) and GT (red) meshes together from three angles: from the camera's side, from
    the side (90 degrees about the vertical) and from the top, each (size, size, 3) on white.

    Args:
        pred: a (vertices, faces) mesh or None; gt: a (vertices, faces) mesh.
        up: the world's up direction in the camera frame (R_cw[:, 2] for a world with Z up).
    """
    from hoi_pipeline.data.render import OBJECT, Light, Material, SceneMesh, render
    from hoi_pipeline.geometry.camera import look_at

    meshes = [SceneMesh(gt[0], gt[1], 4, Material(colour=GT_COLOUR))]
    if pred is not None:
        meshes.append(SceneMesh(pred[0], pred[1], OBJECT, Material(colour=PRED_COLOUR)))
    allv = np.concatenate([m.mesh.vertices for m in meshes])
    centre = (allv.min(0) + allv.max(0)) / 2
    radius = float(np.linalg.norm(allv - centre, axis=1).max()) * 1.05
    fov = np.deg2rad(35.0)
    dist = radius / np.sin(fov / 2)
    f = size / 2 / np.tan(fov / 2)
    K = np.array([[f, 0, (size - 1) / 2], [0, f, (size - 1) / 2], [0, 0, 1.0]])
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    front = -centre - (-centre @ up) * up  # towards the camera, horizontal
    if np.linalg.norm(front) < 1e-6:
        front = np.array([0.0, 0.0, -1.0])
    front /= np.linalg.norm(front)
    side = np.cross(up, front)
    views = [(front + 0.35 * up, up), (side + 0.35 * up, up), (up + 0.05 * front, -front)]
    out = []
    for d, view_up in views:
        eye = centre + d / np.linalg.norm(d) * dist
        R, t = look_at(eye, centre, view_up)
        to_light = -R[2] + 0.6 * up  # from the viewer and above
        r = render(meshes, K, R, t, np.random.default_rng(0), size=(size, size),
                   light=Light(direction=tuple(to_light)), shadows=False)
        img = r.image.copy()
        img[r.instance == 0] = 255
        out.append(img)
    return out


def figure_frames(n: int, figures: int) -> list[int]:
    """The frames of a split of ``n`` that get one of ``figures`` figures: spread evenly over it."""
    if not (n and figures):
        return []
    return sorted(set(np.linspace(0, n - 1, min(figures, n)).round().astype(int).tolist()))


def frame_figure(item: dict, image: np.ndarray, K: np.ndarray, size: int, path: Path, row: dict) -> None:
    """score's Fig.-4-like picture of one frame, written to ``path``: the image with the
    predicted object overlaid (blue), then the prediction (blue, after the alignment that is
    scored) and the GT (red) from three angles (camera, side, top).

    Args:
        item: evaluation.frame_scores.frame_items's item of the frame; image (H, W, 3) uint8 and
            K (3, 3): the frame's; size: pixels per side of each 3D view; row: the frame's
            numbers (summary.frame_rows: category, visibility, object_chamfer_cm).
    """
    from hoi_pipeline.data.render import OBJECT, Material, SceneMesh
    from hoi_pipeline.evaluation import behave_protocol
    from hoi_pipeline.geometry.procrustes import apply_similarity
    from hoi_pipeline.viz import drawing

    pic = image.copy()
    if item["pred"] is not None:
        pic = overlay_meshes(image, K, [SceneMesh(item["pred"][0], item["pred"][1], OBJECT, Material(colour=PRED_COLOUR))])
    pred = item["pred"]
    if pred is not None and item["box_mode"] != "gt":
        try:
            transform = behave_protocol.body_alignment(item["pred_body"], item["gt_body"], item["pred_body_faces"],
                                                       item["gt_body_faces"])
            pred = (apply_similarity(pred[0], transform), pred[1])
        except ValueError:
            pass
    views = three_views(pred, (item["gt_vertices"], item["gt_faces"]), size, item["up"])
    ch = row["object_chamfer_cm"]
    title = f"{row['category']} vis {row['visibility']:.2f} " + (f"CD {ch:.1f} cm" if np.isfinite(ch) else "failed")
    left = drawing.label(drawing.side_by_side([pic], height=size), title)
    names = ("camera", "side", "top")
    panels = [left] + [drawing.label(v, f"{nm}: pred blue, GT red" if j == 0 else nm)
                       for j, (v, nm) in enumerate(zip(views, names))]
    drawing.save_png(path, drawing.side_by_side(panels, height=size))


def body_side_view(bodies: list, size: int) -> np.ndarray:
    """The camera frame seen from its +x side: depth z to the right, y (down) down, with a 50 cm
    scale bar; each body a ((V, 3) points, RGB uint8 colour) pair drawn as dots, one scale for
    all. Returns (size, size, 3) uint8."""
    import cv2

    zy = np.concatenate([b[:, [2, 1]] for b, _ in bodies])
    lo, hi = zy.min(0) - 0.1, zy.max(0) + 0.1
    scale = (size - 1) / float((hi - lo).max())
    centre = (lo + hi) / 2
    img = np.full((size, size, 3), 245, np.uint8)
    for points, colour in bodies:
        q = ((points[:, [2, 1]] - centre) * scale + size / 2).round().astype(int)
        q = np.clip(q, 0, size - 1)
        img[q[:, 1], q[:, 0]] = colour
    bar = int(round(0.5 * scale))  # a 50 cm scale bar
    cv2.line(img, (4, size - 6), (4 + bar, size - 6), (0, 0, 0), 1)
    cv2.putText(img, "50 cm", (6 + bar, size - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (0, 0, 0), 1, cv2.LINE_AA)
    return img
