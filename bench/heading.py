"""Benchmark: the body's heading fused with detect's human-box heading, per fixed weight
(fitting.turn_to_box_heading's weight) and per sigmas of the spread fusion (human.heading_fusion=spread,
human.heading_sigmas), on one split of a profile. One run, no training.

Brings the profile's dataset, detect and human up to date through the Runner with no heading
fusion (the regressor's own heading; ``--profile small`` reuses what `hoi run --profile small`
made), then, for each weight w of ``--weights`` and for the per-frame weights that each sigma set
of ``--sigmas`` gives (fitting.spread_weights, from the flip spreads detect and human store),
turns the aligned bodies as the human stage does (fitting.turn_to_box_heading) and reports:

- the heading errors (degrees, about the GT box's up axis) of the bodies and of detect's human
  boxes, and the correlation of their sines (how much a weighted mean can gain);
- per weight: the bodies' heading error (median, mean, share above 45 degrees), the rotation of the BEHAVE alignment (the
  similarity Procrustes of the body onto the GT body, which score applies to the object), and
  the error (cm) of the object centre that decode anchors to the turned body (with the
  profile's decode.anchor_shift), after that alignment: the quantity the predicted-box object
  Chamfer follows (bench/anchor.py).

Choose the weight on ``--split val``; the test split (the default, which every profile has:
the demo profile has no val frames) then checks it.

Run: python bench/heading.py --profile small --split val [--weights 0,0.5,0.6,0.7,0.8,1]
     [--sigmas "1,1,4,2;1,1,8,2"] [--set ...]
The last stdout line is the summary as JSON.
"""

import json

import numpy as np

from _profile import first_n, profile_parser, split_artifacts, stage_params


def _median_deg(x) -> float:
    return round(float(np.degrees(np.median(np.abs(x)))), 2)


def main() -> None:
    ap = profile_parser(__doc__, frames=0)
    ap.add_argument("--split", default="test")
    ap.add_argument("--weights", default="0,0.5,0.6,0.7,0.8,1")
    ap.add_argument("--sigmas", default="1,1,4,2", help="';'-separated human.heading_sigmas sets (a, b of "
                    "detect's box, a, b of the regressor, degrees) for the spread fusion; '' for none")
    args = ap.parse_args()
    weights = [float(w) for w in args.weights.split(",") if w]
    sigma_sets = [tuple(float(x) for x in part.split(",")) for part in args.sigmas.split(";") if part]

    from hoi_pipeline.human import fitting
    from hoi_pipeline.geometry.procrustes import apply_similarity, similarity_procrustes
    from hoi_pipeline.geometry.rotation import geodesic_angle
    from hoi_pipeline.placement.anchor import anchor_to_body

    sets = [*args.sets, "human.heading_fusion=none"]
    det, hum, g = split_artifacts(args.profile, args.split, sets)
    n = first_n(args.frames, g["image"].shape[0])

    box_R = np.asarray(det["human/R"][:n], np.float64)
    gt_box_R = np.asarray(g["human_box_R"][:n], np.float64)
    body = {k: np.asarray(hum[k][:n], np.float64) for k in ("root_R", "root_t", "vertices", "joints", "keypoints3d")}
    K = np.asarray(g["K"][:n], np.float64)
    gt_body = np.asarray(g["human_vertices"][:n], np.float64)
    centre, human_centre = np.asarray(det["object/center"][:n], np.float64), np.asarray(det["human/center"][:n], np.float64)
    gt_centre = np.asarray(g["object_box_center"][:n], np.float64)

    shift = stage_params(args.profile, "decode", args.sets).anchor_shift
    e_body = fitting.heading_difference(body["root_R"], gt_box_R)
    e_box = fitting.heading_difference(box_R, gt_box_R)  # a body with the box's own axes
    spreads = (np.asarray(det["human/flip_spread_deg"][:n]), np.asarray(hum["flip_spread_deg"][:n]))
    fusions = [({"weight": w}, w) for w in weights]
    fusions += [({"sigmas": list(sig)}, fitting.spread_weights(*spreads, sig)) for sig in sigma_sets]
    rows = []
    for label, w in fusions:
        turned, _ = fitting.turn_to_box_heading(body, box_R, w, K)
        anchored, _ = anchor_to_body(centre, human_centre, box_R, turned["vertices"], shift)
        err, rot = np.empty(n), np.empty(n)
        for i in range(n):
            sim = similarity_procrustes(turned["vertices"][i], gt_body[i])
            rot[i] = np.degrees(geodesic_angle(sim.rotation, np.eye(3)))
            err[i] = 100.0 * np.linalg.norm(apply_similarity(anchored[i][None], sim)[0] - gt_centre[i])
        heading_err = np.degrees(np.abs(fitting.heading_difference(turned["root_R"], gt_box_R)))
        row = {**label, "heading_err_deg": {"median": round(float(np.median(heading_err)), 2),
                                            "mean": round(float(heading_err.mean()), 2),
                                            "share_over_45": round(float((heading_err > 45).mean()), 4)},
               "alignment_rotation_deg": {"mean": round(float(rot.mean()), 2), "median": round(float(np.median(rot)), 2)},
               "anchored_centre_err_cm": {"mean": round(float(err.mean()), 3), "median": round(float(np.median(err)), 3)}}
        rows.append(row)
        print(json.dumps(row), flush=True)
    summary = {"bench": "heading", "profile": args.profile, "split": args.split, "frames": n, "anchor_shift": shift,
               "heading_err_deg_median": {"body": _median_deg(e_body), "detect_box": _median_deg(e_box)},
               "heading_err_sin_correlation": round(float(np.corrcoef(np.sin(e_body), np.sin(e_box))[0, 1]), 3),
               "weights": rows}
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
