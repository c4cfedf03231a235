"""Benchmark: detector inference speed, images per second at batch 32 on 2 CPU threads (aim >= 50).

The model is the one `train_detector` builds with the small profile's parameters (pipeline.yaml),
or a trained checkpoint given with --checkpoint. Timed per batch of 32 dataset-size images
(320 x 240 uint8, BEHAVE k1 intrinsics): resize to the network input, ray channels, forward
pass and decoding of both boxes and the category (what `detect` does per batch, less reading
the store), with the mirror-image pass and the merge when the profile's `detect.flip_test` is on
(the default; --no-flip-test times one pass). Best of a few repeats, after a warm-up, so that other load on a shared machine
counts as little as possible. It also times one thread: on a machine whose cores are busy
with other jobs, two OpenMP threads wait on each other at every barrier and can be 5x slower
than one, so the one-thread number shows what the model costs when the two-thread number is
spoiled by load. The last stdout line is the summary as JSON.

Run: python bench/detect.py [--checkpoint cache/train_detector/<key>/model.pt] [--threads 2] [--no-flip-test]
"""

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from hoi_pipeline.detection import boxes3d
from hoi_pipeline.geometry.camera import behave_k1_intrinsics
from hoi_pipeline.detection.network import Detector

REPO = Path(__file__).resolve().parents[1]
BATCH = 32
IMAGE_SIZE = (320, 240)


def small_profile_params():
    from hoi_pipeline.engine.config import load_pipeline, resolve_params

    return resolve_params(load_pipeline(REPO / "pipeline.yaml"), profile="small")


def small_profile_config() -> dict:
    p = small_profile_params()["train_detector"]
    return {"input_size": (p.input_width, p.input_height), "stem": p.stem, "stem_stride": p.stem_stride, "widths": p.widths,
            "blocks": p.blocks, "out_stride": p.out_stride, "head_width": p.head_width}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--flip-test", action=argparse.BooleanOptionalAction, default=None,
                    help="time the mirror-image pass too (default: the small profile's detect.flip_test)")
    args = ap.parse_args()
    flip_test = small_profile_params()["detect"].flip_test if args.flip_test is None else args.flip_test
    if args.checkpoint:
        from hoi_pipeline import checkpoints

        model = checkpoints.build(checkpoints.load_checkpoint(args.checkpoint, "Detector"), Detector)
    else:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(0)
            model = Detector(**small_profile_config())
    model.eval()
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (BATCH, IMAGE_SIZE[1], IMAGE_SIZE[0], 3), dtype=np.uint8)
    K = np.repeat(behave_k1_intrinsics(*IMAGE_SIZE)[None], BATCH, 0)

    def once() -> tuple[float, float]:
        t0 = time.perf_counter()
        small, K_net = boxes3d.resize_images(images, K, model.input_size)
        t1 = time.perf_counter()
        boxes3d.predict(model, small, K_net, batch_size=BATCH, flip_test=flip_test)
        return time.perf_counter() - t0, time.perf_counter() - t1

    def timed(threads: int) -> list[tuple[float, float]]:
        torch.set_num_threads(threads)
        once()  # warm-up
        return [once() for _ in range(args.repeats)]

    single = timed(1)
    runs = timed(args.threads)
    total = min(r[0] for r in runs)
    model_only = min(r[1] for r in runs)
    result = {
        "bench": "detect", "batch": BATCH, "threads": args.threads, "flip_test": flip_test,
        "input_size": list(model.input_size),
        "params_M": round(sum(p.numel() for p in model.parameters()) / 1e6, 3),
        "images_per_s": round(BATCH / total, 1), "images_per_s_forward_decode": round(BATCH / model_only, 1),
        "images_per_s_median": round(BATCH / float(np.median([r[0] for r in runs])), 1),
        "images_per_s_1_thread": round(BATCH / min(r[0] for r in single), 1),
        "target_images_per_s": 50, "meets_target": BATCH / total >= 50,
        "checkpoint": str(args.checkpoint) if args.checkpoint else None, "cpu": platform.processor() or platform.machine(),
    }
    print(f"detector {result['input_size'][0]}x{result['input_size'][1]}, batch {BATCH}, {args.threads} threads: "
          f"{result['images_per_s']} images/s (forward + decode alone {result['images_per_s_forward_decode']}; "
          f"1 thread {result['images_per_s_1_thread']})")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
