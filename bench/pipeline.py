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

The last stdout line is the summary as JSON.

Run: python bench/pipeline.py [--frames 100] [--weights DIR] [--cache DIR] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100, help="test frames (the demo split has 100)")
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--cache", type=Path, default=None, help="cache folder (default: a temporary one)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scheduler", default="processes")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / "cache" / "anny"))
    import torch

    from hoi_pipeline import checkpoints

    torch.set_num_threads(1)
    lines: list[str] = []
    log = (lambda s: lines.append(s)) if args.quiet else (lambda s: (lines.append(s), print(s, flush=True)))
    tmp = None
    if args.cache is None:
        tmp = tempfile.TemporaryDirectory(prefix="hoi-bench-pipeline-")
        args.cache = Path(tmp.name)
    weights, origin = _weights(args, args.cache, log)
    pv = checkpoints.load_checkpoint(weights["train_pvqvae"], "PVQVAE")
    sets = [f"{stage}.weights={path}" for stage, path in weights.items()]
    sets += [f"dataset.n_test={args.frames}", f"sdf.resolution={pv['config']['resolution']}",
             f"sdf.padding={pv['data']['padding']}", f"sdf.tau={pv['config']['tau']}"]
    sets += [f"{s}.threads=1" for s in ("detect", "human", "decode")]
    runner = _runner(args.cache / "demo", "demo", sets, args.scheduler, args.workers, log)
    t0 = time.perf_counter()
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
              "stage_seconds_per_image": {k: round(v / max(1, n), 3) for k, v in seconds.items()},
              "aim_seconds_per_image": 2.0, "object_chamfer_cm_mean": obj["mean"], "object_failed": obj["failed"],
              "run_wall_seconds_incl_untimed_stages": round(wall, 1), "cpus": os.cpu_count(),
              "machine": platform.processor() or platform.machine(), "torch": torch.__version__}
    if tmp is not None:
        tmp.cleanup()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
