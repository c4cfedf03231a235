"""Benchmark: detector training step speed (float32 NCHW and channels-last, bf16 autocast, head layouts), in one run.

The model is built from a checkpoint's config (architecture and priors; the shipped small-profile
detector by default) with fresh weights. The frames are random images at the checkpoint's input
size (160 x 120 for the small profile) with BEHAVE k1 intrinsics and plausible boxes (a person 3 m in front of
the camera, an object beside them): a training step's cost does not depend on what the pixels
show. Each setting runs `detector_training.train` for one epoch of ``--steps`` batches of 32 (flip, zoom,
colour jitter, forward, the losses, backward, AdamW: the real loop), after a warm-up round; best
of ``--repeats`` rounds, the settings interleaved within each round, so that other load on a shared
machine, or a slow spell of a virtual one, counts as little as possible and alike for all. Float32
trains channels-last on the CPU (detector_training.TrainConfig.channels_last); the NCHW run is the
baseline that shows what the layout buys. amp is
fast only on CPUs with bf16 units (AMX / AVX-512 BF16: the `cpu_bf16` field) and on GPUs;
the stage trains in float32 elsewhere (checkpoints.native_bf16), and this bench forces bf16 to show why.
The float32 channels-last step is also timed with the other head layout than the checkpoint's:
four 3x3 head convs or one shared by the four heads (``Detector(shared_head=...)``).

Run: python bench/train_detector.py [--checkpoint models/train_detector.pt] [--threads 2]
The last stdout line is the summary as JSON.
"""

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from hoi_pipeline import checkpoints
from hoi_pipeline.detection import detector_training
from hoi_pipeline.geometry.camera import behave_k1_intrinsics
from hoi_pipeline.detection.network import Detector
from stages import train_detector

REPO = Path(__file__).resolve().parents[1]
BATCH = 32
SMALL_TRAIN_FRAMES = 5000  # the small profile's training split, for the per-epoch estimate


def random_frames(n: int, size: tuple[int, int], seed: int = 0) -> detector_training.DetectionSet:
    rng = np.random.default_rng(seed)
    upright = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    human = np.stack([rng.uniform(-0.3, 0.3, n), rng.uniform(0.0, 0.3, n), rng.uniform(2.5, 3.5, n)], 1)
    boxes = {"human_center": human, "human_dims": np.tile([0.5, 0.35, 1.7], (n, 1)),
             "human_R": np.repeat(upright[None], n, 0),
             "object_center": human + rng.uniform(-0.5, 0.5, (n, 3)), "object_dims": np.tile([0.5, 0.4, 0.45], (n, 1)),
             "object_R": np.repeat(upright[None], n, 0)}
    images = rng.integers(0, 256, (n, size[1], size[0], 3), dtype=np.uint8)
    K = np.repeat(behave_k1_intrinsics(*size)[None], n, 0)
    return detector_training.DetectionSet(images, K, boxes, rng.integers(0, 20, n))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=REPO / "models" / "train_detector.pt")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    ckpt = checkpoints.load_checkpoint(args.checkpoint, "Detector")
    frames = random_frames(args.steps * BATCH, tuple(ckpt["config"]["input_size"]))

    shared = bool(ckpt["config"].get("shared_head", False))
    settings = {  # name: (amp, channels_last, model config)
        "fp32_nchw": (False, False, ckpt["config"]),
        "fp32": (False, True, ckpt["config"]),
        "amp": (True, True, ckpt["config"]),
        "fp32_other_head": (False, True, {**ckpt["config"], "shared_head": not shared}),
    }
    base = train_detector.train_config(train_detector.Params(epochs=1, zoom=0.2), "cpu")  # the stage's config
    best = {name: float("inf") for name in settings}
    for r in range(args.repeats + 1):  # round 0 is the warm-up
        for name, (amp, channels_last, config) in settings.items():  # interleaved: a slow spell hits all
            cfg = dataclasses.replace(base, amp=amp, channels_last=channels_last)
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(0)
                model = Detector(**config)
            t0 = time.perf_counter()
            detector_training.train(model, frames, None, cfg, torch.Generator().manual_seed(r), log=lambda m: None)
            if r:
                best[name] = min(best[name], (time.perf_counter() - t0) / args.steps)

    nchw, fp32, amp = best["fp32_nchw"], best["fp32"], best["amp"]
    own_heads, shared_head = (best["fp32_other_head"], fp32) if shared else (fp32, best["fp32_other_head"])
    steps_per_epoch = -(-SMALL_TRAIN_FRAMES // BATCH)
    result = {
        "bench": "train_detector", "batch": BATCH, "threads": args.threads, "steps": args.steps,
        "input_size": ckpt["config"]["input_size"], "cpu_bf16": checkpoints.native_bf16("cpu"),
        "shared_head": shared,
        "seconds_per_step_fp32_nchw": round(nchw, 4),
        "seconds_per_step_fp32": round(fp32, 4), "seconds_per_step_amp": round(amp, 4),
        "speedup_channels_last": round(nchw / fp32, 2), "speedup_amp": round(fp32 / amp, 2),
        "seconds_per_step_fp32_own_heads": round(own_heads, 4),
        "seconds_per_step_fp32_shared_head": round(shared_head, 4),
        "speedup_shared_head": round(own_heads / shared_head, 2),
        "epoch_seconds_small_fp32": round(fp32 * steps_per_epoch, 1),
        "epoch_seconds_small_amp": round(amp * steps_per_epoch, 1),
        "checkpoint": str(args.checkpoint),
    }
    print(f"training step, batch {BATCH}, {args.threads} threads: float32 NCHW {nchw:.3f} s, channels-last "
          f"{fp32:.3f} s ({nchw / fp32:.2f}x), bf16 autocast {amp:.3f} s ({fp32 / amp:.2f}x of channels-last); "
          f"float32 channels-last with four 3x3 head convs {own_heads:.3f} s, one shared {shared_head:.3f} s "
          f"({own_heads / shared_head:.2f}x)")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
