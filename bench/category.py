"""Benchmark: the object's category from the detector, from train_category's crop head, and
fused (detect.category_fusion), and the object box IoU when the box is sized by each fused
distribution (as detect does), on one split of a profile (``--split``, default test, the split
`make bench` finds in the demo profile; choose the weight on val, report it on test). One run, no
training beyond what the profile's stages need.

Brings the profile's dataset, detect (with ``category_fusion=0``: the detector's own categories)
and train_category up to date through the Runner, runs the head on crops of detect's object boxes
in the full-resolution images, and reports the category accuracy of the detector, of the head
alone, of the head on crops of the GT boxes (what a perfect box would let it read), and of the
fusion for each weight of ``--weights``, overall and per category, with the seconds the head takes;
and for each weight the object boxes' mean 3D IoU and median dims error with detect's dims taken
anew under the fused distribution (boxes3d.expected_dims of ``object/dims_per_class``).

Run: python bench/category.py --profile small [--split val] [--weights 0,0.25,0.5,0.7,1]
     [--set train_detector.weights=models/train_detector.pt ...]
(``--set`` as in `hoi run`; the last stdout line is the summary as JSON)
"""

import json
import time

import numpy as np

from _profile import artifact_folders, first_n, profile_parser


def main() -> None:
    ap = profile_parser(__doc__, frames=0)
    ap.add_argument("--split", default="test")
    ap.add_argument("--weights", default="0.25,0.4,0.5,0.6,0.7,0.75,0.9", help="fusion weights of the head to score")
    args = ap.parse_args()
    weights = [float(x) for x in args.weights.split(",") if x]

    import zarr

    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection import boxes3d
    from hoi_pipeline.detection.category_refinement import crop_head_log_probs, fuse
    from hoi_pipeline.data.categories import CATEGORY_NAMES

    sets = [*args.sets, f"detect.split={args.split}", "detect.category_fusion=0"]
    folders = artifact_folders(args.profile, ["dataset", "detect", "train_category"], sets)
    det = zarr.open_group(str(folders["detect"] / "data.zarr"), mode="r")
    g = zarr.open_group(str(folders["dataset"] / "data.zarr"), mode="r")[args.split]
    head = checkpoints.load_checkpoint(folders["train_category"] / "model.pt", "CategoryHead")
    n = first_n(args.frames, g["image"].shape[0])
    if n == 0:
        raise SystemExit(f"bench/category.py: split '{args.split}' of profile '{args.profile}' has no frames")
    truth = np.asarray(g["category"][:n])
    detector = np.asarray(det["category_scores"][:n], np.float64)

    def boxes(prefix):
        return [np.asarray(prefix[k][:n], np.float64) for k in ("center", "dims", "R")]

    t0 = time.perf_counter()
    on_detect = crop_head_log_probs(head, g, *boxes(det["object"]))
    seconds = time.perf_counter() - t0
    gt_boxes = [np.asarray(g[f"object_box_{k}"][:n], np.float64) for k in ("center", "dims", "R")]
    on_gt = crop_head_log_probs(head, g, *gt_boxes)

    def acc(scores):
        return round(float((np.asarray(scores).argmax(1) == truth).mean()), 4)

    fused = {f"{w:g}": fuse(detector, on_detect, w) for w in weights}
    pred = {f"{who}_{k}": np.asarray(det[f"{who}/{k}"][:n]) for who in boxes3d.WHO for k in ("center", "dims", "R")}
    gt = {f"{who}_{k}": np.asarray(g[f"{who}_box_{k}"][:n]) for who in boxes3d.WHO for k in ("center", "dims", "R")}
    gt["category"] = truth
    per_class = np.asarray(det["object/dims_per_class"][:n], np.float64)

    def box_metrics(scores, dims):
        got = boxes3d.evaluate({**pred, "object_dims": dims, "category": scores.argmax(1)}, gt)[0]["object"]
        return {"iou_mean": round(got["iou_mean"], 4), "dims_err_pct_median": round(got["dims_err_pct_median"], 2)}

    def sized_by(scores):
        """detect's object boxes sized by a fused distribution, as detect sizes them."""
        return box_metrics(scores, boxes3d.expected_dims(per_class, scores).astype(np.float32))

    per_category = {}
    for c in np.unique(truth):
        m = truth == c
        per_category[CATEGORY_NAMES[c]] = {"n": int(m.sum()), "detector": round(float((detector[m].argmax(1) == c).mean()), 3),
                                           **{w: round(float((f[m].argmax(1) == c).mean()), 3) for w, f in fused.items()}}
    summary = {"bench": "category", "profile": args.profile, "split": args.split, "frames": n,
               "accuracy": {"detector": acc(detector), "head": acc(on_detect), "head_on_gt_boxes": acc(on_gt),
                            "fused": {w: acc(f) for w, f in fused.items()}},
               "object_box": {"detector": box_metrics(detector, pred["object_dims"]),
                              "fused": {w: sized_by(f) for w, f in fused.items()}},
               "per_category": per_category, "head_seconds": round(seconds, 2),
               "head_images_per_s": round(n / seconds, 1) if seconds > 0 else None,
               "head": {"config": head["config"], "best_epoch": head["history"]["best_epoch"],
                        "val_accuracy_gt_crops": head["history"]["best_val"]}}
    for name, v in summary["accuracy"].items():
        print(f"{name:18s} {v}")
    print(f"{'object box':18s} {summary['object_box']}")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
