"""Stage `sdf`: the truncated SDF grid of every shape of the corpus (dataset shapes + extra corpus).

Each shape is normalised into the unit cube of its axis-aligned bounding box (centre = AABB
centre, scale = largest AABB side; hoi_pipeline/shape_prior/sdf_prior.py), and its signed distance is
taken at the R^3 voxel centres of the cube of side ``padding`` around it: libigl's exact
distance with fast-winding-number signs (right on open meshes too), negative inside, clamped to
+-tau. A shape whose mesh is empty or degenerate gets ``ok = False``, the reason in ``error`` and
a NaN grid, and the stage carries on.

Store (data.zarr; S = number of shapes, rows in the dataset's shapes order):

    sdf (S, R, R, R) float16          normalised units (x scale = metres), [i, j, k] <-> (x, y, z),
                                      attrs: resolution, padding, tau, frame
    centre (S, 3) float64             m, the AABB centre in the object canonical frame
    scale (S,) float64                m per normalised unit (largest AABB side)
    box_dims (S, 3) float32           m, AABB side lengths
    ok (S,) bool                      the grid exists; error (S,) str: why not ('' if ok)
    has_surface (S,) bool             the grid crosses zero (False: thinner than the voxels)
    shape_id (S,) str, category (S,) int16, split (S,) int8     copied from the dataset
    mesh/vertices, mesh/faces, mesh/vertex_offsets, mesh/face_offsets
                                      the dataset's meshes, copied: the ground truth that encode
                                      measures real-scale Chamfer against

`hoi export sdf DIR --format autosdf|autosdf-h5` writes AutoSDF's data layout (see :func:`export`);
`hoi inspect sdf --sample I [--split S] --png FILE` draws shape I's central slices.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from hoi_pipeline.engine.errors import ConfigError, PipelineError
from hoi_pipeline.engine.params import param

VERSION = 1
FORMATS = ("autosdf", "autosdf-h5")  # `hoi export`: AutoSDF's data layout (export)
# The shapes table is all sdf reads of the dataset: other frames or cameras leave it (and the
# shape prior after it) fresh (hoi_pipeline/engine/runner.py).
INPUT_PARTS = {"dataset": ("shapes",)}


@dataclass(frozen=True)
class Params:
    resolution: int = param(32, help="voxels per axis R (a multiple of 8: k = 8 cells of R/8 voxels)")
    padding: float = param(1.1, help="grid side / largest AABB side (>= 1)")
    tau: float = param(0.1, help="truncation in normalised units (the unit cube of the AABB)")
    chunk_size: int = param(16, hashed=False, minimum=1, help="shapes per task")


def check(p: Params) -> None:
    if p.resolution < 8 or p.resolution % 8:
        raise ConfigError(f"sdf.resolution: {p.resolution} is not a positive multiple of 8")
    if p.padding < 1.0:
        raise ConfigError(f"sdf.padding: {p.padding} < 1 would cut the shapes")
    if not p.tau > 0:
        raise ConfigError(f"sdf.tau: {p.tau} must be > 0")


def compute_one(item: dict, resolution: int, padding: float, tau: float) -> dict:
    """One shape's grid (runs on a worker; ``item`` carries the mesh by value)."""
    import numpy as np

    from hoi_pipeline.geometry.sdf import MeshError
    from hoi_pipeline.shape_prior.sdf_prior import mesh_to_sdf_grid

    try:
        s = mesh_to_sdf_grid(item["vertices"], item["faces"], resolution, padding, tau)
        bad = int(np.count_nonzero(~np.isfinite(s.sdf)))
        if bad:  # downstream stages train on ok grids: never mark one with NaNs ok
            raise ValueError(f"{bad} non-finite SDF value(s)")
    except (MeshError, ValueError) as e:
        nan3 = np.full(3, np.nan)
        return {"sdf": np.full((resolution,) * 3, np.nan, np.float16), "centre": nan3, "scale": np.nan,
                "box_dims": nan3, "ok": False, "has_surface": False,
                "error": f"shape {item['index']} ({item['shape_id']}): {type(e).__name__}: {e}"}
    has_surface = bool(s.sdf.min() < 0 < s.sdf.max())
    return {"sdf": s.sdf.astype(np.float16), "centre": s.normalisation.centre, "scale": s.normalisation.scale,
            "box_dims": s.box_dims, "ok": True, "has_surface": has_surface, "error": ""}


def run(ctx, p: Params) -> dict:
    import time

    import numpy as np

    check(p)
    shapes = ctx.input("dataset")["shapes"]
    verts = np.asarray(shapes["vertices"][:])
    faces = np.asarray(shapes["faces"][:])
    voff = np.asarray(shapes["vertex_offsets"][:])
    foff = np.asarray(shapes["face_offsets"][:])
    ids = np.array([str(x) for x in np.asarray(shapes["shape_id"][:]).tolist()])
    n = len(voff) - 1
    items = [{"index": i, "shape_id": str(ids[i]), "vertices": verts[voff[i]:voff[i + 1]],
              "faces": faces[foff[i]:foff[i + 1]]} for i in range(n)]
    r = p.resolution
    frame = "shape normalised: (p_canonical - centre) / scale; voxel centres of the cube [-padding/2, padding/2]^3"
    sdf = ctx.array("sdf", (n, r, r, r), "float16", chunks=(1, r, r, r),
                    attrs={"units": "normalised (x scale = m)", "frame": frame, "resolution": r,
                           "padding": p.padding, "tau": p.tau, "sign": "negative inside (fast winding number)"})
    centre = ctx.array("centre", (n, 3), "float64", attrs={"units": "m", "frame": "object canonical"})
    scale = ctx.array("scale", (n,), "float64", attrs={"units": "m per normalised unit"})
    dims = ctx.array("box_dims", (n, 3), "float32", attrs={"units": "m", "frame": "object canonical"})
    ok = ctx.array("ok", (n,), "bool")
    has_surface = ctx.array("has_surface", (n,), "bool")
    error = ctx.array("error", (n,), str)

    def write(start: int, results: list) -> None:
        stop = start + len(results)
        sdf[start:stop] = np.stack([res["sdf"] for res in results])
        centre[start:stop] = np.stack([res["centre"] for res in results])
        scale[start:stop] = np.array([res["scale"] for res in results])
        dims[start:stop] = np.stack([res["box_dims"] for res in results])
        ok[start:stop] = np.array([res["ok"] for res in results])
        has_surface[start:stop] = np.array([res["has_surface"] for res in results])
        error[start:stop] = np.array([res["error"] for res in results])

    t0 = time.perf_counter()
    fn = functools.partial(compute_one, resolution=r, padding=p.padding, tau=p.tau)
    ctx.map(fn, items, chunk_size=p.chunk_size, write=write, desc="sdf")
    seconds = time.perf_counter() - t0

    # Pass-through of what downstream stages need without reading the dataset.
    ctx.array("shape_id", (n,), str)[:] = ids
    ctx.array("category", (n,), "int16")[:] = np.asarray(shapes["category"][:])
    ctx.array("split", (n,), "int8", attrs={"values": "0 train, 1 val, 2 test, 3 extra (training only)"})[:] = \
        np.asarray(shapes["split"][:])
    ctx.array("mesh/vertices", verts.shape, "float32", attrs={"units": "m", "frame": "object canonical"})[:] = verts
    ctx.array("mesh/faces", faces.shape, "int32")[:] = faces
    ctx.array("mesh/vertex_offsets", voff.shape, "int64")[:] = voff
    ctx.array("mesh/face_offsets", foff.shape, "int64")[:] = foff

    oks = np.asarray(ok[:])
    errors = [e for e in [str(x) for x in np.asarray(error[:]).tolist()] if e]
    for e in errors[:10]:
        ctx.log(f"skipped {e}")
    return {"shapes": n, "ok": int(oks.sum()), "failed": int(n - oks.sum()),
            "no_surface": int((oks & ~np.asarray(has_surface[:])).sum()), "resolution": r, "tau": p.tau,
            "padding": p.padding, "seconds_per_shape": seconds / max(1, n), "errors": errors[:20]}


def export(folder: Path, fmt: str, dest: Path, params: Params) -> int:
    """Write the shapes in AutoSDF's data layout (hoi_pipeline/shape_prior/autosdf.py), so that its
    loader reads them with ``dataroot = DEST``: ``DEST/ShapeNet/info.json``,
    ``filelists/<category>_<phase>.lst`` (train, val, test; extra corpus shapes as train) and
    ``SDF_v1_64/<category>/<shape_id with '/' -> '_'>/ori_sample_grid.h5`` per shape with a grid.
    Returns the number of files written.

    - ``autosdf``: AutoSDF's own grids: 64^3, its unit-sphere normalisation (centroid and radius
      of 16,384 surface samples, seeded per shape row), sampled at linspace(-1, 1, 64) per axis
      from the dataset's meshes, in unit-sphere units, untruncated (its loader clamps at 0.2);
      what its released models expect.
    - ``autosdf-h5``: this artifact's grids as they are: R^3 (the folder name still says 64, which
      AutoSDF's loader assumes), our unit cube of the AABB (``norm_params`` = AABB centre and
      largest side), voxel centres of the padded cube, truncated at tau.

    Both store ``pc_sdf_sample`` flattened [z, y, x] (x fastest), negative inside, with
    ``norm_params`` (centre x, y, z, scale; metres: p_normalised = (p - centre) / scale) and
    ``sdf_params`` (first and last sample per axis, normalised units); file attributes add tau,
    padding, resolution, shape_id.
    """
    import numpy as np
    import zarr

    from hoi_pipeline.data.categories import CATEGORIES
    from hoi_pipeline.data.schema import SHAPE_SPLITS
    from hoi_pipeline.data.tables import mesh_row
    from hoi_pipeline.engine.files import atomic_path
    from hoi_pipeline.shape_prior import autosdf

    if fmt not in FORMATS:
        raise PipelineError(f"sdf exports {', '.join(FORMATS)}, not '{fmt}'")
    g = zarr.open_group(str(Path(folder) / "data.zarr"), mode="r")
    attrs = dict(g["sdf"].attrs)
    r, padding, tau = int(attrs["resolution"]), float(attrs["padding"]), float(attrs["tau"])
    ids = [str(x) for x in np.asarray(g["shape_id"][:]).tolist()]
    cats, splits = np.asarray(g["category"][:]), np.asarray(g["split"][:])
    phases = {v: ("train" if k == "extra" else k) for k, v in SHAPE_SPLITS.items()}
    root = Path(dest) / "ShapeNet"
    entries = []
    for i in np.flatnonzero(np.asarray(g["ok"][:])):
        cat = CATEGORIES[cats[i]].name if 0 <= cats[i] < len(CATEGORIES) else f"category{cats[i]}"
        model_id = ids[i].replace("/", "_")
        out = root / "SDF_v1_64" / cat / model_id / "ori_sample_grid.h5"
        out.parent.mkdir(parents=True, exist_ok=True)
        if fmt == "autosdf":
            vertices, faces = mesh_row(g, "mesh", int(i))
            centre, scale = autosdf.unit_sphere_normalisation(vertices, faces, np.random.default_rng([0, int(i)]))
            grid, first, last = autosdf.autosdf_grid(vertices, faces, centre, scale), -1.0, 1.0
            extra = {"resolution": autosdf.RESOLUTION, "normalisation": "AutoSDF's unit sphere: centroid and radius "
                     "of 16,384 surface samples", "tau": "none (AutoSDF's loader clamps at its trunc_thres)"}
        else:
            h = padding / r
            centre, scale = np.asarray(g["centre"][i]), float(g["scale"][i])
            grid, first, last = np.asarray(g["sdf"][i], np.float32), -padding / 2 + h / 2, padding / 2 - h / 2
            extra = {"resolution": r, "tau": tau, "padding": padding,
                     "normalisation": "AABB unit cube: centre = AABB centre, scale = largest side"}
        with atomic_path(out) as tmp:
            autosdf.write_grid_h5(tmp, grid, centre, scale, first, last, {"shape_id": ids[i], **extra})
        entries.append((cat, model_id, phases[int(splits[i])]))
    return len(entries) + len(autosdf.write_index(root, entries))


def inspect_png(folder: Path, sample: int, png_path: Path, params: Params, split: str | None = None) -> None:
    """The central x-y, x-z and y-z slices of shape ``sample``'s grid (a row of the shapes table,
    or with ``split`` the sample-th shape of that split), blue inside, red outside, the surface
    in black (drawing.sdf_slices)."""
    import numpy as np
    import zarr

    from hoi_pipeline.data.tables import shape_row
    from hoi_pipeline.viz import drawing

    g = zarr.open_group(str(Path(folder) / "data.zarr"), mode="r")
    row = shape_row(g["split"][:], sample, split, "sdf")
    if not bool(g["ok"][row]):
        raise PipelineError(f"sdf: sample {row} has no grid ({g['error'][row]})")
    tau = float(g["sdf"].attrs["tau"])
    picture = drawing.sdf_slices(np.asarray(g["sdf"][row], np.float32), tau)
    dims = np.asarray(g["box_dims"][row])
    surface = "" if bool(g["has_surface"][row]) else ", no surface (thinner than a voxel)"
    text = (f"{g['shape_id'][row]}: box {dims[0]:.2f} x {dims[1]:.2f} x {dims[2]:.2f} m, "
            f"{g['sdf'].shape[1]}^3, tau {tau:g}{surface}")
    drawing.save_png(Path(png_path), np.concatenate([drawing.label(np.full((18, picture.shape[1], 3), 255, np.uint8), text),
                                                 picture], axis=0))
