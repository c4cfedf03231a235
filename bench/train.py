"""Benchmark: data-parallel training throughput, 1 process against 2, in one run.

Trains the PVQ-VAE with the library loop the train_pvqvae stage runs
(shape_prior/sdf_prior.train_pvqvae) and the small profile's model and training params
(pipeline.yaml: its sdf resolution and tau, batch size, points per shape, restarts), once in
this process and once in 2 processes through torch.distributed (hoi_pipeline/engine/
distributed.launch, gloo on the CPU, nccl on GPUs: what `hoi run train_pvqvae --nproc 2` runs).
The global batch is the same, so both do the same work per step. The shapes are spheres and
boxes of random sizes and places as truncated SDF grids: a step's cost does not depend on
the shapes. No validation. The rate is steps over the loop's own training time (its history's
``seconds``: after the k-means initialisation, without the processes' start), each setting
best of ``--repeats`` rounds, interleaved, so that other load on a shared machine counts alike
for both. On a 2-core CPU the single process uses both cores' threads (torch's default) and
each of the 2 processes one; a single process on 1 thread is timed too, to tell what the second
process buys from what a second thread does (or, on a loaded machine, fails to).

Run: python bench/train.py [--steps 30] [--repeats 1] [--profile small]
The last stdout line is the summary as JSON.
"""

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from hoi_pipeline.engine import distributed
from hoi_pipeline.engine.config import load_pipeline, resolve_params
from hoi_pipeline.shape_prior import sdf_prior
from stages import train_pvqvae

REPO = Path(__file__).resolve().parents[1]


def shapes(n: int, resolution: int, padding: float, tau: float, seed: int = 0) -> np.ndarray:
    """(n, R, R, R) float16 truncated SDF grids (normalised units) of random spheres and boxes."""
    rng = np.random.default_rng(seed)
    c = (np.arange(resolution) + 0.5) / resolution * padding - padding / 2
    p = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1)
    out = np.empty((n, resolution, resolution, resolution), np.float16)
    for i in range(n):
        centre = rng.uniform(-0.15, 0.15, 3)
        size = rng.uniform(0.15, 0.45, 3)
        if i % 2:
            d = np.linalg.norm(p - centre, axis=-1) - size[0]
        else:
            q = np.abs(p - centre) - size
            d = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
        out[i] = np.clip(d, -tau, tau)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--profile", default="small")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()

    params = resolve_params(load_pipeline(REPO / "pipeline.yaml"), profile=args.profile)
    p, sdf = params["train_pvqvae"], params["sdf"]
    resolution, padding, tau = sdf.resolution, sdf.padding, sdf.tau
    p = dataclasses.replace(p, steps=args.steps, eval_every=args.steps + 1, log_every=args.steps)
    cfg = train_pvqvae.train_config(p, train_pvqvae.model_config(p, resolution, tau))
    grids = shapes(8 * p.batch_size, resolution, padding, tau)
    empty = np.zeros((0,) + (resolution,) * 3, np.float32)
    torch.use_deterministic_algorithms(args.device == "cpu", warn_only=True)  # as the stage trains
    print(f"PVQ-VAE R={resolution}, k={p.cells}, N={p.n_codes}, batch {p.batch_size} x {p.points_per_shape} "
          f"points, {args.steps} steps, {torch.get_num_threads()} threads, device {args.device}")
    threads = torch.get_num_threads()
    settings = {"1": (1, threads), "1_1thread": (1, 1), "2": (2, threads)}  # processes, threads of the launch
    rates = {name: [] for name in settings}
    for r in range(args.repeats):
        for name, (nproc, n_threads) in settings.items():
            torch.set_num_threads(n_threads)  # 2 processes: each gets threads / 2
            t0 = time.perf_counter()
            _, hist = distributed.launch(distributed.Launch(nproc=nproc), sdf_prior.train_pvqvae, (grids, empty, cfg),
                                         device=args.device)
            torch.set_num_threads(threads)
            rate = args.steps / float(hist["seconds"][-1])
            rates[name].append(rate)
            print(f"round {r}: {nproc} process(es), {max(1, n_threads // nproc)} thread(s) each: {rate:.3f} steps/s "
                  f"({time.perf_counter() - t0:.1f} s with the start)", flush=True)
    best = {n: max(v) for n, v in rates.items()}
    print(f"1 process: {best['1']:.3f} steps/s ({best['1_1thread']:.3f} on 1 thread); 2 processes: {best['2']:.3f} "
          f"steps/s ({best['2'] / best['1']:.2f}x)")
    print(json.dumps({"steps": args.steps, "batch_size": p.batch_size, "resolution": resolution, "threads": threads,
                      "steps_per_s_1": best["1"], "steps_per_s_1_1thread": best["1_1thread"],
                      "steps_per_s_2": best["2"], "speedup": best["2"] / best["1"]}))


if __name__ == "__main__":
    main()
