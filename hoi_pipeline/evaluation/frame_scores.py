"""score's numbers of one frame by the BEHAVE protocol (evaluation/behave_protocol.py), and the
per-frame items they are computed from, read from the dataset, mesh and human stores.

An item carries its meshes by value (it runs on a worker); its fields, camera frame, metres:
index, box_mode ("gt" | "predicted"), up (3,) (the world's up in the camera frame), gt_vertices
(V, 3), gt_faces (F, 3) (the GT object), gt_body, pred_body (V_b, 3) and their faces, pred (the
selected object mesh, a (vertices, faces) pair, or None) with pred_error, others (the other
samples with a surface, for the oracle), box (centre (3,), dims (3,), R (3, 3)) and mean (the
category-mean mesh or None) with mean_error.
"""

from __future__ import annotations

import numpy as np

from hoi_pipeline.evaluation import behave_protocol
from hoi_pipeline.evaluation.chamfer import NORMALISED_FSCORES
from hoi_pipeline.geometry.procrustes import Similarity

OBJECT_METHODS = ("object", "box", "category_mean")  # the method and the baselines scored on the GT object
NUMBERS = ("object_chamfer_cm", "object_fscore", "object_oracle_chamfer_cm", "human_chamfer_cm", "human_fscore",
           "box_chamfer_cm", "box_fscore", "category_mean_chamfer_cm", "category_mean_fscore") + tuple(
    f"{method}_{name}" for method in OBJECT_METHODS for name in NORMALISED_FSCORES)


def frame_items(data, mesh, human, split: str, rows: range, with_others: bool):
    """Yield the items (module docstring) of frames ``rows`` (a contiguous range: the per-frame
    arrays are read as one slice each, not row by row through their chunks).

    Args:
        data, mesh, human: the data.zarr groups of the dataset, mesh and human artifacts.
        split: the dataset split that mesh and human ran on.
        with_others: also carry every other sample with a surface (S > 1: the oracle).
    """
    from hoi_pipeline.data.tables import mesh_rows

    g = data[split]
    shapes = data["shapes"]
    voff, foff = np.asarray(shapes["vertex_offsets"][:]), np.asarray(shapes["face_offsets"][:])
    gt_body_faces, pred_body_faces = np.asarray(data["body/faces"][:]), np.asarray(human["faces"][:])
    n, S = mesh["object/ok"].shape
    a, b = rows.start, rows.stop
    ok, selected = np.asarray(mesh["object/ok"][a:b]), np.asarray(mesh["selected"][a:b])
    mean_ok = np.asarray(mesh["category_mean/ok"][a:b])
    box = [np.asarray(mesh[f"box/{f}"][a:b], np.float64) for f in ("center", "dims", "R")]
    box_mode = mesh.attrs["box_mode"]
    frame = {f: np.asarray(g[f][a:b]) for f in ("shape_index", "object_R", "object_t", "R_cw")}
    gt_bodies = np.asarray(g["human_vertices"][a:b], np.float64)
    pred_bodies = np.asarray(human["vertices"][a:b], np.float64)
    errors = [str(e) for e in np.asarray(mesh["object/error"][a * S:b * S]).tolist()]
    objects = mesh_rows(mesh, "object", range(a * S, b * S))  # row j * S + s: sample s of frame a + j
    means = mesh_rows(mesh, "category_mean", rows)
    for j, i in enumerate(rows):
        si = int(frame["shape_index"][j])
        v = np.asarray(shapes["vertices"][voff[si]:voff[si + 1]], np.float64)
        Ro, to = frame["object_R"][j].astype(np.float64), frame["object_t"][j].astype(np.float64)
        sel = int(selected[j])
        yield {"index": i, "box_mode": box_mode, "up": frame["R_cw"][j].astype(np.float64)[:, 2],
               "gt_vertices": v @ Ro.T + to, "gt_faces": np.asarray(shapes["faces"][foff[si]:foff[si + 1]], np.int64),
               "gt_body": gt_bodies[j], "pred_body": pred_bodies[j], "gt_body_faces": gt_body_faces,
               "pred_body_faces": pred_body_faces,
               "pred": objects[j * S + sel] if sel >= 0 else None,
               "pred_error": "" if sel >= 0 else "; ".join(errors[j * S:(j + 1) * S]),
               "others": [objects[j * S + s] for s in range(S) if with_others and s != sel and ok[j, s]],
               "box": (box[0][j], box[1][j], box[2][j]),
               "mean": means[j] if mean_ok[j] else None,
               "mean_error": "" if mean_ok[j] else str(mesh["category_mean/error"][i])}


def score_frame(item: dict, samples: int, threshold: float, seed: int) -> dict:
    """Every number of one frame (:data:`NUMBERS`, NaN where it failed) and "error" (why, '' if
    nothing failed).

    The human stage's body against the GT body after their alignment (behave_protocol.
    body_alignment, in both box modes: human is what reconstructs the person); the objects (the
    selected sample, the best of the others: the oracle, the box, the category mean) against the
    GT object after the alignment they get: none with box_mode=gt (decode's body is the GT body),
    the body's otherwise. Every mesh pair draws from the generator of [seed, index], so a frame
    has one set of GT samples (behave_protocol.GTSurface).

    Args:
        item: :func:`frame_items`'s; samples: area-uniform samples per mesh; threshold: the
            F-score's distance, metres.
    """
    from hoi_pipeline.geometry.sdf import MeshError

    stream = [seed, item["index"]]  # every mesh pair starts from it: one set of GT samples per frame
    nan = float("nan")
    out = {k: nan for k in NUMBERS}
    errors = []
    pred_body, gt_body = item["pred_body"], item["gt_body"]
    try:
        t_h = behave_protocol.body_alignment(pred_body, gt_body, item["pred_body_faces"], item["gt_body_faces"])
        d = behave_protocol.GTSurface(gt_body, item["gt_body_faces"], stream, samples, threshold).distance(
            (pred_body, item["pred_body_faces"]), t_h)
        out["human_chamfer_cm"], out["human_fscore"] = d["chamfer_cm"], d["fscore"]
    except (ValueError, MeshError) as e:
        t_h = None
        errors.append(f"human: {e}")
    # the alignment the objects get: identity for GT bodies, the body Procrustes otherwise
    transform = Similarity(1.0, np.eye(3), np.zeros(3)) if item["box_mode"] == "gt" else t_h
    if transform is None:
        errors.append("object: no body alignment")
        return {**out, "error": f"frame {item['index']}: " + "; ".join(errors)}
    gt = behave_protocol.GTSurface(item["gt_vertices"], item["gt_faces"], stream, samples, threshold)

    def dist(name: str, mesh):
        try:
            return gt.distance(mesh, transform)
        except MeshError as e:
            errors.append(f"{name}: {e}")
            return {"chamfer_cm": nan, "fscore": nan, **dict.fromkeys(NORMALISED_FSCORES, nan)}

    def keep(method: str, d: dict) -> None:
        out[f"{method}_chamfer_cm"], out[f"{method}_fscore"] = d["chamfer_cm"], d["fscore"]
        out.update({f"{method}_{name}": d[name] for name in NORMALISED_FSCORES})

    if item["pred"] is not None:
        d = dist("object", item["pred"])
        keep("object", d)
        best = d["chamfer_cm"]
        for other in item["others"]:
            best = min(best, dist("object (other sample)", other)["chamfer_cm"])
        out["object_oracle_chamfer_cm"] = best
    else:
        errors.append(f"object: {item['pred_error']}")
    keep("box", dist("box", behave_protocol.box_mesh(*item["box"])))
    if item["mean"] is not None:
        keep("category_mean", dist("category mean", item["mean"]))
    else:
        errors.append(f"category mean: {item['mean_error']}")
    return {**out, "error": f"frame {item['index']}: " + "; ".join(errors) if errors else ""}
