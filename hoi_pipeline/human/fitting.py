"""Regressed body -> real camera: crops, weak <-> full perspective, alignment.

Training the regressor (crop sets, augmentation, the loop) is human/regressor_training.py; the
metrics against ground truth are evaluation/body_metrics.py.

Frames and conventions (docs/CONVENTIONS.md, docs/human.md):

- Image camera: OpenCV, metres, intrinsics ``K`` (3, 3); pixel centres at integer coordinates.
- Crop camera (the regressor's own camera): a pinhole sharing the image camera's centre, turned
  by ``Crop.R`` (crop camera -> image camera) so that its optical axis runs through the crop's
  centre, with square pixels and its principal point at the crop centre ``((S - 1) / 2,
  (S - 1) / 2)``. The crop image is the homography warp of the image into that camera (a
  "perspective crop", as in CLIFF / Perspective Crop Layers), so a body looks the same wherever
  it stands in a wide-angle image. ``Crop.R = I`` gives the plain axis-aligned crop of
  PARE / SPIN (:func:`plain_crop`), with the principal point wherever the image's falls.
- Weak-perspective camera (s, tx, ty), PARE's convention: a point X (metres, relative to the
  body root, in the crop camera's frame) lands at normalised crop coordinates
  ``s (X_xy + (tx, ty))``, the crop spanning [-1, 1] on both axes. With the crop's focal f (px)
  and side S (px) the body's root sits at ``(tx', ty', 2 f / (S s))``, closed form in
  :func:`weak_to_full`. (PARE writes the same camera with a 5000 px focal at 224 px; s, tx, ty
  mean the same thing.)
- Body: Anny's root transform is outermost (G_root = root_rotation), so posing with a root
  rotation and translation expressed in a camera frame gives the body in that camera frame.
  Regressor targets use the root rotation in the CROP camera's frame,
  ``Crop.R^T R_cw R_root_world`` (:func:`camera_frame_root`, :func:`crop_targets`).

Arrays are numpy unless a function says torch; torch functions work on any device.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hoi_pipeline.geometry.boxes import box_corners, box_from_points, ray_rotation
from hoi_pipeline.geometry.camera import project_points
from hoi_pipeline.geometry.rotation import axis_angle_to_matrix, heading_angle, mean_rotation

ALIGN_DTYPE = "float32"  # torch dtype of the alignment (float64 is 1.6x slower on CPU, no more accurate at 1 mm)


# ------------------------------------------------------------------------------------------
# Camera-frame body
# ------------------------------------------------------------------------------------------

def camera_frame_root(root_R_world, root_t_world, R_cw, t_cw):
    """Root rotation and translation of a body in the camera frame (numpy or torch).

    root_R_world (..., 3, 3) body -> world, root_t_world (..., 3) metres (world), R_cw (..., 3, 3),
    t_cw (..., 3) with x_cam = R_cw x_world + t_cw. Returns (R_cw R_root, R_cw t_root + t_cw):
    posing Anny with these gives the body in the camera frame (Anny's root is outermost).
    """
    R_c = R_cw @ root_R_world
    t_c = (R_cw @ root_t_world[..., None])[..., 0] + t_cw
    return R_c, t_c


def pose_in_frame(body, root_R, root_t, bone_R, phenotypes):
    """Anny bodies with the root given in any frame (camera or crop camera): BodyOutput there.

    body: an AnnyBody (hoi_pipeline.human.anny_body.get_body()); root_R (B, 3, 3); root_t (B, 3)
    metres; bone_R (B, J, 3, 3) local-ref rotations of MAIN_BONES; phenotypes (B, 6) in [0, 1].
    Tensors or arrays; differentiable for tensors.
    """
    from hoi_pipeline.human.anny_body import BodyParams

    return body(BodyParams(root_R, root_t, bone_R, phenotypes))


# ------------------------------------------------------------------------------------------
# Crops
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Crop:
    """A square crop of an image and its camera.

    K: (3, 3) intrinsics of the crop image, in crop pixels.
    R: (3, 3) rotation crop camera -> image camera (identity for a plain crop).
    size: side S of the crop in pixels.
    K_image: (3, 3) intrinsics of the image it was cut from.
    """

    K: np.ndarray
    R: np.ndarray
    size: int
    K_image: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        """(2,) pixel coordinates of the crop centre, ((S - 1) / 2, (S - 1) / 2)."""
        return np.full(2, (self.size - 1) / 2.0)

    def homography(self) -> np.ndarray:
        """(3, 3) H mapping homogeneous crop pixels to image pixels: K_image R K^-1."""
        return self.K_image @ self.R @ np.linalg.inv(self.K)

    def crop_to_image(self, uv):
        """Crop pixels (..., 2) -> image pixels (..., 2); numpy or torch."""
        return _apply_homography(self.homography(), uv)

    def image_to_crop(self, uv):
        """Image pixels (..., 2) -> crop pixels (..., 2); numpy or torch."""
        return _apply_homography(np.linalg.inv(self.homography()), uv)


def _apply_homography(H: np.ndarray, uv):
    if isinstance(uv, np.ndarray) or not hasattr(uv, "new_tensor"):
        uv = np.asarray(uv, dtype=np.float64)
        Hx = H
    else:
        Hx = uv.new_tensor(H)
    h = uv @ Hx[:2, :2].T + Hx[:2, 2]
    w = uv @ Hx[2, :2] + Hx[2, 2]
    return h / w[..., None]


def _normalised(uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) -> rays (N, 3) with z = 1 in the camera of K."""
    uv = np.asarray(uv, np.float64)
    return np.concatenate([uv, np.ones((len(uv), 1))], 1) @ np.linalg.inv(K).T


def crop_about_ray(direction, half_extent: float, K_image, size: int, R_parent=None) -> Crop:
    """The perspective crop whose optical axis is ``direction`` and which spans
    ``[-half_extent, half_extent]`` of normalised (x / z, y / z) coordinates on both axes.

    direction: (3,) in the camera of K_image (z > 0). R_parent: rotation of that camera into a
    further camera, for a crop cut from a crop (the result's R is then R_parent @ M(direction)
    and its K_image is still the given one: the homography maps into the parent crop).
    """
    f = size / (2.0 * half_extent)
    c = (size - 1) / 2.0
    K = np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])
    R = ray_rotation(np.asarray(direction, np.float64))
    if R_parent is not None:
        R = np.asarray(R_parent, np.float64) @ R
    return Crop(K=K, R=R, size=int(size), K_image=np.asarray(K_image, np.float64))


def perspective_crop(points_uv, K, size: int, margin: float = 1.2, iterations: int = 8) -> Crop:
    """The perspective crop around image points (a projected box, a mask's bounding box).

    The optical axis is turned onto the centre of the points' extent as seen from the crop
    camera (found by a few fixed-point iterations, since turning the camera moves the extent);
    the crop covers the larger side of that extent times ``margin``.

    points_uv: (N, 2) image pixels; K: (3, 3) image intrinsics; size: crop side S in pixels.
    """
    K = np.asarray(K, np.float64)
    rays = _normalised(points_uv, K)
    lo, hi = rays[:, :2].min(0), rays[:, :2].max(0)
    direction = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 1.0])
    for _ in range(iterations):
        local = rays @ ray_rotation(direction)  # rays in the turned camera (R^T r, row-wise)
        xy = local[:, :2] / local[:, 2:3]
        lo, hi = xy.min(0), xy.max(0)
        mid = (lo + hi) / 2
        direction = ray_rotation(direction) @ np.array([mid[0], mid[1], 1.0])
    local = rays @ ray_rotation(direction)
    xy = local[:, :2] / local[:, 2:3]
    half = margin * float((xy.max(0) - xy.min(0)).max()) / 2.0
    return crop_about_ray(direction, max(half, 1e-6), K, size)


def plain_crop(points_uv, K, size: int, margin: float = 1.2) -> Crop:
    """PARE / SPIN's axis-aligned square crop: centre = the points' bounding-box centre c, side
    b = margin x its larger side (image pixels), resized to S; R = identity. The crop's pixel
    u_c = (u - c) S / b + (S - 1) / 2."""
    K = np.asarray(K, np.float64)
    uv = np.asarray(points_uv, np.float64)
    lo, hi = uv.min(0), uv.max(0)
    c, b = (lo + hi) / 2, margin * float((hi - lo).max())
    k = size / b
    A = np.array([[k, 0.0, (size - 1) / 2 - k * c[0]], [0.0, k, (size - 1) / 2 - k * c[1]], [0.0, 0.0, 1.0]])
    return Crop(K=A @ K, R=np.eye(3), size=int(size), K_image=K)


def box_points(centre, dims, R, K) -> np.ndarray:
    """(8, 2) image pixels of a 3D box's corners (camera frame, metres), for crop_*()."""
    corners = box_corners(np.asarray(centre, np.float64), np.asarray(dims, np.float64), np.asarray(R, np.float64))
    return project_points(corners, np.asarray(K, np.float64))


def mask_points(mask) -> np.ndarray:
    """(4, 2) corners of a (H, W) bool mask's bounding box, pixel edges included (a pixel
    covers its centre +- 0.5). Raises ValueError for an empty mask."""
    rows, cols = np.nonzero(np.asarray(mask))
    if rows.size == 0:
        raise ValueError("empty person mask: no crop")
    x0, x1, y0, y1 = cols.min() - 0.5, cols.max() + 0.5, rows.min() - 0.5, rows.max() + 0.5
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64)


def warp_crop(image: np.ndarray, crop: Crop, nearest: bool = False) -> np.ndarray:
    """The crop's pixels: (H, W[, C]) image -> (S, S[, C]) of the same dtype, bilinear (or
    nearest) sampling, black outside the image."""
    import cv2

    flags = (cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR) | cv2.WARP_INVERSE_MAP
    return cv2.warpPerspective(image, crop.homography(), (crop.size, crop.size), flags=flags,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)


# ------------------------------------------------------------------------------------------
# Weak <-> full perspective
# ------------------------------------------------------------------------------------------

def weak_to_full(cam, centre, size, K):
    """Root translation in a pinhole camera from a weak-perspective camera of a crop in it.

    The closed form of PARE / SPIN / CLIFF (REFERENCE.md D), for a crop of side ``size`` px
    centred at pixel ``centre`` of the camera with intrinsics K:
    ``tz = 2 f / (b s)``, ``tx' = tx + tz (c_x - p_x) / f_x``, ``ty' = ty + tz (c_y - p_y) / f_y``
    with f = (f_x + f_y) / 2, which is ``tx + 2 (c_x - p_x) / (b s)`` when f_x = f_y.

    cam (..., 3) (s, tx, ty); centre (..., 2) px; size (...) px; K (..., 3, 3). numpy or torch
    (broadcasting). Returns (..., 3) metres.
    """
    xp = _xp(cam)
    s, tx, ty = cam[..., 0], cam[..., 1], cam[..., 2]
    fx, fy, px, py = K[..., 0, 0], K[..., 1, 1], K[..., 0, 2], K[..., 1, 2]
    tz = (fx + fy) / (size * s)
    return xp.stack([tx + tz * (centre[..., 0] - px) / fx, ty + tz * (centre[..., 1] - py) / fy, tz], -1)


def full_to_weak(t, centre, size, K):
    """Inverse of :func:`weak_to_full`: root translation (..., 3) -> (s, tx, ty) (..., 3)."""
    xp = _xp(t)
    fx, fy, px, py = K[..., 0, 0], K[..., 1, 1], K[..., 0, 2], K[..., 1, 2]
    tz = t[..., 2]
    s = (fx + fy) / (size * tz)
    return xp.stack([s, t[..., 0] - tz * (centre[..., 0] - px) / fx, t[..., 1] - tz * (centre[..., 1] - py) / fy], -1)


def _xp(x):
    if isinstance(x, np.ndarray):
        return np
    import torch

    return torch if isinstance(x, torch.Tensor) else np


def crop_translation(cam, crop: Crop) -> np.ndarray:
    """Root translation (3,) in the IMAGE camera from the crop's weak-perspective camera (3,):
    the closed form in the crop camera, turned by the crop's rotation."""
    t = weak_to_full(np.asarray(cam, np.float64), crop.centre, float(crop.size), crop.K)
    return crop.R @ t


def crop_weak_camera(t, crop: Crop) -> np.ndarray:
    """Inverse of :func:`crop_translation`: image-camera root translation (3,) -> (s, tx, ty)."""
    return full_to_weak(crop.R.T @ np.asarray(t, np.float64), crop.centre, float(crop.size), crop.K)


def weak_project(points, cam):
    """Normalised crop coordinates (..., N, 2) of root-relative points (..., N, 3) (crop camera
    frame, metres) under weak-perspective cameras (..., 3): s (X_xy + (tx, ty)). numpy or torch."""
    return cam[..., None, :1] * (points[..., :2] + cam[..., None, 1:])


def normalised_to_crop_pixels(uv, size: int):
    """[-1, 1] crop coordinates -> crop pixels: (S - 1) / 2 + uv S / 2 (pixel-centre convention)."""
    return (size - 1) / 2.0 + uv * (size / 2.0)


# ------------------------------------------------------------------------------------------
# Alignment (the paper's step)
# ------------------------------------------------------------------------------------------

@dataclass
class Alignment:
    """Result of :func:`align_rigid` (torch tensors on the input's device, ALIGN_DTYPE).

    R (B, 3, 3), t (B, 3): x_cam = R x + t for the regressor's root-relative points x.
    residual_px (B,): mean pixel distance between the aligned projection and the targets.
    """

    R: Any
    t: Any
    residual_px: Any


def align_rigid(points, targets, K, R0, t0, steps: int = 100, lr: float = 0.01, lr_end: float = 1e-5,
                weights=None) -> Alignment:
    """Rigid transforms that make the projection with the real K reproduce 2D targets.

    Adam over R (6D, Gram-Schmidt) and t, from (R0, t0), minimising the mean squared pixel
    distance between project(K, R x_i + t) and targets_i; the learning rate decays from lr to
    lr_end (cosine). t is optimised as (t_x / t_z, t_y / t_z, log t_z): where the origin projects,
    and the depth, which then only scales the projection. In plain (t_x, t_y, t_z) depth and
    image position are coupled and Adam crawls along that valley (centimetres off after 300
    steps); decoupled, it converges to sub-millimetre. Images are independent (per-image losses
    summed; Adam is elementwise).

    points (B, N, 3) metres; targets (B, N, 2) px; K (B, 3, 3); R0 (B, 3, 3); t0 (B, 3) with
    t0_z > 0; weights (B, N) or None. numpy or torch; computed in ALIGN_DTYPE torch, detached from
    the inputs, on one CPU thread (its tensors are small: intra-op threads only add
    synchronisation, which on a busy 2-core machine made each step 50x slower). Returns an
    :class:`Alignment`.
    """
    with torch_threads(1):
        return _align_rigid(points, targets, K, R0, t0, steps, lr, lr_end, weights)


@contextlib.contextmanager
def torch_threads(n: int):
    """Run a block with torch limited to n intra-op threads, then restore the previous count."""
    import torch

    old = torch.get_num_threads()
    if old != n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if old != n:
            torch.set_num_threads(old)


def _align_rigid(points, targets, K, R0, t0, steps, lr, lr_end, weights) -> Alignment:
    import torch

    from hoi_pipeline.geometry.rotation import matrix_to_rotation_6d, rotation_6d_to_matrix

    dtype = getattr(torch, ALIGN_DTYPE)

    def t64(x):
        x = x if isinstance(x, torch.Tensor) else torch.as_tensor(np.array(x, dtype=np.float64))
        return x.detach().to(dtype)

    P, uv, K, R0, t0 = (t64(x) for x in (points, targets, K, R0, t0))
    w = torch.ones(uv.shape[:2], dtype=dtype, device=P.device) if weights is None else t64(weights)
    w = w / w.sum(1, keepdim=True)
    d6 = matrix_to_rotation_6d(R0).clone().requires_grad_(True)
    ray = (t0[:, :2] / t0[:, 2:3]).clone().requires_grad_(True)
    log_z = t0[:, 2].log().clone().requires_grad_(True)
    opt = torch.optim.Adam([d6, ray, log_z], lr=lr)
    focal, centre = K[:, None, [0, 1], [0, 1]], K[:, None, [0, 1], [2, 2]]

    def translation():
        z = log_z.exp()[:, None]
        return torch.cat([ray * z, z], 1)

    def residuals():
        X = P @ rotation_6d_to_matrix(d6).transpose(1, 2) + translation()[:, None]
        z = X[..., 2:3].clamp_min(1e-3)
        return focal * X[..., :2] / z + centre - uv

    for step in range(steps):
        for g in opt.param_groups:
            g["lr"] = lr_end + 0.5 * (lr - lr_end) * (1 + math.cos(math.pi * step / max(steps - 1, 1)))
        opt.zero_grad()
        loss = ((residuals() ** 2).sum(-1) * w).sum()
        loss.backward()
        opt.step()
    with torch.no_grad():
        res = residuals().norm(dim=-1)
        return Alignment(R=rotation_6d_to_matrix(d6).detach(), t=translation().detach(), residual_px=(res * w).sum(1))


# ------------------------------------------------------------------------------------------
# Regressor targets and inference
# ------------------------------------------------------------------------------------------

def fit_weak_camera(points_rel, points_crop, crop: Crop) -> np.ndarray:
    """The weak-perspective camera (s, tx, ty) that best reproduces a body's true projection in
    a crop: linear least squares of s (X_xy + t_xy) onto the points' normalised crop coordinates.

    points_rel (N, 3): the points relative to the body root, crop camera frame (metres);
    points_crop (N, 3): the same points in the crop camera frame (root included), z > 0.
    This is the camera PARE / SPIN learn from 2D keypoint reprojection. Its scale matches the
    body's 2D extent rather than the root's depth: the closed form then places the body at the
    depth that explains the 2D size (off by the body's depth relief, up to ~25 cm), which the
    alignment corrects.
    """
    X = np.asarray(points_rel, np.float64)[:, :2]
    Pc = np.asarray(points_crop, np.float64)
    uv = (Pc[:, :2] / Pc[:, 2:3]) @ crop.K[:2, :2].T + crop.K[:2, 2]
    un = (uv - (crop.size - 1) / 2.0) / (crop.size / 2.0)
    Xm, um = X.mean(0), un.mean(0)
    s = float(((X - Xm) * (un - um)).sum() / max(((X - Xm) ** 2).sum(), 1e-12))
    a = um - s * Xm
    return np.array([s, a[0] / s, a[1] / s])


def crop_targets(crop: Crop, root_R_cam, root_t_cam, points_cam) -> tuple[np.ndarray, np.ndarray]:
    """Regressor targets of a body seen in a crop: its root rotation in the crop camera's frame
    (3, 3), ``crop.R^T root_R_cam``, and the crop's weak-perspective camera (3,) fitted to the
    projection of ``points_cam`` (N, 3) (the body's joints, keypoints and vertices in the image
    camera frame; :func:`fit_weak_camera`)."""
    R = crop.R
    pts = np.asarray(points_cam, np.float64) @ R  # camera -> crop frame, row-wise R^T x
    root = R.T @ np.asarray(root_t_cam, np.float64)
    return R.T @ np.asarray(root_R_cam, np.float64), fit_weak_camera(pts - root, pts, crop)


def target_points(joints, keypoints3d, vertices, vertex_stride: int):
    """The body points the weak camera is fitted to and the alignment matches: joints, then
    keypoints, then every ``vertex_stride``-th vertex, concatenated over axis -2."""
    xp = _xp(joints)
    return xp.concatenate([joints, keypoints3d, vertices[..., ::vertex_stride, :]], -2)


@dataclass(frozen=True)
class AlignConfig:
    """How predictions are aligned into the image camera (the human stage's params)."""

    steps: int = 100
    lr: float = 0.01
    lr_end: float = 1e-5
    vertex_stride: int = 20  # every k-th vertex joins the joints and keypoints as 2D targets


def regress(model, crops_uint8: np.ndarray, device: str = "cpu", flip_test: bool = False) -> dict[str, np.ndarray]:
    """Run the regressor on (B, S, S, 3) uint8 crops: float64 numpy root_R (B, 3, 3) crop frame,
    bones_R (B, J, 3, 3), phenotypes (B, 6), cam (B, 3) = (s, tx, ty).

    With ``flip_test`` the mirrored crops are regressed too, their outputs mirrored back (the
    inverse of the training flip: root ``M R M``, bones ``M D[swap] M``, tx negated) and averaged
    with the direct ones (rotations: the mean matrix projected onto SO(3); s geometric mean;
    tx, ty and phenotypes arithmetic): the usual test-time flip of HMR / PARE. The result is
    exactly mirror-equivariant: flipping the crop mirrors the output (tested). It also holds
    ``flip_spread_deg`` (B,): the angle between the facing directions of the two regressions,
    degrees (how far the body's heading can be trusted, :func:`spread_weights`).
    """
    import torch

    keys = ("root_R", "bones_R", "phenotypes", "cam")
    x = torch.as_tensor(crops_uint8, device=device).permute(0, 3, 1, 2).float() / 255.0
    with torch.no_grad():
        out = {k: v.detach().cpu().double().numpy() for k, v in model(x).items() if k in keys}
        if not flip_test:
            return out
        back = {k: v.detach().cpu().double().numpy() for k, v in model(x.flip(-1)).items() if k in keys}
    swap = mirror_maps().bones
    back["root_R"] = MIRROR @ back["root_R"] @ MIRROR
    back["bones_R"] = MIRROR @ back["bones_R"][:, swap] @ MIRROR
    back["cam"] = back["cam"] * np.array([1.0, -1.0, 1.0])
    cam = 0.5 * (out["cam"] + back["cam"])
    cam[:, 0] = np.sqrt(out["cam"][:, 0] * back["cam"][:, 0])
    facing, facing_back = out["root_R"] @ ANNY_FORWARD, back["root_R"] @ ANNY_FORWARD  # unit vectors
    spread = np.degrees(np.arccos(np.clip((facing * facing_back).sum(-1), -1.0, 1.0)))
    return {"root_R": mean_rotation(out["root_R"], back["root_R"]), "flip_spread_deg": spread,
            "bones_R": mean_rotation(out["bones_R"], back["bones_R"]),
            "phenotypes": 0.5 * (out["phenotypes"] + back["phenotypes"]), "cam": cam}


def align_predictions(body, pred: dict, crops: list[Crop], cfg: AlignConfig = AlignConfig()) -> dict:
    """Pose the regressed bodies in their crop cameras and align them into the image cameras.

    body: AnnyBody; pred: :func:`regress` output for B crops; crops: their Crop objects.
    Returns numpy dict: root_R (B, 3, 3) and root_t (B, 3) camera frame, vertices (B, V, 3),
    joints (B, J, 3), keypoints3d (B, 23, 3) camera frame (metres), keypoints2d (B, 23, 2) px,
    residual_px (B,); and the closed-form placement the alignment started from: init_R (B, 3, 3)
    root rotation, init_t (B, 3), init_vertices (B, V, 3), init_joints (B, J, 3).
    """
    import torch

    B = len(crops)
    zero = np.zeros((B, 3))
    with torch.no_grad():
        out = pose_in_frame(body, pred["root_R"], zero, pred["bones_R"], pred["phenotypes"])
    verts = out.vertices.double().cpu().numpy()
    joints = out.joints.double().cpu().numpy()
    kps = out.keypoints.double().cpu().numpy()
    pts = target_points(joints, kps, verts, cfg.vertex_stride)  # (B, N, 3)
    cam = pred["cam"]
    targets = np.empty(pts.shape[:2] + (2,))
    R0, t0 = np.empty((B, 3, 3)), np.empty((B, 3))
    for i, crop in enumerate(crops):
        uv_crop = normalised_to_crop_pixels(weak_project(pts[i], cam[i]), crop.size)
        targets[i] = crop.crop_to_image(uv_crop)
        R0[i], t0[i] = crop.R, crop_translation(cam[i], crop)
    K = np.stack([c.K_image for c in crops])
    al = align_rigid(pts, targets, K, R0, t0, steps=cfg.steps, lr=cfg.lr, lr_end=cfg.lr_end)
    R, t = al.R.cpu().numpy(), al.t.cpu().numpy()

    def place(x, R, t):
        return x @ R.transpose(0, 2, 1) + t[:, None]

    kps_c = place(kps, R, t)
    return {
        "root_R": R @ pred["root_R"], "root_t": t, "vertices": place(verts, R, t), "joints": place(joints, R, t),
        "keypoints3d": kps_c, "keypoints2d": project_points(kps_c, K[:, None]),
        "residual_px": al.residual_px.cpu().numpy(), "init_R": R0 @ pred["root_R"], "init_t": t0,
        "init_vertices": place(verts, R0, t0), "init_joints": place(joints, R0, t0),
    }


ANNY_FORWARD = np.array([0.0, -1.0, 0.0])  # an identity-rooted Anny body faces -y (docs/CONVENTIONS.md)


def heading_difference(root_R, box_R) -> np.ndarray:
    """Signed angle (radians, in (-pi, pi]) that turns a body's heading onto a human box's, about
    the box's up axis.

    The heading is the facing direction projected perpendicular to the box's z (up) axis: the
    body's is ``root_R @ (0, -1, 0)``, the box's is ``-box_R[:, 1]`` (the human box's y axis points
    backwards, as the dataset builds it from the GT body; so a GT body against its own GT box gives 0).

    Args:
        root_R: (B, 3, 3) body root rotations, body -> camera.
        box_R: (B, 3, 3) human box rotations, box -> camera.
    """
    return heading_angle(root_R @ ANNY_FORWARD, -box_R[..., :, 1], box_R[..., :, 2])


def spread_weights(box_spread_deg, body_spread_deg, sigmas) -> np.ndarray:
    """Per-frame weights of detect's box heading against the regressor's, from how much each
    network's heading moves between an image and its mirror (the flip test's spread).

    A heading estimate whose mirror-image twin disagrees with it is less trustworthy: on the
    small profile's val split the flip spread correlates with the heading error by 0.61 for detect's
    human box and 0.40 for the regressor (docs/human.md). Each estimate gets
    sigma = a + b x spread (degrees) and the box the inverse-variance weight
    sigma_body^2 / (sigma_body^2 + sigma_box^2).

    Args:
        box_spread_deg, body_spread_deg: (B,) flip spreads, degrees (>= 0).
        sigmas: (a_box, b_box, a_body, b_body), a > 0 and b >= 0.

    Returns:
        (B,) float64 weights in (0, 1).
    """
    a_box, b_box, a_body, b_body = (float(x) for x in sigmas)
    if min(a_box, a_body) <= 0 or min(b_box, b_body) < 0:
        raise ValueError(f"spread_weights: need a > 0 and b >= 0, got {tuple(sigmas)}")
    box = (a_box + b_box * np.asarray(box_spread_deg, np.float64)) ** 2
    body = (a_body + b_body * np.asarray(body_spread_deg, np.float64)) ** 2
    return body / (body + box)


def turn_to_box_heading(out: dict, box_R, weight, K) -> tuple[dict, np.ndarray]:
    """Turn aligned bodies to the weighted mean of their heading and a detected human box's.

    Fuses two estimates of where the person faces: the regressor's root rotation and the
    detector's human box (another network; on the small profile's val split its heading is off
    by a median 5.2 degrees against the body's 8.5, their errors weakly correlated, so a weighted
    mean beats either, docs/human.md). The new heading is the direction of
    ``(1 - weight) b + weight d``, b and d the two unit heading vectors (a circular mean: for a
    small difference about ``weight`` of the way, for two headings near opposite the heavier one
    rather than a body turned sideways). Each body turns about the vertical (the box's up axis)
    through the centre of its box in the box's orientation (the point decode's anchor reads the
    body's depth from), so its depth stays. Pose and shape are untouched; the 2D projection
    leaves the alignment's fit by that turn, so ``keypoints2d`` are re-projected and
    ``residual_px`` and ``init_*`` (the alignment's own) are kept.

    Args:
        out: :func:`align_predictions` output for B bodies (camera frame, metres).
        box_R: (B, 3, 3) detected human box rotations, box -> camera.
        weight: in [0, 1], one for all bodies or (B,) one each (:func:`spread_weights`); 0 keeps
            the regressor's heading, 1 takes the box's.
        K: (B, 3, 3) image intrinsics.

    Returns:
        (a new dict with root_R, root_t, vertices, joints, keypoints3d, keypoints2d turned, the
        other entries as given; the turn per body (B,), radians).
    """
    weight = np.asarray(weight, np.float64)
    if not ((weight >= 0.0) & (weight <= 1.0)).all():
        raise ValueError(f"turn_to_box_heading: weights must be in [0, 1], got {weight.min()} to {weight.max()}")
    box_R = np.asarray(box_R, np.float64)
    d = heading_difference(np.asarray(out["root_R"], np.float64), box_R)
    turn = np.arctan2(weight * np.sin(d), (1.0 - weight) + weight * np.cos(d))
    R = axis_angle_to_matrix(box_R[:, :, 2] * turn[:, None])  # (B, 3, 3) about the up axis
    centre, _ = box_from_points(np.asarray(out["vertices"], np.float64), box_R)  # (B, 3)

    def turned(x):
        return (np.asarray(x, np.float64) - centre[:, None]) @ R.transpose(0, 2, 1) + centre[:, None]

    kps = turned(out["keypoints3d"])
    return {**out, "root_R": R @ out["root_R"], "root_t": turned(out["root_t"][:, None])[:, 0],
            "vertices": turned(out["vertices"]), "joints": turned(out["joints"]), "keypoints3d": kps,
            "keypoints2d": project_points(kps, np.asarray(K, np.float64)[:, None])}, turn


# ------------------------------------------------------------------------------------------
# Crop points and the body's mirror (regression with flip test, and training)
# ------------------------------------------------------------------------------------------


def frame_crop_points(frames: dict, i: int, source: str) -> np.ndarray:
    """Image points a frame's crop is built around: 'box' = the human 3D box's projected corners,
    'mask' = the person mask's bounding box (the box when the mask is empty)."""
    if source == "mask" and np.any(frames["human_mask"][i]):
        return mask_points(frames["human_mask"][i])
    if source in ("box", "mask"):
        return box_points(frames["human_box_center"][i], frames["human_box_dims"][i], frames["human_box_R"][i],
                          frames["K"][i])
    raise ValueError(f"crop source '{source}' is not 'box' or 'mask'")


MIRROR = np.diag([-1.0, 1.0, 1.0])
"""Reflection of x: in a crop camera a left-right image flip, in Anny's body frame the mirror across
the sagittal plane (the body's left side is +X)."""


@dataclass(frozen=True)
class MirrorMaps:
    """Index maps of the left-right mirror of an Anny body (Anny is symmetric to 0.4 mm).

    bones (J,): MAIN_BONES index of each bone's mirror; keypoints (23,): the same for the COCO +
    feet keypoints; vertices (V,) or None: each vertex's mirror (nearest mirrored vertex of the
    identity pose).
    """

    bones: np.ndarray
    keypoints: np.ndarray
    vertices: np.ndarray | None

    def point_index(self, n_joints: int, n_keypoints: int, vertex_stride: int, flipped: bool) -> np.ndarray:
        """Indices into concat(joints, keypoints, all vertices) of the target points
        (target_points()) of a body, or of its mirror image when ``flipped``."""
        n_vertices = len(self.vertices) if self.vertices is not None else 0
        j, k, v = np.arange(n_joints), np.arange(n_keypoints), np.arange(0, n_vertices, vertex_stride)
        if flipped:
            j, k, v = self.bones[j], self.keypoints[k], self.vertices[v]
        return np.concatenate([j, n_joints + k, n_joints + n_keypoints + v])


def mirror_maps(body=None) -> MirrorMaps:
    """MirrorMaps from the bone and keypoint names, and the vertex map from ``body`` when given."""
    from hoi_pipeline.human.anny_body import MAIN_BONES

    def swap(name: str) -> str:
        return name.replace(".L", ".X").replace(".R", ".L").replace(".X", ".R").replace(
            "left_", "X_").replace("right_", "left_").replace("X_", "right_")

    bones = np.array([MAIN_BONES.index(swap(b)) for b in MAIN_BONES])
    if body is None:
        return MirrorMaps(bones, np.arange(23), None)
    from scipy.spatial import cKDTree

    names = list(body.keypoint_names)
    keypoints = np.array([names.index(swap(k)) for k in names])
    verts = body(body.identity_params()).vertices[0].detach().cpu().double().numpy()
    _, vertices = cKDTree(verts).query(verts @ MIRROR)
    return MirrorMaps(bones, keypoints, vertices.astype(np.int64))
