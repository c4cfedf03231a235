"""The object box and body joints that decoding is conditioned on, per frame of a split: the GT
ones (``box_mode="gt"``, as in training) or detect's box placed relative to human's body
(``box_mode="predicted"``): by the anchor (anchor.anchor_to_body) or by the learned placement
(learned.learned_placement).
"""

from __future__ import annotations

import numpy as np

from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.placement.anchor import anchor_to_body
from hoi_pipeline.placement.learned import learned_placement


def boxes_and_joints(data, split: str, box_mode: str, detect=None, human=None, anchor: str = "none",
                     anchor_shift: float = 0.0, placement_ckpt: dict | None = None) -> dict:
    """The boxes, categories and joints decoding is conditioned on, per frame of ``split``.

    Args:
        data: the dataset's data.zarr group (the split's images, GT boxes, categories, joints).
        split: the split's name.
        box_mode: "gt" (the GT object box and GT body joints) | "predicted" (detect's box and
            human's joints; detect and human must have run on ``split``).
        detect, human: their data.zarr groups, for predicted boxes.
        anchor: predicted boxes: "human" (anchor_to_body: the centre scaled by the body's depth
            over detect's human-box depth) | "none" (detect's centre).
        anchor_shift: anchor="human": the share of the sideways gap between the body and
            detect's human box the centre also follows (anchor_to_body's shift).
        placement_ckpt: a train_placement checkpoint: its model places the centre, scales the
            dims and turns the box instead of ``anchor`` (learned_placement).

    Returns:
        {"centre" (N, 3), "dims" (N, 3), "R" (N, 3, 3), "joints" (N, J, 3) float32, camera
        frame, m; "category" (N,) int16; "anchor_scale" (N,) float32, the depth ratio applied to
        detect's centre (1: GT boxes or anchor="none")}, and with placement_ckpt also
        "placement_offset", "placement_log_dims", "placement_turn" (N, 3) float32, what the model
        did (learned_placement's "offset", "log_dims", "turn").
    """
    g = data[split]
    n = g["image"].shape[0]
    if box_mode == "gt":
        if "human_joints" not in g:
            raise MissingInputError(f"decode: box_mode=gt needs the GT body joints, which split '{split}' of the "
                                    "dataset does not carry (BEHAVE fits SMPL-H, not Anny): use box_mode=predicted")
        return {"centre": np.asarray(g["object_box_center"][:], np.float32),
                "dims": np.asarray(g["object_box_dims"][:], np.float32),
                "R": np.asarray(g["object_box_R"][:], np.float32),
                "category": np.asarray(g["category"][:], np.int16),
                "joints": np.asarray(g["human_joints"][:], np.float32), "anchor_scale": np.ones(n, np.float32)}
    for name, art, field in (("detect", detect, "object/center"), ("human", human, "joints")):
        got = art.attrs.get("split")
        if got != split:
            raise ConfigError(f"decode.split is '{split}' but {name} ran on split '{got}': set {name}.split={split} "
                              f"(or use --split {split})")
        if art[field].shape[0] != n:
            raise MissingInputError(f"decode: {name} has {art[field].shape[0]} frames, split '{split}' has {n}")
    centre = np.asarray(detect["object/center"][:], np.float64)
    dims = np.asarray(detect["object/dims"][:], np.float64)
    R = np.asarray(detect["object/R"][:], np.float64)
    scale = np.ones(n)
    extra = {}
    if placement_ckpt is not None:
        got = {"offset": np.zeros((n, 3)), "log_dims": np.zeros((n, 3)), "turn": np.zeros((n, 3))}
        if n:
            got = learned_placement(placement_ckpt, detect, human)
            centre, scale, dims, R = got["centre"], got["anchor_scale"], got["dims"], got["R"]
        extra.update({f"placement_{k}": got[k].astype(np.float32) for k in ("offset", "log_dims", "turn")})
    elif anchor == "human" and n:
        chunk = 256  # the vertices (N, V, 3) are read a chunk at a time: 13,718 per body
        parts = [anchor_to_body(centre[s:s + chunk], detect["human/center"][s:s + chunk], detect["human/R"][s:s + chunk],
                                human["vertices"][s:s + chunk], anchor_shift) for s in range(0, n, chunk)]
        centre, scale = (np.concatenate(x) for x in zip(*parts))
    bad = np.flatnonzero(~(np.isfinite(scale) & (scale > 0)) | ~np.isfinite(centre).all(axis=1)
                         | ~(np.isfinite(dims) & (dims > 0)).all(axis=1))
    if len(bad):
        raise MissingInputError(f"decode: no finite object centre, positive box dims or positive anchor depth ratio "
                                f"on frames {bad[:10].tolist()} (detect's boxes, or human's vertices for the anchor)")
    return {"centre": centre.astype(np.float32),
            "dims": dims.astype(np.float32),
            "R": R.astype(np.float32),
            "category": np.asarray(detect["category"][:], np.int16),
            "joints": np.asarray(human["joints"][:], np.float32), "anchor_scale": scale.astype(np.float32),
            **extra}
