"""Signed distance fields of triangle meshes on voxel grids, and shape normalisation.

Sign convention: negative inside, positive outside, metres (or the mesh's units); magnitudes
are exact Euclidean distances to the surface. Inside is decided by the fast winding number
(|w| > 1/2; Barill et al. 2018, via libigl), which stays right for meshes with holes, open tops
or self-intersections where ray parity or pseudonormals fail.

Grid (docs/CONVENTIONS.md): a cube of side ``max(box dims) * padding`` around an object box, in
the box frame, with ``resolution`` voxels per axis; SDF values sit at voxel CENTRES and array
index [i, j, k] is the point (x_i, y_j, z_k), x_i = origin_x + i * voxel_size.
"""

from dataclasses import dataclass
from typing import NamedTuple

import igl
import numpy as np

from ._backend import array_module, as_float_arrays


class MeshError(ValueError):
    """A mesh that geometry functions cannot work with."""


class EmptyMeshError(MeshError):
    """A mesh without vertices or without faces."""


class DegenerateMeshError(MeshError):
    """A mesh with non-finite vertices, out-of-range face indices, or zero surface area."""


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of each triangle: (V, 3) float, (F, 3) int -> (F,) float64, units^2."""
    v = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=-1)


def check_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Validate a triangle mesh and return it in the layout libigl wants.

    Args:
        vertices: (V, 3) float.
        faces: (F, 3) int, indices into vertices.

    Returns:
        vertices (V, 3) float64 and faces (F, 3) int64, both C-contiguous.

    Raises:
        ValueError: wrong array shapes.
        EmptyMeshError: V == 0 or F == 0.
        DegenerateMeshError: NaN/inf vertices, face indices outside [0, V), or a total area
            that is zero relative to the mesh's extent.
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(
            f"mesh needs vertices (V, 3) and triangle faces (F, 3); got {vertices.shape} "
            f"and {faces.shape}"
        )
    if len(vertices) == 0 or len(faces) == 0:
        raise EmptyMeshError(f"mesh is empty: {len(vertices)} vertices, {len(faces)} faces")
    if not np.isfinite(vertices).all():
        raise DegenerateMeshError(
            f"mesh has {int((~np.isfinite(vertices)).any(1).sum())} non-finite vertices"
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise DegenerateMeshError(
            f"face indices span [{faces.min()}, {faces.max()}] but there are {len(vertices)} "
            "vertices"
        )
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    extent = float(np.ptp(vertices, axis=0).max())
    area = float(triangle_areas(vertices, faces).sum())
    # Relative to the extent: collinear or coincident vertices give round-off-sized areas.
    if area <= 1e-12 * extent**2:
        raise DegenerateMeshError(
            f"mesh has zero surface area for its size ({area:.3g} for an extent of {extent:.3g}): collinear or "
            "coincident vertices, or a vertex far from the rest"
        )
    return vertices, faces


def signed_distance(points, vertices, faces) -> np.ndarray:
    """Signed distance from points to a triangle mesh, negative inside (fast winding number).

    Args:
        points: (N, 3) float, same frame and units as the vertices.
        vertices: (V, 3) float.
        faces: (F, 3) int.

    Returns:
        (N,) float64 distances to the nearest surface point, negative where the generalised
        winding number has |w| > 1/2.

    Raises:
        EmptyMeshError, DegenerateMeshError: see :func:`check_mesh`.
    """
    vertices, faces = check_mesh(vertices, faces)
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    # libigl returns (1 - 2|w|) * distance for this sign type: its sign is the winding-number
    # test but its magnitude is off by the winding number's approximation error (libigl PR
    # #2348). The closest points it returns are exact, so take the magnitude from them.
    scaled, _, closest, _ = igl.signed_distance(
        points, vertices, faces, sign_type=igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER
    )
    distances = np.linalg.norm(points - closest, axis=1)
    return np.where(scaled < 0.0, -distances, distances)


@dataclass(frozen=True)
class Grid:
    """A cubic grid of voxel centres, axis-aligned in the frame of ``centre`` (the box frame).

    Attributes:
        centre: (x, y, z) of the cube's centre, metres.
        side: cube side length, metres.
        resolution: voxels per axis.
    """

    centre: tuple[float, float, float]
    side: float
    resolution: int

    @property
    def voxel_size(self) -> float:
        """Edge length of one voxel in metres."""
        return self.side / self.resolution

    @property
    def origin(self) -> np.ndarray:
        """(3,) float64 position of voxel [0, 0, 0]'s centre, metres."""
        return np.asarray(self.centre, dtype=np.float64) - self.side / 2.0 + self.voxel_size / 2.0

    def points(self) -> np.ndarray:
        """(R, R, R, 3) float64 voxel centres; [i, j, k] -> (x_i, y_j, z_k), metres."""
        steps = np.arange(self.resolution) * self.voxel_size
        axes = [origin + steps for origin in self.origin]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)


def grid_around_box(dims, resolution: int, padding: float, centre=(0.0, 0.0, 0.0)) -> Grid:
    """The SDF grid of a box: a cube of side ``max(dims) * padding`` centred on the box.

    Args:
        dims: (3,) box side lengths, metres, in the box frame.
        resolution: voxels per axis.
        padding: factor >= 1 so that the surface does not touch the grid border.
        centre: (3,) the box centre in the frame the grid is expressed in (the box frame, where
            it is the origin, by default).
    """
    return Grid(
        centre=tuple(float(c) for c in centre),
        side=float(np.max(dims)) * float(padding),
        resolution=int(resolution),
    )


def box_signed_distance(points, half_extents) -> np.ndarray:
    """Exact signed distance to an axis-aligned box centred at the origin.

    Args:
        points: (..., 3) float, the box's frame, any unit.
        half_extents: (3,) half side lengths, same unit.

    Returns:
        (...) float64, negative inside (minus the distance to the nearest face), positive outside
        (Euclidean distance to the box).
    """
    q = np.abs(np.asarray(points, np.float64)) - np.asarray(half_extents, np.float64)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    return outside + np.minimum(q.max(-1), 0.0)


def truncate_sdf(sdf, tau: float):
    """SDF values clipped to [-tau, tau] (numpy array or torch tensor, any shape)."""
    return array_module(sdf).clip(sdf, -tau, tau)


class Normalisation(NamedTuple):
    """A similarity that maps a shape into a unit cube or sphere: ``p_n = (p - centre) / scale``.

    Attributes:
        centre: (3,) float64, the shape's units.
        scale: > 0, the shape's units per normalised unit.
    """

    centre: np.ndarray
    scale: float


def unit_cube_normalisation(vertices) -> Normalisation:
    """Bounding-box centre and largest side: the shape then fits [-0.5, 0.5]^3 and touches it.

    Args:
        vertices: (V, 3) float, V >= 1 with nonzero extent.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    low, high = vertices.min(0), vertices.max(0)
    return Normalisation(centre=(low + high) / 2.0, scale=float((high - low).max()))


def unit_sphere_normalisation(vertices, faces) -> Normalisation:
    """Area-weighted surface centroid and largest vertex distance from it: the shape then fits
    the unit ball and touches it (as AutoSDF / DISN normalise shapes).

    Args:
        vertices: (V, 3) float; faces: (F, 3) int (see :func:`check_mesh`).
    """
    vertices, faces = check_mesh(vertices, faces)
    areas = triangle_areas(vertices, faces)
    face_centroids = vertices[faces].mean(axis=1)
    centre = (areas[:, None] * face_centroids).sum(0) / areas.sum()
    radius = float(np.linalg.norm(vertices - centre, axis=1).max())
    return Normalisation(centre=centre, scale=radius)


def normalise_points(points, normalisation: Normalisation):
    """``(points - centre) / scale``: (..., 3) -> (..., 3), numpy or torch."""
    points, centre = as_float_arrays(points, normalisation.centre)
    return (points - centre) / normalisation.scale


def denormalise_points(points, normalisation: Normalisation):
    """Inverse of :func:`normalise_points`: ``points * scale + centre``."""
    points, centre = as_float_arrays(points, normalisation.centre)
    return points * normalisation.scale + centre
