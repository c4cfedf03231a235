"""Benchmark: score's nearest-neighbour queries, scipy's default cKDTree against
geometry.surface_sampling.nearest_tree, on the surface samples that score compares, in one run.

Brings the profile's dataset, mesh and human up to date through the Runner (the default, demo,
installs the shipped weights and synthesises its 100 test frames; ``--set`` as in `hoi run`),
then for each of the first ``--frames`` frames draws score's 10,000 area-uniform samples of the
selected decoded object mesh (placed by its box) and of the GT object, and times the two
directions of the Chamfer (build the tree over one set, query the other) with each tree, best of
``--repeats``. Reports the seconds of each, their ratio and whether every distance is identical.
Queries run on one thread, as in score's workers.

Run: python bench/chamfer.py [--profile demo] [--frames 50] [--set STAGE.PARAM=VALUE ...]
The last stdout line is the summary as JSON.
"""

import json
import time

import numpy as np

from _profile import artifact_folders, first_n, profile_parser


def main() -> None:
    ap = profile_parser(__doc__, frames=50)
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    import zarr
    from scipy.spatial import cKDTree

    from hoi_pipeline.evaluation.frame_scores import frame_items
    from hoi_pipeline.geometry.surface_sampling import nearest_tree, sample_surface

    folders = artifact_folders(args.profile, ["dataset", "mesh", "human"], args.sets)
    data, mesh, human = (zarr.open_group(str(folders[s] / "data.zarr"), mode="r") for s in ("dataset", "mesh", "human"))
    n = first_n(args.frames, mesh["object/ok"].shape[0])
    pairs = []
    rng = np.random.default_rng(0)
    for item in frame_items(data, mesh, human, "test", range(n), False):
        if item["pred"] is not None:
            pairs.append((sample_surface(*item["pred"], args.samples, rng),
                          sample_surface(item["gt_vertices"], item["gt_faces"], args.samples, rng)))

    def both_ways(tree) -> tuple[float, list]:
        best, out = float("inf"), []
        for _ in range(args.repeats):
            t0, out = time.perf_counter(), []
            for pred, gt in pairs:
                out.append((tree(gt).query(pred)[0], tree(pred).query(gt)[0]))
            best = min(best, time.perf_counter() - t0)
        return best, out

    default_s, default_d = both_ways(cKDTree)
    tuned_s, tuned_d = both_ways(nearest_tree)
    identical = all(np.array_equal(a[k], b[k]) for a, b in zip(default_d, tuned_d) for k in (0, 1))
    offsets = [100.0 * float(np.median(d[0])) for d in tuned_d]
    summary = {"bench": "chamfer", "profile": args.profile, "frames": len(pairs), "samples": args.samples,
               "seconds_default_ckdtree": round(default_s, 3), "seconds_nearest_tree": round(tuned_s, 3),
               "speedup": round(default_s / tuned_s, 2), "identical_distances": identical,
               "median_pred_to_gt_cm": round(float(np.median(offsets)), 2)}
    print(f"{len(pairs)} frames, 2 x {args.samples} samples: default cKDTree {default_s:.3f} s, nearest_tree "
          f"{tuned_s:.3f} s ({default_s / tuned_s:.2f}x), identical: {identical}")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
