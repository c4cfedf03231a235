"""Learned object placement: a correction of detect's (anchored) object box - its centre, its dims
and its rotation - read in the reconstructed body's frame.

Why. Score aligns the reconstructed body onto the GT body (similarity Procrustes) and carries the
object with it, so what counts is where the object sits *relative to the body*. detect reads the
object's box from the image alone; the body's joints also say where a chair's seat, a held box or
a pushed table must be relative to the pelvis, the hands and the feet. A few small MLPs read both
and predict, averaged, the offset that moves the anchored centre (placement.anchor.anchor_to_body) to
where the GT object sits relative to the reconstructed body: the GT centre mapped through the
inverse of score's Procrustes. Two smaller ensembles predict the factors on the box's dims that
give, after that alignment's scale, the GT box's dims, and the turn of the box (in the body
frame) that gives, after the alignment's rotation, the GT box's orientation: the alignment turns
the object with the body's orientation error (about 15 degrees on average), which the joints
partly reveal. They are trained on frames that neither detect nor the body regressor saw
(pipeline.yaml: placement_frames), so their inputs carry the errors those networks make on new
images, as on the test split.

Body frame (per image, metres): the origin is the centre of the box of detect's human orientation
around the body's vertices (the point decode's anchor reads the body's depth from); z is detect's
human-box up axis (accurate to about a degree); the box's x and y are turned about z to the body's
heading (body.fitting.heading_difference), so -y is where the body faces. Everything the MLPs read
and predict is expressed in it, which makes the correction independent of where the person
stands in the image and which way they face.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

# Features, in this order (D = 98 with 21 joints and 20 categories):
#   object centre (3, m) | log object dims (3) | object box x and y axes (6) |
#   category scores (C) | body joints (3 J, m) | log human box dims (3)

# Outputs (targets), in this order: the centre's offset (3, body frame, m) | the log of the
# factor on each of detect's box dims (3, in the order of detect's box axes) | the turn of the
# box, an axis-angle vector in the body frame (3, rad): R -> F exp(w) F^T R
OUTPUTS = 9
OFFSET_MIRROR = np.array([-1.0, 1.0, 1.0])
"""The body frame's left-right mirror (x -> -x, the body's sagittal plane) on an offset."""
DIMS_MIRROR = np.ones(3)
"""... on log dims factors (the mirror keeps a box's dims and its axis order) ..."""
ROTATION_MIRROR = np.array([1.0, -1.0, -1.0])
"""... and on an axis-angle turn (M exp(w) M = exp(-M w): a reflection reverses the sense of turn)."""


class Part(NamedTuple):
    """One ensemble of the placement: its outputs' columns, their mirror, and the checkpoint
    config key (the train_placement param) that holds its number of MLPs."""

    name: str
    cols: slice
    mirror: np.ndarray
    members_key: str


PARTS = (Part("centre", slice(0, 3), OFFSET_MIRROR, "members"), Part("dims", slice(3, 6), DIMS_MIRROR, "dims_members"),
         Part("rotation", slice(6, 9), ROTATION_MIRROR, "rotation_members"))


def body_frames(body_vertices, human_box_R, root_R) -> tuple[np.ndarray, np.ndarray]:
    """The body frame of each image.

    Args:
        body_vertices: (N, V, 3) aligned body vertices, camera frame, m.
        human_box_R: (N, 3, 3) detect's human box rotations, box -> camera.
        root_R: (N, 3, 3) the aligned body's root rotations, body -> camera.

    Returns:
        origin (N, 3) float64 m, camera frame; F (N, 3, 3) float64, body frame -> camera
        (columns: x, y, z axes; z = the box's up axis, -y the body's heading).
    """
    from hoi_pipeline.human.fitting import heading_difference
    from hoi_pipeline.geometry.boxes import box_from_points
    from hoi_pipeline.geometry.rotation import axis_angle_to_matrix

    box_R = np.asarray(human_box_R, np.float64)
    origin, _ = box_from_points(np.asarray(body_vertices, np.float64), box_R)
    turn = -heading_difference(np.asarray(root_R, np.float64), box_R)  # the box's heading onto the body's
    F = axis_angle_to_matrix(box_R[:, :, 2] * turn[:, None]) @ box_R
    return origin, F


def to_frame(points, origin, F) -> np.ndarray:
    """(N, ..., 3) camera-frame points -> the body frame: F^T (p - origin)."""
    points = np.asarray(points, np.float64)
    shape = points.shape
    local = (points.reshape(shape[0], -1, 3) - origin[:, None]) @ F
    return local.reshape(shape)


def from_frame(local, origin, F) -> np.ndarray:
    """(N, 3) body-frame points -> camera frame: origin + F p."""
    return np.einsum("nij,nj->ni", F, np.asarray(local, np.float64)) + origin


def features(centre, object_dims, object_R, category_scores, joints, human_dims, origin, F) -> np.ndarray:
    """What the placement MLP reads, per image (layout in the module's comment above).

    Args:
        centre: (N, 3) the object box centre to correct (anchored), camera frame, m.
        object_dims: (N, 3) detect's object box dims, m. object_R: (N, 3, 3) its rotation.
        category_scores: (N, C) detect's category softmax.
        joints: (N, J, 3) the aligned body's joints, camera frame, m.
        human_dims: (N, 3) detect's human box dims, m.
        origin, F: :func:`body_frames`.

    Returns:
        (N, 12 + C + 3 J + 3) float32.
    """
    n = len(origin)
    axes = np.einsum("nji,njk->nik", F, np.asarray(object_R, np.float64))[:, :, :2]  # box x, y in the body frame
    parts = [to_frame(centre, origin, F), np.log(np.asarray(object_dims, np.float64)),
             axes.transpose(0, 2, 1).reshape(n, 6), np.asarray(category_scores, np.float64),
             to_frame(joints, origin, F).reshape(n, -1), np.log(np.asarray(human_dims, np.float64))]
    return np.concatenate(parts, axis=1).astype(np.float32)


def feature_mirror(n_categories: int, joint_mirror) -> tuple[np.ndarray, np.ndarray]:
    """The features of the mirror image of a scene, as a signed permutation of its features.

    Mirroring a scene across the body's sagittal plane (the body frame's x -> -x) keeps the body
    frame (its up axis and heading lie in that plane) and negates the x of every point in it; a
    box turns into the box whose own x axis is flipped (R -> M R M, M = diag(-1, 1, 1), so that
    it stays a rotation), the joints trade sides, and the category and the dims stay. Then
    ``mirrored[:, k] = sign[k] * X[:, index[k]]`` (tests: equal to the features of the mirrored
    scene).

    Args:
        n_categories: C. joint_mirror: (J,) index of each joint's mirror
            (body.fitting.mirror_maps().bones for the MAIN_BONES joints).

    Returns:
        (index (D,) int64, sign (D,) float32).
    """
    joint_mirror = np.asarray(joint_mirror, np.int64)
    joints = (12 + n_categories + 3 * joint_mirror[:, None] + np.arange(3)).reshape(-1)
    index = np.concatenate([np.arange(12 + n_categories), joints, 12 + n_categories + 3 * len(joint_mirror) + np.arange(3)])
    sign = np.ones(len(index), np.float32)
    sign[[0, 7, 8, 9]] = -1.0  # centre x; the flipped box x axis keeps its x and negates y, z; the y axis negates x
    sign[12 + n_categories:12 + n_categories + 3 * len(joint_mirror):3] = -1.0  # joint x
    return index, sign


def body_feature_mirror(n_categories: int, n_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`feature_mirror` for features of the MAIN_BONES joints that human writes.

    Raises:
        ValueError: when the features carry another number of joints.
    """
    from hoi_pipeline.human.fitting import mirror_maps

    bones = mirror_maps().bones
    if len(bones) != n_joints:
        raise ValueError(f"the mirror knows the {len(bones)} MAIN_BONES joints, the features carry {n_joints}")
    return feature_mirror(n_categories, bones)


def targets(centre, object_R, object_dims, origin, F, body_vertices, gt_body_vertices, gt_centre, gt_R,
            gt_dims) -> np.ndarray:
    """What each frame's box needs for score's alignment: the body-frame offset of its centre, the
    log factors on its dims and the body-frame turn of its rotation.

    Score maps the reconstructed body onto the GT body by a similarity (s, Q, t) and the object
    with it, so the object's centre should be at ``Q^T (c_gt - t) / s`` before it (the GT centre
    seen from the reconstructed body); its box, turned by Q and scaled by s, should be the GT box,
    written in the order of the box's own axes after the alignment
    (geometry.boxes.box_in_axis_order: a box right up to its symmetry is right): the factor on dim
    i is ``d_gt,i / (s d_i)`` and the rotation should be ``Q^T R_gt``, which is ``R`` turned by
    ``w = log(F^T Q^T R_gt R^T F)`` in the body frame.

    Args:
        centre: (N, 3) the centre the offset corrects, camera frame, m.
        object_R: (N, 3, 3) and object_dims (N, 3) m: the box whose dims and rotation are
            corrected (detect's).
        origin, F: :func:`body_frames`.
        body_vertices, gt_body_vertices: (N, V, 3) the reconstructed and the GT body (same topology).
        gt_centre: (N, 3), gt_R (N, 3, 3), gt_dims (N, 3): the GT object box, camera frame, m.

    Returns:
        (N, OUTPUTS) float32: offsets (body frame, m) | log dims factors | turns (body frame, rad).
    """
    from scipy.spatial.transform import Rotation

    from hoi_pipeline.geometry.boxes import box_in_axis_order
    from hoi_pipeline.geometry.procrustes import similarity_procrustes

    gt_centre = np.asarray(gt_centre, np.float64)
    n = len(gt_centre)
    seen, log_dims, turn = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3, 3))
    for i in range(n):
        sim = similarity_procrustes(np.asarray(body_vertices[i], np.float64), np.asarray(gt_body_vertices[i], np.float64))
        seen[i] = sim.rotation.T @ (gt_centre[i] - sim.translation) / sim.scale
        R = np.asarray(object_R[i], np.float64)
        gt_R_i, dims = box_in_axis_order(sim.rotation @ R, gt_R[i], gt_dims[i])
        log_dims[i] = np.log(dims / (sim.scale * np.asarray(object_dims[i], np.float64)))
        turn[i] = F[i].T @ sim.rotation.T @ gt_R_i @ R.T @ F[i]
    offsets = to_frame(seen, origin, F) - to_frame(centre, origin, F)
    return np.concatenate([offsets, log_dims, Rotation.from_matrix(turn).as_rotvec()], axis=1).astype(np.float32)


def turn_boxes(object_R, turns, F) -> np.ndarray:
    """(N, 3, 3) box rotations turned by (N, 3) body-frame axis-angle turns: ``F exp(w) F^T R``."""
    from hoi_pipeline.geometry.rotation import axis_angle_to_matrix

    return F @ axis_angle_to_matrix(np.asarray(turns, np.float64)) @ F.transpose(0, 2, 1) @ np.asarray(object_R, np.float64)


@dataclass(frozen=True)
class TrainConfig:
    """The loop's settings: all but huber_m from train_placement's Params (stages/train_placement.py
    train_config; members per part, from the checkpoint config, in :func:`train_parts`)."""

    hidden: int
    dropout: float
    epochs: int
    batch_size: int
    lr: float
    weight_decay: float
    eval_every: int
    members: int  # MLPs trained from different seeds, their outputs averaged
    huber_m: float = 0.05  # smooth-L1 beta: errors beyond 0.05 (5 cm; 5 % of a dim) count linearly


def build_model(n_features: int, hidden: int, dropout: float, members: int = 1, mirror=None,
                output_mirror=OFFSET_MIRROR):
    """Standardisation (buffers, set from the training frames), then ``members`` MLPs with two
    hidden layers whose (N, 3) outputs are averaged.

    With ``mirror`` (:func:`feature_mirror`'s (index, sign)) the model is mirror-equivariant by
    construction: it averages its output for the scene with the mirrored output
    (``output_mirror``: OFFSET_MIRROR, DIMS_MIRROR or ROTATION_MIRROR) for the mirror image, ``(f(x) + S f(M x)) /
    2``, so the mirror image of a scene gets exactly the mirror image of its output. Training fits
    ``raw`` (f) to the frames and their mirror images."""
    import torch
    from torch import nn

    def mlp():
        return nn.Sequential(nn.Linear(n_features, hidden), nn.ReLU(), nn.Dropout(dropout),
                             nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 3))

    class PlacementMLP(nn.Module):
        def __init__(self):
            super().__init__()
            self.register_buffer("mean", torch.zeros(n_features))
            self.register_buffer("std", torch.ones(n_features))
            self.members = nn.ModuleList(mlp() for _ in range(members))
            self.mirrored = mirror is not None
            if self.mirrored:
                self.register_buffer("mirror_index", torch.as_tensor(mirror[0], dtype=torch.int64))
                self.register_buffer("mirror_sign", torch.as_tensor(mirror[1], dtype=torch.float32))
                self.register_buffer("output_sign", torch.as_tensor(output_mirror, dtype=torch.float32))

        def raw(self, x):
            z = (x - self.mean) / self.std
            return torch.stack([m(z) for m in self.members]).mean(0)

        def forward(self, x):
            if not self.mirrored:
                return self.raw(x)
            both = self.raw(torch.cat([x, x[:, self.mirror_index] * self.mirror_sign]))
            return 0.5 * (both[:len(x)] + both[len(x):] * self.output_sign)

    return PlacementMLP()


def _train_member(model, x, y, xv, yv, cfg: TrainConfig, log) -> tuple[dict, list, int]:
    """Fit one member MLP (its own RNG state set by the caller); keep its lowest-val-error state."""
    import torch

    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    epochs, best, best_state, best_epoch = [], float("inf"), None, 0
    for epoch in range(1, cfg.epochs + 1):
        model.train()
        order, total = torch.randperm(len(x)), 0.0
        for s in range(0, len(x), cfg.batch_size):
            idx = order[s:s + cfg.batch_size]
            loss = torch.nn.functional.smooth_l1_loss(model.raw(x[idx]), y[idx], beta=cfg.huber_m)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        if epoch % cfg.eval_every and epoch != cfg.epochs:
            continue
        model.eval()
        with torch.no_grad():
            val = float((model(xv) - yv).norm(dim=1).mean() * 100)
        epochs.append({"epoch": epoch, "loss": total / len(x), "val": val})
        log(f"epoch {epoch}: loss {total / len(x):.5f}, val {val:.2f}")
        if val < best:
            best, best_epoch = val, epoch
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
    return best_state, epochs, best_epoch


def train(X, Y, X_val, Y_val, cfg: TrainConfig, seed: int, log=print, mirror=None,
          output_mirror=OFFSET_MIRROR, state_path=None) -> tuple[dict, dict]:
    """Fit ``cfg.members`` MLPs to (N, 3) targets Y (offsets, m, log dims factors or turns, rad: one
    part of :func:`targets`) from features X (N, D), each from its own seed (``seed * 1000 + i``:
    initialisation, order and dropout), each keeping the epoch with its lowest val error; the
    model averages them. The val error is the mean Euclidean norm of the residual x 100 (cm for
    offsets; about the relative error, %, for log factors; centiradians for turns). With ``mirror`` (:func:`feature_mirror`)
    the model is mirror-equivariant (:func:`build_model`, ``output_mirror``) and the members train
    on the frames and their mirror images (twice the frames an epoch; standardised by the
    statistics of both). Deterministic for a seed on one thread; the global torch RNG is left as
    it was. With ``state_path`` every finished member is saved there, and a run that finds the
    file (one killed part-way) keeps the members it holds and trains the rest: each member draws
    from its own seed only, so the result is the same bytes as a run straight through.

    Returns:
        (the ensemble's state_dict, history: per member its validations [{epoch, loss, val}] and
        best epoch; best_val, the ensemble's val error; val_uncorrected, that of the output 0).
    """
    import torch

    from hoi_pipeline import checkpoints

    x, y = torch.as_tensor(X, dtype=torch.float32), torch.as_tensor(Y, dtype=torch.float32)
    xv, yv = torch.as_tensor(X_val, dtype=torch.float32), torch.as_tensor(Y_val, dtype=torch.float32)
    with torch.random.fork_rng(devices=[]):  # the members' weights are set below
        model = build_model(X.shape[1], cfg.hidden, cfg.dropout, cfg.members, mirror, output_mirror)
    if mirror is not None:  # every frame also as its mirror image
        x = torch.cat([x, x[:, model.mirror_index] * model.mirror_sign])
        y = torch.cat([y, y * model.output_sign])
    model.mean.copy_(x.mean(0))
    model.std.copy_(x.std(0) + 1e-6)
    history = {"members": [], "val_uncorrected": float(yv.norm(dim=1).mean() * 100)}
    done = (checkpoints.load_train_state(state_path) or {"members": []})["members"]
    if done:
        log(f"placement: resuming with {len(done)} of {cfg.members} members trained")
    for i in range(cfg.members):
        if i < len(done):
            state, epochs, best_epoch = done[i]["state"], done[i]["epochs"], done[i]["best_epoch"]
        else:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed * 1000 + i)  # initialisation, batch order and dropout
                single = build_model(X.shape[1], cfg.hidden, cfg.dropout, 1, mirror, output_mirror)
                single.mean.copy_(model.mean)
                single.std.copy_(model.std)
                state, epochs, best_epoch = _train_member(single, x, y, xv, yv, cfg,
                                                          lambda m, i=i: log(f"placement member {i} {m}"))
            state = {k[len("members.0."):]: v for k, v in state.items() if k.startswith("members.0.")}
            done.append({"state": state, "epochs": epochs, "best_epoch": best_epoch})
            if state_path is not None:
                checkpoints.save_train_state(state_path, {"members": done})
        model.members[i].load_state_dict(state)
        history["members"].append({"epochs": epochs, "best_epoch": best_epoch})
    model.eval()
    with torch.no_grad():
        history["best_val"] = float((model(xv) - yv).norm(dim=1).mean() * 100)
    log(f"placement: {cfg.members} members, val {history['best_val']:.2f} (uncorrected {history['val_uncorrected']:.2f})")
    return {k: v.clone() for k, v in model.state_dict().items()}, history


def train_parts(X, Y, train_rows, val_rows, cfg: TrainConfig, config: dict, seed: int, log=print, mirror=None,
                state_path=None) -> tuple[dict, dict]:
    """Fit each part of :data:`PARTS` (centre, dims, rotation) with :func:`train`: part k from seed
    ``seed + k``, with ``config[part.members_key]`` members (a part with 0 is left out and the box
    keeps detect's dims or rotation).

    Args:
        X: (N, D) features; Y: (N, OUTPUTS) targets (:func:`targets`); train_rows, val_rows: the
            indices of the training and the validation frames.
        config: a train_placement checkpoint's config (its members counts are read).
        mirror: :func:`body_feature_mirror`'s (index, sign), or None.
        state_path: a function of a part's name giving the file its finished members are saved
            to (:func:`train`'s ``state_path``), or None.

    Returns:
        (the state_dict of :func:`build_placement`'s model of ``config``, history: {part name:
        :func:`train`'s history}).
    """
    import dataclasses

    state, history = {}, {}
    for k, part in enumerate(PARTS):
        members = config[part.members_key]
        if not members:
            continue
        log(f"{part.name}: {members} members")
        got, history[part.name] = train(X[train_rows], Y[train_rows, part.cols], X[val_rows], Y[val_rows, part.cols],
                                        dataclasses.replace(cfg, members=members), seed + k, log=log, mirror=mirror,
                                        output_mirror=part.mirror,
                                        state_path=state_path(part.name) if state_path else None)
        state.update({f"parts.{part.name}.{key}": v for key, v in got.items()})
    return state, history


def build_placement(config: dict):
    """The model of a train_placement checkpoint's ``config``: the centre ensemble and, with
    ``dims_members`` / ``rotation_members`` > 0, the dims and rotation ensembles; its (N, D) ->
    (N, OUTPUTS) forward puts their outputs in the layout of :func:`targets` (0 for a part it
    does not have: detect's dims or rotation kept)."""
    import torch
    from torch import nn

    mirror = body_feature_mirror(config["categories"], config["joints"]) if config.get("mirror") else None

    class BoxPlacement(nn.Module):
        def __init__(self):
            super().__init__()
            self.parts = nn.ModuleDict({part.name: build_model(config["n_features"], config["hidden"], config["dropout"],
                                                               config[part.members_key], mirror, part.mirror)
                                        for part in PARTS if config.get(part.members_key)})

        def forward(self, x):
            return torch.cat([self.parts[part.name](x) if part.name in self.parts else x.new_zeros(len(x), 3)
                              for part in PARTS], dim=1)

    return BoxPlacement()


def load_model(ckpt: dict):
    """The trained model of a train_placement checkpoint (:func:`build_placement`), in eval mode."""
    model = build_placement(ckpt["config"])
    model.load_state_dict(ckpt["state"])
    return model.eval()


def predict(model, X) -> np.ndarray:
    """(N, D) features -> (N, 3) float64 (a :func:`build_model` ensemble) or (N, OUTPUTS) (a
    :func:`build_placement` model: offsets, m | log dims factors | turns, rad)."""
    import torch

    with torch.no_grad():
        return model(torch.as_tensor(X, dtype=torch.float32)).double().numpy()
