"""Stage `encode`: every shape's k^3 codebook indices, and how well they reconstruct it.

Encodes each shape's SDF grid with the trained PVQ-VAE, decodes the codes again and measures
the reconstruction (hoi_pipeline/shape_prior/sdf_prior.py): IoU of the occupancies sdf <= 0 on the grid,
and the two-way Chamfer distance at real scale, in cm, between the marching-cubes mesh of the
decoded grid (placed back with the shape's centre and scale) and the true mesh, each direction
the mean exact distance of chamfer_samples area-uniform samples to the other surface.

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

VERSION = 1
SPLIT_NAMES = {i: name for name, i in SHAPE_SPLITS.items()}
BLOCK = 128  # shapes decoded per block in this process; their metrics then run on the workers


@dataclass(frozen=True)
class Params:
    chamfer_samples: int = param(10000, minimum=1, help="area-uniform samples per surface for Chamfer")
    seed: int = param(0, minimum=0, help="seeds the Chamfer samples")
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



def run(ctx, p: Params) -> dict:
    import numpy as np
    import torch

    from hoi_pipeline import checkpoints
    from hoi_pipeline.shape_prior import sdf_prior

    if p.threads:
        torch.set_num_threads(p.threads)
    g = ctx.input("sdf")
    device = checkpoints.pick_device(p.device)
    model, ckpt = load_pvqvae(ctx.input_dir("train_pvqvae"), device)
    attrs = dict(g["sdf"].attrs)
    r, padding, tau = int(attrs["resolution"]), float(attrs["padding"]), float(attrs["tau"])
    cfg = model.cfg
    if cfg.resolution != r or abs(cfg.tau - tau) > 1e-9:
        raise MissingInputError(f"encode: the PVQ-VAE is for R={cfg.resolution}, tau={cfg.tau}; "
                                f"the sdf grids have R={r}, tau={tau}")
    k = cfg.cells
    ok = np.asarray(g["ok"][:])
    split = np.asarray(g["split"][:])
    category = np.asarray(g["category"][:])
    ids = np.array([str(x) for x in np.asarray(g["shape_id"][:]).tolist()])
    centre, scale = np.asarray(g["centre"][:]), np.asarray(g["scale"][:])
    verts, faces = np.asarray(g["mesh/vertices"][:]), np.asarray(g["mesh/faces"][:])
    voff, foff = np.asarray(g["mesh/vertex_offsets"][:]), np.asarray(g["mesh/face_offsets"][:])
    n = len(ok)

    codes = ctx.array("codes", (n, k, k, k), "int16", chunks=(min(max(n, 1), 256), k, k, k), fill_value=-1,
                      attrs={"units": "codebook index", "codebook_size": cfg.n_codes, "cells": k,
                             "order": "[i, j, k] <-> cell (x, y, z)", "missing": -1})
    iou = ctx.array("iou", (n,), "float32", fill_value=float("nan"), attrs={"units": "1"})
    chamfer = ctx.array("chamfer_cm", (n,), "float32", fill_value=float("nan"),
                        attrs={"units": "cm", "doc": "pred->GT + GT->pred mean exact surface distance"})
    error = ctx.array("error", (n,), str)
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

    all_codes, all_iou, all_ch = np.asarray(codes[:]), np.asarray(iou[:]), np.asarray(chamfer[:])
    stats = {name: _stats(all_codes, all_iou, all_ch, ok, split == s, cfg.n_codes)
             for s, name in SPLIT_NAMES.items() if (split == s).any()}
    summary = dict(stats.get("test") or _stats(all_codes, all_iou, all_ch, ok, np.zeros(n, bool), cfg.n_codes))
    test = split == 2
    from hoi_pipeline.data.categories import CATEGORIES

    summary["by_category"] = {
        (CATEGORIES[c].name if 0 <= c < len(CATEGORIES) else str(c)):
            {"n": int((test & (category == c)).sum()),
             "iou_mean": _nanmean(all_iou[test & (category == c)]),
             "chamfer_cm_mean": _nanmean(all_ch[test & (category == c)])}
        for c in np.unique(category[test]).tolist()}
    summary["split"] = "test"
    summary["splits"] = stats
    summary["device"] = device
    return summary


def _nanmean(a):
    import numpy as np

    a = np.asarray(a, np.float64)
    return float(np.nanmean(a)) if np.isfinite(a).any() else None


def _stats(codes, iou, ch, ok, sel, n_codes: int) -> dict:
    import numpy as np

    from hoi_pipeline.shape_prior.sdf_prior import codebook_stats

    good = sel & ok
    st = codebook_stats(codes[good], n_codes) if good.any() else \
        {"codes_used": 0, "codebook_size": n_codes, "usage": 0.0, "perplexity": None}
    i, c = iou[good].astype(np.float64), ch[good].astype(np.float64)
    return {"n": int(sel.sum()), "n_failed": int((sel & ~ok).sum()),
            "iou_mean": _nanmean(i), "iou_median": float(np.nanmedian(i)) if np.isfinite(i).any() else None,
            "chamfer_cm_mean": _nanmean(c),
            "chamfer_cm_median": float(np.nanmedian(c)) if np.isfinite(c).any() else None,
            "n_no_surface": int(np.isnan(c).sum()), **st}


# ------------------------------------------------------------------------------ inspect


def _look_at(eye, target):
    """OpenCV world->camera rotation looking from eye at target, world Z up."""
    import numpy as np

    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ np.asarray(eye, float)


def render_mesh(vertices, faces, colour, radius: float, size: int = 256):
    """A 3/4 front view (from -Y, above) of a mesh centred on the origin, white background."""
    import numpy as np

    from hoi_pipeline.data.render import OBJECT, Light, Material, SceneMesh, render

    fov = np.deg2rad(40.0)
    f = size / 2 / np.tan(fov / 2)
    K = np.array([[f, 0, (size - 1) / 2], [0, f, (size - 1) / 2], [0, 0, 1]])
    d = np.array([0.55, -1.0, 0.6])
    eye = d / np.linalg.norm(d) * radius / np.sin(fov / 2) * 1.05
    R, t = _look_at(eye, np.zeros(3))
    mesh = SceneMesh(vertices, faces, OBJECT, Material(colour=colour))
    out = render([mesh], K, R, t, np.random.default_rng(0), size=(size, size),
                 light=Light(direction=(0.4, -0.6, 0.9), intensity=0.7, ambient=0.35), shadows=False)
    img = out.image.copy()
    img[out.instance == 0] = 255
    return img


def code_grid_image(codes, n_codes: int, cell: int = 12):
    """(k, k, k) codes -> an image of the k z-slices (x across, y up), colour = code index."""
    import cv2
    import numpy as np

    k = codes.shape[0]
    hue = (np.arange(n_codes) * 0.618033988749895 % 1.0 * 179).astype(np.uint8)
    hsv = np.stack([hue, np.full(n_codes, 200, np.uint8), np.full(n_codes, 230, np.uint8)], -1)
    palette = cv2.cvtColor(hsv[None], cv2.COLOR_HSV2RGB)[0]
    cols = 4
    rows = -(-k // cols)
    pad = 6
    side = k * cell
    img = np.full((rows * (side + pad + 14) + pad, cols * (side + pad) + pad, 3), 255, np.uint8)
    for zi in range(k):
        sl = palette[np.clip(codes[:, :, zi], 0, n_codes - 1)]  # (x, y, 3)
        sl = np.transpose(sl, (1, 0, 2))[::-1]  # rows = y (up), columns = x
        sl = np.repeat(np.repeat(sl, cell, 0), cell, 1)
        r, c = divmod(zi, cols)
        y0, x0 = pad + r * (side + pad + 14) + 14, pad + c * (side + pad)
        img[y0:y0 + side, x0:x0 + side] = sl
        cv2.putText(img, f"z{zi}", (x0, y0 - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def _label(img, text: str):
    import cv2

    img = img.copy()
    cv2.putText(img, text, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def inspect_png(folder: Path, sample: int, png_path: Path, params: Params, split: str | None = None) -> None:
    """GT mesh | reconstructed mesh | code grid of shape ``sample`` (a row of the shapes table,
    or with ``split`` the sample-th shape of that split)."""
    import json

    import numpy as np
    import zarr

    from hoi_pipeline.shape_prior import sdf_prior
    from hoi_pipeline.engine.store import ArtifactStore
    from hoi_pipeline.viz.drawing import save_png, side_by_side
    from stages.sdf import shape_row

    folder = Path(folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    store = ArtifactStore(folder.parent.parent)
    sdf_dir = store.artifact_dir("sdf", manifest["inputs"]["sdf"]["key"])
    model_dir = store.artifact_dir("train_pvqvae", manifest["inputs"]["train_pvqvae"]["key"])
    g = zarr.open_group(str(folder / "data.zarr"), mode="r")
    s = zarr.open_group(str(sdf_dir / "data.zarr"), mode="r")
    row = shape_row(g["split"][:], sample, split, "encode")
    codes = np.asarray(g["codes"][row])
    if codes.min() < 0:
        raise PipelineError(f"encode: sample {row} has no codes: {g['error'][row]}")
    model, _ = load_pvqvae(model_dir, "cpu")
    padding = float(s["sdf"].attrs["padding"])
    voff, foff = np.asarray(s["mesh/vertex_offsets"][:]), np.asarray(s["mesh/face_offsets"][:])
    centre, scale = np.asarray(s["centre"][row]), float(s["scale"][row])
    gv = np.asarray(s["mesh/vertices"][voff[row]:voff[row + 1]], np.float64) - centre
    gf = np.asarray(s["mesh/faces"][foff[row]:foff[row + 1]])
    radius = float(np.linalg.norm(gv, axis=1).max()) * 1.05
    gt_img = _label(render_mesh(gv, gf, (0.55, 0.62, 0.75), radius), f"GT {s['shape_id'][row]}")
    rec = sdf_prior.codes_to_sdf(model, codes[None])[0]
    try:
        rv, rf = sdf_prior.grid_to_mesh(rec, [scale] * 3, padding)
        rec_img = render_mesh(rv, rf, (0.85, 0.6, 0.4), radius)
    except ValueError:
        rec_img = np.full_like(gt_img, 255)
    iou, ch = float(g["iou"][row]), float(g["chamfer_cm"][row])
    rec_img = _label(rec_img, f"decoded: IoU {iou:.3f}, Chamfer {ch:.2f} cm")
    code_img = code_grid_image(codes, model.cfg.n_codes)
    save_png(Path(png_path), side_by_side([gt_img, rec_img, code_img], height=gt_img.shape[0]))
