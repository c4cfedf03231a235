"""3D box detection of the human and the object (paper Sec. 3.1, after Cube R-CNN and SMOKE).

The library behind the `train_detector` and `detect` stages: it knows nothing of the store.

- Priors: per-class mean box dims and the depth prior, fitted on the training split and kept in
  the model's config (so in the checkpoint).
- Input: images resized to the network input, plus the per-pixel ray channels of the resized
  intrinsics (:func:`network_input`).
- Targets from GT boxes (:func:`box_targets`): projected 3D centre in output cells (heatmap
  cell + offset), virtual depth, allocentric rotation (the box rotation relative to the ray
  through its centre), dims.
- Decoding (:func:`decode_regression`) through geometry/boxes.py: centre from (u, v) and
  virtual depth, dims = exp(d) x class mean dims, R_ego = M(ray) R_allo(6D).
- Losses (:func:`detection_loss`): the heatmap as a spatial soft-target cross-entropy (one
  instance of each class per image), category cross-entropy, Cube R-CNN's disentangled corner
  loss (each of the groups centre-uv, depth, dims, rotation builds the 8 corners with its own
  prediction and GT for the rest; L1 over corners), Chamfer over corners for the rotation
  group, and the joint corner loss (all predicted) taken as the minimum over the descriptions
  of the GT box that the category's symmetry makes equivalent.
- Evaluation (:func:`evaluate`): exact 3D IoU, centre and rotation errors (modulo symmetry),
  category accuracy.

Training (the dataset in memory, augmentation, the loop) is hoi_pipeline/detection/detector_training.py.

Units: metres, camera frame (OpenCV); pixels at the network input resolution ("net" pixels).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from hoi_pipeline.data.categories import CATEGORIES, CATEGORY_NAMES
from hoi_pipeline.geometry.boxes import (
    CORNER_SIGNS,
    Box,
    allocentric_to_egocentric,
    box_corners,
    box_iou_3d,
    decode_box_centre,
    egocentric_to_allocentric,
    encode_box_centre,
    rotation_error_deg,
)
from hoi_pipeline.geometry.rotation import heading_angle, mean_rotation

WHO = ("human", "object")
"""The two boxes of a frame, in the order of the heatmap channels."""

N_CATEGORIES = len(CATEGORY_NAMES)


# --- priors -----------------------------------------------------------------------------------

def fit_priors(human_dims: np.ndarray, object_dims: np.ndarray, categories: np.ndarray,
               human_depth_virtual: np.ndarray, object_depth_virtual: np.ndarray) -> dict:
    """Per-class mean dims and the log-virtual-depth prior from the training split.

    Args:
        human_dims, object_dims: (N, 3) box dims in metres.
        categories: (N,) object category ids.
        human_depth_virtual, object_depth_virtual: (N,) virtual depths of the box centres.

    Returns:
        {"human_mean_dims": [3], "object_mean_dims": [[3] x 20], "log_depth_mean": float}, JSON-
        able, the Detector's prior kwargs. A category absent from training gets the mean over
        all objects.
    """
    object_dims = np.asarray(object_dims, np.float64)
    categories = np.asarray(categories)
    overall = object_dims.mean(0) if len(object_dims) else np.full(3, 0.4)
    per_class = []
    for c in range(N_CATEGORIES):
        rows = object_dims[categories == c]
        per_class.append([float(v) for v in (rows.mean(0) if len(rows) else overall)])
    human = np.asarray(human_dims, np.float64).mean(0) if len(human_dims) else np.array([0.6, 0.5, 1.6])
    depths = np.concatenate([np.asarray(human_depth_virtual, np.float64), np.asarray(object_depth_virtual, np.float64)])
    return {"human_mean_dims": [float(v) for v in human], "object_mean_dims": per_class,
            "log_depth_mean": float(np.log(depths).mean()) if len(depths) else 3.0}


# --- input ------------------------------------------------------------------------------------

def resize_images(images: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Images and intrinsics at the network input size.

    Args:
        images: (N, H, W, 3) uint8.
        K: (N, 3, 3) or (3, 3) intrinsics of the images, pixels.
        size: (w, h) network input size.

    Returns:
        (N, h, w, 3) uint8 (area interpolation when shrinking) and (N, 3, 3) float64 K_net
        (geometry/camera.resize_intrinsics, anisotropic if the aspect differs).
    """
    import cv2

    from hoi_pipeline.geometry.camera import resize_intrinsics

    images = np.asarray(images)
    n, H, W = images.shape[:3]
    w, h = size
    K = np.broadcast_to(np.asarray(K, np.float64), (n, 3, 3))
    if (W, H) == (w, h):
        return np.ascontiguousarray(images), np.array(K)
    interp = cv2.INTER_AREA if w < W else cv2.INTER_LINEAR
    out = np.empty((n, h, w, 3), np.uint8)
    for i in range(n):
        out[i] = cv2.resize(images[i], (w, h), interpolation=interp)
    return out, resize_intrinsics(K, (W, H), (w, h))


def network_input(images, K_net):
    """The detector's input tensor.

    Args:
        images: (B, h, w, 3) uint8 tensor (or float in [0, 255]).
        K_net: (B, 3, 3) float tensor, intrinsics at (w, h).

    Returns:
        (B, 5, h, w) float32: RGB / 255 - 0.5, then ((u - cx) / fx, (v - cy) / fy) at pixel
        centres (the channels of geometry/camera.pixel_rays).
    """
    import torch

    b, h, w = images.shape[:3]
    rgb = images.permute(0, 3, 1, 2).float() / 255.0 - 0.5
    K = K_net.float()
    u = torch.arange(w, dtype=torch.float32, device=images.device)
    v = torch.arange(h, dtype=torch.float32, device=images.device)
    rx = (u[None, :] - K[:, 0, 2, None]) / K[:, 0, 0, None]  # (B, w)
    ry = (v[None, :] - K[:, 1, 2, None]) / K[:, 1, 1, None]  # (B, h)
    rays = torch.stack([rx[:, None, :].expand(b, h, w), ry[:, :, None].expand(b, h, w)], 1)
    return torch.cat([rgb, rays], 1)


# --- targets and decoding -----------------------------------------------------------------------

def pixel_to_cell(uv, stride: int):
    """Net pixels (..., 2) -> continuous output-grid coordinates (cell i's centre at i)."""
    return (uv - (stride - 1) / 2.0) / stride


def cell_to_pixel(c, stride: int):
    """Inverse of :func:`pixel_to_cell`."""
    return c * stride + (stride - 1) / 2.0


def box_targets(centre, dims, rotation, K_net, grid: tuple[int, int], stride: int) -> dict:
    """Regression targets of boxes (torch).

    Args:
        centre: (B, 3) metres, camera frame; dims (B, 3); rotation (B, 3, 3) box -> camera.
        K_net: (B, 3, 3) intrinsics at the network input.
        grid: (gw, gh) output grid size; stride: net pixels per cell.

    Returns:
        dict of tensors: uv (B, 2) projected centre in net pixels; grid_xy (B, 2) the same in
        continuous cells, clipped to the grid; cell (B, 2) long (ix, iy) its nearest cell;
        offset (B, 2) = uv in cells - cell (larger than half a cell only for centres outside
        the image); z_virtual (B,); rot_allo (B, 3, 3); centre, dims, rotation as given.
    """
    import torch

    uv, z_virtual = encode_box_centre(centre, K_net)
    c = pixel_to_cell(uv, stride)
    hi = torch.tensor([grid[0] - 1, grid[1] - 1], dtype=c.dtype, device=c.device)
    grid_xy = torch.minimum(torch.clamp(c, min=0.0), hi)
    cell = torch.round(grid_xy).long()
    return {
        "uv": uv, "grid_xy": grid_xy, "cell": cell, "offset": c - cell.to(c.dtype),
        "z_virtual": z_virtual,
        "rot_allo": egocentric_to_allocentric(rotation, centre),
        "centre": centre, "dims": dims, "rotation": rotation,
    }


def gather_cells(maps, cell):
    """Values of maps (B, C, h, w) at cells (B, 2) long (ix, iy) -> (B, C)."""
    import torch

    b = maps.shape[0]
    idx = torch.arange(b, device=maps.device)
    return maps[idx, :, cell[:, 1], cell[:, 0]]


def split_regression(reg, kind: str, category=None) -> dict:
    """Name the channels of gathered regression vectors (detection/network.py layout).

    Args:
        reg: (B, 12) human or (B, 9 + 3 C) object regression.
        kind: 'human' or 'object'.
        category: (B,) long, the object category whose dims to take (object only).

    Returns:
        {"offset" (B, 2), "depth" (B,), "rot6d" (B, 6), "dims" (B, 3)} raw values.
    """
    import torch

    out = {"offset": reg[:, 0:2], "depth": reg[:, 2], "rot6d": reg[:, 3:9]}
    if kind == "human":
        out["dims"] = reg[:, 9:12]
    else:
        per_class = reg[:, 9:].reshape(reg.shape[0], -1, 3)
        out["dims"] = per_class[torch.arange(reg.shape[0], device=reg.device), category]
    return out


def decode_regression(raw: dict, cell, K_net, mean_dims, log_depth_mean: float, stride: int) -> dict:
    """Boxes from raw regression values read at ``cell`` (torch, differentiable).

    Args:
        raw: output of :func:`split_regression`.
        cell: (B, 2) long, the cells they were read at.
        K_net: (B, 3, 3); mean_dims: (B, 3) class mean dims of each box.

    Returns:
        uv (B, 2) net pixels, z (B,) metres, centre (B, 3), dims (B, 3), rot_allo (B, 3, 3),
        rotation (B, 3, 3) egocentric (R_ego = M(ray through uv) R_allo).
    """
    uv = cell_to_pixel(cell.to(raw["offset"].dtype) + raw["offset"], stride)
    z_virtual = (raw["depth"] + log_depth_mean).exp()
    centre = decode_box_centre(uv, z_virtual, K_net)
    dims = raw["dims"].exp() * mean_dims
    rot_allo = rotation_from_6d(raw["rot6d"])
    return {"uv": uv, "z": centre[:, 2], "centre": centre, "dims": dims, "rot_allo": rot_allo,
            "rotation": allocentric_to_egocentric(rot_allo, centre)}


def rotation_from_6d(d6):
    """Rotation (..., 3, 3) from the detector's 6D output (..., 6), z axis first.

    The 6D vector holds the box's z (up) axis and then its x axis (geometry/rotation.py's
    Gram-Schmidt keeps the first exactly): up is the direction an upright object's box
    shares across frames, so it comes first and the output bias can start at "up".
    """
    from hoi_pipeline.geometry.rotation import rotation_6d_to_matrix

    return rotation_6d_to_matrix(d6)[..., [1, 2, 0]]


def rotation_to_6d(rotation):
    """Inverse of :func:`rotation_from_6d` on rotations: (..., 3, 3) -> (..., 6) = (z, x) columns."""
    from hoi_pipeline.geometry.rotation import matrix_to_rotation_6d

    return matrix_to_rotation_6d(rotation[..., [2, 0, 1]])


def encode_regression(targets: dict, mean_dims, log_depth_mean: float) -> dict:
    """The raw values that decode to the target boxes at their cells (inverse of
    :func:`decode_regression`; for tests)."""
    return {"offset": targets["offset"], "depth": targets["z_virtual"].log() - log_depth_mean,
            "rot6d": rotation_to_6d(targets["rot_allo"]), "dims": (targets["dims"] / mean_dims).log()}


# --- symmetry ---------------------------------------------------------------------------------

def _cube_rotations() -> list[np.ndarray]:
    """The 24 proper signed permutation matrices (rotations mapping the cube onto itself)."""
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[range(3), perm] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    return out


def _rz(k: int) -> np.ndarray:
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][k % 4]
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def symmetry_rotations(kind: str) -> list[np.ndarray]:
    """Rotations S of the box frame under which a box of this symmetry kind is the same object.

    'none' I; 'z2' {Rz(0), Rz(180)}; 'z4' and 'zinf' the four quarter turns about z (a box
    cannot be turned by other angles and stay the same box); 'full' the 24 rotations of the cube.
    """
    if kind == "none":
        return [np.eye(3)]
    if kind == "z2":
        return [_rz(0), _rz(2)]
    if kind in ("z4", "zinf"):
        return [_rz(k) for k in range(4)]
    if kind == "full":
        return _cube_rotations()
    raise ValueError(f"unknown symmetry kind {kind!r}")


def corner_permutation(S: np.ndarray) -> np.ndarray:
    """(8,) int: the box described as (R S, dims permuted by S) has corner i at GT corner p[i].

    For a signed permutation S, (R S) ((S^T s) ... ) = corner with signs S s_i, so the corner
    order of the alternative description is a permutation of the GT corners.
    """
    signs = CORNER_SIGNS @ np.asarray(S).T  # row i: S s_i
    lookup = {tuple(s): j for j, s in enumerate(CORNER_SIGNS.astype(int).tolist())}
    return np.array([lookup[tuple(np.rint(s).astype(int).tolist())] for s in signs])


@functools.lru_cache(maxsize=1)
def _permutation_table() -> np.ndarray:
    rows = []
    for kind in [c.symmetry for c in CATEGORIES] + ["none"]:
        perms = [corner_permutation(S) for S in symmetry_rotations(kind)]
        perms += [perms[0]] * (24 - len(perms))
        rows.append(perms)
    return np.asarray(rows, np.int64)


def symmetry_permutation_table() -> np.ndarray:
    """(21, 24, 8) int64: row c < 20 lists the corner permutations of category c's symmetry
    (padded with repeats of its first); row 20 is the human's (identity only)."""
    return _permutation_table().copy()


HUMAN_SYMMETRY_ROW = N_CATEGORIES


# --- losses -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class LossWeights:
    """Weights of the loss terms (corner terms are in metres, L1 averaged over coordinates)."""

    heatmap: float = 1.0
    category: float = 1.0
    center: float = 10.0
    depth: float = 10.0
    dims: float = 10.0
    rotation: float = 10.0
    joint: float = 10.0


def corner_l1(a, b):
    """(B, 8, 3), (B, 8, 3) -> (B,) mean absolute coordinate difference, metres."""
    return (a - b).abs().mean((1, 2))


def corner_chamfer(a, b):
    """(B, 8, 3), (B, 8, 3) -> (B,) symmetric Chamfer distance between the corner sets,
    (mean nearest distance a->b + b->a) / 2, metres (Euclidean)."""
    # sqrt(x + eps) - sqrt(eps): exactly 0 at 0 with a finite gradient there
    d = ((a[:, :, None, :] - b[:, None, :, :]).pow(2).sum(-1) + 1e-12).sqrt() - 1e-6
    return 0.5 * (d.min(2).values.mean(1) + d.min(1).values.mean(1))


def symmetric_corner_l1(pred, gt, perms):
    """Corner L1 to the closest equivalent description of the GT box.

    Args:
        pred, gt: (B, 8, 3) corners; perms: (B, P, 8) long corner permutations of each GT box.

    Returns:
        (B,) the minimum over the P descriptions of :func:`corner_l1`.
    """
    b, p = perms.shape[:2]
    alt = gt[:, None].expand(b, p, 8, 3).gather(2, perms[..., None].expand(b, p, 8, 3))
    return (pred[:, None] - alt).abs().mean((2, 3)).min(1).values


def heatmap_target(grid_xy, sigma, grid: tuple[int, int]):
    """Normalised Gaussian soft targets (B, h, w) around continuous centres (B, 2) in cells,
    sigma (B,) cells."""
    import torch

    gw, gh = grid
    xs = torch.arange(gw, dtype=grid_xy.dtype, device=grid_xy.device)
    ys = torch.arange(gh, dtype=grid_xy.dtype, device=grid_xy.device)
    d2 = (xs[None, None, :] - grid_xy[:, 0, None, None]) ** 2 + (ys[None, :, None] - grid_xy[:, 1, None, None]) ** 2
    g = torch.exp(-d2 / (2 * sigma[:, None, None] ** 2))
    return g / g.sum((1, 2), keepdim=True)


def box_sigma(corners, K_net, stride: int):
    """Heatmap sigma in cells from the projected size of boxes: sqrt(area of the projected
    corners' 2D box) / 6, at least 0.75 and at most 3 cells. corners (B, 8, 3) -> (B,)."""
    from hoi_pipeline.geometry.camera import project_points

    uv = project_points(corners, K_net[:, None])
    size = (uv.amax(1) - uv.amin(1)).clamp(min=1.0)
    return ((size[:, 0] * size[:, 1]).sqrt() / (6.0 * stride)).clamp(0.75, 3.0)


def neighbour_cells(cell, grid_xy, sigma, grid: tuple[int, int], radius: int):
    """The cells around each GT cell where the regression is trained, and their weights.

    Training the regression at the GT cell's neighbours too (each with its own offset target)
    keeps a box right when the heatmap peak lands a cell off.

    Args:
        cell: (B, 2) long GT cells; grid_xy (B, 2) continuous centres in cells; sigma (B,).
        radius: 0 = the GT cell only, 1 = its 3 x 3 neighbourhood, ...

    Returns:
        cells (B, M, 2) long, clamped into the grid; weights (B, M) summing to 1 per box,
        Gaussian in the distance to the centre (sigma), 0 outside the grid.
    """
    import torch

    r = torch.arange(-radius, radius + 1, device=cell.device)
    delta = torch.stack(torch.meshgrid(r, r, indexing="xy"), -1).reshape(-1, 2)
    cells = cell[:, None, :] + delta[None]
    size = torch.tensor(grid, device=cell.device)
    inside = ((cells >= 0) & (cells < size)).all(-1)
    d2 = ((cells.to(grid_xy.dtype) - grid_xy[:, None]) ** 2).sum(-1)
    w = torch.exp(-d2 / (2 * sigma[:, None] ** 2)) * inside
    w = w / w.sum(1, keepdim=True)
    return torch.minimum(cells.clamp(min=0), size - 1), w


def detection_loss(out: dict, batch: dict, model, weights: LossWeights = LossWeights(), radius: int = 1) -> tuple:
    """The training loss of a batch.

    Args:
        out: the Detector's output maps.
        batch: K_net (B, 3, 3); {who}_centre (B, 3), {who}_dims (B, 3), {who}_R (B, 3, 3) for
            who in WHO; category (B,) long.
        model: the Detector (its priors, stride and grid).
        radius: the regression and category terms are trained on the (2 radius + 1)^2 cells
            around the GT cell (:func:`neighbour_cells`).

    Returns:
        (total loss scalar, {term: float} of its parts).

    Corner terms per box (Cube R-CNN): 'center', 'depth', 'dims' rebuild the corners from that
    group's prediction and GT for the rest (L1); 'rotation' the same for the rotation, as the
    Chamfer distance between corner sets for objects (indifferent to the box's own symmetries)
    and as L1 for the human (whose front is known); 'joint' all predicted, L1 to the nearest
    description of the GT box that the category's symmetry allows.
    """
    import torch
    import torch.nn.functional as F

    from hoi_pipeline.geometry.camera import backproject

    stride, grid = model.out_stride, model.grid_size
    K = batch["K_net"]
    b = K.shape[0]
    table = torch.as_tensor(symmetry_permutation_table(), device=K.device)
    category = batch["category"]
    parts: dict[str, torch.Tensor] = {}
    total = 0.0
    for ch, who in enumerate(WHO):
        t = box_targets(batch[f"{who}_centre"], batch[f"{who}_dims"], batch[f"{who}_R"], K, grid, stride)
        gt_corners = box_corners(t["centre"], t["dims"], t["rotation"])
        sigma = box_sigma(gt_corners, K, stride)
        # heatmap: one instance per image -> spatial soft-target cross-entropy
        logits = out["heatmap"][:, ch].flatten(1)
        target = heatmap_target(t["grid_xy"], sigma, grid).flatten(1)
        heat = -(target * F.log_softmax(logits, 1)).sum(1).mean()
        cells, w = neighbour_cells(t["cell"], t["grid_xy"], sigma, grid, radius)
        m = cells.shape[1]
        rows = torch.arange(b, device=K.device).repeat_interleave(m)
        cells, w = cells.reshape(-1, 2), w.reshape(-1) / b
        maps = out[who]
        reg = maps[rows, :, cells[:, 1], cells[:, 0]]
        tr = {k: v[rows] for k, v in t.items() if k != "cell"}
        gt_c, K_r, cat = gt_corners[rows], K[rows], category[rows]
        if who == "human":
            raw = split_regression(reg, "human")
            mean_dims = model.human_mean_dims.expand(len(rows), 3)
            perms = table[HUMAN_SYMMETRY_ROW].expand(len(rows), -1, -1)
        else:
            raw = split_regression(reg, "object", cat)
            mean_dims = model.object_mean_dims[cat]
            perms = table[cat]
            cat_logits = out["category"][rows, :, cells[:, 1], cells[:, 0]]
            parts["category"] = (F.cross_entropy(cat_logits, cat, reduction="none") * w).sum()
        p = decode_regression(raw, cells, K_r, mean_dims, model.log_depth_mean, stride)
        centre_uv = backproject(p["uv"], tr["centre"][:, 2], K_r)  # group: projected centre
        centre_z = backproject(tr["uv"], p["z"], K_r)  # group: depth
        rot = box_corners(tr["centre"], tr["dims"], allocentric_to_egocentric(p["rot_allo"], tr["centre"]))  # through the GT ray
        rot_term = corner_chamfer(rot, gt_c) if who == "object" else symmetric_corner_l1(rot, gt_c, perms)
        terms = {
            "center": corner_l1(box_corners(centre_uv, tr["dims"], tr["rotation"]), gt_c),
            "depth": corner_l1(box_corners(centre_z, tr["dims"], tr["rotation"]), gt_c),
            "dims": corner_l1(box_corners(tr["centre"], p["dims"], tr["rotation"]), gt_c),
            "rotation": rot_term,
            "joint": symmetric_corner_l1(box_corners(p["centre"], p["dims"], p["rotation"]), gt_c, perms),
        }
        parts[f"{who}.heatmap"] = heat
        total = total + weights.heatmap * heat
        for name, value in terms.items():
            parts[f"{who}.{name}"] = (value * w).sum()
            total = total + getattr(weights, name) * parts[f"{who}.{name}"]
    total = total + weights.category * parts["category"]
    return total, {k: float(v.detach()) for k, v in parts.items()}


# --- prediction ---------------------------------------------------------------------------------

def expected_dims(per_class, category_scores):
    """Box dims as the expectation over the category posterior of each category's dims, so that a
    confusion between similar categories costs little.

    Args:
        per_class: (B, C, 3) dims in metres the box would have as each category (numpy or torch);
        category_scores: (B, C) probabilities.

    Returns:
        (B, 3) metres.
    """
    return (category_scores[:, :, None] * per_class).sum(1)


def predict_batch(model, x, K_net) -> dict:
    """Decode the Detector's output for a batch (torch, no gradients needed).

    Args:
        model: the Detector; x (B, 5, h, w) its input; K_net (B, 3, 3).

    Returns:
        tensors: {who}_center (B, 3), {who}_dims (B, 3), {who}_R (B, 3, 3), {who}_score (B,)
        (spatial-softmax probability mass in the 3x3 cells around the peak), category (B,)
        long, category_scores (B, C) softmax, object_dims_per_class (B, C, 3) metres (the object
        box's dims as each category; object_dims is their :func:`expected_dims`).
    """
    import torch
    import torch.nn.functional as F

    out = model(x)
    b = x.shape[0]
    gw, gh = model.grid_size
    res = {}
    for ch, who in enumerate(WHO):
        prob = F.softmax(out["heatmap"][:, ch].flatten(1).float(), 1).reshape(b, 1, gh, gw)
        peak = prob.flatten(1).argmax(1)
        cell = torch.stack([peak % gw, peak // gw], 1)
        res[f"{who}_score"] = F.avg_pool2d(prob, 3, 1, 1, count_include_pad=False).flatten(1).gather(
            1, peak[:, None])[:, 0] * 9.0
        reg = gather_cells(out[who].float(), cell)
        if who == "object":
            cat_scores = F.softmax(gather_cells(out["category"].float(), cell), 1)
            category = cat_scores.argmax(1)
            res["category"], res["category_scores"] = category, cat_scores
            raw = split_regression(reg, "object", category)
            per_class = reg[:, 9:].reshape(b, -1, 3).exp() * model.object_mean_dims[None]
            res["object_dims_per_class"] = per_class
            raw["dims"] = expected_dims(per_class, cat_scores).log()
            mean_dims = torch.ones(b, 3, device=reg.device)
        else:
            raw = split_regression(reg, "human")
            mean_dims = model.human_mean_dims.expand(b, 3)
        p = decode_regression(raw, cell, K_net.float(), mean_dims, model.log_depth_mean, model.out_stride)
        res[f"{who}_center"], res[f"{who}_dims"], res[f"{who}_R"] = p["centre"], p["dims"], p["rotation"]
    res["human_score"] = res["human_score"].clamp(max=1.0)
    res["object_score"] = res["object_score"].clamp(max=1.0)
    return res


def mirror_intrinsics(K_net: np.ndarray, width: int) -> np.ndarray:
    """K (..., 3, 3) of the left-right mirrored image of the given width: cx -> w - 1 - cx."""
    K = np.array(K_net, copy=True)
    K[..., 0, 2] = (width - 1) - K[..., 0, 2]
    return K


def average_with_mirror(pred: dict, mirrored: dict) -> dict:
    """Merge the predictions of images and of their left-right mirrors (test-time augmentation).

    ``mirrored`` is taken back to the original image first (centre F c, rotation F R F with F =
    diag(-1, 1, 1), as in :func:`flip_batch`). Then, per box: the ray the mean of the two rays'
    (x/z, y/z), depth the geometric mean, rotation the SVD projection of the sum of the two, dims
    the geometric mean; category scores and heatmap scores are averaged. For an object the
    mirrored description is first turned by the symmetry rotation S of the (averaged) category
    that brings it nearest the other (R S, dims |S|^T d), so that two descriptions of the same
    symmetric box are not averaged into a wrong one.

    Args:
        pred, mirrored: :func:`predict` outputs for the same N frames, numpy.

    Returns:
        a dict like :func:`predict`'s (float32; category int16), and ``human_flip_spread_deg``
        (N,): how far the two passes' human headings (the boxes' -y axes about the merged box's
        up axis) lie apart, degrees; it tells how far that heading can be trusted
        (human.heading_fusion=spread).
    """
    flip = np.array([-1.0, 1.0, 1.0])
    F_ = np.diag(flip)
    out = {}
    scores = (np.asarray(pred["category_scores"], np.float64) + np.asarray(mirrored["category_scores"], np.float64)) / 2
    category = scores.argmax(1)
    out["category"], out["category_scores"] = category, scores
    for who in WHO:
        c1 = np.asarray(pred[f"{who}_center"], np.float64)
        c2 = np.asarray(mirrored[f"{who}_center"], np.float64) * flip
        z = np.sqrt(c1[:, 2] * c2[:, 2])
        ray = (c1[:, :2] / c1[:, 2:] + c2[:, :2] / c2[:, 2:]) / 2
        out[f"{who}_center"] = np.concatenate([ray * z[:, None], z[:, None]], 1)
        R1 = np.asarray(pred[f"{who}_R"], np.float64)
        R2 = F_ @ np.asarray(mirrored[f"{who}_R"], np.float64) @ F_
        d1 = np.asarray(pred[f"{who}_dims"], np.float64)
        d2 = np.array(mirrored[f"{who}_dims"], np.float64)  # a copy: re-described in place below
        if who == "object":
            per_class1 = np.asarray(pred["object_dims_per_class"], np.float64)
            per_class2 = np.array(mirrored["object_dims_per_class"], np.float64)
        kinds = ["none"] * len(R1) if who == "human" else [CATEGORIES[c].symmetry for c in category]
        for kind in set(kinds):
            rows = np.array([k == kind for k in kinds], bool)
            S = np.stack(symmetry_rotations(kind))                                   # (m, 3, 3)
            turned = R2[rows][:, None] @ S[None]                                     # (n, m, 3, 3)
            best = np.linalg.norm(turned - R1[rows][:, None], axis=(2, 3)).argmin(1)
            R2[rows] = turned[np.arange(len(best)), best]
            d2[rows] = np.einsum("nji,nj->ni", np.abs(S[best]), d2[rows])
            if who == "object":
                per_class2[rows] = np.einsum("nji,ncj->nci", np.abs(S[best]), per_class2[rows])
        out[f"{who}_R"] = mean_rotation(R1, R2)
        if who == "human":
            up = out["human_R"][:, :, 2]
            out["human_flip_spread_deg"] = np.abs(np.degrees(heading_angle(-R1[:, :, 1], -R2[:, :, 1], up)))
        out[f"{who}_dims"] = np.sqrt(d1 * d2)
        if who == "object":
            out["object_dims_per_class"] = np.sqrt(per_class1 * per_class2)
        out[f"{who}_score"] = (np.asarray(pred[f"{who}_score"], np.float64) + np.asarray(mirrored[f"{who}_score"])) / 2
    return {k: v.astype(np.int16) if k == "category" else v.astype(np.float32) for k, v in out.items()}


def predict(model, images: np.ndarray, K_net: np.ndarray, batch_size: int = 32, device: str = "cpu",
            flip_test: bool = False) -> dict:
    """Predict boxes for images already at the network input size.

    Args:
        model: the Detector; images (N, h, w, 3) uint8; K_net (N, 3, 3).
        flip_test: also run the left-right mirrored images and merge the two
            (:func:`average_with_mirror`; twice the cost).

    Returns:
        numpy arrays as :func:`predict_batch` (float32; category int16).
    """
    if flip_test:
        images = np.asarray(images)
        mirrored = predict(model, images[:, :, ::-1], mirror_intrinsics(K_net, images.shape[2]), batch_size, device)
        return average_with_mirror(predict(model, images, K_net, batch_size, device), mirrored)

    import torch

    model.eval()
    chunks: dict[str, list] = {}
    with torch.inference_mode():
        for s in range(0, len(images), batch_size):
            imgs = torch.from_numpy(np.ascontiguousarray(images[s:s + batch_size])).to(device)
            K = torch.from_numpy(np.asarray(K_net[s:s + batch_size], np.float32)).to(device)
            for k, v in predict_batch(model, network_input(imgs, K), K).items():
                chunks.setdefault(k, []).append(v.cpu().numpy())
    if not chunks:  # no images: empty arrays of the right shapes
        c = int(model.n_categories)
        shapes = {"center": (0, 3), "dims": (0, 3), "R": (0, 3, 3), "score": (0,)}
        chunks = {f"{w}_{f}": [np.zeros(sh)] for w in WHO for f, sh in shapes.items()}
        chunks.update(category=[np.zeros(0)], category_scores=[np.zeros((0, c))],
                      object_dims_per_class=[np.zeros((0, c, 3))])
    out = {k: np.concatenate(v) for k, v in chunks.items()}
    out = {k: v.astype(np.int16) if k == "category" else v.astype(np.float32) for k, v in out.items()}
    return out


def detect_batch(digest: str, ckpt: dict, device: str, threads: int, flip_test: bool, item) -> dict:
    """One batch of images on a worker: the Detector of ``ckpt`` (built once per worker process
    and kept while its tasks bring the same ``digest``: checkpoints.worker_module) on
    ``item = (images (B, h, w, 3) uint8 at the network size, K_net (B, 3, 3))``, as
    :func:`predict` gives it."""
    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection.network import Detector

    images, K_net = item
    model = checkpoints.worker_module(digest, ckpt, Detector, device, threads)
    return predict(model, images, K_net, batch_size=len(images), device=checkpoints.pick_device(device),
                   flip_test=flip_test)


# --- evaluation ---------------------------------------------------------------------------------

def box_errors(pred: dict, gt: dict, who: str, symmetries: list[str]) -> dict:
    """Per-frame IoU, centre error (cm) and rotation error (deg) of one kind of box.

    Args:
        pred, gt: dicts with {who}_center (N, 3), {who}_dims (N, 3), {who}_R (N, 3, 3).
        symmetries: (N,) symmetry kind per frame (categories.py) for the rotation error.
    """
    c_p, d_p, R_p = (np.asarray(pred[f"{who}_{k}"], np.float64) for k in ("center", "dims", "R"))
    c_g, d_g, R_g = (np.asarray(gt[f"{who}_{k}"], np.float64) for k in ("center", "dims", "R"))
    n = len(c_g)
    iou = np.array([box_iou_3d(Box(c_p[i], d_p[i], R_p[i]), Box(c_g[i], d_g[i], R_g[i])) for i in range(n)])
    rot = np.zeros(n)
    for kind in set(symmetries):
        rows = np.array([s == kind for s in symmetries], bool)
        rot[rows] = rotation_error_deg(R_p[rows], R_g[rows], kind)
    return {"iou": iou, "center_err_cm": 100.0 * np.linalg.norm(c_p - c_g, axis=1),
            "depth_err_cm": 100.0 * np.abs(c_p[:, 2] - c_g[:, 2]), "rot_err_deg": rot,
            "dims_err_pct": 100.0 * np.abs(d_p / d_g - 1.0).mean(1)}


def _stats(err: dict) -> dict:
    if len(err["iou"]) == 0:
        return {"n": 0}
    return {
        "n": int(len(err["iou"])),
        "iou_mean": float(err["iou"].mean()),
        "iou_ge_025": float((err["iou"] >= 0.25).mean()),
        "iou_ge_050": float((err["iou"] >= 0.5).mean()),
        "center_err_cm_median": float(np.median(err["center_err_cm"])),
        "depth_err_cm_median": float(np.median(err["depth_err_cm"])),
        "rot_err_deg_median": float(np.median(err["rot_err_deg"])),
        "dims_err_pct_median": float(np.median(err["dims_err_pct"])),
    }


def evaluate(pred: dict, gt: dict) -> tuple[dict, dict]:
    """Metrics of predicted boxes against GT.

    Args:
        pred: :func:`predict` output; gt: {who}_center/dims/R and category (N,).

    Returns:
        (summary, per_frame): summary = {"human": {...}, "object": {..., "by_category":
        {name: iou_mean}}, "category_accuracy": float, "n": N} with iou_mean, iou_ge_025,
        iou_ge_050, center_err_cm_median, depth_err_cm_median, rot_err_deg_median (objects
        modulo their category's symmetry), dims_err_pct_median; per_frame = {"{who}_iou",
        "{who}_center_err_cm", "{who}_rot_err_deg"} (N,) arrays.
    """
    cats = np.asarray(gt["category"]).astype(int)
    n = len(cats)
    summary: dict = {"n": int(n)}
    per_frame = {}
    for who in WHO:
        sym = ["none"] * n if who == "human" else [CATEGORIES[c].symmetry for c in cats]
        err = box_errors(pred, gt, who, sym)
        summary[who] = _stats(err)
        for k in ("iou", "center_err_cm", "rot_err_deg"):
            per_frame[f"{who}_{k}"] = err[k].astype(np.float32)
        if who == "object" and n:
            summary[who]["by_category"] = {CATEGORY_NAMES[c]: float(err["iou"][cats == c].mean())
                                           for c in sorted(set(cats.tolist()))}
    summary["category_accuracy"] = float((np.asarray(pred["category"]).astype(int) == cats).mean()) if n else None
    return summary, per_frame


def val_score(summary: dict) -> float:
    """Model selection score: object mean IoU + human mean IoU."""
    return float(summary["object"].get("iou_mean", 0.0) + summary["human"].get("iou_mean", 0.0))
