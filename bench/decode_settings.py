"""Benchmark: object Chamfer of decoding settings on the first N frames of a split (default test), GT boxes, one run.

Brings a profile's dataset, train_pvqvae and train_decoder up to date through the Runner (the
default, demo, installs the shipped weights and synthesises its 100 test frames in seconds;
``--profile small`` reuses what `hoi run --profile small` trained, and would train it if
missing), then writes nothing more to the cache. For each setting
(strategy, top_k, temperature, samples) it decodes the same N frames with the
decode stage's own batch function (reconstruction.inference.decode_batch), meshes them with the mesh stage's (clipped to the box; the
sample kept as mesh.select would keep it) and scores them against the GT object with the score
stage's sampling (GT boxes: no body alignment), fewer surface samples than the stage (default
3,000) so that a sweep is quick. It chooses settings; the numbers to report come from
``hoi inspect score``. The box baseline on the same frames is printed as the reference. A frame
for which a setting finds no surface counts in its ``failed``; the means and medians of the summary
are over the frames every setting scored (``common_frames``), the box baseline's too
(``box_baseline_cm_common``), so that a setting that fails on hard frames does not look better.

Run: python bench/decode_settings.py --profile small --frames 300 \
         --setting topk:30:1.0:1 --setting topk:30:1.0:3 ...
     (strategy:top_k:temperature:samples[:likely|consensus[:fill_weight[:empty_bias]]]:
      the sample kept is the most likely one with a surface, or the one agreeing most with the
      others (mean occupancy IoU, plus fill_weight x log(1 + occupied voxels): mesh.fill_weight);
      empty_bias as decode.empty_bias)
The last stdout line is the summary as JSON.
"""

import functools
import json
import time

import numpy as np

from _profile import artifact_folders, first_n, profile_parser


def main() -> None:
    ap = profile_parser(__doc__, frames=100)
    ap.add_argument("--split", default="test", help="choose settings on val, report on test")
    ap.add_argument("--samples-per-mesh", type=int, default=3000)
    ap.add_argument("--setting", action="append", default=[], help="strategy:top_k:temperature:samples[:likely|consensus[:fill_weight[:empty_bias]]]")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    import torch
    import zarr

    from hoi_pipeline.evaluation import behave_protocol
    from hoi_pipeline.evaluation.behave_protocol import GTSurface
    from hoi_pipeline.placement.object_boxes import boxes_and_joints
    from hoi_pipeline.reconstruction.inference import decode_batch, decode_items, load_checkpoints
    from hoi_pipeline.reconstruction.object_meshes import mesh_one
    from hoi_pipeline.shape_prior import sdf_prior

    torch.set_num_threads(args.threads)
    folders = artifact_folders(args.profile, ["dataset", "train_pvqvae", "train_decoder"], args.sets)
    data = zarr.open_group(str(folders["dataset"] / "data.zarr"), mode="r")
    tf, pv, digest = load_checkpoints(folders["train_decoder"] / "model.pt", folders["train_pvqvae"] / "pvqvae.pt")
    padding, tau = float(pv["data"]["padding"]), float(pv["config"]["tau"])

    g = data[args.split]
    n = first_n(args.frames, g["image"].shape[0])
    cond = boxes_and_joints(data, args.split, "gt")
    items = decode_items(g["image"], g["K"], cond, tf["config"], 8, n)  # decode.batch's default
    shapes = data["shapes"]
    voff, foff = np.asarray(shapes["vertex_offsets"][:]), np.asarray(shapes["face_offsets"][:])
    gts = []
    for i in range(n):
        si = int(g["shape_index"][i])
        v = np.asarray(shapes["vertices"][voff[si]:voff[si + 1]], np.float64)
        Ro, to = np.asarray(g["object_R"][i], np.float64), np.asarray(g["object_t"][i], np.float64)
        gts.append(GTSurface(v @ Ro.T + to, np.asarray(shapes["faces"][foff[si]:foff[si + 1]], np.int64),
                             [0, i], args.samples_per_mesh, behave_protocol.FSCORE_THRESHOLD_M))
    box = [gts[i].distance(behave_protocol.box_mesh(cond["centre"][i], cond["dims"][i], cond["R"][i]))["chamfer_cm"]
           for i in range(n)]
    print(f"{n} {args.split} frames, GT boxes; box baseline {np.mean(box):.2f} cm")

    results, per_setting = [], []
    for text in args.setting or ["topk:30:1.0:1", "topk:30:1.0:8:likely", "topk:30:1.0:8:consensus"]:
        strategy, top_k, temperature, samples, *rest = text.split(":")
        select = rest[0] if rest else "likely"
        fill_weight = float(rest[1]) if len(rest) > 1 else 0.0
        empty_bias = float(rest[2]) if len(rest) > 2 else 0.0
        settings = {"device": "cpu", "threads": args.threads, "seed": 0, "samples": int(samples),
                    "order": tf["data"].get("order", "random"), "strategy": strategy, "top_k": int(top_k),
                    "temperature": float(temperature), "resolution": 0, "empty_bias": empty_bias}
        run = functools.partial(decode_batch, digest, tf, pv, settings)
        t0 = time.perf_counter()
        chamfer = np.full(n, np.nan)  # a frame without a surface stays NaN
        for item in items:
            out = run(item)
            for j in range(len(out["log_prob"])):
                i = item["start"] + j
                mesh = None
                ranking = range(int(samples))  # most likely first
                if select == "consensus":
                    grids = sdf_prior.clip_to_box(out["sdf"][j].astype(np.float32), item["dims"][j], padding, tau)
                    ranking = sdf_prior.consensus_ranking(grids, 0.0, fill_weight)
                for s in ranking:  # the first sample with a surface, as mesh selects
                    m = mesh_one({"sdf": out["sdf"][j, s], "centre": item["centre"][j], "dims": item["dims"][j],
                                  "R": item["R"][j], "label": f"frame {i}"}, padding, 0.0, True, tau)
                    if m["ok"]:
                        mesh = m
                        break
                if mesh is not None:
                    chamfer[i] = gts[i].distance((mesh["vertices"], mesh["faces"]))["chamfer_cm"]
        scored = np.isfinite(chamfer)
        row = {"setting": text, "failed": int((~scored).sum()),
               "chamfer_cm_mean_scored": _rounded(np.mean(chamfer[scored]) if scored.any() else None),
               "seconds": round(time.perf_counter() - t0, 1)}
        per_setting.append(chamfer)
        results.append(row)
        print(json.dumps(row))
    # every setting and the box on the same frames: those that every setting gave a surface
    common = np.all([np.isfinite(c) for c in per_setting], axis=0)
    for row, chamfer in zip(results, per_setting):
        row["chamfer_cm_mean"] = _rounded(np.mean(chamfer[common]) if common.any() else None)
        row["chamfer_cm_median"] = _rounded(np.median(chamfer[common]) if common.any() else None)
    print(f"{int(common.sum())} of {n} frames scored by every setting; box baseline on them "
          f"{np.mean(np.asarray(box)[common]) if common.any() else float('nan'):.2f} cm")
    print(json.dumps({"bench": "decode_settings", "profile": args.profile, "split": args.split, "frames": n,
                      "common_frames": int(common.sum()), "box_baseline_cm": round(float(np.mean(box)), 3),
                      "box_baseline_cm_common": _rounded(np.mean(np.asarray(box)[common]) if common.any() else None),
                      "results": results}))


def _rounded(value):
    return None if value is None else round(float(value), 3)


if __name__ == "__main__":
    main()
