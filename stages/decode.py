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
  (scaled) human-box centre, so that it follows the body there too (anchor_to_body). With
  ``placement=learned`` train_placement's MLPs then move the anchored centre (anchored with the
  shift they were trained on) by an offset they read from detect's boxes and the body's joints in
  the body's frame, scale detect's box dims and turn its rotation as they read from the same
  (hoi_pipeline/placement/placement_mlp.py; a model trained with dims_members=0 or rotation_members=0 keeps
  detect's dims or rotation);

the image resized to the CNN's input size, one CNN pass per image, per-cell conditions
(hoi_pipeline/reconstruction/conditioning.py), then decoding (hoi_pipeline/reconstruction/decoding.py): one token per step
with a KV cache, all objects x samples of a batch together, greedy or top-k sampling
(``samples=S`` hypotheses per object; for a random generation order each sample draws its own
order; ``cell_weight`` > 0 mixes in the cell head's condition-only distribution per step;
``empty_bias`` > 0 lowers the logit of the empty cell's code, sdf_prior.empty_code). The S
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
           top_k, cell_weight, empty_bias, temperature, samples, order, resolution, padding, tau,
           n_codes, cells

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

VERSION = 1
BOX_MODES = ("gt", "predicted")
ANCHORS = ("human", "none")
PLACEMENTS = ("", "learned")
STRATEGIES = ("greedy", "topk")
_MODELS: dict = {}  # per worker process: checkpoint digests -> (transformer model, PVQ-VAE, its empty code)


@dataclass(frozen=True)
class Params:
    split: str = "test"
    box_mode: str = param("gt", help="gt: GT boxes and GT body joints | predicted: detect's boxes, human's joints")
    anchor: str = param("human", help="predicted boxes: human (object depth scaled by body / detect human depth) | none")
    anchor_shift: float = param(0.0, omit_default=True,
                                help="anchor=human: also move the object by this share of the gap between the "
                                "body's box centre and detect's human-box centre in the body's depth (0 = off)")
    placement: str = param("", omit_default=True,
                           help="predicted boxes: '' = the anchored centre | learned: train_placement's model moves "
                           "it in the body's frame (it anchors with its own anchor_shift)")
    strategy: str = param("greedy", help="greedy | topk")
    top_k: int = param(30, help="top-k: sample among the k most likely codes (AutoSDF: 30)")
    temperature: float = param(1.0, help="top-k: softmax temperature")
    samples: int = param(1, help="S hypotheses per object")
    cell_weight: float = param(0.0, help="w: add w x the cell head's log-probabilities to each step's logits (0 = off)")
    empty_bias: float = param(0.0, help="b: subtract b from the logit of the empty cell's code at every step (0 = off)")
    seed: int = param(0, help="seeds the top-k draws and random generation orders")
    resolution: int = param(0, help="voxels per axis of the decoded SDF (0 = the PVQ-VAE's R)")
    batch: int = param(8, minimum=1, help="objects decoded together (hashed: the draws of a batch share one generator)")
    device: str = param("auto", hashed=False, help="auto (GPU if present) | cpu | cuda[:i]")
    threads: int = param(0, hashed=False, help="torch CPU threads per worker (0 = torch's default)")


def check(p: Params) -> None:
    from hoi_pipeline.data.schema import SPLITS

    if p.split not in SPLITS:
        raise ConfigError(f"decode.split: '{p.split}' is not one of {', '.join(SPLITS)}")
    if p.box_mode not in BOX_MODES:
        raise ConfigError(f"decode.box_mode: '{p.box_mode}' is not one of {', '.join(BOX_MODES)}")
    if p.anchor not in ANCHORS:
        raise ConfigError(f"decode.anchor: '{p.anchor}' is not one of {', '.join(ANCHORS)}")
    if not 0.0 <= p.anchor_shift <= 1.0:
        raise ConfigError(f"decode.anchor_shift: {p.anchor_shift} is not in [0, 1]")
    if p.placement not in PLACEMENTS:
        raise ConfigError(f"decode.placement: '{p.placement}' is not one of {', '.join(map(repr, PLACEMENTS))}")
    if p.strategy not in STRATEGIES:
        raise ConfigError(f"decode.strategy: '{p.strategy}' is not one of {', '.join(STRATEGIES)}")
    if p.samples < 1 or p.top_k < 1 or p.batch < 1 or not p.temperature > 0:
        raise ConfigError("decode: samples, top_k and batch must be >= 1 and temperature > 0")
    if p.resolution < 0:
        raise ConfigError(f"decode.resolution: {p.resolution} < 0")
    if p.cell_weight < 0:
        raise ConfigError(f"decode.cell_weight: {p.cell_weight} < 0")


def _models(digest: str, tf_ckpt: dict, pv_ckpt: dict, device: str, threads: int):
    if digest not in _MODELS:
        import torch

        from hoi_pipeline.shape_prior import sdf_prior
        from hoi_pipeline.reconstruction import decoder_training

        if threads > 0:
            torch.set_num_threads(threads)
        _MODELS.clear()
        pvqvae = sdf_prior.load_model(pv_ckpt, device)
        _MODELS[digest] = (decoder_training.load_model(tf_ckpt, device), pvqvae, sdf_prior.empty_code(pvqvae, device))
    return _MODELS[digest]


def decode_batch(digest: str, tf_ckpt: dict, pv_ckpt: dict, settings: dict, item: dict) -> dict:
    """One batch of objects (runs on a worker; the item carries its inputs by value).

    item: images (B, h, w, 3) uint8 at the CNN size, K (B, 3, 3), centre (B, 3), R (B, 3, 3),
    dims (B, 3), joints (B, J, 3), category (B,) (read by category-conditioned models), start
    (index of the first object, seeds the draws).
    """
    import numpy as np
    import torch

    from hoi_pipeline import checkpoints
    from hoi_pipeline.reconstruction import decoding
    from hoi_pipeline.shape_prior import sdf_prior
    from hoi_pipeline.reconstruction import decoder_training

    device = checkpoints.pick_device(settings["device"])
    model, pvqvae, empty = _models(digest, tf_ckpt, pv_ckpt, device, settings["threads"])
    gen = torch.Generator().manual_seed(int(settings["seed"]) * 1_000_003 + int(item["start"]))
    B, S = len(item["images"]), int(settings["samples"])
    k = model.transformer.config.cells
    with torch.no_grad():
        images = torch.as_tensor(item["images"], device=device).permute(0, 3, 1, 2).float() / 255.0
        f = lambda a: torch.as_tensor(np.asarray(a, np.float32), device=device)  # noqa: E731
        cond = decoder_training.condition(model, images, f(item["K"]), f(item["centre"]), f(item["R"]),
                                          f(item["dims"]), f(item["joints"]), item["category"])
        order = decoding.sample_orders(settings["order"], k, B, S, gen)
        bias = None
        if settings["empty_bias"]:
            bias = torch.zeros(model.transformer.config.n_codes, device=device)
            bias[empty] = -float(settings["empty_bias"])
        out = decoding.decode(model, cond, order.to(device), strategy=settings["strategy"], top_k=settings["top_k"],
                              temperature=settings["temperature"], samples=S, generator=gen,
                              cell_weight=settings["cell_weight"], code_bias=bias)
    log_prob = out.log_prob.cpu().numpy()
    rank = np.argsort(-log_prob, axis=1, kind="stable")
    codes = np.take_along_axis(out.codes.cpu().numpy(), rank[..., None], 1)
    orders = np.take_along_axis(out.order.cpu().numpy(), rank[..., None], 1)
    log_prob = np.take_along_axis(log_prob, rank, 1)
    grids = codes.reshape(B * S, k, k, k)
    sdf = sdf_prior.codes_to_sdf(pvqvae, grids, settings["resolution"] or None, device=device, batch=8)
    res = sdf.shape[-1]
    return {"codes": codes.reshape(B, S, k, k, k).astype(np.int16), "log_prob": log_prob.astype(np.float64),
            "order": orders.astype(np.int16), "sdf": sdf.reshape(B, S, res, res, res).astype(np.float16)}


def anchor_to_body(object_centre, human_box_centre, human_box_R, body_vertices, shift: float = 0.0):
    """detect's object box centres moved into the reconstructed body's depth (decode.anchor=human).

    Each centre is scaled about the camera by z_body / z_human_box, z_body the depth of the centre
    of the box of orientation human_box_R around the body's vertices (the detector's human-box
    definition): the object's depth relative to the human, which the detector reads better than
    either absolute depth, is kept. With ``shift`` s > 0 the centre also moves by s times the gap
    left between that body-box centre and the scaled human-box centre (both at depth z_body, so
    the gap is sideways and vertical): the object then follows the body where the two estimates
    of the person's position disagree, as it does in depth.

    Args:
        object_centre: (N, 3) detect's object box centres, camera frame, m.
        human_box_centre: (N, 3) detect's human box centres, camera frame, m (z > 0).
        human_box_R: (N, 3, 3) detect's human box rotations, box -> camera.
        body_vertices: (N, V, 3) the aligned body's vertices, camera frame, m.
        shift: s in [0, 1].

    Returns:
        (anchored centres (N, 3) float64, the depth ratios z_body / z_human_box (N,) float64).
    """
    import numpy as np

    from hoi_pipeline.geometry.boxes import box_from_points

    human_box_centre = np.asarray(human_box_centre, np.float64)
    if len(body_vertices) != len(human_box_centre):
        raise ValueError(f"anchor_to_body: {len(human_box_centre)} human boxes, {len(body_vertices)} bodies")
    body_centre, _ = box_from_points(np.asarray(body_vertices, np.float64), np.asarray(human_box_R, np.float64))
    scale = body_centre[:, 2] / human_box_centre[:, 2]
    gap = body_centre - human_box_centre * scale[:, None]
    return np.asarray(object_centre, np.float64) * scale[:, None] + shift * gap, scale


def boxes_and_joints(data, split: str, box_mode: str, detect=None, human=None, anchor: str = "none",
                     anchor_shift: float = 0.0, placement_ckpt: dict | None = None) -> dict:
    """The boxes, categories and joints decoding is conditioned on, per frame of ``split``
    (``anchor`` and ``anchor_shift`` apply to predicted boxes: see the module doc; with a
    train_placement checkpoint its model places the centre, scales the dims and turns the box
    instead, and "placement_offset", "placement_log_dims" and "placement_turn" hold what it did)."""
    import numpy as np

    g = data[split]
    n = g["image"].shape[0]
    if box_mode == "gt":
        if "human_joints" not in g:
            raise MissingInputError(f"decode: box_mode=gt needs the GT body joints, which split '{split}' of the "
                                    "dataset does not carry (BEHAVE fits SMPL-H, not Anny): use box_mode=predicted")
        return {"centre": np.asarray(g["object_box_center"][:], np.float32),
                "dims": np.asarray(g["object_box_dims"][:], np.float32),
                "R": np.asarray(g["object_box_R"][:], np.float32),
                "category": np.asarray(g["category"][:], np.int16),
                "joints": np.asarray(g["human_joints"][:], np.float32), "anchor_scale": np.ones(n, np.float32)}
    for name, art, field in (("detect", detect, "object/center"), ("human", human, "joints")):
        got = art.attrs.get("split")
        if got != split:
            raise ConfigError(f"decode.split is '{split}' but {name} ran on split '{got}': set {name}.split={split} "
                              f"(or use --split {split})")
        if art[field].shape[0] != n:
            raise MissingInputError(f"decode: {name} has {art[field].shape[0]} frames, split '{split}' has {n}")
    centre = np.asarray(detect["object/center"][:], np.float64)
    dims = np.asarray(detect["object/dims"][:], np.float64)
    R = np.asarray(detect["object/R"][:], np.float64)
    scale = np.ones(n)
    extra = {}
    if placement_ckpt is not None:
        got = {"offset": np.zeros((n, 3)), "log_dims": np.zeros((n, 3)), "turn": np.zeros((n, 3))}
        if n:
            got = learned_placement(placement_ckpt, detect, human)
            centre, scale, dims, R = got["centre"], got["anchor_scale"], got["dims"], got["R"]
        extra.update({f"placement_{k}": got[k].astype(np.float32) for k in ("offset", "log_dims", "turn")})
    elif anchor == "human" and n:
        chunk = 256  # the vertices (N, V, 3) are read a chunk at a time: 13,718 per body
        parts = [anchor_to_body(centre[s:s + chunk], detect["human/center"][s:s + chunk], detect["human/R"][s:s + chunk],
                                human["vertices"][s:s + chunk], anchor_shift) for s in range(0, n, chunk)]
        centre, scale = (np.concatenate(x) for x in zip(*parts))
    bad = np.flatnonzero(~(np.isfinite(scale) & (scale > 0)) | ~np.isfinite(centre).all(axis=1)
                         | ~(np.isfinite(dims) & (dims > 0)).all(axis=1))
    if len(bad):
        raise MissingInputError(f"decode: no finite object centre, positive box dims or positive anchor depth ratio "
                                f"on frames {bad[:10].tolist()} (detect's boxes, or human's vertices for the anchor)")
    return {"centre": centre.astype(np.float32),
            "dims": dims.astype(np.float32),
            "R": R.astype(np.float32),
            "category": np.asarray(detect["category"][:], np.int16),
            "joints": np.asarray(human["joints"][:], np.float32), "anchor_scale": scale.astype(np.float32),
            **extra}


def learned_placement(ckpt: dict, detect, human) -> dict:
    """train_placement's model applied to detect's and human's frames, float64: {"centre" (N, 3),
    "dims" (N, 3), "R" (N, 3, 3): the corrected boxes; "anchor_scale" (N,): the anchor's depth
    ratios; "offset" (N, 3), "log_dims" (N, 3), "turn" (N, 3): what the model gave (body-frame
    offsets, m; log factors on detect's dims; body-frame axis-angle turns, rad; 0 for a part the
    model does not have)}."""
    import numpy as np

    from hoi_pipeline.placement import placement_mlp
    from stages.train_placement import placement_inputs

    cfg = ckpt["config"]
    got = (human["joints"].shape[1], detect["category_scores"].shape[1])
    if got != (cfg["joints"], cfg["categories"]):
        raise MissingInputError(f"decode: the placement model reads {cfg['joints']} joints and {cfg['categories']} "
                                f"categories, human and detect give {got[0]} and {got[1]}")
    d = placement_inputs(detect, human, cfg["anchor_shift"])
    out = dict(zip(("offset", "log_dims", "turn"), np.split(placement_mlp.predict(placement_mlp.load_model(ckpt), d["X"]), 3, 1)))
    local = placement_mlp.to_frame(d["centre"], d["origin"], d["F"]) + out["offset"]
    return {"centre": placement_mlp.from_frame(local, d["origin"], d["F"]), "anchor_scale": d["anchor_scale"],
            "dims": np.asarray(detect["object/dims"][:], np.float64) * np.exp(out["log_dims"]),
            "R": placement_mlp.turn_boxes(detect["object/R"][:], out["turn"], d["F"]), **out}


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


def run(ctx, p: Params) -> dict:
    import hashlib
    import time

    import numpy as np

    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection.boxes3d import resize_images

    check(p)
    tf_path = ctx.input_dir("train_decoder") / "model.pt"
    pv_path = ctx.input_dir("train_pvqvae") / "pvqvae.pt"
    tf_ckpt = checkpoints.load_checkpoint(tf_path, "HOICodeModel")
    pv_ckpt = checkpoints.load_checkpoint(pv_path, "PVQVAE")
    digest = hashlib.sha256(tf_path.read_bytes() + pv_path.read_bytes()).hexdigest()
    tcfg, pcfg = tf_ckpt["config"]["transformer"], pv_ckpt["config"]
    if (tcfg["n_codes"], tcfg["cells"]) != (pcfg["n_codes"], pcfg["cells"]):
        raise MissingInputError(f"decode: the transformer is for N={tcfg['n_codes']}, k={tcfg['cells']}, the "
                                f"PVQ-VAE has N={pcfg['n_codes']}, k={pcfg['cells']}")
    if p.cell_weight > 0 and not tcfg.get("cell_head", False):
        raise ConfigError(f"decode.cell_weight={p.cell_weight}: the transformer in {tf_path} has no cell head "
                          "(train it with train_decoder.cell_head=true, or set decode.cell_weight=0)")
    padding = float(pv_ckpt["data"]["padding"])
    if abs(float(tf_ckpt["config"]["padding"]) - padding) > 1e-9:
        raise MissingInputError(f"decode: the transformer's cell grid has padding {tf_ckpt['config']['padding']}, "
                                f"the PVQ-VAE's SDF grid {padding}")
    data = ctx.input("dataset")
    if p.split not in data or "image" not in data[p.split]:
        raise MissingInputError(f"decode: the dataset artifact has no split '{p.split}'")
    g = data[p.split]
    n = g["image"].shape[0]
    detect = ctx.input("detect") if p.box_mode == "predicted" else None
    human = ctx.input("human") if p.box_mode == "predicted" else None
    learned = p.box_mode == "predicted" and p.placement == "learned"
    placement_ckpt = (checkpoints.load_checkpoint(ctx.input_dir("train_placement") / "model.pt", "PlacementMLP")
                      if learned else None)
    cond_in = boxes_and_joints(data, p.split, p.box_mode, detect, human, p.anchor, p.anchor_shift, placement_ckpt)
    J = cond_in["joints"].shape[1]
    expected = tf_ckpt["config"].get("body_joints", tcfg["n_joints"])
    if J != expected:
        raise MissingInputError(f"decode: the transformer expects {expected} body joints, got {J}")

    k, S = int(tcfg["cells"]), p.samples
    res = p.resolution or int(pcfg["resolution"])
    order_kind = tf_ckpt["data"].get("order", "raster")
    size = tuple(tf_ckpt["config"]["input_size"])

    out = ctx.output()
    out.attrs.update({"split": p.split, "box_mode": p.box_mode, "anchor": p.anchor if p.box_mode == "predicted" else "none",
                      "strategy": p.strategy, "top_k": p.top_k if p.strategy == "topk" else None,
                      "cell_weight": p.cell_weight, "empty_bias": p.empty_bias,
                      "temperature": p.temperature if p.strategy == "topk" else None, "samples": S, "order": order_kind, "resolution": res,
                      "padding": padding, "tau": float(pcfg["tau"]), "n_codes": int(pcfg["n_codes"]), "cells": k})
    if learned:
        out.attrs.update({"anchor": "human", "placement": "learned",
                          "anchor_shift": placement_ckpt["config"]["anchor_shift"]})
        ctx.array("box/placement_offset", (n, 3), "float32",
                  attrs={"units": "m", "frame": "body (hoi_pipeline/placement/placement_mlp.py)",
                         "doc": "the learned placement's move of the anchored centre"})[:] = cond_in["placement_offset"]
        ctx.array("box/placement_log_dims", (n, 3), "float32",
                  attrs={"units": "1", "frame": "box", "doc": "the learned placement's log factors on detect's "
                         "box dims"})[:] = cond_in["placement_log_dims"]
        ctx.array("box/placement_turn", (n, 3), "float32",
                  attrs={"units": "rad", "frame": "body (hoi_pipeline/placement/placement_mlp.py)", "doc": "the learned "
                         "placement's axis-angle turn of detect's box"})[:] = cond_in["placement_turn"]
    elif p.box_mode == "predicted" and p.anchor == "human" and p.anchor_shift > 0:
        out.attrs["anchor_shift"] = p.anchor_shift
    box_doc = "GT object box" if p.box_mode == "gt" else "detect's object box"
    ctx.array("box/center", (n, 3), "float32", attrs={"units": "m", "frame": "camera", "doc": box_doc})[:] = \
        cond_in["centre"]
    ctx.array("box/dims", (n, 3), "float32", attrs={"units": "m", "frame": "box", "doc": box_doc})[:] = cond_in["dims"]
    ctx.array("box/R", (n, 3, 3), "float32", attrs={"units": "1", "frame": "box->camera", "doc": box_doc})[:] = \
        cond_in["R"]
    ctx.array("box/anchor_scale", (n,), "float32", attrs={"units": "1", "doc": "depth ratio applied to "
                                                          "detect's centre (1: GT boxes or anchor=none)"})[:] = \
        cond_in["anchor_scale"]
    ctx.array("category", (n,), "int16", attrs={"doc": "category of the box (GT or detect's)"})[:] = \
        cond_in["category"]
    ctx.array("joints", (n, J, 3), "float32", attrs={"units": "m", "frame": "camera",
                                                     "doc": "body joints conditioned on"})[:] = cond_in["joints"]
    codes = ctx.array("codes", (n, S, k, k, k), "int16", chunks=(max(1, min(n, 256)), S, k, k, k),
                      attrs={"units": "codebook index", "order": "[i, j, l] <-> cell (x, y, z)"})
    log_prob = ctx.array("log_prob", (n, S), "float64", attrs={"units": "nats", "doc": "sorted, descending"})
    order = ctx.array("order", (n, S, k ** 3), "int16", chunks=(max(1, min(n, 256)), S, k ** 3),
                      attrs={"doc": "order[t] = flat cell index generated at step t"})
    sdf = ctx.array("sdf", (n, S, res, res, res), "float16", chunks=(1, 1, res, res, res),
                    attrs={"units": "normalised (x max(box dims) = m)", "resolution": res, "padding": padding,
                           "tau": float(pcfg["tau"]), "frame": "box frame, cube of side max(dims) x padding",
                           "sign": "negative inside"})

    items = []
    for s in range(0, n, p.batch):
        e = min(n, s + p.batch)
        images, K = resize_images(np.asarray(g["image"][s:e]), np.asarray(g["K"][s:e]), size)
        items.append({"start": s, "images": images, "K": K.astype(np.float32), "centre": cond_in["centre"][s:e],
                      "R": cond_in["R"][s:e], "dims": cond_in["dims"][s:e], "joints": cond_in["joints"][s:e],
                      "category": cond_in["category"][s:e].astype(np.int64)})

    def write(start: int, results: list[dict]) -> None:
        for j, r in enumerate(results):
            s0 = items[start + j]["start"]
            e0 = s0 + len(r["log_prob"])
            codes[s0:e0] = r["codes"]
            log_prob[s0:e0] = r["log_prob"]
            order[s0:e0] = r["order"]
            sdf[s0:e0] = r["sdf"]

    settings = {"device": p.device, "threads": p.threads, "seed": p.seed, "samples": S, "order": order_kind,
                "strategy": p.strategy, "top_k": p.top_k, "temperature": p.temperature, "resolution": res,
                "cell_weight": p.cell_weight, "empty_bias": p.empty_bias}
    fn = functools.partial(decode_batch, digest, tf_ckpt, pv_ckpt, settings)
    t0 = time.perf_counter()
    ctx.map(fn, items, chunk_size=1, write=write, desc=f"decode {p.split} ({p.box_mode})")
    seconds = time.perf_counter() - t0
    all_codes = np.asarray(codes[:])
    lp = np.asarray(log_prob[:])
    return {"split": p.split, "box_mode": p.box_mode, "n": n,
            "anchor_scale_median": float(np.median(cond_in["anchor_scale"])) if n else None,
            **({"placement_offset_cm_median": float(np.median(np.linalg.norm(cond_in["placement_offset"], axis=1))) * 100,
                "placement_dims_change_pct_median": float(np.median(np.abs(np.expm1(cond_in["placement_log_dims"])))) * 100,
                "placement_turn_deg_median": float(np.degrees(np.median(np.linalg.norm(cond_in["placement_turn"], axis=1))))}
               if learned and n else {}),
            "samples": S, "strategy": p.strategy,
            "order": order_kind, "resolution": res,
            "codes_used": int(len(np.unique(all_codes))) if all_codes.size else 0, "codebook_size": int(pcfg["n_codes"]),
            "log_prob_mean": float(lp[:, 0].mean()) if n else None, "seconds": round(seconds, 3),
            "seconds_per_object": seconds / max(1, n)}


def inspect_png(folder: Path, sample: int, png: Path, params: Params, split: str | None = None) -> None:
    """The frame's image with the decoded box, beside the code grid of the first (most likely)
    sample and renderings of each sample's marching-cubes mesh (box frame)."""
    import json

    import numpy as np
    import zarr

    from hoi_pipeline.shape_prior import sdf_prior
    from hoi_pipeline.viz import drawing
    from hoi_pipeline.geometry.boxes import box_corners
    from hoi_pipeline.geometry.meshing import NoSurfaceError
    from stages.encode import code_grid_image, render_mesh

    folder = Path(folder)
    g = zarr.open_group(str(folder / "data.zarr"), mode="r")
    n, S = g["log_prob"].shape
    if not 0 <= sample < n:
        raise ConfigError(f"--sample {sample}: decode ran on split '{g.attrs['split']}', which has {n} frames")
    manifest = json.loads((folder / "manifest.json").read_text())
    key = manifest["inputs"]["dataset"]["key"]
    ds = zarr.open_group(str(folder.parent.parent / "dataset" / key[:16] / "data.zarr"), mode="r")[g.attrs["split"]]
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
