"""Stage `detect`: the human's and the object's 3D boxes in every image of one dataset split.

Runs the trained Detector (train_detector's model.pt) on the images of ``split`` (synthetic or
BEHAVE-read: any image size, the detector resizes and reads the intrinsics), with ``flip_test``
(the default) also on their mirror images, the two predictions merged
(boxes3d.average_with_mirror). With ``category_fusion`` > 0 it then reads the object's category
again from a full-resolution crop of each object box with train_category's head, fuses the
two distributions (hoi_pipeline/detection/category_refinement.py), and takes the object box's dims anew
as their expectation under the fused distribution (boxes3d.expected_dims of the detector's
per-category dims; the centre and rotation stay the detector's). Last it scores the boxes
against that split's GT boxes.

Store layout (data.zarr), N frames of the split, camera frame (OpenCV), metres:

    object/center (N, 3) float32    object box centre
    object/dims (N, 3) float32      side lengths along the box axes
    object/dims_per_class (N, 20, 3) float32   the side lengths the detector gives the box as each
                                    category (object/dims: their expectation under category_scores)
    object/R (N, 3, 3) float32      box frame -> camera (corner order: geometry/boxes.py)
    object/score (N,) float32       heatmap probability mass around the peak, in [0, 1]
    human/center, human/dims, human/R, human/score                  the same for the human
    human/flip_spread_deg (N,) float32   with flip_test: how far the human headings of the image
                                    and of its mirror lie apart, degrees (human.heading_fusion=spread)
    category (N,) int16             predicted object category (hoi_pipeline.data.categories)
    category_scores (N, 20) float32 softmax over the categories
    category_scores_detector (N, 20) float32   with category_fusion > 0: the detector's own softmax,
                                    before the fusion with train_category's head (read from a
                                    full-resolution crop of the object box: category_refinement)
    object/iou, human/iou (N,) float32           exact 3D IoU with the GT box
    object/center_err_cm, human/center_err_cm (N,) float32
    object/rot_err_deg, human/rot_err_deg (N,) float32   objects modulo their GT symmetry

The manifest summary holds the metrics of the split: {"object": {iou_mean, iou_ge_025,
iou_ge_050, center_err_cm_median, rot_err_deg_median, ...}, "human": {...},
"category_accuracy", ...}.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param
from stages._common import device_param, threads_param, upstream_group

VERSION = 3  # 2: human/flip_spread_deg; 3: object/dims_per_class, dims from the fused categories


@dataclass(frozen=True)
class Params:
    split: str = param("test", help="the dataset split whose images are detected (train | val | test)")
    flip_test: bool = param(True, help="also detect in the mirror image and merge the two predictions "
                            "(boxes3d.average_with_mirror; 2x cost): +0.015-0.02 object IoU for every detector "
                            "measured (docs/detection.md), and human/flip_spread_deg for human.heading_fusion=spread")
    category_fusion: float = param(0.0, omit_default=True, help="weight a of train_category's crop head in the fused "
                                   "categories, softmax(a log p_head + (1 - a) log p_detector), which also size the "
                                   "object box; 0: the detector's alone. Why: the detector reads a held object at its "
                                   "network size, a few cells wide; the profiles' 0.7 was chosen on the val split of "
                                   "the orbit cameras (category accuracy 0.682 -> 0.860; docs/detection.md)")
    batch_size: int = param(32, hashed=False, minimum=1, help="images per forward pass (and per task)")
    device: str = device_param()
    threads: int = threads_param()


def inputs_used(p: Params) -> tuple[str, ...]:
    """train_category is read only when its head is fused in."""
    return ("dataset", "train_detector", "train_category") if p.category_fusion > 0 else ("dataset", "train_detector")


def check(p: Params) -> None:
    """Param values a run would refuse, before any stage runs (Runner._check_params)."""
    from hoi_pipeline.data.schema import SPLITS

    if p.split not in SPLITS:
        raise ConfigError(f"detect.split: '{p.split}' is not one of {', '.join(SPLITS)}")
    if not 0.0 <= p.category_fusion <= 1.0:
        raise ConfigError(f"detect.category_fusion: {p.category_fusion} is not in [0, 1]")


BOX_FIELDS = {"center": ((3,), "m", "camera", "box centre"), "dims": ((3,), "m", "box", "box side lengths"),
              "R": ((3, 3), "1", "box->camera", "box rotation"),
              "score": ((), "1", "-", "heatmap probability around the peak")}
ERROR_UNITS = {"iou": "1", "center_err_cm": "cm", "rot_err_deg": "deg"}


def _frame_array(ctx, n: int, name: str, shape: tuple, dtype: str, units: str = "1", frame: str = "-", doc: str = ""):
    """One per-frame array of the artifact, (n,) + shape, chunks of 1,024 frames."""
    return ctx.array(name, (n,) + shape, dtype, chunks=(max(1, min(n, 1024)),) + shape,
                     attrs={"units": units, "frame": frame, "doc": doc})


def _prediction_arrays(ctx, n: int, flip_test: bool) -> dict:
    """The arrays the detector's predictions are written to, by name: boxes3d.predict's keys with
    "/" for "_"."""
    from hoi_pipeline.detection.boxes3d import N_CATEGORIES, WHO

    arrays = {}
    for who in WHO:
        for f, (shape, units, frame, doc) in BOX_FIELDS.items():
            arrays[f"{who}/{f}"] = _frame_array(ctx, n, f"{who}/{f}", shape, "float32", units, frame,
                                                doc if f == "score" else f"{who} {doc}")
    arrays["object/dims_per_class"] = _frame_array(ctx, n, "object/dims_per_class", (N_CATEGORIES, 3), "float32", "m",
                                                   "box", "object box side lengths as each category")
    arrays["category"] = _frame_array(ctx, n, "category", (), "int16", doc="predicted object category id")
    arrays["category_scores"] = _frame_array(ctx, n, "category_scores", (N_CATEGORIES,), "float32",
                                             doc="softmax over categories")
    if flip_test:
        arrays["human/flip_spread_deg"] = _frame_array(ctx, n, "human/flip_spread_deg", (), "float32", "deg", doc=(
            "angle between the human headings of the image and of its mirror image"))
    return arrays


def run(ctx, p: Params) -> dict:
    import hashlib
    import time

    import numpy as np

    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection import boxes3d, category_refinement

    check(p)
    ckpt_path = ctx.input_dir("train_detector") / "model.pt"
    ckpt = checkpoints.load_checkpoint(ckpt_path, "Detector")
    digest = hashlib.sha256(ckpt_path.read_bytes()).hexdigest()
    data = ctx.input("dataset")
    if p.split not in data or "image" not in data[p.split]:
        raise MissingInputError(f"detect: the dataset artifact has no split '{p.split}'")
    g = data[p.split]
    n = g["image"].shape[0]
    size = tuple(ckpt["config"]["input_size"])
    items = [boxes3d.resize_images(np.asarray(g["image"][s:s + p.batch_size]), np.asarray(g["K"][s:s + p.batch_size]),
                                   size) for s in range(0, n, p.batch_size)]
    arrays = _prediction_arrays(ctx, n, p.flip_test)

    def write(start: int, results: list[dict]) -> None:
        for k, res in enumerate(results):
            s = (start + k) * p.batch_size
            for name, array in arrays.items():
                array[s:s + len(res["category"])] = res[name.replace("/", "_")]

    fn = functools.partial(boxes3d.detect_batch, digest, ckpt, p.device, p.threads, p.flip_test)
    t0 = time.perf_counter()
    ctx.map(fn, items, chunk_size=1, write=write, desc=f"detect {p.split}")
    seconds = time.perf_counter() - t0

    pred = {f"{who}_{f}": np.asarray(arrays[f"{who}/{f}"][:]) for who in boxes3d.WHO for f in ("center", "dims", "R")}
    if p.category_fusion > 0:
        head = checkpoints.load_checkpoint(ctx.input_dir("train_category") / "model.pt", "CategoryHead")
        own = np.asarray(arrays["category_scores"][:])
        _frame_array(ctx, n, "category_scores_detector", (boxes3d.N_CATEGORIES,), "float32",
                     doc="the detector's softmax over categories, before the fusion with the crop head")[:] = own
        # the crops are cut around the detector's own dims; only the box's size follows the fusion
        log_p = category_refinement.crop_head_log_probs(head, g, pred["object_center"], pred["object_dims"],
                                                        pred["object_R"])
        fused = category_refinement.refine(own, log_p, arrays["object/dims_per_class"][:], p.category_fusion)
        arrays["category_scores"][:], arrays["category"][:] = fused["category_scores"], fused["category"]
        arrays["object/dims"][:] = fused["dims"]
        pred["object_dims"] = np.asarray(arrays["object/dims"][:])
    pred["category"] = np.asarray(arrays["category"][:])
    ctx.output().attrs.update({"split": p.split, "input_size": list(size)})
    summary = {"split": p.split, "seconds": round(seconds, 2), "images_per_s": round(n / seconds, 1) if seconds > 0 and n else None}
    if "object_box_center" not in g:  # photos: nothing to score the boxes against
        return {**summary, "ground_truth": False}
    gt = {f"{who}_{f}": np.asarray(g[f"{who}_box_{f}"][:]) for who in boxes3d.WHO for f in ("center", "dims", "R")}
    gt["category"] = np.asarray(g["category"][:])
    scores, per_frame = boxes3d.evaluate(pred, gt)
    for name, values in per_frame.items():
        who, metric = name.split("_", 1)
        _frame_array(ctx, n, f"{who}/{metric}", (), "float32", ERROR_UNITS[metric],
                     doc=f"{who} {metric} against GT")[:] = values
    return {"split": p.split, **scores, "seconds": summary["seconds"], "images_per_s": summary["images_per_s"]}


def inspect_png(folder: Path, sample: int, png: Path, p: Params, split: str | None = None) -> None:
    """The image with the predicted (solid colours) and GT (green / yellow) boxes projected, beside
    a top view of the same boxes (paper Fig. 3)."""
    import numpy as np
    import zarr

    from hoi_pipeline.viz import drawing
    from hoi_pipeline.data.categories import CATEGORY_NAMES
    from hoi_pipeline.geometry.boxes import box_corners

    out = zarr.open_group(str(folder / "data.zarr"), mode="r")
    split = out.attrs.get("split", p.split)
    n = out["category"].shape[0]
    if not 0 <= sample < n:
        raise ConfigError(f"--sample {sample}: detect ran on split '{split}', which has {n} frames")
    g = upstream_group(folder, "dataset")[split]
    image = np.asarray(g["image"][sample])
    K = np.asarray(g["K"][sample], np.float64)
    pic, boxes = image, []
    gt_colour = {"human": drawing.GREEN, "object": drawing.YELLOW}
    pred_colour = {"human": drawing.BLUE, "object": drawing.RED}
    for who in ("human", "object"):
        gt = box_corners(*(np.asarray(g[f"{who}_box_{k}"][sample], np.float64) for k in ("center", "dims", "R")))
        pr = box_corners(*(np.asarray(out[f"{who}/{k}"][sample], np.float64) for k in ("center", "dims", "R")))
        pic = drawing.draw_box(pic, gt, K, gt_colour[who])
        pic = drawing.draw_box(pic, pr, K, pred_colour[who], thickness=2)
        boxes += [(gt, gt_colour[who]), (pr, pred_colour[who])]
    cat_p, cat_g = int(out["category"][sample]), int(g["category"][sample])
    title = f"{CATEGORY_NAMES[cat_p]}" + ("" if cat_p == cat_g else f" (GT {CATEGORY_NAMES[cat_g]})")
    if "object/iou" in out:
        title += f"  IoU obj {float(out['object/iou'][sample]):.2f} hum {float(out['human/iou'][sample]):.2f}"
    top = drawing.top_view(boxes, size=image.shape[0])
    drawing.save_png(png, drawing.side_by_side([drawing.label(pic, title), top]))
