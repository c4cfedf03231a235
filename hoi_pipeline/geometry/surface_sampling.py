"""Area-uniform surface samples of a mesh and exact nearest-neighbour distances between point
sets: what the Chamfer distance and F-score of hoi_pipeline/evaluation/chamfer.py are made of.
Units follow the points (metres in code).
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
