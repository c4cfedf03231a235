"""Training of the body regressor: crop sets, jittered batches, losses, the loop and its metrics.

The library behind the `train_human` stage. Frames, crops and cameras follow
hoi_pipeline/human/fitting.py (docs/CONVENTIONS.md, docs/human.md): a :class:`CropSet` keeps a
wider pre-crop of each frame and its camera-frame ground truth; :func:`sample_batch` cuts
jittered crops from it (with left-right flips through :func:`fitting.mirror_maps`);
:func:`train_regressor` runs AdamW with an optional EMA of the weights, keeps the state with the
best validation error and can resume from a saved state exactly.

Arrays are numpy unless a function says torch; torch functions work on any device.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from hoi_pipeline import checkpoints
from hoi_pipeline.engine.progress import rate_and_eta
from hoi_pipeline.evaluation.body_metrics import mpjpe
from hoi_pipeline.human.fitting import (
    MIRROR,
    Crop,
    MirrorMaps,
    camera_frame_root,
    crop_about_ray,
    crop_targets,
    frame_crop_points,
    mirror_maps,
    perspective_crop,
    pose_in_frame,
    target_points,
    warp_crop,
    weak_project,
)


@dataclass
class CropSet:
    """Training material: per frame a pre-crop (wider than the network crop, so that jittered
    crops can be cut from it) and the camera-frame ground truth.

    images (N, P, P, 3) uint8; crops: N pre-crop Crop objects (K_image = the real K);
    half_extent (N,) of the network crop inside each pre-crop; root_R (N, 3, 3), root_t (N, 3)
    camera frame; bone_R (N, J, 3, 3); phenotypes (N, 6); joints (N, J, 3) camera frame;
    points (N, M, 3) float32 camera frame: target_points() of the GT body, which the weak camera
    targets are fitted to.
    """

    images: np.ndarray
    crops: list
    half_extent: np.ndarray
    root_R: np.ndarray
    root_t: np.ndarray
    bone_R: np.ndarray
    phenotypes: np.ndarray
    joints: np.ndarray
    points: np.ndarray

    def __len__(self) -> int:
        return len(self.crops)


def build_crop_set(frames: dict, size: int, margin: float, headroom: float, source: str = "box",
                   vertex_stride: int = 20) -> CropSet:
    """Pre-crops of frames given as arrays (a dict of the dataset split's fields, numpy).

    Each pre-crop is the perspective crop with margin x headroom at side ceil(size x headroom)
    rounded to even; the network crop is its centre with half-extent 1 / headroom of it.
    """
    n = len(frames["K"])
    P = int(2 * math.ceil(size * headroom / 2))
    images = np.empty((n, P, P, 3), np.uint8)
    crops, half = [], np.empty(n)
    for i in range(n):
        pts = frame_crop_points(frames, i, source)
        c = perspective_crop(pts, frames["K"][i], P, margin * headroom)
        images[i] = warp_crop(np.asarray(frames["image"][i]), c)
        crops.append(c)
        half[i] = P / (2 * c.K[0, 0]) / headroom
    root_R, root_t = camera_frame_root(frames["human_root_R"].astype(np.float64), frames["human_root_t"].astype(np.float64),
                                       frames["R_cw"].astype(np.float64), frames["t_cw"].astype(np.float64))
    points = target_points(frames["human_joints"], frames["human_keypoints3d"], frames["human_vertices"],
                           vertex_stride).astype(np.float32)
    return CropSet(images, crops, half, root_R, root_t, frames["human_bone_R"].astype(np.float64),
                   frames["human_phenotypes"].astype(np.float64), frames["human_joints"].astype(np.float64), points)


def concat_crop_sets(sets: list) -> CropSet:
    """One CropSet of several (e.g. built chunk by chunk), in order."""
    return CropSet(images=np.concatenate([s.images for s in sets]), crops=[c for s in sets for c in s.crops],
                   **{k: np.concatenate([getattr(s, k) for s in sets])
                      for k in ("half_extent", "root_R", "root_t", "bone_R", "phenotypes", "joints", "points")})


@dataclass(frozen=True)
class TrainConfig:
    """Training schedule, augmentation and loss weights: train_human's params, which hold their
    defaults and reasons (stages/train_human.py: train_config builds this from them)."""

    steps: int
    batch_size: int
    lr: float
    lr_end: float
    weight_decay: float
    jitter_scale: float  # crop half-extent x U(1 - j, 1 + j)
    jitter_shift: float  # crop centre moved by U(-j, j) x half-extent per axis
    colour: float  # per-channel gain U(1 - c, 1 + c), brightness shift U(-c/2, c/2)
    flip: bool  # mirror half the crops left-right (image, pose with L/R swapped, camera)
    w_root: float
    w_bones: float
    w_phenotypes: float
    w_cam: float
    w_joints: float  # root-relative 3D target points through Anny (metres, L1)
    w_joints2d: float  # their weak-perspective 2D positions (normalised crop coords, L1)
    vertex_stride: int  # of the target points (build_crop_set's)
    body_batch: int  # samples per step posed through Anny for the joint losses; 0 = off
    eval_every: int
    log_every: int = 50


def sample_batch(data: CropSet, index: np.ndarray, size: int, jitter: bool, cfg: TrainConfig,
                 generator, mirror: MirrorMaps | None = None) -> tuple[np.ndarray, dict]:
    """Network crops (B, S, S, 3) uint8 and targets (dict of float64 arrays) for frames ``index``.

    With ``jitter`` the crop's scale and centre are drawn from the torch ``generator``; targets
    follow the jittered crop exactly (its rotation and weak camera). With ``jitter``, cfg.flip and
    ``mirror``, half the samples are mirrored: the crop flipped left-right, the root rotation
    M R M, the bones M D M with left and right swapped, tx negated, the target points' x negated
    and ``point_index`` naming, for each target point, the predicted point it must match (the
    mirror's joint, keypoint or vertex).
    """
    import torch

    B = len(index)
    u = torch.rand(B, 4, generator=generator, dtype=torch.float64).numpy() * 2 - 1 if jitter else np.zeros((B, 4))
    flips = (u[:, 3] > 0) if (jitter and cfg.flip and mirror is not None) else np.zeros(B, bool)
    crops_u8 = np.empty((B, size, size, 3), np.uint8)
    root6, cams, Rs = np.empty((B, 3, 3)), np.empty((B, 3)), []
    points = np.empty((B,) + data.points.shape[1:], np.float32)
    for b, i in enumerate(index):
        pre = data.crops[i]
        h = data.half_extent[i] * (1 + cfg.jitter_scale * u[b, 0])
        d = np.array([cfg.jitter_shift * u[b, 1] * data.half_extent[i], cfg.jitter_shift * u[b, 2] * data.half_extent[i], 1.0])
        local = crop_about_ray(d, h, np.eye(3), size)
        # the homography into the pre-crop: K_pre R_local K^-1
        inner = Crop(K=local.K, R=local.R, size=size, K_image=pre.K)
        crops_u8[b] = warp_crop(data.images[i], inner)
        full = Crop(K=local.K, R=pre.R @ local.R, size=size, K_image=pre.K_image)
        root6[b], cams[b] = crop_targets(full, data.root_R[i], data.root_t[i], data.points[i])
        points[b] = (data.points[i] - data.root_t[i]) @ full.R  # root-relative, crop frame
        Rs.append(full.R)
    bones = data.bone_R[index].copy()
    for b in np.flatnonzero(flips):
        crops_u8[b] = crops_u8[b, :, ::-1]
        root6[b] = MIRROR @ root6[b] @ MIRROR
        bones[b] = MIRROR @ bones[b][mirror.bones] @ MIRROR
        cams[b, 1] *= -1
        points[b, :, 0] *= -1
    targets = {"root_R": root6, "cam": cams, "bones_R": bones, "phenotypes": data.phenotypes[index],
               "crop_R": np.stack(Rs), "points": points, "flipped": flips}
    if mirror is not None and mirror.vertices is not None:
        targets["point_index"] = np.stack([mirror.point_index(bones.shape[1], 23, cfg.vertex_stride, bool(f))
                                           for f in flips])
    return crops_u8, targets


def _colour_augment(x, generator, amount: float):
    import torch

    if amount <= 0:
        return x
    B = x.shape[0]
    gain = 1 + amount * (torch.rand(B, 3, 1, 1, generator=generator) * 2 - 1)
    shift = 0.5 * amount * (torch.rand(B, 1, 1, 1, generator=generator) * 2 - 1)
    return (x * gain.to(x) + shift.to(x)).clamp(0, 1)


def regressor_loss(pred: dict, tgt: dict, cfg: TrainConfig, body=None) -> tuple[Any, dict]:
    """Weighted loss of one batch (torch) and its parts (floats).

    Parameters: squared Frobenius error of the root and bone rotation matrices, L1 of the
    phenotypes, L1 of (log s, tx, ty). With ``body`` and cfg.body_batch > 0, the first
    body_batch samples are posed through Anny (root at the origin of the crop frame) and add
    L1 on the root-relative 3D target points (joints, keypoints, every vertex_stride-th vertex:
    target_points(), against the GT's ``tgt["points"]``, metres) and on their weak-perspective 2D
    positions (normalised crop coordinates, the GT's under the target camera); cfg.vertex_stride
    must be the stride the CropSet was built with.
    """
    import torch

    parts = {
        "root": ((pred["root_R"] - tgt["root_R"]) ** 2).sum((-1, -2)).mean(),
        "bones": ((pred["bones_R"] - tgt["bones_R"]) ** 2).sum((-1, -2)).mean(),
        "phenotypes": (pred["phenotypes"] - tgt["phenotypes"]).abs().mean(),
        "cam": ((pred["cam"][:, 0].log() - tgt["cam"][:, 0].log()).abs()
                + (pred["cam"][:, 1:] - tgt["cam"][:, 1:]).abs().sum(-1)).mean(),
    }
    weights = {"root": cfg.w_root, "bones": cfg.w_bones, "phenotypes": cfg.w_phenotypes, "cam": cfg.w_cam}
    n = min(cfg.body_batch, pred["root_R"].shape[0])
    if body is not None and n > 0:
        zero = torch.zeros(n, 3, dtype=pred["root_R"].dtype, device=pred["root_R"].device)
        p = pose_in_frame(body, pred["root_R"][:n], zero, pred["bones_R"][:n], pred["phenotypes"][:n])
        gj = tgt["points"][:n]
        if "point_index" in tgt:  # the predicted point each target point matches (mirrored samples)
            every = torch.cat([p.joints, p.keypoints, p.vertices], 1)
            index = tgt["point_index"][:n].long()
            pj = every.gather(1, index[..., None].expand(-1, -1, 3))
        else:
            pj = target_points(p.joints, p.keypoints, p.vertices, cfg.vertex_stride)
        if pj.shape != gj.shape:
            raise ValueError(f"target points {tuple(gj.shape)} do not match vertex_stride {cfg.vertex_stride} "
                             f"({tuple(pj.shape)}): build the CropSet with the same stride")
        parts["joints"] = (pj - gj).abs().sum(-1).mean()
        parts["joints2d"] = (weak_project(pj, pred["cam"][:n]) - weak_project(gj, tgt["cam"][:n])).abs().sum(-1).mean()
        weights["joints"], weights["joints2d"] = cfg.w_joints, cfg.w_joints2d
    total = sum(weights[k] * v for k, v in parts.items())
    return total, {k: float(v.detach()) for k, v in parts.items()}


def mean_targets(data: CropSet) -> dict:
    """Mean targets of a crop set (unjittered), to start the regressor's head there (torch)."""
    import torch

    from hoi_pipeline.geometry.rotation import matrix_to_rotation_6d

    root, cams = zip(*(crop_targets(_centre_crop(data, i), data.root_R[i], data.root_t[i], data.points[i])
                       for i in range(len(data))))
    f = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32)  # noqa: E731
    return {"root_6d": f(matrix_to_rotation_6d(np.stack(root)).mean(0)),
            "bones_6d": f(matrix_to_rotation_6d(data.bone_R).mean(0)),
            "phenotypes": f(data.phenotypes.mean(0)),
            "cam": f(np.concatenate([np.exp(np.log(np.stack(cams)[:, :1]).mean(0)), np.stack(cams)[:, 1:].mean(0)]))}


def _centre_crop(data: CropSet, i: int) -> Crop:
    pre = data.crops[i]
    f = pre.size / (2 * data.half_extent[i])  # same network-crop intrinsics up to the side, which cancels
    return Crop(K=np.array([[f, 0, (pre.size - 1) / 2], [0, f, (pre.size - 1) / 2], [0, 0, 1.0]]), R=pre.R,
                size=pre.size, K_image=pre.K_image)


@dataclass
class TrainResult:
    best_state: dict
    best_step: int
    best_val: float
    history: dict = field(default_factory=dict)
    seconds: float = 0.0


def train_regressor(model, train: CropSet, val: CropSet | None, cfg: TrainConfig, generator, device: str = "cpu",
                    body=None, log: Callable[[str], None] = print, state_path=None) -> TrainResult:
    """Train ``model`` (a HumanRegressor) on ``train``; keep the state best on ``val``.

    Adam with cosine decay from cfg.lr to cfg.lr_end over cfg.steps; batches, jitter, flips and
    colour augmentation all drawn from the torch ``generator`` (same seed -> same run on a CPU). Every
    cfg.eval_every steps (and at the end) the model is scored on ``val``: mean root-relative joint
    error in cm (MPJPE through Anny when ``body`` is given, else the parameter loss), lower is
    better. Without val the last state is kept.

    With ``state_path`` the loop saves its state there every cfg.eval_every steps (models,
    optimiser, generator, best state, history), and resumes from a state found there, exactly as
    if it had not been stopped; the caller keys the path by the run's settings.
    """
    import copy

    import torch

    model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    size = model.input_size
    history: dict[str, list] = {"step": [], "loss": [], "val_step": [], "val": []}
    best = (math.inf, -1, copy.deepcopy(model.state_dict()))
    running: dict[str, float] = {}
    first, elapsed = 0, 0.0
    resumed = checkpoints.load_train_state(state_path)
    if resumed is not None:
        model.load_state_dict(resumed["model"])
        opt.load_state_dict(resumed["optimizer"])
        generator.set_state(resumed["generator"])
        first, elapsed, history, running = resumed["step"], resumed["seconds"], resumed["history"], resumed["running"]
        best = (resumed["best_val"], resumed["best_step"], resumed["best_state"])
        log(f"resuming after step {first} of {cfg.steps} ({state_path})")
    start = time.perf_counter()
    mirror = mirror_maps(body) if cfg.flip else None
    for step in range(first, cfg.steps):
        model.train()
        for g in opt.param_groups:
            g["lr"] = cfg.lr_end + 0.5 * (cfg.lr - cfg.lr_end) * (1 + math.cos(math.pi * step / max(cfg.steps - 1, 1)))
        index = torch.randint(len(train), (cfg.batch_size,), generator=generator).numpy()
        crops, tgt = sample_batch(train, index, size, True, cfg, generator, mirror)
        x = torch.as_tensor(crops).permute(0, 3, 1, 2).float().div_(255.0)
        x = _colour_augment(x, generator, cfg.colour).to(device)
        tgt_t = {k: torch.as_tensor(v, dtype=torch.int64 if k == "point_index" else torch.float32, device=device)
                 for k, v in tgt.items()}
        loss, parts = regressor_loss(model(x), tgt_t, cfg, body)
        opt.zero_grad()
        loss.backward()
        opt.step()
        history["step"].append(step)
        history["loss"].append(float(loss.detach()))
        for k, v in parts.items():
            running[k] = running.get(k, 0.0) + v
        if (step + 1) % cfg.log_every == 0:
            avg = " ".join(f"{k} {v / cfg.log_every:.4f}" for k, v in running.items())
            log(f"step {step + 1}/{cfg.steps} loss {np.mean(history['loss'][-cfg.log_every:]):.4f} ({avg}) "
                f"{(elapsed + time.perf_counter() - start) / (step + 1):.3f} s/step, "
                + rate_and_eta(step + 1, cfg.steps, elapsed + time.perf_counter() - start, "steps"))
            running = {}
        if val is not None and len(val) and ((step + 1) % cfg.eval_every == 0 or step + 1 == cfg.steps):
            score = evaluate_regressor(model, val, cfg, device, body)
            history["val_step"].append(step + 1)
            history["val"].append(score)
            log(f"val @ {step + 1}: {score:.3f}" + (" (best)" if score < best[0] else ""))
            if score < best[0]:
                best = (score, step + 1, copy.deepcopy(model.state_dict()))
        if state_path is not None and (step + 1) % cfg.eval_every == 0:
            checkpoints.save_train_state(state_path, {
                "step": step + 1, "seconds": elapsed + time.perf_counter() - start, "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "generator": generator.get_state(), "history": history, "running": running,
                "best_val": best[0], "best_step": best[1], "best_state": best[2]})
    if val is None or not len(val):
        best = (float("nan"), cfg.steps, copy.deepcopy(model.state_dict()))
    return TrainResult(best_state=best[2], best_step=best[1], best_val=best[0], history=history,
                       seconds=elapsed + time.perf_counter() - start)


def evaluate_regressor(model, data: CropSet, cfg: TrainConfig, device: str = "cpu", body=None,
                       batch_size: int = 32) -> float:
    """Validation score: root-relative MPJPE (cm) of the regressed bodies on centred crops when
    ``body`` is given (posed in the crop frame; the GT joints turned into it), else the mean
    parameter loss."""
    import torch

    model.eval()
    total, count = 0.0, 0
    for lo in range(0, len(data), batch_size):
        index = np.arange(lo, min(lo + batch_size, len(data)))
        crops, tgt = sample_batch(data, index, model.input_size, False, cfg, None)
        x = torch.as_tensor(crops, device=device).permute(0, 3, 1, 2).float() / 255.0
        with torch.no_grad():
            pred = model(x)
            if body is None:
                tgt_t = {k: torch.as_tensor(v, dtype=torch.float32, device=device) for k, v in tgt.items()
                         if k != "point_index"}
                # the unweighted parameter loss (every weight 1), whatever the training's weights
                unweighted = replace(cfg, body_batch=0, w_root=1.0, w_bones=1.0, w_phenotypes=1.0, w_cam=1.0)
                total += float(regressor_loss(pred, tgt_t, unweighted)[0]) * len(index)
            else:
                zero = torch.zeros(len(index), 3, device=pred["root_R"].device)
                p = pose_in_frame(body, pred["root_R"], zero, pred["bones_R"], pred["phenotypes"])
                pj = p.joints.double().cpu().numpy()
                gj = (data.joints[index] - data.root_t[index][:, None]) @ tgt["crop_R"]  # camera -> crop frame
                total += float(mpjpe(pj, gj).sum()) * 100.0
        count += len(index)
    return total / max(count, 1)
