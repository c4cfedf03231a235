"""Stage `score`: the BEHAVE evaluation protocol on the reconstructions, tables and figures.

Per frame (hoi_pipeline/evaluation/behave_protocol.py; ../shared/REFERENCE.md B):

- alignment: one similarity Procrustes from the reconstructed body to the GT body (same Anny
  topology, vertex to vertex), applied to the reconstructed object. Against a BEHAVE-read
  dataset's SMPL bodies, which share no vertices with the Anny reconstruction, the similarity
  comes from ICP between area-uniform samples of the two surfaces (behave_protocol.ALIGNMENTS; the summary's
  ``body_alignment`` and the report name the one used). With box_mode=gt the
  "reconstructed" body decode used is the GT body, whose Procrustes onto itself is the
  identity: no alignment. With box_mode=predicted it is human's aligned body.
- object Chamfer: ``samples`` (10,000) area-uniform surface samples per mesh, mean NN distance
  pred -> GT plus GT -> pred (L2, not squared, summed), in cm; F-score at ``fscore_threshold``
  (5 cm). The object scored is mesh's ``selected`` sample (with ``mesh.select=consensus``, the
  default, the sample with a surface that agrees most with the others; with ``likely`` the most
  likely one with a surface);
  a frame without one counts as failed and is reported apart. With S > 1 samples the best of
  them (an oracle) is reported too.
- human Chamfer: human's aligned body against the GT body after their own Procrustes (in both
  box modes: the human stage is what reconstructs the person).
- two baselines on the same boxes and with the same alignment: the box itself as the object
  mesh, and the category's mean training shape placed in the box (mesh's category_mean).

Tables (report.md) in the layout of the paper's Table 1 (method vs object Chamfer) and Table 2
(box mode x visibility >= 30% / < 30%), then per category; results.json holds the summary and
every frame's numbers; figures/frame_NNNN.png are like the paper's Fig. 4: the image with the
predicted object overlaid (blue), then the prediction (blue, after the alignment that is
scored) and the GT (red) from three angles (camera, side, top).

Summary keys (nesting by dots): object.chamfer_cm.{mean, std, n, vis_ge_30, vis_lt_30, failed,
by_category}, object.fscore_5cm, object.oracle_chamfer_cm (S > 1), human.chamfer_cm.*,
baselines.box.chamfer_cm.*, baselines.box.fscore_5cm, baselines.category_mean.chamfer_cm.*,
baselines.category_mean.fscore_5cm, box_mode, body_alignment ("vertex" or "icp"),
frames_by_visibility.{all, vis_ge_30, vis_lt_30} (frames in each bin of Table 2), split, n.

Store (data.zarr), N frames: object/chamfer_cm, object/fscore, object/oracle_chamfer_cm,
human/chamfer_cm, human/fscore, box/chamfer_cm, box/fscore, category_mean/chamfer_cm,
category_mean/fscore (N,) float32 (NaN: failed), error (N,) str.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param

VERSION = 2  # 2: the body's own faces (human/faces) and ICP for bodies of another topology
FORMATS = ("report",)  # `hoi export`
BLOCK = 64  # frames whose items are built at once


@dataclass(frozen=True)
class Params:
    split: str = "test"
    seed: int = param(0, minimum=0, help="seeds the surface samples")
    samples: int = param(10_000, minimum=100, help="area-uniform surface samples per mesh")
    fscore_threshold: float = param(0.05, help="F-score distance threshold, m")
    figures: int = param(6, minimum=0, help="Fig.-4-like figures (frames spread over the split)")
    figure_size: int = param(192, minimum=1, help="pixels per side of each 3D view in the figures")
    # 2: a task carries its frames' meshes (every sample's) and bodies by value, about 2.5 MB a frame on the
    # demo; 4 frames made tasks over dask's 10 MiB "large graph" warning
    chunk_size: int = param(2, hashed=False, minimum=1, help="frames per task")


def check(p: Params) -> None:
    """Param values a run would refuse, before any stage runs (Runner._check_params)."""
    from hoi_pipeline.data.schema import SPLITS

    if p.split not in SPLITS:
        raise ConfigError(f"score.split: '{p.split}' is not one of {', '.join(SPLITS)}")
    if not p.fscore_threshold > 0:
        raise ConfigError(f"score.fscore_threshold: {p.fscore_threshold} must be > 0")


def _identity():
    import numpy as np

    from hoi_pipeline.geometry.procrustes import Similarity

    return Similarity(1.0, np.eye(3), np.zeros(3))


class GTSurface:
    """Distances of reconstructions to one GT mesh by the protocol of behave_protocol.mesh_distance (same
    numbers, bit for bit: tested), sharing the GT samples and their KD-tree between the methods
    of a frame instead of rebuilding them for every Chamfer and F-score.

    mesh_distance draws the prediction's samples from the generator, then the GT's. Every call
    here starts a fresh generator from ``seed``; the prediction's draws consume a fixed number of
    values whatever its mesh, so the GT samples are the same for every method and are drawn once.
    """

    def __init__(self, vertices, faces, seed, n: int, threshold: float):
        self.mesh, self.seed, self.n, self.threshold = (vertices, faces), seed, int(n), float(threshold)
        self.points = self.tree = None

    def distance(self, pred: tuple, transform=None) -> dict:
        """{"chamfer_cm", "fscore"} of a (vertices, faces) prediction, ``transform`` applied to it."""
        import numpy as np

        from hoi_pipeline.geometry.chamfer import nearest_tree, sample_surface
        from hoi_pipeline.geometry.procrustes import apply_similarity

        rng = np.random.default_rng(self.seed)
        p = sample_surface(*pred, self.n, rng)
        if self.points is None:
            self.points = sample_surface(*self.mesh, self.n, rng)
            self.tree = nearest_tree(self.points)
        if transform is not None:
            p = apply_similarity(p, transform)
        d_pg = self.tree.query(p)[0]
        d_gp = nearest_tree(p).query(self.points)[0]
        precision, recall = float((d_pg <= self.threshold).mean()), float((d_gp <= self.threshold).mean())
        f = 0.0 if precision + recall == 0.0 else 2.0 * precision * recall / (precision + recall)
        return {"chamfer_cm": 100.0 * float(d_pg.mean() + d_gp.mean()), "fscore": f}


def score_one(item: dict, samples: int, threshold: float, seed: int) -> dict:
    """Every number of one frame (runs on a worker; the item carries its meshes by value)."""
    from hoi_pipeline.evaluation import behave_protocol
    from hoi_pipeline.geometry.sdf import MeshError

    stream = [seed, item["index"]]  # every mesh pair starts from it: one set of GT samples per frame
    nan = float("nan")
    out = {k: nan for k in ("object_chamfer_cm", "object_fscore", "object_oracle_chamfer_cm", "human_chamfer_cm",
                            "human_fscore", "box_chamfer_cm", "box_fscore", "category_mean_chamfer_cm",
                            "category_mean_fscore")}
    errors = []
    pred_body, gt_body = item["pred_body"], item["gt_body"]
    # the human stage's body against the GT body, after their Procrustes (or ICP)
    try:
        t_h = behave_protocol.body_alignment(pred_body, gt_body, item["pred_body_faces"], item["gt_body_faces"])
        d = GTSurface(gt_body, item["gt_body_faces"], stream, samples, threshold).distance(
            (pred_body, item["pred_body_faces"]), t_h)
        out["human_chamfer_cm"], out["human_fscore"] = d["chamfer_cm"], d["fscore"]
    except (ValueError, MeshError) as e:
        t_h = None
        errors.append(f"human: {e}")
    # the alignment the objects get: identity for GT bodies, the body Procrustes otherwise
    transform = _identity() if item["box_mode"] == "gt" else t_h
    if transform is None:
        errors.append("object: no body alignment")
        return {**out, "error": f"frame {item['index']}: " + "; ".join(errors)}
    gt = GTSurface(item["gt_vertices"], item["gt_faces"], stream, samples, threshold)

    def dist(name: str, mesh):
        try:
            return gt.distance(mesh, transform)
        except MeshError as e:
            errors.append(f"{name}: {e}")
            return {"chamfer_cm": nan, "fscore": nan}

    if item["pred"] is not None:
        d = dist("object", item["pred"])
        out["object_chamfer_cm"], out["object_fscore"] = d["chamfer_cm"], d["fscore"]
        best = d["chamfer_cm"]
        for other in item["others"]:
            best = min(best, dist("object (other sample)", other)["chamfer_cm"])
        out["object_oracle_chamfer_cm"] = best
    else:
        errors.append(f"object: {item['pred_error']}")
    d = dist("box", behave_protocol.box_mesh(*item["box"]))
    out["box_chamfer_cm"], out["box_fscore"] = d["chamfer_cm"], d["fscore"]
    if item["mean"] is not None:
        d = dist("category mean", item["mean"])
        out["category_mean_chamfer_cm"], out["category_mean_fscore"] = d["chamfer_cm"], d["fscore"]
    else:
        errors.append(f"category mean: {item['mean_error']}")
    return {**out, "error": f"frame {item['index']}: " + "; ".join(errors) if errors else ""}


def _upstream_group(folder: Path, manifest: dict, stage: str):
    import zarr

    key = manifest["inputs"][stage]["key"]
    path = Path(folder).parent.parent / stage / key[:16] / "data.zarr"
    if not path.exists():
        raise MissingInputError(f"score: the {stage} artifact {key[:16]} is gone ({path}); rerun `hoi run score`")
    return zarr.open_group(str(path), mode="r")


def _frame_items(data, mesh, human, split: str, rows: range, with_others: bool):
    """Per-frame items for :func:`score_one`, frames ``rows`` (a contiguous range: the per-frame
    arrays are read as one slice each, not row by row through their chunks)."""
    import numpy as np

    from stages.mesh import row_meshes

    g = data[split]
    shapes = data["shapes"]
    voff, foff = np.asarray(shapes["vertex_offsets"][:]), np.asarray(shapes["face_offsets"][:])
    gt_body_faces, pred_body_faces = np.asarray(data["body/faces"][:]), np.asarray(human["faces"][:])
    n, S = mesh["object/ok"].shape
    a, b = rows.start, rows.stop
    ok, selected = np.asarray(mesh["object/ok"][a:b]), np.asarray(mesh["selected"][a:b])
    mean_ok = np.asarray(mesh["category_mean/ok"][a:b])
    box = [np.asarray(mesh[f"box/{f}"][a:b], np.float64) for f in ("center", "dims", "R")]
    box_mode = mesh.attrs["box_mode"]
    frame = {f: np.asarray(g[f][a:b]) for f in ("shape_index", "object_R", "object_t", "R_cw")}
    gt_bodies = np.asarray(g["human_vertices"][a:b], np.float64)
    pred_bodies = np.asarray(human["vertices"][a:b], np.float64)
    errors = [str(e) for e in np.asarray(mesh["object/error"][a * S:b * S]).tolist()]
    objects = row_meshes(mesh, "object", range(a * S, b * S))  # row j * S + s: sample s of frame a + j
    means = row_meshes(mesh, "category_mean", rows)
    for j, i in enumerate(rows):
        si = int(frame["shape_index"][j])
        v = np.asarray(shapes["vertices"][voff[si]:voff[si + 1]], np.float64)
        Ro, to = frame["object_R"][j].astype(np.float64), frame["object_t"][j].astype(np.float64)
        sel = int(selected[j])
        yield {"index": i, "box_mode": box_mode, "up": frame["R_cw"][j].astype(np.float64)[:, 2],
               "gt_vertices": v @ Ro.T + to, "gt_faces": np.asarray(shapes["faces"][foff[si]:foff[si + 1]], np.int64),
               "gt_body": gt_bodies[j], "pred_body": pred_bodies[j], "gt_body_faces": gt_body_faces,
               "pred_body_faces": pred_body_faces,
               "pred": objects[j * S + sel] if sel >= 0 else None,
               "pred_error": "" if sel >= 0 else "; ".join(errors[j * S:(j + 1) * S]),
               "others": [objects[j * S + s] for s in range(S) if with_others and s != sel and ok[j, s]],
               "box": (box[0][j], box[1][j], box[2][j]),
               "mean": means[j] if mean_ok[j] else None,
               "mean_error": "" if mean_ok[j] else str(mesh["category_mean/error"][i])}


def summarise_all(rows: list[dict], S: int, threshold: float) -> dict:
    """The summary of a list of per-frame rows (the keys of the module docstring)."""
    import numpy as np

    from hoi_pipeline.evaluation import behave_protocol

    fkey = f"fscore_{round(threshold * 100)}cm"

    def method(prefix: str) -> dict:
        rs = [{"category": r["category"], "visibility": r["visibility"],
               "chamfer_cm": None if not np.isfinite(r[f"{prefix}_chamfer_cm"]) else r[f"{prefix}_chamfer_cm"]}
              for r in rows]
        s = behave_protocol.summarise(rs)
        for name, cond in (("vis_ge_30_stats", lambda v: v >= behave_protocol.VISIBILITY_SPLIT),
                           ("vis_lt_30_stats", lambda v: v < behave_protocol.VISIBILITY_SPLIT)):
            s[name] = behave_protocol.mean_std([r["chamfer_cm"] for r in rs
                                        if r["chamfer_cm"] is not None and cond(r["visibility"])])
        f = behave_protocol.mean_std([r[f"{prefix}_fscore"] for r in rows])
        return {"chamfer_cm": s, fkey: f["mean"]}

    obj = method("object")
    if S > 1:
        obj["oracle_chamfer_cm"] = behave_protocol.mean_std([r["object_oracle_chamfer_cm"] for r in rows])
    return {"object": obj, "human": method("human"),
            "baselines": {"box": method("box"), "category_mean": method("category_mean")}}


def report(summary: dict, threshold: float) -> str:
    """report.md: Table 1 and Table 2 layouts, F-scores, per-category table."""
    from hoi_pipeline.evaluation import behave_protocol

    fkey = f"fscore_{round(threshold * 100)}cm"
    mode = summary["box_mode"]
    pretty = {"gt": "GT", "predicted": "Predicted"}[mode]
    methods = {"ours (shape prior)": summary["object"], "category mean shape": summary["baselines"]["category_mean"],
               "3D box": summary["baselines"]["box"]}
    md = behave_protocol.report_markdown(f"Reconstruction on the {summary['split']} split ({summary['n']} frames)", pretty,
                                 {k: v["chamfer_cm"] for k, v in methods.items()}, summary["human"]["chamfer_cm"])
    lines = ["", "## Table 1 layout", "", "| Methods | Object Chamfer ↓ (cm) | F-score @ "
             f"{threshold * 100:.0f} cm ↑ |", "|---|---|---|"]
    for name, s in methods.items():
        f = s.get(fkey)
        lines.append(f"| {name} | {behave_protocol.format_mean_std(s['chamfer_cm'])} | {'-' if f is None else f'{f:.3f}'} |")
    lines += ["", "## Table 2 layout", "", "| B-Box Mode | Visibility | " + " | ".join(methods) + " |",
              "|---|---|" + "---|" * len(methods)]
    frames = summary.get("frames_by_visibility", {})
    for label, key, bin_key in (("All", None, "all"), ("≥ 30%", "vis_ge_30_stats", "vis_ge_30"),
                                ("< 30%", "vis_lt_30_stats", "vis_lt_30")):
        n_bin = frames.get(bin_key)
        cells = []
        for s in methods.values():
            stats = s["chamfer_cm"] if key is None else s["chamfer_cm"][key]
            # a method that failed on some of the bin's frames averages fewer: say over how many
            scored = f" (n = {stats['n']})" if n_bin is not None and 0 < stats["n"] < n_bin else ""
            cells.append(behave_protocol.format_mean_std(stats) + scored)
        count = "" if n_bin is None else f" ({n_bin} frames)"
        lines.append(f"| {pretty} | {label}{count} | " + " | ".join(cells) + " |")
    other = "predicted" if mode == "gt" else "gt"
    lines += ["", f"The other box mode: `hoi run score --set decode.box_mode={other}` (cached beside this one)."]
    if "oracle_chamfer_cm" in summary["object"]:
        lines += ["", f"Best of {summary['samples']} samples (oracle): "
                      f"{behave_protocol.format_mean_std(summary['object']['oracle_chamfer_cm'])} cm."]
    h = summary["human"]["chamfer_cm"]
    alignment = behave_protocol.ALIGNMENTS[summary.get("body_alignment", "vertex")]
    lines += ["", "Human Chamfer (human's aligned body vs GT body, after the alignment): "
                  f"{behave_protocol.format_mean_std(h)} cm.",
              "", f"Body alignment: {alignment}."]
    if summary.get("failed_frames"):
        lines += ["", f"Failed frames: {summary['failed_frames']} (see results.json `errors`)."]
    return md + "\n".join(lines) + "\n"


def run(ctx, p: Params) -> dict:
    import time

    import numpy as np

    from hoi_pipeline.data.categories import CATEGORY_NAMES

    check(p)
    mesh = ctx.input("mesh")
    if mesh.attrs.get("split") != p.split:
        raise ConfigError(f"score.split is '{p.split}' but mesh ran on split '{mesh.attrs.get('split')}': "
                          f"use --split {p.split}")
    human = ctx.input("human")
    if human.attrs.get("split") != p.split:
        raise ConfigError(f"score.split is '{p.split}' but human ran on split '{human.attrs.get('split')}': "
                          f"set human.split={p.split} (or use --split {p.split})")
    data = ctx.input("dataset")
    g = data[p.split]
    n, S = mesh["object/ok"].shape
    box_mode = mesh.attrs["box_mode"]
    if "human_vertices" not in g:
        raise MissingInputError(f"score: split '{p.split}' has no GT bodies")
    fn = functools.partial(score_one, samples=p.samples, threshold=p.fscore_threshold, seed=p.seed)
    t0 = time.perf_counter()
    results = []
    for b0 in range(0, n, BLOCK):  # items carry meshes and bodies by value: a block at a time
        block = range(b0, min(n, b0 + BLOCK))
        results += ctx.map(fn, _frame_items(data, mesh, human, p.split, block, S > 1), chunk_size=p.chunk_size,
                           desc=f"score {p.split} ({box_mode}) {block.stop}/{n}")
    seconds = time.perf_counter() - t0
    visibility = np.asarray(g["visibility"][:], np.float64)
    gt_category = np.asarray(g["category"][:])
    rows = [{"frame": i, "category": CATEGORY_NAMES[int(gt_category[i])], "visibility": float(visibility[i]),
             **r} for i, r in enumerate(results)]
    from hoi_pipeline.evaluation import behave_protocol

    summary = {"split": p.split, "box_mode": box_mode, "n": int(n), "samples": int(S),
               "body_alignment": behave_protocol.alignment_kind(human["vertices"][:1], g["human_vertices"][:1]),
               **summarise_all(rows, S, p.fscore_threshold)}
    errors = [r["error"] for r in rows if r["error"]]
    summary["failed_frames"] = int(sum(not np.isfinite(r["object_chamfer_cm"]) for r in rows))
    visible = visibility >= behave_protocol.VISIBILITY_SPLIT
    summary["frames_by_visibility"] = {"all": int(n), "vis_ge_30": int(visible.sum()), "vis_lt_30": int((~visible).sum())}
    summary["seconds"] = round(seconds, 3)

    arrays = {"object/chamfer_cm": "object_chamfer_cm", "object/fscore": "object_fscore",
              "object/oracle_chamfer_cm": "object_oracle_chamfer_cm", "human/chamfer_cm": "human_chamfer_cm",
              "human/fscore": "human_fscore", "box/chamfer_cm": "box_chamfer_cm", "box/fscore": "box_fscore",
              "category_mean/chamfer_cm": "category_mean_chamfer_cm", "category_mean/fscore": "category_mean_fscore"}
    for path, key in arrays.items():
        units = "cm" if path.endswith("_cm") else "1"
        ctx.array(path, (n,), "float32", fill_value=float("nan"), attrs={"units": units})[:] = \
            np.array([r[key] for r in rows], np.float32)
    err = ctx.output().create_array("error", shape=(n,), dtype=str, overwrite=True)
    err[:] = np.array([r["error"] for r in rows], dtype=str)
    ctx.output().attrs.update({"split": p.split, "box_mode": box_mode})

    ctx.output_path("report.md").write_text(report(summary, p.fscore_threshold))
    clean = lambda x: None if isinstance(x, float) and not np.isfinite(x) else x  # noqa: E731
    ctx.output_path("results.json").write_text(json.dumps(
        {"summary": summary, "errors": errors, "frames": [{k: clean(v) for k, v in r.items()} for r in rows]},
        indent=1, allow_nan=False))
    t1 = time.perf_counter()
    picks = sorted(set(np.linspace(0, n - 1, min(p.figures, n)).round().astype(int).tolist())) if n and p.figures \
        else []
    for i in picks:
        item = next(_frame_items(data, mesh, human, p.split, range(i, i + 1), False))
        figure(item, np.asarray(g["image"][i]), np.asarray(g["K"][i], np.float64), p.figure_size,
               ctx.output_path(f"figures/frame_{i:04d}.png"), rows[i])
    summary["figures"] = [f"figures/frame_{i:04d}.png" for i in picks]
    summary["figure_seconds"] = round(time.perf_counter() - t1, 3)
    for line in report(summary, p.fscore_threshold).splitlines():
        ctx.log(line)
    return summary


# ------------------------------------------------------------------------------ figures


def _views(pred, gt, size: int, up=(0.0, -1.0, 0.0)):
    """Pred (blue) and GT (red) meshes together from three angles: from the camera's side, from
    the side (90 degrees about the vertical) and from the top. ``up``: the world's up direction in
    the camera frame (R_cw[:, 2] for a world with Z up)."""
    import numpy as np

    from hoi_pipeline.data.render import OBJECT, Light, Material, SceneMesh, render
    from hoi_pipeline.geometry.camera import look_at

    meshes = [SceneMesh(gt[0], gt[1], 4, Material(colour=(0.9, 0.2, 0.2)))]
    if pred is not None:
        meshes.append(SceneMesh(pred[0], pred[1], OBJECT, Material(colour=(0.2, 0.35, 0.95))))
    allv = np.concatenate([m.mesh.vertices for m in meshes])
    centre = (allv.min(0) + allv.max(0)) / 2
    radius = float(np.linalg.norm(allv - centre, axis=1).max()) * 1.05
    fov = np.deg2rad(35.0)
    dist = radius / np.sin(fov / 2)
    f = size / 2 / np.tan(fov / 2)
    K = np.array([[f, 0, (size - 1) / 2], [0, f, (size - 1) / 2], [0, 0, 1.0]])
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    front = -centre - (-centre @ up) * up  # towards the camera, horizontal
    if np.linalg.norm(front) < 1e-6:
        front = np.array([0.0, 0.0, -1.0])
    front /= np.linalg.norm(front)
    side = np.cross(up, front)
    views = [(front + 0.35 * up, up), (side + 0.35 * up, up), (up + 0.05 * front, -front)]
    out = []
    for d, view_up in views:
        eye = centre + d / np.linalg.norm(d) * dist
        R, t = look_at(eye, centre, view_up)
        to_light = -R[2] + 0.6 * up  # from the viewer and above
        r = render(meshes, K, R, t, np.random.default_rng(0), size=(size, size),
                   light=Light(direction=tuple(to_light)), shadows=False)
        img = r.image.copy()
        img[r.instance == 0] = 255
        out.append(img)
    return out


def figure(item: dict, image, K, size: int, path: Path, row: dict) -> None:
    """A Fig.-4-like picture of one frame (see the module docstring)."""
    import numpy as np

    from hoi_pipeline.viz import drawing
    from hoi_pipeline.data.render import OBJECT, Light, Material, SceneMesh, render
    from hoi_pipeline.geometry.procrustes import apply_similarity
    from hoi_pipeline.evaluation import behave_protocol

    pic = image.copy()
    if item["pred"] is not None:
        H, W = image.shape[:2]
        r = render([SceneMesh(item["pred"][0], item["pred"][1], OBJECT, Material(colour=(0.2, 0.35, 0.95)))], K,
                   np.eye(3), np.zeros(3), np.random.default_rng(0), size=(W, H),
                   light=Light(direction=(0.3, -0.8, -0.5)), shadows=False)
        hit = r.instance == OBJECT
        pic[hit] = (0.35 * image[hit] + 0.65 * r.image[hit]).astype(np.uint8)
    pred = item["pred"]
    if pred is not None and item["box_mode"] != "gt":
        try:
            transform = behave_protocol.body_alignment(item["pred_body"], item["gt_body"], item["pred_body_faces"],
                                               item["gt_body_faces"])
            pred = (apply_similarity(pred[0], transform), pred[1])
        except ValueError:
            pass
    views = _views(pred, (item["gt_vertices"], item["gt_faces"]), size, item["up"])
    ch = row["object_chamfer_cm"]
    title = f"{row['category']} vis {row['visibility']:.2f} " + (f"CD {ch:.1f} cm" if np.isfinite(ch) else "failed")
    left = drawing.label(drawing.side_by_side([pic], height=size), title)
    names = ("camera", "side", "top")
    panels = [left] + [drawing.label(v, f"{nm}: pred blue, GT red" if j == 0 else nm)
                       for j, (v, nm) in enumerate(zip(views, names))]
    drawing.save_png(path, drawing.side_by_side(panels, height=size))


def inspect_png(folder: Path, sample: int, png: Path, params: Params, split: str | None = None) -> None:
    """The Fig.-4-like picture of frame ``sample`` (rendered now, any frame of the split)."""
    import numpy as np
    import zarr

    folder = Path(folder)
    g = zarr.open_group(str(folder / "data.zarr"), mode="r")
    n = g["object/chamfer_cm"].shape[0]
    if not 0 <= sample < n:
        raise ConfigError(f"--sample {sample}: score ran on split '{g.attrs['split']}', which has {n} frames")
    manifest = json.loads((folder / "manifest.json").read_text())
    data = _upstream_group(folder, manifest, "dataset")
    mesh = _upstream_group(folder, manifest, "mesh")
    human = _upstream_group(folder, manifest, "human")
    split = g.attrs["split"]
    rows = json.loads((folder / "results.json").read_text())["frames"]
    row = {k: (float("nan") if v is None else v) for k, v in rows[sample].items()}
    item = next(_frame_items(data, mesh, human, split, range(sample, sample + 1), False))
    figure(item, np.asarray(data[split]["image"][sample]), np.asarray(data[split]["K"][sample], np.float64),
           params.figure_size, Path(png), row)


def export(folder: Path, fmt: str, dest: Path, params: Params) -> int:
    """`hoi export score DIR --format report`: report.md, results.json and figures/ into DIR."""
    import shutil

    from hoi_pipeline.engine.files import atomic_path

    if fmt not in FORMATS:
        raise ConfigError(f"unknown export format {fmt!r} for score (use {', '.join(FORMATS)})")
    folder, dest = Path(folder), Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    files = [folder / "report.md", folder / "results.json", *sorted((folder / "figures").glob("*.png"))]
    for f in files:
        out = dest / f.relative_to(folder)
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(out) as tmp:
            shutil.copyfile(f, tmp)
    return len(files)
