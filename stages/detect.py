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

VERSION = 3  # 2: human/flip_spread_deg; 3: object/dims_per_class, dims from the fused categories


@dataclass(frozen=True)
class Params:
    split: str = "test"
    flip_test: bool = param(True, help="average the predictions of the image and of its mirror image, mirrored back (2x cost)")
    category_fusion: float = param(0.0, omit_default=True, help="weight a of train_category's crop head in the fused "
                                   "categories, softmax(a log p_head + (1 - a) log p_detector); 0: the detector's alone")
    batch_size: int = param(32, hashed=False, minimum=1, help="images per forward pass (and per task)")
    device: str = param("auto", hashed=False, help="auto (GPU if present) | cpu | cuda[:i]")
    threads: int = param(0, hashed=False, help="torch CPU threads (0 = torch's default)")


def _detect_batch(digest: str, ckpt: dict, device: str, threads: int, flip_test: bool, item) -> dict:
    """One batch of network-size images (uint8 (B, h, w, 3), K_net (B, 3, 3)) -> predictions."""
    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection import boxes3d
    from hoi_pipeline.detection.network import Detector

    images, K_net = item
    model = checkpoints.worker_module(digest, ckpt, Detector, device, threads)
    return boxes3d.predict(model, images, K_net, batch_size=len(images), device=checkpoints.pick_device(device),
                             flip_test=flip_test)


def inputs_used(p: Params) -> tuple[str, ...]:
    """train_category is read only when its head is fused in."""
    return ("dataset", "train_detector", "train_category") if p.category_fusion > 0 else ("dataset", "train_detector")


def crop_head_log_probs(ckpt: dict, group, centre, dims, R, chunk: int = 256):
    """train_category's head on crops of the boxes (centre, dims (N, 3) m, R (N, 3, 3), camera
    frame) in the full-resolution images of a dataset split ``group``: (N, C) float32 log-probabilities."""
    import numpy as np

    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection.category_head import CategoryHead, log_probs
    from hoi_pipeline.detection.object_crops import crop_images, crop_squares

    model = checkpoints.build(ckpt, CategoryHead).eval()
    n = len(centre)
    out = np.empty((n, ckpt["config"]["n_categories"]), np.float32)
    for s in range(0, n, chunk):
        e = min(n, s + chunk)
        squares = crop_squares(centre[s:e], dims[s:e], R[s:e], np.asarray(group["K"][s:e], np.float64),
                               model.context)
        out[s:e] = log_probs(model, crop_images(group["image"][s:e], squares, model.crop_size)).numpy()
    return out


def check(p: Params) -> None:
    """Param values a run would refuse, before any stage runs (Runner._check_params)."""
    from hoi_pipeline.data.schema import SPLITS

    if p.split not in SPLITS:
        raise ConfigError(f"detect.split: '{p.split}' is not one of {', '.join(SPLITS)}")
    if not 0.0 <= p.category_fusion <= 1.0:
        raise ConfigError(f"detect.category_fusion: {p.category_fusion} is not in [0, 1]")


def run(ctx, p: Params) -> dict:
    import hashlib
    import time

    import numpy as np

    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection import boxes3d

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

    items = []
    for s in range(0, n, p.batch_size):
        e = min(n, s + p.batch_size)
        items.append(boxes3d.resize_images(np.asarray(g["image"][s:e]), np.asarray(g["K"][s:e]), size))

    arrays = {}

    def arr(name, shape, dtype, **attrs):
        arrays[name] = ctx.array(name, (n,) + shape, dtype, chunks=(max(1, min(n, 1024)),) + shape, attrs=attrs)

    for who in boxes3d.WHO:
        arr(f"{who}/center", (3,), "float32", units="m", frame="camera", doc=f"{who} box centre")
        arr(f"{who}/dims", (3,), "float32", units="m", frame="box", doc=f"{who} box side lengths")
        arr(f"{who}/R", (3, 3), "float32", units="1", frame="box->camera", doc=f"{who} box rotation")
        arr(f"{who}/score", (), "float32", units="1", frame="-", doc="heatmap probability around the peak")
    arr("object/dims_per_class", (boxes3d.N_CATEGORIES, 3), "float32", units="m", frame="box",
        doc="object box side lengths as each category")
    arr("category", (), "int16", units="1", frame="-", doc="predicted object category id")
    arr("category_scores", (boxes3d.N_CATEGORIES,), "float32", units="1", frame="-", doc="softmax over categories")
    if p.flip_test:
        arr("human/flip_spread_deg", (), "float32", units="deg", frame="-",
            doc="angle between the human headings of the image and of its mirror image")

    def write(start: int, results: list[dict]) -> None:
        for k, res in enumerate(results):
            s = (start + k) * p.batch_size
            e = s + len(res["category"])
            for who in boxes3d.WHO:
                for f in ("center", "dims", "R", "score"):
                    arrays[f"{who}/{f}"][s:e] = res[f"{who}_{f}"]
            arrays["object/dims_per_class"][s:e] = res["object_dims_per_class"]
            arrays["category"][s:e] = res["category"]
            arrays["category_scores"][s:e] = res["category_scores"]
            if p.flip_test:
                arrays["human/flip_spread_deg"][s:e] = res["human_flip_spread_deg"]

    fn = functools.partial(_detect_batch, digest, ckpt, p.device, p.threads, p.flip_test)
    t0 = time.perf_counter()
    ctx.map(fn, items, chunk_size=1, write=write, desc=f"detect {p.split}")
    seconds = time.perf_counter() - t0

    pred = {f"{who}_{f}": np.asarray(arrays[f"{who}/{f}"][:]) for who in boxes3d.WHO for f in ("center", "dims", "R")}
    if p.category_fusion > 0:
        from hoi_pipeline.detection.category_refinement import fuse

        head = checkpoints.load_checkpoint(ctx.input_dir("train_category") / "model.pt", "CategoryHead")
        own = np.asarray(arrays["category_scores"][:])
        arr("category_scores_detector", (boxes3d.N_CATEGORIES,), "float32", units="1", frame="-",
            doc="the detector's softmax over categories, before the fusion with the crop head")
        arrays["category_scores_detector"][:] = own
        fused = fuse(own, crop_head_log_probs(head, g, pred["object_center"], pred["object_dims"], pred["object_R"]),
                     p.category_fusion)
        arrays["category_scores"][:] = fused
        arrays["category"][:] = fused.argmax(1).astype(np.int16)
        # the crops above were cut around the detector's own dims; only the box's size follows the fusion
        arrays["object/dims"][:] = boxes3d.expected_dims(np.asarray(arrays["object/dims_per_class"][:], np.float64), fused)
        pred["object_dims"] = np.asarray(arrays["object/dims"][:])
    pred["category"] = np.asarray(arrays["category"][:])
    gt = {f"{who}_{f}": np.asarray(g[f"{who}_box_{f}"][:]) for who in boxes3d.WHO for f in ("center", "dims", "R")}
    gt["category"] = np.asarray(g["category"][:])
    summary, per_frame = boxes3d.evaluate(pred, gt)
    for name, values in per_frame.items():
        who, metric = name.split("_", 1)
        units = {"iou": "1", "center_err_cm": "cm", "rot_err_deg": "deg"}[metric]
        arr(f"{who}/{metric}", (), "float32", units=units, frame="-", doc=f"{who} {metric} against GT")
        arrays[f"{who}/{metric}"][:] = values
    ctx.output().attrs.update({"split": p.split, "input_size": list(size)})
    return {"split": p.split, **summary, "seconds": round(seconds, 2),
            "images_per_s": round(n / seconds, 1) if seconds > 0 and n else None}


def _dataset_group(folder: Path):
    """The dataset artifact detect was run on, found through its manifest's inputs."""
    import zarr

    from hoi_pipeline.engine.store import upstream_dir

    path = upstream_dir(folder, "dataset") / "data.zarr"
    if not path.exists():
        raise MissingInputError(f"detect inspect: the dataset artifact it ran on is gone ({path}); "
                                "rerun `hoi run dataset` with the same settings")
    return zarr.open_group(str(path), mode="r")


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
    g = _dataset_group(folder)[split]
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
