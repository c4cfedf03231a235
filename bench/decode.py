"""Benchmark: KV-cache decoding against full re-forward decoding, same model and inputs, one run.

A CPU-sized code transformer (hoi_pipeline.reconstruction.transformer.SMALL_TRANSFORMER: d_model 128,
4 heads, 2 layers, 256 codes) over k = 8 (512 cells), a batch of 8 objects, random weights and
random per-cell conditions (speed and equality do not depend on training). Both loops decode
greedily with the same generation order; it reports seconds each, the speed ratio (aim >= 10x)
and whether the tokens are identical. The last stdout line is the summary as JSON.

``--rows`` instead times the cached loop as the decode stage runs it at the profiles' settings:
B objects x S = 8 samples (64 sequences for 8 objects), top-k 30 with an empty-code bias, random
generation orders, decoded all together and in groups of 16 and 8 rows (decode's ``rows``), CPU
seconds of this process, the fastest of ``--repeat``; the tokens must be identical. ``--sdf``
times the PVQ-VAE's grid decoding at the small profile's sizes (64 code grids to 32^3 SDF
grids): PVQVAE.decode_grid against its point-query reference (decode_grid_by_points), and their
largest difference.

``--study-orders`` instead trains two small models on a toy conditional task (structured code
grids, half of each grid without evidence) with the raster and the random generation order,
same steps and data, and reports held-out teacher-forcing cross-entropy and greedy-decoding
accuracy on the cells without evidence (docs/transformer.md records the numbers).

Run: python bench/decode.py [--cells 8] [--objects 8] [--order raster|random] [--threads 1]
     python bench/decode.py --rows [--objects 8] [--repeat 3]
     python bench/decode.py --sdf [--repeat 3]
     python bench/decode.py --study-orders
"""

import argparse
import json
import math
import time

import torch

from hoi_pipeline.reconstruction import conditioning as C
from hoi_pipeline.reconstruction.decoding import decode, sample_orders
from hoi_pipeline.reconstruction.transformer import SMALL_TRANSFORMER, CodeTransformer, TransformerConfig


def bench_cache(cells: int, objects: int, order_kind: str, seed: int = 0) -> dict:
    torch.manual_seed(seed)
    cfg = TransformerConfig(**{**SMALL_TRANSFORMER, "cells": cells})
    model = CodeTransformer(cfg).eval()
    M = cells ** 3
    g = torch.Generator().manual_seed(seed + 1)
    image = torch.randn(objects, M, cfg.image_channels, generator=g)
    pose = torch.randn(objects, M, model.pose_in_dim, generator=g)
    with torch.no_grad():
        cond = model.encode_condition(image, pose)
    order = sample_orders(order_kind, cells, objects, 1, torch.Generator().manual_seed(seed + 2))

    decode(model, cond[:1, :], order[:1], use_cache=True)  # warm-up (allocator, kernels)
    start = time.perf_counter()
    fast = decode(model, cond, order, use_cache=True)
    kv_s = time.perf_counter() - start
    start = time.perf_counter()
    slow = decode(model, cond, order, use_cache=False)
    full_s = time.perf_counter() - start
    same = bool(torch.equal(fast.codes, slow.codes))
    return {
        "cells": M, "objects": objects, "order": order_kind, "model": {k: cfg.to_dict()[k] for k in
                                                                      ("d_model", "n_heads", "n_layers", "n_codes")},
        "threads": torch.get_num_threads(),
        "kv_cache_s": round(kv_s, 3), "full_reforward_s": round(full_s, 3),
        "speed_ratio": round(full_s / kv_s, 1), "identical_tokens": same,
        "token_mismatches": int((fast.codes != slow.codes).sum()),
        "max_log_prob_diff": float((fast.log_prob - slow.log_prob).abs().max()),
        "kv_ms_per_step": round(1000 * kv_s / M, 3),
    }


def bench_rows(cells: int, objects: int, samples: int = 8, repeat: int = 3, seed: int = 0) -> dict:
    """The cached loop at the decode stage's settings, all rows together against row groups."""
    torch.manual_seed(seed)
    cfg = TransformerConfig(**{**SMALL_TRANSFORMER, "cells": cells, "n_codes": 512})
    model = CodeTransformer(cfg).eval()
    with torch.no_grad():  # spread the logits beyond the 0.02-std initialisation, as a trained model's
        model.head.weight.mul_(20.0)
    M = cells ** 3
    g = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        cond = model.encode_condition(torch.randn(objects, M, cfg.image_channels, generator=g),
                                      torch.randn(objects, M, model.pose_in_dim, generator=g))
    order = sample_orders("random", cells, objects, samples, g)
    bias = torch.zeros(cfg.n_codes)
    bias[0] = -2.0
    groups = sorted({objects * samples, 16, 8}, reverse=True)
    seconds, codes = {}, {}
    for _ in range(repeat):
        for rows in groups:
            start = time.process_time()
            out = decode(model, cond, order, strategy="topk", top_k=30, samples=samples, code_bias=bias,
                         generator=torch.Generator().manual_seed(seed + 3), rows=rows)
            seconds[rows] = min(seconds.get(rows, math.inf), time.process_time() - start)
            codes[rows] = out.codes
    ref = codes[objects * samples]
    return {"mode": "rows", "cells": M, "objects": objects, "samples": samples, "sequences": objects * samples,
            "repeat": repeat, "threads": torch.get_num_threads(),
            "cpu_seconds": {str(r): round(v, 3) for r, v in seconds.items()},
            "speedup_vs_all_rows": {str(r): round(seconds[objects * samples] / v, 2) for r, v in seconds.items()},
            "identical_tokens": all(torch.equal(c, ref) for c in codes.values())}


def bench_sdf(repeat: int = 3, grids: int = 64, seed: int = 0) -> dict:
    """PVQVAE.decode_grid against its point-query reference at the small profile's sizes."""
    from hoi_pipeline.shape_prior.pvqvae import PVQVAE, PVQVAEConfig

    torch.manual_seed(seed)
    cfg = PVQVAEConfig(resolution=32, cells=8, n_codes=512, code_dim=64, dec_channels=64, dec_blocks=2,
                       dec_upsample=1, mlp_hidden=64, mlp_layers=2, fourier=2)
    model = PVQVAE(cfg).eval()
    codes = torch.randint(0, cfg.n_codes, (grids, 8, 8, 8), generator=torch.Generator().manual_seed(seed + 1))
    seconds = {"decode_grid": math.inf, "by_points": math.inf}
    with torch.no_grad():
        for _ in range(repeat):
            for name, fn in (("by_points", model.decode_grid_by_points), ("decode_grid", model.decode_grid)):
                start = time.process_time()
                out = [fn(model.quantizer.lookup(codes[s:s + 8]), cfg.resolution) for s in range(0, grids, 8)]
                seconds[name] = min(seconds[name], time.process_time() - start)
                if name == "by_points":
                    ref = out
                else:
                    diff = max(float((a - b).abs().max()) for a, b in zip(out, ref))
    return {"mode": "sdf", "grids": grids, "resolution": cfg.resolution, "repeat": repeat,
            "threads": torch.get_num_threads(), "cpu_seconds": {k: round(v, 3) for k, v in seconds.items()},
            "speedup": round(seconds["by_points"] / seconds["decode_grid"], 2), "max_abs_diff": diff}


# ----------------------------------------------------------------------------- order study


def _toy_grids(n: int, k: int, g: torch.Generator):
    """Random ellipsoids in the unit cube; code of a cell = how many of its 2^3 sub-cell
    centres are inside (0..8: 9 codes). Evidence: a noisy one-hot of the code for the cells on
    one side of a random plane through the grid centre, nothing (zeros) for the other half."""
    M = k ** 3
    centre = (torch.rand(n, 1, 3, generator=g) - 0.5) * 0.3
    radii = 0.15 + 0.3 * torch.rand(n, 1, 3, generator=g)
    sub = C.cell_offsets(2 * k)  # (8 M, 3) sub-cell centres, unit cube
    # regroup sub-cells by their parent cell (C order of the k grid)
    idx = torch.arange(2 * k)
    parent = ((idx[:, None, None] // 2) * k + idx[None, :, None] // 2) * k + idx[None, None, :] // 2
    inside = (((sub[None] - centre) / radii) ** 2).sum(-1) <= 1.0  # (n, 8M)
    codes = torch.zeros(n, M, dtype=torch.long).index_add_(1, parent.reshape(-1), inside.long())
    normal = torch.randn(n, 1, 3, generator=g)
    seen = ((C.cell_offsets(k)[None] * normal).sum(-1) > 0)  # (n, M)
    onehot = torch.nn.functional.one_hot(codes, 9).float()
    evidence = (onehot + 0.3 * torch.randn(n, M, 9, generator=g)) * seen[..., None]
    evidence = torch.cat([evidence, seen[..., None].float()], -1)  # + a 'seen' flag channel
    return codes, evidence, seen


def study_orders(k: int = 4, steps: int = 400, batch: int = 32, seed: int = 0) -> dict:
    held_codes, held_ev, held_seen = _toy_grids(256, k, torch.Generator().manual_seed(10_000))
    results = {}
    for kind in ("raster", "random"):
        torch.manual_seed(seed)
        cfg = TransformerConfig(n_codes=9, cells=k, d_model=64, n_heads=4, n_layers=2, d_ff=128, dropout=0.0,
                                token_dim=16, pe_freqs=3, image_channels=10, n_joints=1, pose_freqs=1, pose_dim=2)
        model = CodeTransformer(cfg)
        opt = torch.optim.Adam(model.parameters(), lr=2e-3)
        g = torch.Generator().manual_seed(seed)
        og = torch.Generator().manual_seed(seed + 1)
        start = time.perf_counter()
        for _ in range(steps):
            codes, ev, _ = _toy_grids(batch, k, g)
            order = C.generation_order(kind, k, batch, og)
            cond = model.encode_condition(ev, torch.zeros(batch, k ** 3, model.pose_in_dim))
            loss = model.loss(codes, order, cond)
            opt.zero_grad()
            loss.backward()
            opt.step()
        train_s = time.perf_counter() - start
        model.eval()
        eg = torch.Generator().manual_seed(seed + 2)
        order = C.generation_order(kind, k, len(held_codes), eg)
        with torch.no_grad():
            cond = model.encode_condition(held_ev, torch.zeros(len(held_codes), k ** 3, model.pose_in_dim))
            ce = float(model.loss(held_codes, order, cond))
            tokens = C.to_generation_order(held_codes, order)
            logits = model(tokens, order, cond)
            nll = torch.nn.functional.cross_entropy(logits.transpose(1, 2), tokens, reduction="none")
            unseen_gen = ~C.to_generation_order(held_seen.long(), order).bool()
            ce_unseen = float(nll[unseen_gen].mean())
        out = decode(model, cond, order)
        correct = out.codes[:, 0] == held_codes
        results[kind] = {
            "heldout_ce": round(ce, 4), "heldout_ce_unseen_cells": round(ce_unseen, 4),
            "greedy_acc_seen": round(float(correct[held_seen].float().mean()), 4),
            "greedy_acc_unseen": round(float(correct[~held_seen].float().mean()), 4),
            "train_s": round(train_s, 1),
        }
    return {"study": "orders", "cells": k ** 3, "steps": steps, "batch": batch,
            "uniform_ce": round(math.log(9), 4), **results}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=8, help="k: cells per axis (k^3 steps)")
    parser.add_argument("--objects", type=int, default=8)
    parser.add_argument("--order", choices=C.ORDERS, default="raster")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--study-orders", action="store_true")
    parser.add_argument("--rows", action="store_true", help="time the cached loop in row groups (see above)")
    parser.add_argument("--sdf", action="store_true", help="time the PVQ-VAE's grid decoding (see above)")
    parser.add_argument("--repeat", type=int, default=3, help="--rows, --sdf: runs of each, the fastest kept")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.rows:
        summary = bench_rows(args.cells, args.objects, repeat=args.repeat)
        print(summary["cpu_seconds"], summary["speedup_vs_all_rows"], "identical tokens:", summary["identical_tokens"])
    elif args.sdf:
        summary = bench_sdf(repeat=args.repeat)
        print(summary["cpu_seconds"], f"{summary['speedup']}x", "max diff", summary["max_abs_diff"])
    elif args.study_orders:
        summary = study_orders()
        for kind in ("raster", "random"):
            print(kind, summary[kind])
    else:
        summary = bench_cache(args.cells, args.objects, args.order)
        print(f"{summary['cells']} cells x {summary['objects']} objects, {summary['order']} order, "
              f"{summary['threads']} thread(s)")
        print(f"  KV cache        {summary['kv_cache_s']:8.3f} s  ({summary['kv_ms_per_step']} ms/step)")
        print(f"  full re-forward {summary['full_reforward_s']:8.3f} s")
        print(f"  speed ratio     {summary['speed_ratio']:8.1f} x   identical tokens: {summary['identical_tokens']}")
    print(json.dumps({"bench": "decode", **summary}))


if __name__ == "__main__":
    main()
