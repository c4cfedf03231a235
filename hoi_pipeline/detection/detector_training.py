"""Training of the 3D box detector (the library behind the `train_detector` stage).

- :class:`DetectionSet`: one split at the network input size, in memory.
- Augmentation, all seeded by one torch.Generator: left-right flips (:func:`flip_batch`: the
  images, the intrinsics and the boxes mirrored together), zoom about a point with K following
  (:func:`zoom_batch`, so the 3D boxes stay) and colour jitter.
- :func:`train`: AdamW, warm-up + cosine, the losses of hoi_pipeline.detection.boxes3d; the state
  with the best validation score
  (:func:`hoi_pipeline.detection.boxes3d.val_score`) is kept, and the loop can save its state after every
  epoch and resume from it exactly.

Units: metres, camera frame (OpenCV); pixels at the network input resolution ("net" pixels).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from hoi_pipeline import checkpoints
from hoi_pipeline.detection.boxes3d import (
    WHO,
    LossWeights,
    detection_loss,
    evaluate,
    network_input,
    predict,
    resize_images,
    val_score,
)
from hoi_pipeline.engine.progress import rate_and_eta


@dataclass
class DetectionSet:
    """One split at the network input size, in memory.

    images (N, h, w, 3) uint8; K_net (N, 3, 3) float64; {who}_center/dims (N, 3) and {who}_R
    (N, 3, 3) float64 camera frame, metres; category (N,) int.
    """

    images: np.ndarray
    K_net: np.ndarray
    boxes: dict
    category: np.ndarray

    def __len__(self) -> int:
        return len(self.images)

    @classmethod
    def from_arrays(cls, images, K, boxes: dict, category, size: tuple[int, int]) -> "DetectionSet":
        """Resize full-size images and their K to the network size (boxes stay: camera frame)."""
        imgs, K_net = resize_images(images, K, size)
        return cls(imgs, K_net, {k: np.asarray(v, np.float64) for k, v in boxes.items()}, np.asarray(category).astype(np.int64))

    def gt(self) -> dict:
        return {**self.boxes, "category": self.category}

    def joined(self, other: "DetectionSet") -> "DetectionSet":
        """This set's frames, then the other's (both at the same network input size)."""
        return DetectionSet(np.concatenate([self.images, other.images]), np.concatenate([self.K_net, other.K_net]),
                            {k: np.concatenate([self.boxes[k], other.boxes[k]]) for k in self.boxes},
                            np.concatenate([self.category, other.category]))


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings of :func:`train`. The fields without a default are the
    train_detector stage's params (stages/train_detector.py: train_config builds this from them,
    and its Params hold their defaults and reasons); the rest are the loop's own."""

    epochs: int
    batch_size: int
    lr: float
    weight_decay: float
    flip: bool
    colour_jitter: float
    zoom: float
    amp: bool
    eval_every: int
    weights: LossWeights
    warmup_frac: float = 0.03
    channels_last: bool = True  # NHWC on the CPU (always with amp); off only to measure against
    radius: int = 1


def _batch_tensors(data: DetectionSet, idx: np.ndarray, device: str) -> dict:
    import torch

    out = {"images": torch.from_numpy(data.images[idx]).to(device),
           "K_net": torch.from_numpy(data.K_net[idx]).float().to(device),
           "category": torch.from_numpy(data.category[idx]).long().to(device)}
    for who in WHO:
        out[f"{who}_centre"] = torch.from_numpy(data.boxes[f"{who}_center"][idx]).float().to(device)
        out[f"{who}_dims"] = torch.from_numpy(data.boxes[f"{who}_dims"][idx]).float().to(device)
        out[f"{who}_R"] = torch.from_numpy(data.boxes[f"{who}_R"][idx]).float().to(device)
    return out


def flip_batch(batch: dict, flip) -> dict:
    """Mirror the images with ``flip`` (B,) bool left-right, and everything with them (torch).

    Image column u -> w - 1 - u, so cx -> w - 1 - cx; a box (c, d, R) becomes (F c, d, F R F)
    with F = diag(-1, 1, 1): the same corners mirrored (F R F is a rotation again, and the box's
    front stays its front).
    """
    import torch

    out = dict(batch)
    f = flip[:, None, None]
    out["images"] = torch.where(f[..., None], batch["images"].flip(2), batch["images"])
    K = batch["K_net"].clone()
    w = batch["images"].shape[2]
    K[:, 0, 2] = torch.where(flip, (w - 1) - K[:, 0, 2], K[:, 0, 2])
    out["K_net"] = K
    F_ = torch.diag(torch.tensor([-1.0, 1.0, 1.0], device=K.device))
    for who in WHO:
        c = batch[f"{who}_centre"]
        out[f"{who}_centre"] = torch.where(flip[:, None], c * F_.diagonal(), c)
        R = batch[f"{who}_R"]
        out[f"{who}_R"] = torch.where(f, F_ @ R @ F_, R)
    return out


def zoom_batch(batch: dict, scale, centre) -> dict:
    """Zoom the images by ``scale`` (B,) about the pixels ``centre`` (B, 2), and K with them (torch).

    A pixel u goes to u' = s (u - c) + c, so K' = A K with A = [[s, 0, (1 - s) c_u], [0, s,
    (1 - s) c_v], [0, 0, 1]]: the same camera with a longer (s > 1) or shorter focal length, so
    the 3D boxes do not change; the regression targets (projected centres, virtual depth) follow
    from K' by construction. Pixels from outside the image are black. Bilinear resampling.
    """
    import torch
    import torch.nn.functional as F

    images = batch["images"]
    b, h, w, _ = images.shape
    s = scale.to(images.device, torch.float32)
    c = centre.to(images.device, torch.float32)
    A = torch.zeros(b, 3, 3, device=images.device)
    A[:, 0, 0] = A[:, 1, 1] = s
    A[:, :2, 2] = (1 - s[:, None]) * c
    A[:, 2, 2] = 1
    # output pixel u' samples the input at u = (u' - c) / s + c; align_corners=True puts pixel
    # centre i at -1 + 2 i / (n - 1), the convention of flip_batch's w - 1 - u
    u = torch.arange(w, device=images.device, dtype=torch.float32)
    v = torch.arange(h, device=images.device, dtype=torch.float32)
    src_u = (u[None] - c[:, :1]) / s[:, None] + c[:, :1]                     # (B, w)
    src_v = (v[None] - c[:, 1:]) / s[:, None] + c[:, 1:]                     # (B, h)
    grid = torch.stack([(2 * src_u / (w - 1) - 1)[:, None, :].expand(b, h, w),
                        (2 * src_v / (h - 1) - 1)[:, :, None].expand(b, h, w)], -1)
    warped = F.grid_sample(images.permute(0, 3, 1, 2).float(), grid, mode="bilinear", padding_mode="zeros",
                           align_corners=True)
    out = dict(batch)
    out["images"] = warped.round().clamp(0, 255).to(images.dtype).permute(0, 2, 3, 1).contiguous()
    out["K_net"] = A @ batch["K_net"]
    return out


def _random_zoom(batch: dict, amount: float, generator) -> dict:
    """Zoom each image by exp(U(-amount, amount)) about a uniform point of its central half."""
    import torch

    if amount <= 0:
        return batch
    b, h, w, _ = batch["images"].shape
    scale = torch.exp((torch.rand(b, generator=generator) * 2 - 1) * amount)
    centre = (torch.rand(b, 2, generator=generator) * 0.5 + 0.25) * torch.tensor([w - 1.0, h - 1.0])
    return zoom_batch(batch, scale, centre)


def _colour_jitter(x, amount: float, generator):
    """Brightness, contrast and per-channel gain jitter of the RGB channels of x (B, 5, h, w)."""
    import torch

    if amount <= 0:
        return x
    b = x.shape[0]

    def u(*shape):
        return (torch.rand(*shape, generator=generator) * 2 - 1).to(x.device) * amount

    rgb = x[:, :3] + 0.5
    mean = rgb.mean((1, 2, 3), keepdim=True)
    rgb = (rgb - mean) * (1 + u(b, 1, 1, 1)) + mean * (1 + u(b, 1, 1, 1))
    rgb = rgb * (1 + 0.5 * u(b, 3, 1, 1))
    return torch.cat([rgb.clamp(0, 1) - 0.5, x[:, 3:]], 1)


def forward(model, x, amp: bool = False, channels_last: bool = False) -> dict:
    """The Detector's raw outputs for x (B, 5, h, w), float32.

    ``channels_last`` feeds x in NHWC layout (the model should be converted too): oneDNN's CPU
    convolutions are faster so, 1.19x per float32 training step of the small-profile network on
    an AVX2-only CPU (bench/train_detector.py). With ``amp`` the network runs under bfloat16
    autocast, always channels-last (2.2x faster than float32 on a CPU with AMX / AVX-512 BF16;
    slower on one without), and its outputs are cast back, so that the decoding and the losses
    stay in float32."""
    import torch

    if amp or channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    if not amp:
        return model(x)
    with torch.autocast(x.device.type, dtype=torch.bfloat16):
        out = model(x)
    return {k: v.float() for k, v in out.items()}


def _cpu_state(model) -> dict:
    """A detached CPU copy of the model's state, in the default (NCHW) layout whatever the
    training layout, so that checkpoints do not depend on ``amp``'s channels-last."""
    return {k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()}


def train(model, train_set: DetectionSet, val_set: DetectionSet | None, cfg: TrainConfig, generator,
          device: str = "cpu", log: Callable[[str], None] = print, state_path=None) -> tuple[dict, dict]:
    """Train the detector; keep the state with the best validation score.

    Args:
        model: a Detector (moved to ``device``).
        train_set, val_set: the splits; without a val set the last state is kept.
        cfg: optimisation settings; generator: torch.Generator (CPU) for order and augmentation.
        state_path: where the loop saves its state after every epoch (model, optimiser,
            generator, best state, history); a state found there is resumed from, which
            continues the run exactly as if it had not been stopped. The caller keys the path by everything that
            shapes the run (the stage passes a file in its partial folder, named by its key).

    Returns:
        (best state dict on the CPU, history {"epochs": [...], "best_epoch", "best_val",
        "seconds", "steps"}).
    """
    import torch

    model.to(device)
    # oneDNN's convolutions want NHWC: on the CPU in float32 too (not assumed for CUDA float32)
    channels_last = cfg.amp or (cfg.channels_last and torch.device(device).type == "cpu")
    if channels_last:
        model.to(memory_format=torch.channels_last)
    n = len(train_set)
    steps_per_epoch = max(1, math.ceil(n / cfg.batch_size))
    total_steps = cfg.epochs * steps_per_epoch
    warmup = max(1, int(cfg.warmup_frac * total_steps))
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)

    def lr_at(step: int) -> float:
        if step < warmup:
            return cfg.lr * (step + 1) / warmup
        t = (step - warmup) / max(1, total_steps - warmup)
        return cfg.lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * t)))

    history: dict = {"epochs": [], "best_epoch": None, "best_val": None, "steps": total_steps}
    best_state, best = None, -math.inf
    start, step, elapsed = 0, 0, 0.0
    resumed = checkpoints.load_train_state(state_path)
    if resumed is not None:
        model.load_state_dict(resumed["model"])
        opt.load_state_dict(resumed["optimizer"])
        generator.set_state(resumed["generator"])
        start, step, elapsed = resumed["epoch"], resumed["step"], resumed["seconds"]
        best_state, best, history = resumed["best_state"], resumed["best"], resumed["history"]
        log(f"resuming after epoch {start} of {cfg.epochs} ({state_path})")
    t0 = time.perf_counter()
    for epoch in range(start, cfg.epochs):
        model.train()
        order = torch.randperm(n, generator=generator).numpy()
        sums: dict[str, float] = {}
        te = time.perf_counter()
        for s in range(0, n, cfg.batch_size):
            idx = order[s:s + cfg.batch_size]
            if len(idx) < 2:  # BatchNorm needs two samples
                continue
            batch = _batch_tensors(train_set, idx, device)
            if cfg.flip:
                batch = flip_batch(batch, (torch.rand(len(idx), generator=generator) < 0.5).to(device))
            batch = _random_zoom(batch, cfg.zoom, generator)
            x = _colour_jitter(network_input(batch["images"], batch["K_net"]), cfg.colour_jitter, generator)
            for g in opt.param_groups:
                g["lr"] = lr_at(step)
            loss, parts = detection_loss(forward(model, x, cfg.amp, channels_last), batch, model, cfg.weights, cfg.radius)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            step += 1
            for k, v in {"loss": float(loss.detach()), **parts}.items():
                sums[k] = sums.get(k, 0.0) + v * len(idx)
        record = {"epoch": epoch + 1, "seconds": round(time.perf_counter() - te, 2),
                  **{k: v / n for k, v in sums.items()}}
        last = epoch + 1 == cfg.epochs
        if val_set is not None and len(val_set) and ((epoch + 1) % max(1, cfg.eval_every) == 0 or last):
            summary, _ = evaluate(predict(model, val_set.images, val_set.K_net, device=device), val_set.gt())
            record["val"] = {w: {k: summary[w][k] for k in ("iou_mean", "center_err_cm_median", "rot_err_deg_median")}
                             for w in WHO}
            record["val"]["category_accuracy"] = summary["category_accuracy"]
            score = val_score(summary)
            record["val_score"] = score
            if score > best:
                best, best_state = score, _cpu_state(model)
                history["best_epoch"], history["best_val"] = epoch + 1, record["val"]
        history["epochs"].append(record)
        if state_path is not None:
            checkpoints.save_train_state(state_path, {
                "epoch": epoch + 1, "step": step, "seconds": elapsed + time.perf_counter() - t0,
                "model": model.state_dict(), "optimizer": opt.state_dict(), "generator": generator.get_state(),
                "best_state": best_state, "best": best, "history": history})
        msg = (f"epoch {epoch + 1}/{cfg.epochs} loss {record.get('loss', float('nan')):.4f} ({record['seconds']:.0f} s; "
               + rate_and_eta(epoch + 1, cfg.epochs, elapsed + time.perf_counter() - t0, "epochs") + ")")
        if "val" in record:
            v = record["val"]
            msg += (f" val IoU obj {v['object']['iou_mean']:.3f} hum {v['human']['iou_mean']:.3f}"
                    f" centre obj {v['object']['center_err_cm_median']:.1f} cm cat {v['category_accuracy']:.2f}")
        log(msg)
    if best_state is None:
        best_state = _cpu_state(model)
        history["best_epoch"] = cfg.epochs
    history["seconds"] = round(elapsed + time.perf_counter() - t0, 1)
    return best_state, history
