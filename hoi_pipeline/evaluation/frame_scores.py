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

import hashlib

import numpy as np

from hoi_pipeline.evaluation import behave_protocol
from hoi_pipeline.evaluation.chamfer import (NORMALISED_FSCORES, PointSet, chamfer_cm_below, normalised_scale,
                                             pair_distances, pair_numbers)
from hoi_pipeline.geometry.procrustes import Similarity, apply_similarity
from hoi_pipeline.geometry.surface_sampling import sample_surface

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


class FrameSurface:
    """Distances of a frame's meshes to one GT mesh by the protocol of behave_protocol.
    mesh_distance (the same numbers: tests/evaluation/test_frame_scores.py), with nothing
    computed twice: the GT's samples, their KD-tree and normalised scale once for every mesh of
    the frame, each mesh's samples and tree once for all the numbers of its pair (Chamfer, the
    metric and normalised F-scores from one pair of queries), and a mesh met again (the same
    vertices and faces) not scored again.

    mesh_distance draws the prediction's samples from a generator of ``seed``, then the GT's: a
    prediction's draws are a fixed number of values whatever its mesh, so every prediction's
    samples start from a fresh generator of ``seed`` and the GT's are those drawn after the first
    prediction's (behave_protocol.GTSurface's reasoning).

    Args:
        mesh: the GT mesh, ((V, 3) float, (F, 3) int), metres, the camera frame.
        seed: seeds numpy's default_rng (an int or a sequence of ints).
        n: area-uniform samples per mesh; threshold: the metric F-score's distance, metres.
        transform: the similarity applied to every prediction's samples (None: none).
        workers: threads of each KD-tree query.
    """

    def __init__(self, mesh: tuple, seed, n: int, threshold: float, transform: Similarity | None = None,
                 workers: int = 1):
        self.mesh, self.seed, self.n, self.threshold = mesh, seed, int(n), float(threshold)
        self.transform, self.workers = transform, int(workers)
        self.gt = self.scale = None
        self._preds: dict[bytes, PointSet] = {}
        self._numbers: dict[bytes, dict] = {}

    def samples(self, mesh: tuple) -> PointSet:
        """The kept samples of a (vertices, faces) prediction, the transform applied
        (EmptyMeshError, DegenerateMeshError: an unusable mesh)."""
        return self._prediction(mesh)[1]

    def _prediction(self, mesh: tuple) -> tuple[bytes, PointSet]:
        """The key and kept samples of a (vertices, faces) prediction (EmptyMeshError,
        DegenerateMeshError: an unusable mesh)."""
        v, f = np.ascontiguousarray(mesh[0]), np.ascontiguousarray(mesh[1])
        key = hashlib.blake2b(b"%s%s|%s%s" % (str(v.dtype).encode(), v.tobytes(), str(f.dtype).encode(), f.tobytes()),
                              digest_size=16).digest()
        if key not in self._preds:
            rng = np.random.default_rng(self.seed)
            p = sample_surface(v, f, self.n, rng)
            if self.gt is None:
                self.gt = PointSet(sample_surface(*self.mesh, self.n, rng), self.workers)
                self.scale = normalised_scale(self.gt.points)
            if self.transform is not None:
                p = apply_similarity(p, self.transform)
            self._preds[key] = PointSet(p, self.workers)
        return key, self._preds[key]

    def distance(self, mesh: tuple) -> dict:
        """{"chamfer_cm", "fscore", each NORMALISED_FSCORES name} of a (vertices, faces)
        prediction (chamfer.pair_numbers)."""
        key, pred = self._prediction(mesh)
        if key not in self._numbers:
            self._numbers[key] = pair_numbers(*pair_distances(pred, self.gt), self.threshold, self.scale)
        return self._numbers[key]

    def chamfer_cm_below(self, mesh: tuple, bound_cm: float) -> float | None:
        """The prediction's Chamfer (cm) when it is below ``bound_cm``, else None, with no more
        queries than it takes to know (chamfer.chamfer_cm_below); a mesh already scored answers
        from its numbers."""
        key, pred = self._prediction(mesh)
        if key in self._numbers:
            c = self._numbers[key]["chamfer_cm"]
            return c if c < bound_cm else None
        return chamfer_cm_below(pred, self.gt, bound_cm)


def _record(out: dict, method: str, d: dict) -> None:
    """One method's distances (Chamfer, F-score, normalised F-scores) into its keys of NUMBERS."""
    out[f"{method}_chamfer_cm"], out[f"{method}_fscore"] = d["chamfer_cm"], d["fscore"]
    out.update({f"{method}_{name}": d[name] for name in NORMALISED_FSCORES})


def _with_baselines(out: dict, item: dict, dist, errors: list) -> dict:
    """The frame's result: ``out`` with the box and category-mean baselines scored by ``dist(name,
    mesh)``, and "error" naming every failure."""
    _record(out, "box", dist("box", behave_protocol.box_mesh(*item["box"])))
    if item["mean"] is not None:
        _record(out, "category_mean", dist("category mean", item["mean"]))
    else:
        errors.append(f"category mean: {item['mean_error']}")
    return {**out, "error": f"frame {item['index']}: " + "; ".join(errors) if errors else ""}


def score_frame(item: dict, samples: int, threshold: float, seed: int, workers: int = 1) -> dict:
    """Every number of one frame (:data:`NUMBERS`, NaN where it failed) and "error" (why, '' if
    nothing failed).

    The human stage's body against the GT body after their alignment (behave_protocol.
    body_alignment, in both box modes: human is what reconstructs the person); the objects (the
    selected sample, the best of the others: the oracle, the box, the category mean) against the
    GT object after the alignment they get: none with box_mode=gt (decode's body is the GT body),
    the body's otherwise. Every mesh pair draws from the generator of [seed, index], so a frame
    has one set of GT samples (:class:`FrameSurface`, which also keeps every point set's KD-tree);
    the oracle stops querying a sample as soon as it cannot beat the best so far. The numbers
    are :func:`score_frame_reference`'s (tested).

    Args:
        item: :func:`frame_items`'s; samples: area-uniform samples per mesh; threshold: the
            F-score's distance, metres; workers: threads of each KD-tree query.
    """
    from hoi_pipeline.geometry.sdf import MeshError

    stream = [seed, item["index"]]  # every mesh pair starts from it: one set of GT samples per frame
    nan = float("nan")
    out = {k: nan for k in NUMBERS}
    errors = []
    try:
        t_h = behave_protocol.body_alignment(item["pred_body"], item["gt_body"], item["pred_body_faces"],
                                             item["gt_body_faces"])
        d = FrameSurface((item["gt_body"], item["gt_body_faces"]), stream, samples, threshold, t_h, workers).distance(
            (item["pred_body"], item["pred_body_faces"]))
        out["human_chamfer_cm"], out["human_fscore"] = d["chamfer_cm"], d["fscore"]
    except (ValueError, MeshError) as e:
        t_h = None
        errors.append(f"human: {e}")
    # the alignment the objects get: identity for GT bodies, the body Procrustes otherwise
    transform = Similarity(1.0, np.eye(3), np.zeros(3)) if item["box_mode"] == "gt" else t_h
    if transform is None:
        errors.append("object: no body alignment")
        return {**out, "error": f"frame {item['index']}: " + "; ".join(errors)}
    gt = FrameSurface((item["gt_vertices"], item["gt_faces"]), stream, samples, threshold, transform, workers)

    def dist(name: str, mesh):
        try:
            return gt.distance(mesh)
        except MeshError as e:
            errors.append(f"{name}: {e}")
            return dict.fromkeys(("chamfer_cm", "fscore", *NORMALISED_FSCORES), nan)

    if item["pred"] is not None:
        d = dist("object", item["pred"])
        _record(out, "object", d)
        best = d["chamfer_cm"]
        for other in item["others"]:
            try:
                if np.isfinite(best):
                    c = gt.chamfer_cm_below(other, best)
                else:  # min(NaN, x) is NaN: the selected sample's failure leaves the oracle NaN
                    gt.samples(other)  # (a failing mesh still says why)
                    c = nan
            except MeshError as e:
                errors.append(f"object (other sample): {e}")
                c = nan  # min(best, NaN) keeps best
            best = min(best, c) if c is not None else best
        out["object_oracle_chamfer_cm"] = best
    else:
        errors.append(f"object: {item['pred_error']}")
    return _with_baselines(out, item, dist, errors)


def score_frame_reference(item: dict, samples: int, threshold: float, seed: int) -> dict:
    """:func:`score_frame`'s numbers computed pair by pair: every mesh pair sampled afresh from
    the generator of [seed, index] and both its KD-trees built anew (behave_protocol.
    mesh_distance), every other sample scored in full. The definition that score_frame's shared
    surfaces and early stops must reproduce (tests/evaluation/test_frame_scores.py) and the
    baseline bench/score.py times them against. Same args and returns as score_frame."""
    from hoi_pipeline.geometry.sdf import MeshError

    def pair(pred, gt, transform):
        return behave_protocol.mesh_distance(pred, gt, np.random.default_rng([seed, item["index"]]), transform,
                                             samples, threshold)

    nan = float("nan")
    out = {k: nan for k in NUMBERS}
    errors = []
    try:
        t_h = behave_protocol.body_alignment(item["pred_body"], item["gt_body"], item["pred_body_faces"],
                                             item["gt_body_faces"])
        d = pair((item["pred_body"], item["pred_body_faces"]), (item["gt_body"], item["gt_body_faces"]), t_h)
        out["human_chamfer_cm"], out["human_fscore"] = d["chamfer_cm"], d["fscore"]
    except (ValueError, MeshError) as e:
        t_h = None
        errors.append(f"human: {e}")
    transform = Similarity(1.0, np.eye(3), np.zeros(3)) if item["box_mode"] == "gt" else t_h
    if transform is None:
        errors.append("object: no body alignment")
        return {**out, "error": f"frame {item['index']}: " + "; ".join(errors)}
    gt = (item["gt_vertices"], item["gt_faces"])

    def dist(name: str, mesh):
        try:
            return pair(mesh, gt, transform)
        except MeshError as e:
            errors.append(f"{name}: {e}")
            return dict.fromkeys(("chamfer_cm", "fscore", *NORMALISED_FSCORES), nan)

    if item["pred"] is not None:
        d = dist("object", item["pred"])
        _record(out, "object", d)
        best = d["chamfer_cm"]
        for other in item["others"]:
            best = min(best, dist("object (other sample)", other)["chamfer_cm"])
        out["object_oracle_chamfer_cm"] = best
    else:
        errors.append(f"object: {item['pred_error']}")
    return _with_baselines(out, item, dist, errors)
