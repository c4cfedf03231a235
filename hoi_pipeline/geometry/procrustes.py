"""Similarity Procrustes alignment (Umeyama 1991): scale, rotation, translation.

The BEHAVE protocol aligns a reconstructed body to its ground truth with this transform and
applies the same transform to the object.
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
