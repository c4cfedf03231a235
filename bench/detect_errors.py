"""Benchmark: where detect's boxes lose 3D IoU, and how much a scale error alone costs. One run.

Brings the profile's dataset and detect up to date through the Runner (``--profile small``
reuses what `hoi run --profile small` made; the default, demo, installs the shipped detector,
synthesises its 100 test frames and has no training split for table 3), then reports, on the
test split, mean 3D IoU of the human and object boxes in three tables:

1. parts: detect's boxes with one part replaced by the GT's - the depth (kept on detect's ray),
   the ray (keeping detect's depth), the whole centre, the dims, the rotation, centre and dims.
   Dims and rotation are swapped as stored; a symmetric object's box may be described by
   another of its symmetry turns (dims permuted with it), which this ignores. "size": detect's
   dims scaled so that their geometric mean is the GT's times detect's depth ratio z / z_gt,
   i.e. the box's apparent size in the image made exact at detect's depth (its proportions
   kept; unaffected by the axis order).
2. scale: the GT boxes scaled about the camera centre (centre and dims times s), which is what
   a pure scale error of the whole scene does: the image stays the same. For s = 1.01 ... 1.05,
   and for s = detect's own depth ratio z / z_gt of each frame and class. Then the object's depth
   split into the scene's scale and the object's depth relative to the human: detect's object box
   on its own ray at detect's human depth times the GT object / human depth ratio (a perfect
   relative depth), and at the GT human depth times detect's ratio (a perfect scale).
3. stature prior: a scene scaled about the camera renders the same image, so depth rests on
   metric sizes the detector has learnt. The reference here is an observer that reads everything
   but the body's stature and takes the training split's median of L (the summed length of the
   body's rigid bones - pelvis-head chain, legs, arms - the same in every pose): its scale error
   log(median L_train / L), applied to the GT boxes of both classes and to detect's depths (GT
   depth times that scale, detect's ray, dims and rotation kept).

Run: python bench/detect_errors.py --profile small [--set train_detector.weights=models/train_detector.pt ...]
(``--set`` as in `hoi run`: shipped weights instead of training, for a fresh cache)
The last stdout line is the summary as JSON.
"""

import json

import numpy as np

from _profile import artifact_folders, first_n, profile_parser

from hoi_pipeline.human.anny_body import MAIN_BONES
from hoi_pipeline.detection.boxes3d import WHO

# Pairs of joints (MAIN_BONES heads) joined by one rigid bone chain: the spine to the head, the
# legs, the arms. The forearm twist bone lowerarm02 lies on the rigid forearm, so elbow-wrist is
# one length.
RIGID_BONES = (("spine05", "spine03"), ("spine03", "spine01"), ("spine01", "neck01"), ("neck01", "head"),
               *((f"upperleg01.{s}", f"lowerleg01.{s}") for s in "LR"), *((f"lowerleg01.{s}", f"foot.{s}") for s in "LR"),
               *((f"upperarm01.{s}", f"lowerarm01.{s}") for s in "LR"), *((f"lowerarm01.{s}", f"wrist.{s}") for s in "LR"))


def body_length(joints: np.ndarray) -> np.ndarray:
    """(N,) metres: summed lengths of the rigid bones, from (N, J, 3) MAIN_BONES heads; the same
    in every pose, and times s when the body is scaled by s."""
    index = {name: i for i, name in enumerate(MAIN_BONES)}
    return sum(np.linalg.norm(joints[:, index[a]] - joints[:, index[b]], axis=1) for a, b in RIGID_BONES)


def gt_boxes(g, n: int) -> dict:
    return {w: tuple(np.asarray(g[f"{w}_box_{k}"][:n], np.float64) for k in ("center", "dims", "R")) for w in WHO}


def mean_iou(gt: tuple, pred: tuple) -> float:
    from hoi_pipeline.geometry.boxes import Box, box_iou_3d

    return float(np.mean([box_iou_3d(Box(*(x[i] for x in gt)), Box(*(x[i] for x in pred))) for i in range(len(gt[0]))]))


def parts_table(gt: dict, det: dict) -> dict:
    """Mean IoU per class of detect's boxes with one part swapped for the GT's."""
    table = {}
    for w in WHO:
        (c_gt, d_gt, R_gt), (c, d, R) = gt[w], det[w]
        ray_gt = c_gt / c_gt[:, 2:3]
        size = np.exp(np.log(d_gt).mean(1) - np.log(d).mean(1)) * c[:, 2] / c_gt[:, 2]
        variants = {
            "none": (c, d, R), "depth": at_depth((c, d, R), c_gt[:, 2]), "ray": (ray_gt * c[:, 2:3], d, R),
            "centre": (c_gt, d, R), "dims": (c, d_gt, R), "size": (c, d * size[:, None], R), "rotation": (c, d, R_gt),
            "centre+dims": (c_gt, d_gt, R),
        }
        table[w] = {k: round(mean_iou(gt[w], v), 3) for k, v in variants.items()}
    return table


def at_depth(box: tuple, z: np.ndarray) -> tuple:
    """The boxes moved along their own rays (from the camera centre) to depth z (N,), metres."""
    c, d, R = box
    return c / c[:, 2:3] * z[:, None], d, R


def scaled(box: tuple, s: np.ndarray) -> tuple:
    """The boxes (centre (N, 3), dims (N, 3), R) scaled by s (N,) about the camera centre."""
    c, d, R = box
    return c * s[:, None], d * s[:, None], R


def scale_table(gt: dict, det: dict) -> dict:
    n = len(gt["human"][0])
    table = {f"x{s:.2f}": {w: round(mean_iou(gt[w], scaled(gt[w], np.full(n, s))), 3) for w in WHO}
             for s in (1.01, 1.02, 1.03, 1.05)}
    ratio = {w: det[w][0][:, 2] / gt[w][0][:, 2] for w in WHO}
    table["detect_depth_ratio"] = {w: round(mean_iou(gt[w], scaled(gt[w], ratio[w])), 3) for w in WHO}
    table["detect_depth_err_pct_median"] = {w: round(100 * float(np.median(np.abs(ratio[w] - 1))), 2) for w in WHO}
    table["detect_object_over_human_depth_err_pct_median"] = round(
        100 * float(np.median(np.abs(ratio["object"] / ratio["human"] - 1))), 2)
    z_object, z_human = det["object"][0][:, 2], det["human"][0][:, 2]
    gt_rel = gt["object"][0][:, 2] / gt["human"][0][:, 2]
    for name, z in (("object_at_gt_relative_depth", z_human * gt_rel),
                    ("object_at_gt_scale", gt["human"][0][:, 2] * z_object / z_human)):
        table[name] = round(mean_iou(gt["object"], at_depth(det["object"], z)), 3)
    return table


def stature_prior_row(data, gt: dict, det: dict, n: int) -> dict:
    train_L = body_length(np.asarray(data["train"]["human_joints"][:], np.float64))
    test_L = body_length(np.asarray(data["test"]["human_joints"][:n], np.float64))
    return _scale_row(gt, det, np.log(np.median(train_L) / test_L))


def _scale_row(gt: dict, det: dict, log_err: np.ndarray) -> dict:
    """The IoU of the GT boxes scaled by exp(log_err), and of detect's boxes with their depth
    replaced by the GT depth times that scale (detect's ray, dims and rotation kept)."""
    s = np.exp(log_err)
    row = {"scale_err_pct_median": round(100 * float(np.median(np.abs(s - 1))), 2)}
    for w in WHO:
        row[f"{w}_iou"] = round(mean_iou(gt[w], scaled(gt[w], s)), 3)
        row[f"detect_{w}_iou"] = round(mean_iou(gt[w], at_depth(det[w], gt[w][0][:, 2] * s)), 3)
    return row


def main() -> None:
    ap = profile_parser(__doc__, frames=0)
    args = ap.parse_args()

    import zarr

    folders = artifact_folders(args.profile, ["dataset", "detect"], args.sets)
    data = zarr.open_group(str(folders["dataset"] / "data.zarr"), mode="r")
    det_store = zarr.open_group(str(folders["detect"] / "data.zarr"), mode="r")
    n = first_n(args.frames, data["test"]["category"].shape[0])
    gt = gt_boxes(data["test"], n)
    det = {w: tuple(np.asarray(det_store[f"{w}/{k}"][:n], np.float64) for k in ("center", "dims", "R")) for w in WHO}

    summary = {"bench": "detect_errors", "profile": args.profile, "frames": n,
               "detect": folders["detect"].name, "parts": parts_table(gt, det), "scale": scale_table(gt, det)}
    # The demo profile synthesises no training frames, so there is no prior to take.
    has_train = data["train"]["human_joints"].shape[0] > 0
    summary["stature_prior"] = stature_prior_row(data, gt, det, n) if has_train else "no training split"
    for key in ("parts", "scale", "stature_prior"):
        print(key, json.dumps(summary[key]))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
