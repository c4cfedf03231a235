"""Benchmark: seconds per image of the inference stages together (detect + human + decode + mesh +
score) on the demo split, 2 dask workers x 1 torch thread (aim <= 2 s per image on 2 cores).

Weights, in this order: ``--weights DIR`` (or the repository's ``models/``) holding
train_pvqvae.pt, train_detector.pt, train_human.pt, train_placement.pt and train_decoder.pt (what
`make demo` ships);
otherwise the tiny profile trains a set into the bench cache first (seconds; tiny models, so the
transformer and the regressor are smaller than the shipped ones - the JSON says which). Then the
demo profile (the demo test split, box_mode=predicted) runs with those weights installed, and
each inference stage's time is read from its manifest (the runner's wall time of the stage,
worker start included). Stages before them (dataset, sdf, encode, weight installs) are not timed.

``--baseline SRC`` compares two versions of the code in one run: SRC is a source tree of the
other version (e.g. ``git archive COMMIT | tar -x -C SRC``). The stages before the timed ones run
once into a shared cache; then the timed stages run forced, ``--repeat`` times alternately with
SRC's code (PYTHONPATH=SRC, workers included) and with this tree's, each in a process of its own,
and the summary gives each one's per-stage seconds per image (the fastest of its repeats), their
ratio, and whether the outputs are the same: decode's codes, order and log-probabilities, its SDF
grids (float16, the largest difference), mesh's selected samples and score's object Chamfer.

The last stdout line is the summary as JSON.

Run: python bench/pipeline.py [--frames 100] [--weights DIR] [--cache DIR] [--workers 2]
     python bench/pipeline.py --frames 24 --baseline SRC [--repeat 1]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TRAINING = {"train_pvqvae": "pvqvae.pt", "train_detector": "model.pt", "train_category": "model.pt", "train_human": "model.pt",
            "train_placement": "model.pt", "train_decoder": "model.pt"}
TIMED = ("detect", "human", "decode", "mesh", "score")


def _runner(cache: Path, profile: str, sets: list[str], scheduler: str, workers: int, log):
    from hoi_pipeline.engine.config import load_pipeline, resolve_params
    from hoi_pipeline.engine.runner import Runner

    pipe = load_pipeline(REPO / "pipeline.yaml", cache_root=cache)
    return Runner(pipe, resolve_params(pipe, profile=profile, sets=sets), scheduler=scheduler, workers=workers,
                  log=log)


def _weights(args, cache: Path, log) -> tuple[dict[str, Path], str]:
    folder = args.weights or (REPO / "models")
    files = {stage: Path(folder) / f"{stage}.pt" for stage in TRAINING}
    if all(f.is_file() for f in files.values()):
        return files, f"shipped ({folder})"
    log(f"no shipped weights in {folder}: training the tiny profile's")
    runner = _runner(cache / "tiny", "tiny", [], "sync", 1, log)
    runner.run(list(TRAINING))
    out = {}
    for stage, name in TRAINING.items():
        _, art = runner.artifact(stage)
        out[stage] = art / name
    return out, "tiny profile, trained by this bench (no shipped weights)"


def _outputs(runner, dest: Path) -> None:
    """What the timed stages wrote, for --baseline's comparison: decode's codes, order, log_prob
    and sdf, mesh's selected samples and score's summary, saved to ``dest`` (.npz)."""
    import numpy as np
    import zarr

    arrays = {}
    for stage, names in (("decode", ("codes", "order", "log_prob", "sdf")), ("mesh", ("selected",))):
        _, folder = runner.artifact(stage)
        g = zarr.open_group(str(folder / "data.zarr"), mode="r")
        arrays.update({f"{stage}/{name}": np.asarray(g[name][:]) for name in names})
    np.savez(dest, **arrays)


def _same_outputs(a: Path, b: Path, score_a: dict, score_b: dict) -> dict:
    import numpy as np

    x, y = np.load(a), np.load(b)
    out = {k: bool(np.array_equal(x[k], y[k])) for k in x.files if k != "decode/sdf"}
    sdf = np.abs(x["decode/sdf"].astype(np.float32) - y["decode/sdf"].astype(np.float32))
    out["decode/sdf_max_abs_diff"] = float(sdf.max()) if sdf.size else 0.0
    out["decode/sdf_share_of_voxels_differing"] = float((sdf > 0).mean()) if sdf.size else 0.0
    out["score/object_chamfer_cm_mean"] = [score_a["object_chamfer_cm_mean"], score_b["object_chamfer_cm_mean"]]
    return out


def _compare(args, log) -> None:
    """--baseline: the timed stages with SRC's code and with this tree's, alternately, in one run."""
    cache = args.cache
    base = [sys.executable, str(Path(__file__).resolve()), "--frames", str(args.frames), "--cache", str(cache),
            "--workers", str(args.workers), "--scheduler", args.scheduler, "--quiet", "--force-timed"]
    if args.weights:
        base += ["--weights", str(args.weights)]
    runs: dict[str, list[dict]] = {"baseline": [], "this": []}
    for rep in range(max(1, args.repeat)):
        for name, root in (("baseline", Path(args.baseline).resolve()), ("this", REPO)):
            env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
            dest = cache / f"outputs-{name}.npz"
            proc = subprocess.run(base + ["--save-outputs", str(dest)], env=env, capture_output=True, text=True,
                                  cwd=str(root))
            if proc.returncode:
                raise SystemExit(f"{name} run failed:\n{proc.stderr[-3000:]}")
            runs[name].append(json.loads(proc.stdout.strip().splitlines()[-1]))
            log(f"{name} {rep + 1}: {json.dumps(runs[name][-1]['stage_seconds_per_image'])}")
    best = {name: min(r, key=lambda x: x["inference_seconds_per_image"]) for name, r in runs.items()}
    stages = list(best["this"]["stage_seconds_per_image"])
    table = {s: {"baseline": best["baseline"]["stage_seconds_per_image"][s],
                 "this": best["this"]["stage_seconds_per_image"][s]} for s in stages}
    for s, row in table.items():
        row["ratio"] = round(row["baseline"] / row["this"], 2) if row["this"] else None
    summary = {"bench": "pipeline", "compare": True, "frames": best["this"]["frames"], "workers": args.workers,
               "repeat": args.repeat, "baseline_source": str(args.baseline), "weights": best["this"]["weights"],
               "stage_seconds_per_image": table,
               "inference_seconds_per_image": {k: best[k]["inference_seconds_per_image"] for k in best},
               "seconds_per_image": {k: best[k]["seconds_per_image"] for k in best},
               "all_runs": {k: [r["stage_seconds_per_image"] for r in v] for k, v in runs.items()},
               "same_outputs": _same_outputs(cache / "outputs-baseline.npz", cache / "outputs-this.npz",
                                             best["baseline"], best["this"]),
               "cpus": os.cpu_count(), "machine": platform.processor() or platform.machine()}
    for s, row in table.items():
        print(f"{s:8s} {row['baseline']:7.3f} {row['this']:7.3f}  x{row['ratio']}")
    print(json.dumps(summary))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100, help="test frames (the demo split has 100)")
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--cache", type=Path, default=None, help="cache folder (default: a temporary one)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scheduler", default="processes")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="a source tree of another version of the code: time both in one run (see above)")
    ap.add_argument("--repeat", type=int, default=1, help="--baseline: runs of each version, alternately")
    ap.add_argument("--force-timed", action="store_true", help="rerun the timed stages even when they are fresh")
    ap.add_argument("--save-outputs", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / "cache" / "anny"))
    lines: list[str] = []
    log = (lambda s: lines.append(s)) if args.quiet else (lambda s: (lines.append(s), print(s, flush=True)))
    tmp = None
    if args.cache is None:
        tmp = tempfile.TemporaryDirectory(prefix="hoi-bench-pipeline-")
        args.cache = Path(tmp.name)
    if args.baseline is not None:
        _compare(args, log)
        if tmp is not None:
            tmp.cleanup()
        return
    import torch

    from hoi_pipeline import checkpoints

    torch.set_num_threads(1)
    weights, origin = _weights(args, args.cache, log)
    pv = checkpoints.load_checkpoint(weights["train_pvqvae"], "PVQVAE")
    sets = [f"{stage}.weights={path}" for stage, path in weights.items()]
    sets += [f"dataset.n_test={args.frames}", f"sdf.resolution={pv['config']['resolution']}",
             f"sdf.padding={pv['data']['padding']}", f"sdf.tau={pv['config']['tau']}"]
    sets += [f"{s}.threads=1" for s in ("detect", "human", "decode")]
    runner = _runner(args.cache / "demo", "demo", sets, args.scheduler, args.workers, log)
    t0 = time.perf_counter()
    if args.force_timed:
        plan = runner.closure(["score"])
        runner.run([s for s in plan if s not in TIMED])  # the untimed stages, brought up to date
        t0 = time.perf_counter()
        runner.run(["score"], force=TIMED)
    else:
        runner.run(["score"])
    wall = time.perf_counter() - t0
    seconds, summary = {}, {}
    for stage in TIMED:
        st, folder = runner.artifact(stage)
        m = runner.store.manifest(stage, st.key)
        seconds[stage] = float(m["timings"]["seconds"])
        summary[stage] = m["summary"]
    n = int(summary["score"]["n"])
    total = sum(seconds.values())
    obj = summary["score"]["object"]["chamfer_cm"]
    result = {"bench": "pipeline", "frames": n, "workers": args.workers, "scheduler": args.scheduler,
              "weights": origin, "box_mode": summary["score"]["box_mode"],
              "seconds_per_image": round(total / max(1, n), 3),
              "inference_seconds_per_image": round(sum(v for k, v in seconds.items() if k != "score") / max(1, n), 3),
              "stage_seconds_per_image": {k: round(v / max(1, n), 3) for k, v in seconds.items()},
              "aim_seconds_per_image": 2.0, "aim_inference_seconds_per_image": 0.3,
              "object_chamfer_cm_mean": obj["mean"], "object_failed": obj["failed"],
              "run_wall_seconds_incl_untimed_stages": round(wall, 1), "cpus": os.cpu_count(),
              "machine": platform.processor() or platform.machine(), "torch": torch.__version__}
    if args.save_outputs is not None:
        _outputs(runner, args.save_outputs)
    if tmp is not None:
        tmp.cleanup()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
