"""Stage `train_decoder`: train the autoregressive code transformer (paper Sec. 3.2-3.3).

Teacher forcing on GROUND TRUTH: each training frame of the dataset gives its image (resized to
the CNN's input size, K scaled with it), its GT object box, its GT body joints, and the PVQ-VAE
codes of its shape (encode's ``codes`` row ``shape_index``). The transformer
(hoi_pipeline/reconstruction/transformer.py) sees, per step, the previous token's embedding, the
positional encodings of the current cell and of the cell it predicts next, and that next cell's
image features and human-pose encoding; cross-entropy over the codebook
(hoi_pipeline/reconstruction/decoder_training.py). Generation order: ``order`` = random (AutoSDF's; the
default) or raster; ``box_corners`` adds the box's 8 corners to the joints whose distances
each cell encodes (default on). Both defaults are measured choices: docs/reconstruction.md.
``category`` adds a learned embedding of the object's category to every cell's condition
(Cube R-CNN predicts the category with the box; the category-mean baseline uses it too);
``cell_head`` trains an auxiliary classifier of each cell's code from its condition alone,
and ``token_noise`` replaces a share of the input tokens with random codes: both against the
exposure bias that made free-running decoding collapse to empty grids (docs/reconstruction.md).
Validation on the val split, best validation cross-entropy kept. On the GPU when one is
present (checkpoints.pick_device). Data-parallel: ``hoi run train_decoder --nproc N`` trains in N
processes, each on its batch_size / N frames of every step (hoi_pipeline/engine/distributed.py);
with dropout 0 the result is the one-process run's to float rounding (with dropout each process
draws its own masks), and the summary records ``world_size``.

With ``weights`` set it installs those shipped weights instead (checked against the PVQ-VAE's
codebook size and cells, and the dataset's joint count).

Artifact:

    model.pt       checkpoint (hoi_pipeline/checkpoints.py): model "HOICodeModel", config =
                   training_decoder.model_config (transformer sizes, CNN, padding, input_size),
                   state, history, data = {dataset_key, encode_key, pvqvae_key, order, frame
                   counts, best_step, best_val_ce, best_val_accuracy, train_config}
    data.zarr      history/<name> 1-D arrays: step, loss, lr, seconds; eval_step, val_ce,
                   val_accuracy, train_ce
"""

from __future__ import annotations

from dataclasses import dataclass

from hoi_pipeline.checkpoints import WEIGHTS_FORMAT
from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param
from stages._common import device_param, threads_param, training_device, weights_export, weights_param

VERSION = 3  # 2: fused attention, no dropout on attention probabilities; 3: category, cell head
CHECKPOINT = "model.pt"
FORMATS = (WEIGHTS_FORMAT,)  # `hoi export` (checkpoints.export_weights)
DATA_PARALLEL = "batch_size"  # `hoi run --nproc N` splits each step's batch_size frames among N processes


@dataclass(frozen=True)
class Params:
    seed: int = param(0, help="seed of every random draw: initial weights, batches, orders, token noise")
    weights: str = weights_param("HOICodeModel")
    order: str = param("random", help="generation order: random (AutoSDF's) | raster. Raster reached the lower "
                       "teacher-forced CE but its greedy decoding collapsed to empty grids (mini set, "
                       "docs/reconstruction.md)")
    d_model: int = param(128, help="transformer width")
    n_heads: int = param(4, help="attention heads (divides d_model)")
    n_layers: int = param(2, help="transformer layers")
    d_ff: int = param(256, help="feed-forward width")
    dropout: float = param(0.1, help="dropout in the transformer layers")
    token_dim: int = param(64, help="size of the previous-token embedding")
    pe_freqs: int = param(4, help="Fourier frequencies of the cells' positional encoding")
    image_channels: int = param(32, help="C: per-cell image features (CNN output channels)")
    pose_freqs: int = param(4, help="Fourier frequencies per cell-joint distance")
    pose_dim: int = param(32, help="linear layer output on the distance features")
    pose_scale: float = param(1.0, help="metres mapped to 1 before the distance features")
    cnn_widths: tuple[int, ...] = param((32, 64, 128), help="ImageEncoder stage widths (stride 2^len)")
    cnn_blocks: int = param(1, help="residual blocks per ImageEncoder stage")
    feature_samples: int = param(3, help="n: n x n bilinear samples per projected cell rectangle")
    box_corners: bool = param(True, help="the box's 8 corners join the body joints as distance targets per cell: "
                              "without them two boxes of the same largest side give every cell the same "
                              "condition (docs/reconstruction.md)")
    category: bool = param(True, help="condition every cell on the object category (GT in training, detect's at "
                           "inference); against the exposure bias of free-running decoding (docs/reconstruction.md)")
    category_dim: int = param(16, help="size of the category embedding")
    cell_head: bool = param(True, help="auxiliary per-cell classifier of the code from the cell's condition alone; "
                            "with category and token_noise: GT-box Chamfer 10.7 -> 6.78 cm on the small profile "
                            "(docs/reconstruction.md)")
    cell_loss_weight: float = param(0.5, help="weight of the cell head's cross-entropy in the training loss")
    token_noise: float = param(0.1, help="share of input tokens replaced by random codes in training (exposure bias)")
    input_width: int = param(160, help="CNN input width (images resized, K scaled; crop_size 0 only)")
    input_height: int = param(120, help="CNN input height (crop_size 0 only)")
    crop_size: int = param(0, omit_default=True,
                           help="the CNN reads a crop_size x crop_size crop of the full-resolution frame around the "
                           "object's code cube instead of the whole frame resized (0): each code cell then covers "
                           "several features, not a fraction of one (reconstruction/image_inputs.py)")
    crop_context: float = param(1.1, omit_default=True,
                                help="crop side / side of the bounding square of the code cube's projection (1 holds "
                                "every cell; a little more shows the hands around it)")
    category_dropout: float = param(0.0, omit_default=True,
                                    help="share of training objects whose category embedding is zeroed, so that the "
                                    "image has to tell the shape")
    pose_dropout: float = param(0.0, omit_default=True,
                                help="share of training objects whose joint-distance features are zeroed, so that the "
                                "image has to tell the shape")
    steps: int = param(3000, help="optimisation steps")
    batch_size: int = param(16, help="frames per step")
    lr: float = param(3e-4, help="AdamW learning rate after the warm-up")
    lr_final: float = param(0.05, help="final learning rate / lr (cosine)")
    warmup: int = param(100, help="steps of linear learning-rate warm-up")
    weight_decay: float = param(0.01, help="AdamW weight decay (not on biases and norms)")
    grad_clip: float = param(1.0, help="gradient-norm clip (0 = off)")
    eval_every: int = param(250, help="steps between validations on val (the best cross-entropy is kept)")
    val_max: int = param(256, help="validate on at most this many val frames")
    free_run_max: int = param(64, help="greedy-decode at most this many val frames with the best weights (0 = skip)")
    device: str = device_param()
    threads: int = threads_param()
    log_every: int = param(100, hashed=False, help="steps between progress lines")


def check(p: Params) -> None:
    from hoi_pipeline.reconstruction.conditioning import ORDERS

    if p.order not in ORDERS:
        raise ConfigError(f"train_decoder.order: '{p.order}' is not one of {', '.join(ORDERS)}")
    if p.steps < 1 or p.batch_size < 1 or p.eval_every < 1:
        raise ConfigError("train_decoder: steps, batch_size and eval_every must be >= 1")
    if p.d_model % p.n_heads:
        raise ConfigError(f"train_decoder: d_model {p.d_model} is not a multiple of n_heads {p.n_heads}")
    if p.cell_loss_weight < 0:
        raise ConfigError(f"train_decoder.cell_loss_weight: {p.cell_loss_weight} < 0")
    if not 0.0 <= p.token_noise < 1.0:
        raise ConfigError(f"train_decoder.token_noise: {p.token_noise} is not in [0, 1)")
    if p.input_width < 8 or p.input_height < 8 or not p.cnn_widths:
        raise ConfigError("train_decoder: input size must be >= 8 px and cnn_widths non-empty")
    if p.crop_size != 0 and (p.crop_size < 8 or p.crop_context < 1.0):
        raise ConfigError(f"train_decoder: crop_size {p.crop_size} must be 0 or >= 8, crop_context "
                          f"{p.crop_context} >= 1 (the crop must hold every cell)")
    for name in ("category_dropout", "pose_dropout"):
        if not 0.0 <= getattr(p, name) < 1.0:
            raise ConfigError(f"train_decoder.{name}: {getattr(p, name)} is not in [0, 1)")


def model_config(p: Params, n_codes: int, cells: int, n_joints: int, padding: float) -> dict:
    """The HOICodeModel's checkpoint config (decoder_training.model_config) from ``p``, for a
    PVQ-VAE of ``n_codes`` entries and ``cells`` per axis with grids ``padding`` x the box, and
    ``n_joints`` body joints."""
    from hoi_pipeline.data.categories import CATEGORIES
    from hoi_pipeline.reconstruction import decoder_training

    return decoder_training.model_config(
        n_codes, cells, n_joints, padding, d_model=p.d_model, n_heads=p.n_heads, n_layers=p.n_layers, d_ff=p.d_ff,
        dropout=p.dropout, token_dim=p.token_dim, pe_freqs=p.pe_freqs, image_channels=p.image_channels,
        pose_freqs=p.pose_freqs, pose_dim=p.pose_dim, cnn_widths=p.cnn_widths, cnn_blocks=p.cnn_blocks,
        feature_samples=p.feature_samples, pose_scale=p.pose_scale, input_size=(p.input_width, p.input_height),
        box_corners=p.box_corners, n_categories=len(CATEGORIES) if p.category else 0, category_dim=p.category_dim,
        cell_head=p.cell_head, crop_size=p.crop_size, crop_context=p.crop_context)


def train_config(p: Params):
    """decoder_training.DecoderTrainConfig from ``p``."""
    from hoi_pipeline.reconstruction.decoder_training import DecoderTrainConfig

    return DecoderTrainConfig(steps=p.steps, batch_size=p.batch_size, order=p.order, lr=p.lr,
                              lr_final=p.lr_final, warmup=p.warmup, weight_decay=p.weight_decay,
                              grad_clip=p.grad_clip, eval_every=p.eval_every, val_max=p.val_max,
                              log_every=p.log_every, token_noise=p.token_noise,
                              cell_loss_weight=p.cell_loss_weight, category_dropout=p.category_dropout,
                              pose_dropout=p.pose_dropout, seed=p.seed)


def load_split(data, codes, split: str, model_cfg: dict):
    """DecoderData of one dataset split: the CNN's images (the frame resized or a crop around the
    GT box: reconstruction.image_inputs, by the model config), GT boxes, GT joints, codes of each
    frame's shape. Frames whose shape has no codes (-1: no SDF grid) are left out.

    Returns (DecoderData, number of frames left out).
    """
    import numpy as np

    from hoi_pipeline.reconstruction.decoder_training import DecoderData
    from hoi_pipeline.reconstruction.image_inputs import decoder_images

    if split not in data or "image" not in data[split]:
        return None, 0
    g = data[split]
    n = g["image"].shape[0]
    if n == 0:
        return None, 0
    if "human_joints" not in g:
        raise MissingInputError(f"train_decoder: split '{split}' has no GT body joints to train on (the dataset "
                                "stage stores them for synthetic frames and for registered BEHAVE bodies); set "
                                "train_decoder.weights to shipped weights")
    shape_index = np.asarray(g["shape_index"][:], np.int64)
    frame_codes = codes[shape_index].reshape(n, -1)
    keep = np.flatnonzero((frame_codes >= 0).all(1))
    centre, R = np.asarray(g["object_box_center"][:], np.float32), np.asarray(g["object_box_R"][:], np.float32)
    dims = np.asarray(g["object_box_dims"][:], np.float32)
    images, K = [], []
    for s in range(0, n, 256):
        e = min(n, s + 256)
        im, k = decoder_images(np.asarray(g["image"][s:e]), np.asarray(g["K"][s:e]), centre[s:e], R[s:e], dims[s:e],
                               model_cfg)
        images.append(im)
        K.append(k)
    d = DecoderData(np.concatenate(images), np.concatenate(K), centre, R, dims,
                    np.asarray(g["human_joints"][:], np.float32), frame_codes.astype(np.int64),
                    np.asarray(g["category"][:], np.int64))
    return d.subset(keep), int(n - len(keep))


def body_joint_count(data) -> int:
    """J, the body joints the transformer reads: the heads of Anny's MAIN_BONES, which the human
    stage writes for every dataset and the dataset stage stores as its GT (synthetic frames, and
    BEHAVE bodies registered to Anny). J is Anny's, not the dataset's: GT joints of another count
    are an error rather than a model the human stage could not feed."""
    from hoi_pipeline.human.anny_body import MAIN_BONES

    for split in ("train", "val", "test"):
        key = f"{split}/human_joints"
        if key in data and data[key].shape[1] != len(MAIN_BONES):
            raise MissingInputError(f"train_decoder: the dataset's {key} has {data[key].shape[1]} joints per frame, "
                                    f"not the {len(MAIN_BONES)} Anny MAIN_BONES heads that the human stage writes")
    return len(MAIN_BONES)


def inputs_used(p: Params) -> tuple[str, ...]:
    """encode's codes are read only to train: installing shipped weights checks them against the
    PVQ-VAE and the dataset, so `make demo` does not encode its shapes."""
    return ("dataset", "train_pvqvae") if p.weights else ("dataset", "encode", "train_pvqvae")


def run(ctx, p: Params) -> dict:
    import time

    import numpy as np

    from hoi_pipeline import checkpoints
    from hoi_pipeline.reconstruction import decoder_training as lib

    check(p)
    pv = checkpoints.load_checkpoint(ctx.input_dir("train_pvqvae") / "pvqvae.pt", "PVQVAE")
    n_codes, cells = int(pv["config"]["n_codes"]), int(pv["config"]["cells"])
    padding = float(pv["data"]["padding"])
    data = ctx.input("dataset")
    n_joints = body_joint_count(data)
    path = ctx.output_path(CHECKPOINT)
    if p.weights:
        ckpt = checkpoints.install_weights(p.weights, path, lib.MODEL, lib.build_model)
        tf = ckpt["config"]["transformer"]
        body_joints = ckpt["config"].get("body_joints", tf["n_joints"])
        if (tf["n_codes"], tf["cells"], body_joints) != (n_codes, cells, n_joints):
            raise MissingInputError(
                f"{p.weights}: HOICodeModel for N={tf['n_codes']}, k={tf['cells']}, J={body_joints}; the PVQ-VAE "
                f"has N={n_codes}, k={cells} and the dataset J={n_joints} joints")
        ctx.write_history(ckpt.get("history", {}))
        return {"installed": p.weights, "best_step": ckpt["data"].get("best_step"),
                "best_val_ce": ckpt["data"].get("best_val_ce"), "order": ckpt["data"].get("order")}

    codes = np.asarray(ctx.input("encode")["codes"][:])
    if codes.shape[1:] != (cells,) * 3:
        raise MissingInputError(f"train_decoder: encode's codes are {codes.shape[1:]}, the PVQ-VAE has k={cells}")
    mcfg = model_config(p, n_codes, cells, n_joints, padding)
    train, dropped_train = load_split(data, codes, "train", mcfg)
    val, dropped_val = load_split(data, codes, "val", mcfg)
    if train is None or train.n == 0:
        raise MissingInputError("train_decoder: the dataset artifact has no training frames with codes "
                                "(dataset.n_train = 0, or no shape of theirs has an SDF grid)")
    if val is None:
        val = train.subset(np.arange(0))
    tcfg = train_config(p)
    device = training_device(p)
    ctx.log(f"training on {train.n} frames, validating on {min(val.n, p.val_max)}, k={cells} "
            f"({cells ** 3} steps), N={n_codes}, order {p.order}, {p.steps} steps, device {device}")
    t0 = time.perf_counter()
    ckpt, hist = ctx.train(lib.train_decoder, train, val, mcfg, tcfg, device=device, free_run_max=p.free_run_max,
                           state_path=ctx.scratch_path("train_state.pt"))  # a killed run resumes
    seconds = time.perf_counter() - t0
    n_params = sum(v.numel() for v in ckpt["state"].values())
    data_rec = {"dataset_key": ctx.input_dir("dataset").name, "encode_key": ctx.input_dir("encode").name,
                "pvqvae_key": ctx.input_dir("train_pvqvae").name, "order": p.order,
                "train_frames": train.n, "val_frames": int(min(val.n, p.val_max)),
                "frames_without_codes": dropped_train + dropped_val, "best_step": ckpt["best_step"],
                "best_val_ce": ckpt["best_val_ce"], "best_val_accuracy": ckpt["best_val_accuracy"],
                "train_config": ckpt["train_config"]}
    checkpoints.save_checkpoint(path, model=lib.MODEL, config=mcfg, state=ckpt["state"], history=hist,
                                data=data_rec)
    ctx.write_history(hist)
    return {"train_frames": train.n, "val_frames": data_rec["val_frames"],
            "frames_without_codes": data_rec["frames_without_codes"], "order": p.order, "device": device,
            "parameters": int(n_params), "best_step": ckpt["best_step"], "best_val_ce": ckpt["best_val_ce"],
            "best_val_accuracy": ckpt["best_val_accuracy"], "uniform_ce": float(np.log(n_codes)),
            "first_loss": hist["loss"][0], "final_loss": hist["loss"][-1],
            "val_free_run": {k[len("free_run_"):]: v[0] for k, v in hist.items() if k.startswith("free_run_")} or None,
            "seconds": round(seconds, 2),
            "seconds_per_step": seconds / p.steps}


def inspect_png(folder, sample: int, png, params: Params, split: str | None = None) -> None:
    """Training curves from the checkpoint's history: the loss per logged step; the train and
    validation cross-entropy and the validation accuracy per evaluation."""
    from pathlib import Path

    from hoi_pipeline import checkpoints
    from hoi_pipeline.viz import drawing

    h = checkpoints.training_history(folder, CHECKPOINT)
    drawing.save_charts(Path(png), [
        ("training loss", "step", [("loss", h["step"], h["loss"])]),
        ("cross-entropy", "step", [("train", h["eval_step"], h["train_ce"]), ("val", h["eval_step"], h["val_ce"])]),
        ("val accuracy", "step", [("accuracy", h["eval_step"], h["val_accuracy"])]),
    ])


export = weights_export(CHECKPOINT)
