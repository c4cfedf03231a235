"""Stage `decode`: each object's k^3 shape codes by autoregressive decoding, and its SDF.

Per frame of ``split``: the object box and the body joints the transformer is conditioned on,

- ``box_mode=gt``: the GT object box and the GT body joints of the dataset (as in training);
- ``box_mode=predicted``: detect's object box and human's aligned body joints (the inference
  pipeline of the paper: Cube R-CNN boxes, PARE bodies). With ``anchor=human`` (the default)
  the object box is first moved along its ray by the ratio of the body's depth to detect's
  human-box depth, z_body / z_human_box (z_body: the centre of the box of detect's human
  orientation around the aligned body's vertices). The detector's depth of the object relative
  to the human in the same image is better than either absolute depth, and the object is scored
  relative to the reconstructed body (score aligns the body to the GT, and the object with it),
  so the box is placed in the body's scale; its dims (metric) are kept. ``anchor_shift`` s > 0
  then moves it by s times the sideways gap between the body's box centre and detect's
  (scaled) human-box centre, so that it follows the body there too
  (hoi_pipeline/placement/anchor.py). With ``placement=learned`` train_placement's MLPs then
  move the anchored centre (anchored with the shift they were trained on) by an offset they read
  from detect's boxes and the body's joints in the body's frame, scale detect's box dims and turn
  its rotation as they read from the same (hoi_pipeline/placement/learned.py, placement_mlp.py; a
  model trained with dims_members=0 or rotation_members=0 keeps detect's dims or rotation);
  hoi_pipeline/placement/object_boxes.py chooses and places the boxes;

the image resized to the CNN's input size, one CNN pass per image, per-cell conditions
(hoi_pipeline/reconstruction/conditioning.py), then decoding (hoi_pipeline/reconstruction/decoding.py,
reconstruction/inference.py; a batch is decoded in worker tasks of OBJECTS_PER_TASK of its objects,
with the codes the whole batch gives them): one token per step with a KV cache, all objects x
samples of a task together, greedy or top-k sampling (``samples=S`` hypotheses per
object; for a random generation order each sample draws its own order; ``empty_bias`` > 0
lowers the logit of the empty cell's code, sdf_prior.empty_code). The S
hypotheses are sorted by their log-probability under the model, most likely first. The codes go
through the PVQ-VAE decoder to an SDF grid in the box's normalised frame
(sdf_prior.codes_to_sdf), which `mesh` places in the camera frame through the same box.

box_mode is a parameter of this stage only: mesh and score read it from this artifact, so
``--set decode.box_mode=predicted`` changes the keys of decode, mesh and score and both modes
are cached side by side. With box_mode=gt decode reads neither detect nor human, nor
train_placement (``inputs_used``) and keys on none of the anchor and placement params
(``params_unused``): a change of theirs leaves GT-box decoding fresh.

Store (data.zarr), N frames of the split, S samples, M = k^3 cells, R voxels per axis:

    codes (N, S, k, k, k) int16        codebook indices, [i, j, l] <-> cell (x, y, z)
    log_prob (N, S) float64            sum of log p(chosen code) (temperature 1); samples sorted
                                       by it, descending
    order (N, S, M) int16              the generation order each sample used
    sdf (N, S, R, R, R) float16        decoded SDF, normalised units (x max(box dims) = m),
                                       voxel centres of the cube [-padding/2, padding/2]^3 of
                                       the box frame, negative inside, clamped to +-tau
    box/center (N, 3), box/dims (N, 3), box/R (N, 3, 3) float32   the box decoded in (camera
                                       frame, m) - GT or detect's (anchored), per box_mode
    box/anchor_scale (N,) float32      the anchor's depth ratio applied to detect's centre (1 = none)
    box/placement_offset (N, 3) float32   placement=learned: the model's move of the anchored
                                       centre, body frame, m
    box/placement_log_dims (N, 3) float32 placement=learned: the log factors it put on detect's
                                       box dims (0 where the model has no dims part)
    box/placement_turn (N, 3) float32  placement=learned: the axis-angle turn (body frame, rad) it
                                       gave detect's box rotation (0 without a rotation part)
    category (N,) int16                the object category of that box (GT, or detect's)
    joints (N, J, 3) float32           the body joints conditioned on (camera frame, m)
    attrs: split, box_mode, anchor (and anchor_shift when > 0), placement (when learned), strategy,
           top_k, empty_bias, temperature, samples, order, resolution, padding, tau, n_codes, cells

Summary: split, box_mode, n, anchor_scale_median, placement_offset_cm_median,
placement_dims_change_pct_median (the median |dims factor - 1| over boxes and axes) and
placement_turn_deg_median (learned), samples,
strategy, order, codes_used, log_prob_mean, seconds, seconds_per_object.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param
from stages._common import device_param, threads_param, upstream_group

VERSION = 1
BOX_MODES = ("gt", "predicted")
ANCHORS = ("human", "none")
PLACEMENTS = ("anchor", "learned")
STRATEGIES = ("greedy", "topk")
OBJECTS_PER_TASK = 4
"""Objects per worker task: half of a batch of the default 8, so that 24 frames (3 batches) make
6 tasks and two workers share the third batch instead of one waiting while the other decodes it
(a task decodes its objects' rows of the batch: the same codes whatever this is)."""


@dataclass(frozen=True)
class Params:
    split: str = param("test", help="the dataset split decoded (train | val | test)")
    box_mode: str = param("gt", help="gt: the GT object box and GT body joints (as in training) | predicted: "
                          "detect's object box and human's body joints (from the image alone, the paper's pipeline)")
    anchor: str = param("human", help="predicted boxes: human (detect's object centre scaled about the camera by the "
                        "body's depth over detect's human-box depth: the detector reads the object's depth relative "
                        "to the human better than either depth, and score aligns the object with the body; object "
                        "Chamfer on the small test split 37.4 -> 24.7 cm, docs/reconstruction.md) | none (detect's "
                        "centre)")
    anchor_shift: float = param(0.0, omit_default=True,
                                help="placement=anchor with anchor=human: also move the object by this share of the "
                                "gap between the body's box centre and detect's human-box centre in the body's depth, "
                                "so it follows the body sideways too (0 = off). The profiles' 0.5 was chosen on the "
                                "val split (object-box centre error 13.93 / 13.81 / 13.81 / 13.94 cm mean for "
                                "0.25 / 0.5 / 0.75 / 1; docs/reconstruction.md). placement=learned reads "
                                "train_placement.anchor_shift from its checkpoint instead: the shift its model was "
                                "trained to correct")
    placement: str = param("anchor", omit_default=True,
                           help="predicted boxes: anchor (detect's box where decode.anchor and decode.anchor_shift put "
                           "it) | learned (train_placement's MLPs move, scale and turn detect's box in the body's "
                           "frame, anchored with the shift they were trained on; object-box centre error on the "
                           "small val split 13.47 -> 8.50 cm mean, docs/reconstruction.md)")
    strategy: str = param("greedy", help="greedy (argmax per step) | topk (sampling among the top_k; the profiles' "
                          "choice: with 8 samples and the consensus pick, GT-box Chamfer 6.20 cm against greedy's "
                          "8.22 on 300 small test frames, docs/reconstruction.md)")
    top_k: int = param(30, help="topk: sample among the k most likely codes (AutoSDF's 30)")
    temperature: float = param(1.0, help="topk: softmax temperature (0.7 measured worse: 8.03 against 7.13 cm with "
                               "one sample, docs/reconstruction.md)")
    samples: int = param(1, help="S hypotheses per object, sorted most likely first (mesh keeps the consensus: the "
                         "profiles' 8 gave 6.20 cm against 7.13 for one, docs/reconstruction.md)")
    empty_bias: float = param(0.0, help="b: subtract b from the logit of the empty cell's code at every step (0 = "
                              "off). Why: the free-running transformer decodes the empty code too often (54.5 % of "
                              "cells against 48.6 % in the GT codes); the profiles' 2.0 was chosen on the val split "
                              "(5.39 -> 4.53 cm, docs/reconstruction.md)")
    seed: int = param(0, help="seeds the top-k draws and random generation orders (with each batch's first frame)")
    resolution: int = param(0, help="voxels per axis of the decoded SDF (0 = the PVQ-VAE's R)")
    batch: int = param(8, minimum=1, help="objects decoded together (hashed: the draws of a batch share one generator)")
    device: str = device_param()
    threads: int = threads_param(why="Set in each worker process")


def check(p: Params) -> None:
    from hoi_pipeline.data.schema import SPLITS

    if p.split not in SPLITS:
        raise ConfigError(f"decode.split: '{p.split}' is not one of {', '.join(SPLITS)}")
    for name, allowed in (("box_mode", BOX_MODES), ("anchor", ANCHORS), ("placement", PLACEMENTS),
                          ("strategy", STRATEGIES)):
        if getattr(p, name) not in allowed:
            raise ConfigError(f"decode.{name}: '{getattr(p, name)}' is not one of {', '.join(allowed)}")
    if not 0.0 <= p.anchor_shift <= 1.0:
        raise ConfigError(f"decode.anchor_shift: {p.anchor_shift} is not in [0, 1]")
    if p.samples < 1 or p.top_k < 1 or p.batch < 1 or not p.temperature > 0:
        raise ConfigError("decode: samples, top_k and batch must be >= 1 and temperature > 0")
    if p.resolution < 0:
        raise ConfigError(f"decode.resolution: {p.resolution} < 0")


def params_unused(p: Params) -> tuple[str, ...]:
    """anchor, anchor_shift and placement move predicted boxes only: GT-box decoding keeps its key
    whatever they are. anchor_shift applies with anchor=human only. The learned placement anchors
    as it was trained to, so it reads neither anchor nor anchor_shift. Greedy decoding reads
    neither top_k nor temperature."""
    sampling = ("top_k", "temperature") if p.strategy == "greedy" else ()  # the argmax reads neither
    if p.box_mode == "gt":
        return ("anchor", "anchor_shift", "placement") + sampling
    if p.placement == "learned":
        return ("anchor", "anchor_shift") + sampling
    return (("anchor_shift",) if p.anchor != "human" else ()) + sampling


def inputs_used(p: Params) -> tuple[str, ...]:
    """detect and human are read only for predicted boxes: GT-box decoding stays fresh when they
    change; train_placement only for the learned placement."""
    gt = ("dataset", "train_pvqvae", "train_decoder")
    if p.box_mode != "predicted":
        return gt
    return gt + ("detect", "human") + (("train_placement",) if p.placement == "learned" else ())


def _conditioning_arrays(box_mode: str, learned: bool) -> list[tuple]:
    """(array name, boxes_and_joints key, shape after N, dtype, attrs) of what decoding was
    conditioned on, in the order written."""
    body = "body (hoi_pipeline/placement/placement_mlp.py)"
    placed = [("box/placement_offset", "placement_offset", (3,), "float32", {
                   "units": "m", "frame": body, "doc": "the learned placement's move of the anchored centre"}),
              ("box/placement_log_dims", "placement_log_dims", (3,), "float32", {
                   "units": "1", "frame": "box", "doc": "the learned placement's log factors on detect's box dims"}),
              ("box/placement_turn", "placement_turn", (3,), "float32", {
                   "units": "rad", "frame": body, "doc": "the learned placement's axis-angle turn of detect's box"})]
    box_doc = "GT object box" if box_mode == "gt" else "detect's object box"
    return (placed if learned else []) + [
        ("box/center", "centre", (3,), "float32", {"units": "m", "frame": "camera", "doc": box_doc}),
        ("box/dims", "dims", (3,), "float32", {"units": "m", "frame": "box", "doc": box_doc}),
        ("box/R", "R", (3, 3), "float32", {"units": "1", "frame": "box->camera", "doc": box_doc}),
        ("box/anchor_scale", "anchor_scale", (), "float32",
         {"units": "1", "doc": "depth ratio applied to detect's centre (1: GT boxes or anchor=none)"}),
        ("category", "category", (), "int16", {"doc": "category of the box (GT or detect's)"})]


def _attrs(p: Params, placement_ckpt: dict | None, order_kind: str, res: int, pcfg: dict, padding: float) -> dict:
    """The artifact's attrs: the settings decoded with, as they apply (the learned placement
    anchors with its own checkpoint's shift)."""
    predicted, topk = p.box_mode == "predicted", p.strategy == "topk"
    attrs = {"split": p.split, "box_mode": p.box_mode, "anchor": p.anchor if predicted else "none",
             "strategy": p.strategy, "top_k": p.top_k if topk else None, "empty_bias": p.empty_bias,
             "temperature": p.temperature if topk else None, "samples": p.samples, "order": order_kind,
             "resolution": res, "padding": padding, "tau": float(pcfg["tau"]), "n_codes": int(pcfg["n_codes"]),
             "cells": int(pcfg["cells"])}
    if placement_ckpt is not None:
        attrs.update({"anchor": "human", "placement": "learned", "anchor_shift": placement_ckpt["config"]["anchor_shift"]})
    elif predicted and p.anchor == "human" and p.anchor_shift > 0:
        attrs["anchor_shift"] = p.anchor_shift
    return attrs


def _decoded_arrays(ctx, n: int, S: int, k: int, res: int, padding: float, tau: float) -> dict:
    """The arrays decode_batch's results are written to, by its result keys."""
    rows = max(1, min(n, 256))
    return {
        "codes": ctx.array("codes", (n, S, k, k, k), "int16", chunks=(rows, S, k, k, k),
                           attrs={"units": "codebook index", "order": "[i, j, l] <-> cell (x, y, z)"}),
        "log_prob": ctx.array("log_prob", (n, S), "float64", attrs={"units": "nats", "doc": "sorted, descending"}),
        "order": ctx.array("order", (n, S, k ** 3), "int16", chunks=(rows, S, k ** 3),
                           attrs={"doc": "order[t] = flat cell index generated at step t"}),
        "sdf": ctx.array("sdf", (n, S, res, res, res), "float16", chunks=(1, 1, res, res, res),
                         attrs={"units": "normalised (x max(box dims) = m)", "resolution": res, "padding": padding,
                                "tau": tau, "frame": "box frame, cube of side max(dims) x padding",
                                "sign": "negative inside"})}


def _summary(cond_in: dict, learned: bool, codes, log_prob, n_codes: int) -> dict:
    """The summary's statistics of the boxes (the anchor's, the learned placement's) and codes."""
    import numpy as np

    n = len(cond_in["centre"])
    placement = {}
    if learned and n:
        placement = {
            "placement_offset_cm_median": float(np.median(np.linalg.norm(cond_in["placement_offset"], axis=1))) * 100,
            "placement_dims_change_pct_median": float(np.median(np.abs(np.expm1(cond_in["placement_log_dims"])))) * 100,
            "placement_turn_deg_median": float(np.degrees(np.median(np.linalg.norm(cond_in["placement_turn"], axis=1))))}
    return {"anchor_scale_median": float(np.median(cond_in["anchor_scale"])) if n else None, **placement,
            "codes_used": int(len(np.unique(codes))) if codes.size else 0, "codebook_size": n_codes,
            "log_prob_mean": float(log_prob[:, 0].mean()) if n else None}


def run(ctx, p: Params) -> dict:
    import time

    import numpy as np

    from hoi_pipeline import checkpoints
    from hoi_pipeline.placement.object_boxes import boxes_and_joints
    from hoi_pipeline.reconstruction import inference

    check(p)
    tf_ckpt, pv_ckpt, digest = inference.load_checkpoints(ctx.input_dir("train_decoder") / "model.pt",
                                                          ctx.input_dir("train_pvqvae") / "pvqvae.pt")
    tcfg, pcfg, padding = tf_ckpt["config"]["transformer"], pv_ckpt["config"], float(pv_ckpt["data"]["padding"])
    data = ctx.input("dataset")
    if p.split not in data or "image" not in data[p.split]:
        raise MissingInputError(f"decode: the dataset artifact has no split '{p.split}'")
    g = data[p.split]
    n = g["image"].shape[0]
    predicted, learned = p.box_mode == "predicted", p.box_mode == "predicted" and p.placement == "learned"
    placement_ckpt = (checkpoints.load_checkpoint(ctx.input_dir("train_placement") / "model.pt", "PlacementMLP")
                      if learned else None)
    cond_in = boxes_and_joints(data, p.split, p.box_mode, ctx.input("detect") if predicted else None,
                               ctx.input("human") if predicted else None, p.anchor, p.anchor_shift, placement_ckpt)
    J = cond_in["joints"].shape[1]
    inference.check_joints(tf_ckpt, J)
    k, S = int(tcfg["cells"]), p.samples
    res = p.resolution or int(pcfg["resolution"])
    order_kind = tf_ckpt["data"].get("order", "raster")

    ctx.output().attrs.update(_attrs(p, placement_ckpt, order_kind, res, pcfg, padding))
    for name, key, shape, dtype, attrs in _conditioning_arrays(p.box_mode, learned):
        ctx.array(name, (n,) + shape, dtype, attrs=attrs)[:] = cond_in[key]
    ctx.array("joints", (n, J, 3), "float32", attrs={"units": "m", "frame": "camera",
                                                     "doc": "body joints conditioned on"})[:] = cond_in["joints"]
    outputs = _decoded_arrays(ctx, n, S, k, res, padding, float(pcfg["tau"]))
    items = inference.decode_items(g["image"], g["K"], cond_in, tf_ckpt["config"], p.batch, n)

    # Each batch is decoded in tasks of OBJECTS_PER_TASK of its objects (the same tokens as the
    # whole batch: inference.decode_batch's "objects"), so that the workers share the last batches.
    parts = [{**item, "objects": (a, min(a + OBJECTS_PER_TASK, len(item["images"])))}
             for item in items for a in range(0, len(item["images"]), OBJECTS_PER_TASK)]

    def write(start: int, results: list[dict]) -> None:
        for j, r in enumerate(results):
            s0 = parts[start + j]["start"] + parts[start + j]["objects"][0]
            for name, array in outputs.items():
                array[s0:s0 + len(r["log_prob"])] = r[name]

    settings = {"device": p.device, "threads": p.threads, "seed": p.seed, "samples": S, "order": order_kind,
                "strategy": p.strategy, "top_k": p.top_k, "temperature": p.temperature, "resolution": res,
                "empty_bias": p.empty_bias}
    t0 = time.perf_counter()
    ctx.map(functools.partial(inference.decode_batch, digest, tf_ckpt, pv_ckpt, settings), parts, chunk_size=1,
            write=write, desc=f"decode {p.split} ({p.box_mode})")
    seconds = time.perf_counter() - t0
    stats = _summary(cond_in, learned, np.asarray(outputs["codes"][:]), np.asarray(outputs["log_prob"][:]),
                     int(pcfg["n_codes"]))
    return {"split": p.split, "box_mode": p.box_mode, "n": n, **stats, "samples": S, "strategy": p.strategy,
            "order": order_kind, "resolution": res, "seconds": round(seconds, 3),
            "seconds_per_object": seconds / max(1, n)}


def inspect_png(folder: Path, sample: int, png: Path, params: Params, split: str | None = None) -> None:
    """The frame's image with the decoded box, beside the code grid of the first (most likely)
    sample and renderings of each sample's marching-cubes mesh (box frame)."""
    import numpy as np
    import zarr

    from hoi_pipeline.shape_prior import sdf_prior
    from hoi_pipeline.viz import drawing
    from hoi_pipeline.geometry.boxes import box_corners
    from hoi_pipeline.geometry.meshing import NoSurfaceError
    from hoi_pipeline.viz.shape_views import code_grid_image, render_mesh

    folder = Path(folder)
    g = zarr.open_group(str(folder / "data.zarr"), mode="r")
    n, S = g["log_prob"].shape
    if not 0 <= sample < n:
        raise ConfigError(f"--sample {sample}: decode ran on split '{g.attrs['split']}', which has {n} frames")
    ds = upstream_group(folder, "dataset")[g.attrs["split"]]
    image = np.asarray(ds["image"][sample])
    K = np.asarray(ds["K"][sample], np.float64)
    box = [np.asarray(g[f"box/{f}"][sample], np.float64) for f in ("center", "dims", "R")]
    pic = drawing.label(drawing.draw_box(image, box_corners(*box), K, drawing.BLUE, 2), f"{g.attrs['box_mode']} box")
    side = 192
    panels = [drawing.side_by_side([pic], height=side), code_grid_image(np.asarray(g["codes"][sample, 0]),
                                                                    int(g.attrs["n_codes"]))]
    radius = float(np.linalg.norm(box[1])) / 2 * 1.1
    for s in range(S):
        try:
            v, f = sdf_prior.grid_to_mesh(np.asarray(g["sdf"][sample, s], np.float32), box[1],
                                            float(g.attrs["padding"]))
            img = render_mesh(v, f, (0.25, 0.4, 0.9), radius, size=side)
        except NoSurfaceError:
            img = np.full((side, side, 3), 255, np.uint8)
        panels.append(drawing.label(img, f"sample {s}: log p {float(g['log_prob'][sample, s]):.0f}"))
    drawing.save_png(Path(png), drawing.side_by_side(panels, height=side))
