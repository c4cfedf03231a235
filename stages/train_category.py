"""Stage `train_category`: train the category head that reads each object again from a
full-resolution crop of its box (hoi_pipeline/detection/category_refinement.py, detection/category_head.py).

Reads the dataset's train split (images, K, GT object boxes, categories) and its val split (with
``extra_frames`` also the train split of ``detector_frames``: frames of other shapes and people
from another generator seed; validation stays on the dataset's val split), and fits a
CategoryHead to crops of the GT boxes, jittered every epoch so that they look like crops of
detected boxes; keeps the epoch with the best val accuracy. detect fuses its output with the
detector's categories (``detect.category_fusion``). With ``weights`` set it installs those
shipped weights instead of training.

Artifact:

    model.pt   checkpoint (hoi_pipeline/checkpoints.py): model "CategoryHead", config = its kwargs
               (width, n_categories, dropout, crop_size, context), history = per epoch loss and
               val accuracy, best epoch, seconds; data = the dataset (and detector_frames) artifacts
               and the frame counts
"""

from __future__ import annotations

from dataclasses import dataclass

from hoi_pipeline.checkpoints import WEIGHTS_FORMAT
from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param
from stages._common import (device_param, extra_frames_param, seeded_module, threads_param, training_device,
                            weights_export, weights_param)

VERSION = 1
MODEL = "CategoryHead"
CHECKPOINT = "model.pt"
FORMATS = (WEIGHTS_FORMAT,)  # `hoi export` (checkpoints.export_weights)


@dataclass(frozen=True)
class Params:
    seed: int = param(0, minimum=0, help="seeds the initialisation, the crops' jitter and the batch order")
    weights: str = weights_param(MODEL)
    extra_frames: bool = extra_frames_param("frames of other shapes and people from another generator seed; the "
                                            "small profile's head trains on the 25,000 frames of both")
    width: int = param(24, minimum=1, help="channels of the first stage (then 2x, 4x, 4x)")
    # the head's three 2x2 max-pools leave a smaller crop no pixel
    crop_size: int = param(48, minimum=8, help="crop side in pixels")
    context: float = param(1.6, help="crop side over the side of the box's projected bounding square (the crop "
                           "also shows what is around the object)")
    dropout: float = param(0.3, help="dropout before the head's classifier")
    epochs: int = param(32, minimum=1, help="passes over the training frames, each with newly jittered crops")
    batch_size: int = param(128, minimum=2, help="crops per training step")
    lr: float = param(2e-3, help="the one-cycle schedule's peak learning rate (AdamW)")
    weight_decay: float = param(5e-4, minimum=0.0, help="AdamW's decoupled weight decay")
    device: str = device_param()
    threads: int = threads_param()


def check(p: Params) -> None:
    """Param values a run would refuse, before any stage runs (Runner._check_params)."""
    if not p.context > 0:
        raise ConfigError(f"train_category.context: {p.context} must be > 0")
    if not 0.0 <= p.dropout < 1.0:
        raise ConfigError(f"train_category.dropout: {p.dropout} is not in [0, 1)")
    if not p.lr > 0:
        raise ConfigError(f"train_category.lr: {p.lr} must be > 0")


def inputs_used(p: Params) -> tuple[str, ...]:
    """Shipped weights read nothing upstream; detector_frames is read only for extra_frames."""
    if p.weights:
        return ()
    return ("dataset", "detector_frames") if p.extra_frames else ("dataset",)


def train_config(p: Params):
    """category_refinement.TrainConfig of these params (the one source of their values)."""
    from hoi_pipeline.detection import category_refinement

    return category_refinement.TrainConfig(epochs=p.epochs, batch_size=p.batch_size, lr=p.lr,
                                           weight_decay=p.weight_decay)


def run(ctx, p: Params) -> dict:
    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection.category_head import CategoryHead

    check(p)
    dest = ctx.output_path(CHECKPOINT)
    if p.weights:
        ckpt = checkpoints.install_weights(p.weights, dest, MODEL, lambda cfg: CategoryHead(**cfg))
        from hoi_pipeline.detection.boxes3d import N_CATEGORIES

        if ckpt["config"].get("n_categories") != N_CATEGORIES:  # detect fuses its scores with the detector's
            raise MissingInputError(f"{p.weights}: CategoryHead for {ckpt['config'].get('n_categories')} categories; "
                                    f"the detector and the dataset have {N_CATEGORIES}")
        return {"installed": p.weights, "best_epoch": ckpt["history"].get("best_epoch"),
                "val_accuracy": ckpt["history"].get("best_val"), "config": ckpt["config"]}
    from hoi_pipeline.detection import category_refinement
    from hoi_pipeline.detection.boxes3d import N_CATEGORIES

    device = training_device(p)
    data = ctx.input("dataset")
    train_splits = [("the dataset", data, "train")]
    if p.extra_frames:
        train_splits.append(("detector_frames", ctx.input("detector_frames"), "train"))
    train_set = category_refinement.load_crop_set(train_splits)
    val_set = category_refinement.load_crop_set([("the dataset", data, "val")])
    if len(train_set.category) < 2:
        raise MissingInputError(f"train_category: the dataset has {len(train_set.category)} training frames, fewer "
                                "than 2; train on a profile with training data, or set train_category.weights to "
                                "shipped weights")
    config = {"width": p.width, "n_categories": N_CATEGORIES, "dropout": p.dropout, "crop_size": p.crop_size,
              "context": p.context}
    model = seeded_module(CategoryHead, config, p.seed)
    cfg = train_config(p)
    ctx.log(f"training on {len(train_set.category)} frames ({len(val_set.category)} val), "
            f"{p.crop_size} px crops, context {p.context}")
    ctx.log(f"device {device}")
    state, history = category_refinement.train(model, train_set, val_set, cfg, p.seed, log=ctx.log,
                                               state_path=ctx.scratch_path("train_state.pt"), device=device)
    checkpoints.save_checkpoint(dest, model=MODEL, config=config, state=state, history=history,
                                data={"dataset": ctx.input_dir("dataset").name,
                                      **({"detector_frames": ctx.input_dir("detector_frames").name}
                                         if p.extra_frames else {}),
                                      "train_frames": len(train_set.category), "val_frames": len(val_set.category)})
    return {"train_frames": len(train_set.category), "val_frames": len(val_set.category), "epochs": p.epochs,
            "best_epoch": history["best_epoch"], "val_accuracy": round(history["best_val"], 4),
            "seconds": history["seconds"]}


def inspect_png(folder, sample: int, png, params: Params, split: str | None = None) -> None:
    """Training curves from the checkpoint's history: the loss and the validation accuracy (on
    crops of the GT boxes) per epoch."""
    from pathlib import Path

    from hoi_pipeline import checkpoints
    from hoi_pipeline.viz import drawing

    epochs = checkpoints.training_history(folder, CHECKPOINT)["epochs"]
    x = checkpoints.record_series(epochs, "epoch")
    drawing.save_charts(Path(png), [
        ("training loss", "epoch", [("loss", x, checkpoints.record_series(epochs, "loss"))]),
        ("val accuracy", "epoch", [("accuracy", x, checkpoints.record_series(epochs, "val_accuracy"))]),
    ])


export = weights_export(CHECKPOINT)
