"""Benchmark: where the body regressor's error is, on the first N test frames of a profile.

Brings the profile's dataset, train_human and detect up to date through the Runner (``--profile
small`` reuses what `hoi run --profile small` made; the default, demo, installs the shipped
weights), then regresses the bodies as the human stage does (perspective crop, flip test,
alignment into the camera; hoi_pipeline/human/fitting.py) and scores them with the human stage's
metric (Chamfer after similarity Procrustes, PA-MPJPE), for:

- crops: around the GT human box's projection (the stage's default) and around detect's human box
  (the image-only input);
- crop margin (``--margins``): the side of the crop over the box's extent (trained at 1.2);
- part swaps, from the GT-box crops: the regressed pose with the GT phenotypes, the GT pose with
  the regressed phenotypes, the regressed pose with the mean phenotypes of the frames - which
  part of the body the error is in.

Run: python bench/human_ablations.py --profile small --frames 300
The last stdout line is the summary as JSON.
"""

import json
import numpy as np

from _profile import artifact_folders, first_n, profile_parser


def main() -> None:
    ap = profile_parser(__doc__, frames=100)
    ap.add_argument("--margins", type=float, nargs="*", default=[1.1, 1.3])
    from stages.human import Params as HumanParams

    ap.add_argument("--surface-samples", type=int, default=HumanParams.chamfer_samples,
                    help="surface samples per body for the Chamfer (default: the human stage's)")
    args = ap.parse_args()

    import torch
    import zarr

    from hoi_pipeline import checkpoints
    from hoi_pipeline.evaluation import body_metrics
    from hoi_pipeline.human import fitting
    from hoi_pipeline.human.anny_body import get_body
    from hoi_pipeline.human.regressor import HumanRegressor
    from hoi_pipeline.human.crops import make_crops

    torch.set_num_threads(1)
    folders = artifact_folders(args.profile, ["dataset", "train_human", "detect"], args.sets)
    ckpt = checkpoints.load_checkpoint(folders["train_human"] / "model.pt", "HumanRegressor")
    model = HumanRegressor(**ckpt["config"])
    model.load_state_dict(ckpt["state"])
    model.eval()
    size = int(ckpt["config"]["input_size"])
    margin = float(ckpt["data"].get("crop", {}).get("margin", 1.2))
    g = zarr.open_group(str(folders["dataset"] / "data.zarr"), mode="r")["test"]
    det = zarr.open_group(str(folders["detect"] / "data.zarr"), mode="r")
    n = first_n(args.frames, g["image"].shape[0])
    body = get_body("cpu")
    faces = np.asarray(body.faces)
    images, K = np.asarray(g["image"][:n]), np.asarray(g["K"][:n])
    gt_vertices = np.asarray(g["human_vertices"][:n], np.float64)
    gt_joints = np.asarray(g["human_joints"][:n], np.float64)
    parts = ("center", "dims", "R")
    boxes = {"gt_box": {f"human_box_{f}": np.asarray(g[f"human_box_{f}"][:n]) for f in parts},
             "detect_box": {f"human_box_{f}": np.asarray(det[f"human/{f}"][:n]) for f in parts}}

    def crops_of(box: dict, m: float):  # the human stage's crops, around the given boxes
        return make_crops({"image": images, "K": K, **box}, 0, n, "box", size, m)

    def scores(vertices, joints) -> dict:
        rng = np.random.default_rng(0)  # the same surface samples for every row
        chamfer = [body_metrics.procrustes_chamfer_cm(vertices[i], gt_vertices[i], faces, rng, args.surface_samples)
                   for i in range(n)]
        return {"chamfer_cm": round(float(np.mean(chamfer)), 3),
                "pa_mpjpe_cm": round(float(np.mean(body_metrics.pa_mpjpe(joints, gt_joints))) * 100, 3)}

    def reposed(pred, crops, bones, phenotypes):
        root = np.stack([c.R for c in crops]) @ pred["root_R"]  # crop frame -> camera frame
        with torch.no_grad():
            out = fitting.pose_in_frame(body, root, np.zeros((n, 3)), bones, phenotypes)
        return out.vertices.double().numpy(), out.joints.double().numpy()

    rows = {}
    for name, box in boxes.items():
        for m in [margin] + [x for x in args.margins if x != margin]:
            if name == "detect_box" and m != margin:
                continue
            pixels, crops = crops_of(box, m)
            pred = fitting.regress(model, pixels, "cpu", flip_test=True)
            label = f"{name}, margin {m}"
            if m == margin:
                aligned = fitting.align_predictions(body, pred, crops)
                rows[label] = scores(aligned["vertices"], aligned["joints"])
                rows[label]["residual_px_median"] = round(float(np.median(aligned["residual_px"])), 3)
            else:
                rows[label] = scores(*reposed(pred, crops, pred["bones_R"], pred["phenotypes"]))
            print(json.dumps({label: rows[label]}), flush=True)
            if name == "gt_box" and m == margin:
                gt_bones, gt_pheno = np.asarray(g["human_bone_R"][:n]), np.asarray(g["human_phenotypes"][:n])
                swaps = {"regressed pose, GT phenotypes": (pred["bones_R"], gt_pheno),
                         "GT pose, regressed phenotypes": (gt_bones, pred["phenotypes"]),
                         "regressed pose, mean phenotypes": (pred["bones_R"],
                                                             np.repeat(gt_pheno.mean(0, keepdims=True), n, 0))}
                for swap, (bones, pheno) in swaps.items():
                    rows[f"gt_box, {swap}"] = scores(*reposed(pred, crops, bones, pheno))
                    print(json.dumps({f"gt_box, {swap}": rows[f"gt_box, {swap}"]}), flush=True)
    print(json.dumps({"bench": "human_ablations", "profile": args.profile, "frames": n, "rows": rows}))


if __name__ == "__main__":
    main()
