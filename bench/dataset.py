"""Benchmark of the dataset stage: frames per second, 1 worker against 2, and rejected share.

Runs the stage with the small profile's image size and shape settings on a frame budget
(default 160 test frames) twice in one run: in-process (sync, the baseline) and with
`--scheduler processes` and 2 workers, each into a fresh cache. Prints a table and a last JSON
line. Usage: python bench/dataset.py [--frames 160]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / "cache" / "anny"))


def run_once(frames: int, scheduler: str, workers: int) -> dict:
    from hoi_pipeline.engine.config import load_pipeline, resolve_params
    from hoi_pipeline.engine.runner import Runner

    with tempfile.TemporaryDirectory() as cache:
        pipe = load_pipeline(REPO / "pipeline.yaml", cache_root=cache)
        sets = ["dataset.n_train=0", "dataset.n_val=0", f"dataset.n_test={frames}"]
        params = resolve_params(pipe, profile="small", sets=sets)
        runner = Runner(pipe, params, scheduler=scheduler, workers=workers, log=lambda m: None)
        t0 = time.perf_counter()
        runner.run(["dataset"])
        seconds = time.perf_counter() - t0
        state, folder = runner.artifact("dataset")
        summary = runner.store.manifest("dataset", state.key)["summary"]["splits"]["test"]
    return {"scheduler": scheduler, "workers": workers, "frames": frames, "seconds": round(seconds, 1),
            "frames_per_s": round(frames / seconds, 2), "rejected_share": round(summary["rejected_share"], 4),
            "low_visibility_share": round(summary["low_visibility_share"], 4)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=160)
    args = ap.parse_args()
    rows = [run_once(args.frames, "sync", 1), run_once(args.frames, "processes", 2)]
    for r in rows:
        print(f"{r['scheduler']:<10} workers {r['workers']}  {r['frames']} frames in {r['seconds']:6.1f} s  "
              f"{r['frames_per_s']:5.2f} frames/s  rejected {100 * r['rejected_share']:.1f}%  "
              f"visibility<0.3 {100 * r['low_visibility_share']:.1f}%")
    speedup = rows[1]["frames_per_s"] / rows[0]["frames_per_s"]
    print(json.dumps({"bench": "dataset", "rows": rows, "speedup_2_workers": round(speedup, 2)}))


if __name__ == "__main__":
    main()
