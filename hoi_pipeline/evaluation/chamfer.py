"""Chamfer distance and F-score: the one implementation behind every Chamfer the pipeline reports.

Two kinds, named apart because they give different numbers:

- Point to point, the BEHAVE / CHORE protocol (score's objects and bodies, human's body metric):
  Chamfer = mean nearest-neighbour L2 distance pred -> GT + mean GT -> pred between two point
  sets (area-uniform surface samples of the two meshes), distances not squared, the two
  directions summed (CHORE recon/evaluate.py). F-score at a threshold: the harmonic mean of the
  share of pred points within the threshold of GT (precision) and of GT points within it of pred
  (recall).
- Point to mesh (encode's shape reconstructions): each direction the mean *exact* distance of
  one mesh's samples to the other mesh (libigl). It converges to the same value, but the point
  to point version sits above it by about 0.5 / sqrt(samples per m^2) per direction, ~0.6 cm per
  direction for a 1.5 m^2 chair at 10,000 samples: larger than the errors encode measures.

Normalised F-score (HDM / ProciGen's evaluation, so that numbers compare with theirs): both point
sets are expressed in units of twice the GT's largest distance from its centroid, and a point
counts when its distance is strictly below 1 %, 2 % or 5 % of that (:data:`NORMALISED_FSCORES`).
The metric F-score at 5 cm (CHORE's) counts distances up to and including the threshold.

Points and meshes are in metres and in one frame; a name ending in _m or _cm says the unit of
what it returns.

Speed: every number comes from the two arrays of nearest-neighbour distances of a pair (Chamfer,
the metric F-score and the three normalised ones: one pair of KD-tree queries), and a
:class:`PointSet` keeps its KD-tree so that a point set in several pairs (score's GT object
against the method and both baselines) builds it once. Exact: the distances are scipy's, the
same to the bit whatever the order the points are queried in.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from hoi_pipeline.geometry.surface_sampling import nearest_tree, sample_surface


class PointSet:
    """A point set and its KD-tree (geometry.surface_sampling.nearest_tree), built on first use
    and then kept for every pair the set is in.

    Queries of its points run in the tree's leaf order (neighbouring points one after the other:
    about 10 % less CPU than the samples' random order on score's pairs of 10,000 samples) and
    come back in the input order; each distance is the same to the bit as in any order.

    Args:
        points: (N, 3) float, any unit (distances come out in it).
        workers: threads of each KD-tree query (scipy's ``workers``; -1: every core).
    """

    def __init__(self, points, workers: int = 1):
        self.points = np.asarray(points, np.float64)
        self.workers = int(workers)
        self._tree = None

    def __len__(self) -> int:
        return len(self.points)

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = nearest_tree(self.points)
        return self._tree

    def distances_to(self, other: "PointSet") -> np.ndarray:
        """(N,) float64: the distance from each of these points to the nearest point of ``other``
        (its tree), in the order of ``self.points``."""
        order = self.tree.indices
        out = np.empty(len(self.points))
        out[order] = other.tree.query(self.points[order], workers=self.workers)[0]
        return out


def nearest_distances(pred, gt, gt_tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Both directions of the nearest-neighbour distances between two point sets.

    Args:
        pred: (N, 3) float points; gt: (M, 3) float points, the same units and frame.
        gt_tree: ``nearest_tree(gt)`` when the caller keeps one for several predictions.

    Returns:
        (N,) float64 distances pred -> gt and (M,) gt -> pred, the points' units.
    """
    tree = nearest_tree(gt) if gt_tree is None else gt_tree
    return tree.query(np.asarray(pred, np.float64))[0], nearest_tree(pred).query(np.asarray(gt, np.float64))[0]


def pair_distances(pred: PointSet, gt: PointSet) -> tuple[np.ndarray, np.ndarray]:
    """:func:`nearest_distances` of two kept point sets (their trees built once, reused):
    (N,) pred -> gt and (M,) gt -> pred, the points' units, the same values to the bit."""
    return pred.distances_to(gt), gt.distances_to(pred)


NORMALISED_FSCORES = {"fscore_normalised_1pct": 0.01, "fscore_normalised_2pct": 0.02, "fscore_normalised_5pct": 0.05}
"""Summary name -> threshold of the normalised F-score, in units of twice the GT's radius."""


def normalised_scale(gt) -> float:
    """Twice the largest distance of a GT point set from its centroid (the points' units): the
    unit of HDM's normalised F-score."""
    gt = np.asarray(gt, np.float64)
    return 2.0 * float(np.linalg.norm(gt - gt.mean(0), axis=1).max())


def _fscore_below(pred_to_gt: np.ndarray, gt_to_pred: np.ndarray, threshold: float) -> float:
    precision, recall = float((pred_to_gt < threshold).mean()), float((gt_to_pred < threshold).mean())
    return 0.0 if precision + recall == 0.0 else 2.0 * precision * recall / (precision + recall)


def normalised_fscores(pred_to_gt: np.ndarray, gt_to_pred: np.ndarray, scale: float) -> dict:
    """{NORMALISED_FSCORES name: F-score} from the nearest-neighbour distances (any unit) and
    :func:`normalised_scale` of the GT in that unit; strictly below each threshold (HDM)."""
    return {name: _fscore_below(pred_to_gt / scale, gt_to_pred / scale, t) for name, t in NORMALISED_FSCORES.items()}


def _chamfer(pred_to_gt: np.ndarray, gt_to_pred: np.ndarray) -> float:
    return float(pred_to_gt.mean() + gt_to_pred.mean())


def _fscore(pred_to_gt: np.ndarray, gt_to_pred: np.ndarray, threshold: float) -> float:
    precision = float((pred_to_gt <= threshold).mean())
    recall = float((gt_to_pred <= threshold).mean())
    if precision + recall == 0.0:
        return 0.0
    return 2.0 * precision * recall / (precision + recall)


def chamfer_m(pred, gt) -> float:
    """Point-to-point Chamfer distance of two point sets: mean NN distance pred -> gt + mean NN
    distance gt -> pred.

    Args:
        pred: (N, 3) float points; gt: (M, 3) float points, metres, one frame.

    Returns:
        The Chamfer distance in metres (the points' units).
    """
    return _chamfer(*nearest_distances(pred, gt))


def fscore_at(pred, gt, threshold_m: float) -> float:
    """F-score of two point sets at a distance threshold: the harmonic mean of precision (share of
    pred points within ``threshold_m`` of gt) and recall (share of gt points within it of pred).

    Args:
        pred: (N, 3) float; gt: (M, 3) float; threshold_m: distance, metres (the points' units).

    Returns:
        F-score in [0, 1] (0 when precision and recall are both 0).
    """
    return _fscore(*nearest_distances(pred, gt), threshold_m)


def pair_numbers(pred_to_gt: np.ndarray, gt_to_pred: np.ndarray, threshold_m: float, gt_scale: float) -> dict:
    """Every number of a pair from its two arrays of nearest-neighbour distances (metres):
    {"chamfer_cm", "fscore" (at ``threshold_m``, metres), each NORMALISED_FSCORES name (in units
    of ``gt_scale`` = :func:`normalised_scale` of the GT, metres)}."""
    return {"chamfer_cm": 100.0 * _chamfer(pred_to_gt, gt_to_pred), "fscore": _fscore(pred_to_gt, gt_to_pred, threshold_m),
            **normalised_fscores(pred_to_gt, gt_to_pred, gt_scale)}


def chamfer_cm_below(pred: PointSet, gt: PointSet, bound_cm: float, chunks: int = 8) -> float | None:
    """:func:`chamfer_m` of two kept point sets in centimetres, or None as soon as it is certain
    to be at least ``bound_cm`` (score's oracle, the best of S samples: a sample that cannot beat
    the best so far needs no more queries).

    Every distance is >= 0, so any partial sum is a lower bound of the Chamfer. pred -> gt is
    queried whole; gt -> pred in ``chunks`` parts, each a spread share of gt (every ``chunks``-th
    run of 64 points in its tree's leaf order: fair shares of the whole, each queried in
    neighbouring order), and the query stops when the sum so far reaches the bound. A Chamfer
    returned is the same float as :func:`chamfer_m` gives (the means of the full arrays); the
    bound is compared with the running sums, whose rounding differs from the means' by ~1e-16
    relative. Points: (N, 3) and (M, 3), metres.
    """
    pred_to_gt = pred.distances_to(gt)
    first = 100.0 * float(pred_to_gt.mean())
    if first >= bound_cm:
        return None
    order, n = gt.tree.indices, len(gt)
    runs = (np.arange(n) // 64) % chunks
    gt_to_pred, partial = np.empty(n), 0.0
    for c in range(chunks):
        part = order[runs == c]
        gt_to_pred[part] = pred.tree.query(gt.points[part], workers=gt.workers)[0]
        partial += float(gt_to_pred[part].sum())
        if first + 100.0 * partial / n >= bound_cm:
            return None
    return 100.0 * _chamfer(pred_to_gt, gt_to_pred)


def chamfer_cm_and_fscore(pred, gt, threshold_m: float, gt_tree: cKDTree | None = None,
                          gt_scale: float | None = None) -> dict:
    """:func:`chamfer_m` in centimetres, :func:`fscore_at` and the normalised F-scores of two
    point sets, from one set of nearest-neighbour queries.

    Args:
        pred: (N, 3) float; gt: (M, 3) float, metres, one frame; threshold_m: metres.
        gt_tree: ``nearest_tree(gt)``, gt_scale: ``normalised_scale(gt)``, when the caller keeps
            them for several predictions.

    Returns:
        {"chamfer_cm": float, "fscore": float in [0, 1], and each NORMALISED_FSCORES name}.
    """
    pred_to_gt, gt_to_pred = nearest_distances(pred, gt, gt_tree)
    return pair_numbers(pred_to_gt, gt_to_pred, threshold_m, normalised_scale(gt) if gt_scale is None else gt_scale)


def point_to_mesh_chamfer_cm(pred_vertices, pred_faces, gt_vertices, gt_faces, n_samples: int,
                             rng: np.random.Generator) -> float:
    """Point-to-mesh Chamfer distance of two meshes in centimetres: ``mean_{p ~ pred} d(p, GT) +
    mean_{q ~ GT} d(q, pred)`` with ``n_samples`` area-uniform samples per surface (the
    prediction's drawn first from ``rng``) and d the exact distance to the other mesh.

    Args:
        pred_vertices (V, 3), pred_faces (F, 3); gt_vertices (V', 3), gt_faces (F', 3): metres,
            one frame.

    Raises:
        EmptyMeshError, DegenerateMeshError: for an unusable mesh.
    """
    from hoi_pipeline.geometry.sdf import signed_distance

    p = sample_surface(pred_vertices, pred_faces, n_samples, rng)
    q = sample_surface(gt_vertices, gt_faces, n_samples, rng)
    return 100.0 * _chamfer(np.abs(signed_distance(p, gt_vertices, gt_faces)),
                            np.abs(signed_distance(q, pred_vertices, pred_faces)))
