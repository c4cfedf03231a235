"""Square image crops around projected 3D boxes, for the category head (detection/category_head.py).

The detector reads the image at its network size (160 x 120 on the small profile), where a held
object spans a few cells; the category head reads the object again at the full image resolution,
in a square crop around its box, as Cube R-CNN's second stage reads its RoIs. A crop is an affine
map of the image (scale and shift, no rotation): the projected box's 2D bounding square, grown by
``context`` so that the hands and the body around the object are in it.
"""

from __future__ import annotations

import numpy as np

MIN_SIDE_PX = 12.0
"""Smallest crop side in image pixels: a far or badly detected box still gets some context."""


def crop_squares(centre, dims, rotation, K, context: float, rng: np.random.Generator | None = None,
                 shift: float = 0.08, scale: float = 0.12) -> np.ndarray:
    """The square of each crop in the image: the bounding square of the box's projected corners,
    its side times ``context`` (at least MIN_SIDE_PX).

    Args:
        centre (N, 3), dims (N, 3), rotation (N, 3, 3): boxes in the camera frame, m (z > 0).
        K: (N, 3, 3) intrinsics. context: side factor (> 0).
        rng: with a generator, each square is jittered (training): its centre moves by N(0, shift)
            times its side along each image axis, its side is scaled by exp(N(0, scale)).

    Returns:
        (N, 3) float64: centre u, v and side, pixels.
    """
    from hoi_pipeline.geometry.boxes import box_corners
    from hoi_pipeline.geometry.camera import project_points

    corners = box_corners(np.asarray(centre, np.float64), np.asarray(dims, np.float64), np.asarray(rotation, np.float64))
    uv = project_points(corners.reshape(-1, 8, 3), np.asarray(K, np.float64).reshape(-1, 1, 3, 3))  # (N, 8, 2) pixels
    lo, hi = uv.min(1), uv.max(1)
    mid = (lo + hi) / 2
    side = np.maximum((hi - lo).max(1) * context, MIN_SIDE_PX)
    if rng is not None:
        mid = mid + rng.normal(0.0, shift, mid.shape) * side[:, None]
        side = side * np.exp(rng.normal(0.0, scale, side.shape))
    return np.concatenate([mid, side[:, None]], axis=1)


def crop_images(images, squares, size: int) -> np.ndarray:
    """Resample each image's square (:func:`crop_squares`) to ``size`` x ``size`` pixels (bilinear;
    outside the image the border is repeated).

    Args:
        images: (N, H, W, 3) uint8 (any indexable of such images). squares: (N, 3) u, v, side px.

    Returns:
        (N, size, size, 3) uint8.
    """
    import cv2

    squares = np.asarray(squares, np.float64)
    out = np.empty((len(squares), size, size, 3), np.uint8)
    for i, (u, v, side) in enumerate(squares):
        a = size / side
        M = np.array([[a, 0.0, size / 2 - a * u], [0.0, a, size / 2 - a * v]], np.float32)
        out[i] = cv2.warpAffine(np.asarray(images[i]), M, (size, size), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE)
    return out
