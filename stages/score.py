"""Stage `score`: the BEHAVE evaluation protocol on the reconstructions, tables and figures.

Per frame (hoi_pipeline/evaluation/frame_scores.py, by the protocol of
hoi_pipeline/evaluation/behave_protocol.py; ../shared/REFERENCE.md B):

- alignment: one similarity Procrustes from the reconstructed body to the GT body (same Anny
  topology, vertex to vertex), applied to the reconstructed object. A BEHAVE-read dataset's GT
  bodies are the Anny registrations of its body meshes (data/behave.py), so the same holds there
  ("registered"); against GT bodies of another topology the similarity comes from ICP between
  area-uniform samples of the two surfaces (behave_protocol.ALIGNMENTS; the summary's
  ``body_alignment`` and ``human.alignment`` and the report name the one used). With box_mode=gt the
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
- nothing computed twice (evaluation/frame_scores.FrameSurface): the GT object's and body's
  samples and KD-trees once per frame, every number of a pair from its one pair of
  nearest-neighbour queries, the oracle's samples queried only until they cannot beat the best;
  the numbers are the pair-by-pair reference's (frame_scores.score_frame_reference; bench/score.py
  compares and times the two). ``threads``: each query's threads.

Tables (report.md, hoi_pipeline/evaluation/report.py) in the layout of the paper's Table 1 (method vs object Chamfer) and Table 2
(box mode x visibility >= 30% / < 30%), then per category; results.json holds the summary and
every frame's numbers; figures/frame_NNNN.png (hoi_pipeline/viz/reconstruction_figures.py) are like the paper's Fig. 4: the image with the
predicted object overlaid (blue), then the prediction (blue, after the alignment that is
scored) and the GT (red) from three angles (camera, side, top), rendered on the workers.

Summary keys (nesting by dots): object.chamfer_cm.{mean, std, n, vis_ge_30, vis_lt_30, failed,
by_category}, object.fscore_5cm, object.fscore_normalised_{1,2,5}pct (HDM's F-score, distances in
units of twice the GT object's radius: evaluation/chamfer.py), object.oracle_chamfer_cm (S > 1),
human.chamfer_cm.*, baselines.box.chamfer_cm.*, baselines.box.fscore_5cm,
baselines.box.fscore_normalised_*, baselines.category_mean.* likewise, box_mode, body_alignment and
human.alignment ("vertex", "registered": onto a BEHAVE body's Anny registration, or "icp"),
human.pa_mpjpe_cm (human's joints against the GT's, None without GT joints), other_box_mode_command
(BEHAVE: the report's command for the other box mode, with its profile and sets),
frames_by_visibility.{all, vis_ge_30, vis_lt_30} (frames in each bin of Table 2), split, n.

Store (data.zarr), N frames: object/chamfer_cm, object/fscore, object/oracle_chamfer_cm,
human/chamfer_cm, human/fscore, box/chamfer_cm, box/fscore, category_mean/chamfer_cm,
category_mean/fscore (N,) float32 (NaN: failed), error (N,) str.
"""

from __future__ import annotations

import functools
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param
from stages._common import upstream_group

VERSION = 3  # 2: the body's own faces (human/faces) and ICP for bodies of another topology; 3: normalised F-scores
FORMATS = ("report", "html")  # `hoi export`: the report files; html adds index.html (the results page)
PAGE_MAX_FACES = 3000  # faces per mesh in the results page's 3D views: a 100-frame page stays tens of MB
BLOCK = 64  # frames whose items are built at once
# the stored per-frame numbers: array -> evaluation.frame_scores.NUMBERS' name
ARRAYS = {"object/chamfer_cm": "object_chamfer_cm", "object/fscore": "object_fscore",
          "object/oracle_chamfer_cm": "object_oracle_chamfer_cm", "human/chamfer_cm": "human_chamfer_cm",
          "human/fscore": "human_fscore", "box/chamfer_cm": "box_chamfer_cm", "box/fscore": "box_fscore",
          "category_mean/chamfer_cm": "category_mean_chamfer_cm", "category_mean/fscore": "category_mean_fscore"}


@dataclass(frozen=True)
class Params:
    split: str = param("test", help="the split mesh and human ran on (train | val | test): checked against both")
    seed: int = param(0, minimum=0, help="seeds the surface samples (frame i draws from [seed, i])")
    samples: int = param(10_000, minimum=100, help="area-uniform surface samples per mesh (the BEHAVE protocol's 10,000)")
    fscore_threshold: float = param(0.05, help="F-score distance threshold, m (5 cm, as CHORE reports)")
    protocol: str = param("behave", omit_default=True,
                          help="the main number of the report: behave (every frame) | chore (CHORE's: the frames "
                          ">= 30 % visible, the others reported apart; with the chore profile's CHORE split and "
                          "full masks, docs/behave.md)")
    figures: int = param(6, minimum=0, help="Fig.-4-like figures (frames spread over the split)")
    figure_size: int = param(192, minimum=1, help="pixels per side of each 3D view in the figures")
    threads: int = param(1, hashed=False, minimum=0,
                         help="threads of each KD-tree query (0 = every core): only idle cores gain (the sync "
                         "scheduler on an otherwise idle machine); 1 where worker processes or other work fill "
                         "them (0 was 0.76x as fast as 1 on 2 busy cores)")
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
    if p.protocol not in ("behave", "chore"):
        raise ConfigError(f"score.protocol: '{p.protocol}' is not behave or chore")


def _inputs(ctx, p: Params):
    """The dataset, mesh and human groups, checked to be of split ``p.split`` with GT bodies."""
    mesh = ctx.input("mesh")
    if mesh.attrs.get("split") != p.split:
        raise ConfigError(f"score.split is '{p.split}' but mesh ran on split '{mesh.attrs.get('split')}': "
                          f"use --split {p.split}")
    human = ctx.input("human")
    if human.attrs.get("split") != p.split:
        raise ConfigError(f"score.split is '{p.split}' but human ran on split '{human.attrs.get('split')}': "
                          f"set human.split={p.split} (or use --split {p.split})")
    data = ctx.input("dataset")
    if "object_box_center" not in data[p.split]:
        raise MissingInputError(f"score: split '{p.split}' has no ground truth to score against (photos carry "
                                "none); its reconstructions are mesh's: hoi export mesh DEST --format glb")
    if "human_vertices" not in data[p.split]:
        raise MissingInputError(f"score: split '{p.split}' has no GT bodies")
    return data, mesh, human


def run(ctx, p: Params) -> dict:
    import time

    import numpy as np

    from hoi_pipeline.data.categories import CATEGORY_NAMES
    from hoi_pipeline.evaluation.behave_protocol import other_box_mode_command, score_alignment
    from hoi_pipeline.evaluation.body_metrics import split_pa_mpjpe_cm
    from hoi_pipeline.evaluation.frame_scores import frame_items, score_frame
    from hoi_pipeline.evaluation.report import score_report
    from hoi_pipeline.evaluation.summary import frame_rows, score_summary
    from hoi_pipeline.viz.reconstruction_figures import figure_frames

    check(p)
    data, mesh, human = _inputs(ctx, p)
    g = data[p.split]
    n, S = mesh["object/ok"].shape
    box_mode = mesh.attrs["box_mode"]
    fn = functools.partial(score_frame, samples=p.samples, threshold=p.fscore_threshold, seed=p.seed,
                           workers=p.threads or -1)
    t0 = time.perf_counter()
    results = []
    for b0 in range(0, n, BLOCK):  # items carry meshes and bodies by value: a block at a time
        block = range(b0, min(n, b0 + BLOCK))
        results += ctx.map(fn, frame_items(data, mesh, human, p.split, block, S > 1), chunk_size=p.chunk_size,
                           desc=f"score {p.split} ({box_mode}) {block.stop}/{n}")
    seconds = time.perf_counter() - t0
    rows = frame_rows(results, [CATEGORY_NAMES[int(c)] for c in np.asarray(g["category"][:])],
                      np.asarray(g["visibility"][:], np.float64))
    alignment = score_alignment(human["vertices"], g)
    summary = score_summary(rows, p.split, box_mode, S, alignment, p.fscore_threshold)
    # the body's alignment and joint error against the GT's (BEHAVE: its Anny registration, data/behave.py)
    summary["human"].update(alignment=alignment, pa_mpjpe_cm=split_pa_mpjpe_cm(human["joints"], g))
    # a BEHAVE-read dataset's shapes are its object templates, one per category: its "category mean" is
    # the GT object itself, an oracle, and the report names it so
    ids = np.asarray(data["shapes/shape_id"][:]).tolist()
    summary["baselines"]["category_mean"]["is_gt_template"] = bool(ids) and all(str(i).startswith("behave/") for i in ids)
    summary["protocol"] = p.protocol
    summary["other_box_mode_command"] = other_box_mode_command(
        {name: ctx.input_dir(name) for name in ("dataset", "mesh", "human")}, asdict(p), box_mode)
    summary["seconds"] = round(seconds, 3)
    for path, key in ARRAYS.items():
        units = "cm" if path.endswith("_cm") else "1"
        ctx.array(path, (n,), "float32", fill_value=float("nan"), attrs={"units": units})[:] = \
            np.array([r[key] for r in rows], np.float32)
    err = ctx.output().create_array("error", shape=(n,), dtype=str, overwrite=True)
    err[:] = np.array([r["error"] for r in rows], dtype=str)
    ctx.output().attrs.update({"split": p.split, "box_mode": box_mode})

    ctx.output_path("report.md").write_text(score_report(summary, p.fscore_threshold))
    clean = lambda x: None if isinstance(x, float) and not np.isfinite(x) else x  # noqa: E731
    ctx.output_path("results.json").write_text(json.dumps(
        {"summary": summary, "errors": [r["error"] for r in rows if r["error"]],
         "frames": [{k: clean(v) for k, v in r.items()} for r in rows]}, indent=1, allow_nan=False))
    t1 = time.perf_counter()
    picks = figure_frames(n, p.figures)
    # rendered on the workers (one figure a task: with worker processes they render side by side),
    # written here: a cluster's workers may not see this folder
    figures = ctx.map(functools.partial(_figure_png, size=p.figure_size),
                      [(next(frame_items(data, mesh, human, p.split, range(i, i + 1), False)), np.asarray(g["image"][i]),
                        np.asarray(g["K"][i], np.float64), rows[i]) for i in picks], chunk_size=1, desc="score figures")
    for i, png in zip(picks, figures):
        ctx.output_path(f"figures/frame_{i:04d}.png").write_bytes(png)
    summary["figures"] = [f"figures/frame_{i:04d}.png" for i in picks]
    summary["figure_seconds"] = round(time.perf_counter() - t1, 3)
    for line in score_report(summary, p.fscore_threshold).splitlines():
        ctx.log(line)
    return summary


def _figure_png(task: tuple, size: int) -> bytes:
    """The PNG bytes of viz.reconstruction_figures.frame_figure for one (item, image, K, row)."""
    import tempfile

    from hoi_pipeline.viz.reconstruction_figures import frame_figure

    item, image, K, row = task
    with tempfile.TemporaryDirectory(prefix="hoi-score-figure-") as tmp:
        path = Path(tmp) / "figure.png"
        frame_figure(item, image, K, size, path, row)
        return path.read_bytes()


def inspect_png(folder: Path, sample: int, png: Path, params: Params, split: str | None = None) -> None:
    """The Fig.-4-like picture of frame ``sample`` (rendered now, any frame of the split)."""
    import numpy as np
    import zarr

    from hoi_pipeline.evaluation.frame_scores import frame_items
    from hoi_pipeline.viz.reconstruction_figures import frame_figure

    folder = Path(folder)
    g = zarr.open_group(str(folder / "data.zarr"), mode="r")
    n = g["object/chamfer_cm"].shape[0]
    if not 0 <= sample < n:
        raise ConfigError(f"--sample {sample}: score ran on split '{g.attrs['split']}', which has {n} frames")
    data, mesh, human = (upstream_group(folder, name) for name in ("dataset", "mesh", "human"))
    split = g.attrs["split"]
    rows = json.loads((folder / "results.json").read_text())["frames"]
    row = {k: (float("nan") if v is None else v) for k, v in rows[sample].items()}
    item = next(frame_items(data, mesh, human, split, range(sample, sample + 1), False))
    frame_figure(item, np.asarray(data[split]["image"][sample]), np.asarray(data[split]["K"][sample], np.float64),
                 params.figure_size, Path(png), row)


def export(folder: Path, fmt: str, dest: Path, params: Params) -> int:
    """`hoi export score DIR --format report`: report.md, results.json and figures/ into DIR;
    ``--format html`` adds index.html, the results page that opens from disk
    (hoi_pipeline/viz/results_page.py: the report's tables, a sortable row per frame, the
    frame's 3D scene). Returns the files written."""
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
    if fmt == "html":
        with atomic_path(dest / "index.html") as tmp:
            tmp.write_text(_results_page(folder), encoding="utf-8")
        return len(files) + 1
    return len(files)


def _results_page(folder: Path) -> str:
    """index.html of a score artifact: each frame's picture, numbers and 3D scene."""
    import numpy as np
    import zarr

    from hoi_pipeline.evaluation.frame_scores import frame_items
    from hoi_pipeline.viz.results_page import FrameRow, frame_picture, results_page
    from hoi_pipeline.viz.scene_glb import frame_scene

    g = zarr.open_group(str(folder / "data.zarr"), mode="r")
    split, box_mode = g.attrs["split"], g.attrs["box_mode"]
    data, mesh, human = (upstream_group(folder, name) for name in ("dataset", "mesh", "human"))
    ds = data[split]
    frames = json.loads((folder / "results.json").read_text())["frames"]
    rows = []
    for b0 in range(0, len(frames), BLOCK):
        for item in frame_items(data, mesh, human, split, range(b0, min(len(frames), b0 + BLOCK)), False):
            i = item["index"]
            image, K = np.asarray(ds["image"][i]), np.asarray(ds["K"][i], np.float64)
            gt_box = tuple(np.asarray(ds[f"object_box_{f}"][i], np.float64) for f in ("center", "dims", "R"))
            row = frames[i]
            values = {"category": row["category"], "visibility": row["visibility"],
                      "object Chamfer (cm)": row["object_chamfer_cm"], "human Chamfer (cm)": row["human_chamfer_cm"]}
            values = {k: (float("nan") if v is None else v) for k, v in values.items()}
            rows.append(FrameRow(i, frame_picture(item, image, K, gt_box), values,
                                 frame_scene(item, gt_box, K, image.shape[1::-1], PAGE_MAX_FACES)))
    title = f"hoi_pipeline: {split} split, {box_mode} boxes ({len(rows)} frames)"
    return results_page(title, (folder / "report.md").read_text(), rows)
