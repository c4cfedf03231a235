"""What the decoder's image CNN reads: the whole frame resized, or a square crop around the object.

A model's checkpoint config says which (decoder_training.model_config):

- ``crop_size`` 0: the frame resized to ``input_size`` (w, h), K scaled. At the small profile's
  160 x 120 a held object spans about 3 x 3 cells of the CNN's stride-8 map, so the 8^3 code
  cells of its box all read interpolations of the same few features: the transformer learns to
  ignore them (bench/conditioning.py, docs/reconstruction.md).
- ``crop_size`` c > 0: a c x c crop of the full-resolution frame around the object's code cube
  (side ``max(dims) * padding``, the cells' extent), the bounding square of the cube's projected
  corners times ``crop_context``; K becomes the crop's intrinsics, so the cells' pixel
  rectangles (conditioning.cell_rects) land on the crop exactly as on the frame. Every object is
  seen at the same scale whatever its distance and size, and each cell covers several features.

Training (GT boxes) and decoding (GT or predicted boxes) call the same function, so the CNN sees
crops made one way.
"""

from __future__ import annotations

import numpy as np


def crop_intrinsics(K, squares, size: int) -> np.ndarray:
    """Intrinsics of crops (detection.object_crops.crop_images): pixel (u, v) of the frame is
    pixel ``a * (u, v) + size / 2 - a * (u_c, v_c)`` of the crop, a = size / side.

    Args:
        K: (N, 3, 3) intrinsics of the frames, pixels. squares: (N, 3) crop centre u, v and side, pixels.
        size: crop side, pixels.

    Returns:
        (N, 3, 3) float64 intrinsics of the crops.
    """
    squares = np.asarray(squares, np.float64)
    a = size / squares[:, 2]
    A = np.zeros((len(squares), 3, 3))
    A[:, 0, 0] = A[:, 1, 1] = a
    A[:, 0, 2] = size / 2 - a * squares[:, 0]
    A[:, 1, 2] = size / 2 - a * squares[:, 1]
    A[:, 2, 2] = 1.0
    return A @ np.asarray(K, np.float64)


def decoder_images(images, K, centre, rotation, dims, config: dict) -> tuple[np.ndarray, np.ndarray]:
    """The CNN inputs of objects, one per frame (module docstring).

    Args:
        images: (N, H, W, 3) uint8 full-resolution frames (any indexable of such frames).
        K: (N, 3, 3) their intrinsics, pixels.
        centre (N, 3), rotation (N, 3, 3), dims (N, 3): object boxes, camera frame, metres (read
            for crops only).
        config: the HOICodeModel checkpoint config ("input_size", "padding" and, for crops,
            "crop_size" and "crop_context").

    Returns:
        images (N, h, w, 3) uint8 and their intrinsics (N, 3, 3) float32.
    """
    crop = int(config.get("crop_size", 0))
    if crop == 0:
        from hoi_pipeline.detection.boxes3d import resize_images

        small, K_small = resize_images(np.asarray(images), np.asarray(K), tuple(config["input_size"]))
        return small, np.asarray(K_small, np.float32)
    from hoi_pipeline.detection.object_crops import crop_images, crop_squares

    dims = np.asarray(dims, np.float64)
    cube = np.repeat(dims.max(1, keepdims=True) * float(config["padding"]), 3, axis=1)
    squares = crop_squares(centre, cube, rotation, K, float(config["crop_context"]))
    return crop_images(images, squares, crop), crop_intrinsics(K, squares, crop).astype(np.float32)
