"""The learned placement (placement_mlp) read from and applied to detect's and human's outputs.

train_placement fits the MLPs to :func:`placement_inputs` of held-out frames; decode (with
``placement=learned``) moves, scales and turns detect's box by :func:`learned_placement`. Both
read the same features through the same anchor (the checkpoint's ``anchor_shift``), so the model
corrects at test time the box it was trained to correct.

``detect`` and ``human`` are the data.zarr groups (or mappings of arrays) of the two stages on
one split: detect's ``object/*``, ``human/center``, ``human/R``, ``human/dims`` and
``category_scores``; human's ``vertices``, ``joints`` and ``root_R``.
"""

from __future__ import annotations

import numpy as np

from hoi_pipeline.engine.errors import MissingInputError
from hoi_pipeline.placement import placement_mlp
from hoi_pipeline.placement.anchor import anchor_to_body


def placement_inputs(detect, human, shift: float, gt=None, chunk: int = 256) -> dict:
    """Per frame of one split: the anchored object centre, its depth ratio, the body frame and
    the placement features (and, given the split's GT group, the target offsets).

    detect and human: their data.zarr groups on the same split. The bodies (13,718 vertices each)
    are read a chunk at a time.

    Returns:
        {"centre" (N, 3), "anchor_scale" (N,), "origin" (N, 3), "F" (N, 3, 3) float64,
        "X" (N, D) float32, and with gt "Y" (N, placement_mlp.OUTPUTS) float32}.
    """
    n = detect["object/center"].shape[0]
    parts: dict[str, list] = {}
    for s in range(0, n, chunk):
        e = min(n, s + chunk)
        verts = np.asarray(human["vertices"][s:e], np.float64)
        hR = np.asarray(detect["human/R"][s:e], np.float64)
        centre, scale = anchor_to_body(detect["object/center"][s:e], detect["human/center"][s:e], hR, verts, shift)
        origin, F = placement_mlp.body_frames(verts, hR, human["root_R"][s:e])
        got = {"centre": centre, "anchor_scale": scale, "origin": origin, "F": F,
               "X": placement_mlp.features(centre, detect["object/dims"][s:e], detect["object/R"][s:e],
                                           detect["category_scores"][s:e], human["joints"][s:e],
                                           detect["human/dims"][s:e], origin, F)}
        if gt is not None:
            got["Y"] = placement_mlp.targets(centre, detect["object/R"][s:e], detect["object/dims"][s:e], origin, F,
                                             verts, gt["human_vertices"][s:e], gt["object_box_center"][s:e],
                                             gt["object_box_R"][s:e], gt["object_box_dims"][s:e])
        for k, v in got.items():
            parts.setdefault(k, []).append(v)
    return {k: np.concatenate(v) for k, v in parts.items()}


def learned_placement(ckpt: dict, detect, human) -> dict:
    """train_placement's model applied to detect's and human's frames, float64: {"centre" (N, 3),
    "dims" (N, 3), "R" (N, 3, 3): the corrected boxes; "anchor_scale" (N,): the anchor's depth
    ratios; "offset" (N, 3), "log_dims" (N, 3), "turn" (N, 3): what the model gave (body-frame
    offsets, m; log factors on detect's dims; body-frame axis-angle turns, rad; 0 for a part the
    model does not have)}.

    ckpt: a PlacementMLP checkpoint (checkpoints.load_checkpoint); it anchors with its config's
    ``anchor_shift``, the one it was trained with.
    """
    cfg = ckpt["config"]
    got = (human["joints"].shape[1], detect["category_scores"].shape[1])
    if got != (cfg["joints"], cfg["categories"]):
        raise MissingInputError(f"decode: the placement model reads {cfg['joints']} joints and {cfg['categories']} "
                                f"categories, human and detect give {got[0]} and {got[1]}")
    d = placement_inputs(detect, human, cfg["anchor_shift"])
    out = dict(zip(("offset", "log_dims", "turn"),
                   np.split(placement_mlp.predict(placement_mlp.load_model(ckpt), d["X"]), 3, 1)))
    local = placement_mlp.to_frame(d["centre"], d["origin"], d["F"]) + out["offset"]
    return {"centre": placement_mlp.from_frame(local, d["origin"], d["F"]), "anchor_scale": d["anchor_scale"],
            "dims": np.asarray(detect["object/dims"][:], np.float64) * np.exp(out["log_dims"]),
            "R": placement_mlp.turn_boxes(detect["object/R"][:], out["turn"], d["F"]), **out}
