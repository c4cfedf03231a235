"""Similarity Procrustes alignment (Umeyama 1991): scale, rotation, translation.

The BEHAVE protocol aligns a reconstructed body to its ground truth with this transform and
applies the same transform to the object. When the two bodies have no vertex correspondence
(an Anny reconstruction against a BEHAVE SMPL fit), :func:`similarity_icp` finds the
similarity from the two surfaces instead.
"""

from typing import NamedTuple

import numpy as np

from ._backend import as_float_arrays


class Similarity(NamedTuple):
    """``x' = scale * rotation @ x + translation``.

    Attributes:
        scale: > 0, unitless.
        rotation: (3, 3) float64, det +1.
        translation: (3,) float64, the target's units.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray


def similarity_procrustes(source, target) -> Similarity:
    """The similarity that best maps corresponding source points onto target points.

    Minimises ``sum_i |target_i - (s R source_i + t)|^2`` in closed form (Umeyama), with R a
    proper rotation even when the best orthogonal fit would be a reflection.

    Args:
        source: (N, 3) float points; target: (N, 3) float, row i corresponding to source row i.

    Returns:
        The :class:`Similarity` from source to target.

    Raises:
        ValueError: mismatched shapes, or all source points coincide (no scale or rotation).
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 3:
        raise ValueError(f"need two (N, 3) point sets; got {source.shape} and {target.shape}")
    source_mean, target_mean = source.mean(0), target.mean(0)
    source_centred, target_centred = source - source_mean, target - target_mean
    source_variance = (source_centred**2).sum() / len(source)
    if source_variance <= 1e-24 * max(1.0, float(np.abs(source).max()) ** 2):
        raise ValueError("source points all coincide: the similarity is undefined")
    covariance = target_centred.T @ source_centred / len(source)
    u, singular_values, vt = np.linalg.svd(covariance)
    # U and V are orthogonal (det +-1): flip the weakest axis if U V^T is a reflection, which
    # gives the closest proper rotation.
    signs = np.array([1.0, 1.0, np.sign(np.linalg.det(u) * np.linalg.det(vt))])
    rotation = (u * signs) @ vt
    scale = float((singular_values * signs).sum() / source_variance)
    return Similarity(scale, rotation, target_mean - scale * rotation @ source_mean)


def apply_similarity(points, transform: Similarity):
    """``scale * R @ p + t`` for each point: (..., 3) -> (..., 3), numpy or torch."""
    points, rotation, translation = as_float_arrays(
        points, transform.rotation, transform.translation
    )
    return transform.scale * points @ rotation.swapaxes(-1, -2) + translation


def similarity_icp(source, target, iterations: int = 50, tolerance: float = 1e-7) -> Similarity:
    """The similarity that best maps a point cloud onto another without correspondences
    (iterative closest point with scale, symmetric pairs).

    Starts from the similarity that matches the clouds' centroids and RMS radii (no rotation:
    both clouds are expected in the same frame, roughly aligned, as a reconstruction and its
    GT in one camera frame). Each iteration pairs every transformed source point with its
    nearest target point and every target point with its nearest transformed source point,
    then solves :func:`similarity_procrustes` over both sets of pairs: the two directions keep
    the scale from collapsing onto part of the target, as one-sided ICP with scale can. Stops
    when the transform moves no point by more than ``tolerance`` times the target's RMS radius.

    Args:
        source: (N, 3) float points; target: (M, 3) float points, any N and M >= 3.
        iterations: the most ICP iterations.
        tolerance: convergence threshold, relative to the target's RMS radius.

    Returns:
        The :class:`Similarity` from source to target (a local optimum near the start).

    Raises:
        ValueError: not (N, 3) arrays, or all source points coincide.
    """
    from scipy.spatial import cKDTree

    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if source.ndim != 2 or target.ndim != 2 or source.shape[1] != 3 or target.shape[1] != 3:
        raise ValueError(f"need two (N, 3) point sets; got {source.shape} and {target.shape}")
    source_mean, target_mean = source.mean(0), target.mean(0)
    source_radius = np.sqrt(((source - source_mean) ** 2).sum(1).mean())
    target_radius = np.sqrt(((target - target_mean) ** 2).sum(1).mean())
    if source_radius <= 1e-12 * max(1.0, float(np.abs(source).max())):
        raise ValueError("source points all coincide: the similarity is undefined")
    scale = target_radius / source_radius
    transform = Similarity(scale, np.eye(3), target_mean - scale * source_mean)
    target_tree = cKDTree(target)
    moved = apply_similarity(source, transform)
    for _ in range(iterations):
        to_target = target_tree.query(moved)[1]                 # source i -> its nearest target
        to_source = cKDTree(moved).query(target)[1]             # target j -> its nearest source
        transform = similarity_procrustes(np.concatenate([source, source[to_source]]),
                                          np.concatenate([target[to_target], target]))
        previous, moved = moved, apply_similarity(source, transform)
        if np.abs(moved - previous).max() <= tolerance * target_radius:
            break
    return transform
