"""Benchmark: the score stage's seconds per frame against the pair-by-pair reference, and that
every number it stores is the reference's, in one run.

Brings the profile's dataset, mesh and human up to date through the Runner (the default, demo,
installs the shipped weights and synthesises its test frames; ``--set dataset.n_test=24`` for
fewer), then:

1. scores every frame in this process, one thread, twice: with
   evaluation.frame_scores.score_frame_reference (every mesh pair sampled afresh, both its
   KD-trees built anew, every oracle sample in full) and with score_frame (what the stage runs:
   each point set and tree once per frame, the oracle's early stop), each best of ``--repeats``
   CPU seconds;
2. runs the score stage itself through the Runner (forced; ``--scheduler``, ``--workers``,
   ``--threads``) and reads its wall time from the manifest: the whole stage (items, scoring,
   tables, figures; with processes, the workers' start too, which a whole-pipeline run such as
   bench/pipeline.py pays once for every stage) and the scoring part alone (the summary's
   ``seconds``);
3. compares the stage's results.json (every frame's numbers, the summary) with the reference's
   numbers and the summary made from them (evaluation.summary.score_summary): the largest
   absolute difference of every number.

Run: python bench/score.py [--profile demo] [--set STAGE.PARAM=VALUE ...] [--scheduler processes]
     [--workers 2] [--threads 1] [--repeats 1] [--cache DIR]
The last stdout line is the summary as JSON.
"""

import json
import math
import time

import numpy as np

from _profile import REPO, artifact_folders, profile_parser


def _leaves(x, prefix=""):
    """{dotted key: number} of every int or float leaf of a nested dict (booleans left out)."""
    if isinstance(x, dict):
        out = {}
        for k, v in x.items():
            out.update(_leaves(v, f"{prefix}{k}."))
        return out
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        return {prefix[:-1]: float(x)}
    return {}


def _diff(a, b) -> float:
    """|a - b|, 0 where both are missing (None or NaN), inf where one is."""
    na, nb = a is None or (isinstance(a, float) and math.isnan(a)), b is None or (isinstance(b, float) and math.isnan(b))
    if na or nb:
        return 0.0 if na and nb else math.inf
    return abs(float(a) - float(b))


def main() -> None:
    ap = profile_parser(__doc__, frames=None, cache=True)
    ap.add_argument("--scheduler", default="processes")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1, help="score.threads (0 = every core)")
    ap.add_argument("--repeats", type=int, default=1, help="in-process timings: best of this many")
    args = ap.parse_args()

    import zarr

    from hoi_pipeline.data.categories import CATEGORY_NAMES
    from hoi_pipeline.engine.config import load_pipeline, resolve_params
    from hoi_pipeline.engine.runner import Runner
    from hoi_pipeline.evaluation.behave_protocol import alignment_kind
    from hoi_pipeline.evaluation.frame_scores import NUMBERS, frame_items, score_frame, score_frame_reference
    from hoi_pipeline.evaluation.summary import frame_rows, score_summary

    folders = artifact_folders(args.profile, ["dataset", "mesh", "human"], args.sets, args.cache)
    data, mesh, human = (zarr.open_group(str(folders[s] / "data.zarr"), mode="r") for s in ("dataset", "mesh", "human"))
    pipe = load_pipeline(REPO / "pipeline.yaml", cache_root=args.cache)
    sets = [*args.sets, f"score.threads={args.threads}"]
    params = resolve_params(pipe, profile=args.profile, sets=sets)["score"]
    split = mesh.attrs["split"]
    n, S = mesh["object/ok"].shape
    items = list(frame_items(data, mesh, human, split, range(n), S > 1))

    def cpu(fn):
        best, out = math.inf, None
        for _ in range(args.repeats):
            t0 = time.process_time()
            out = [fn(item) for item in items]
            best = min(best, time.process_time() - t0)
        return best, out

    ref_s, ref = cpu(lambda it: score_frame_reference(it, params.samples, params.fscore_threshold, params.seed))
    new_s, _ = cpu(lambda it: score_frame(it, params.samples, params.fscore_threshold, params.seed))

    runner = Runner(pipe, resolve_params(pipe, profile=args.profile, sets=sets), scheduler=args.scheduler,
                    workers=args.workers, log=lambda line: None)
    runner.run(["score"], force=["score"])
    state, folder = runner.artifact("score")
    manifest = runner.store.manifest("score", state.key)
    stage_s = float(manifest["timings"]["seconds"])
    results = json.loads((folder / "results.json").read_text())
    g = data[split]
    rows = frame_rows(ref, [CATEGORY_NAMES[int(c)] for c in np.asarray(g["category"][:])],
                      np.asarray(g["visibility"][:], np.float64))
    ref_summary = score_summary(rows, split, mesh.attrs["box_mode"], S,
                                alignment_kind(human["vertices"][:1], g["human_vertices"][:1]), params.fscore_threshold)
    frame_diff = {k: max(_diff(r[k], f[k]) for r, f in zip(ref, results["frames"])) for k in NUMBERS}
    errors_same = [r["error"] for r in ref] == [f["error"] for f in results["frames"]]
    want, got = _leaves(ref_summary), _leaves(results["summary"])
    summary_diff = {k: _diff(v, got.get(k)) for k, v in want.items()}
    scoring_s = float(results["summary"]["seconds"])
    out = {"bench": "score", "profile": args.profile, "frames": n, "samples_per_mesh": params.samples, "S": S,
           "cpu_s_per_frame_reference": round(ref_s / n, 4), "cpu_s_per_frame_score_frame": round(new_s / n, 4),
           "speedup_cpu": round(ref_s / new_s, 2),
           "stage": {"scheduler": args.scheduler, "workers": args.workers, "threads": args.threads,
                     "s_per_frame": round(stage_s / n, 4), "scoring_s_per_frame": round(scoring_s / n, 4),
                     "figure_s": manifest["summary"].get("figure_seconds")},
           "max_abs_diff_frame_numbers": max(frame_diff.values()), "errors_identical": errors_same,
           "summary_values_compared": len(summary_diff), "max_abs_diff_summary": max(summary_diff.values()),
           "summary_values_over_1e-6": sorted(k for k, v in summary_diff.items() if v > 1e-6)}
    print(f"{n} frames (S={S}): score_frame {new_s / n:.3f} CPU s per frame against the reference's "
          f"{ref_s / n:.3f} ({ref_s / new_s:.2f}x); the stage ({args.scheduler}, {args.workers} workers, "
          f"threads {args.threads}) {stage_s / n:.3f} s per frame, scoring {scoring_s / n:.3f}; largest difference "
          f"from the reference: frames {out['max_abs_diff_frame_numbers']:.3g}, summary {out['max_abs_diff_summary']:.3g} "
          f"over {len(summary_diff)} values")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
