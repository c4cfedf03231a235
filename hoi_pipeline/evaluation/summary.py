"""Summaries over frames of the BEHAVE protocol's numbers (evaluation/behave_protocol.py): mean and
std, by visibility (the paper's Table 2 bins) and by category; failed frames counted apart.

score's summary (its keys in stages/score.py's docstring) is :func:`score_summary` of the
per-frame rows of :func:`frame_rows`.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Iterable, Sequence

import numpy as np

from hoi_pipeline.evaluation.chamfer import NORMALISED_FSCORES

VISIBILITY_SPLIT = 0.3  # Table 2's bins: visibility >= 0.3 and < 0.3


def mean_std(values: Sequence[float]) -> dict:
    """{"mean", "std", "n"} of the finite values (None counts as missing); mean and std None if none."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], np.float64)
    if v.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std()), "n": int(v.size)}


def summarise(rows: Iterable[dict], metric: str = "chamfer_cm") -> dict:
    """Mean and std of a metric over frames, also split by visibility (>= 0.3, < 0.3) and by
    category. Each row has ``metric``, ``visibility`` and ``category`` (a name); rows whose
    metric is None (a failed reconstruction) count as failures and are reported apart."""
    rows = list(rows)
    ok = [r for r in rows if r.get(metric) is not None]
    by_category = defaultdict(list)
    for r in ok:
        by_category[r["category"]].append(r[metric])
    out = mean_std([r[metric] for r in ok])
    out["vis_ge_30"] = mean_std([r[metric] for r in ok if r["visibility"] >= VISIBILITY_SPLIT])["mean"]
    out["vis_lt_30"] = mean_std([r[metric] for r in ok if r["visibility"] < VISIBILITY_SPLIT])["mean"]
    out["failed"] = len(rows) - len(ok)
    out["by_category"] = {c: mean_std(v) for c, v in sorted(by_category.items())}
    return out


def frame_rows(results: list[dict], categories: Sequence[str], visibility: np.ndarray) -> list[dict]:
    """score's per-frame rows: {"frame", "category" (a name), "visibility", then the numbers of
    evaluation.frame_scores.score_frame} for frame i = results[i].

    Args:
        results: score_frame's dicts, one per frame; categories: (N,) category names;
        visibility: (N,) float, the visible share of each frame's object.
    """
    return [{"frame": i, "category": categories[i], "visibility": float(visibility[i]), **r}
            for i, r in enumerate(results)]


def summarise_method(rows: list[dict], prefix: str, fscore_key: str) -> dict:
    """{"chamfer_cm": :func:`summarise` plus "vis_ge_30_stats" and "vis_lt_30_stats" (mean_std of
    each visibility bin), ``fscore_key``: the mean F-score} of one method's numbers in score's
    rows (``<prefix>_chamfer_cm``, ``<prefix>_fscore``; NaN: failed)."""
    rs = [{"category": r["category"], "visibility": r["visibility"],
           "chamfer_cm": None if not np.isfinite(r[f"{prefix}_chamfer_cm"]) else r[f"{prefix}_chamfer_cm"]}
          for r in rows]
    s = summarise(rs)
    for name, cond in (("vis_ge_30_stats", lambda v: v >= VISIBILITY_SPLIT),
                       ("vis_lt_30_stats", lambda v: v < VISIBILITY_SPLIT)):
        s[name] = mean_std([r["chamfer_cm"] for r in rs if r["chamfer_cm"] is not None and cond(r["visibility"])])
    f = mean_std([r[f"{prefix}_fscore"] for r in rows])
    out = {"chamfer_cm": s, fscore_key: f["mean"]}
    for name in NORMALISED_FSCORES:  # the object methods' (HDM's normalised F-score), not the body's
        if rows and f"{prefix}_{name}" in rows[0]:
            out[name] = mean_std([r[f"{prefix}_{name}"] for r in rows])["mean"]
    return out


def fscore_key(threshold_m: float) -> str:
    """The summary's name of the mean F-score at ``threshold_m`` metres: fscore_5cm at 0.05."""
    return f"fscore_{round(threshold_m * 100)}cm"


def score_summary(rows: list[dict], split: str, box_mode: str, samples: int, body_alignment: str,
                  threshold_m: float) -> dict:
    """score's summary of its per-frame rows (:func:`frame_rows`): split, box_mode, n, samples
    (decode's S), body_alignment, the methods (object, with the best of S samples when S > 1;
    human; baselines box and category_mean), failed_frames (frames without an object Chamfer)
    and frames_by_visibility (the frames in each bin of Table 2)."""
    key = fscore_key(threshold_m)
    obj = summarise_method(rows, "object", key)
    if samples > 1:
        obj["oracle_chamfer_cm"] = mean_std([r["object_oracle_chamfer_cm"] for r in rows])
    visible = sum(r["visibility"] >= VISIBILITY_SPLIT for r in rows)
    return {"split": split, "box_mode": box_mode, "n": len(rows), "samples": int(samples),
            "body_alignment": body_alignment, "object": obj, "human": summarise_method(rows, "human", key),
            "baselines": {"box": summarise_method(rows, "box", key),
                          "category_mean": summarise_method(rows, "category_mean", key)},
            "failed_frames": int(sum(not np.isfinite(r["object_chamfer_cm"]) for r in rows)),
            "frames_by_visibility": {"all": len(rows), "vis_ge_30": int(visible), "vis_lt_30": int(len(rows) - visible)}}
