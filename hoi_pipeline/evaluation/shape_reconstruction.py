"""How well the shape prior reconstructs the shapes table (encode's summary): occupancy IoU and
point-to-mesh Chamfer (cm) of every shape's decoded codes (shape_prior.sdf_prior.
reconstruction_metrics), and the codebook's usage, per split and per category."""

from __future__ import annotations

import numpy as np

TEST_SPLIT = 2  # data.schema.SHAPE_SPLITS["test"]


def nanmean(a) -> float | None:
    """The mean of the finite values of ``a``, None when it has none."""
    a = np.asarray(a, np.float64)
    return float(np.nanmean(a)) if np.isfinite(a).any() else None


def split_stats(codes, iou, chamfer_cm, ok, sel, n_codes: int) -> dict:
    """Numbers of the shapes ``sel`` (S,) bool: n, n_failed (no grid), IoU and Chamfer means and
    medians over those with a grid, n_no_surface, and sdf_prior.codebook_stats of their codes.

    Args:
        codes: (S, k, k, k) int; iou, chamfer_cm: (S,) float (NaN: not measured); ok: (S,) bool,
            the shape has a grid; n_codes: the codebook's size.
    """
    from hoi_pipeline.shape_prior.sdf_prior import codebook_stats

    good = sel & ok
    st = codebook_stats(codes[good], n_codes) if good.any() else \
        {"codes_used": 0, "codebook_size": n_codes, "usage": 0.0, "perplexity": None}
    i, c = iou[good].astype(np.float64), chamfer_cm[good].astype(np.float64)
    return {"n": int(sel.sum()), "n_failed": int((sel & ~ok).sum()),
            "iou_mean": nanmean(i), "iou_median": float(np.nanmedian(i)) if np.isfinite(i).any() else None,
            "chamfer_cm_mean": nanmean(c),
            "chamfer_cm_median": float(np.nanmedian(c)) if np.isfinite(c).any() else None,
            "n_no_surface": int(np.isnan(c).sum()), **st}


def encode_summary(codes, iou, chamfer_cm, ok, split, category, n_codes: int, split_names: dict) -> dict:
    """encode's summary: the test split's :func:`split_stats` (all zeros without test shapes),
    its means per category (by_category), split: "test", and every split's under "splits".

    Args:
        codes, iou, chamfer_cm, ok: as :func:`split_stats`; split, category: (S,) ints of the
            shapes table; split_names: {split id: name} (data.schema.SHAPE_SPLITS inverted).
    """
    from hoi_pipeline.data.categories import CATEGORIES

    stats = {name: split_stats(codes, iou, chamfer_cm, ok, split == s, n_codes)
             for s, name in split_names.items() if (split == s).any()}
    summary = dict(stats.get("test") or split_stats(codes, iou, chamfer_cm, ok, np.zeros(len(ok), bool), n_codes))
    test = split == TEST_SPLIT
    summary["by_category"] = {
        (CATEGORIES[c].name if 0 <= c < len(CATEGORIES) else str(c)):
            {"n": int((test & (category == c)).sum()),
             "iou_mean": nanmean(iou[test & (category == c)]),
             "chamfer_cm_mean": nanmean(chamfer_cm[test & (category == c)])}
        for c in np.unique(category[test]).tolist()}
    summary["split"] = "test"
    summary["splits"] = stats
    return summary
