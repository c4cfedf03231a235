"""Benchmark: the shipped weights on the in-distribution split (the demo profile) and on the shift
split (the shift profile) side by side, with predicted and with GT boxes.

Brings detect, human and score of each profile up to date through the Runner (``hoi run score
--profile P``, then with ``--set decode.box_mode=gt``), then reads the stages' summaries and
per-frame arrays:

- detect: object and human box IoU (mean over the split) and the human box's depth error, median
  of |z_pred - z_gt| / z_gt in percent (detect's human box centre against the GT box centre,
  camera z);
- human: the body's depth error, the same ratio of the reconstructed body's mean vertex against
  the GT body's (what the body's size and its 2D fit through K place, in the camera frame, before
  any alignment);
- score: object Chamfer (cm, mean; the best of decode's samples where it keeps several, as the
  score stage reports it) and its two baselines (the detected or GT box as a cuboid; the
  category's mean training shape in that box), per box mode; PA-MPJPE (cm) of the body;
- the dataset: the cameras the split was seen from (viewpoints.camera_stats: field of view,
  distance to the person, height, pitch; min / median / max), so the table says how far the shift
  split lies from the training cameras.

Run: python bench/generalisation.py [--profiles demo shift] [--set STAGE.PARAM=VALUE ...]
     [--scheduler processes] [--workers 2] [--cache DIR]
The last stdout line is the summary as JSON.
"""

import json
import time
from pathlib import Path

import numpy as np

from _profile import REPO

BOX_MODES = ("predicted", "gt")


def _runner(profile: str, sets: list[str], scheduler: str, workers: int, cache: str | None):
    from hoi_pipeline.engine.config import load_pipeline, resolve_params
    from hoi_pipeline.engine.runner import Runner

    pipe = load_pipeline(REPO / "pipeline.yaml", cache_root=cache)
    return Runner(pipe, resolve_params(pipe, profile=profile, sets=sets), scheduler=scheduler, workers=workers,
                  log=lambda line: None)


def _folder(runner, stage: str, profile: str) -> Path:
    state, folder = runner.artifact(stage)
    if folder is None:
        raise SystemExit(f"{stage}: no artifact for profile {profile} ({state.status}: {state.reason})")
    return folder


def _summary(folder: Path) -> dict:
    from hoi_pipeline.engine.store import MANIFEST

    return json.loads((folder / MANIFEST).read_text())["summary"]


def _camera_ranges(dataset: Path, split: str) -> dict:
    """{measure: [min, median, max]} of viewpoints.camera_stats over the split's frames."""
    import zarr

    from hoi_pipeline.data.viewpoints import camera_stats

    g = zarr.open_group(str(dataset / "data.zarr"), mode="r")[split]
    size = (g["image"].shape[2], g["image"].shape[1])
    stats = camera_stats(g["K"][:], g["R_cw"][:], g["t_cw"][:], g["human_root_t"][:], size)
    return {k: [round(float(q), 2) for q in np.quantile(v, (0.0, 0.5, 1.0))] for k, v in stats.items()}


def _detection(detect: Path, dataset: Path, split: str) -> dict:
    import zarr

    s = _summary(detect)
    det = zarr.open_group(str(detect / "data.zarr"), mode="r")
    z_gt = np.asarray(zarr.open_group(str(dataset / "data.zarr"), mode="r")[split]["human_box_center"][:, 2],
                      np.float64)
    z_pred = np.asarray(det["human/center"][:, 2], np.float64)
    depth_pct = 100.0 * np.abs(z_pred - z_gt) / z_gt
    return {"object_box_iou": s["object"]["iou_mean"], "human_box_iou": s["human"]["iou_mean"],
            "human_depth_err_pct_median": float(np.median(depth_pct)),
            "human_depth_err_cm_median": s["human"]["depth_err_cm_median"]}


def _body_depth(human: Path, dataset: Path, split: str) -> dict:
    """The human stage's body depth against the GT body's: |z_pred - z_gt| / z_gt of the mean vertex
    (camera z) in percent, median over the frames. The body's depth is what its metric size and its
    2D fit through K give, where detect's human box depth is the detector's regression."""
    import zarr

    z_gt = np.asarray(zarr.open_group(str(dataset / "data.zarr"), mode="r")[split]["human_vertices"][:, :, 2],
                      np.float64).mean(1)
    z_pred = np.asarray(zarr.open_group(str(human / "data.zarr"), mode="r")["vertices"][:, :, 2], np.float64).mean(1)
    return {"body_depth_err_pct_median": float(np.median(100.0 * np.abs(z_pred - z_gt) / z_gt))}


def _chamfer(score: dict) -> dict:
    return {"object_chamfer_cm": score["object"]["chamfer_cm"]["mean"],
            "box_baseline_cm": score["baselines"]["box"]["chamfer_cm"]["mean"],
            "category_mean_baseline_cm": score["baselines"]["category_mean"]["chamfer_cm"]["mean"],
            "failed_frames": score["failed_frames"]}


def measure(profile: str, sets: list[str], scheduler: str, workers: int, cache: str | None) -> dict:
    out: dict = {"profile": profile}
    for mode in BOX_MODES:
        t0 = time.perf_counter()
        runner = _runner(profile, [*sets, f"decode.box_mode={mode}"], scheduler, workers, cache)
        runner.run(["score"])
        score = _summary(_folder(runner, "score", profile))
        split = score["split"]
        out[mode] = _chamfer(score)
        out["frames"] = score["n"]
        if mode == "predicted":  # detect and the body do not depend on decode's box mode
            dataset = _folder(runner, "dataset", profile)
            out.update(_detection(_folder(runner, "detect", profile), dataset, split))
            out.update(_body_depth(_folder(runner, "human", profile), dataset, split))
            out["pa_mpjpe_cm"] = score["human"]["pa_mpjpe_cm"]
            out["cameras"] = _camera_ranges(dataset, split)
        out[f"{mode}_run_s"] = round(time.perf_counter() - t0, 1)
    return out


ROWS = (
    ("object box IoU (mean)", lambda r: r["object_box_iou"], "{:.3f}"),
    ("human box IoU (mean)", lambda r: r["human_box_iou"], "{:.3f}"),
    ("human depth error (median, %)", lambda r: r["human_depth_err_pct_median"], "{:.2f}"),
    ("body depth error (median, %)", lambda r: r["body_depth_err_pct_median"], "{:.2f}"),
    ("object Chamfer, predicted boxes (cm)", lambda r: r["predicted"]["object_chamfer_cm"], "{:.2f}"),
    ("  box baseline (cm)", lambda r: r["predicted"]["box_baseline_cm"], "{:.2f}"),
    ("  category-mean baseline (cm)", lambda r: r["predicted"]["category_mean_baseline_cm"], "{:.2f}"),
    ("object Chamfer, GT boxes (cm)", lambda r: r["gt"]["object_chamfer_cm"], "{:.2f}"),
    ("  box baseline (cm)", lambda r: r["gt"]["box_baseline_cm"], "{:.2f}"),
    ("  category-mean baseline (cm)", lambda r: r["gt"]["category_mean_baseline_cm"], "{:.2f}"),
    ("PA-MPJPE (cm)", lambda r: r["pa_mpjpe_cm"], "{:.2f}"),
)
CAMERA_ROWS = (("hfov_deg", "field of view (deg)"), ("distance_m", "distance to the person (m)"),
               ("height_m", "height (m)"), ("pitch_deg", "pitch (deg, down)"), ("roll_deg", "roll (deg)"))


def table(results: list[dict]) -> str:
    """A markdown table: one row per measure, one column per profile (and shift / first ratios)."""
    def fmt(spec, v):
        return "-" if v is None else spec.format(v)

    head = ["measure"] + [f"{r['profile']} ({r['frames']} frames)" for r in results]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, get, spec in ROWS:
        lines.append("| " + " | ".join([name] + [fmt(spec, get(r)) for r in results]) + " |")
    for key, name in CAMERA_ROWS:
        lines.append("| " + " | ".join([f"camera {name}, min / median / max"]
                                       + [" / ".join(f"{q:g}" for q in r["cameras"][key]) for r in results]) + " |")
    return "\n".join(lines)


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profiles", nargs="+", default=["demo", "shift"])
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="STAGE.PARAM=VALUE",
                    help="parameter override for every profile, as hoi run --set (repeatable)")
    ap.add_argument("--scheduler", default="processes")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", default=None, help="cache root (default: pipeline.yaml's, cache/)")
    args = ap.parse_args()
    results = [measure(p, args.sets, args.scheduler, args.workers, args.cache) for p in args.profiles]
    print(table(results))
    print(json.dumps({"bench": "generalisation", "results": results}))


if __name__ == "__main__":
    main()
