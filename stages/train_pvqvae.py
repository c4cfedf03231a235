"""Stage `train_pvqvae`: train the patch-wise VQ-VAE shape prior on the SDF grids.

Trains on the shapes of splits train and extra (3), validates on val, keeps the weights of the
best validation IoU (hoi_pipeline/shape_prior/sdf_prior.py: train_pvqvae; the model is
hoi_pipeline/shape_prior/pvqvae.py). With ``weights`` set it installs those shipped weights
instead (checked against the grids' resolution and tau). On the GPU when one is present.

Data-parallel: ``hoi run train_pvqvae --nproc N`` trains in N processes, each on its
batch_size / N shapes of every step (hoi_pipeline/engine/distributed.py); the result is the
one-process run's to float rounding, and the summary records ``world_size``.

A killed run resumes: the full training state is saved every ``save_every`` steps to
``resume.pt`` in the partial folder's scratch (``ctx.scratch_path``) and picked up by the rerun;
it is deleted when the artifact is committed.

Artifact:

    pvqvae.pt      checkpoint (hoi_pipeline/checkpoints.py): model "PVQVAE", config = the
                   PVQVAEConfig fields (tau included), state, history (per logged step and per
                   validation), data = {resolution, padding, tau, train/val shape counts,
                   best_step, best_val_iou, train_config}
    data.zarr      history/<name> 1-D arrays: step, loss, recon, vq, batch_used, restarted,
                   seconds, cpu_seconds; eval_step, val_iou, val_l1, val_used, val_perplexity
"""

from __future__ import annotations

from dataclasses import dataclass

from hoi_pipeline.checkpoints import WEIGHTS_FORMAT
from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param
from stages._common import device_param, threads_param, training_device, weights_export, weights_param

VERSION = 1
MODEL = "PVQVAE"
CHECKPOINT = "pvqvae.pt"
FORMATS = (WEIGHTS_FORMAT,)  # `hoi export` (checkpoints.export_weights)
RESUME = "resume.pt"
DATA_PARALLEL = "batch_size"  # `hoi run --nproc N` splits each step's batch_size shapes among N processes
TRAIN_SPLITS = (0, 3)
VAL_SPLIT = 1


@dataclass(frozen=True)
class Params:
    seed: int = param(0, help="seed of every random draw: initial weights, batches, points, flips, k-means, restarts")
    weights: str = weights_param(MODEL)
    cells: int = param(8, help="k: cells per axis (k^3 codes per shape; AutoSDF's 8)")
    n_codes: int = param(512, help="N: codebook entries; 512 against 256: test IoU 0.766 against 0.746 "
                         "(ablation set, docs/shape_prior.md)")
    code_dim: int = param(64, help="D: codebook vector size")
    encoder: str = param("mlp", help="patch encoder: mlp (cheap on a CPU, fine for small cells) | conv "
                         "(AutoSDF-like CNN for 8^3-voxel cells, the paper profile's; 2.2 s of a 3.0 s step "
                         "at 4^3 cells on a CPU, docs/shape_prior.md)")
    enc_width: int = param(256, help="encoder hidden width (mlp) or first conv channels (conv)")
    dec_channels: int = param(64, help="decoder channels over the latent grid")
    dec_blocks: int = param(2, help="residual conv blocks over the latent grid")
    dec_upsample: int = param(1, help="x2 upsamplings of the latent grid before the point MLP")
    mlp_hidden: int = param(64, help="width of the point MLP")
    mlp_layers: int = param(2, help="hidden layers of the point MLP")
    fourier: int = param(2, help="in-cell Fourier frequencies of the point MLP (0 = none)")
    beta: float = param(0.25, help="commitment loss weight (AutoSDF: 1.0)")
    steps: int = param(3000, help="optimisation steps")
    batch_size: int = param(16, help="shapes per step")
    points_per_shape: int = param(4096, help="query points per shape and step")
    surface_fraction: float = param(0.5, help="share of query points in the unsaturated band near the surface")
    lr: float = param(1e-3, help="Adam learning rate after the warm-up")
    lr_final: float = param(0.05, help="final learning rate / lr (cosine)")
    warmup: int = param(50, help="steps of linear learning-rate warm-up")
    vq_weight: float = param(1.0, help="weight of the codebook + commitment loss beside the L1 reconstruction")
    sign_weight: float = param(0.5, help="weight of the occupancy cross-entropy beside L1, which keeps walls "
                               "thinner than a voxel: 0.5 against 0 and 0.1: test IoU 0.805 against 0.766 and "
                               "0.775; 2.0 collapsed the codebook (ablation set, docs/shape_prior.md)")
    sign_sharpness: float = param(20.0, help="logit of the occupancy cross-entropy: -sharpness x SDF / tau")
    kmeans_init: bool = param(True, help="k-means initialisation of the codebook; without it and the restarts "
                              "the codebook collapsed to 9 of 512 entries (docs/shape_prior.md)")
    restart_every: int = param(100, help="steps between dead-code restarts (0 = never)")
    restart_until: float = param(0.75, help="no restarts after this fraction of the steps, so the codebook settles")
    flip_x: bool = param(True, help="mirror x (left/right) as augmentation")
    eval_every: int = param(250, help="steps between validations on val (the best IoU is kept)")
    val_max: int = param(64, help="validate on at most this many val shapes (spread over the categories)")
    device: str = device_param()
    threads: int = threads_param()
    save_every: int = param(250, hashed=False, help="steps between resume states (0 = none)")
    log_every: int = param(100, hashed=False, help="steps between progress lines")


def model_config(p: Params, resolution: int, tau: float):
    """The PVQVAEConfig from ``p`` for grids of ``resolution`` voxels per axis truncated at ``tau``."""
    from hoi_pipeline.shape_prior.pvqvae import PVQVAEConfig

    cfg = PVQVAEConfig(resolution=resolution, cells=p.cells, n_codes=p.n_codes, code_dim=p.code_dim,
                       encoder=p.encoder, enc_width=p.enc_width, dec_channels=p.dec_channels,
                       dec_blocks=p.dec_blocks, dec_upsample=p.dec_upsample, mlp_hidden=p.mlp_hidden,
                       mlp_layers=p.mlp_layers, fourier=p.fourier, beta=p.beta, tau=tau)
    try:
        cfg.check()
    except ValueError as e:
        raise ConfigError(f"train_pvqvae: {e}") from None
    return cfg


def train_config(p: Params, model_cfg):
    """sdf_prior.TrainConfig from ``p`` for the model ``model_cfg`` (a PVQVAEConfig)."""
    from hoi_pipeline.shape_prior.sdf_prior import TrainConfig

    return TrainConfig(model=model_cfg, steps=p.steps, batch_size=p.batch_size, points_per_shape=p.points_per_shape,
                       surface_fraction=p.surface_fraction, lr=p.lr, lr_final=p.lr_final, warmup=p.warmup,
                       vq_weight=p.vq_weight, sign_weight=p.sign_weight, sign_sharpness=p.sign_sharpness,
                       kmeans_init=p.kmeans_init, restart_every=p.restart_every, restart_until=p.restart_until,
                       flip_x=p.flip_x, eval_every=p.eval_every, val_max=p.val_max, log_every=p.log_every,
                       seed=p.seed)


def check(p: Params) -> None:
    if p.steps < 1 or p.batch_size < 1 or p.points_per_shape < 1:
        raise ConfigError("train_pvqvae: steps, batch_size and points_per_shape must be >= 1")
    if p.n_codes < 2 or p.code_dim < 1:
        raise ConfigError("train_pvqvae: n_codes must be >= 2 and code_dim >= 1")
    if not 0.0 <= p.surface_fraction <= 1.0:
        raise ConfigError(f"train_pvqvae.surface_fraction: {p.surface_fraction} is not in [0, 1]")


def grid_meta(sdf_group) -> tuple[int, float, float]:
    """(resolution, padding, tau) of the sdf artifact's grids."""
    a = dict(sdf_group["sdf"].attrs)
    return int(a["resolution"]), float(a["padding"]), float(a["tau"])


def run(ctx, p: Params) -> dict:
    import functools
    import time

    import numpy as np
    import torch

    from hoi_pipeline import checkpoints
    from hoi_pipeline.shape_prior import sdf_prior

    check(p)
    g = ctx.input("sdf")
    resolution, padding, tau = grid_meta(g)
    path = ctx.output_path(CHECKPOINT)
    if p.weights:
        from hoi_pipeline.shape_prior.pvqvae import PVQVAEConfig

        ckpt = checkpoints.install_weights(p.weights, path, MODEL,
                                           lambda cfg: sdf_prior.build_model(PVQVAEConfig(**cfg)))
        cfg = ckpt["config"]
        if cfg.get("resolution") != resolution or abs(cfg.get("tau", -1) - tau) > 1e-9:
            raise MissingInputError(f"{p.weights}: PVQVAE for R={cfg.get('resolution')}, tau={cfg.get('tau')}; "
                                    f"the sdf grids have R={resolution}, tau={tau}")
        ctx.write_history(ckpt.get("history", {}))
        return {"installed": p.weights, "best_step": ckpt["data"].get("best_step"),
                "best_val_iou": ckpt["data"].get("best_val_iou")}

    ok = np.asarray(g["ok"][:])
    split = np.asarray(g["split"][:])
    train_rows = np.flatnonzero(ok & np.isin(split, TRAIN_SPLITS))
    val_rows = np.flatnonzero(ok & (split == VAL_SPLIT))
    if len(train_rows) == 0:
        raise MissingInputError("train_pvqvae: the sdf artifact has no usable training shapes (splits train/extra)")
    sdf = g["sdf"]
    grids_train = np.stack([np.asarray(sdf[i]) for i in train_rows])  # float16: half the memory
    if len(val_rows) > p.val_max:  # evenly spread: rows are ordered by category
        val_rows = val_rows[np.unique(np.linspace(0, len(val_rows) - 1, p.val_max).round().astype(int))]
    grids_val = np.stack([np.asarray(sdf[i], np.float32) for i in val_rows]) if len(val_rows) else \
        np.zeros((0,) + (resolution,) * 3, np.float32)
    tcfg = train_config(p, model_config(p, resolution, tau))
    device = training_device(p)
    ctx.log(f"training on {len(train_rows)} shapes, validating on {len(grids_val)}, R={resolution}, "
            f"k={p.cells}, N={p.n_codes}, D={p.code_dim}, {p.steps} steps, device {device}")

    resume_path = ctx.scratch_path(RESUME)  # kept if the run is killed, deleted at commit
    resume = checkpoints.load_train_state(resume_path)
    t0 = time.perf_counter()
    ckpt, hist = ctx.train(sdf_prior.train_pvqvae, grids_train, grids_val, tcfg, device=device, resume=resume,
                           save=functools.partial(checkpoints.save_train_state, resume_path), save_every=p.save_every)
    seconds = time.perf_counter() - t0
    history = {k: v.tolist() for k, v in hist.items()}
    data = {"sdf_key": ctx.input_dir("sdf").name, "resolution": resolution, "padding": padding, "tau": tau,
            "train_shapes": int(len(train_rows)), "val_shapes": int(len(grids_val)),
            "best_step": int(ckpt["best_step"]), "best_val_iou": float(ckpt["best_val"]),
            "train_config": ckpt["train_config"]}
    checkpoints.save_checkpoint(path, model=MODEL, config=ckpt["config"], state=ckpt["state"],
                                history=history, data=data)
    ctx.write_history(history)
    steps_run = p.steps - (int(resume["step"]) if resume else 0)
    val_used = history["val_used"][-1] if history["val_used"] else None
    return {"train_shapes": int(len(train_rows)), "val_shapes": int(len(grids_val)), "device": device,
            "best_step": int(ckpt["best_step"]), "best_val_iou": float(ckpt["best_val"]),
            "final_loss": history["loss"][-1], "val_codes_used": val_used, "codebook_size": p.n_codes,
            "val_perplexity": history["val_perplexity"][-1] if history["val_perplexity"] else None,
            "seconds": seconds, "seconds_per_step": seconds / max(1, steps_run),
            "train_seconds": history["seconds"][-1], "cpu_seconds_per_step": history["cpu_seconds"][-1] / p.steps,
            "threads": torch.get_num_threads(), "resumed_at": resume["step"] if resume else None}


def inspect_png(folder, sample: int, png, params: Params, split: str | None = None) -> None:
    """Training curves from the checkpoint's history: the loss and its reconstruction and VQ
    terms per logged step; the validation IoU of the decoded grids and the codes in use per
    evaluation."""
    from pathlib import Path

    from hoi_pipeline import checkpoints
    from hoi_pipeline.viz import drawing

    h = checkpoints.training_history(folder, CHECKPOINT)
    drawing.save_charts(Path(png), [
        ("training loss", "step", [(k, h["step"], h[k]) for k in ("loss", "recon", "vq")]),
        ("val IoU", "step", [("iou", h["eval_step"], h["val_iou"])]),
        ("val codes used", "step", [("used", h["eval_step"], h["val_used"])]),
    ])


export = weights_export(CHECKPOINT)
