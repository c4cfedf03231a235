"""Meshes from SDF grids by marching cubes (scikit-image)."""

import numpy as np
from skimage.measure import marching_cubes

from .sdf import Grid


class NoSurfaceError(ValueError):
    """An SDF grid without a crossing of the iso-level, so there is no surface to extract."""


def sdf_to_mesh(sdf: np.ndarray, level: float, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """The iso-surface ``sdf == level`` as a triangle mesh in the grid's metric frame.

    Args:
        sdf: (R, R, R) float SDF at the voxel centres of ``grid`` (negative inside), index
            [i, j, k] <-> (x_i, y_j, z_k).
        level: iso-level in the SDF's units (0 for the surface; AutoSDF uses 0.02).
        grid: the grid the values sit on; R must equal ``grid.resolution``.

    Returns:
        vertices (V, 3) float64 in metres, in the frame of ``grid.centre`` (the box frame), and
        faces (F, 3) int64, wound counter-clockwise seen from outside (normals point towards
        increasing SDF).

    Raises:
        ValueError: ``sdf`` is not a (R, R, R) grid matching ``grid``.
        NoSurfaceError: ``sdf`` has NaN values or never crosses ``level``.
    """
    sdf = np.asarray(sdf)
    expected = (grid.resolution,) * 3
    if sdf.shape != expected:
        raise ValueError(f"sdf has shape {sdf.shape}; the grid needs {expected}")
    if np.isnan(sdf).any():
        raise NoSurfaceError(f"sdf has {int(np.isnan(sdf).sum())} NaN values")
    low, high = float(sdf.min()), float(sdf.max())
    if not low < level < high:
        raise NoSurfaceError(f"sdf spans [{low:.4g}, {high:.4g}]: no crossing of level {level}")
    spacing = (grid.voxel_size,) * 3
    # scikit-image's default winding ("descent") is the outward one for an SDF that grows
    # outwards; tests/geometry/test_meshing.py checks it by the sign of the enclosed volume.
    vertices, faces, _, _ = marching_cubes(
        sdf, level=level, spacing=spacing, gradient_direction="descent", allow_degenerate=False
    )
    return vertices.astype(np.float64) + grid.origin, faces.astype(np.int64)
