"""Benchmark: images per second of the human stage's per-image work, alignment included.

Per batch, as the stage does it: perspective crops of 320 x 240 images around a projected human
box, the HumanRegressor at the small profile's size (random weights: speed does not depend on
them) with the stage's flip test (``human.flip_test``: the crop and its mirror image), Anny posing
in the crop frame, the closed form and the Adam alignment with the human stage's default steps. The project's CPU budget is 2 cores; aim >= 10 images/s on them. The
work is many small tensors, for which torch's intra-op threads only add synchronisation (on a
busy machine two threads were 2x slower than one), so it runs as the stage does by default: one
thread per process, here two processes side by side (``--processes``), throughput = all images
over the longest process's measured time (its best pass; process start and model loading are left
out, as they are once per stage run). The last stdout line is the summary as JSON.

Run: python bench/human.py [--processes 2] [--threads 1] [--images 64]
"""

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from hoi_pipeline.human import fitting
from hoi_pipeline.human.anny_body import get_body
from hoi_pipeline.geometry.camera import behave_k1_intrinsics
from hoi_pipeline.human.regressor import HumanRegressor

REPO = Path(__file__).resolve().parents[1]


def small_profile_params():
    """train_human's and human's params of the small profile (pipeline.yaml + defaults)."""
    from hoi_pipeline.engine.config import load_pipeline, resolve_params

    pipe = load_pipeline(REPO / "pipeline.yaml")
    params = resolve_params(pipe, profile="small")
    return params["train_human"], params["human"]


def measure(threads: int, n_images: int) -> dict:
    """Seconds per part for n_images, best of two passes after a warm-up, in this process."""
    torch.set_num_threads(threads)
    tp, hp = small_profile_params()
    torch.manual_seed(0)
    model = HumanRegressor(input_size=tp.input_size, width=tp.width, blocks=tuple(tp.blocks), hidden=tp.hidden,
                           stem_stride=tp.stem_stride).eval()
    body = get_body()
    rng = np.random.default_rng(0)
    K = behave_k1_intrinsics(320, 240)
    images = rng.integers(0, 255, (n_images, 240, 320, 3), dtype=np.uint8)
    upright = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # box z up -> camera -y
    boxes = [(np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.2, 0.2), rng.uniform(2.0, 4.5)]),
              np.array([0.5, 0.35, 1.7]), upright) for _ in range(n_images)]
    align = fitting.AlignConfig(steps=hp.align_steps, lr=hp.align_lr, vertex_stride=hp.align_vertex_stride)
    B = hp.batch_size

    def run_once() -> dict:
        times = {"crop": 0.0, "regress": 0.0, "body_and_align": 0.0}
        for s in range(0, n_images, B):
            t0 = time.perf_counter()
            crops, pixels = [], []
            for i in range(s, min(n_images, s + B)):
                c = fitting.perspective_crop(fitting.box_points(*boxes[i], K), K, tp.input_size, tp.crop_margin)
                pixels.append(fitting.warp_crop(images[i], c))
                crops.append(c)
            t1 = time.perf_counter()
            pred = fitting.regress(model, np.stack(pixels), flip_test=hp.flip_test)
            t2 = time.perf_counter()
            fitting.align_predictions(body, pred, crops, align)
            t3 = time.perf_counter()
            times["crop"] += t1 - t0
            times["regress"] += t2 - t1
            times["body_and_align"] += t3 - t2
        return times

    run_once()  # warm-up (first-call allocations, Anny's caches)
    return min((run_once() for _ in range(2)), key=lambda t: sum(t.values()))


def _worker(args):
    return measure(*args)


def main() -> None:
    import multiprocessing as mp

    ap = argparse.ArgumentParser()
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1, help="torch threads per process")
    ap.add_argument("--images", type=int, default=64, help="images per process")
    args = ap.parse_args()
    tp, hp = small_profile_params()
    with mp.get_context("spawn").Pool(args.processes) as pool:
        results = pool.map(_worker, [(args.threads, args.images)] * args.processes)
    wall = max(sum(t.values()) for t in results)
    per_image = {k: round(1000 * float(np.mean([t[k] for t in results])) / args.images, 2) for k in results[0]}
    summary = {"bench": "human", "images_per_s": round(args.processes * args.images / wall, 1),
               "processes": args.processes, "flip_test": hp.flip_test,
               "threads_per_process": args.threads, "batch_size": hp.batch_size, "images": args.processes * args.images,
               "input_size": tp.input_size, "align_steps": hp.align_steps, "ms_per_image_per_process": per_image,
               "target_images_per_s": 10, "model": dataclasses.asdict(tp) | {"weights": "random"}}
    print(f"human: {summary['images_per_s']} images/s with {args.processes} processes x {args.threads} thread(s) "
          f"(per image and process: crop {per_image['crop']} ms, regress {per_image['regress']} ms, "
          f"body + alignment {per_image['body_and_align']} ms)")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
