"""Camera sampling around a person for the synthetic generator.

Cameras mimic BEHAVE's Kinect k1: its intrinsics scaled to the output size, placed on a
sphere around a target near the person and object, looking at it with the image upright.
Because the azimuth covers the full circle, some views put the body between the camera and
the object, which is how low-visibility frames (object visibility < 0.3) arise.

Two ways to place them: ``sample_viewpoint`` (the default, "orbit") puts each frame's camera at a
random distance, elevation and azimuth around the scene, so nothing but the learned sizes of people
and objects tells a monocular detector the scene's scale. ``rig_viewpoint`` mimics a fixed capture
rig such as BEHAVE's tripod-mounted Kinects: the camera's height above the floor, its distance to
the capture centre and its downward pitch are the same in every frame and the scene lands anywhere
in a disc around the centre, so the floor's position in the image is a metric cue, as it is for a
detector trained on one capture studio.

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


class CameraRig(NamedTuple):
    """A fixed camera placement (``rig_viewpoint``); lengths in metres.

    height: the camera centre's height above the floor.
    distance: horizontal distance from the camera to the capture centre.
    look_height: height of the point on the capture centre's vertical the camera looks at.
    area: radius of the disc about the capture centre where a frame's scene target lands.
    """

    height: float = 1.5
    distance: float = 3.0
    look_height: float = 0.8
    area: float = 0.6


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


def rig_viewpoint(
    rng: np.random.Generator,
    target: np.ndarray,
    rig: CameraRig,
    size: tuple[int, int] = (320, 240),
) -> Viewpoint:
    """A camera of a fixed rig, with the scene placed at a random spot of its capture area.

    The scene stays where it is; the rig moves instead, which renders the same image. The capture
    centre sits at ``target``'s floor position minus a uniform point of the disc of radius
    ``rig.area``; the camera stands ``rig.distance`` from it horizontally, at a uniform azimuth
    (the scene's heading is random already, so one physical camera is as good as several),
    ``rig.height`` above the floor, looking at the centre's point ``rig.look_height`` high with the
    image upright. Height, pitch and roll are thus the same in every frame.

    Args:
        rng: the only source of randomness.
        target: (3,) world point in metres the scene is centred on (its height is not used).
        rig: the fixed placement.
        size: (W, H) output image size in pixels, 4:3.

    Returns:
        Viewpoint(K (3, 3), R_cw (3, 3), t_cw (3,)), all float64; K is BEHAVE k1's resized to
        ``size``.

    Raises:
        ValueError: if ``size`` is not 4:3, or the rig's distance is not positive.
    """
    width, height = size
    if width * BEHAVE_IMAGE_SIZE[1] != height * BEHAVE_IMAGE_SIZE[0]:
        raise ValueError(f"image size {size} is not 4:3 like BEHAVE's {BEHAVE_IMAGE_SIZE}")
    if rig.distance <= 0:
        raise ValueError(f"camera rig distance {rig.distance} m is not positive")
    radius = rig.area * np.sqrt(rng.uniform())  # uniform over the disc's area
    spot_angle = rng.uniform(0.0, 2.0 * np.pi)
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    target = np.asarray(target, dtype=np.float64)
    centre = np.array([
        target[0] - radius * np.cos(spot_angle),
        target[1] - radius * np.sin(spot_angle),
        rig.look_height,
    ])
    eye = np.array([
        centre[0] + rig.distance * np.cos(azimuth),
        centre[1] + rig.distance * np.sin(azimuth),
        rig.height,
    ])
    R_cw, t_cw = look_at(eye, centre)
    return Viewpoint(behave_k1_intrinsics(width, height), R_cw, t_cw)
