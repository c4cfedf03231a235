"""Stage `train_human`: train the body regressor on the dataset's synthetic frames.

With ``extra_frames`` it also trains on the train split of ``detector_frames`` (frames of other
people and shapes from another generator seed); validation stays on the dataset's val split.

From each training frame's person crop (a perspective crop around the human 3D box's projection
or the person mask's bounding box; hoi_pipeline/human/fitting.py; training: hoi_pipeline/human/regressor_training.py) the HumanRegressor
(hoi_pipeline/human/regressor.py) learns the Anny root rotation in the crop camera's
frame, the local-ref rotations of the main bones (6D), the six phenotypes and the crop's
weak-perspective camera (s, tx, ty). Targets come from the GT: root R_crop^T R_cw R_root_world,
the bones and phenotypes as stored, and the weak camera fitted to the GT body's projection in
the (jittered) crop. Losses: rotation matrices, phenotypes, camera, plus root-relative joints and
their weak-perspective 2D positions through Anny on part of each batch. The state best on val
(root-relative MPJPE, cm) is kept. With ``weights`` set it installs those shipped weights
instead of training.

Artifact:

    model.pt    checkpoint (hoi_pipeline/checkpoints.py): model "HumanRegressor", config = its
                kwargs, history = per-step losses and val scores, data = the dataset artifact,
                frame counts and the crop settings the human stage must reuse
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
MODEL = "HumanRegressor"
CHECKPOINT = "model.pt"
FORMATS = (WEIGHTS_FORMAT,)  # `hoi export` (checkpoints.export_weights)
CROP_SOURCES = ("box", "mask")


@dataclass(frozen=True)
class Params:
    seed: int = param(0, help="seed of the initial weights, the batches and the augmentation")
    weights: str = weights_param(MODEL)
    n_train: int = param(-1, help="train on at most this many training frames (-1 = all)")
    extra_frames: bool = extra_frames_param("frames of other people and shapes from another generator seed; "
                                            "the small profile's: PA-MPJPE 4.70 -> 4.62 cm, docs/human.md")
    val_frames: int = param(200, help="validate on at most this many val frames")
    input_size: int = param(96, help="crop side in pixels (a multiple of 8 x stem_stride)")
    crop_margin: float = param(1.2, help="crop side = margin x the larger side of the person's extent; the human "
                               "stage reuses it (averaging margins 1.1-1.3 at test time did not help, docs/human.md)")
    crop_source: str = param("box", help="box (human 3D box projected) | mask (person mask bounding box)")
    crop_headroom: float = param(1.3, help="pre-crops are this much wider, for crop jitter")
    width: int = param(32, help="channels of the first backbone stage (the last has 8x)")
    blocks: tuple[int, ...] = param((1, 1, 1, 1), help="basic blocks per backbone stage")
    stem_stride: int = param(4, help="stride of the stem: 2 or 4")
    hidden: int = param(512, help="width of the MLP head")
    steps: int = param(2000, help="optimisation steps (the small profile: 20,000, docs/human.md)")
    batch_size: int = param(32, help="crops per step (>= 2: BatchNorm)")
    lr: float = param(1e-3, help="AdamW learning rate at the start (cosine decay to lr_end)")
    lr_end: float = param(1e-5, help="AdamW learning rate at the last step")
    weight_decay: float = param(1e-4, help="AdamW weight decay")
    jitter_scale: float = param(0.1, help="crop half-extent x U(1 - j, 1 + j)")
    jitter_shift: float = param(0.1, help="crop centre moved by U(-j, j) x the half-extent per axis")
    colour_jitter: float = param(0.2, help="per-channel gain U(1 - c, 1 + c) and brightness shift U(-c/2, c/2)")
    flip: bool = param(True, help="mirror half the crops left-right (pose with left and right swapped); "
                       "PA-MPJPE 8.32 -> 7.90 cm on the test split of a 400-frame run (docs/human.md)")
    w_root: float = param(1.0, help="weight of the root rotation loss")
    w_bones: float = param(1.0, help="weight of the bone rotations loss")
    w_phenotypes: float = param(1.0, help="weight of the phenotypes loss")
    w_cam: float = param(1.0, help="weight of the weak-perspective camera loss")
    w_joints: float = param(1.0, help="root-relative 3D joints, keypoints, vertices through Anny (L1, metres)")
    w_joints2d: float = param(1.0, help="their weak-perspective 2D positions (L1, normalised crop units)")
    body_batch: int = param(8, help="samples per step posed through Anny for the joint losses (0 = off)")
    vertex_stride: int = param(20, help="every k-th vertex joins joints and keypoints in the weak-camera fit and "
                               "joint losses (PA-MPJPE 9.07 -> 8.32 cm with them, docs/human.md)")
    eval_every: int = param(250, help="steps between validation passes on val (the best one is kept)")
    device: str = device_param()
    threads: int = threads_param(1, "On the shared 2-core machine 2 threads made a step 13x slower than 1")


def check(p: Params) -> None:
    if p.crop_source not in CROP_SOURCES:
        raise ConfigError(f"train_human.crop_source: '{p.crop_source}' is not one of {', '.join(CROP_SOURCES)}")
    if p.stem_stride not in (2, 4) or p.input_size % (8 * p.stem_stride):
        raise ConfigError(f"train_human.input_size: {p.input_size} is not a multiple of 8 x stem_stride ({p.stem_stride})")
    if p.steps < 1 or p.batch_size < 2 or p.crop_margin <= 0 or p.crop_headroom < 1:
        raise ConfigError("train_human: steps >= 1, batch_size >= 2, crop_margin > 0 and crop_headroom >= 1 needed")


inputs_used = extra_frames_inputs


def train_config(p: Params):
    """regressor_training.TrainConfig from ``p`` (about 10 progress lines per run)."""
    from hoi_pipeline.human import regressor_training

    return regressor_training.TrainConfig(
        steps=p.steps, batch_size=p.batch_size, lr=p.lr, lr_end=p.lr_end, weight_decay=p.weight_decay,
        jitter_scale=p.jitter_scale, jitter_shift=p.jitter_shift, colour=p.colour_jitter, flip=p.flip, w_root=p.w_root,
        w_bones=p.w_bones, w_phenotypes=p.w_phenotypes, w_cam=p.w_cam, w_joints=p.w_joints,
        w_joints2d=p.w_joints2d, body_batch=p.body_batch, vertex_stride=p.vertex_stride, eval_every=p.eval_every,
        log_every=max(1, min(100, p.steps // 10)))


FIELDS = ("image", "K", "R_cw", "t_cw", "human_mask", "human_box_center", "human_box_dims", "human_box_R",
          "human_vertices", "human_joints", "human_keypoints3d", "human_root_R", "human_root_t", "human_bone_R",
          "human_phenotypes")


def load_crop_set(group, split: str, p: Params, limit: int = -1, chunk: int = 128):
    """A dataset split as a regressor_training.CropSet (pre-crops built chunk by chunk to bound memory)."""
    import numpy as np

    from hoi_pipeline.human import regressor_training

    if split not in group:
        raise MissingInputError(f"train_human: the dataset has no split '{split}'")
    g = group[split]
    missing = [f for f in FIELDS if f not in g]
    if missing:
        raise MissingInputError(f"train_human: dataset split '{split}' lacks {', '.join(missing)} (Anny ground "
                                "truth exists for synthetic data only); set train_human.weights to shipped weights")
    n = g["image"].shape[0] if limit < 0 else min(limit, g["image"].shape[0])
    parts = []
    for s in range(0, n, chunk):
        frames = {f: np.asarray(g[f][s:min(n, s + chunk)]) for f in FIELDS}
        parts.append(regressor_training.build_crop_set(frames, p.input_size, p.crop_margin, p.crop_headroom, p.crop_source,
                                            p.vertex_stride))
    if not parts:
        return None
    return regressor_training.concat_crop_sets(parts)


def run(ctx, p: Params) -> dict:
    from hoi_pipeline import checkpoints
    from hoi_pipeline.human.regressor import HumanRegressor

    dest = ctx.output_path(CHECKPOINT)
    if p.weights:
        ckpt = checkpoints.install_weights(p.weights, dest, MODEL, lambda cfg: HumanRegressor(**cfg))
        return {"installed": p.weights, "best_step": ckpt["history"].get("best_step"),
                "val_mpjpe_cm": ckpt["history"].get("best_val"), "config": ckpt["config"]}
    check(p)
    import numpy as np
    import torch

    from hoi_pipeline.human import regressor_training
    from hoi_pipeline.human.anny_body import get_body

    device = training_device(p)
    data = ctx.input("dataset")
    train = load_crop_set(data, "train", p, p.n_train)
    if p.extra_frames:
        parts = [s for s in (train, load_crop_set(ctx.input("detector_frames"), "train", p)) if s is not None]
        train = regressor_training.concat_crop_sets(parts) if parts else None
    if train is None or len(train) < 2:
        raise MissingInputError("train_human: the dataset has fewer than 2 training frames; train on a profile "
                                "with training data, or set train_human.weights to shipped weights")
    val = load_crop_set(data, "val", p, p.val_frames)
    config = {"input_size": p.input_size, "width": p.width, "blocks": list(p.blocks), "hidden": p.hidden,
              "stem_stride": p.stem_stride}
    model = seeded_module(HumanRegressor, config, p.seed)
    mean = regressor_training.mean_targets(train)
    model.set_output_bias(mean["root_6d"], mean["bones_6d"], mean["phenotypes"], mean["cam"])
    cfg = train_config(p)
    body = get_body(device) if p.body_batch > 0 or val is not None else None
    ctx.log(f"training on {len(train)} frames ({0 if val is None else len(val)} val) at {p.input_size} px on {device}")
    result = regressor_training.train_regressor(model, train, val, cfg, torch.Generator().manual_seed(p.seed), device=device,
                                     body=body, log=ctx.log, state_path=ctx.scratch_path("train_state.pt"))
    history = {"loss": result.history["loss"], "val_step": result.history["val_step"], "val": result.history["val"],
               "best_step": result.best_step, "best_val": result.best_val, "seconds": result.seconds}
    crop = {"size": p.input_size, "margin": p.crop_margin, "source": p.crop_source}
    checkpoints.save_checkpoint(
        dest, model=MODEL, config=config, state=result.best_state, history=history,
        data={"dataset": ctx.input_dir("dataset").name, "train_frames": len(train),
              "val_frames": 0 if val is None else len(val), "crop": crop,
              **({"detector_frames": ctx.input_dir("detector_frames").name} if p.extra_frames else {})})
    last = result.history["loss"][-max(1, min(50, p.steps)):]
    return {"train_frames": len(train), "val_frames": 0 if val is None else len(val), "steps": p.steps,
            "best_step": result.best_step, "val_mpjpe_cm": None if not np.isfinite(result.best_val) else round(result.best_val, 3),
            "first_loss": round(result.history["loss"][0], 4), "final_loss": round(float(np.mean(last)), 4),
            "seconds": round(result.seconds, 1), "seconds_per_step": round(result.seconds / p.steps, 4),
            "device": device}


def inspect_png(folder, sample: int, png, params: Params, split: str | None = None) -> None:
    """Training curves from the checkpoint's history: the loss per step and the validation
    root-relative MPJPE (cm) at each validation."""
    from pathlib import Path

    import numpy as np

    from hoi_pipeline import checkpoints
    from hoi_pipeline.viz import drawing

    h = checkpoints.training_history(folder, CHECKPOINT)
    drawing.save_charts(Path(png), [
        ("training loss", "step", [("loss", np.arange(1, len(h["loss"]) + 1), h["loss"])]),
        ("val MPJPE cm", "step", [("val", h["val_step"], h["val"])]),
    ])


export = weights_export(CHECKPOINT)
