"""Shapes in AutoSDF's own data layout, so that its code (datasets/snet_dataset.py) trains or
tests on our shapes, and ours on what it made.

AutoSDF's loader reads, under its data root:

    ShapeNet/info.json                                   {"cats": {name: synset}, "all_cats": [name]}
    ShapeNet/filelists/<synset>_<phase>.lst              one model id per line
    ShapeNet/SDF_v1_64/<synset>/<model_id>/ori_sample_grid.h5

and of each h5 only ``pc_sdf_sample``, viewed as (1, 64, 64, 64) and indexed [z, y, x] (x
fastest), then clamped at its truncation (0.2). Its preprocessing (preprocess/process_one_mesh.py,
after DISN) normalises each mesh into the unit sphere: centre = the centroid of 16,384
area-uniform surface samples, scale = their largest distance from it; the signed distance is in
those units, negative inside. :func:`autosdf_grid` samples it at the R^3 points linspace(-1, 1, R)
per axis of that sphere's cube, which ``sdf_params`` records ([x, y, z] of the first and the last
sample), with ``norm_params`` = (centre, scale) in metres: p_normalised = (p - centre) / scale.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable

import numpy as np

RESOLUTION = 64
"""AutoSDF's loader hard-codes 64^3 grids."""

NORMALISATION_SAMPLES = 16384
"""Surface samples AutoSDF's preprocessing takes the centroid and radius of."""


def unit_sphere_normalisation(vertices, faces, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """AutoSDF's normalisation of a mesh: (centre (3,) float64, scale float), metres, such that
    (v - centre) / scale fits the unit sphere (its area-uniform samples touch it).

    Args:
        vertices: (V, 3) float, metres; faces: (F, 3) int.
        rng: draws the NORMALISATION_SAMPLES surface samples.
    """
    from hoi_pipeline.geometry.surface_sampling import sample_surface

    points = sample_surface(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), NORMALISATION_SAMPLES, rng)
    centre = points.mean(0)
    return centre, float(np.linalg.norm(points - centre, axis=1).max())


def autosdf_grid(vertices, faces, centre, scale: float, resolution: int = RESOLUTION) -> np.ndarray:
    """The signed distance of a mesh at linspace(-1, 1, R)^3 of its unit-sphere frame.

    Args:
        vertices: (V, 3) float, metres; faces: (F, 3) int; centre (3,) m and scale (m) from
            :func:`unit_sphere_normalisation`.

    Returns:
        (R, R, R) float32 indexed [i, j, k] <-> (x_i, y_j, z_k), in units of ``scale``,
        negative inside (not truncated: AutoSDF's loader clamps).
    """
    from hoi_pipeline.geometry.sdf import signed_distance

    axis = np.linspace(-1.0, 1.0, resolution)
    points = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    normalised = (np.asarray(vertices, np.float64) - np.asarray(centre, np.float64)) / scale
    return signed_distance(points, normalised, faces).reshape(resolution, resolution, resolution).astype(np.float32)


def write_grid_h5(path: Path, grid_xyz: np.ndarray, centre, scale: float, first: float, last: float,
                  attrs: dict) -> None:
    """One ``ori_sample_grid.h5`` as AutoSDF's preprocessing writes it.

    Args:
        grid_xyz: (R, R, R) float indexed [x, y, z]; stored flattened [z, y, x] (x fastest) as
            ``pc_sdf_sample`` (R^3, 1) float32.
        centre (3,), scale: ``norm_params`` (p_normalised = (p - centre) / scale), metres.
        first, last: the first and the last sample position per axis, normalised units
            (``sdf_params``).
        attrs: file attributes (what AutoSDF does not store: tau, shape id, ...).
    """
    import h5py

    kw = dict(compression="gzip", compression_opts=4)
    with h5py.File(path, "w") as f:
        f.create_dataset("pc_sdf_original", data=np.zeros((1, 3), np.float32), **kw)
        f.create_dataset("pc_sdf_sample", data=np.asarray(grid_xyz, np.float32).transpose(2, 1, 0).reshape(-1, 1), **kw)
        f.create_dataset("norm_params", data=np.array([*centre, scale], np.float32), **kw)
        f.create_dataset("sdf_params", data=np.array([first] * 3 + [last] * 3, np.float32), **kw)
        f.attrs.update({"pc_sdf_sample_order": "flattened [z, y, x] (x fastest)", "sign": "negative inside", **attrs})


def write_index(root: Path, entries: Iterable[tuple[str, str, str]]) -> list[Path]:
    """``info.json`` and ``filelists/<synset>_<phase>.lst`` under ``root`` (AutoSDF's
    ``<dataroot>/ShapeNet``) for (category name, model id, phase) entries; the category's name
    serves as its synset id. Returns the files written."""
    from hoi_pipeline.engine.files import atomic_path

    lists: dict[tuple[str, str], list[str]] = {}
    for cat, model_id, phase in entries:
        lists.setdefault((cat, phase), []).append(model_id)
    cats = sorted({cat for cat, _ in lists})
    written = [root / "info.json"]
    with atomic_path(written[0]) as tmp:
        tmp.write_text(json.dumps({"cats": {c: c for c in cats}, "all_cats": cats}, indent=1))
    (root / "filelists").mkdir(parents=True, exist_ok=True)
    for (cat, phase), ids in sorted(lists.items()):
        path = root / "filelists" / f"{cat}_{phase}.lst"
        with atomic_path(path) as tmp:
            tmp.write_text("".join(f"{i}\n" for i in ids))
        written.append(path)
    return written
