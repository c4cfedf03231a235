"""Teacher-forcing training of the shape-code transformer (paper Sec. 3.2-3.3), as a library.

The model is :class:`hoi_pipeline.reconstruction.transformer.HOICodeModel`: the image CNN and the causal
transformer over the k^3 codebook indices of an object's box. Each training example is one frame:

    image (h, w, 3) uint8          the frame at the CNN's input size
    K (3, 3)                       intrinsics at that size, pixels
    centre (3,), R (3, 3), dims (3,)   the GT object box, camera frame, metres
    joints (J, 3)                  the GT body joints, camera frame, metres
    codes (k^3,)                   the PVQ-VAE codes of the frame's shape (encode), CELL order
    category ()                    the object's category id (read by category-conditioned models)

Step input, generation order and loss are the model's (docs/transformer.md): cross-entropy over
the codebook of every cell given the cells before it in the generation order (``raster`` or
``random``, one permutation per example, AutoSDF's choice), teacher forcing, causal mask.

Optimisation: AdamW, linear warm-up then cosine decay, gradient clipping. Every ``eval_every``
steps (and at the end) the model is scored on the validation frames with a teacher-forced pass
(mean cross-entropy and top-1 token accuracy; a random order is drawn from a fixed seed so that
evaluations compare); the weights of the lowest validation cross-entropy are the result.

Everything random (init, batches, orders, dropout) derives from ``seed``; the global RNG is
forked, not touched. torch is imported inside the functions: importing this module stays cheap.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Callable, NamedTuple

import numpy as np

from hoi_pipeline import checkpoints
from hoi_pipeline.engine.progress import rate_and_eta

MODEL = "HOICodeModel"


class DecoderData(NamedTuple):
    """Frames of one split, as arrays (N frames, J joints, M = k^3 cells)."""

    images: np.ndarray  # (N, h, w, 3) uint8
    K: np.ndarray  # (N, 3, 3) float, pixels of the images above
    centre: np.ndarray  # (N, 3) float, m
    rotation: np.ndarray  # (N, 3, 3) float, box frame -> camera
    dims: np.ndarray  # (N, 3) float, m
    joints: np.ndarray  # (N, J, 3) float, m
    codes: np.ndarray  # (N, M) int, cell order
    category: np.ndarray | None = None  # (N,) int category ids; None: no category known

    @property
    def n(self) -> int:
        """Number of frames (``len()`` of a NamedTuple is its field count, so not that)."""
        return len(self.images)

    def subset(self, index) -> "DecoderData":
        return DecoderData(*(None if a is None else np.asarray(a)[index] for a in self))


@dataclass(frozen=True)
class DecoderTrainConfig:
    """Training of the code transformer.

    steps, batch_size: optimisation steps and frames per step.
    order: generation order, 'raster' or 'random' (the stage's default: docs/reconstruction.md).
    lr, lr_final, warmup, weight_decay, grad_clip: AdamW with linear warm-up over ``warmup``
        steps, then cosine down to lr * lr_final; gradient norm clipped at grad_clip (0: off).
    eval_every, val_max: validate every so many steps (and at the end) on at most val_max frames.
    log_every: steps between progress lines.
    token_noise: share of the input (previous) tokens replaced by random codes during training
        (:func:`noisy_token_loss`; 0 = plain teacher forcing).
    cell_loss_weight: weight of the auxiliary per-cell loss (models with a cell head; the
        transformer's cross-entropy has weight 1).
    category_dropout, pose_dropout: share of training objects whose category embedding, or whose
        body-joint distance features, are zeroed (:func:`batch_condition`): their shape must then
        come from the image.
    seed: every random draw derives from it.

    No defaults: the train_decoder stage's params are the one source of these values and their
    reasons (stages/train_decoder.py: train_config builds this from them).
    """

    steps: int
    batch_size: int
    order: str
    lr: float
    lr_final: float
    warmup: int
    weight_decay: float
    grad_clip: float
    eval_every: int
    val_max: int
    log_every: int
    token_noise: float
    cell_loss_weight: float
    category_dropout: float
    pose_dropout: float
    seed: int


def noisy_token_loss(model, codes, order, cond, rate: float, generator, rows: slice = slice(None)):
    """Teacher-forcing cross-entropy with a share ``rate`` of the INPUT tokens (the previous
    codes each step sees) replaced by uniform random codes; the targets stay the true codes.
    ``rows``: the rows of the batch (``codes``, ``order``) that ``cond`` holds and the loss is
    over (a data-parallel process's shard, engine/distributed.py); the noise is drawn for the
    whole batch, so it does not depend on how the batch is split.

    Against exposure bias: a model that learnt to copy its predecessor (neighbouring cells in
    raster order share codes) follows its own first mistake during free-running decoding; with
    unreliable inputs it must also read the cell's own image and pose evidence.
    """
    import torch
    import torch.nn.functional as F

    from hoi_pipeline.reconstruction import conditioning as C

    tokens = C.to_generation_order(codes, order)
    n_codes = model.transformer.n_codes
    flip = torch.rand(tokens.shape, generator=generator).to(tokens.device) < rate
    noise = torch.randint(n_codes, tokens.shape, generator=generator).to(tokens.device)
    logits = model(torch.where(flip, noise, tokens)[rows], order[rows], cond)
    return F.cross_entropy(logits.reshape(-1, n_codes), tokens[rows].reshape(-1))


def model_config(n_codes: int, cells: int, n_joints: int, padding: float, *, d_model: int = 128, n_heads: int = 4,
                 n_layers: int = 2, d_ff: int = 256, dropout: float = 0.1, token_dim: int = 64, pe_freqs: int = 4,
                 image_channels: int = 32, pose_freqs: int = 4, pose_dim: int = 32, cnn_widths=(32, 64, 128),
                 cnn_blocks: int = 1, feature_samples: int = 3, pose_scale: float = 1.0,
                 input_size=(160, 120), box_corners: bool = False, n_categories: int = 0, category_dim: int = 16,
                 cell_head: bool = False, crop_size: int = 0, crop_context: float = 1.1) -> dict:
    """The checkpoint ``config`` of a HOICodeModel: plain JSON values, rebuilt by :func:`build_model`.

    ``input_size`` (w, h) is the image size the CNN is trained (and run) at; it is not an
    argument of the module but travels with it so that decoding resizes images the same way.
    ``box_corners``: the 8 corners of the object box join the J body joints as points whose
    distances each cell encodes (:func:`condition`), so the transformer has J + 8 "joints".
    ``n_categories`` > 0 adds the object category to every cell's condition; ``cell_head`` adds
    the auxiliary per-cell classifier (TransformerConfig). ``crop_size`` > 0: the CNN reads a
    crop_size x crop_size crop around the object's code cube (its projection's bounding square
    times ``crop_context``) instead of the whole image at ``input_size``
    (:mod:`hoi_pipeline.reconstruction.image_inputs`).
    """
    from hoi_pipeline.reconstruction.transformer import TransformerConfig

    tf = TransformerConfig(n_codes=int(n_codes), cells=int(cells), d_model=d_model, n_heads=n_heads,
                           n_layers=n_layers, d_ff=d_ff, dropout=dropout, token_dim=token_dim, pe_freqs=pe_freqs,
                           image_channels=image_channels, n_joints=int(n_joints) + 8 * bool(box_corners),
                           pose_freqs=pose_freqs, pose_dim=pose_dim, n_categories=int(n_categories),
                           category_dim=int(category_dim), cell_head=bool(cell_head))
    if d_model % n_heads:
        raise ValueError(f"d_model {d_model} is not a multiple of n_heads {n_heads}")
    return {"transformer": tf.to_dict(), "cnn_widths": [int(w) for w in cnn_widths], "cnn_blocks": int(cnn_blocks),
            "feature_samples": int(feature_samples), "pose_scale": float(pose_scale), "padding": float(padding),
            "input_size": [int(input_size[0]), int(input_size[1])], "box_corners": bool(box_corners),
            "body_joints": int(n_joints), "crop_size": int(crop_size), "crop_context": float(crop_context)}


def build_model(config: dict, seed: int | None = None):
    """A HOICodeModel of a :func:`model_config` dict (freshly initialised; deterministic in
    ``seed`` when given, with the global RNG forked)."""
    import torch

    from hoi_pipeline.reconstruction.transformer import HOICodeModel, TransformerConfig

    def make():
        return HOICodeModel(TransformerConfig(**config["transformer"]), cnn_widths=tuple(config["cnn_widths"]),
                            cnn_blocks=config["cnn_blocks"], feature_samples=config["feature_samples"],
                            pose_scale=config["pose_scale"], padding=config["padding"])

    if seed is None:
        model = make()
    else:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = make()
    model.box_corners = bool(config.get("box_corners", False))
    return model


def load_model(ckpt: dict, device: str = "cpu"):
    """The HOICodeModel of a checkpoint (hoi_pipeline.checkpoints format), eval mode, on ``device``."""
    model = build_model(ckpt["config"])
    model.load_state_dict(ckpt["state"])
    return model.to(device).eval()


def uses_category(model) -> bool:
    """Whether the model's conditions carry the object category."""
    return model.transformer.category_emb is not None


def condition(model, images, K, centre, rotation, dims, joints, category=None, zero_pose: bool = False,
              keep_category=None, keep_pose=None):
    """Per-cell conditions (B, M, Dc) of B objects, one per image (torch tensors, see
    HOICodeModel.condition; images (B, 3, h, w) in [0, 1]). With a ``box_corners`` model the
    box's 8 corners (geometry/boxes.py order) are appended to the joints. ``category`` (B,) is
    read by category-conditioned models only (:func:`uses_category`), which require it. ``zero_pose``
    zeroes the joint-distance features (an ablation, bench/conditioning.py); ``keep_category`` and
    ``keep_pose`` (B,) bool are training's conditioning dropout (:func:`batch_condition`)."""
    import torch

    from hoi_pipeline.geometry.boxes import CORNER_SIGNS

    if getattr(model, "box_corners", False):
        signs = torch.as_tensor(CORNER_SIGNS, dtype=centre.dtype, device=centre.device)
        corners = (signs * dims[:, None] / 2) @ rotation.transpose(-1, -2) + centre[:, None]
        joints = torch.cat([joints, corners], 1)
    if uses_category(model):
        if category is None:
            raise ValueError("the model is conditioned on the object category, and none was given")
        category = torch.as_tensor(np.asarray(category), dtype=torch.long, device=centre.device)
    else:
        category = None
    return model.condition(images, K, centre, rotation, dims, joints, category=category, zero_pose=zero_pose,
                           keep_pose=keep_pose, keep_category=keep_category if category is not None else None)


def batch_condition(model, data: DecoderData, index, device: str, dropout: tuple[float, float] = (0.0, 0.0),
                    generator=None, rows: slice = slice(None)):
    """Per-cell conditions (B, M, Dc) of frames ``index`` of ``data`` (one object per image).

    ``dropout`` = (category, pose): with a share > 0 each object's category embedding, or its
    joint-distance features, are zeroed with that probability, drawn from ``generator``
    (DecoderTrainConfig.category_dropout, pose_dropout; nothing is drawn for shares of 0).
    ``rows``: only those frames of ``index`` (a data-parallel process's shard of the batch,
    engine/distributed.py), the draws made for all of them, so that they do not depend on the split."""
    import torch

    index = np.asarray(index)
    keep = [None if share <= 0 else (torch.rand(len(index), generator=generator) >= share)[rows].to(device)
            for share in dropout]
    index = index[rows]
    images = torch.as_tensor(np.asarray(data.images[index]), device=device).permute(0, 3, 1, 2).float() / 255.0
    f = lambda a: torch.as_tensor(np.asarray(a[index], np.float32), device=device)  # noqa: E731
    category = None if data.category is None else np.asarray(data.category)[index]
    return condition(model, images, f(data.K), f(data.centre), f(data.rotation), f(data.dims), f(data.joints),
                     category, keep_category=keep[0], keep_pose=keep[1])


def _codes(data: DecoderData, index, device: str):
    import torch

    return torch.as_tensor(np.asarray(data.codes[index], np.int64), device=device)


def evaluate(model, data: DecoderData, order_kind: str, device: str, batch: int = 32, seed: int = 12345) -> dict:
    """Teacher-forced cross-entropy (nats per cell) and top-1 accuracy of the codes of ``data``
    (``ce``, ``accuracy``); for a model with a cell head also the head's (``cell_ce``,
    ``cell_accuracy``).

    A random order is drawn from ``seed`` (the same for every call), so evaluations compare.
    The model runs in eval mode (its mode is restored).
    """
    import torch
    import torch.nn.functional as F

    from hoi_pipeline.reconstruction import conditioning as C

    was = model.training
    model.eval()
    gen = torch.Generator().manual_seed(seed)
    k = model.transformer.config.cells
    has_cell_head = model.transformer.cell_head is not None
    total, correct, count, cell_total, cell_correct = 0.0, 0, 0, 0.0, 0
    try:
        with torch.no_grad():
            for s in range(0, data.n, batch):
                idx = np.arange(s, min(data.n, s + batch))
                cond = batch_condition(model, data, idx, device)
                codes = _codes(data, idx, device)
                order = C.generation_order(order_kind, k, len(idx), gen).to(device)
                tokens = C.to_generation_order(codes, order)
                logits = model(tokens, order, cond)
                total += float(F.cross_entropy(logits.reshape(-1, logits.shape[-1]), tokens.reshape(-1),
                                               reduction="sum"))
                correct += int((logits.argmax(-1) == tokens).sum())
                count += tokens.numel()
                if has_cell_head:
                    cell = model.transformer.cell_logits(cond)
                    cell_total += float(F.cross_entropy(cell.reshape(-1, cell.shape[-1]), codes.reshape(-1),
                                                        reduction="sum"))
                    cell_correct += int((cell.argmax(-1) == codes).sum())
    finally:
        model.train(was)
    out = {"ce": total / max(1, count), "accuracy": correct / max(1, count)}
    if has_cell_head:
        out.update(cell_ce=cell_total / max(1, count), cell_accuracy=cell_correct / max(1, count))
    return out


def free_run(model, data: DecoderData, order_kind: str, device: str, majority: int, batch: int = 32,
             seed: int = 12345) -> dict:
    """Greedy decoding of ``data`` the way the decode stage runs (KV cache, no teacher forcing).

    Teacher-forced CE does not see exposure bias: a model that copies its predecessor scores
    well there and still decodes all-empty grids. ``majority`` is the most frequent training code
    (the empty patch, outside every shape).

    Returns {"accuracy": share of cells decoded to their code, "minority_accuracy": the same over
    cells whose code is not ``majority``, "pred_minority_share", "gt_minority_share"}.
    """
    import torch

    from hoi_pipeline.reconstruction.decoding import decode, sample_orders

    gen = torch.Generator().manual_seed(seed)
    k = model.transformer.config.cells
    hit = hit_min = n_min = pred_min = count = 0
    with torch.no_grad():
        for s in range(0, data.n, batch):
            idx = np.arange(s, min(data.n, s + batch))
            cond = batch_condition(model, data, idx, device)
            out = decode(model, cond, sample_orders(order_kind, k, len(idx), 1, gen).to(device))
            pred, gt = out.codes[:, 0].cpu().numpy(), np.asarray(data.codes[idx])
            minority = gt != majority
            hit += int((pred == gt).sum())
            hit_min += int((pred == gt)[minority].sum())
            n_min += int(minority.sum())
            pred_min += int((pred != majority).sum())
            count += gt.size
    return {"accuracy": hit / max(1, count), "minority_accuracy": hit_min / max(1, n_min),
            "pred_minority_share": pred_min / max(1, count), "gt_minority_share": n_min / max(1, count)}


def train_decoder(train: DecoderData, val: DecoderData, model_cfg: dict, config: DecoderTrainConfig,
                  device: str = "cpu", log: Callable[[str], None] = print,
                  free_run_max: int = 0, state_path=None) -> tuple[dict, dict]:
    """Train a HOICodeModel with teacher forcing; keep the weights of the best validation CE.

    Args:
        train, val: :class:`DecoderData` (val may be empty: then the last weights are kept).
        model_cfg: :func:`model_config` dict (its n_codes must exceed every code in the data).
        config: :class:`DecoderTrainConfig`.
        device: 'cpu' or 'cuda[:i]' (hoi_pipeline.checkpoints.pick_device chooses).
        log: progress lines.
        state_path: where the loop saves its state after every evaluation (model, optimiser,
            generator, dropout RNG, batch order, best weights, history); a state found there is
            resumed from, exactly as if the run had not been stopped (the caller keys the path).
            Exact on the CPU; on a GPU dropout draws from the CUDA generator, which is not saved,
            so a resumed GPU run continues with other dropout masks.

    Data-parallel (hoi_pipeline/engine/distributed.py: launched in N processes): every process
    draws the global batch, its orders, token noise and conditioning dropout from the same
    generator and computes its shard of the frames; gradients are averaged (before clipping),
    and the logged loss is the whole batch's. With ``dropout`` 0, N processes at ``batch_size``
    B follow one process at B to float rounding; the transformer's dropout masks are drawn per
    process (rank 0's stream is the one-process run's, rank r > 0 seeds its own), so with
    dropout the N-process run is another draw of the same training, as a run on a GPU is.
    Rank 0 validates, saves the state and returns the result; the others return (None, None).

    Returns:
        (checkpoint, history): checkpoint = {"config": model_cfg, "state": CPU state dict of the
        best weights, "best_step", "best_val_ce", "best_val_accuracy"}; history = lists per
        logged step ("step", "loss", "lr", "seconds") and per evaluation ("eval_step",
        "val_ce", "val_accuracy", "train_ce" on a fixed subset of training frames); with
        ``free_run_max`` > 0 also "free_run_<metric>" (one value each) of :func:`free_run` of the
        best weights on at most that many val frames.
    """
    import copy

    import torch

    from hoi_pipeline.engine import distributed as dist
    from hoi_pipeline.reconstruction import conditioning as C

    if train.n == 0:
        raise ValueError("no training frames")
    if min(config.batch_size, train.n) % dist.world_size():
        raise ValueError(f"a batch of {min(config.batch_size, train.n)} frames does not split into "
                         f"{dist.world_size()} equal shards")
    n_codes = model_cfg["transformer"]["n_codes"]
    for name, d in (("training", train), ("validation", val)):
        if d.n and (d.codes.min() < 0 or d.codes.max() >= n_codes):
            raise ValueError(f"{name} codes span [{d.codes.min()}, {d.codes.max()}], outside [0, {n_codes})")
    if config.order not in C.ORDERS:
        raise ValueError(f"unknown generation order {config.order!r}; expected one of {C.ORDERS}")
    gen = torch.Generator().manual_seed(config.seed)
    with torch.random.fork_rng(devices=[] if not str(device).startswith("cuda") else None):
        torch.manual_seed(config.seed)  # init and dropout
        model = build_model(model_cfg).to(device).train()
        decay = [p for n, p in model.named_parameters() if p.dim() >= 2]
        no_decay = [p for n, p in model.named_parameters() if p.dim() < 2]
        opt = torch.optim.AdamW([{"params": decay, "weight_decay": config.weight_decay},
                                 {"params": no_decay, "weight_decay": 0.0}], lr=config.lr)
        k = model.transformer.config.cells
        n = train.n
        val = val.subset(np.arange(min(val.n, config.val_max)))
        probe = train.subset(np.arange(min(n, config.val_max)))  # training CE with the eval protocol

        def lr_at(step: int) -> float:
            if step < config.warmup:
                return config.lr * (step + 1) / config.warmup
            t = (step - config.warmup) / max(1, config.steps - config.warmup)
            return config.lr * (config.lr_final + (1 - config.lr_final) * 0.5 * (1 + math.cos(math.pi * t)))

        hist = {key: [] for key in ("step", "loss", "lr", "seconds", "eval_step", "val_ce", "val_accuracy",
                                    "train_ce")}
        if model.transformer.cell_head is not None:
            hist["val_cell_ce"], hist["val_cell_accuracy"] = [], []
        best = {"ce": math.inf, "accuracy": None, "step": -1, "state": None}
        perm, cursor = torch.randperm(n, generator=gen), 0

        def validate(step: int) -> None:
            tr = evaluate(model, probe, config.order, device)
            hist["eval_step"].append(step)
            hist["train_ce"].append(tr["ce"])
            if val.n == 0:
                hist["val_ce"].append(float("nan"))
                hist["val_accuracy"].append(float("nan"))
                log(f"step {step}: train CE {tr['ce']:.4f} (no validation frames)")
                return
            ev = evaluate(model, val, config.order, device)
            hist["val_ce"].append(ev["ce"])
            hist["val_accuracy"].append(ev["accuracy"])
            cell = ""
            if "cell_ce" in ev:
                hist["val_cell_ce"].append(ev["cell_ce"])
                hist["val_cell_accuracy"].append(ev["cell_accuracy"])
                cell = f", cell head CE {ev['cell_ce']:.4f} accuracy {ev['cell_accuracy']:.3f}"
            tag = ""
            if ev["ce"] < best["ce"]:
                best.update(ce=ev["ce"], accuracy=ev["accuracy"], step=step,
                            state=copy.deepcopy({kk: v.detach().cpu() for kk, v in model.state_dict().items()}))
                tag = " (best)"
            log(f"step {step}: val CE {ev['ce']:.4f}, val accuracy {ev['accuracy']:.3f}, "
                f"train CE {tr['ce']:.4f}{cell}{tag}")

        running, first, elapsed = [], 0, 0.0
        resumed = dist.broadcast_object(checkpoints.load_train_state(state_path) if dist.is_main() else None)
        if resumed is not None:
            model.load_state_dict(resumed["model"])
            opt.load_state_dict(resumed["optimizer"])
            gen.set_state(resumed["generator"])
            torch.set_rng_state(resumed["dropout_rng"])
            first, elapsed, perm, cursor = resumed["step"], resumed["seconds"], resumed["perm"], resumed["cursor"]
            running, hist, best = resumed["running"], resumed["history"], resumed["best"]
            log(f"resuming after step {first} of {config.steps} ({state_path})")
        dist.broadcast_module(model)  # every process starts from rank 0's weights
        if dist.rank():  # the other processes' dropout masks: a stream of their own
            torch.manual_seed(config.seed + 1_000_003 * dist.rank() + first)
        t0 = time.perf_counter() - elapsed
        for step in range(first, config.steps):
            for g in opt.param_groups:
                g["lr"] = lr_at(step)
            b = min(config.batch_size, n)
            if cursor + b > n:
                perm, cursor = torch.randperm(n, generator=gen), 0
            idx = perm[cursor:cursor + b].numpy()
            cursor += b
            rows = dist.shard(b)  # this process's frames of the global batch (the draws are for all b)
            cond = batch_condition(model, train, idx, device, (config.category_dropout, config.pose_dropout), gen,
                                   rows=rows)
            order = C.generation_order(config.order, k, b, gen).to(device)
            codes = _codes(train, idx, device)
            if config.token_noise > 0:
                loss = noisy_token_loss(model, codes, order, cond, config.token_noise, gen, rows=rows)
            else:
                loss = model.transformer.loss(codes[rows], order[rows], cond)
            if model.transformer.cell_head is not None and config.cell_loss_weight > 0:
                loss = loss + config.cell_loss_weight * model.transformer.cell_loss(codes[rows], cond)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            dist.average_gradients(model.parameters())
            if config.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            opt.step()
            running.append(dist.mean(float(loss.detach())))
            if step % config.log_every == 0 or step == config.steps - 1:
                mean = float(np.mean(running))
                running = []
                for key, v in (("step", step), ("loss", mean), ("lr", lr_at(step)),
                               ("seconds", time.perf_counter() - t0)):
                    hist[key].append(v)
                log(f"step {step}: loss {mean:.4f}, lr {lr_at(step):.2e}, {time.perf_counter() - t0:.0f} s, "
                    + rate_and_eta(step + 1, config.steps, time.perf_counter() - t0, "steps"))
            if (step + 1) % config.eval_every == 0 and step + 1 < config.steps and dist.is_main():
                validate(step + 1)
                if state_path is not None:
                    checkpoints.save_train_state(state_path, {
                        "step": step + 1, "seconds": time.perf_counter() - t0, "model": model.state_dict(),
                        "optimizer": opt.state_dict(), "generator": gen.get_state(),
                        "dropout_rng": torch.get_rng_state(), "perm": perm, "cursor": cursor, "running": running,
                        "history": hist, "best": best})
        if not dist.is_main():
            return None, None
        validate(config.steps)
    if best["state"] is None:
        best.update(step=config.steps, state={kk: v.detach().cpu() for kk, v in model.state_dict().items()})
    if free_run_max and val.n:
        best_model = build_model(model_cfg)
        best_model.load_state_dict(best["state"])
        majority = int(np.bincount(np.asarray(train.codes).reshape(-1), minlength=n_codes).argmax())
        fr = free_run(best_model.to(device).eval(), val.subset(np.arange(min(val.n, free_run_max))), config.order,
                      device, majority)
        for key, v in fr.items():
            hist[f"free_run_{key}"] = [v]
        log(f"greedy decoding of {min(val.n, free_run_max)} val frames: accuracy {fr['accuracy']:.3f}, on cells "
            f"other than the empty code {fr['minority_accuracy']:.3f}; such cells {fr['pred_minority_share']:.3f} "
            f"decoded vs {fr['gt_minority_share']:.3f} true")
    checkpoint = {"config": model_cfg, "state": best["state"], "best_step": int(best["step"]),
                  "best_val_ce": None if not math.isfinite(best["ce"]) else float(best["ce"]),
                  "best_val_accuracy": best["accuracy"], "train_config": asdict(config)}
    return checkpoint, hist
