"""Scoring as the HOI literature does it (BEHAVE / CHORE protocol), and its summary tables.

Per frame: one similarity Procrustes (scale, rotation, translation) takes the reconstructed body
onto the GT body (same mesh topology, vertex to vertex); the same transform is applied to the
reconstructed object. Bodies of different topologies (an Anny reconstruction against a BEHAVE
SMPL fit) have no vertex correspondence: their similarity comes from ICP between samples of the
two surfaces instead (:data:`ALIGNMENTS`). Each mesh is then sampled with N area-uniform surface points and the
Chamfer distance is the mean nearest-neighbour distance pred -> GT plus GT -> pred (L2, not
squared, summed), reported in cm; F-score at a threshold (5 cm) alongside.

Pure functions: arrays in, numbers out. Meshes are (vertices (V, 3) float metres, faces (F, 3)
int) in one frame (the camera frame).
"""

from __future__ import annotations

from collections import defaultdict
from typing import Iterable, Sequence

import numpy as np

from hoi_pipeline.geometry.chamfer import chamfer_distance, f_score, sample_surface
from hoi_pipeline.geometry.procrustes import Similarity, apply_similarity, similarity_icp, similarity_procrustes

SAMPLES = 10_000
FSCORE_THRESHOLD_M = 0.05
VISIBILITY_SPLIT = 0.3


ALIGNMENTS = {
    "vertex": "similarity Procrustes, vertex to vertex (BEHAVE protocol)",
    "icp": "similarity ICP between area-uniform samples of the two body surfaces (the bodies differ in "
           "topology, so the protocol's vertex Procrustes does not apply)",
}


def alignment_kind(pred_body: np.ndarray, gt_body: np.ndarray) -> str:
    """The key of :data:`ALIGNMENTS` that :func:`body_alignment` uses for these two bodies."""
    return "vertex" if np.shape(pred_body) == np.shape(gt_body) else "icp"


ICP_SAMPLES = 5000  # area-uniform surface points per body for ICP


def body_alignment(pred_body: np.ndarray, gt_body: np.ndarray, pred_faces=None, gt_faces=None) -> Similarity:
    """Similarity taking the reconstructed body's (V, 3) vertices onto the GT body's (V', 3):
    Procrustes when V == V' (one topology), else :func:`similarity_icp`. With both bodies' faces
    ICP runs on ICP_SAMPLES area-uniform surface points of each (seeded: the same every time), so
    that where one mesh has denser vertices (an Anny face, an SMPL hand) does not pull the fit
    toward it; without faces, on the vertices."""
    pred_body, gt_body = np.asarray(pred_body, np.float64), np.asarray(gt_body, np.float64)
    if alignment_kind(pred_body, gt_body) == "vertex":
        return similarity_procrustes(pred_body, gt_body)
    if pred_faces is None or gt_faces is None:
        return similarity_icp(pred_body, gt_body)
    rng = np.random.default_rng(0)
    return similarity_icp(sample_surface(pred_body, pred_faces, ICP_SAMPLES, rng),
                          sample_surface(gt_body, gt_faces, ICP_SAMPLES, rng))


def mesh_distance(pred: tuple, gt: tuple, rng: np.random.Generator, transform: Similarity | None = None,
                  n: int = SAMPLES, threshold: float = FSCORE_THRESHOLD_M) -> dict:
    """Chamfer (cm) and F-score at ``threshold`` (m) between two meshes, after applying
    ``transform`` to the prediction; ``n`` area-uniform samples per mesh."""
    p = sample_surface(*pred, n, rng)
    g = sample_surface(*gt, n, rng)
    if transform is not None:
        p = apply_similarity(p, transform)
    return {"chamfer_cm": 100.0 * chamfer_distance(p, g), "fscore": f_score(p, g, threshold)}


def box_mesh(centre: np.ndarray, dims: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A box as a closed triangle mesh in the outer frame (the 'box' baseline)."""
    from hoi_pipeline.geometry.boxes import CORNER_SIGNS

    vertices = centre + (CORNER_SIGNS * np.asarray(dims) / 2.0) @ np.asarray(rotation).T
    # two triangles per face, outward winding for the corner order of geometry/boxes.py
    faces = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                      [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])
    return vertices, faces


def mean_std(values: Sequence[float]) -> dict:
    """{"mean", "std", "n"} of the finite values (None counts as missing); mean and std None if none."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], np.float64)
    if v.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std()), "n": int(v.size)}


def summarise(rows: Iterable[dict], metric: str = "chamfer_cm") -> dict:
    """Mean and std of a metric over frames, also split by visibility (>= 0.3, < 0.3) and by
    category. Each row has ``metric``, ``visibility`` and ``category`` (a name); rows whose
    metric is None (a failed reconstruction) count as failures and are reported apart."""
    rows = list(rows)
    ok = [r for r in rows if r.get(metric) is not None]
    by_category = defaultdict(list)
    for r in ok:
        by_category[r["category"]].append(r[metric])
    out = mean_std([r[metric] for r in ok])
    out["vis_ge_30"] = mean_std([r[metric] for r in ok if r["visibility"] >= VISIBILITY_SPLIT])["mean"]
    out["vis_lt_30"] = mean_std([r[metric] for r in ok if r["visibility"] < VISIBILITY_SPLIT])["mean"]
    out["failed"] = len(rows) - len(ok)
    out["by_category"] = {c: mean_std(v) for c, v in sorted(by_category.items())}
    return out


def format_mean_std(s: dict) -> str:
    """"mean ± std" of a :func:`mean_std` result with one decimal, "-" without values."""
    return "-" if s.get("mean") is None else f"{s['mean']:.1f} ± {s['std']:.1f}"


def report_markdown(title: str, box_mode: str, methods: dict[str, dict], human: dict | None = None) -> str:
    """Tables in the layout of the paper's Tables 1 and 2: object Chamfer (cm) per method, then
    by visibility, then by category. ``methods`` maps a name to a :func:`summarise` result."""
    lines = [f"# {title}", "", f"Box mode: **{box_mode}**. Object Chamfer in cm (mean ± std over frames; "
             "lower is better), after aligning the reconstructed body to the GT body (BEHAVE protocol).", ""]
    lines += ["| method | object Chamfer | > 30% visible | < 30% visible | failed |", "|---|---|---|---|---|"]
    for name, s in methods.items():
        ge = "-" if s["vis_ge_30"] is None else f"{s['vis_ge_30']:.1f}"
        lt = "-" if s["vis_lt_30"] is None else f"{s['vis_lt_30']:.1f}"
        lines.append(f"| {name} | {format_mean_std(s)} | {ge} | {lt} | {s['failed']} |")
    if human is not None:
        lines += ["", f"Human Chamfer (cm): {format_mean_std(human)}"]
    categories = sorted({c for s in methods.values() for c in s["by_category"]})
    lines += ["", "| category | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for c in categories:
        cells = [format_mean_std(s["by_category"].get(c, {})) for s in methods.values()]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
