"""Regressed body -> real camera: crops, weak <-> full perspective, alignment, training, metrics.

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
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from hoi_pipeline import checkpoints
from hoi_pipeline.geometry.boxes import box_corners, box_from_points, ray_rotation
from hoi_pipeline.geometry.camera import project_points
from hoi_pipeline.geometry.rotation import axis_angle_to_matrix, heading_angle, mean_rotation

ROOT_JOINT = 0  # MAIN_BONES[0] = spine05, the pelvis centre and the root bone's head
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

    body: an AnnyBody (hoi_pipeline.body.anny_body.get_body()); root_R (B, 3, 3); root_t (B, 3)
    metres; bone_R (B, J, 3, 3) local-ref rotations of MAIN_BONES; phenotypes (B, 6) in [0, 1].
    Tensors or arrays; differentiable for tensors.
    """
    from hoi_pipeline.body.anny_body import BodyParams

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
# Training
# ------------------------------------------------------------------------------------------

@dataclass
class CropSet:
    """Training material: per frame a pre-crop (wider than the network crop, so that jittered
    crops can be cut from it) and the camera-frame ground truth.

    images (N, P, P, 3) uint8; crops: N pre-crop Crop objects (K_image = the real K);
    half_extent (N,) of the network crop inside each pre-crop; root_R (N, 3, 3), root_t (N, 3)
    camera frame; bone_R (N, J, 3, 3); phenotypes (N, 6); joints (N, J, 3) camera frame;
    points (N, M, 3) float32 camera frame: target_points() of the GT body, which the weak camera
    targets are fitted to.
    """

    images: np.ndarray
    crops: list
    half_extent: np.ndarray
    root_R: np.ndarray
    root_t: np.ndarray
    bone_R: np.ndarray
    phenotypes: np.ndarray
    joints: np.ndarray
    points: np.ndarray

    def __len__(self) -> int:
        return len(self.crops)


def build_crop_set(frames: dict, size: int, margin: float, headroom: float, source: str = "box",
                   vertex_stride: int = 20) -> CropSet:
    """Pre-crops of frames given as arrays (a dict of the dataset split's fields, numpy).

    Each pre-crop is the perspective crop with margin x headroom at side ceil(size x headroom)
    rounded to even; the network crop is its centre with half-extent 1 / headroom of it.
    """
    n = len(frames["K"])
    P = int(2 * math.ceil(size * headroom / 2))
    images = np.empty((n, P, P, 3), np.uint8)
    crops, half = [], np.empty(n)
    for i in range(n):
        pts = frame_crop_points(frames, i, source)
        c = perspective_crop(pts, frames["K"][i], P, margin * headroom)
        images[i] = warp_crop(np.asarray(frames["image"][i]), c)
        crops.append(c)
        half[i] = P / (2 * c.K[0, 0]) / headroom
    root_R, root_t = camera_frame_root(frames["human_root_R"].astype(np.float64), frames["human_root_t"].astype(np.float64),
                                       frames["R_cw"].astype(np.float64), frames["t_cw"].astype(np.float64))
    points = target_points(frames["human_joints"], frames["human_keypoints3d"], frames["human_vertices"],
                           vertex_stride).astype(np.float32)
    return CropSet(images, crops, half, root_R, root_t, frames["human_bone_R"].astype(np.float64),
                   frames["human_phenotypes"].astype(np.float64), frames["human_joints"].astype(np.float64), points)


def concat_crop_sets(sets: list) -> CropSet:
    """One CropSet of several (e.g. built chunk by chunk), in order."""
    return CropSet(images=np.concatenate([s.images for s in sets]), crops=[c for s in sets for c in s.crops],
                   **{k: np.concatenate([getattr(s, k) for s in sets])
                      for k in ("half_extent", "root_R", "root_t", "bone_R", "phenotypes", "joints", "points")})


def frame_crop_points(frames: dict, i: int, source: str) -> np.ndarray:
    """Image points a frame's crop is built around: 'box' = the human 3D box's projected corners,
    'mask' = the person mask's bounding box (the box when the mask is empty)."""
    if source == "mask" and np.any(frames["human_mask"][i]):
        return mask_points(frames["human_mask"][i])
    if source in ("box", "mask"):
        return box_points(frames["human_box_center"][i], frames["human_box_dims"][i], frames["human_box_R"][i],
                          frames["K"][i])
    raise ValueError(f"crop source '{source}' is not 'box' or 'mask'")


@dataclass(frozen=True)
class TrainConfig:
    """Training schedule, augmentation and loss weights (train_human's params)."""

    steps: int = 1000
    batch_size: int = 32
    lr: float = 1e-3
    lr_end: float = 1e-5
    weight_decay: float = 1e-4
    jitter_scale: float = 0.1  # crop half-extent x U(1 - j, 1 + j)
    jitter_shift: float = 0.1  # crop centre moved by U(-j, j) x half-extent per axis
    colour: float = 0.2  # per-channel gain U(1 - c, 1 + c), brightness shift U(-c/2, c/2)
    flip: bool = True  # mirror half the crops left-right (image, pose with L/R swapped, camera)
    w_root: float = 1.0
    w_bones: float = 1.0
    w_phenotypes: float = 1.0
    w_cam: float = 1.0
    w_joints: float = 1.0  # root-relative 3D target points through Anny (metres, L1)
    w_joints2d: float = 1.0  # their weak-perspective 2D positions (normalised crop coords, L1)
    vertex_stride: int = 20  # of the target points (build_crop_set's)
    body_batch: int = 8  # samples per step posed through Anny for the joint losses; 0 = off
    eval_every: int = 200
    log_every: int = 50
    ema: float = 0.0  # decay of an exponential moving average of the weights, validated and kept (0 = off)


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
    from hoi_pipeline.body.anny_body import MAIN_BONES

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


def sample_batch(data: CropSet, index: np.ndarray, size: int, jitter: bool, cfg: TrainConfig,
                 generator, mirror: MirrorMaps | None = None) -> tuple[np.ndarray, dict]:
    """Network crops (B, S, S, 3) uint8 and targets (dict of float64 arrays) for frames ``index``.

    With ``jitter`` the crop's scale and centre are drawn from the torch ``generator``; targets
    follow the jittered crop exactly (its rotation and weak camera). With ``jitter``, cfg.flip and
    ``mirror``, half the samples are mirrored: the crop flipped left-right, the root rotation
    M R M, the bones M D M with left and right swapped, tx negated, the target points' x negated
    and ``point_index`` naming, for each target point, the predicted point it must match (the
    mirror's joint, keypoint or vertex).
    """
    import torch

    B = len(index)
    u = torch.rand(B, 4, generator=generator, dtype=torch.float64).numpy() * 2 - 1 if jitter else np.zeros((B, 4))
    flips = (u[:, 3] > 0) if (jitter and cfg.flip and mirror is not None) else np.zeros(B, bool)
    crops_u8 = np.empty((B, size, size, 3), np.uint8)
    root6, cams, Rs = np.empty((B, 3, 3)), np.empty((B, 3)), []
    points = np.empty((B,) + data.points.shape[1:], np.float32)
    for b, i in enumerate(index):
        pre = data.crops[i]
        h = data.half_extent[i] * (1 + cfg.jitter_scale * u[b, 0])
        d = np.array([cfg.jitter_shift * u[b, 1] * data.half_extent[i], cfg.jitter_shift * u[b, 2] * data.half_extent[i], 1.0])
        local = crop_about_ray(d, h, np.eye(3), size)
        # the homography into the pre-crop: K_pre R_local K^-1
        inner = Crop(K=local.K, R=local.R, size=size, K_image=pre.K)
        crops_u8[b] = warp_crop(data.images[i], inner)
        full = Crop(K=local.K, R=pre.R @ local.R, size=size, K_image=pre.K_image)
        root6[b], cams[b] = crop_targets(full, data.root_R[i], data.root_t[i], data.points[i])
        points[b] = (data.points[i] - data.root_t[i]) @ full.R  # root-relative, crop frame
        Rs.append(full.R)
    bones = data.bone_R[index].copy()
    for b in np.flatnonzero(flips):
        crops_u8[b] = crops_u8[b, :, ::-1]
        root6[b] = MIRROR @ root6[b] @ MIRROR
        bones[b] = MIRROR @ bones[b][mirror.bones] @ MIRROR
        cams[b, 1] *= -1
        points[b, :, 0] *= -1
    targets = {"root_R": root6, "cam": cams, "bones_R": bones, "phenotypes": data.phenotypes[index],
               "crop_R": np.stack(Rs), "points": points, "flipped": flips}
    if mirror is not None and mirror.vertices is not None:
        targets["point_index"] = np.stack([mirror.point_index(bones.shape[1], 23, cfg.vertex_stride, bool(f))
                                           for f in flips])
    return crops_u8, targets


def _colour_augment(x, generator, amount: float):
    import torch

    if amount <= 0:
        return x
    B = x.shape[0]
    gain = 1 + amount * (torch.rand(B, 3, 1, 1, generator=generator) * 2 - 1)
    shift = 0.5 * amount * (torch.rand(B, 1, 1, 1, generator=generator) * 2 - 1)
    return (x * gain.to(x) + shift.to(x)).clamp(0, 1)


def regressor_loss(pred: dict, tgt: dict, cfg: TrainConfig, body=None) -> tuple[Any, dict]:
    """Weighted loss of one batch (torch) and its parts (floats).

    Parameters: squared Frobenius error of the root and bone rotation matrices, L1 of the
    phenotypes, L1 of (log s, tx, ty). With ``body`` and cfg.body_batch > 0, the first
    body_batch samples are posed through Anny (root at the origin of the crop frame) and add
    L1 on the root-relative 3D target points (joints, keypoints, every vertex_stride-th vertex:
    target_points(), against the GT's ``tgt["points"]``, metres) and on their weak-perspective 2D
    positions (normalised crop coordinates, the GT's under the target camera); cfg.vertex_stride
    must be the stride the CropSet was built with.
    """
    import torch

    parts = {
        "root": ((pred["root_R"] - tgt["root_R"]) ** 2).sum((-1, -2)).mean(),
        "bones": ((pred["bones_R"] - tgt["bones_R"]) ** 2).sum((-1, -2)).mean(),
        "phenotypes": (pred["phenotypes"] - tgt["phenotypes"]).abs().mean(),
        "cam": ((pred["cam"][:, 0].log() - tgt["cam"][:, 0].log()).abs()
                + (pred["cam"][:, 1:] - tgt["cam"][:, 1:]).abs().sum(-1)).mean(),
    }
    weights = {"root": cfg.w_root, "bones": cfg.w_bones, "phenotypes": cfg.w_phenotypes, "cam": cfg.w_cam}
    n = min(cfg.body_batch, pred["root_R"].shape[0])
    if body is not None and n > 0:
        zero = torch.zeros(n, 3, dtype=pred["root_R"].dtype, device=pred["root_R"].device)
        p = pose_in_frame(body, pred["root_R"][:n], zero, pred["bones_R"][:n], pred["phenotypes"][:n])
        gj = tgt["points"][:n]
        if "point_index" in tgt:  # the predicted point each target point matches (mirrored samples)
            every = torch.cat([p.joints, p.keypoints, p.vertices], 1)
            index = tgt["point_index"][:n].long()
            pj = every.gather(1, index[..., None].expand(-1, -1, 3))
        else:
            pj = target_points(p.joints, p.keypoints, p.vertices, cfg.vertex_stride)
        if pj.shape != gj.shape:
            raise ValueError(f"target points {tuple(gj.shape)} do not match vertex_stride {cfg.vertex_stride} "
                             f"({tuple(pj.shape)}): build the CropSet with the same stride")
        parts["joints"] = (pj - gj).abs().sum(-1).mean()
        parts["joints2d"] = (weak_project(pj, pred["cam"][:n]) - weak_project(gj, tgt["cam"][:n])).abs().sum(-1).mean()
        weights["joints"], weights["joints2d"] = cfg.w_joints, cfg.w_joints2d
    total = sum(weights[k] * v for k, v in parts.items())
    return total, {k: float(v.detach()) for k, v in parts.items()}


def mean_targets(data: CropSet) -> dict:
    """Mean targets of a crop set (unjittered), to start the regressor's head there (torch)."""
    import torch

    from hoi_pipeline.geometry.rotation import matrix_to_rotation_6d

    root, cams = zip(*(crop_targets(_centre_crop(data, i), data.root_R[i], data.root_t[i], data.points[i])
                       for i in range(len(data))))
    f = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32)  # noqa: E731
    return {"root_6d": f(matrix_to_rotation_6d(np.stack(root)).mean(0)),
            "bones_6d": f(matrix_to_rotation_6d(data.bone_R).mean(0)),
            "phenotypes": f(data.phenotypes.mean(0)),
            "cam": f(np.concatenate([np.exp(np.log(np.stack(cams)[:, :1]).mean(0)), np.stack(cams)[:, 1:].mean(0)]))}


def _centre_crop(data: CropSet, i: int) -> Crop:
    pre = data.crops[i]
    f = pre.size / (2 * data.half_extent[i])  # same network-crop intrinsics up to the side, which cancels
    return Crop(K=np.array([[f, 0, (pre.size - 1) / 2], [0, f, (pre.size - 1) / 2], [0, 0, 1.0]]), R=pre.R,
                size=pre.size, K_image=pre.K_image)


@dataclass
class TrainResult:
    best_state: dict
    best_step: int
    best_val: float
    history: dict = field(default_factory=dict)
    seconds: float = 0.0


def train_regressor(model, train: CropSet, val: CropSet | None, cfg: TrainConfig, generator, device: str = "cpu",
                    body=None, log: Callable[[str], None] = print, state_path=None) -> TrainResult:
    """Train ``model`` (a HumanRegressor) on ``train``; keep the state best on ``val``.

    Adam with cosine decay from cfg.lr to cfg.lr_end over cfg.steps; batches, jitter, flips and
    colour augmentation all drawn from the torch ``generator`` (same seed -> same run on a CPU). Every
    cfg.eval_every steps (and at the end) the model is scored on ``val``: mean root-relative joint
    error in cm (MPJPE through Anny when ``body`` is given, else the parameter loss), lower is
    better. Without val the last state is kept.

    With ``cfg.ema`` = d > 0 the weights' exponential moving average (w_ema <- d w_ema + (1 - d) w
    after every step; BatchNorm statistics copied from the live model) is what is validated and
    kept. It smooths the last steps' noise; on the small profile with d = 0.999 it trailed the
    plain weights at every validation (docs/human.md), so it is off by default.

    With ``state_path`` the loop saves its state there every cfg.eval_every steps (models,
    optimiser, generator, best state, history), and resumes from a state found there, exactly as
    if it had not been stopped; the caller keys the path by the run's settings.
    """
    import copy

    import torch

    model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    ema = copy.deepcopy(model) if cfg.ema > 0 else None
    kept = model if ema is None else ema  # the model validated and returned
    size = model.input_size
    history: dict[str, list] = {"step": [], "loss": [], "val_step": [], "val": []}
    best = (math.inf, -1, copy.deepcopy(kept.state_dict()))
    running: dict[str, float] = {}
    first, elapsed = 0, 0.0
    resumed = checkpoints.load_train_state(state_path)
    if resumed is not None:
        model.load_state_dict(resumed["model"])
        if ema is not None:
            ema.load_state_dict(resumed["ema"])
        opt.load_state_dict(resumed["optimizer"])
        generator.set_state(resumed["generator"])
        first, elapsed, history, running = resumed["step"], resumed["seconds"], resumed["history"], resumed["running"]
        best = (resumed["best_val"], resumed["best_step"], resumed["best_state"])
        log(f"resuming after step {first} of {cfg.steps} ({state_path})")
    start = time.perf_counter()
    mirror = mirror_maps(body) if cfg.flip else None
    for step in range(first, cfg.steps):
        model.train()
        for g in opt.param_groups:
            g["lr"] = cfg.lr_end + 0.5 * (cfg.lr - cfg.lr_end) * (1 + math.cos(math.pi * step / max(cfg.steps - 1, 1)))
        index = torch.randint(len(train), (cfg.batch_size,), generator=generator).numpy()
        crops, tgt = sample_batch(train, index, size, True, cfg, generator, mirror)
        x = torch.as_tensor(crops).permute(0, 3, 1, 2).float().div_(255.0)
        x = _colour_augment(x, generator, cfg.colour).to(device)
        tgt_t = {k: torch.as_tensor(v, dtype=torch.int64 if k == "point_index" else torch.float32, device=device)
                 for k, v in tgt.items()}
        loss, parts = regressor_loss(model(x), tgt_t, cfg, body)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if ema is not None:
            _ema_update(ema, model, cfg.ema)
        history["step"].append(step)
        history["loss"].append(float(loss.detach()))
        for k, v in parts.items():
            running[k] = running.get(k, 0.0) + v
        if (step + 1) % cfg.log_every == 0:
            avg = " ".join(f"{k} {v / cfg.log_every:.4f}" for k, v in running.items())
            log(f"step {step + 1}/{cfg.steps} loss {np.mean(history['loss'][-cfg.log_every:]):.4f} ({avg}) "
                f"{(elapsed + time.perf_counter() - start) / (step + 1):.3f} s/step")
            running = {}
        if val is not None and len(val) and ((step + 1) % cfg.eval_every == 0 or step + 1 == cfg.steps):
            score = evaluate_regressor(kept, val, cfg, device, body)
            history["val_step"].append(step + 1)
            history["val"].append(score)
            log(f"val @ {step + 1}: {score:.3f}" + (" (best)" if score < best[0] else ""))
            if score < best[0]:
                best = (score, step + 1, copy.deepcopy(kept.state_dict()))
        if state_path is not None and (step + 1) % cfg.eval_every == 0:
            checkpoints.save_train_state(state_path, {
                "step": step + 1, "seconds": elapsed + time.perf_counter() - start, "model": model.state_dict(),
                "ema": None if ema is None else ema.state_dict(), "optimizer": opt.state_dict(),
                "generator": generator.get_state(), "history": history, "running": running,
                "best_val": best[0], "best_step": best[1], "best_state": best[2]})
    if val is None or not len(val):
        best = (float("nan"), cfg.steps, copy.deepcopy(kept.state_dict()))
    return TrainResult(best_state=best[2], best_step=best[1], best_val=best[0], history=history,
                       seconds=elapsed + time.perf_counter() - start)


def _ema_update(ema, model, decay: float) -> None:
    """w_ema <- decay w_ema + (1 - decay) w for parameters; buffers (BatchNorm statistics) copied."""
    import torch

    with torch.no_grad():
        for e, p in zip(ema.parameters(), model.parameters()):
            e.lerp_(p, 1.0 - decay)
        for e, b in zip(ema.buffers(), model.buffers()):
            e.copy_(b)


def evaluate_regressor(model, data: CropSet, cfg: TrainConfig, device: str = "cpu", body=None,
                       batch_size: int = 32) -> float:
    """Validation score: root-relative MPJPE (cm) of the regressed bodies on centred crops when
    ``body`` is given (posed in the crop frame; the GT joints turned into it), else the mean
    parameter loss."""
    import torch

    model.eval()
    total, count = 0.0, 0
    for lo in range(0, len(data), batch_size):
        index = np.arange(lo, min(lo + batch_size, len(data)))
        crops, tgt = sample_batch(data, index, model.input_size, False, cfg, None)
        x = torch.as_tensor(crops, device=device).permute(0, 3, 1, 2).float() / 255.0
        with torch.no_grad():
            pred = model(x)
            if body is None:
                tgt_t = {k: torch.as_tensor(v, dtype=torch.float32, device=device) for k, v in tgt.items()
                         if k != "point_index"}
                total += float(regressor_loss(pred, tgt_t, TrainConfig(body_batch=0))[0]) * len(index)
            else:
                zero = torch.zeros(len(index), 3, device=pred["root_R"].device)
                p = pose_in_frame(body, pred["root_R"], zero, pred["bones_R"], pred["phenotypes"])
                pj = p.joints.double().cpu().numpy()
                gj = (data.joints[index] - data.root_t[index][:, None]) @ tgt["crop_R"]  # camera -> crop frame
                total += float(mpjpe(pj, gj).sum()) * 100.0
        count += len(index)
    return total / max(count, 1)


# ------------------------------------------------------------------------------------------
# Metrics
# ------------------------------------------------------------------------------------------

def mpjpe(pred, gt, root: int = ROOT_JOINT) -> np.ndarray:
    """Root-aligned mean per-joint position error per frame: (B, J, 3), (B, J, 3) -> (B,) metres."""
    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    return np.linalg.norm((pred - pred[:, root:root + 1]) - (gt - gt[:, root:root + 1]), axis=-1).mean(-1)


def pa_mpjpe(pred, gt) -> np.ndarray:
    """Mean per-joint error after a similarity Procrustes of each frame's joints onto the GT:
    (B, J, 3), (B, J, 3) -> (B,) metres."""
    from hoi_pipeline.geometry.procrustes import apply_similarity, similarity_procrustes

    pred, gt = np.asarray(pred, np.float64), np.asarray(gt, np.float64)
    out = np.empty(len(pred))
    for i in range(len(pred)):
        aligned = apply_similarity(pred[i], similarity_procrustes(pred[i], gt[i]))
        out[i] = np.linalg.norm(aligned - gt[i], axis=-1).mean()
    return out


def per_vertex_error(pred, gt) -> np.ndarray:
    """Mean vertex distance per frame, no alignment: (B, V, 3), (B, V, 3) -> (B,) metres."""
    return np.linalg.norm(np.asarray(pred, np.float64) - np.asarray(gt, np.float64), axis=-1).mean(-1)


def chamfer_after_procrustes(pred_vertices, gt_vertices, faces, rng: np.random.Generator,
                             n_samples: int = 10_000) -> float:
    """BEHAVE protocol for the human (REFERENCE.md B): similarity Procrustes of the predicted
    mesh's vertices onto the GT's (same topology), then Chamfer (mean NN pred -> GT + GT -> pred,
    L2) between ``n_samples`` area-uniform surface samples of each mesh. Metres."""
    from hoi_pipeline.geometry.chamfer import chamfer_distance, sample_surface
    from hoi_pipeline.geometry.procrustes import apply_similarity, similarity_procrustes

    pred_vertices, gt_vertices = np.asarray(pred_vertices, np.float64), np.asarray(gt_vertices, np.float64)
    aligned = apply_similarity(pred_vertices, similarity_procrustes(pred_vertices, gt_vertices))
    return chamfer_distance(sample_surface(aligned, faces, n_samples, rng), sample_surface(gt_vertices, faces, n_samples, rng))
