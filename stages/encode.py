"""Stage `encode`: every shape's k^3 codebook indices, and how well they reconstruct it.

Encodes each shape's SDF grid with the trained PVQ-VAE, decodes the codes again and measures
the reconstruction (hoi_pipeline/shape_prior/sdf_prior.py): IoU of the occupancies sdf <= 0 on the grid,
and the two-way Chamfer distance at real scale, in cm, between the marching-cubes mesh of the
decoded grid (placed back with the shape's centre and scale) and the true mesh, each direction
the mean exact distance of chamfer_samples area-uniform samples to the other surface
(hoi_pipeline/evaluation/chamfer.py: point_to_mesh_chamfer_cm).

Store (data.zarr; rows = the shapes of the sdf artifact):

    codes (S, k, k, k) int16          codebook indices in [0, N); -1 where the shape has no grid
    iou (S,) float32                  NaN: no grid, or both grids empty
    chamfer_cm (S,) float32           NaN: no grid, or the reconstruction has no surface
    error (S,) str                    why a metric is NaN ('' otherwise)
    split (S,) int8, category (S,) int16     copied from sdf

Summary: the test split's iou_mean, chamfer_cm_mean, codes_used, codebook_size, perplexity
(and medians, counts, per category), plus the same per split under "splits".

`hoi inspect encode --sample I --png FILE`: the true and the reconstructed mesh side by side,
and the code grid (one k x k slice per z layer).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from hoi_pipeline.data.schema import SHAPE_SPLITS
from hoi_pipeline.engine.errors import MissingInputError, PipelineError
from hoi_pipeline.engine.params import param
from stages._common import upstream_artifact, upstream_group

VERSION = 1
SPLIT_NAMES = {i: name for name, i in SHAPE_SPLITS.items()}
BLOCK = 128  # shapes decoded per block in this process; their metrics then run on the workers


@dataclass(frozen=True)
class Params:
    chamfer_samples: int = param(10000, minimum=1, help="area-uniform samples per surface for the point-to-mesh "
                                 "Chamfer (10,000 as the BEHAVE protocol's point sets)")
    seed: int = param(0, minimum=0, help="seeds the Chamfer samples (shape i draws from [seed, i])")
    device: str = param("auto", hashed=False, help="auto (GPU if present) | cpu | cuda[:i]")
    threads: int = param(0, hashed=False, minimum=0, help="torch CPU threads (0 = torch's default)")
    batch: int = param(16, hashed=False, minimum=1, help="shapes per encode/decode batch")
    chunk_size: int = param(8, hashed=False, minimum=1, help="shapes per metrics task")


def metrics_one(item: dict, samples: int, seed: int) -> dict:
    """IoU and Chamfer of one reconstruction (runs on a worker; the item carries its data)."""
    import numpy as np

    from hoi_pipeline.geometry.sdf import Normalisation
    from hoi_pipeline.shape_prior.sdf_prior import reconstruction_metrics

    rng = np.random.default_rng([seed, item["index"]])
    norm = Normalisation(np.asarray(item["centre"], np.float64), float(item["scale"]))
    m = reconstruction_metrics(item["rec"].astype(np.float32), item["gt"].astype(np.float32), item["vertices"],
                               item["faces"], norm, item["padding"], samples, rng)
    if m["error"]:
        m["error"] = f"shape {item['index']} ({item['shape_id']}): {m['error']}"
    return m


def load_pvqvae(folder: Path, device: str = "cpu"):
    """(model, checkpoint) of a train_pvqvae artifact folder."""
    from hoi_pipeline import checkpoints
    from hoi_pipeline.shape_prior import sdf_prior

    ckpt = checkpoints.load_checkpoint(Path(folder) / "pvqvae.pt", "PVQVAE")
    return sdf_prior.load_model(ckpt, device), ckpt


def _check_grids(cfg, attrs) -> float:
    """The sdf grids' padding, once their resolution and tau are checked to be the PVQ-VAE's (``cfg``)."""
    r, padding, tau = int(attrs["resolution"]), float(attrs["padding"]), float(attrs["tau"])
    if cfg.resolution != r or abs(cfg.tau - tau) > 1e-9:
        raise MissingInputError(f"encode: the PVQ-VAE is for R={cfg.resolution}, tau={cfg.tau}; "
                                f"the sdf grids have R={r}, tau={tau}")
    return padding


def _output_arrays(ctx, n: int, cfg) -> tuple:
    """codes, iou, chamfer_cm and error of the store layout (module docstring), for n shapes."""
    k = cfg.cells
    codes = ctx.array("codes", (n, k, k, k), "int16", chunks=(min(max(n, 1), 256), k, k, k), fill_value=-1,
                      attrs={"units": "codebook index", "codebook_size": cfg.n_codes, "cells": k,
                             "order": "[i, j, k] <-> cell (x, y, z)", "missing": -1})
    iou = ctx.array("iou", (n,), "float32", fill_value=float("nan"), attrs={"units": "1"})
    chamfer = ctx.array("chamfer_cm", (n,), "float32", fill_value=float("nan"),
                        attrs={"units": "cm", "doc": "pred->GT + GT->pred mean exact surface distance"})
    return codes, iou, chamfer, ctx.array("error", (n,), str)


def run(ctx, p: Params) -> dict:
    import numpy as np
    import torch

    from hoi_pipeline import checkpoints
    from hoi_pipeline.evaluation.shape_reconstruction import encode_summary
    from hoi_pipeline.shape_prior import sdf_prior

    if p.threads:
        torch.set_num_threads(p.threads)
    g = ctx.input("sdf")
    device = checkpoints.pick_device(p.device)
    model, _ = load_pvqvae(ctx.input_dir("train_pvqvae"), device)
    padding = _check_grids(model.cfg, g["sdf"].attrs)
    ok = np.asarray(g["ok"][:])
    split = np.asarray(g["split"][:])
    category = np.asarray(g["category"][:])
    ids = np.array([str(x) for x in np.asarray(g["shape_id"][:]).tolist()])
    centre, scale = np.asarray(g["centre"][:]), np.asarray(g["scale"][:])
    verts, faces = np.asarray(g["mesh/vertices"][:]), np.asarray(g["mesh/faces"][:])
    voff, foff = np.asarray(g["mesh/vertex_offsets"][:]), np.asarray(g["mesh/face_offsets"][:])
    n = len(ok)
    codes, iou, chamfer, error = _output_arrays(ctx, n, model.cfg)
    ctx.array("split", (n,), "int8")[:] = split
    ctx.array("category", (n,), "int16")[:] = category
    # only the rows without a grid: the others keep what finished chunks of a killed run wrote
    no_grid = np.flatnonzero(~ok)
    if len(no_grid):
        error.oindex[no_grid] = np.array([f"shape {i} ({ids[i]}): no SDF grid" for i in no_grid])

    rows = np.flatnonzero(ok)
    fn = functools.partial(metrics_one, samples=p.chamfer_samples, seed=p.seed)
    sdf = g["sdf"]
    for b0 in range(0, len(rows), BLOCK):
        block = rows[b0:b0 + BLOCK]
        gt = np.stack([np.asarray(sdf[i], np.float32) for i in block])
        c = sdf_prior.encode_sdf(model, gt, device, p.batch)
        rec = sdf_prior.codes_to_sdf(model, c, device=device, batch=p.batch)
        codes.oindex[block] = c
        items = [{"index": int(i), "shape_id": str(ids[i]), "rec": rec[j].astype(np.float16), "gt": gt[j],
                  "vertices": verts[voff[i]:voff[i + 1]], "faces": faces[foff[i]:foff[i + 1]],
                  "centre": centre[i], "scale": scale[i], "padding": padding} for j, i in enumerate(block)]

        def write(start: int, results: list, block=block) -> None:
            sel = block[start:start + len(results)]
            iou.oindex[sel] = np.array([m["iou"] for m in results], np.float32)
            chamfer.oindex[sel] = np.array([m["chamfer_cm"] for m in results], np.float32)
            for i, m in zip(sel, results):
                if m["error"]:
                    error[int(i)] = m["error"]

        ctx.map(fn, items, chunk_size=p.chunk_size, write=write, desc=f"metrics {b0 + len(block)}/{len(rows)}")
        ctx.log(f"encoded {b0 + len(block)} of {len(rows)} shapes")

    summary = encode_summary(np.asarray(codes[:]), np.asarray(iou[:]), np.asarray(chamfer[:]), ok, split, category,
                             model.cfg.n_codes, SPLIT_NAMES)
    summary["device"] = device
    return summary


def inspect_png(folder: Path, sample: int, png_path: Path, params: Params, split: str | None = None) -> None:
    """GT mesh | reconstructed mesh | code grid of shape ``sample`` (a row of the shapes table,
    or with ``split`` the sample-th shape of that split)."""
    import numpy as np
    import zarr

    from hoi_pipeline.data.tables import mesh_row, shape_row
    from hoi_pipeline.shape_prior import sdf_prior
    from hoi_pipeline.viz.drawing import save_png, side_by_side
    from hoi_pipeline.viz.shape_views import caption, code_grid_image, render_mesh

    folder = Path(folder)
    g = zarr.open_group(str(folder / "data.zarr"), mode="r")
    s = upstream_group(folder, "sdf")
    row = shape_row(g["split"][:], sample, split, "encode")
    codes = np.asarray(g["codes"][row])
    if codes.min() < 0:
        raise PipelineError(f"encode: sample {row} has no codes: {g['error'][row]}")
    model, _ = load_pvqvae(upstream_artifact(folder, "train_pvqvae"), "cpu")
    padding = float(s["sdf"].attrs["padding"])
    centre, scale = np.asarray(s["centre"][row]), float(s["scale"][row])
    gv, gf = mesh_row(s, "mesh", row)
    gv = gv - centre
    radius = float(np.linalg.norm(gv, axis=1).max()) * 1.05
    gt_img = caption(render_mesh(gv, gf, (0.55, 0.62, 0.75), radius), f"GT {s['shape_id'][row]}")
    rec = sdf_prior.codes_to_sdf(model, codes[None])[0]
    try:
        rv, rf = sdf_prior.grid_to_mesh(rec, [scale] * 3, padding)
        rec_img = render_mesh(rv, rf, (0.85, 0.6, 0.4), radius)
    except ValueError:
        rec_img = np.full_like(gt_img, 255)
    iou, ch = float(g["iou"][row]), float(g["chamfer_cm"][row])
    rec_img = caption(rec_img, f"decoded: IoU {iou:.3f}, Chamfer {ch:.2f} cm")
    code_img = code_grid_image(codes, model.cfg.n_codes)
    save_png(Path(png_path), side_by_side([gt_img, rec_img, code_img], height=gt_img.shape[0]))
