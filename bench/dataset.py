"""Benchmark of synthetic frame generation: frames per second, 1 worker against 2, rejected share.

Uses the small profile's settings (320 x 240, its shape pool) and the engine's own executor: the
same frames are generated in-process (sync, the baseline) and on a 2-worker local dask cluster,
in one run. Shape building and cluster start-up (Anny loads once per worker) are done before the
clock starts, so the numbers are the steady-state frame rate a large split sees. Prints a table and
a last JSON line. Usage: python bench/dataset.py [--frames 120]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / "cache" / "anny"))


def main() -> None:
    import numpy as np

    from hoi_pipeline.data import synthetic
    from hoi_pipeline.engine.config import load_pipeline, resolve_params
    from hoi_pipeline.engine.executor import Executor

    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=120)
    args = ap.parse_args()
    p = resolve_params(load_pipeline(REPO / "pipeline.yaml"), profile="small")["dataset"]
    size = (p.image_width, p.image_height)
    shapes = [synthetic.build_shape(s) for s in synthetic.plan_shapes(p.seed, p.shapes_per_category)]
    frames = synthetic.plan_frames(p.seed, "test", args.frames, shapes, size, p.max_tries)
    chunks = [(i, frames[i:i + 4]) for i in range(0, len(frames), 4)]

    rows = []
    for scheduler, workers in (("sync", 1), ("processes", 2)):
        ex = Executor(scheduler, workers)
        list(ex.run(synthetic.generate_frame, [(0, frames[:workers])] * workers))  # warm up: Anny in each worker
        t0 = time.perf_counter()
        results = [r for _, chunk in ex.run(synthetic.generate_frame, chunks) for r in chunk]
        seconds = time.perf_counter() - t0
        ex.close()
        attempts = np.array([int(r["attempts"]) for r in results])
        rows.append({"scheduler": scheduler, "workers": workers, "frames": len(results), "seconds": round(seconds, 1),
                     "frames_per_s": round(len(results) / seconds, 2),
                     "rejected_share": round(1 - len(results) / attempts.sum(), 4),
                     "low_visibility_share": round(float(np.mean([r["visibility"] < 0.3 for r in results])), 4)})
    for r in rows:
        print(f"{r['scheduler']:<10} workers {r['workers']}  {r['frames']} frames in {r['seconds']:6.1f} s  "
              f"{r['frames_per_s']:5.2f} frames/s  rejected {100 * r['rejected_share']:.1f}%  "
              f"visibility<0.3 {100 * r['low_visibility_share']:.1f}%")
    print(f"load average during the run: {os.getloadavg()[0]:.1f}")
    speedup = rows[1]["frames_per_s"] / rows[0]["frames_per_s"]
    print(json.dumps({"bench": "dataset", "rows": rows, "speedup_2_workers": round(speedup, 2),
                      "load_average": round(os.getloadavg()[0], 1)}))


if __name__ == "__main__":
    main()
