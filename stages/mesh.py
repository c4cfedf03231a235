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
from dataclasses import dataclass
from pathlib import Path

from hoi_pipeline.engine.errors import ConfigError, PipelineError
from hoi_pipeline.engine.params import param
from stages._common import upstream_artifact, upstream_group

VERSION = 3  # 2: the box SDF of clip_to_box truncated at the grid's tau; 3: box/dims and box/R carry decode's frames (box, box->camera)
FORMATS = ("ply", "obj", "glb")  # glb: one scene per frame (hoi_pipeline/viz/scene_glb.py)


@dataclass(frozen=True)
class Params:
    split: str = param("test", help="the split decode ran on (train | val | test): checked against decode's artifact")
    level: float = param(0.0, help="iso-level of the marching cubes, normalised units (0 = the surface)")
    clip_to_box: bool = param(True, help="intersect every grid with its box before meshing: the object lies in its "
                              "box by definition, and the cube of side max(dims) x padding around a thin object's box "
                              "leaves room where a decoded grid may still put matter")
    select: str = param("consensus", help="the sample scored: consensus (the sample with a surface agreeing most with "
                        "the others, the minimum-Bayes-risk pick) | likely (the most likely one with a surface)")
    fill_weight: float = param(0.0, minimum=0.0,
                               help="consensus: + this x log(1 + occupied voxels) per sample, favouring the fuller "
                               "of agreeing samples; the method profile's 0.5 was chosen on the val split for the "
                               "small profile's transformer, which leaves too many cells empty (docs/reconstruction.md)")
    chunk_size: int = param(16, hashed=False, minimum=1, help="grids per task")


def check(p: Params) -> None:
    """Param values a run would refuse, before any stage runs (Runner._check_params)."""
    from hoi_pipeline.data.schema import SPLITS
    from hoi_pipeline.reconstruction.object_meshes import SELECTIONS

    if p.split not in SPLITS:
        raise ConfigError(f"mesh.split: '{p.split}' is not one of {', '.join(SPLITS)}")
    if p.select not in SELECTIONS:
        raise ConfigError(f"mesh.select: '{p.select}' is not one of {', '.join(SELECTIONS)}")


def _write_meshes(ctx, prefix: str, results: list[dict]) -> None:
    """A ragged mesh table (data/tables.py) of ``results`` (mesh_one's), camera frame, metres."""
    from hoi_pipeline.data.tables import ragged_mesh_arrays

    a = ragged_mesh_arrays(results)
    verts, faces = a["vertices"], a["faces"]
    ctx.array(f"{prefix}/vertices", verts.shape, "float32", chunks=(max(1, min(len(verts), 1 << 18)), 3),
              attrs={"units": "m", "frame": "camera"})[:] = verts
    ctx.array(f"{prefix}/faces", faces.shape, "int32", chunks=(max(1, min(len(faces), 1 << 18)), 3),
              attrs={"doc": "vertex indices within the row"})[:] = faces
    ctx.array(f"{prefix}/vertex_offsets", a["vertex_offsets"].shape, "int64")[:] = a["vertex_offsets"]
    ctx.array(f"{prefix}/face_offsets", a["face_offsets"].shape, "int64")[:] = a["face_offsets"]


def _category_means(ctx, p: Params, boxes: dict, category) -> list[dict]:
    """mesh_one's result per frame for the category-mean baseline (sdf's train shapes), in each
    frame's box."""
    import numpy as np

    from hoi_pipeline.data.categories import CATEGORY_NAMES
    from hoi_pipeline.reconstruction.object_meshes import category_mean_grids, mesh_one

    sdf_group = ctx.input("sdf")
    grids, missing = category_mean_grids(sdf_group, category)
    base_items, base_results = [], [None] * len(category)
    for i, c in enumerate(int(c) for c in category):
        if c in grids:
            base_items.append((i, {"sdf": grids[c], **{k: boxes[k][i] for k in ("centre", "dims", "R")},
                                   "label": f"frame {i} category mean ({CATEGORY_NAMES[c]})"}))
        else:
            base_results[i] = {"vertices": np.zeros((0, 3), np.float32), "faces": np.zeros((0, 3), np.int32),
                               "ok": False, "error": f"frame {i}: {missing[c]}"}
    fn = functools.partial(mesh_one, padding=float(sdf_group["sdf"].attrs["padding"]), level=p.level,
                           clip_to_box=p.clip_to_box, tau=float(sdf_group["sdf"].attrs["tau"]))
    for (i, _), r in zip(base_items, ctx.map(fn, [it for _, it in base_items], chunk_size=p.chunk_size,
                                             desc="category mean")):
        base_results[i] = r
    return base_results


def run(ctx, p: Params) -> dict:
    import time

    import numpy as np

    from hoi_pipeline.reconstruction.object_meshes import mesh_one, selected_sample

    check(p)
    d = ctx.input("decode")
    attrs = dict(d.attrs)
    if attrs.get("split") != p.split:
        raise ConfigError(f"mesh.split is '{p.split}' but decode ran on split '{attrs.get('split')}': set "
                          f"decode.split={p.split} (or use --split {p.split})")
    n, S = d["log_prob"].shape
    padding, tau = float(attrs["padding"]), float(d["sdf"].attrs["tau"])
    centre, dims, R = (np.asarray(d[f"box/{f}"][:], np.float64) for f in ("center", "dims", "R"))
    boxes = {"centre": centre, "dims": dims, "R": R}
    category = np.asarray(d["category"][:])

    t0 = time.perf_counter()
    fn = functools.partial(mesh_one, padding=padding, level=p.level, clip_to_box=p.clip_to_box, tau=tau)
    items = [{"sdf": np.asarray(d["sdf"][i, s]), "centre": centre[i], "dims": dims[i], "R": R[i],
              "label": f"frame {i} sample {s}"} for i in range(n) for s in range(S)]
    results = ctx.map(fn, items, chunk_size=p.chunk_size, desc=f"mesh {p.split}")
    seconds = time.perf_counter() - t0
    ok = np.array([r["ok"] for r in results], bool).reshape(n, S)
    errors = [r["error"] for r in results]
    selected = np.array([selected_sample(np.stack([items[i * S + s]["sdf"] for s in range(S)]), ok[i], p.select,
                                         dims[i], padding, tau, p.level, p.fill_weight, p.clip_to_box)
                         for i in range(n)], np.int16)
    base_results = _category_means(ctx, p, boxes, category)

    out = ctx.output()
    out.attrs.update({"split": p.split, "box_mode": attrs["box_mode"], "samples": S, "level": p.level,
                      "select": p.select, "fill_weight": p.fill_weight, "clip_to_box": p.clip_to_box,
                      "padding": padding, "strategy": attrs.get("strategy"), "decode_resolution": attrs.get("resolution")})
    _write_meshes(ctx, "object", results)
    ctx.array("object/ok", (n, S), "bool")[:] = ok
    ctx.array("object/error", (n * S,), str)[:] = np.array(errors if errors else [], dtype=str)
    ctx.array("object/log_prob", (n, S), "float64", attrs={"units": "nats", "doc": "decode's, sorted"})[:] = \
        np.asarray(d["log_prob"][:])
    doc = {"consensus": "sample with a surface agreeing most with the others", "likely": "most likely sample with a surface"}
    ctx.array("selected", (n,), "int16", attrs={"doc": f"{doc[p.select]}; -1: none"})[:] = selected
    _write_meshes(ctx, "category_mean", base_results)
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


def human_meshes(folder: Path):
    """(vertices (N, V, 3) array-like, faces (F, 3)) of the bodies the reconstruction goes with:
    the dataset's GT bodies (its body/faces) with box_mode=gt, human's aligned bodies (its faces)
    with predicted."""
    import numpy as np
    import zarr


    g = zarr.open_group(str(Path(folder) / "data.zarr"), mode="r")
    if g.attrs["box_mode"] == "gt":
        dataset = upstream_group(folder, "dataset")
        return dataset[g.attrs["split"]]["human_vertices"], np.asarray(dataset["body/faces"][:])
    human = upstream_group(upstream_artifact(folder, "decode"), "human")
    return human["vertices"], np.asarray(human["faces"][:])


def export(folder: Path, fmt: str, dest: Path, params: Params) -> int:
    """Write per frame ``DEST/frame_NNNN/object.<fmt>`` (the selected sample), ``object_sS.<fmt>``
    (every other sample with a surface) and ``human.<fmt>``; camera frame, metres. Frames
    without any surface get no object file (a ``failed.txt`` says why). Returns files written."""
    import numpy as np
    import trimesh
    import zarr

    from hoi_pipeline.data.tables import mesh_rows
    from hoi_pipeline.engine.files import atomic_path

    if fmt not in FORMATS:
        raise PipelineError(f"mesh exports {', '.join(FORMATS)}, not '{fmt}'")
    if fmt == "glb":
        return _export_scenes(Path(folder), Path(dest))
    g = zarr.open_group(str(Path(folder) / "data.zarr"), mode="r")
    n, S = g["object/ok"].shape
    ok, selected = np.asarray(g["object/ok"][:]), np.asarray(g["selected"][:])
    bodies, body_faces = human_meshes(folder)
    count = 0
    for i in range(n):
        out = Path(dest) / f"frame_{i:04d}"
        out.mkdir(parents=True, exist_ok=True)
        samples = mesh_rows(g, "object", range(i * S, (i + 1) * S))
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


def _export_scenes(folder: Path, dest: Path) -> int:
    """``DEST/frame_NNNN.glb`` per frame: the body, the selected object mesh (when one has a
    surface), the box it was decoded in and the camera, as named nodes in the camera frame."""
    import numpy as np
    import zarr

    from hoi_pipeline.data.tables import mesh_row
    from hoi_pipeline.engine.files import atomic_path
    from hoi_pipeline.viz.scene_glb import BoxPart, MeshPart, scene_glb

    g = zarr.open_group(str(folder / "data.zarr"), mode="r")
    n, S = g["object/ok"].shape
    ds = upstream_group(folder, "dataset")[g.attrs["split"]]
    bodies, body_faces = human_meshes(folder)
    selected = np.asarray(g["selected"][:])
    box = [np.asarray(g[f"box/{f}"][:], np.float64) for f in ("center", "dims", "R")]
    box_name = "object_box_gt" if g.attrs["box_mode"] == "gt" else "object_box_predicted"
    dest.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        parts = [MeshPart("human_reconstructed", np.asarray(bodies[i], np.float64), body_faces)]
        if selected[i] >= 0:
            parts.append(MeshPart("object_reconstructed", *mesh_row(g, "object", i * S + int(selected[i]))))
        image_size = ds["image"].shape[2:0:-1]  # (W, H)
        glb = scene_glb(parts, [BoxPart(box_name, box[0][i], box[1][i], box[2][i])],
                        np.asarray(ds["K"][i], np.float64), image_size)
        with atomic_path(dest / f"frame_{i:04d}.glb") as tmp:
            tmp.write_bytes(glb)
    return n


def inspect_png(folder: Path, sample: int, png: Path, params: Params, split: str | None = None) -> None:
    """The frame's image with the selected object mesh (blue) and the body (green) rendered over
    it in the image's own camera."""
    import numpy as np
    import zarr

    from hoi_pipeline.data.render import OBJECT, Material, SceneMesh
    from hoi_pipeline.data.tables import mesh_row
    from hoi_pipeline.viz import drawing
    from hoi_pipeline.viz.reconstruction_figures import PRED_COLOUR, overlay_meshes

    folder = Path(folder)
    g = zarr.open_group(str(folder / "data.zarr"), mode="r")
    n, S = g["object/ok"].shape
    if not 0 <= sample < n:
        raise ConfigError(f"--sample {sample}: mesh ran on split '{g.attrs['split']}', which has {n} frames")
    ds = upstream_group(folder, "dataset")[g.attrs["split"]]
    image, K = np.asarray(ds["image"][sample]), np.asarray(ds["K"][sample], np.float64)
    bodies, body_faces = human_meshes(folder)
    meshes = [SceneMesh(np.asarray(bodies[sample], np.float64), body_faces, 1, Material(colour=(0.3, 0.8, 0.35)))]
    sel = int(g["selected"][sample])
    if sel >= 0:
        v, f = mesh_row(g, "object", sample * S + sel)
        meshes.append(SceneMesh(v, f, OBJECT, Material(colour=PRED_COLOUR)))
    title = f"{g.attrs['box_mode']} box, sample {sel}" if sel >= 0 else "no surface"
    drawing.save_png(Path(png), drawing.label(overlay_meshes(image, K, meshes), title))
