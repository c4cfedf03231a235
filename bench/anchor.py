"""Benchmark: where detect's object boxes sit relative to the reconstructed body, with and without
decode's body anchor (decode.anchor=human), on one split of a profile (``--split``, default test).
One run, no training.

Brings the profile's dataset, detect and human up to date through the Runner (``--profile
small`` reuses what `hoi run --profile small` made; the default, demo, installs the shipped
weights and synthesises its 100 test frames), then reports, per frame of the split:

- the relative depth errors |z / z_gt - 1| of detect's object and human boxes and of their ratio
  z_object / z_human (the ratio is what the anchor uses);
- the object-box centre error (cm) after the BEHAVE alignment - the similarity Procrustes of
  human's body onto the GT body, applied to the object as score applies it - for detect's centre
  and for the anchored centre (placement.anchor.anchor_to_body, with the profile's
  decode.anchor_shift, and with each of ``--shifts``), and for three references that bound what
  a better detector can give: the GT centre itself (what the body's own placement error
  does to a perfect object) and detect's ray at the body's depth times the GT object/human depth
  ratio (a perfect relative depth), and the GT centre scaled about the camera into the body's
  depth (a perfect detector: what is left is the body's own orientation and pose error);
- with ``--learned``, the same error for train_placement's correction of the anchored centre
  (decode.placement=learned);
- the rotation of that alignment (degrees): the body's orientation error, which moves the object
  with it by that angle times its distance from the body;
- the projected centre error of detect's object box (px) and its sideways part at the GT depth.

Run: python bench/anchor.py --profile small [--split val --shifts 0,0.25,0.5,0.75,1] [--learned]
     [--set train_detector.weights=models/train_detector.pt ...]
(``--set`` as in `hoi run`: shipped weights instead of training, for a fresh cache)
The last stdout line is the summary as JSON.
"""

import json
import numpy as np

from _profile import artifact_folders, first_n, profile_parser, split_artifacts, stage_params


def _stats(x: np.ndarray) -> dict:
    return {"mean": round(float(np.mean(x)), 3), "median": round(float(np.median(x)), 3)}


def main() -> None:
    ap = profile_parser(__doc__, frames=0)
    ap.add_argument("--split", default="test")
    ap.add_argument("--shifts", default="", help="also place the anchored centre with these decode.anchor_shift "
                    "values, e.g. 0,0.25,0.5,0.75,1 (choose on --split val)")
    ap.add_argument("--learned", action="store_true", help="also the learned placement (decode.placement=learned; "
                    "brings train_placement up to date: on a fresh cache that generates placement_frames)")
    args = ap.parse_args()
    shifts = [float(x) for x in args.shifts.split(",") if x]

    from hoi_pipeline.geometry.camera import project_points
    from hoi_pipeline.geometry.procrustes import apply_similarity, similarity_procrustes
    from hoi_pipeline.placement.anchor import anchor_to_body

    det, hum, g = split_artifacts(args.profile, args.split, args.sets)
    n = first_n(args.frames, g["image"].shape[0])

    centre = np.asarray(det["object/center"][:n], np.float64)
    human_centre = np.asarray(det["human/center"][:n], np.float64)
    gt_centre = np.asarray(g["object_box_center"][:n], np.float64)
    gt_human = np.asarray(g["human_box_center"][:n], np.float64)
    body = np.asarray(hum["vertices"][:n], np.float64)
    gt_body = np.asarray(g["human_vertices"][:n], np.float64)
    K = np.asarray(g["K"][:n], np.float64)

    shift = stage_params(args.profile, "decode", args.sets).anchor_shift
    anchored, scale = anchor_to_body(centre, human_centre, det["human/R"][:n], body, shift)
    z, zh, zg, zhg = centre[:, 2], human_centre[:, 2], gt_centre[:, 2], gt_human[:, 2]
    gt_ratio = centre * (scale * zh * (zg / zhg) / z)[:, None]  # detect's ray, z_body x the GT ratio
    gt_at_body_depth = gt_centre * (scale * zh / zhg)[:, None]  # the GT object where the body's depth puts it
    placements = {"detect": centre, "anchored": anchored, "anchored_gt_ratio": gt_ratio,
                  "gt_at_body_depth": gt_at_body_depth, "gt_centre": gt_centre,
                  **{f"anchored_shift_{x:g}": anchor_to_body(centre, human_centre, det["human/R"][:n], body, x)[0]
                     for x in shifts}}
    if args.learned:
        from hoi_pipeline import checkpoints
        from hoi_pipeline.placement.learned import learned_placement

        folder = artifact_folders(args.profile, ["train_placement"], args.sets)["train_placement"]
        ckpt = checkpoints.load_checkpoint(folder / "model.pt", "PlacementMLP")
        if n != g["image"].shape[0]:
            raise SystemExit("--learned places whole splits: leave --frames out")
        placements["learned"] = learned_placement(ckpt, det, hum)["centre"]
    errors = {name: [] for name in placements}
    body_rotation_deg = []
    for i in range(n):
        sim = similarity_procrustes(body[i], gt_body[i])
        body_rotation_deg.append(np.degrees(np.arccos(np.clip((np.trace(sim.rotation) - 1) / 2, -1.0, 1.0))))
        for name, c in placements.items():
            errors[name].append(np.linalg.norm(apply_similarity(c[i][None], sim)[0] - gt_centre[i]) * 100.0)

    uv = project_points(centre, K)
    uv_gt = project_points(gt_centre, K)
    sideways = np.linalg.norm(centre / z[:, None] * zg[:, None] - gt_centre, axis=1) * 100.0
    summary = {
        "bench": "anchor", "profile": args.profile, "split": args.split, "frames": n, "anchor_shift": shift,
        "depth_rel_err": {"object": _stats(np.abs(z / zg - 1)), "human": _stats(np.abs(zh / zhg - 1)),
                          "object_over_human": _stats(np.abs((z / zh) / (zg / zhg) - 1))},
        "centre_err_after_body_alignment_cm": {k: _stats(np.asarray(v)) for k, v in errors.items()},
        "body_alignment_rotation_deg": _stats(np.asarray(body_rotation_deg)),
        "projected_centre_err_px": _stats(np.linalg.norm(uv - uv_gt, axis=1)),
        "sideways_err_cm": _stats(sideways),
        "anchor_scale": _stats(scale),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
