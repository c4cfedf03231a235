"""Rotation representations: 6D (Zhou et al. 2019), axis-angle, matrices, geodesic angle.

Every function but :func:`mean_rotation` and :func:`heading_angle` (numpy only) takes numpy arrays or torch tensors
(batched over any leading dims ``...``), returns the same kind with the same float dtype and
device, and is differentiable under torch autograd (including at the identity rotation).

Rotation matrices act on column vectors: ``x' = R @ x``. Angles are in radians.

6D layout: the first two COLUMNS of the matrix, concatenated: ``d6 = [R[:, 0], R[:, 1]]``
(Zhou et al., "On the Continuity of Rotation Representations in Neural Networks", CVPR 2019).
"""

from ._backend import array_module, as_array, as_float_array, as_float_arrays

# Below this squared angle the axis-angle coefficients switch to their Taylor series, whose
# truncation error (theta^4 / 120) is then far under float64 round-off.
_SMALL_ANGLE_SQ = 1e-6
# Squared norms are clipped here (before the square root, whose gradient is infinite at 0) so
# that normalising or differentiating never divides by zero; 1e-30 is a normal float32.
_TINY_SQ = 1e-30


def _norm(x):
    """Euclidean norm over the last axis, at least 1e-15: (..., n) -> (...)."""
    xp = array_module(x)
    return xp.sqrt(xp.clip((x * x).sum(-1), _TINY_SQ, None))


def _normalise(x):
    return x / _norm(x)[..., None]


def _cross(a, b):
    """Cross product over the last axis: (..., 3), (..., 3) -> (..., 3)."""
    xp = array_module(a, b)
    return xp.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        -1,
    )


def rotation_6d_to_matrix(d6):
    """Rotation matrices from 6D vectors by Gram-Schmidt.

    Args:
        d6: (..., 6) float; two 3-vectors, any lengths, not parallel.

    Returns:
        (..., 3, 3) rotation matrices (det +1) whose first column is ``d6[..., :3]``
        normalised and whose second column lies in the plane of the two 3-vectors.
    """
    d6 = as_float_array(d6)
    b1 = _normalise(d6[..., 0:3])
    a2 = d6[..., 3:6]
    b2 = _normalise(a2 - (b1 * a2).sum(-1)[..., None] * b1)
    b3 = _cross(b1, b2)
    return array_module(d6).stack([b1, b2, b3], -1)


def matrix_to_rotation_6d(matrix):
    """6D vectors of rotation matrices: (..., 3, 3) -> (..., 6), the first two columns.

    Inverse of :func:`rotation_6d_to_matrix` on rotation matrices.
    """
    matrix = as_float_array(matrix)
    return array_module(matrix).concatenate([matrix[..., :, 0], matrix[..., :, 1]], -1)


def axis_angle_to_matrix(axis_angle):
    """Rotation matrices from axis-angle vectors (Rodrigues' formula).

    Args:
        axis_angle: (..., 3) float; direction = rotation axis (right-hand rule), norm = angle in
            radians.

    Returns:
        (..., 3, 3) rotation matrices. The zero vector gives the identity.
    """
    axis_angle = as_float_array(axis_angle)
    xp = array_module(axis_angle)
    theta_sq = (axis_angle * axis_angle).sum(-1)
    small = theta_sq < _SMALL_ANGLE_SQ
    # The exact branch is evaluated everywhere by `where`; feeding it a harmless angle where it
    # is not used keeps its gradient finite at theta = 0.
    theta = xp.sqrt(xp.where(small, 1.0, theta_sq))
    sin_over_theta = xp.where(small, 1.0 - theta_sq / 6.0, xp.sin(theta) / theta)
    # 1 - cos = 2 sin^2(theta/2) avoids cancellation for small angles.
    one_minus_cos_over_theta_sq = xp.where(
        small, 0.5 - theta_sq / 24.0, 2.0 * xp.sin(theta / 2.0) ** 2 / theta**2
    )
    x, y, z = axis_angle[..., 0], axis_angle[..., 1], axis_angle[..., 2]
    zero = xp.zeros_like(x)
    skew = xp.stack(
        [
            xp.stack([zero, -z, y], -1),
            xp.stack([z, zero, -x], -1),
            xp.stack([-y, x, zero], -1),
        ],
        -2,
    )
    identity = as_array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], axis_angle)
    return (
        identity
        + sin_over_theta[..., None, None] * skew
        + one_minus_cos_over_theta_sq[..., None, None] * (skew @ skew)
    )


def geodesic_angle(rotation_a, rotation_b):
    """Angle of the relative rotation ``R_a^T R_b``, in radians in [0, pi].

    Uses ``atan2(|sin|, cos)`` from the antisymmetric part and the trace of the relative
    rotation, which stays accurate near 0 and pi where ``arccos((tr - 1) / 2)`` loses digits
    and has an infinite gradient.

    Args:
        rotation_a: (..., 3, 3) rotation matrices.
        rotation_b: (..., 3, 3) rotation matrices; leading dims broadcast with ``rotation_a``.

    Returns:
        (...) angles in radians.
    """
    rotation_a, rotation_b = as_float_arrays(rotation_a, rotation_b)
    xp = array_module(rotation_a, rotation_b)
    relative = rotation_a.swapaxes(-1, -2) @ rotation_b
    cos = (relative[..., 0, 0] + relative[..., 1, 1] + relative[..., 2, 2] - 1.0) / 2.0
    sin_x2 = xp.stack(
        [
            relative[..., 2, 1] - relative[..., 1, 2],
            relative[..., 0, 2] - relative[..., 2, 0],
            relative[..., 1, 0] - relative[..., 0, 1],
        ],
        -1,
    )
    sin = _norm(sin_x2) / 2.0
    return xp.arctan2(sin, cos)


def mean_rotation(rotation_a, rotation_b):
    """The rotation nearest (Frobenius) to the mean of two rotations: the chordal L2 mean,
    symmetric in a and b. numpy only (SVD).

    Args:
        rotation_a, rotation_b: (..., 3, 3) rotation matrices.

    Returns:
        (..., 3, 3) float64 rotation matrices.
    """
    import numpy as np

    U, _, Vt = np.linalg.svd(0.5 * (np.asarray(rotation_a, np.float64) + np.asarray(rotation_b, np.float64)))
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def heading_angle(forward_a, forward_b, up):
    """Signed angle about ``up`` that turns direction a's heading onto b's: both projected
    perpendicular to ``up`` first (a person's or a box's facing, about the vertical). numpy only.

    Args:
        forward_a, forward_b: (..., 3) directions (any length > 0 off the up axis).
        up: (..., 3) unit axis.

    Returns:
        (...,) float64 radians in (-pi, pi], positive counter-clockwise seen from the tip of ``up``.
    """
    import numpy as np

    up = np.asarray(up, np.float64)

    def horizontal(v):
        v = np.asarray(v, np.float64)
        v = v - (v * up).sum(-1, keepdims=True) * up
        return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)

    a, b = horizontal(forward_a), horizontal(forward_b)
    return np.arctan2((np.cross(a, b) * up).sum(-1), (a * b).sum(-1))
