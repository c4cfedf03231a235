"""Stage `mesh`: marching cubes of every decoded SDF, placed in the camera frame through its box.

For each frame and sample of decode's artifact, the SDF grid (normalised units, the cube of
side max(box dims) x padding around the box centre, axis-aligned in the box frame) is meshed at
``level`` (sdf_prior.grid_to_mesh: metres in the box frame) and placed with the box decode
used: ``v_cam = R @ v_box + centre``. With ``clip_to_box`` (default) each grid is first
intersected with its box, max(sdf, box SDF): the object lies inside its box by definition, and
in the cube of side max(dims) x padding a thin object's box leaves most of the cube outside,
where a decoded grid may still put matter. A sample whose grid never crosses the level has no
surface: it is recorded as failed (``ok`` False, the reason in ``error``), never a crash.
``selected`` names, per frame, the sample score scores (-1: none has a surface): with
``select=consensus`` (default) the sample with a surface that agrees most with the others
(mean occupancy IoU of the clipped grids, sdf_prior.consensus_ranking: the minimum-Bayes-risk
choice; ``fill_weight`` > 0 adds that weight x log(1 + occupied voxels), leaning to the fuller
of agreeing samples), with ``select=likely`` the most likely one with a surface.

Baseline "category mean shape": the mean of the normalised SDF grids of the TRAIN shapes of
the box's category (sdf stage; GT category with box_mode=gt, detect's with predicted), meshed
the same way (clipped to the box too) and placed in the same box.

box_mode, split and the boxes come from the decode artifact (copied to this one's attrs and
arrays), so score sees what decode did.

Store (data.zarr), N frames, S samples; ragged meshes as concatenated vertices/faces with
offsets (docs/CONVENTIONS.md), camera frame, metres:

    object/vertices (V, 3) float32, object/faces (F, 3) int32    rows n * S + s
    object/vertex_offsets, object/face_offsets (N S + 1,) int64
    object/ok (N, S) bool, object/error (N S,) str, object/log_prob (N, S) float64
    selected (N,) int16
    category_mean/vertices, category_mean/faces, category_mean/vertex_offsets,
    category_mean/face_offsets (N + 1,), category_mean/ok (N,) bool, category_mean/error (N,) str
    box/center (N, 3), box/dims (N, 3), box/R (N, 3, 3) float32, category (N,) int16   (decode's)
    attrs: split, box_mode, samples, level, select, fill_weight, padding

`hoi export mesh DIR --format ply|obj` writes per frame the object mesh (the selected sample,
and every other sample with a surface) and the human mesh the reconstruction goes with (GT
body with box_mode=gt, human's aligned body with predicted), camera frame, metres.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

from hoi_pipeline.engine.errors import ConfigError, MissingInputError, PipelineError
from hoi_pipeline.engine.params import param

VERSION = 3  # 2: the box SDF of clip_to_box truncated at the grid's tau; 3: box/dims and box/R carry decode's frames (box, box->camera)
FORMATS = ("ply", "obj")
SELECTIONS = ("consensus", "likely")
TRAIN_SPLIT = 0


@dataclass(frozen=True)
class Params:
    split: str = "test"
    level: float = param(0.0, help="iso-level of the marching cubes, normalised units (0 = the surface)")
    clip_to_box: bool = param(True, help="intersect every grid with its box before meshing (the object lies in its box)")
    select: str = param("consensus", help="the sample scored: consensus (agrees most with the others) | likely")
    fill_weight: float = param(0.0, minimum=0.0,
                               help="consensus: + this x log(1 + occupied voxels) per sample (favours fuller shapes)")
    chunk_size: int = param(16, hashed=False, minimum=1, help="grids per task")


def check(p: Params) -> None:
    """Param values a run would refuse, before any stage runs (Runner._check_params)."""
    from hoi_pipeline.data.schema import SPLITS

    if p.split not in SPLITS:
        raise ConfigError(f"mesh.split: '{p.split}' is not one of {', '.join(SPLITS)}")
    if p.select not in SELECTIONS:
        raise ConfigError(f"mesh.select: '{p.select}' is not one of {', '.join(SELECTIONS)}")


def mesh_one(item: dict, padding: float, level: float, clip_to_box: bool = True, tau: float = 0.1) -> dict:
    """Marching cubes of one normalised grid placed through a box (runs on a worker); with
    ``clip_to_box`` the grid is first intersected with the box (sdf_prior.clip_to_box; ``tau``
    the grid's truncation).

    item: sdf (R, R, R) float, centre (3,), dims (3,), R (3, 3), label (str, for messages).

    Returns {"vertices" (V, 3) float32 camera frame, "faces" (F, 3) int32, "ok", "error"}; a
    grid without surface (or with NaN) gives ok False, empty arrays and the reason.
    """
    import numpy as np

    from hoi_pipeline.shape_prior import sdf_prior
    from hoi_pipeline.geometry.meshing import NoSurfaceError

    empty = {"vertices": np.zeros((0, 3), np.float32), "faces": np.zeros((0, 3), np.int32), "ok": False}
    sdf = np.asarray(item["sdf"], np.float32)
    if clip_to_box:
        sdf = sdf_prior.clip_to_box(sdf, item["dims"], padding, tau)
    try:
        v, f = sdf_prior.grid_to_mesh(sdf, item["dims"], padding, level)
    except NoSurfaceError as e:
        return {**empty, "error": f"{item['label']}: no surface at level {level}: {e}"}
    if len(f) == 0:
        return {**empty, "error": f"{item['label']}: marching cubes gave no triangles at level {level}"}
    R, c = np.asarray(item["R"], np.float64), np.asarray(item["centre"], np.float64)
    v = v @ R.T + c
    return {"vertices": v.astype(np.float32), "faces": f.astype(np.int32), "ok": True, "error": ""}


def category_mean_grids(sdf_group, categories) -> tuple[dict, dict]:
    """{category: mean normalised grid (R, R, R) float32 of its train shapes} and
    {category: reason} for the categories without one."""
    import numpy as np

    split = np.asarray(sdf_group["split"][:])
    cat = np.asarray(sdf_group["category"][:])
    ok = np.asarray(sdf_group["ok"][:])
    grids, missing = {}, {}
    for c in sorted(set(int(x) for x in categories)):
        rows = np.flatnonzero(ok & (split == TRAIN_SPLIT) & (cat == c))
        if len(rows) == 0:
            missing[c] = f"no train shape of category {c} has an SDF grid"
            continue
        acc = np.zeros(sdf_group["sdf"].shape[1:], np.float64)
        for i in rows:
            acc += np.asarray(sdf_group["sdf"][int(i)], np.float64)
        grids[c] = (acc / len(rows)).astype(np.float32)
    return grids, missing



def _write_ragged(ctx, prefix: str, results: list[dict]) -> None:
    import numpy as np

    nv = np.array([len(r["vertices"]) for r in results], np.int64)
    nf = np.array([len(r["faces"]) for r in results], np.int64)
    voff = np.concatenate([[0], np.cumsum(nv)]).astype(np.int64)
    foff = np.concatenate([[0], np.cumsum(nf)]).astype(np.int64)
    verts = np.concatenate([r["vertices"] for r in results]) if results else np.zeros((0, 3), np.float32)
    faces = np.concatenate([r["faces"] for r in results]) if results else np.zeros((0, 3), np.int32)
    ctx.array(f"{prefix}/vertices", verts.shape, "float32", chunks=(max(1, min(len(verts), 1 << 18)), 3),
              attrs={"units": "m", "frame": "camera"})[:] = verts
    ctx.array(f"{prefix}/faces", faces.shape, "int32", chunks=(max(1, min(len(faces), 1 << 18)), 3),
              attrs={"doc": "vertex indices within the row"})[:] = faces
    ctx.array(f"{prefix}/vertex_offsets", voff.shape, "int64")[:] = voff
    ctx.array(f"{prefix}/face_offsets", foff.shape, "int64")[:] = foff


def run(ctx, p: Params) -> dict:
    import time

    import numpy as np

    from hoi_pipeline.data.categories import CATEGORY_NAMES

    from hoi_pipeline.shape_prior import sdf_prior

    check(p)
    d = ctx.input("decode")
    attrs = dict(d.attrs)
    if attrs.get("split") != p.split:
        raise ConfigError(f"mesh.split is '{p.split}' but decode ran on split '{attrs.get('split')}': set "
                          f"decode.split={p.split} (or use --split {p.split})")
    n, S = d["log_prob"].shape
    padding = float(attrs["padding"])
    centre, dims, R = (np.asarray(d[f"box/{f}"][:], np.float64) for f in ("center", "dims", "R"))
    category = np.asarray(d["category"][:])
    log_prob = np.asarray(d["log_prob"][:])
    sdf = d["sdf"]

    t0 = time.perf_counter()
    tau = float(d["sdf"].attrs["tau"])
    fn = functools.partial(mesh_one, padding=padding, level=p.level, clip_to_box=p.clip_to_box, tau=tau)
    items = [{"sdf": np.asarray(sdf[i, s]), "centre": centre[i], "dims": dims[i], "R": R[i],
              "label": f"frame {i} sample {s}"} for i in range(n) for s in range(S)]
    results = ctx.map(fn, items, chunk_size=p.chunk_size, desc=f"mesh {p.split}")
    seconds = time.perf_counter() - t0
    ok = np.array([r["ok"] for r in results], bool).reshape(n, S)
    errors = [r["error"] for r in results]
    selected = np.full(n, -1, np.int16)
    for i in range(n):
        ranking = np.arange(S)  # decode sorted the samples by log-probability
        if p.select == "consensus":
            grids = np.stack([items[i * S + s]["sdf"] for s in range(S)]).astype(np.float32)
            if p.clip_to_box:
                grids = sdf_prior.clip_to_box(grids, dims[i], padding, tau)
            ranking = sdf_prior.consensus_ranking(grids, p.level, p.fill_weight)
        usable = [int(s) for s in ranking if ok[i, s]]
        selected[i] = usable[0] if usable else -1

    sdf_group = ctx.input("sdf")
    grids, missing = category_mean_grids(sdf_group, category)
    sdf_padding = float(sdf_group["sdf"].attrs["padding"])
    base_items, base_results = [], [None] * n
    for i in range(n):
        c = int(category[i])
        if c in grids:
            base_items.append((i, {"sdf": grids[c], "centre": centre[i], "dims": dims[i], "R": R[i],
                                   "label": f"frame {i} category mean ({CATEGORY_NAMES[c]})"}))
        else:
            base_results[i] = {"vertices": np.zeros((0, 3), np.float32), "faces": np.zeros((0, 3), np.int32),
                               "ok": False, "error": f"frame {i}: {missing[c]}"}
    fn_base = functools.partial(mesh_one, padding=sdf_padding, level=p.level, clip_to_box=p.clip_to_box,
                                tau=float(sdf_group["sdf"].attrs["tau"]))
    for (i, _), r in zip(base_items, ctx.map(fn_base, [it for _, it in base_items], chunk_size=p.chunk_size,
                                             desc="category mean")):
        base_results[i] = r

    out = ctx.output()
    out.attrs.update({"split": p.split, "box_mode": attrs["box_mode"], "samples": S, "level": p.level,
                      "select": p.select, "fill_weight": p.fill_weight,
                      "clip_to_box": p.clip_to_box,
                      "padding": padding, "strategy": attrs.get("strategy"), "decode_resolution": attrs.get("resolution")})
    _write_ragged(ctx, "object", results)
    ctx.array("object/ok", (n, S), "bool")[:] = ok
    ctx.array("object/error", (n * S,), str)[:] = np.array(errors if errors else [], dtype=str)
    ctx.array("object/log_prob", (n, S), "float64", attrs={"units": "nats", "doc": "decode's, sorted"})[:] = log_prob
    doc = {"consensus": "sample with a surface agreeing most with the others", "likely": "most likely sample with a surface"}
    ctx.array("selected", (n,), "int16", attrs={"doc": f"{doc[p.select]}; -1: none"})[:] = selected
    _write_ragged(ctx, "category_mean", base_results)
    ctx.array("category_mean/ok", (n,), "bool")[:] = np.array([r["ok"] for r in base_results], bool)
    ctx.array("category_mean/error", (n,), str)[:] = np.array([r["error"] for r in base_results], dtype=str)
    for f, a in (("center", centre), ("dims", dims), ("R", R)):  # decode's units and frames
        ctx.array(f"box/{f}", a.shape, "float32", attrs={"units": d[f"box/{f}"].attrs["units"],
                                                         "frame": d[f"box/{f}"].attrs["frame"],
                                                         "doc": "decode's box"})[:] = a
    ctx.array("category", (n,), "int16", attrs={"doc": "category of the box (decode's)"})[:] = category

    failed = [e for e in errors if e]
    for e in failed[:5]:
        ctx.log(f"failed: {e}")
    nv = np.diff(np.asarray(out["object/vertex_offsets"][:]))
    return {"split": p.split, "box_mode": attrs["box_mode"], "n": int(n), "samples": int(S),
            "samples_failed": len(failed), "frames_without_surface": int((selected < 0).sum()),
            "category_mean_failed": int(sum(not r["ok"] for r in base_results)),
            "vertices_mean": float(nv[ok.reshape(-1)].mean()) if ok.any() else None,
            "seconds": round(seconds, 3), "errors": failed[:20]}


# ------------------------------------------------------------------------------ export / inspect


def _upstream(folder: Path, stage: str, key: str) -> Path:
    path = Path(folder).parent.parent / stage / key[:16]
    if not (path / "data.zarr").exists():
        raise MissingInputError(f"mesh: the {stage} artifact {key[:16]} this mesh was made from is gone ({path}); "
                                f"rerun `hoi run mesh` with the same settings")
    return path


def _manifest(folder: Path) -> dict:
    return json.loads((Path(folder) / "manifest.json").read_text())


def human_meshes(folder: Path):
    """(vertices (N, V, 3) array-like, faces (F, 3)) of the bodies the reconstruction goes with:
    the dataset's GT bodies (its body/faces) with box_mode=gt, human's aligned bodies (its faces)
    with predicted."""
    import numpy as np
    import zarr

    folder = Path(folder)
    g = zarr.open_group(str(folder / "data.zarr"), mode="r")
    m = _manifest(folder)
    dataset = zarr.open_group(str(_upstream(folder, "dataset", m["inputs"]["dataset"]["key"]) / "data.zarr"), mode="r")
    split = g.attrs["split"]
    if g.attrs["box_mode"] == "gt":
        return dataset[split]["human_vertices"], np.asarray(dataset["body/faces"][:])
    dm = _manifest(_upstream(folder, "decode", m["inputs"]["decode"]["key"]))
    human = zarr.open_group(str(_upstream(folder, "human", dm["inputs"]["human"]["key"]) / "data.zarr"), mode="r")
    return human["vertices"], np.asarray(human["faces"][:])


def row_meshes(g, prefix: str, rows: range) -> list[tuple]:
    """[(vertices (V, 3) float64, faces (F, 3) int64)] of the contiguous ``rows`` of a ragged
    mesh table, read with one slice per array (a zarr read per row costs milliseconds)."""
    import numpy as np

    a, b = rows.start, rows.stop
    voff = np.asarray(g[f"{prefix}/vertex_offsets"][a:b + 1], np.int64)
    foff = np.asarray(g[f"{prefix}/face_offsets"][a:b + 1], np.int64)
    vertices = np.asarray(g[f"{prefix}/vertices"][voff[0]:voff[-1]], np.float64)
    faces = np.asarray(g[f"{prefix}/faces"][foff[0]:foff[-1]], np.int64)
    return [(vertices[voff[k] - voff[0]:voff[k + 1] - voff[0]], faces[foff[k] - foff[0]:foff[k + 1] - foff[0]])
            for k in range(b - a)]


def row_mesh(g, prefix: str, row: int):
    """(vertices (V, 3) float64, faces (F, 3) int64) of row ``row`` of a ragged mesh table."""
    return row_meshes(g, prefix, range(row, row + 1))[0]


def export(folder: Path, fmt: str, dest: Path, params: Params) -> int:
    """Write per frame ``DEST/frame_NNNN/object.<fmt>`` (the selected sample), ``object_sS.<fmt>``
    (every other sample with a surface) and ``human.<fmt>``; camera frame, metres. Frames
    without any surface get no object file (a ``failed.txt`` says why). Returns files written."""
    import numpy as np
    import trimesh
    import zarr

    from hoi_pipeline.engine.files import atomic_path

    if fmt not in FORMATS:
        raise PipelineError(f"mesh exports {', '.join(FORMATS)}, not '{fmt}'")
    g = zarr.open_group(str(Path(folder) / "data.zarr"), mode="r")
    n, S = g["object/ok"].shape
    ok, selected = np.asarray(g["object/ok"][:]), np.asarray(g["selected"][:])
    bodies, body_faces = human_meshes(folder)
    count = 0
    for i in range(n):
        out = Path(dest) / f"frame_{i:04d}"
        out.mkdir(parents=True, exist_ok=True)
        samples = row_meshes(g, "object", range(i * S, (i + 1) * S))
        for s in range(S):
            if not ok[i, s]:
                continue
            v, f = samples[s]
            name = "object" if s == selected[i] else f"object_s{s}"
            with atomic_path(out / f"{name}.{fmt}") as tmp:
                trimesh.Trimesh(v, f, process=False).export(tmp, file_type=fmt)
            count += 1
        if selected[i] < 0:
            with atomic_path(out / "failed.txt") as tmp:
                tmp.write_text("\n".join(str(g["object/error"][i * S + s]) for s in range(S)) + "\n")
            count += 1
        with atomic_path(out / f"human.{fmt}") as tmp:
            trimesh.Trimesh(np.asarray(bodies[i], np.float64), body_faces, process=False).export(tmp, file_type=fmt)
        count += 1
    return count


def inspect_png(folder: Path, sample: int, png: Path, params: Params, split: str | None = None) -> None:
    """The frame's image with the selected object mesh (blue) and the body (green) rendered over
    it in the image's own camera."""
    import numpy as np
    import zarr

    from hoi_pipeline.viz import drawing
    from hoi_pipeline.data.render import OBJECT, Light, Material, SceneMesh, render

    folder = Path(folder)
    g = zarr.open_group(str(folder / "data.zarr"), mode="r")
    n, S = g["object/ok"].shape
    if not 0 <= sample < n:
        raise ConfigError(f"--sample {sample}: mesh ran on split '{g.attrs['split']}', which has {n} frames")
    m = _manifest(folder)
    ds = zarr.open_group(str(_upstream(folder, "dataset", m["inputs"]["dataset"]["key"]) / "data.zarr"),
                         mode="r")[g.attrs["split"]]
    image, K = np.asarray(ds["image"][sample]), np.asarray(ds["K"][sample], np.float64)
    bodies, body_faces = human_meshes(folder)
    meshes = [SceneMesh(np.asarray(bodies[sample], np.float64), body_faces, 1, Material(colour=(0.3, 0.8, 0.35)))]
    sel = int(g["selected"][sample])
    if sel >= 0:
        v, f = row_mesh(g, "object", sample * S + sel)
        meshes.append(SceneMesh(v, f, OBJECT, Material(colour=(0.2, 0.35, 0.95))))
    H, W = image.shape[:2]
    r = render(meshes, K, np.eye(3), np.zeros(3), np.random.default_rng(0), size=(W, H),
               light=Light(direction=(0.3, -0.8, -0.5)), shadows=False)
    hit = r.instance > 0
    pic = image.copy()
    pic[hit] = (0.35 * image[hit] + 0.65 * r.image[hit]).astype(np.uint8)
    title = f"{g.attrs['box_mode']} box, sample {sel}" if sel >= 0 else "no surface"
    drawing.save_png(Path(png), drawing.label(pic, title))
