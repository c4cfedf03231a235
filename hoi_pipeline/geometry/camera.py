"""Pinhole camera: projection, back-projection, intrinsics under resize/crop, look-at extrinsics.

Frames (docs/CONVENTIONS.md): camera is OpenCV (x right, y down, z forward), metres; world is
Z up. Extrinsics map world to camera: ``x_cam = R_cw @ x_world + t_cw``.

Pixel convention: image coordinates (u, v) are in pixels with the CENTRE of the pixel in column
i, row j at (u, v) = (i, j) (OpenCV). Intrinsics K (3, 3) = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
map camera points to these coordinates. Under this convention resizing an image by s maps
u -> s (u + 0.5) - 0.5, which is what cv2.resize, PIL and torch's ``interpolate(...,
align_corners=False)`` do to pixel centres.

Functions on points and intrinsics accept numpy arrays or torch tensors (same kind out) and
broadcast: K's leading dims broadcast against the points' leading dims without their last axis,
e.g. points (B, N, 3) with per-image K needs K[:, None] of shape (B, 1, 3, 3).
"""

import numpy as np

from ._backend import array_module, as_array, as_float_array, as_float_arrays

# BEHAVE Kinect camera k1, colour intrinsics at its native 2048 x 1536 (BEHAVE calibs).
BEHAVE_IMAGE_SIZE = (2048, 1536)
BEHAVE_K1 = {"fx": 979.784, "fy": 979.840, "cx": 1018.952, "cy": 779.486}


def intrinsics_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """K (3, 3) float64 from focal lengths and principal point, all in pixels."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def _focal_and_centre(K):
    """(fx, fy) and (cx, cy) of K (..., 3, 3), each (..., 2)."""
    return K[..., [0, 1], [0, 1]], K[..., [0, 1], [2, 2]]


def project_points(points, K):
    """Pixel coordinates of camera-frame points.

    Args:
        points: (..., 3) float, camera frame, metres; z must be > 0 (not checked: points behind
            the camera project through the centre, mirrored).
        K: (..., 3, 3) intrinsics, pixels.

    Returns:
        (..., 2) (u, v) in pixels.
    """
    points, K = as_float_arrays(points, K)
    focal, centre = _focal_and_centre(K)
    return focal * points[..., :2] / points[..., 2:3] + centre


def backproject(uv, depth, K):
    """Camera-frame points at given depths along the rays through pixels.

    ``X = z (u - cx) / fx, Y = z (v - cy) / fy, Z = z``.

    Args:
        uv: (..., 2) pixel coordinates.
        depth: (...) z in metres (distance along the optical axis, not along the ray).
        K: (..., 3, 3) intrinsics, pixels.

    Returns:
        (..., 3) points in metres, camera frame.
    """
    uv, depth, K = as_float_arrays(uv, depth, K)
    xp = array_module(uv)
    focal, centre = _focal_and_centre(K)
    xy = depth[..., None] * (uv - centre) / focal
    return xp.concatenate([xy, xp.broadcast_to(depth[..., None], xy[..., :1].shape)], -1)


def pixel_rays(K: np.ndarray, height: int, width: int, dtype=np.float32) -> np.ndarray:
    """Per-pixel ray channels ((u - cx) / fx, (v - cy) / fy) at pixel centres.

    Args:
        K: (3, 3) intrinsics of the image, pixels.
        height, width: image size in pixels.
        dtype: output dtype.

    Returns:
        (2, height, width) array: channel 0 = (u - cx) / fx varies along columns, channel 1 =
        (v - cy) / fy along rows; unitless (x / z and y / z of the ray).
    """
    (fx, fy), (cx, cy) = _focal_and_centre(np.asarray(K, dtype=np.float64))
    rays_x = (np.arange(width) - cx) / fx
    rays_y = (np.arange(height) - cy) / fy
    rays = np.stack(
        [np.broadcast_to(rays_x[None, :], (height, width)),
         np.broadcast_to(rays_y[:, None], (height, width))]
    )
    return rays.astype(dtype)


def resize_intrinsics(K, old_size, new_size):
    """Intrinsics of an image resized (possibly anisotropically) from old_size to new_size.

    Args:
        K: (..., 3, 3) intrinsics of the original image, pixels.
        old_size, new_size: (width, height) in pixels.

    Returns:
        (..., 3, 3) intrinsics of the resized image: f' = s f, c' = s (c + 0.5) - 0.5 per axis
        with s = new / old (see the pixel convention in the module docstring).
    """
    K = as_float_array(K)
    sx, sy = new_size[0] / old_size[0], new_size[1] / old_size[1]
    pixel_map = [[sx, 0.0, (sx - 1.0) / 2.0], [0.0, sy, (sy - 1.0) / 2.0], [0.0, 0.0, 1.0]]
    return as_array(pixel_map, K) @ K


def crop_intrinsics(K, left: float, top: float):
    """Intrinsics of the crop whose top-left pixel is column ``left``, row ``top`` of the image.

    Args:
        K: (..., 3, 3) intrinsics of the full image, pixels.
        left, top: crop offset in pixels (may be negative for a padded crop).

    Returns:
        (..., 3, 3) intrinsics with the principal point shifted by (-left, -top).
    """
    K = as_float_array(K)
    return as_array([[1.0, 0.0, -left], [0.0, 1.0, -top], [0.0, 0.0, 1.0]], K) @ K


def behave_k1_intrinsics(width: int = BEHAVE_IMAGE_SIZE[0], height: int = BEHAVE_IMAGE_SIZE[1]):
    """BEHAVE camera k1 intrinsics (3, 3) float64 for its colour image resized to width x height."""
    K = intrinsics_matrix(**BEHAVE_K1)
    return resize_intrinsics(K, BEHAVE_IMAGE_SIZE, (width, height))


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """World-to-camera extrinsics of an OpenCV camera at ``eye`` looking at ``target``.

    The camera's z axis points from eye to target, its y axis (image down) is as close to
    ``-up`` as possible, and its x axis (image right) completes a right-handed frame.

    Args:
        eye: (3,) camera centre, world frame, metres.
        target: (3,) point the optical axis passes through, world frame, metres.
        up: (3,) world direction that appears upwards in the image (world Z by default).

    Returns:
        R_cw (3, 3) float64 and t_cw (3,) float64 with ``x_cam = R_cw @ x_world + t_cw``.

    Raises:
        ValueError: if eye == target or the viewing direction is parallel to ``up``.
    """
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    forward = target - eye
    right = np.cross(forward, up)
    # Relative tolerance: a camera looking (almost) straight along `up` has no defined roll.
    if np.linalg.norm(right) <= 1e-9 * np.linalg.norm(forward) * np.linalg.norm(up):
        raise ValueError(
            f"look_at: viewing direction {forward} is zero or parallel to up {up}"
        )
    z_axis = forward / np.linalg.norm(forward)
    x_axis = right / np.linalg.norm(right)
    y_axis = np.cross(z_axis, x_axis)
    R_cw = np.stack([x_axis, y_axis, z_axis])
    return R_cw, -R_cw @ eye
