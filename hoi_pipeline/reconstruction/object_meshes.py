"""Decoded SDF grids -> object meshes in the camera frame (the mesh stage's work): marching cubes
of a grid placed through its box, the sample kept per frame, and the category-mean baseline's
grids.

A grid is normalised (shape_prior/sdf_prior.py): the cube of side max(box dims) x padding around
the box centre, axis-aligned in the box frame; a mesh is placed with ``v_cam = R @ v_box + centre``,
metres.
"""

from __future__ import annotations

import numpy as np

from hoi_pipeline.shape_prior import sdf_prior

SELECTIONS = ("consensus", "likely")
TRAIN_SPLIT = 0  # data.schema.SHAPE_SPLITS["train"]


def mesh_one(item: dict, padding: float, level: float, clip_to_box: bool = True, tau: float = 0.1) -> dict:
    """Marching cubes of one normalised grid placed through a box (runs on a worker); with
    ``clip_to_box`` the grid is first intersected with the box (sdf_prior.clip_to_box; ``tau``
    the grid's truncation).

    item: sdf (R, R, R) float, centre (3,), dims (3,), R (3, 3), label (str, for messages).

    Returns {"vertices" (V, 3) float32 camera frame, "faces" (F, 3) int32, "ok", "error"}; a
    grid without surface (or with NaN) gives ok False, empty arrays and the reason.
    """
    from hoi_pipeline.geometry.meshing import NoSurfaceError

    empty = {"vertices": np.zeros((0, 3), np.float32), "faces": np.zeros((0, 3), np.int32), "ok": False}
    sdf = np.asarray(item["sdf"], np.float32)
    if clip_to_box:
        sdf = sdf_prior.clip_to_box(sdf, item["dims"], padding, tau)
    try:
        v, f = sdf_prior.grid_to_mesh(sdf, item["dims"], padding, level)
    except NoSurfaceError as e:
        return {**empty, "error": f"{item['label']}: no surface at level {level}: {e}"}
    if len(f) == 0:
        return {**empty, "error": f"{item['label']}: marching cubes gave no triangles at level {level}"}
    R, c = np.asarray(item["R"], np.float64), np.asarray(item["centre"], np.float64)
    v = v @ R.T + c
    return {"vertices": v.astype(np.float32), "faces": f.astype(np.int32), "ok": True, "error": ""}


def selected_sample(grids, ok, select: str, dims, padding: float, tau: float, level: float,
                    fill_weight: float, clip_to_box: bool) -> int:
    """The sample of one frame that score scores, -1 when none has a surface.

    ``likely``: the first sample with a surface (decode sorted them by log-probability);
    ``consensus``: the sample with a surface that agrees most with the others (mean occupancy IoU
    of the grids, clipped to the box as they were meshed: sdf_prior.consensus_ranking, the
    minimum-Bayes-risk choice; ``fill_weight`` > 0 adds that weight x log(1 + occupied voxels)).

    Args:
        grids: (S, R, R, R) the frame's decoded grids, normalised; ok: (S,) bool, which have a
            surface (mesh_one); select: one of :data:`SELECTIONS`; dims (3,), padding, tau: the
            box and the grids' (mesh_one); level: the iso-level meshed.
    """
    ranking = np.arange(len(ok))
    if select == "consensus":
        grids = np.asarray(grids).astype(np.float32)
        if clip_to_box:
            grids = sdf_prior.clip_to_box(grids, dims, padding, tau)
        ranking = sdf_prior.consensus_ranking(grids, level, fill_weight)
    usable = [int(s) for s in ranking if ok[s]]
    return usable[0] if usable else -1


def category_mean_grids(sdf_group, categories) -> tuple[dict, dict]:
    """{category: mean normalised grid (R, R, R) float32 of its train shapes} and
    {category: reason} for the categories without one.

    Args:
        sdf_group: the sdf stage's data.zarr group (split, category, ok, sdf).
        categories: the categories needed (ints).
    """
    split = np.asarray(sdf_group["split"][:])
    cat = np.asarray(sdf_group["category"][:])
    ok = np.asarray(sdf_group["ok"][:])
    grids, missing = {}, {}
    for c in sorted(set(int(x) for x in categories)):
        rows = np.flatnonzero(ok & (split == TRAIN_SPLIT) & (cat == c))
        if len(rows) == 0:
            missing[c] = f"no train shape of category {c} has an SDF grid"
            continue
        acc = np.zeros(sdf_group["sdf"].shape[1:], np.float64)
        for i in rows:
            acc += np.asarray(sdf_group["sdf"][int(i)], np.float64)
        grids[c] = (acc / len(rows)).astype(np.float32)
    return grids, missing
