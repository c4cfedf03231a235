"""Stage `train_detector`: train the single-stage 3D box detector (human and object boxes, category).

Reads the dataset's train and val splits (images, K, human and object boxes, category), with
``extra_frames`` also the train split of ``detector_frames`` (more frames from another generator
seed, for the detector only), fits the per-class mean dims and the depth prior on train, trains
hoi_pipeline.detection.network's Detector from scratch (hoi_pipeline/detection/boxes3d.py: losses; hoi_pipeline/detection/detector_training.py: the loop) and keeps the state that scores
best on val (object + human mean 3D IoU). With ``weights`` set it installs those shipped weights
instead of training.

Artifact:

    model.pt       checkpoint (hoi_pipeline/checkpoints.py): model "Detector", config = the
                   Detector's kwargs including the priors, history = per-epoch losses and val
                   metrics, data = the dataset (and detector_frames) artifacts it was trained on
                   and the frame counts
"""

from __future__ import annotations

from dataclasses import dataclass

from hoi_pipeline.checkpoints import WEIGHTS_FORMAT
from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param
from stages._common import (
    device_param,
    extra_frames_inputs,
    extra_frames_param,
    seeded_module,
    threads_param,
    training_device,
    weights_export,
    weights_param,
)

VERSION = 1
MODEL = "Detector"
CHECKPOINT = "model.pt"
FORMATS = (WEIGHTS_FORMAT,)  # `hoi export` (checkpoints.export_weights)


@dataclass(frozen=True)
class Params:
    seed: int = param(0, help="seed of the initial weights, the batch order and the augmentation")
    weights: str = weights_param(MODEL)
    n_train: int = param(-1, help="train on at most this many training frames (-1 = all)")
    extra_frames: bool = extra_frames_param("frames of other shapes and people, made for the detector alone; "
                                            "the small profile's: twice the frames gave val object IoU "
                                            "0.292 -> 0.306, docs/detection.md")
    input_width: int = param(160, help="network input width in pixels (a multiple of out_stride); 320 x 240 "
                             "was no better per epoch at 4x the cost (val, docs/detection.md)")
    input_height: int = param(120, help="network input height in pixels (a multiple of out_stride)")
    stem: int = param(16, help="channels of the stem")
    stem_stride: int = param(2, help="stride of the stem: 2, or 4 for high input resolutions (the paper profile)")
    widths: tuple[int, ...] = param((24, 48, 96, 160), help="channels of the 4 backbone stages (strides 4-32)")
    blocks: tuple[int, ...] = param((1, 1, 1, 1), help="basic blocks per backbone stage")
    out_stride: int = param(8, help="stride of the heatmap and regression grid (2 or 4 x stem_stride)")
    head_width: int = param(64, help="channels of the neck and heads")
    epochs: int = param(30, help="passes over the training frames (the small profile: 44, docs/detection.md)")
    batch_size: int = param(32, help="frames per step (>= 2: BatchNorm)")
    lr: float = param(2e-3, help="AdamW peak learning rate (warm-up over 3 % of the steps, cosine to 2 %); "
                      "5e-3 was worse on val (docs/detection.md)")
    weight_decay: float = param(1e-4, help="AdamW weight decay")
    flip: bool = param(True, help="random left-right mirroring (image, K and boxes)")
    colour_jitter: float = param(0.2, help="brightness, contrast and per-channel gain jitter (+- this share)")
    zoom: float = param(0.0, omit_default=True, help="random zoom by exp(U(-a, a)) about a point near the "
                        "image centre, K zoomed with it (0 = off). The orbit profile's 0.2 against over-fitting "
                        "(val object IoU 0.223 -> 0.261); off with the rig, whose fixed camera gives the scale "
                        "that random focal lengths hide (docs/detection.md)")
    amp: bool = param(False, omit_default=True, help="bfloat16 autocast, channels-last, where the device does "
                      "bf16 in hardware (GPUs, CPUs with AMX / AVX-512 BF16); float32 elsewhere, where bf16 "
                      "is emulated and slower (0.14x on an AVX2-only CPU, bench/train_detector.py). The "
                      "precision used is in the summary")
    eval_every: int = param(1, help="epochs between validation passes on val (the best one is kept)")
    w_heatmap: float = param(1.0, help="weight of the centre heatmap's focal loss")
    w_category: float = param(1.0, help="weight of the category cross-entropy")
    w_center: float = param(10.0, help="disentangled corner loss, projected-centre group (per metre)")
    w_depth: float = param(10.0, help="disentangled corner loss, depth group")
    w_dims: float = param(10.0, help="disentangled corner loss, dims group")
    w_rotation: float = param(10.0, help="Chamfer corner loss, rotation group")
    w_joint: float = param(10.0, help="joint corner loss (all predicted), modulo symmetry")
    device: str = device_param()
    threads: int = threads_param()


def check(p: Params) -> None:
    if p.stem_stride not in (2, 4):
        raise ConfigError(f"train_detector.stem_stride: {p.stem_stride} is not 2 or 4")
    if p.out_stride not in (2 * p.stem_stride, 4 * p.stem_stride):
        raise ConfigError(f"train_detector.out_stride: {p.out_stride} is not 2 or 4 x stem_stride ({p.stem_stride})")
    if p.input_width % p.out_stride or p.input_height % p.out_stride:
        raise ConfigError(f"train_detector.input_width/height: {p.input_width}x{p.input_height} "
                          f"is not a multiple of out_stride {p.out_stride}")
    if len(p.widths) != 4 or len(p.blocks) != 4 or min(p.blocks) < 1:
        raise ConfigError("train_detector.widths/blocks: need 4 stage widths and 4 block counts >= 1")
    if p.epochs < 1 or p.batch_size < 2:
        raise ConfigError("train_detector: epochs must be >= 1 and batch_size >= 2")


inputs_used = extra_frames_inputs


def detector_config(p: Params, train_set) -> dict:
    """The Detector's kwargs: the architecture from ``p`` and the priors (per-class mean dims,
    virtual-depth prior) fitted on ``train_set`` (a DetectionSet)."""
    from hoi_pipeline.detection import boxes3d
    from hoi_pipeline.geometry.boxes import virtual_from_metric_depth

    f_net = train_set.K_net[:, 1, 1]
    priors = boxes3d.fit_priors(
        train_set.boxes["human_dims"], train_set.boxes["object_dims"], train_set.category,
        virtual_from_metric_depth(train_set.boxes["human_center"][:, 2], f_net),
        virtual_from_metric_depth(train_set.boxes["object_center"][:, 2], f_net))
    return {"input_size": [p.input_width, p.input_height], "stem": p.stem, "stem_stride": p.stem_stride,
            "widths": list(p.widths), "blocks": list(p.blocks), "out_stride": p.out_stride,
            "head_width": p.head_width, **priors}


def train_config(p: Params, device: str):
    """detector_training.TrainConfig from ``p``; bf16 autocast only where ``device`` has bf16 units."""
    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection import boxes3d, detector_training

    return detector_training.TrainConfig(
        epochs=p.epochs, batch_size=p.batch_size, lr=p.lr, weight_decay=p.weight_decay, flip=p.flip,
        colour_jitter=p.colour_jitter, zoom=p.zoom, amp=p.amp and checkpoints.native_bf16(device),
        eval_every=p.eval_every,
        weights=boxes3d.LossWeights(heatmap=p.w_heatmap, category=p.w_category, center=p.w_center,
                                    depth=p.w_depth, dims=p.w_dims, rotation=p.w_rotation, joint=p.w_joint))


def load_split(group, split: str, size: tuple[int, int], limit: int = -1, chunk: int = 256):
    """A dataset split as a DetectionSet at the network input size (images resized in chunks)."""
    import numpy as np

    from hoi_pipeline.detection.boxes3d import WHO, resize_images
    from hoi_pipeline.detection.detector_training import DetectionSet

    if split not in group:
        raise MissingInputError(f"dataset has no split '{split}'")
    g = group[split]
    n = g["image"].shape[0] if limit < 0 else min(limit, g["image"].shape[0])
    w, h = size
    images = np.empty((n, h, w, 3), np.uint8)
    K_net = np.empty((n, 3, 3), np.float64)
    for s in range(0, n, chunk):
        e = min(n, s + chunk)
        images[s:e], K_net[s:e] = resize_images(np.asarray(g["image"][s:e]), np.asarray(g["K"][s:e]), size)
    boxes = {f"{who}_{k}": np.asarray(g[f"{who}_box_{k}"][:n], np.float64) for who in WHO for k in ("center", "dims", "R")}
    return DetectionSet(images, K_net, boxes, np.asarray(g["category"][:n]).astype(np.int64))


def run(ctx, p: Params) -> dict:
    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection.network import Detector

    dest = ctx.output_path(CHECKPOINT)
    if p.weights:
        ckpt = checkpoints.install_weights(p.weights, dest, MODEL, lambda cfg: Detector(**cfg))
        return {"installed": p.weights, "best_epoch": ckpt["history"].get("best_epoch"),
                "val": ckpt["history"].get("best_val"), "config": ckpt["config"]}
    check(p)
    import torch

    from hoi_pipeline.detection import detector_training

    device = training_device(p)
    size = (p.input_width, p.input_height)
    data = ctx.input("dataset")
    train_set = load_split(data, "train", size, p.n_train)
    val_set = load_split(data, "val", size)
    if p.extra_frames:
        train_set = train_set.joined(load_split(ctx.input("detector_frames"), "train", size))
    if len(train_set) < 2:
        raise MissingInputError("train_detector: the dataset has fewer than 2 training frames; train on a "
                                "profile with training data, or set train_detector.weights to shipped weights")
    config = detector_config(p, train_set)
    model = seeded_module(Detector, config, p.seed)
    cfg = train_config(p, device)
    generator = torch.Generator().manual_seed(p.seed)
    if p.amp and not cfg.amp:
        ctx.log(f"amp: {device} has no bf16 units (emulated bf16 trains several times slower), so float32")
    ctx.log(f"training on {len(train_set)} frames ({len(val_set)} val) at {size[0]}x{size[1]} on {device}, "
            f"{'bf16 autocast' if cfg.amp else 'float32'}")
    state, history = detector_training.train(model, train_set, val_set, cfg, generator, device=device, log=ctx.log,
                                             state_path=ctx.scratch_path("train_state.pt"))  # a killed run resumes
    checkpoints.save_checkpoint(
        dest, model=MODEL, config=config, state=state, history=history,
        data={"dataset": ctx.input_dir("dataset").name, "train_frames": len(train_set), "val_frames": len(val_set),
              **({"detector_frames": ctx.input_dir("detector_frames").name} if p.extra_frames else {})})
    steps = max(1, history["steps"])
    return {"train_frames": len(train_set), "val_frames": len(val_set), "epochs": p.epochs,
            "best_epoch": history["best_epoch"], "val": history["best_val"], "seconds": history["seconds"],
            "seconds_per_step": round(history["seconds"] / steps, 4), "device": device,
            "precision": "bf16 autocast" if cfg.amp else "float32",
            "final_loss": history["epochs"][-1].get("loss")}


def inspect_png(folder, sample: int, png, params: Params, split: str | None = None) -> None:
    """Training curves from the checkpoint's history: the loss per epoch, and the validation mean
    3D IoU and median centre error (cm) of the human and object boxes at each evaluated epoch."""
    from pathlib import Path

    from hoi_pipeline import checkpoints
    from hoi_pipeline.viz import drawing

    epochs = checkpoints.training_history(folder, CHECKPOINT)["epochs"]
    x = checkpoints.record_series(epochs, "epoch")
    val = {(who, k): checkpoints.record_series(epochs, "val", who, k)
           for who in ("human", "object") for k in ("iou_mean", "center_err_cm_median")}
    drawing.save_charts(Path(png), [
        ("training loss", "epoch", [("loss", x, checkpoints.record_series(epochs, "loss"))]),
        ("val 3D IoU (mean)", "epoch", [(who, x, val[who, "iou_mean"]) for who in ("human", "object")]),
        ("val centre error cm (median)", "epoch", [(who, x, val[who, "center_err_cm_median"])
                                                   for who in ("human", "object")]),
    ])


export = weights_export(CHECKPOINT)
