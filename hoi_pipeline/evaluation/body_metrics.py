"""Metrics of reconstructed bodies against Anny ground truth: joint errors (MPJPE, PA-MPJPE),
vertex errors, the body Chamfer of the BEHAVE protocol, and the root's placement errors; per
frame (:func:`frame_metrics`, the human stage's metrics/<name>) and over a split
(:func:`summarise_metrics`, its summary).

Bodies are (B, V, 3) vertices and (B, J, 3) joints (human.anny_body.MAIN_BONES' heads), camera
frame, metres; the metrics are metres, or cm and degrees where the name says so.
"""

from __future__ import annotations

import numpy as np

ROOT_JOINT = 0  # MAIN_BONES[0] = spine05, the pelvis centre and the root bone's head
ANNY_VERTICES = 13718
ANNY_JOINTS = 21

METRICS = {"mpjpe_cm": "root-aligned mean joint error", "pa_mpjpe_cm": "joint error after similarity Procrustes",
           "pve_cm": "vertex error of the aligned body, camera frame", "pve_root_cm": "vertex error, pelvis-aligned",
           "chamfer_cm": "Chamfer after similarity Procrustes (BEHAVE protocol)",
           "translation_cm": "root position error", "root_angle_deg": "root rotation error",
           "closed_form_pve_cm": "vertex error of the closed-form placement",
           "closed_form_mpjpe_cm": "root-aligned joint error of the closed-form placement",
           "closed_form_translation_cm": "root position error of the closed-form placement"}


def mpjpe(pred, gt, root: int = ROOT_JOINT) -> np.ndarray:
    """Root-aligned mean per-joint position error per frame: (B, J, 3), (B, J, 3) -> (B,) metres."""
    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    return np.linalg.norm((pred - pred[:, root:root + 1]) - (gt - gt[:, root:root + 1]), axis=-1).mean(-1)


def pa_mpjpe(pred, gt) -> np.ndarray:
    """Mean per-joint error after a similarity Procrustes of each frame's joints onto the GT:
    (B, J, 3), (B, J, 3) -> (B,) metres."""
    from hoi_pipeline.geometry.procrustes import apply_similarity, similarity_procrustes

    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    out = np.empty(len(pred))
    for i in range(len(pred)):
        aligned = apply_similarity(pred[i], similarity_procrustes(pred[i], gt[i]))
        out[i] = np.linalg.norm(aligned - gt[i], axis=-1).mean()
    return out


def per_vertex_error(pred, gt) -> np.ndarray:
    """Mean vertex distance per frame, no alignment: (B, V, 3), (B, V, 3) -> (B,) metres."""
    return np.linalg.norm(np.asarray(pred, np.float64) - np.asarray(gt, np.float64), axis=-1).mean(-1)


def procrustes_chamfer_cm(pred_vertices, gt_vertices, faces, rng: np.random.Generator,
                          n_samples: int = 10_000) -> float:
    """BEHAVE protocol for the human (REFERENCE.md B): similarity Procrustes of the predicted
    mesh's (V, 3) vertices onto the GT's (V, 3) (the same topology, ``faces`` (F, 3)), then the
    point-to-point Chamfer (evaluation.chamfer.chamfer_m) between ``n_samples`` area-uniform
    surface samples of each mesh (the prediction's drawn first from ``rng``). Centimetres."""
    from hoi_pipeline.evaluation.chamfer import chamfer_m
    from hoi_pipeline.geometry.procrustes import apply_similarity, similarity_procrustes
    from hoi_pipeline.geometry.surface_sampling import sample_surface

    pred_vertices, gt_vertices = np.asarray(pred_vertices, np.float64), np.asarray(gt_vertices, np.float64)
    aligned = apply_similarity(pred_vertices, similarity_procrustes(pred_vertices, gt_vertices))
    return 100 * chamfer_m(sample_surface(aligned, faces, n_samples, rng),
                           sample_surface(gt_vertices, faces, n_samples, rng))


def split_pa_mpjpe_cm(pred_joints, gt_split, chunk: int = 1024) -> float | None:
    """Mean PA-MPJPE (cm) of a split's reconstructed joints against its GT joints: the synthetic
    frames' Anny joints, or a BEHAVE-read split's registered Anny joints (data/behave.py). None
    where the split has no GT joints of the reconstruction's count.

    Args:
        pred_joints: (N, J, 3) array-like (human's joints), metres; gt_split: the dataset's split
            group (human_joints (N, J, 3)); chunk: frames read at a time.
    """
    if "human_joints" not in gt_split or tuple(gt_split["human_joints"].shape) != tuple(pred_joints.shape):
        return None
    n = pred_joints.shape[0]
    if n == 0:
        return None
    total = sum(float(pa_mpjpe(np.asarray(pred_joints[s:s + chunk]), np.asarray(gt_split["human_joints"][s:s + chunk])).sum())
                for s in range(0, n, chunk))
    return 100.0 * total / n


def has_anny_gt(g) -> bool:
    """Whether a dataset split group (or mapping) has Anny GT bodies with their parameters to score
    the human stage against: bone rotations, ANNY_VERTICES vertices and ANNY_JOINTS joints (a
    BEHAVE-read split has registered Anny bodies and joints but no Anny root parameters:
    score's split_pa_mpjpe_cm and Chamfer measure it)."""
    return "human_bone_R" in g and "human_vertices" in g and g["human_vertices"].shape[1:] == (ANNY_VERTICES, 3) \
        and g["human_joints"].shape[1] == ANNY_JOINTS


def frame_metrics(res: dict, g, start: int, stop: int, faces, seed: int, chamfer_samples: int) -> dict:
    """Every metric of :data:`METRICS` for frames [start, stop) of a split, float64 (B,) each.

    Args:
        res: the reconstruction of those frames (human.fitting.align_predictions): vertices
            (B, V, 3), joints (B, J, 3), root_R (B, 3, 3), root_t (B, 3), and the closed-form
            placement's init_vertices, init_joints, init_t.
        g: the dataset split group (human_vertices, human_joints, human_root_R, human_root_t,
            R_cw, t_cw).
        faces: (F, 3) the Anny faces of both bodies.
        seed, chamfer_samples: frame i's Chamfer samples draw from default_rng([seed, i]).
    """
    from hoi_pipeline.geometry.rotation import geodesic_angle
    from hoi_pipeline.human.fitting import camera_frame_root

    s, e = start, stop
    gv = np.asarray(g["human_vertices"][s:e], np.float64)
    gj = np.asarray(g["human_joints"][s:e], np.float64)
    R_c, t_c = camera_frame_root(np.asarray(g["human_root_R"][s:e], np.float64),
                                 np.asarray(g["human_root_t"][s:e], np.float64),
                                 np.asarray(g["R_cw"][s:e], np.float64), np.asarray(g["t_cw"][s:e], np.float64))
    v, j = res["vertices"], res["joints"]
    out = {name: np.full(e - s, np.nan) for name in METRICS}
    out["mpjpe_cm"][:] = 100 * mpjpe(j, gj)
    out["pa_mpjpe_cm"][:] = 100 * pa_mpjpe(j, gj)
    out["pve_cm"][:] = 100 * per_vertex_error(v, gv)
    out["pve_root_cm"][:] = 100 * per_vertex_error(v - res["root_t"][:, None], gv - t_c[:, None])
    out["translation_cm"][:] = 100 * np.linalg.norm(res["root_t"] - t_c, axis=-1)
    out["root_angle_deg"][:] = np.degrees(geodesic_angle(res["root_R"], R_c))
    out["closed_form_pve_cm"][:] = 100 * per_vertex_error(res["init_vertices"], gv)
    out["closed_form_mpjpe_cm"][:] = 100 * mpjpe(res["init_joints"], gj)
    out["closed_form_translation_cm"][:] = 100 * np.linalg.norm(res["init_t"] - t_c, axis=-1)
    for i in range(e - s):
        rng = np.random.default_rng([seed, s + i])
        out["chamfer_cm"][i] = procrustes_chamfer_cm(v[i], gv[i], faces, rng, chamfer_samples)
    return out


def summarise_metrics(values: dict) -> dict:
    """The split's summary of :func:`frame_metrics`' values ({name: (N,) float64}): the means of
    mpjpe_cm, pa_mpjpe_cm, pve_cm, pve_root_cm and chamfer_cm, chamfer_cm_std, the medians of
    translation_cm and root_angle_deg, and the closed-form placement's (closed_form: {pve_cm,
    mpjpe_cm, translation_cm_median})."""
    v = values
    summary = {name: float(np.mean(v[name])) for name in ("mpjpe_cm", "pa_mpjpe_cm", "pve_cm", "pve_root_cm", "chamfer_cm")}
    summary["chamfer_cm_std"] = float(np.std(v["chamfer_cm"]))
    summary["translation_cm_median"] = float(np.median(v["translation_cm"]))
    summary["root_angle_deg_median"] = float(np.median(v["root_angle_deg"]))
    summary["closed_form"] = {"pve_cm": float(np.mean(v["closed_form_pve_cm"])),
                              "mpjpe_cm": float(np.mean(v["closed_form_mpjpe_cm"])),
                              "translation_cm_median": float(np.median(v["closed_form_translation_cm"]))}
    return summary
