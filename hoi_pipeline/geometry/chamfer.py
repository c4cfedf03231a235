"""Surface sampling and point-set distances: Chamfer and F-score (BEHAVE / CHORE protocol).

Chamfer here is mean nearest-neighbour L2 distance pred -> GT plus mean GT -> pred: distances
not squared, the two directions summed (CHORE recon/evaluate.py). Units follow the points
(metres in code; reports convert to cm).
"""

import numpy as np
from scipy.spatial import cKDTree

from .sdf import check_mesh, triangle_areas


def sample_surface(vertices, faces, n_samples: int, rng: np.random.Generator) -> np.ndarray:
    """Points uniformly distributed over a mesh's surface area.

    Each sample picks a triangle with probability proportional to its area, then a uniform
    point in it (barycentric coordinates from the square-root trick).

    Args:
        vertices: (V, 3) float; faces: (F, 3) int.
        n_samples: number of points.
        rng: the source of randomness (same seed -> same points).

    Returns:
        (n_samples, 3) float64 points on the surface, the vertices' units.

    Raises:
        EmptyMeshError, DegenerateMeshError: see :func:`hoi_pipeline.geometry.sdf.check_mesh`.
    """
    vertices, faces = check_mesh(vertices, faces)
    cumulative_area = np.cumsum(triangle_areas(vertices, faces))
    # side="right" never picks a zero-area triangle (its cumulative value equals its
    # predecessor's), and the clip guards the last bin against round-off at the top end.
    chosen = np.searchsorted(cumulative_area, rng.random(n_samples) * cumulative_area[-1], "right")
    triangles = vertices[faces[np.minimum(chosen, len(faces) - 1)]]
    r1, r2 = np.sqrt(rng.random(n_samples))[:, None], rng.random(n_samples)[:, None]
    return (
        (1.0 - r1) * triangles[:, 0]
        + r1 * (1.0 - r2) * triangles[:, 1]
        + r1 * r2 * triangles[:, 2]
    )


def nearest_tree(points) -> cKDTree:
    """A KD-tree over (M, D) points for exact nearest-neighbour queries.

    Larger leaves and uncompacted node boxes: the exact same distances as scipy's defaults
    (tested), 1.85x faster over the demo's pairs of 10,000 surface samples, whose reconstructions
    lie some centimetres off their GT (bench/chamfer.py; docs/reconstruction.md).
    """
    return cKDTree(np.asarray(points, dtype=np.float64), leafsize=64, compact_nodes=False)


def nearest_neighbour_distances(query, reference) -> np.ndarray:
    """Distance from each query point to its nearest reference point.

    Args:
        query: (N, D) float; reference: (M, D) float, M >= 1.

    Returns:
        (N,) float64 L2 distances, the points' units.
    """
    distances, _ = nearest_tree(reference).query(np.asarray(query, dtype=np.float64))
    return distances


def _both_directions(pred, gt) -> tuple[np.ndarray, np.ndarray]:
    return nearest_neighbour_distances(pred, gt), nearest_neighbour_distances(gt, pred)


def chamfer_distance(pred, gt) -> float:
    """Two-way Chamfer distance: mean NN distance pred -> gt + mean NN distance gt -> pred.

    Args:
        pred: (N, 3) float points; gt: (M, 3) float points (same units and frame).

    Returns:
        Chamfer distance in the points' units (L2 distances, not squared, summed).
    """
    pred_to_gt, gt_to_pred = _both_directions(pred, gt)
    return float(pred_to_gt.mean() + gt_to_pred.mean())


def f_score(pred, gt, threshold: float) -> float:
    """F-score at a distance threshold: harmonic mean of precision and recall.

    Precision is the fraction of pred points within ``threshold`` of gt, recall the fraction of
    gt points within ``threshold`` of pred.

    Args:
        pred: (N, 3) float; gt: (M, 3) float; threshold: distance, the points' units.

    Returns:
        F-score in [0, 1] (0 when precision and recall are both 0).
    """
    pred_to_gt, gt_to_pred = _both_directions(pred, gt)
    precision = float((pred_to_gt <= threshold).mean())
    recall = float((gt_to_pred <= threshold).mean())
    if precision + recall == 0.0:
        return 0.0
    return 2.0 * precision * recall / (precision + recall)
