"""Benchmark: how much each conditioning input of the shape transformer matters, by ablation.

The first N frames of the test split of a profile, decoded as the profile's decode and mesh stages
decode and select (reconstruction.inference.decode_batch, object_meshes.selected_sample and
mesh_one), each input perturbed in turn, everything else and the seeds unchanged:

    unchanged       the frame's own inputs
    grey            the image replaced by a constant grey image
    shuffled        the image of the next frame of another category (the box, K and body the frame's own)
    other_body      the body joints of the next frame
    zero_joints     the joint-distance features set to zero
    wrong_category  the category shifted by one

Scored as score scores (evaluation.behave_protocol.GTSurface, fewer surface samples than the
stage: default 3,000): with GT boxes no alignment, with predicted boxes the human stage's body
aligned to the GT body. A variant's number is the mean object Chamfer over the frames every
variant gave a surface, averaged over the decode seeds (``--seeds``); ``paired`` is the mean and
std over those frames of (variant - unchanged). The box baseline on the same frames is printed as
the reference. If the image matters, grey and shuffled are clearly worse than unchanged.

Run: python bench/conditioning.py [--profile demo] [--box-mode gt|predicted] [--frames 100] [--seeds 0 1 2]
The last stdout line is a JSON object: unchanged, grey, shuffled, other_body, zero_joints,
wrong_category (each the object Chamfer mean in cm), and the details.
"""

import json
import time

import numpy as np

from _profile import artifact_folders, first_n, profile_parser, stage_params

VARIANTS = ("unchanged", "grey", "shuffled", "other_body", "zero_joints", "wrong_category")


def perturbed(items: list[dict], variant: str, categories: np.ndarray) -> tuple[list[dict], bool]:
    """Copies of the decode items with one input changed (module docstring), and whether the
    joint features are zeroed (decode_batch's "zero_pose")."""
    images = np.concatenate([it["images"] for it in items])
    joints = np.concatenate([it["joints"] for it in items])
    n = len(images)
    out = []
    for it in items:
        rows = np.arange(it["start"], it["start"] + len(it["images"]))
        new = dict(it)
        if variant == "grey":
            new["images"] = np.full_like(it["images"], 128)
        elif variant == "shuffled":  # the next frame (cyclically) whose category differs
            new["images"] = images[[next(((i + d) % n for d in range(1, n) if categories[(i + d) % n] != categories[i]),
                                         (i + 1) % n) for i in rows]]
        elif variant == "other_body":
            new["joints"] = joints[(rows + 1) % n]
        elif variant == "wrong_category":
            new["category"] = (it["category"] + 1) % 20
        out.append(new)
    return out, variant == "zero_joints"


def main() -> None:
    ap = profile_parser(__doc__, frames=100, cache=True)
    ap.add_argument("--box-mode", choices=("gt", "predicted"), default="gt")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="decode seeds; every variant uses them all")
    ap.add_argument("--samples-per-mesh", type=int, default=3000)
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    args = ap.parse_args()

    import torch
    import zarr

    from hoi_pipeline import checkpoints
    from hoi_pipeline.evaluation import behave_protocol
    from hoi_pipeline.placement.object_boxes import boxes_and_joints
    from hoi_pipeline.reconstruction.inference import decode_batch, decode_items, load_checkpoints
    from hoi_pipeline.reconstruction.object_meshes import mesh_one, selected_sample

    if args.threads:
        torch.set_num_threads(args.threads)
    sets = [*args.sets, f"decode.box_mode={args.box_mode}"]
    decode_p, mesh_p = stage_params(args.profile, "decode", sets), stage_params(args.profile, "mesh", sets)
    needed = ["dataset", "train_pvqvae", "train_decoder"]
    predicted = args.box_mode == "predicted"
    if predicted:
        needed += ["detect", "human"] + (["train_placement"] if decode_p.placement == "learned" else [])
    folders = artifact_folders(args.profile, needed, sets, args.cache)
    group = lambda stage: zarr.open_group(str(folders[stage] / "data.zarr"), mode="r")  # noqa: E731
    data = group("dataset")
    g = data["test"]
    tf, pv, digest = load_checkpoints(folders["train_decoder"] / "model.pt", folders["train_pvqvae"] / "pvqvae.pt")
    padding, tau = float(pv["data"]["padding"]), float(pv["config"]["tau"])
    placement = checkpoints.load_checkpoint(folders["train_placement"] / "model.pt") if "train_placement" in folders else None
    cond = boxes_and_joints(data, "test", args.box_mode, *((group("detect"), group("human")) if predicted else (None, None)),
                            decode_p.anchor, decode_p.anchor_shift, placement)
    n = first_n(args.frames, g["image"].shape[0])
    items = decode_items(g["image"], g["K"], cond, tf["config"], decode_p.batch, n)
    categories = np.asarray(cond["category"][:n])

    shapes = data["shapes"]
    voff, foff = np.asarray(shapes["vertex_offsets"][:]), np.asarray(shapes["face_offsets"][:])
    gts, transforms = [], []
    for i in range(n):
        si = int(g["shape_index"][i])
        v = np.asarray(shapes["vertices"][voff[si]:voff[si + 1]], np.float64)
        Ro, to = np.asarray(g["object_R"][i], np.float64), np.asarray(g["object_t"][i], np.float64)
        gts.append(behave_protocol.GTSurface(v @ Ro.T + to, np.asarray(shapes["faces"][foff[si]:foff[si + 1]], np.int64),
                                             [0, i], args.samples_per_mesh, behave_protocol.FSCORE_THRESHOLD_M))
        transforms.append(behave_protocol.body_alignment(np.asarray(group("human")["vertices"][i], np.float64),
                                                         np.asarray(g["human_vertices"][i], np.float64),
                                                         np.asarray(group("human")["faces"][:]),
                                                         np.asarray(data["body/faces"][:])) if predicted else None)
    box = np.array([gts[i].distance(behave_protocol.box_mesh(cond["centre"][i], cond["dims"][i], cond["R"][i]),
                                    transforms[i])["chamfer_cm"] for i in range(n)])

    chamfer = {v: np.full((len(args.seeds), n), np.nan) for v in VARIANTS}  # NaN: no surface
    t0 = time.perf_counter()
    for variant in VARIANTS:
        variant_items, zero_pose = perturbed(items, variant, categories)
        for si, seed in enumerate(args.seeds):
            settings = {"device": "cpu", "threads": 0, "seed": seed, "samples": decode_p.samples,
                        "order": tf["data"].get("order", "random"), "strategy": decode_p.strategy,
                        "top_k": decode_p.top_k, "temperature": decode_p.temperature, "resolution": decode_p.resolution,
                        "empty_bias": decode_p.empty_bias, "zero_pose": zero_pose}
            for item in variant_items:
                out = decode_batch(digest, tf, pv, settings, item)
                for j in range(len(out["log_prob"])):
                    i = item["start"] + j
                    grids = out["sdf"][j].astype(np.float32)
                    meshes = [mesh_one({"sdf": grids[s], "centre": item["centre"][j], "dims": item["dims"][j],
                                        "R": item["R"][j], "label": f"frame {i}"}, padding, mesh_p.level,
                                       mesh_p.clip_to_box, tau) for s in range(len(grids))]
                    sel = selected_sample(grids, [m["ok"] for m in meshes], mesh_p.select, item["dims"][j], padding,
                                          tau, mesh_p.level, mesh_p.fill_weight, mesh_p.clip_to_box)
                    if sel >= 0:
                        chamfer[variant][si, i] = gts[i].distance((meshes[sel]["vertices"], meshes[sel]["faces"]),
                                                                  transforms[i])["chamfer_cm"]
        print(f"{variant}: {np.nanmean(chamfer[variant]):.2f} cm ({time.perf_counter() - t0:.0f} s)", flush=True)

    common = np.all([np.isfinite(c).all(0) for c in chamfer.values()], axis=0)  # frames every variant scored
    means = {v: round(float(c[:, common].mean()), 3) if common.any() else None for v, c in chamfer.items()}
    base = chamfer["unchanged"][:, common].mean(0)
    paired = {v: {"mean": round(float((c[:, common].mean(0) - base).mean()), 3),
                  "std": round(float((c[:, common].mean(0) - base).std()), 3)} for v, c in chamfer.items()
              if v != "unchanged" and common.any()}
    per_seed = {v: [round(float(x), 3) for x in c[:, common].mean(1)] for v, c in chamfer.items()} if common.any() else {}
    print(f"{int(common.sum())} of {n} frames scored by every variant; box baseline on them "
          f"{box[common].mean() if common.any() else float('nan'):.2f} cm")
    for v in VARIANTS:
        change = "" if v == "unchanged" or v not in paired else f"  paired {paired[v]['mean']:+.2f} +- {paired[v]['std']:.2f}"
        print(f"  {v:15s} {means[v]} cm{change}")
    print(json.dumps({**means, "bench": "conditioning", "profile": args.profile, "box_mode": args.box_mode,
                      "frames": n, "common_frames": int(common.sum()), "seeds": args.seeds, "paired": paired,
                      "per_seed": per_seed, "box_baseline_cm": round(float(box[common].mean()), 3) if common.any() else None}))


if __name__ == "__main__":
    main()
