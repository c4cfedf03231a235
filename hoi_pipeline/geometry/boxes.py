"""Oriented 3D boxes: corners, containment, IoU, Cube R-CNN parameterisation, rotation error.

A box is (centre (3,), dims (3,), R (3, 3)), metres (docs/CONVENTIONS.md): ``dims`` are the full
side lengths along the box's own x, y, z axes and ``R`` maps the box frame to the camera (or
world) frame, so a point p_box in the box frame is ``R @ p_box + centre`` outside it. For an
object, the box frame is its canonical frame (Z up, front towards -Y).

Corner order (used everywhere in the project). Corner i sits at ``centre + R @ (s_i * dims / 2)``
with the signs s_i in the box frame::

    i:    0          1          2          3          4          5          6          7
    s_i: (-, -, -)  (+, -, -)  (+, +, -)  (-, +, -)  (-, -, +)  (+, -, +)  (+, +, +)  (-, +, +)

            7 -------- 6          z
           /|         /|          |  y
          4 -------- 5 |          | /
          | 3 -------|-2          |/
          |/         |/           +----- x
          0 -------- 1

Corners 0-3 are the bottom face (box z = -dims_z / 2), counter-clockwise seen from above (+z);
corners 4-7 the top face in the same order, corner i + 4 straight above corner i. The 12 edges
are :data:`BOX_EDGES`.

Array algebra here (corners, containment, allocentric/egocentric, depth and centre encodings,
rotation error, tight boxes) takes numpy arrays or torch tensors, batched over leading dims
``...``, and returns the same kind. The IoU functions are numpy-only (evaluation).
"""

import math
from typing import Literal, NamedTuple

import numpy as np
from scipy.spatial import ConvexHull

from ._backend import array_module, as_array, as_float_arrays
from .camera import backproject, project_points
from .rotation import axis_angle_to_matrix, geodesic_angle

CORNER_SIGNS = np.array(
    [
        [-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
        [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1],
    ],
    dtype=np.float64,
)
"""(8, 3) corner signs in the box frame, in the corner order of the module docstring."""

BOX_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]]
)
"""(12, 2) corner index pairs: bottom ring, top ring, then the four vertical edges."""

VIRTUAL_FOCAL = 512.0
"""Focal length in pixels of Cube R-CNN's virtual camera, which defines virtual depth."""

Symmetry = Literal["none", "z2", "z4", "zinf", "full"]
SYMMETRIES = ("none", "z2", "z4", "zinf", "full")
"""Object symmetry kinds: none; 180 deg, 90 deg or any rotation about the box z (up) axis;
full (any rotation: balls)."""


class Box(NamedTuple):
    """One oriented box; unpacks as ``centre, dims, rotation = box``.

    Attributes:
        centre: (3,) metres, outer frame.
        dims: (3,) full side lengths in metres along the box x, y, z axes, all > 0.
        rotation: (3, 3) box frame -> outer frame.
    """

    centre: np.ndarray
    dims: np.ndarray
    rotation: np.ndarray


def box_corners(centre, dims, rotation):
    """The 8 corners of boxes, in the module's corner order.

    Args:
        centre: (..., 3) metres.
        dims: (..., 3) full side lengths, metres.
        rotation: (..., 3, 3) box frame -> outer frame.

    Returns:
        (..., 8, 3) corners in the outer frame, metres.
    """
    centre, dims, rotation = as_float_arrays(centre, dims, rotation)
    offsets = as_array(CORNER_SIGNS, dims) * dims[..., None, :] / 2.0
    return centre[..., None, :] + offsets @ rotation.swapaxes(-1, -2)


def points_in_box(points, centre, dims, rotation, tolerance: float = 0.0):
    """Which points lie inside (or on) boxes.

    Args:
        points: (..., N, 3) metres, outer frame.
        centre, dims, rotation: (..., 3), (..., 3), (..., 3, 3) as in :func:`box_corners`.
        tolerance: metres the box is grown by on every side before testing.

    Returns:
        (..., N) bool.
    """
    points, centre, dims, rotation = as_float_arrays(points, centre, dims, rotation)
    local = (points - centre[..., None, :]) @ rotation
    return (abs(local) <= dims[..., None, :] / 2.0 + tolerance).all(-1)


def box_from_points(points, rotation):
    """The tightest box with a given orientation around points.

    Args:
        points: (..., N, 3) metres, outer frame, N >= 1.
        rotation: (..., 3, 3) box frame -> outer frame.

    Returns:
        centre (..., 3) and dims (..., 3), metres: the axis-aligned bounds of the points
        expressed in the box frame.
    """
    points, rotation = as_float_arrays(points, rotation)
    xp = array_module(points)
    local = points @ rotation
    low, high = xp.amin(local, -2), xp.amax(local, -2)
    centre = (((low + high) / 2.0)[..., None, :] @ rotation.swapaxes(-1, -2))[..., 0, :]
    return centre, high - low


def box_in_axis_order(reference_rotation, rotation, dims):
    """A box written with its axes in the order of another box's: the same box, its axis i the
    one of its axes most parallel to the reference's axis i, pointing the same way.

    A box has 24 (rotation, dims) descriptions (axis permutations and sign flips that keep a
    rotation). Comparing a predicted box with the GT box axis by axis (dims, or placing a shape
    through one and then the other) needs the description closest to the prediction's.

    Args:
        reference_rotation: (3, 3) the reference box's rotation, box -> outer frame.
        rotation: (3, 3) and dims (3,) m: the box to rewrite.

    Returns:
        (rotation (3, 3) float64, a proper rotation; dims (3,) float64): the permutation that
        maximises the summed |cosines| of matched axes; where the signs that make each matched
        pair point the same way do not form a rotation, the least parallel axis is turned round.
    """
    from itertools import permutations

    reference_rotation, rotation, dims = (np.asarray(x, np.float64) for x in (reference_rotation, rotation, dims))
    cos = reference_rotation.T @ rotation  # reference axis i . axis k
    order = list(max(permutations(range(3)), key=lambda m: sum(abs(cos[i, m[i]]) for i in range(3))))
    matched = cos[[0, 1, 2], order]
    out = rotation[:, order] * np.where(matched < 0, -1.0, 1.0)
    if np.linalg.det(out) < 0:
        out[:, int(np.argmin(abs(matched)))] *= -1.0
    return out, dims[order]


def box_volume(box: Box) -> float:
    """Volume of a box in cubic metres."""
    return float(np.prod(box.dims))


def _edge_crossings(corners: np.ndarray, box: Box, tolerance: float) -> np.ndarray:
    """Points where the edges of one box cross the face planes of ``box``, inside ``box``.

    Args:
        corners: (8, 3) corners of the other box, outer frame.

    Returns:
        (M, 3) points, outer frame.
    """
    local = (corners - box.centre) @ box.rotation
    start, direction = local[BOX_EDGES[:, 0]], local[BOX_EDGES[:, 1]] - local[BOX_EDGES[:, 0]]
    half = box.dims / 2.0
    planes = np.stack([-half, half])  # (2, 3): plane offsets along each box axis
    # t[e, s, k]: where edge e meets the plane at side s of axis k. Edges parallel to a plane
    # give inf/nan and are dropped by the finite test.
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (planes[None] - start[:, None, :]) / direction[:, None, :]  # (12, 2, 3)
    on_segment = np.isfinite(t) & (t >= 0.0) & (t <= 1.0)
    edge = np.nonzero(on_segment)[0]
    crossings = start[edge] + t[on_segment][:, None] * direction[edge]
    crossings = crossings[(abs(crossings) <= half + tolerance).all(-1)]
    return crossings @ box.rotation.T + box.centre


def box_intersection_volume(a: Box, b: Box) -> float:
    """Exact volume in cubic metres of the intersection of two oriented boxes.

    The intersection is a convex polytope whose vertices are box corners inside the other box
    and points where one box's edges cross the other's faces; its volume is that of their
    convex hull. Disjoint or touching boxes (a flat or empty vertex set) give 0.
    """
    a, b = (Box(*(np.asarray(x, dtype=np.float64) for x in box)) for box in (a, b))
    # Relative tolerance so that vertices on the other box's surface (touching or identical
    # boxes) count as inside despite round-off.
    tolerance = 1e-9 * max(a.dims.max(), b.dims.max())
    corners_a, corners_b = box_corners(*a), box_corners(*b)
    vertices = np.concatenate(
        [
            corners_a[points_in_box(corners_a, *b, tolerance=tolerance)],
            corners_b[points_in_box(corners_b, *a, tolerance=tolerance)],
            _edge_crossings(corners_a, b, tolerance),
            _edge_crossings(corners_b, a, tolerance),
        ]
    )
    if len(vertices) < 4:
        return 0.0
    thickness = np.linalg.svd(vertices - vertices.mean(0), compute_uv=False)[-1]
    if thickness <= tolerance:
        return 0.0
    return float(ConvexHull(vertices).volume)


def _iou_from_intersection(a: Box, b: Box, intersection: float) -> float:
    return intersection / (box_volume(a) + box_volume(b) - intersection)


def box_iou_3d(a: Box, b: Box) -> float:
    """Exact 3D intersection-over-union of two oriented boxes, in [0, 1]."""
    return _iou_from_intersection(a, b, box_intersection_volume(a, b))


def box_iou_3d_monte_carlo(a: Box, b: Box, rng: np.random.Generator, n_samples: int = 100_000):
    """Monte-Carlo estimate of :func:`box_iou_3d` (an independent check of it).

    Samples ``n_samples`` points uniformly in each box and estimates the intersection volume as
    the mean of ``fraction of a's samples in b x vol(a)`` and the same with a, b swapped; the
    error shrinks as ``1 / sqrt(n_samples)``.

    Args:
        a, b: the boxes.
        rng: the source of randomness.
        n_samples: points sampled in each box.

    Returns:
        The IoU estimate in [0, 1].
    """
    def intersection_estimate(inner: Box, outer: Box) -> float:
        local = (rng.random((n_samples, 3)) - 0.5) * np.asarray(inner.dims, dtype=np.float64)
        samples = local @ np.asarray(inner.rotation).T + inner.centre
        return points_in_box(samples, *outer).mean() * box_volume(inner)

    intersection = (intersection_estimate(a, b) + intersection_estimate(b, a)) / 2.0
    return _iou_from_intersection(a, b, intersection)


def ray_rotation(ray):
    """The rotation M(ray) that turns the optical axis (0, 0, 1) onto a viewing ray.

    The smallest such rotation: its axis is perpendicular to both (Rodrigues' formula written
    out for the z axis, so no trigonometry).

    Args:
        ray: (..., 3) any vector along the ray (e.g. a box centre, or the back-projection of
            its projected centre); z must be > -|ray| (not pointing straight backwards).

    Returns:
        (..., 3, 3) rotation matrices with ``M @ (0, 0, 1) = ray / |ray|``.
    """
    (ray,) = as_float_arrays(ray)
    xp = array_module(ray)
    unit = ray / xp.sqrt((ray * ray).sum(-1))[..., None]
    x, y, z = unit[..., 0], unit[..., 1], unit[..., 2]
    k = 1.0 / (1.0 + z)
    return xp.stack(
        [
            xp.stack([1.0 - k * x * x, -k * x * y, x], -1),
            xp.stack([-k * x * y, 1.0 - k * y * y, y], -1),
            xp.stack([-x, -y, z], -1),
        ],
        -2,
    )


def allocentric_to_egocentric(rotation_allo, ray):
    """Egocentric (camera-frame) box rotation from an allocentric one: ``M(ray) @ R_allo``.

    The allocentric rotation is the box orientation relative to the viewing ray through its
    centre (Cube R-CNN), so equal allocentric rotations look alike anywhere in the image.

    Args:
        rotation_allo: (..., 3, 3) box frame -> ray-aligned frame.
        ray: (..., 3) a vector along the ray through the box centre (see :func:`ray_rotation`).

    Returns:
        (..., 3, 3) box frame -> camera frame.
    """
    rotation_allo, ray = as_float_arrays(rotation_allo, ray)
    return ray_rotation(ray) @ rotation_allo


def egocentric_to_allocentric(rotation_ego, ray):
    """Inverse of :func:`allocentric_to_egocentric`: ``M(ray)^T @ R_ego``, same shapes."""
    rotation_ego, ray = as_float_arrays(rotation_ego, ray)
    return ray_rotation(ray).swapaxes(-1, -2) @ rotation_ego


def metric_from_virtual_depth(z_virtual, f_net):
    """Metric depth from Cube R-CNN virtual depth: ``z_metric = z_virtual * f_net / 512``.

    Args:
        z_virtual: (...) virtual depth (metres as seen by a camera of focal 512 px).
        f_net: (...) focal length in pixels at the network input resolution.

    Returns:
        (...) depth in metres along the optical axis.
    """
    return z_virtual * f_net / VIRTUAL_FOCAL


def virtual_from_metric_depth(z_metric, f_net):
    """Inverse of :func:`metric_from_virtual_depth`, same shapes."""
    return z_metric * VIRTUAL_FOCAL / f_net


def encode_box_centre(centre, K_net):
    """A box centre as Cube R-CNN regresses it: projected centre and virtual depth.

    Virtual depth depends on the network input image only (not on the original resolution or
    focal), which keeps the regression target comparable across cameras.

    Args:
        centre: (..., 3) metres, camera frame, z > 0.
        K_net: (..., 3, 3) intrinsics at the network input resolution; f_net = K_net[..., 1, 1]
            (fy: the virtual camera is defined by its vertical focal).

    Returns:
        uv (..., 2) pixels at network resolution, and z_virtual (...).
    """
    centre, K_net = as_float_arrays(centre, K_net)
    z_virtual = virtual_from_metric_depth(centre[..., 2], K_net[..., 1, 1])
    return project_points(centre, K_net), z_virtual


def decode_box_centre(uv, z_virtual, K_net):
    """Inverse of :func:`encode_box_centre`: (..., 2), (...), (..., 3, 3) -> centre (..., 3)."""
    uv, z_virtual, K_net = as_float_arrays(uv, z_virtual, K_net)
    return backproject(uv, metric_from_virtual_depth(z_virtual, K_net[..., 1, 1]), K_net)


def _angle_between(a, b):
    """Angle in radians between unit vectors (..., 3): 2 atan2(|a - b|, |a + b|), accurate at
    every angle (arccos of the dot product loses half the digits near 0 and pi)."""
    xp = array_module(a, b)
    d, s = a - b, a + b
    return 2.0 * xp.arctan2(xp.sqrt((d * d).sum(-1)), xp.sqrt((s * s).sum(-1)))


def _rotations_about_z(angles, like):
    """(K, 3, 3) rotations about z by each angle in radians."""
    axis_angles = as_array([[0.0, 0.0, angle] for angle in angles], like)
    return axis_angle_to_matrix(axis_angles)


def rotation_error_deg(rotation_pred, rotation_gt, symmetry: Symmetry = "none"):
    """Rotation error in degrees between boxes, modulo the object's symmetry.

    The error is the smallest geodesic angle between ``R_pred`` and any rotation that leaves
    the ground-truth object unchanged, ``R_gt @ S`` with S a symmetry about the box z axis:
    'none' S = I; 'z2' S in {Rz(0), Rz(180)}; 'z4' S in {Rz(k 90)}; 'zinf' any Rz (the error
    is then the angle between the two box z axes); 'full' error 0.

    Args:
        rotation_pred, rotation_gt: (..., 3, 3) box frame -> camera; leading dims broadcast.
        symmetry: one of :data:`SYMMETRIES`.

    Returns:
        (...) errors in degrees, in [0, 180].
    """
    rotation_pred, rotation_gt = as_float_arrays(rotation_pred, rotation_gt)
    xp = array_module(rotation_pred)
    if symmetry == "full":
        return xp.zeros_like(geodesic_angle(rotation_pred, rotation_gt))
    if symmetry == "zinf":
        radians = _angle_between(rotation_pred[..., :, 2], rotation_gt[..., :, 2])
    elif symmetry in ("none", "z2", "z4"):
        order = {"none": 1, "z2": 2, "z4": 4}[symmetry]
        turns = _rotations_about_z([2.0 * math.pi * k / order for k in range(order)], rotation_gt)
        errors = [geodesic_angle(rotation_pred, rotation_gt @ turn) for turn in turns]
        radians = xp.amin(xp.stack(errors, 0), 0)
    else:
        raise ValueError(f"unknown symmetry {symmetry!r}; expected one of {SYMMETRIES}")
    return radians * (180.0 / math.pi)
