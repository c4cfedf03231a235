"""The object's category read again from a full-resolution crop of its box, and fused with the
detector's.

Why. The detector reads the whole image at its network size (160 x 120 on the small profile), where
a held object is a few cells wide; it names the category of two objects in three on the small
test split, and decode's shape prior is conditioned on that category. A second network (Cube
R-CNN's second stage reads its RoIs the same way) reads a square crop of the image around the
detected box at the image's own resolution (object_crops), and detect multiplies the two
networks' category distributions, each raised to a weight: ``log p = a log p_crop + (1 - a) log
p_detector``, renormalised (``detect.category_fusion`` = a).

Training (stages/train_category): crops of the GT boxes of the training frames, every epoch
jittered anew (centre and side: a detected box is not where the GT box is), mirrored at random,
with random brightness and colour; cross-entropy with label smoothing; the epoch with the best
accuracy on the val split's (jittered, seeded) crops is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.progress import rate_and_eta


@dataclass(frozen=True)
class TrainConfig:
    """The loop's settings: the first four from train_category's Params (stages/train_category.py
    train_config), the rest the loop's own."""

    epochs: int
    batch_size: int
    lr: float  # one-cycle peak
    weight_decay: float
    label_smoothing: float = 0.05
    jitter_shift: float = 0.08  # crop centre: N(0, this) x side, each image axis
    jitter_scale: float = 0.12  # crop side: x exp(N(0, this))
    brightness: float = 0.2  # x U(1 - b/2, 1 + b/2) per crop
    colour: float = 0.1  # + U(-c/2, c/2) per channel and crop (input units: [-0.5, 0.5])


@dataclass(frozen=True)
class CropSet:
    """Full-resolution frames and their object boxes: images (N, H, W, 3) uint8, K (N, 3, 3),
    centre, dims (N, 3) m, R (N, 3, 3), category (N,) int64."""

    images: np.ndarray
    K: np.ndarray
    centre: np.ndarray
    dims: np.ndarray
    R: np.ndarray
    category: np.ndarray

    def crops(self, size: int, context: float, rng: np.random.Generator | None = None,
              cfg: TrainConfig | None = None) -> np.ndarray:
        """(N, size, size, 3) uint8 crops of every frame's box; with ``rng`` jittered by ``cfg``'s
        jitter_shift and jitter_scale (training)."""
        from hoi_pipeline.detection.object_crops import crop_images, crop_squares

        jitter = (cfg.jitter_shift, cfg.jitter_scale) if rng is not None else ()
        squares = crop_squares(self.centre, self.dims, self.R, self.K, context, rng, *jitter)
        return crop_images(self.images, squares, size)


def load_crop_set(splits, chunk: int = 256) -> CropSet:
    """The full-resolution frames and GT object boxes of one or more dataset splits, in order, as
    one :class:`CropSet` (what train_category trains and validates on).

    Args:
        splits: (name, zarr group of a dataset artifact, split) triples; name is what an error
            calls the artifact. The images are copied chunk by chunk into one preallocated array,
            so that joining 25,000 frames does not hold them twice.
    """
    for name, group, split in splits:
        if split not in group or "image" not in group[split]:
            raise MissingInputError(f"train_category: {name} has no split '{split}' with images")
    parts = [group[split] for _, group, split in splits]
    shapes = {g["image"].shape[1:] for g in parts}
    if len(shapes) > 1:
        raise ConfigError(f"train_category: the training frames differ in image size (H, W, 3) {sorted(shapes)}; "
                          "give detector_frames the dataset's image_width and image_height")
    images = np.empty((sum(g["image"].shape[0] for g in parts), *shapes.pop()), np.uint8)
    at = 0
    for g in parts:
        for s in range(0, g["image"].shape[0], chunk):
            block = g["image"][s:s + chunk]
            images[at:at + len(block)] = block
            at += len(block)

    def field(key, dtype):
        return np.concatenate([np.asarray(g[key][:], dtype) for g in parts])

    boxes = [field(f"object_box_{k}", np.float64) for k in ("center", "dims", "R")]
    return CropSet(images, field("K", np.float64), *boxes, field("category", np.int64))


def accuracy(model, crops, category) -> float:
    """Share of crops whose most likely category (flip-averaged: models.category_head.log_probs)
    is ``category``; model put back in training mode."""
    from hoi_pipeline.detection.category_head import log_probs

    model.eval()
    got = log_probs(model, crops).argmax(1).cpu().numpy()
    model.train()
    return float((got == np.asarray(category)).mean()) if len(got) else 0.0


def train(model, train_set: CropSet, val_set: CropSet, cfg: TrainConfig, seed: int, log=print,
          state_path=None, device: str = "cpu") -> tuple[dict, dict]:
    """Fit a CategoryHead (detection/category_head.py) to the categories of crops of ``train_set``'s
    boxes; keep the epoch with the best val accuracy (the last when ``val_set`` is empty). Seeded (crops, order, augmentation, dropout);
    the global torch RNG is left as it was.

    Args:
        state_path: where the loop saves its state after every epoch (model, optimiser, schedule,
            both random generators, best state, history); a state found there is resumed from,
            which ends with the same bytes as a run straight through. The caller keys the path by
            everything that shapes the run (the stage passes a file in its partial folder).
        device: where the network runs; the crops, their order and their augmentation are drawn
            on the CPU whatever it is, so a GPU run sees the same batches.

    Returns:
        (best state_dict on the CPU, history: per epoch {epoch, loss, val_accuracy}; best_epoch, best_val, seconds).
    """
    import json
    import time

    import torch
    from torch.nn import functional as F

    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection.category_head import to_input

    size, context = model.crop_size, model.context
    model.to(device)
    rng = np.random.default_rng(seed)
    val_crops = val_set.crops(size, context, np.random.default_rng(seed + 1), cfg)
    n = len(train_set.category)
    steps_per_epoch = max(1, n // cfg.batch_size)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, cfg.lr, total_steps=cfg.epochs * steps_per_epoch)
    labels = torch.as_tensor(np.asarray(train_set.category, np.int64)).to(device)
    history = {"epochs": [], "best_epoch": 0, "best_val": -1.0}
    best_state, t0, first, elapsed = None, time.perf_counter(), 1, 0.0
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        resumed = checkpoints.load_train_state(state_path)
        if resumed is not None:
            model.load_state_dict(resumed["model"])
            opt.load_state_dict(resumed["optimizer"])
            sched.load_state_dict(resumed["schedule"])
            rng.bit_generator.state = json.loads(resumed["crop_rng"])  # JSON: its 128-bit ints load safely
            torch.set_rng_state(resumed["torch_rng"])
            history, best_state, elapsed = resumed["history"], resumed["best_state"], resumed["seconds"]
            first = resumed["epoch"] + 1
            log(f"resuming after epoch {resumed['epoch']} of {cfg.epochs} ({state_path})")
        model.train()
        for epoch in range(first, cfg.epochs + 1):
            crops = train_set.crops(size, context, rng, cfg)
            order = torch.randperm(n)
            total = 0.0
            for k in range(steps_per_epoch):
                idx = order[k * cfg.batch_size:(k + 1) * cfg.batch_size]
                x = to_input(crops[idx.numpy()])
                flip = torch.rand(len(x)) < 0.5
                x[flip] = x[flip].flip(3)
                x = x * (1 + cfg.brightness * (torch.rand(len(x), 1, 1, 1) - 0.5)) + cfg.colour * (torch.rand(len(x), 3, 1, 1) - 0.5)
                loss = F.cross_entropy(model(x.to(device)), labels[idx.to(device)], label_smoothing=cfg.label_smoothing)
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
                total += float(loss.detach())
            val = accuracy(model, val_crops, val_set.category)
            history["epochs"].append({"epoch": epoch, "loss": total / steps_per_epoch, "val_accuracy": val})
            log(f"epoch {epoch}: loss {total / steps_per_epoch:.4f}, val accuracy {val:.3f}, "
                + rate_and_eta(epoch, cfg.epochs, elapsed + time.perf_counter() - t0, "epochs"))
            if val > history["best_val"] or not len(val_set.category):  # no val frames: the last epoch
                history["best_val"], history["best_epoch"] = val, epoch
                best_state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
            if state_path is not None:
                checkpoints.save_train_state(state_path, {
                    "epoch": epoch, "seconds": elapsed + time.perf_counter() - t0, "model": model.state_dict(),
                    "optimizer": opt.state_dict(), "schedule": sched.state_dict(),
                    "crop_rng": json.dumps(rng.bit_generator.state), "torch_rng": torch.get_rng_state(),
                    "history": history, "best_state": best_state})
    history["seconds"] = round(elapsed + time.perf_counter() - t0, 2)
    model.eval()
    return best_state, history


def fuse(detector_scores, crop_log_probs, weight: float) -> np.ndarray:
    """The fused category distribution: softmax(weight log p_crop + (1 - weight) log p_detector).

    Args:
        detector_scores: (N, C) the detector's softmax. crop_log_probs: (N, C) the head's
            log-probabilities. weight: in [0, 1] (0: the detector's, 1: the head's).

    Returns:
        (N, C) float32, rows summing to 1.
    """
    logits = weight * np.asarray(crop_log_probs, np.float64) + (1.0 - weight) * np.log(
        np.clip(np.asarray(detector_scores, np.float64), 1e-12, None))
    logits -= logits.max(1, keepdims=True)
    p = np.exp(logits)
    return (p / p.sum(1, keepdims=True)).astype(np.float32)


def crop_head_log_probs(ckpt: dict, group, centre, dims, R, chunk: int = 256) -> np.ndarray:
    """train_category's head on crops of the boxes in the full-resolution images of a dataset split.

    Args:
        ckpt: a CategoryHead checkpoint (checkpoints.load_checkpoint).
        group: the split's data.zarr group (its "image" and "K" are read ``chunk`` frames at a time).
        centre, dims: (N, 3) the boxes' centres and side lengths, camera frame, m.
        R: (N, 3, 3) their rotations, box -> camera.

    Returns:
        (N, C) float32 log-probabilities over the categories.
    """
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


def refine(detector_scores, crop_log_probs, dims_per_class, weight: float) -> dict:
    """detect's category and object box dims with the crop head fused in (detect.category_fusion).

    Args:
        detector_scores: (N, C) the detector's softmax. crop_log_probs: (N, C) the head's
            log-probabilities (:func:`crop_head_log_probs`). dims_per_class: (N, C, 3) the side
            lengths (m) the detector gives the box as each category. weight: :func:`fuse`'s.

    Returns:
        {"category_scores" (N, C) float32: the fused distribution, "category" (N,) int16: its
        argmax, "dims" (N, 3) float64: the box dims' expectation under it (boxes3d.expected_dims;
        the box's centre and rotation stay the detector's)}.
    """
    from hoi_pipeline.detection.boxes3d import expected_dims

    fused = fuse(detector_scores, crop_log_probs, weight)
    return {"category_scores": fused, "category": fused.argmax(1).astype(np.int16),
            "dims": expected_dims(np.asarray(dims_per_class, np.float64), fused)}
