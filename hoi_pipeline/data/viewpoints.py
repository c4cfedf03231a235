"""Camera sampling around a person for the synthetic generator.

Orbit and rig cameras mimic BEHAVE's Kinect k1: its intrinsics scaled to the output size, placed on a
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

``world_viewpoint`` ("world") draws the variety of cameras people are photographed with
(``WorldCameras``): the field of view and aspect of the sensor, whose centre crop to the output
size is the image (as data/photos.py crops a photo), the principal point near the centre, the
camera's distance and height, and the pixel the scene lands on, from which the yaw and pitch
follow (``aim_camera``), with a small roll; it keeps a draw that sees most of the object and
enough of the body, so the person is anywhere in the frame and sometimes cut by the border.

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


class WorldCameras(NamedTuple):
    """Ranges of ``world_viewpoint``'s cameras: the variety of cameras users point at people.

    Angles in degrees, lengths in metres; each range is (min, max), drawn uniformly.

    hfov: horizontal field of view of the sensor across its width.
    aspects: sensor aspect ratios (width / height) drawn from; the stored image is the sensor's
        centre crop to the output size's aspect (as hoi_pipeline/data/photos.py brings a photo to
        it), so a wider sensor's crop sees less than ``hfov`` across.
    distance: horizontal distance from the camera centre to the scene target (the point between
        the person's root and the object).
    height: the camera centre's height above the floor.
    pitch: the optical axis' angle below the horizontal (negative: looking up); a camera whose
        pitch falls outside is drawn again.
    roll: largest absolute roll about the optical axis.
    spread: the scene target lands uniformly in the central ``spread`` of the image's width and
        height, so the person is anywhere in the frame and, when near or off-centre, cut by the
        border.
    principal_jitter: largest offset of the principal point from the image centre, as a fraction
        of the image's width (cx) and height (cy).
    """

    hfov: tuple[float, float] = (40.0, 90.0)
    aspects: tuple[float, ...] = (4.0 / 3.0, 3.0 / 2.0, 16.0 / 9.0, 1.0, 3.0 / 4.0)
    distance: tuple[float, float] = (1.5, 6.0)
    height: tuple[float, float] = (0.3, 2.5)
    pitch: tuple[float, float] = (-30.0, 60.0)
    roll: float = 5.0
    spread: float = 0.8
    principal_jitter: float = 0.02


# A world camera is drawn again unless at least these shares of the object's and the body's
# vertices project inside the image, every vertex at least _NEAR_M in front of the camera.
MIN_OBJECT_IN_FRAME, MIN_BODY_IN_FRAME, _NEAR_M = 0.6, 0.35, 0.3
WORLD_TRIES = 200


def crop_hfov_deg(hfov_deg: float, aspect: float, size: tuple[int, int]) -> float:
    """Horizontal field of view in degrees of the centre crop to ``size``'s aspect of a sensor of
    aspect ``aspect`` (width / height) and horizontal field of view ``hfov_deg`` (degrees): the
    crop keeps the full width when the sensor is narrower than the crop, else its full height."""
    half = np.tan(np.deg2rad(hfov_deg) / 2.0)
    crop_aspect = size[0] / size[1]
    if aspect > crop_aspect:
        half = half / aspect * crop_aspect  # full height kept: half-height tan / aspect
    return float(np.rad2deg(2.0 * np.arctan(half)))


def world_intrinsics(hfov_deg: float, aspect: float, size: tuple[int, int],
                     principal_offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """K (3, 3) float64, pixels, of the ``size`` = (W, H) centre crop of a sensor of aspect
    ``aspect`` and horizontal field of view ``hfov_deg`` (degrees); square pixels; the principal
    point at the image centre ((W - 1) / 2, (H - 1) / 2: pixel centres at integers) plus
    ``principal_offset`` (fractions of W and H)."""
    width, height = size
    f = (width / 2.0) / np.tan(np.deg2rad(crop_hfov_deg(hfov_deg, aspect, size)) / 2.0)
    cx = (width - 1) / 2.0 + principal_offset[0] * width
    cy = (height - 1) / 2.0 + principal_offset[1] * height
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def aim_camera(eye: np.ndarray, target: np.ndarray, ray: np.ndarray, roll: float):
    """World-to-camera rotation of a camera at ``eye`` that sees ``target`` along the camera-frame
    ``ray``, rolled by ``roll`` radians about its optical axis from upright (image x horizontal).

    Args:
        eye, target: (3,) world points in metres.
        ray: (3,) camera-frame direction (any length, z > 0), e.g. K^-1 (u, v, 1) of the pixel
            the target must land on.
        roll: radians.

    Returns:
        (R_cw (3, 3) float64, pitch in radians, the optical axis below the horizontal), or None
        when no upright camera there sees the target along that ray.
    """
    c, s = np.cos(roll), np.sin(roll)
    roll_matrix = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    r = roll_matrix.T @ np.asarray(ray, np.float64)
    r = r / np.linalg.norm(r)
    d = np.asarray(target, np.float64) - np.asarray(eye, np.float64)
    d = d / np.linalg.norm(d)
    sin_elev = d[2]
    azimuth = np.arctan2(d[1], d[0])
    # Tilted down by theta from a level camera, the level frame's y (world down) component of the
    # unit ray is cos(theta) r_y + sin(theta) r_z; it must be -sin(elevation).
    rho, alpha = np.hypot(r[1], r[2]), np.arctan2(r[2], r[1])
    if rho < 1e-9 or abs(sin_elev) > rho:
        return None
    delta = np.arccos(np.clip(-sin_elev / rho, -1.0, 1.0))
    thetas = [np.angle(np.exp(1j * (alpha + sgn * delta))) for sgn in (1.0, -1.0)]
    theta = min(thetas, key=abs)
    level_z = -np.sin(theta) * r[1] + np.cos(theta) * r[2]
    yaw = azimuth + np.arctan2(r[0], level_z)
    x_l = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    y_l = np.array([0.0, 0.0, -1.0])
    z_l = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    forward = np.cos(theta) * z_l + np.sin(theta) * y_l
    down = np.cos(theta) * y_l - np.sin(theta) * z_l
    R_cw = roll_matrix @ np.stack([x_l, down, forward])
    return R_cw, float(theta)


def _in_frame_share(points_c: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> float:
    """Share of (N, 3) camera-frame points in front of the camera that project inside the image."""
    z = points_c[:, 2]
    front = z > 1e-6
    uv = points_c[front, :2] / z[front, None] * K[[0, 1], [0, 1]] + K[[0, 1], [2, 2]]
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= size[0] - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= size[1] - 0.5)
    return float(inside.sum() / len(points_c))


def world_viewpoint(
    rng: np.random.Generator,
    target: np.ndarray,
    body_points: np.ndarray,
    object_points: np.ndarray,
    cams: WorldCameras = WorldCameras(),
    size: tuple[int, int] = (320, 240),
) -> Viewpoint:
    """A camera of the world's variety (``WorldCameras``) that sees the person and the object.

    Draws the sensor (field of view, aspect, principal point), the camera centre (uniform azimuth
    about ``target``, horizontal distance and height from their ranges), the pixel the target lands
    on (uniform in the central ``cams.spread`` of the image) and the roll; the yaw and pitch then
    follow (``aim_camera``). A draw is kept when its pitch is in ``cams.pitch``, every point of the
    body and the object is at least 0.3 m in front of the camera and at least MIN_OBJECT_IN_FRAME
    of the object's and MIN_BODY_IN_FRAME of the body's points project inside the image;
    otherwise everything is drawn again, up to WORLD_TRIES times.

    Args:
        rng: the only source of randomness.
        target: (3,) world point in metres the camera is placed about.
        body_points, object_points: (N, 3), (M, 3) world points in metres (the meshes' vertices).
        cams: the ranges.
        size: (W, H) output image size in pixels.

    Returns:
        Viewpoint(K (3, 3), R_cw (3, 3), t_cw (3,)), all float64.

    Raises:
        ValueError: when no draw in WORLD_TRIES is kept (ranges that cannot see the scene).
    """
    width, height = size
    target = np.asarray(target, np.float64)
    points = np.concatenate([np.asarray(body_points, np.float64), np.asarray(object_points, np.float64)])
    n_body = len(body_points)
    for _ in range(WORLD_TRIES):
        hfov = rng.uniform(*cams.hfov)
        aspect = cams.aspects[rng.integers(len(cams.aspects))]
        offset = rng.uniform(-cams.principal_jitter, cams.principal_jitter, 2)
        K = world_intrinsics(hfov, aspect, size, (offset[0], offset[1]))
        azimuth = rng.uniform(0.0, 2.0 * np.pi)
        distance = rng.uniform(*cams.distance)
        eye = np.array([target[0] + distance * np.cos(azimuth), target[1] + distance * np.sin(azimuth),
                        rng.uniform(*cams.height)])
        u = (width - 1) * (0.5 + cams.spread * (rng.uniform() - 0.5))
        v = (height - 1) * (0.5 + cams.spread * (rng.uniform() - 0.5))
        roll = np.deg2rad(rng.uniform(-cams.roll, cams.roll))
        aimed = aim_camera(eye, target, np.linalg.solve(K, [u, v, 1.0]), roll)
        if aimed is None:
            continue
        R_cw, pitch = aimed
        if not np.deg2rad(cams.pitch[0]) <= pitch <= np.deg2rad(cams.pitch[1]):
            continue
        t_cw = -R_cw @ eye
        cam = points @ R_cw.T + t_cw
        if cam[:, 2].min() < _NEAR_M:
            continue
        if (_in_frame_share(cam[n_body:], K, size) >= MIN_OBJECT_IN_FRAME
                and _in_frame_share(cam[:n_body], K, size) >= MIN_BODY_IN_FRAME):
            return Viewpoint(K, R_cw, t_cw)
    raise ValueError(f"world_viewpoint: no camera of {cams} sees the scene in {WORLD_TRIES} draws")


def camera_stats(K: np.ndarray, R_cw: np.ndarray, t_cw: np.ndarray, person: np.ndarray,
                 size: tuple[int, int]) -> dict[str, np.ndarray]:
    """Per-frame camera measures of N frames, as ``WorldCameras`` draws them.

    Args:
        K: (N, 3, 3) intrinsics in pixels; R_cw (N, 3, 3), t_cw (N, 3): world -> camera, metres.
        person: (N, 3) a world point on the person (e.g. the body's root), metres.
        size: (W, H) image size in pixels.

    Returns:
        {"hfov_deg": the image's horizontal field of view, "distance_m": horizontal distance from
        the camera centre to ``person``, "height_m": the camera centre above the floor,
        "pitch_deg": the optical axis below the horizontal, "roll_deg": absolute roll}, each (N,)
        float64.
    """
    K, R_cw, t_cw, person = (np.asarray(a, np.float64) for a in (K, R_cw, t_cw, person))
    eye = -np.einsum("nji,nj->ni", R_cw, t_cw)  # -R^T t
    return {
        "hfov_deg": np.rad2deg(2.0 * np.arctan(size[0] / 2.0 / K[:, 0, 0])),
        "distance_m": np.hypot(*(eye[:, :2] - person[:, :2]).T),
        "height_m": eye[:, 2],
        "pitch_deg": np.rad2deg(np.arcsin(np.clip(-R_cw[:, 2, 2], -1.0, 1.0))),
        # The image x axis' world z is sin(roll) cos(pitch), its y axis' -cos(roll) cos(pitch).
        "roll_deg": np.rad2deg(np.abs(np.arctan2(R_cw[:, 0, 2], -R_cw[:, 1, 2]))),
    }
