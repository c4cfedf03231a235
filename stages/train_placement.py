"""Stage `train_placement`: learn where the object sits relative to the reconstructed body.

Reads detect's boxes and human's aligned bodies on frames that neither network trained on
(pipeline.yaml maps its inputs to placement_frames, placement_detect and placement_human: the
detect and human modules with the profile's params, run on those frames' train split), and the GT
of those frames. Per frame it places detect's object centre as decode does (anchor_to_body with
``anchor_shift``: hoi_pipeline/placement/learned.py), then fits hoi_pipeline.placement.placement_mlp's MLPs to what score's Procrustes needs of the
box (placement_mlp.targets): the body-frame offset that moves that centre to where the GT object sits
relative to the reconstructed body, and (``dims_members``, ``rotation_members`` > 0) the log
factors on detect's box dims and the body-frame turn of its rotation. A seeded ``val_fraction`` of
the frames is held out; ``members`` MLPs (centre), ``dims_members`` (dims) and
``rotation_members`` (rotation) are trained from different seeds (part k from ``seed + k``), each
keeping its epoch with the lowest mean val error, and each ensemble averages its members. With ``mirror`` (default) the
members also train on every frame's mirror image across the body's sagittal plane (a person
carrying a suitcase in the left hand, mirrored, carries it in the right), and the model averages
its output with the mirrored output for the mirror image, so it treats both sides of the body
alike (placement_mlp.build_model). decode applies the model with ``decode.placement=learned``. With
``weights`` set it installs those shipped weights instead of training.

Artifact:

    model.pt   checkpoint (hoi_pipeline/checkpoints.py): model "PlacementMLP", config = n_features,
               hidden, dropout, members, dims_members, rotation_members, mirror, anchor_shift,
               the number of joints and categories (placement_mlp.build_placement rebuilds it);
               history = per part ("centre", "dims", "rotation") per member its validations
               (loss, val error x 100: cm; log factor; rad) and best epoch, and the ensemble's val
               error; data = the artifacts it was trained from
"""

from __future__ import annotations

from dataclasses import dataclass

from hoi_pipeline.checkpoints import WEIGHTS_FORMAT
from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param
from stages._common import threads_param, weights_export, weights_param

VERSION = 3  # 2: an ensemble of members, each member seeded (dropout included); 3: mirror, dims, rotation
MODEL = "PlacementMLP"
CHECKPOINT = "model.pt"
FORMATS = (WEIGHTS_FORMAT,)  # `hoi export` (checkpoints.export_weights)


@dataclass(frozen=True)
class Params:
    seed: int = param(0, minimum=0, help="seeds the val frames and each member (part k from seed + k)")
    weights: str = weights_param(MODEL)
    anchor_shift: float = param(0.5, help="the anchor_to_body shift of the centre the model corrects, recorded in "
                                "its checkpoint: decode.placement=learned anchors with it, not with decode.anchor_shift "
                                "(which places boxes without a model), so that the model corrects the box it learned "
                                "on. 0.5 as decode's profiles: correcting the unshifted centre (0) gave 8.96 against "
                                "8.75 cm on the val split (docs/reconstruction.md)")
    hidden: int = param(128, minimum=1, help="units of each of the MLP's two hidden layers (chosen on the val split: "
                        "8.75 cm against 8.87 for 256 and 8.95 for 64)")
    dropout: float = param(0.2, help="dropout after each hidden layer (val: 0.2 8.75 cm, 0.4 8.79)")
    members: int = param(5, minimum=1, help="MLPs from different seeds whose offsets are averaged (val: five 8.50 cm, "
                         "one 8.75)")
    dims_members: int = param(2, minimum=0, help="MLPs for the log factors on detect's box dims (0: keep its dims; "
                              "test Chamfer 12.07 -> 11.89 cm with them, docs/decisions.md)")
    rotation_members: int = param(2, minimum=0, help="MLPs for the body-frame turn of detect's box (0: keep its "
                                  "rotation; test Chamfer 11.89 -> 11.47 cm with them, docs/decisions.md)")
    mirror: bool = param(True, help="train on every frame's left-right mirror image too; the model averages its "
                         "offset with the mirrored one of the mirror image, so it treats both sides of the body "
                         "alike (test Chamfer 12.34 -> 12.07 cm, docs/decisions.md)")
    epochs: int = param(150, minimum=1, help="passes over the frames (with mirror, twice as many of them); each "
                        "member keeps its epoch of lowest val error")
    batch_size: int = param(64, minimum=1, help="frames per training step")
    lr: float = param(1e-3, help="AdamW's learning rate")
    weight_decay: float = param(1e-3, minimum=0.0, help="AdamW's decoupled weight decay (val: 1e-3 and 1e-2 both "
                                "8.75 cm)")
    val_fraction: float = param(0.1, help="share of the frames held out to choose each member's epoch")
    eval_every: int = param(10, minimum=1, help="epochs between validations")
    threads: int = threads_param(1, "A small MLP: 1 is fastest")


def check(p: Params) -> None:
    """Param values a run would refuse, before any stage runs (Runner._check_params)."""
    if not 0.0 <= p.anchor_shift <= 1.0:
        raise ConfigError(f"train_placement.anchor_shift: {p.anchor_shift} is not in [0, 1]")
    if not 0.0 < p.val_fraction < 1.0:
        raise ConfigError(f"train_placement.val_fraction: {p.val_fraction} is not in (0, 1)")
    if not 0.0 <= p.dropout < 1.0:
        raise ConfigError(f"train_placement.dropout: {p.dropout} is not in [0, 1)")
    if not p.lr > 0:
        raise ConfigError(f"train_placement.lr: {p.lr} must be > 0")


def inputs_used(p: Params) -> tuple[str, ...]:
    """Shipped weights read nothing upstream."""
    return () if p.weights else ("dataset", "detect", "human")


def train_config(p: Params):
    """placement_mlp.TrainConfig of these params (the one source of its values)."""
    from hoi_pipeline.placement import placement_mlp

    return placement_mlp.TrainConfig(hidden=p.hidden, dropout=p.dropout, epochs=p.epochs, batch_size=p.batch_size,
                                     lr=p.lr, weight_decay=p.weight_decay, eval_every=p.eval_every, members=p.members)


def run(ctx, p: Params) -> dict:
    from hoi_pipeline import checkpoints

    check(p)
    dest = ctx.output_path(CHECKPOINT)
    if p.weights:
        from hoi_pipeline.placement.placement_mlp import build_placement

        ckpt = checkpoints.install_weights(p.weights, dest, MODEL, build_placement)
        return {"installed": p.weights, "val_cm": ckpt["history"].get("centre", {}).get("best_val"), "config": ckpt["config"]}
    import time

    import numpy as np
    import torch

    from hoi_pipeline.placement import placement_mlp
    from hoi_pipeline.placement.learned import placement_inputs

    if p.threads > 0:
        torch.set_num_threads(p.threads)
    detect, human = ctx.input("detect"), ctx.input("human")
    split = detect.attrs.get("split")
    if human.attrs.get("split") != split:
        raise MissingInputError(f"train_placement: detect ran on split '{split}', human on '{human.attrs.get('split')}'")
    gt = ctx.input("dataset")[split]
    if "human_vertices" not in gt:
        raise MissingInputError(f"train_placement: split '{split}' of the dataset has no GT Anny bodies to train on")
    t0 = time.perf_counter()
    d = placement_inputs(detect, human, p.anchor_shift, gt)
    n = len(d["X"])
    n_val = max(1, int(round(p.val_fraction * n)))
    if n - n_val < 2:
        raise MissingInputError(f"train_placement: {n} frames on split '{split}' leave fewer than 2 to train on")
    order = np.random.default_rng(p.seed).permutation(n)
    val, tr = order[:n_val], order[n_val:]
    joints, categories = int(human["joints"].shape[1]), int(detect["category_scores"].shape[1])
    try:
        mirror = placement_mlp.body_feature_mirror(categories, joints) if p.mirror else None
    except ValueError as e:
        raise MissingInputError(f"train_placement: human's joints cannot be mirrored: {e}") from None
    ctx.log(f"training on {len(tr)} frames ({n_val} val), {d['X'].shape[1]} features"
            + (", and their mirror images" if p.mirror else ""))
    config = {"n_features": int(d["X"].shape[1]), "hidden": p.hidden, "dropout": p.dropout, "members": p.members,
              "dims_members": p.dims_members, "rotation_members": p.rotation_members, "mirror": p.mirror,
              "anchor_shift": p.anchor_shift, "joints": joints, "categories": categories}
    cfg = train_config(p)
    state, history = placement_mlp.train_parts(d["X"], d["Y"], tr, val, cfg, config, p.seed, log=ctx.log,
                                               mirror=mirror,
                                               state_path=lambda part: ctx.scratch_path(f"train_state_{part}.pt"))
    history["seconds"] = round(time.perf_counter() - t0, 2)
    checkpoints.save_checkpoint(dest, model=MODEL, config=config, state=state, history=history,
                                data={"dataset": ctx.input_dir("dataset").name, "detect": ctx.input_dir("detect").name,
                                      "human": ctx.input_dir("human").name, "split": split,
                                      "train_frames": int(len(tr)), "val_frames": int(n_val)})
    return {"train_frames": int(len(tr)), "val_frames": int(n_val), "members": p.members, **_val_errors(history)}


def _val_errors(history: dict) -> dict:
    """The summary's val errors of the centre (cm) and, where trained, the dims (x 100 |log factor
    error|: about the dims' relative error, %) and the rotation (degrees), each beside that of
    detect's uncorrected box; the centre members' best epochs; the training seconds."""
    import numpy as np

    centre = history["centre"]
    summary = {"best_epochs": [m["best_epoch"] for m in centre["members"]],
               "val_cm": round(centre["best_val"], 3), "val_cm_uncorrected": round(centre["val_uncorrected"], 3),
               "seconds": history["seconds"]}
    if "dims" in history:
        summary.update(val_dims_log_pct=round(history["dims"]["best_val"], 3),
                       val_dims_log_pct_uncorrected=round(history["dims"]["val_uncorrected"], 3))
    if "rotation" in history:  # x 100 |axis-angle error| (rad) -> degrees
        summary.update({f"val_rotation_deg{tail}": round(float(np.degrees(history["rotation"][key] / 100)), 3)
                        for tail, key in (("", "best_val"), ("_uncorrected", "val_uncorrected"))})
    return summary


def inspect_png(folder, sample: int, png, params: Params, split: str | None = None) -> None:
    """Training curves from the checkpoint's history: for each head that was trained (centre in
    cm, dims in %, rotation in degrees), each ensemble member's validation error per logged
    epoch; the titles give the error of the uncorrected boxes."""
    from pathlib import Path

    import numpy as np

    from hoi_pipeline import checkpoints
    from hoi_pipeline.viz import drawing

    h = checkpoints.training_history(folder, CHECKPOINT)
    # the val errors are x 100 (placement_mlp.train): cm, about %, and centiradians, shown in degrees
    heads = (("centre", "cm", 1.0), ("dims", "%", 1.0), ("rotation", "deg", np.degrees(1.0) / 100))
    charts = []
    for head, unit, to_unit in heads:
        if head not in h:  # dims or rotation with 0 members: the box keeps detect's
            continue
        series = [(f"member {i}", checkpoints.record_series(m["epochs"], "epoch"),
                   np.asarray(checkpoints.record_series(m["epochs"], "val")) * to_unit)
                  for i, m in enumerate(h[head]["members"])]
        charts.append((f"{head} val {unit} (uncorrected {h[head]['val_uncorrected'] * to_unit:.3g})", "epoch", series))
    drawing.save_charts(Path(png), charts)


export = weights_export(CHECKPOINT)
