"""Stage `train_category`: train the category head that reads each object again from a
full-resolution crop of its box (hoi_pipeline/category_refinement.py, models/category_head.py).

Reads the dataset's train split (images, K, GT object boxes, categories) and its val split, and
fits a CategoryHead to crops of the GT boxes, jittered every epoch so that they look like crops of
detected boxes; keeps the epoch with the best val accuracy. detect fuses its output with the
detector's categories (``detect.category_fusion``). With ``weights`` set it installs those
shipped weights instead of training.

Artifact:

    model.pt   checkpoint (hoi_pipeline/checkpoints.py): model "CategoryHead", config = its kwargs
               (width, n_categories, dropout, crop_size, context), history = per epoch loss and
               val accuracy, best epoch, seconds; data = the dataset artifact and frame counts
"""

from __future__ import annotations

from dataclasses import dataclass

from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param

VERSION = 1
MODEL = "CategoryHead"
CHECKPOINT = "model.pt"


@dataclass(frozen=True)
class Params:
    seed: int = 0
    weights: str = param("", path=True, help="shipped CategoryHead checkpoint to install instead of training")
    width: int = param(24, help="channels of the first stage (then 2x, 4x, 4x)")
    crop_size: int = param(48, help="crop side in pixels")
    context: float = param(1.6, help="crop side over the side of the box's projected bounding square")
    dropout: float = 0.3
    epochs: int = param(32, help="passes over the training frames, each with newly jittered crops")
    batch_size: int = 128
    lr: float = 2e-3
    weight_decay: float = 5e-4
    threads: int = param(0, hashed=False, help="torch CPU threads (0 = torch's default)")


def inputs_used(p: Params) -> tuple[str, ...]:
    """Shipped weights read nothing upstream."""
    return () if p.weights else ("dataset",)


def load_crop_set(group, split: str, chunk: int = 256):
    """A dataset split's full-resolution frames and GT object boxes (category_refinement.CropSet)."""
    import numpy as np

    from hoi_pipeline.category_refinement import CropSet

    if split not in group or "image" not in group[split]:
        raise MissingInputError(f"train_category: the dataset has no split '{split}' with images")
    g = group[split]
    n = g["image"].shape[0]
    images = np.empty(g["image"].shape, np.uint8)
    for s in range(0, n, chunk):
        images[s:s + chunk] = g["image"][s:s + chunk]
    boxes = [np.asarray(g[f"object_box_{k}"][:], np.float64) for k in ("center", "dims", "R")]
    return CropSet(images, np.asarray(g["K"][:], np.float64), *boxes, np.asarray(g["category"][:], np.int64))


def run(ctx, p: Params) -> dict:
    from hoi_pipeline import checkpoints

    dest = ctx.output_path(CHECKPOINT)
    if p.weights:
        ckpt = checkpoints.install_weights(p.weights, dest, MODEL)
        return {"installed": p.weights, "best_epoch": ckpt["history"]["best_epoch"],
                "val_accuracy": ckpt["history"]["best_val"], "config": ckpt["config"]}
    if min(p.width, p.crop_size, p.epochs) < 1 or p.batch_size < 2 or p.context <= 0:
        raise ConfigError("train_category: width, crop_size and epochs must be >= 1, batch_size >= 2, context > 0")
    import torch

    from hoi_pipeline import category_refinement
    from hoi_pipeline.detection import N_CATEGORIES
    from hoi_pipeline.models.category_head import CategoryHead

    if p.threads > 0:
        torch.set_num_threads(p.threads)
    data = ctx.input("dataset")
    train_set, val_set = load_crop_set(data, "train"), load_crop_set(data, "val")
    if len(train_set.category) < 2:
        raise MissingInputError(f"train_category: the dataset has {len(train_set.category)} training frames, fewer "
                                "than 2; train on a profile with training data, or set train_category.weights to "
                                "shipped weights")
    config = {"width": p.width, "n_categories": N_CATEGORIES, "dropout": p.dropout, "crop_size": p.crop_size,
              "context": p.context}
    with torch.random.fork_rng(devices=[]):  # seeded initialisation; the global RNG is left as it was
        torch.manual_seed(p.seed)
        model = CategoryHead(**config)
    cfg = category_refinement.TrainConfig(epochs=p.epochs, batch_size=p.batch_size, lr=p.lr, weight_decay=p.weight_decay)
    ctx.log(f"training on {len(train_set.category)} frames ({len(val_set.category)} val), "
            f"{p.crop_size} px crops, context {p.context}")
    state, history = category_refinement.train(model, train_set, val_set, cfg, p.seed, log=ctx.log)
    checkpoints.save_checkpoint(dest, model=MODEL, config=config, state=state, history=history,
                                data={"dataset": ctx.input_dir("dataset").name,
                                      "train_frames": len(train_set.category), "val_frames": len(val_set.category)})
    return {"train_frames": len(train_set.category), "val_frames": len(val_set.category), "epochs": p.epochs,
            "best_epoch": history["best_epoch"], "val_accuracy": round(history["best_val"], 4),
            "seconds": history["seconds"]}


def export(folder, fmt: str, dest, params: Params) -> int:
    """`hoi export train_category DIR --format weights`: DIR/train_category.pt and its lineage."""
    from hoi_pipeline import checkpoints

    return checkpoints.export_weights(folder, fmt, dest, CHECKPOINT)
