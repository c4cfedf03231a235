"""Benchmark: what checking an artifact before a stage reads it costs (ArtifactStore.verify).

For each artifact of the profile's stages that is already in the cache (this bench runs
nothing, so it reports what the other benches or runs left: `make bench` runs it last), it times the stat fingerprint verify compares (paths, sizes, mtimes; no file read)
against the full content hash it falls back to when the fingerprint differs (every file read),
best of ``--repeats`` rounds, the two interleaved. The ratio is the point: the check a stage pays
is the fingerprint; the content hash is paid once, after a copy that lost the mtimes (or for an
artifact made before fingerprints were recorded).

Run: python bench/cache_verify.py [--profile demo] [--stages dataset,sdf,...] [--repeats 2]
The last stdout line is the summary as JSON.
"""

import argparse
import json
import time

from _profile import REPO

from hoi_pipeline.engine.config import load_pipeline, resolve_params
from hoi_pipeline.engine.hashing import stat_fingerprint
from hoi_pipeline.engine.runner import FRESH, Runner
from hoi_pipeline.engine.store import UNHASHED


def best_seconds_interleaved(fns: dict, repeats: int) -> dict:
    """Best of ``repeats`` rounds of each function, the functions taking turns within each round,
    so that a slow spell of a shared machine counts alike for all."""
    best = {name: float("inf") for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="demo")
    ap.add_argument("--stages", default="", help="comma-separated stages (default: all the profile's fresh ones)")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    pipe = load_pipeline(REPO / "pipeline.yaml")
    runner = Runner(pipe, resolve_params(pipe, profile=args.profile), log=lambda line: None)
    wanted = [s for s in args.stages.split(",") if s] or list(pipe.stages)
    rows = []
    for st in runner.plan(wanted):
        if st.status != FRESH:
            continue
        folder = runner.store.artifact_dir(st.name, st.key)
        files = [f for f in folder.rglob("*") if f.is_file() and f.relative_to(folder).parts[0] not in UNHASHED]
        best = best_seconds_interleaved({
            "fingerprint": lambda: stat_fingerprint(folder, exclude=UNHASHED),
            "content": lambda: runner.store.content_hash(folder)}, args.repeats)
        fingerprint, content = best["fingerprint"], best["content"]
        rows.append({"stage": st.name, "files": len(files), "gb": round(sum(f.stat().st_size for f in files) / 1e9, 3),
                     "fingerprint_s": round(fingerprint, 3), "content_hash_s": round(content, 3),
                     "ratio": round(content / max(fingerprint, 1e-9), 1)})
        print(f"{st.name:<18} {rows[-1]['files']:>7} files {rows[-1]['gb']:>7.3f} GB  fingerprint "
              f"{fingerprint:7.3f} s  content hash {content:8.3f} s  ({rows[-1]['ratio']}x)")
    print(json.dumps({"bench": "cache_verify", "profile": args.profile, "repeats": args.repeats, "artifacts": rows}))


if __name__ == "__main__":
    main()
