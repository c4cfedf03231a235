"""Camera sampling around a person for the synthetic generator.

Cameras mimic BEHAVE's Kinect k1: its intrinsics scaled to the output size, placed on a
sphere around a target near the person and object, looking at it with the image upright.
Because the azimuth covers the full circle, some views put the body between the camera and
the object, which is how low-visibility frames (object visibility < 0.3) arise.

Frames (docs/CONVENTIONS.md): world Z up, floor at z = 0, metres; camera OpenCV (x right,
y down, z forward) with x_cam = R_cw @ x_world + t_cw; pixel convention as in
hoi_pipeline.geometry.camera.
"""

from typing import NamedTuple

import numpy as np

from hoi_pipeline.geometry.camera import BEHAVE_IMAGE_SIZE, behave_k1_intrinsics, look_at


class Viewpoint(NamedTuple):
    """A pinhole camera; unpacks as ``K, R_cw, t_cw``.

    K: (3, 3) float64 intrinsics in pixels.
    R_cw: (3, 3) float64 rotation world -> camera (OpenCV camera frame).
    t_cw: (3,) float64 translation in metres, x_cam = R_cw @ x_world + t_cw.
    """

    K: np.ndarray
    R_cw: np.ndarray
    t_cw: np.ndarray


def sample_viewpoint(
    rng: np.random.Generator,
    target: np.ndarray,
    size: tuple[int, int] = (320, 240),
    distance_range: tuple[float, float] = (2.0, 4.5),
    elevation_range: tuple[float, float] = (0.0, np.deg2rad(35.0)),
    target_jitter: float = 0.1,
) -> Viewpoint:
    """Sample a BEHAVE-like camera looking at a point near ``target``.

    The look-at point is ``target`` plus isotropic Gaussian jitter; the camera sits on a sphere
    around that point at uniform azimuth in [0, 2 pi), uniform elevation (angle above the
    horizontal) in ``elevation_range`` and uniform distance in ``distance_range``.

    Args:
        rng: the only source of randomness.
        target: (3,) world point in metres, e.g. between the person's pelvis and the object.
        size: (W, H) output image size in pixels, 4:3.
        distance_range: (min, max) camera distance to the look-at point in metres.
        elevation_range: (min, max) elevation in radians; keep below pi / 2.
        target_jitter: standard deviation in metres of the look-at point per axis.

    Returns:
        Viewpoint(K (3, 3), R_cw (3, 3), t_cw (3,)), all float64; K is BEHAVE k1's resized
        to ``size``.

    Raises:
        ValueError: if ``size`` is not 4:3 like BEHAVE's 2048 x 1536 (K would be distorted).
    """
    width, height = size
    if width * BEHAVE_IMAGE_SIZE[1] != height * BEHAVE_IMAGE_SIZE[0]:
        raise ValueError(f"image size {size} is not 4:3 like BEHAVE's {BEHAVE_IMAGE_SIZE}")
    look = np.asarray(target, dtype=np.float64) + rng.normal(0.0, target_jitter, 3)
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    elevation = rng.uniform(*elevation_range)
    distance = rng.uniform(*distance_range)
    offset = distance * np.array(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ]
    )
    R_cw, t_cw = look_at(look + offset, look)
    return Viewpoint(behave_k1_intrinsics(width, height), R_cw, t_cw)
