"""Benchmark: causal self-attention forward + backward on the CPU, written out (softmax of masked
scores, with and without dropout on the probabilities) against torch's fused
scaled_dot_product_attention as reconstruction/transformer.py uses it, in one run.

Sizes of the small profile's transformer step: batch 16, 4 heads, 512 cells (k = 8), head dim 32.
Also checks that the fused output equals the written-out one (no dropout). Prints one JSON line.
Usage: python bench/attention.py [--threads 1] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import math
import time


def main() -> None:
    import torch
    import torch.nn.functional as F

    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    B, H, T, dh = 16, 4, 512, 32
    q, k, v = (torch.randn(B, H, T, dh, requires_grad=True) for _ in range(3))
    mask = torch.arange(T)[None, :] > torch.arange(T)[:, None]

    def written_out(dropout: float):
        scores = (q @ k.transpose(-1, -2)) / math.sqrt(dh)
        att = F.dropout(torch.softmax(scores.masked_fill(mask, float("-inf")), -1), dropout)
        return att @ v

    variants = {
        "written_out": lambda: written_out(0.0),
        "written_out_dropout_0.1": lambda: written_out(0.1),
        "fused": lambda: F.scaled_dot_product_attention(q, k, v, is_causal=True),
    }
    seconds = {}
    for name, fn in variants.items():
        fn().sum().backward()  # warm-up
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            fn().sum().backward()
        seconds[name] = (time.perf_counter() - t0) / args.repeats
    with torch.no_grad():
        max_diff = float((variants["fused"]() - variants["written_out"]()).abs().max())
    print(json.dumps({"bench": "attention", "shape": [B, H, T, dh], "threads": args.threads,
                      "seconds_fwd_bwd": {k: round(s, 4) for k, s in seconds.items()},
                      "speedup_fused_vs_written_out_dropout": round(seconds["written_out_dropout_0.1"] / seconds["fused"], 2),
                      "speedup_fused_vs_written_out": round(seconds["written_out"] / seconds["fused"], 2),
                      "max_abs_diff": max_diff}))


if __name__ == "__main__":
    main()
