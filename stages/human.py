"""Stage `human`: regress the body in every image of one split and align it into the real camera.

Per image (hoi_pipeline/human/fitting.py): the person crop (a perspective crop around the human
3D box's projection, or the person mask's bounding box, as the regressor was trained; with
``crop_source=detect`` around detect's human box, so the body comes from the image alone), the
HumanRegressor (train_human's model.pt) -> Anny parameters in the crop camera and a weak-
perspective camera (with ``flip_test``, the default, averaged with the regression of the
mirrored crop, mirrored back); Anny poses the body; the closed form places it in the image camera
(PARE / SPIN / CLIFF, turned by the crop's rotation); Adam over R (6D) and t then makes its
projection with the real K reproduce the regressor's own (weak-perspective) projection of the
joints, keypoints and every 20th vertex (the paper's alignment, Sec. 3.2). No keypoint head:
nothing else refines it. With ``heading_fusion=spread`` each aligned body then turns about the
vertical through its box centre to the circular mean of its heading and that of detect's human box
(a second estimate of where the person faces, from another network; fitting.turn_to_box_heading),
weighted per frame by how far each network's heading moves between the image and its mirror (the
flip tests of both stages; fitting.spread_weights). Metrics against the split's GT when it has
Anny GT (synthetic data; hoi_pipeline/evaluation/body_metrics.py).

Store layout (data.zarr), N frames of the split, camera frame (OpenCV), metres:

    root_R (N, 3, 3) float32        Anny root rotation, body -> camera (after alignment)
    root_t (N, 3) float32           root (pelvis centre) position
    bone_R (N, 21, 3, 3) float32    local-ref rotations of MAIN_BONES (as regressed)
    phenotypes (N, 6) float32       Anny phenotypes in [0, 1]
    cam (N, 3) float32              the regressor's weak-perspective crop camera (s, tx, ty)
    crop_K (N, 3, 3), crop_R (N, 3, 3) float32   the crop's intrinsics (crop pixels, side in attrs)
                                    and rotation crop camera -> image camera
    vertices (N, 13718, 3) float16  aligned body mesh
    faces (F, 3) int32              the Anny body's faces, the topology of vertices (a BEHAVE-read
                                    dataset's body/faces are SMPL's)
    joints (N, 21, 3) float32       heads of MAIN_BONES
    keypoints3d (N, 23, 3) float32, keypoints2d (N, 23, 2) float32 px: COCO-17 + 6 foot keypoints
    residual_px (N,) float32        mean pixel distance left between the aligned projection and the
                                    regressor's own projection
    init_R (N, 3, 3), init_t (N, 3) float32     the closed-form placement the alignment started from
    flip_spread_deg (N,) float32    with flip_test: angle between the facing directions regressed from
                                    the crop and from its mirror, degrees
    heading_turn_deg (N,) float32   the turn toward detect's heading (with heading_fusion=spread;
                                    residual_px is the alignment's, before it)
    heading_weight (N,) float32     the weight of detect's heading in that turn
    metrics/<name> (N,) float32     per-frame metrics (when the split has Anny GT), see summary

The manifest summary: split, n, and (Anny GT only) mpjpe_cm (root-aligned, 21 main joints),
pa_mpjpe_cm, pve_cm (per-vertex error of the aligned body in the camera frame),
pve_root_cm (pelvis-aligned), chamfer_cm (+ chamfer_cm_std; BEHAVE protocol: similarity
Procrustes, 10,000 area-uniform samples per mesh), residual_px_median, translation_cm_median,
root_angle_deg_median, and the same errors of the closed-form placement (closed_form: {...}).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param
from stages._common import upstream_group

VERSION = 3  # 2: flip_spread_deg, heading_weight; 3: faces
CROP_SOURCES = ("trained", "box", "mask", "detect")
HEADING_FUSIONS = ("none", "spread")


@dataclass(frozen=True)
class Params:
    split: str = param("test", help="the dataset split whose images are reconstructed (train | val | test)")
    seed: int = param(0, help="seeds the Chamfer surface samples (frame i draws from [seed, i])")
    crop_source: str = param("trained", help="where the regressor's crop is placed: trained (as the regressor was "
                             "trained: its checkpoint's crop source) | box (the dataset's human box, the usual protocol "
                             "for evaluating body regressors) | mask (the person mask's bounding box) | detect "
                             "(detect's human box: from the image alone, the demo's, so that no GT enters at inference)")
    flip_test: bool = param(True, help="average the regression of the crop and of its mirror image (mirrored back)")
    heading_fusion: str = param("none", omit_default=True,
                                help="none (the regressor's heading) | spread: turn each aligned body toward "
                                "detect's human-box heading, weighted per frame by the flip-test spreads of detect's "
                                "box and of the regressor (heading_sigmas; needs flip_test here and in detect); the "
                                "method profile's, chosen on the val split: median heading error 8.5 -> 5.0 degrees, "
                                "object centre 14.3 -> 13.5 cm (docs/human.md)")
    heading_sigmas: tuple[float, ...] = param((1.0, 1.0, 4.0, 2.0), omit_default=True,
                                              help="heading_fusion=spread: sigma = a + b x flip spread (deg), "
                                              "(a, b) of detect's human box, then (a, b) of the regressor; chosen on "
                                              "the val split, where the gain is flat around them (docs/human.md)")
    align_steps: int = param(60, help="Adam steps of the alignment (converged by 30-60 from the closed form)")
    align_lr: float = param(0.01, help="the alignment's Adam learning rate, cosine down to 1e-5 (docs/human.md)")
    align_vertex_stride: int = param(20, help="every k-th vertex joins joints and keypoints as 2D targets")
    chamfer_samples: int = param(10_000, help="surface samples per mesh for the Chamfer metric (the BEHAVE protocol's)")
    batch_size: int = param(16, hashed=False, minimum=1, help="images per forward pass (and per task)")
    device: str = param("auto", hashed=False, help="auto (GPU if present) | cpu | cuda[:i]")
    threads: int = param(1, hashed=False, help="torch CPU threads per worker (0 = torch's default); small "
                         "tensors: 1 is fastest, use --scheduler processes for more cores")


def reconstruct_batch(digest: str, ckpt: dict, device: str, threads: int, align: dict, flip_test: bool, item) -> dict:
    """One batch: (crops uint8 (B, S, S, 3), list of B fitting.Crop) -> numpy results."""
    from hoi_pipeline import checkpoints
    from hoi_pipeline.human import fitting
    from hoi_pipeline.human.anny_body import get_body
    from hoi_pipeline.human.regressor import HumanRegressor

    crops_u8, crops = item
    dev = checkpoints.pick_device(device)
    model = checkpoints.worker_module(digest, ckpt, HumanRegressor, device, threads)
    pred = fitting.regress(model, crops_u8, dev, flip_test=flip_test)
    out = fitting.align_predictions(get_body(dev), pred, crops, fitting.AlignConfig(**align))
    out.update({"bone_R": pred["bones_R"], "phenotypes": pred["phenotypes"], "cam": pred["cam"]})
    if flip_test:
        out["flip_spread_deg"] = pred["flip_spread_deg"]
    return out


def params_unused(p: Params) -> tuple[str, ...]:
    """The sigmas are read by the spread fusion only."""
    return () if p.heading_fusion == "spread" else ("heading_sigmas",)


def inputs_used(p: Params) -> tuple[str, ...]:
    """detect is read only for crop_source=detect or the heading fusion: otherwise a new detector
    leaves human fresh."""
    reads_detect = p.crop_source == "detect" or p.heading_fusion == "spread"
    return ("dataset", "train_human", "detect") if reads_detect else ("dataset", "train_human")


def _detect_boxes(ctx, split: str, n: int):
    """detect's artifact, checked to hold the human boxes of the same split."""
    detect = ctx.input("detect")
    got = detect.attrs.get("split")
    if got != split or "human/center" not in detect or detect["human/center"].shape[0] != n:
        raise MissingInputError(f"human: crop_source=detect and heading_fusion=spread read detect's human boxes, "
                                f"of split '{split}' ({n} frames), but detect ran on split '{got}'; set "
                                f"detect.split={split} as well")
    return detect


def check(p: Params) -> None:
    """Param values a run would refuse, before any stage runs (Runner._check_params)."""
    from hoi_pipeline.human import fitting
    from hoi_pipeline.data.schema import SPLITS

    if p.split not in SPLITS:
        raise ConfigError(f"human.split: '{p.split}' is not one of {', '.join(SPLITS)}")
    if p.align_steps < 0 or p.align_vertex_stride < 1 or p.chamfer_samples < 1:
        raise ConfigError("human: align_steps >= 0, align_vertex_stride >= 1, chamfer_samples >= 1")
    if p.crop_source not in CROP_SOURCES:
        raise ConfigError(f"human.crop_source: '{p.crop_source}' is not one of {', '.join(CROP_SOURCES)}")
    if p.heading_fusion not in HEADING_FUSIONS:
        raise ConfigError(f"human.heading_fusion: '{p.heading_fusion}' is not one of {', '.join(HEADING_FUSIONS)}")
    if p.heading_fusion == "spread":
        if not p.flip_test:
            raise ConfigError("human.heading_fusion=spread reads the regressor's flip-test spread: set human.flip_test=true")
        if len(p.heading_sigmas) != 4:
            raise ConfigError(f"human.heading_sigmas: need 4 numbers (a, b of detect's box, a, b of the regressor), "
                              f"got {list(p.heading_sigmas)}")
        try:
            fitting.spread_weights(0.0, 0.0, p.heading_sigmas)
        except ValueError as e:
            raise ConfigError(f"human.heading_sigmas: {e}") from None


def _output_arrays(ctx, n: int, size: int, p: Params) -> dict:
    """The per-frame arrays of the store layout (module docstring) that ``p`` writes."""
    from hoi_pipeline.evaluation.body_metrics import ANNY_VERTICES

    arrays = {}

    def arr(name, shape, dtype, chunk=256, **attrs):
        arrays[name] = ctx.array(name, (n,) + shape, dtype, chunks=(max(1, min(n, chunk)),) + shape, attrs=attrs)

    arr("root_R", (3, 3), "float32", units="1", frame="body->camera", doc="Anny root rotation after alignment")
    arr("root_t", (3,), "float32", units="m", frame="camera", doc="Anny root (pelvis centre) after alignment")
    arr("bone_R", (21, 3, 3), "float32", units="1", frame="local", doc="local-ref rotations of MAIN_BONES")
    arr("phenotypes", (6,), "float32", units="1", frame="-", doc="Anny phenotypes")
    arr("cam", (3,), "float32", units="1, m, m", frame="crop", doc="weak-perspective crop camera (s, tx, ty)")
    arr("crop_K", (3, 3), "float32", units="px", frame="crop", doc=f"crop intrinsics ({size} px side)")
    arr("crop_R", (3, 3), "float32", units="1", frame="crop->camera", doc="crop camera rotation")
    arr("vertices", (ANNY_VERTICES, 3), "float16", chunk=64, units="m", frame="camera",
        doc="aligned body mesh (faces: faces)")
    arr("joints", (21, 3), "float32", units="m", frame="camera", doc="heads of MAIN_BONES")
    arr("keypoints3d", (23, 3), "float32", units="m", frame="camera", doc="COCO-17 + 6 foot keypoints")
    arr("keypoints2d", (23, 2), "float32", units="px", frame="image", doc="COCO-17 + 6 foot keypoints, projected with K")
    arr("residual_px", (), "float32", units="px", frame="image", doc="alignment residual (mean over target points)")
    arr("init_R", (3, 3), "float32", units="1", frame="body->camera", doc="closed-form root rotation")
    arr("init_t", (3,), "float32", units="m", frame="camera", doc="closed-form root translation")
    if p.flip_test:
        arr("flip_spread_deg", (), "float32", units="deg", frame="-",
            doc="angle between the facing directions regressed from the crop and from its mirror")
    if p.heading_fusion == "spread":
        arr("heading_turn_deg", (), "float32", units="deg", frame="camera",
            doc="turn toward detect's human-box heading, about its up axis")
        arr("heading_weight", (), "float32", units="1", frame="-", doc="weight of detect's heading in that turn")
    return arrays


def _turn_heading(res: dict, detect, s: int, e: int, crops: list, sigmas) -> dict:
    """heading_fusion=spread on the results of frames [s, e): the bodies turned toward detect's
    human-box heading, with the turn and the weight per frame."""
    import numpy as np

    from hoi_pipeline.human import fitting

    weight = fitting.spread_weights(detect["human/flip_spread_deg"][s:e], res["flip_spread_deg"], sigmas)
    res, turn = fitting.turn_to_box_heading(res, detect["human/R"][s:e], weight, np.stack([c.K_image for c in crops]))
    return {**res, "heading_turn_deg": np.degrees(turn), "heading_weight": np.broadcast_to(weight, turn.shape)}


def run(ctx, p: Params) -> dict:
    import hashlib
    import time

    import numpy as np

    from hoi_pipeline import checkpoints
    from hoi_pipeline.evaluation import body_metrics
    from hoi_pipeline.human.crops import make_crops

    check(p)
    ckpt_path = ctx.input_dir("train_human") / "model.pt"
    ckpt = checkpoints.load_checkpoint(ckpt_path, "HumanRegressor")
    digest = hashlib.sha256(ckpt_path.read_bytes()).hexdigest()
    size, margin, source = _crop(ckpt, p)
    data = ctx.input("dataset")
    if p.split not in data or "image" not in data[p.split]:
        raise MissingInputError(f"human: the dataset artifact has no split '{p.split}'")
    g = data[p.split]
    n = g["image"].shape[0]

    t0 = time.perf_counter()
    turn_heading = p.heading_fusion == "spread"
    detect = _detect_boxes(ctx, p.split, n) if source == "detect" or turn_heading else None
    if turn_heading and "human/flip_spread_deg" not in detect:
        raise MissingInputError("human: heading_fusion=spread needs detect's human/flip_spread_deg, which detect writes "
                                "only with its flip test: set detect.flip_test=true")
    items = [make_crops(g, s, min(n, s + p.batch_size), source, size, margin, detect)
             for s in range(0, n, p.batch_size)]
    crop_seconds = time.perf_counter() - t0
    arrays = _output_arrays(ctx, n, size, p)
    faces = _anny_faces(data, body_metrics.ANNY_VERTICES)
    ctx.array("faces", faces.shape, "int32", attrs={"doc": "Anny body faces, the topology of vertices"})[:] = faces
    # per-frame metrics of each written chunk against the GT (in the client, float64, before the float16
    # rounding of the stored vertices), written at once so that a resumed run keeps those of the chunks it skips
    metrics = _metric_arrays(ctx, n) if body_metrics.has_anny_gt(g) else None
    scoring = [0.0]  # seconds spent on metrics, kept out of the throughput

    def write(start: int, results: list[dict]) -> None:
        for k, res in enumerate(results):
            s = (start + k) * p.batch_size
            e = s + len(res["residual_px"])
            crops = items[start + k][1]
            if turn_heading:
                res = _turn_heading(res, detect, s, e, crops, p.heading_sigmas)
            res["crop_K"] = np.stack([c.K for c in crops])
            res["crop_R"] = np.stack([c.R for c in crops])
            for name in arrays:
                arrays[name][s:e] = res[name]
            if metrics is not None:
                t = time.perf_counter()
                for name, values in body_metrics.frame_metrics(res, g, s, e, faces, p.seed, p.chamfer_samples).items():
                    metrics[name][s:e] = values
                scoring[0] += time.perf_counter() - t

    align = {"steps": p.align_steps, "lr": p.align_lr, "vertex_stride": p.align_vertex_stride}
    fn = functools.partial(reconstruct_batch, digest, ckpt, p.device, p.threads, align, p.flip_test)
    t1 = time.perf_counter()
    ctx.map(fn, items, chunk_size=1, write=write, desc=f"human {p.split}")
    seconds = crop_seconds + time.perf_counter() - t1 - scoring[0]
    ctx.output().attrs.update({"split": p.split, "crop": {"size": size, "margin": margin, "source": source}})
    summary = {"split": p.split, "n": n, "crop_source": source, "seconds": round(seconds, 2),
               "scoring_seconds": round(scoring[0], 2),
               "images_per_s": round(n / seconds, 1) if seconds > 0 and n else None}
    return {**summary, **_summary(n, arrays, metrics)}


def _crop(ckpt: dict, p: Params) -> tuple[int, float, str]:
    """The crops' side (px), margin and source: the checkpoint's, the source crop_source's unless 'trained'."""
    crop = ckpt["data"].get("crop", {"size": ckpt["config"]["input_size"], "margin": 1.2, "source": "box"})
    return int(crop["size"]), float(crop["margin"]), crop["source"] if p.crop_source == "trained" else p.crop_source


def _metric_arrays(ctx, n: int) -> dict:
    """metrics/<name> (N,) float32 of evaluation.body_metrics.METRICS, NaN until written."""
    import numpy as np

    from hoi_pipeline.evaluation.body_metrics import METRICS

    return {name: ctx.array(f"metrics/{name}", (n,), "float32", fill_value=np.nan,
                            attrs={"units": "deg" if name.endswith("deg") else "cm", "doc": doc})
            for name, doc in METRICS.items()}


def _summary(n: int, arrays: dict, metrics: dict | None) -> dict:
    """The summary's numbers read back from the written arrays: the heading turns (with
    heading_fusion=spread), the alignment's residual and the body metrics (Anny GT only)."""
    import numpy as np

    from hoi_pipeline.evaluation.body_metrics import summarise_metrics

    summary = {}
    if "heading_turn_deg" in arrays:
        summary["heading_turn_deg_median"] = float(np.median(np.abs(arrays["heading_turn_deg"][:]))) if n else None
        summary["heading_weight_median"] = float(np.median(arrays["heading_weight"][:])) if n else None
    summary["residual_px_median"] = float(np.median(np.asarray(arrays["residual_px"][:], np.float64))) if n else None
    if metrics is not None:
        summary.update(summarise_metrics({name: np.asarray(a[:], np.float64) for name, a in metrics.items()}))
    else:
        summary["metrics"] = "skipped: the split has no Anny ground truth (BEHAVE data)"
    return summary


def _anny_faces(data, n_vertices: int):
    """(F, 3) int32 faces of the Anny body: the dataset's body/faces when they index Anny's
    n_vertices (synthetic data), else from the body model (a BEHAVE-read dataset's are SMPL's;
    building the model here costs seconds, which the common case does not pay)."""
    import numpy as np

    faces = np.asarray(data["body/faces"][:])
    if faces.size and int(faces.max()) + 1 == n_vertices:
        return faces.astype(np.int32)
    from hoi_pipeline.data.synthetic import body_faces

    return body_faces()


def inspect_png(folder: Path, sample: int, png: Path, p: Params, split: str | None = None) -> None:
    """The image with the aligned body's vertices (blue) and 2D keypoints (yellow) overlaid, beside
    a side view (camera frame, depth to the right) of the aligned body (blue) and the GT body (green)."""
    import cv2
    import numpy as np
    import zarr

    from hoi_pipeline.geometry.camera import project_points
    from hoi_pipeline.viz import drawing
    from hoi_pipeline.viz.reconstruction_figures import body_side_view

    out = zarr.open_group(str(folder / "data.zarr"), mode="r")
    split = out.attrs.get("split", p.split)
    n = out["residual_px"].shape[0]
    if not 0 <= sample < n:
        raise ConfigError(f"--sample {sample}: human ran on split '{split}', which has {n} frames")
    g = upstream_group(folder, "dataset")[split]
    image = np.asarray(g["image"][sample])
    K = np.asarray(g["K"][sample], np.float64)
    V = np.asarray(out["vertices"][sample], np.float64)
    uv = np.round(project_points(V[::2], K)).astype(int)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < image.shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < image.shape[0])
    mask = np.zeros(image.shape[:2], bool)
    mask[uv[inside, 1], uv[inside, 0]] = True
    pic = drawing.overlay_mask(image, mask, drawing.BLUE, 0.6)
    for u, v in np.asarray(out["keypoints2d"][sample], np.float64):
        if np.isfinite(u) and np.isfinite(v):
            cv2.circle(pic, (int(round(u)), int(round(v))), 2, drawing.YELLOW, -1, cv2.LINE_AA)
    bodies = [(V, drawing.BLUE)]
    if "human_vertices" in g and g["human_vertices"].shape[1] > 0:
        bodies.insert(0, (np.asarray(g["human_vertices"][sample], np.float64), drawing.GREEN))
    side = body_side_view(bodies, size=image.shape[0])
    title = f"residual {float(out['residual_px'][sample]):.2f} px"
    if "metrics/pa_mpjpe_cm" in out:
        title += f"  PA-MPJPE {float(out['metrics/pa_mpjpe_cm'][sample]):.1f} cm"
    drawing.save_png(png, drawing.side_by_side([drawing.label(pic, title), drawing.label(side, "side: pred blue, GT green")]))
