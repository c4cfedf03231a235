"""Benchmark: where the predicted-box object Chamfer comes from - each part of the box made right
in turn, the decoded shape kept. One run, no training, nothing decoded again.

Brings the profile's dataset, human and mesh up to date through the Runner (with
``--set decode.box_mode=predicted``: the budget of predicted boxes; ``--set`` as in `hoi run`),
then scores every ``--stride``-th frame of the split as score does (the body's similarity
Procrustes applied to the object, 10,000 area-uniform samples, score's seeds: the "scored" row
equals score's own numbers on those frames) with the selected decoded mesh re-placed:

- scored: as mesh placed it;
- gt_centre / gt_dims / gt_rotation: that part of the box set to the GT box's, as seen after
  the alignment (the GT centre; the GT dims; the GT rotation), the rest kept;
- gt_rotation_dims, gt_centre_dims: two parts; gt_box: all three.

The mesh is re-placed through its box's unit coordinates, ``u = R^T (v - c) / d``, so the
shape fills the new box as it filled its own. The GT box is first written in the predicted
box's axis order: each predicted axis takes the GT axis most parallel to it after the alignment
(sign included), so a box that is right up to its symmetry counts as right. Decode conditions
the shape on the box it is given, so a row is what the better box gives this shape, not what
decoding in that box would give (with every part right, compare box_mode=gt).

Run: python bench/error_budget.py --profile small --set decode.box_mode=predicted
     [--stride 1] [--workers 2] [--set train_detector.weights=models/train_detector.pt ...]
The last stdout line is the summary as JSON.
"""

import json
from multiprocessing import Pool

import numpy as np

from _profile import artifact_folders, profile_parser, stage_params

VARIANTS = ("scored", "gt_centre", "gt_dims", "gt_rotation", "gt_rotation_dims", "gt_centre_dims", "gt_box")
_GROUPS: dict = {}


def _budget(i: int) -> dict | None:
    from hoi_pipeline.evaluation import behave_protocol
    from hoi_pipeline.geometry.boxes import box_in_axis_order
    from hoi_pipeline.geometry.procrustes import apply_similarity
    from hoi_pipeline.evaluation.behave_protocol import GTSurface
    from hoi_pipeline.evaluation.frame_scores import frame_items

    data, mesh, human, split, seed, samples, threshold = (_GROUPS[k] for k in
                                                          ("data", "mesh", "human", "split", "seed", "samples",
                                                           "threshold"))
    item = next(frame_items(data, mesh, human, split, range(i, i + 1), False))
    if item["pred"] is None:
        return None
    g = data[split]
    sim = behave_protocol.body_alignment(item["pred_body"], item["gt_body"])
    c, d, R = item["box"]
    vertices, faces = item["pred"]
    unit = (vertices - c) @ R / d
    centre = apply_similarity(c[None], sim)[0]  # the box as score sees it after the alignment
    R_aligned, d_aligned = sim.rotation @ R, sim.scale * d
    gt_R, gt_d = box_in_axis_order(R_aligned, g["object_box_R"][i], g["object_box_dims"][i])
    gt_c = np.asarray(g["object_box_center"][i], np.float64)
    boxes = {"scored": (centre, d_aligned, R_aligned), "gt_centre": (gt_c, d_aligned, R_aligned),
             "gt_dims": (centre, gt_d, R_aligned), "gt_rotation": (centre, d_aligned, gt_R),
             "gt_rotation_dims": (centre, gt_d, gt_R), "gt_centre_dims": (gt_c, gt_d, R_aligned),
             "gt_box": (gt_c, gt_d, gt_R)}
    gt = GTSurface(item["gt_vertices"], item["gt_faces"], [seed, i], samples, threshold)
    return {name: gt.distance(((unit * bd) @ bR.T + bc, faces))["chamfer_cm"] for name, (bc, bd, bR) in boxes.items()}


def _init(folders: dict, split: str, seed: int, samples: int, threshold: float) -> None:
    import zarr

    _GROUPS.update({s: zarr.open_group(str(folders[k] / "data.zarr"), mode="r")
                    for s, k in (("data", "dataset"), ("mesh", "mesh"), ("human", "human"))})
    _GROUPS.update(split=split, seed=seed, samples=samples, threshold=threshold)


def main() -> None:
    ap = profile_parser(__doc__, frames=0)
    ap.add_argument("--stride", type=int, default=1, help="every k-th frame of the split")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    import zarr

    folders = artifact_folders(args.profile, ["dataset", "human", "mesh", "score"], args.sets)
    mesh = zarr.open_group(str(folders["mesh"] / "data.zarr"), mode="r")
    if mesh.attrs["box_mode"] != "predicted":
        raise SystemExit("error_budget: the mesh artifact has GT boxes; add --set decode.box_mode=predicted")
    score = stage_params(args.profile, "score", args.sets)
    split = mesh.attrs["split"]
    frames = list(range(0, mesh["object/ok"].shape[0], max(1, args.stride)))
    if args.frames > 0:
        frames = frames[:args.frames]
    with Pool(args.workers, initializer=_init,
              initargs=(folders, split, score.seed, score.samples, score.fscore_threshold)) as pool:
        rows = dict(zip(frames, pool.map(_budget, frames, chunksize=8)))
    rows = {i: r for i, r in rows.items() if r is not None}
    if not rows:
        raise SystemExit("error_budget: no frame has a decoded surface")
    # the "scored" row re-derives score's own numbers: say how far it is from them
    scored = np.asarray(zarr.open_group(str(folders["score"] / "data.zarr"), mode="r")["object/chamfer_cm"][:])
    off = max(abs(r["scored"] - float(scored[i])) for i, r in rows.items())
    means = {k: round(float(np.mean([r[k] for r in rows.values()])), 3) for k in VARIANTS}
    summary = {"bench": "error_budget", "profile": args.profile, "split": split, "frames": len(rows),
               "object_chamfer_cm_mean": means,
               "gain_cm": {k: round(means["scored"] - v, 3) for k, v in means.items() if k != "scored"},
               "scored_vs_score_max_abs_cm": round(off, 6)}
    for k in VARIANTS:
        print(f"{k:18s} {means[k]:6.2f} cm" + ("" if k == "scored" else f"   ({means['scored'] - means[k]:+.2f})"))
    print(f"{len(rows)} frames; the scored row is within {off:.2g} cm of score's per-frame numbers")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
