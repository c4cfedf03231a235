"""Per-cell conditioning of the code transformer, and generation orders: pure torch functions.

The object's code grid (docs/CONVENTIONS.md, SDF grid) is a cube of side ``side = max(box dims)
x padding`` centred on the object box and axis-aligned in the box frame, split into k x k x k
cells. Cell ``[i, j, l]`` has flat index ``m = (i * k + j) * k + l`` (C order of a (k, k, k) array,
so ``codes.reshape(-1)[m] == codes[i, j, l]``) and its centre in the box frame is::

    ((i + 0.5) / k - 0.5, (j + 0.5) / k - 0.5, (l + 0.5) / k - 0.5) * side

exactly the voxel-centre rule of :class:`hoi_pipeline.geometry.sdf.Grid` applied to a grid of
resolution k. In the camera frame a box-frame point p is ``R @ p + centre``.

Per cell the transformer is conditioned on (paper Sec. 3.2)

- image features: the CNN runs ONCE per image; its feature map is sampled (bilinear,
  ``grid_sample``) at ``n x n`` points spread over the axis-aligned pixel rectangle that holds
  the projections of the cell's 8 corners, and the samples are averaged;
- the human pose: distances (metres) from the cell centre to the J body joints, each turned
  into Fourier features here; the linear layer that follows lives in the module
  (:class:`hoi_pipeline.reconstruction.transformer.CodeTransformer`).

Shapes: B objects, M = k^3 cells, J joints, C feature channels, F Fourier frequencies. All
functions take and return torch tensors (float32 or float64) and broadcast over leading dims
``...`` where stated; nothing here keeps state or reads files. Randomness (random orders) comes
only from a ``torch.Generator`` passed in.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from hoi_pipeline.geometry.boxes import CORNER_SIGNS

MIN_DEPTH = 1e-3
"""Metres: cell corners closer to (or behind) the camera plane are clamped to this depth before
projection, so that a box crossing z = 0 gives a huge but finite rectangle instead of a mirror."""

ORDERS = ("raster", "random")


# ----------------------------------------------------------------------------- the cell grid


def cube_side(dims, padding: float) -> torch.Tensor:
    """Side of the code/SDF cube of boxes: ``max(dims) * padding``.

    Args:
        dims: (..., 3) box side lengths, metres.
        padding: grid side / largest box side (the shape prior's padding, >= 1).

    Returns:
        (...) metres.
    """
    dims = torch.as_tensor(dims)
    return dims.amax(-1) * float(padding)


def cell_offsets(k: int, dtype=torch.float32, device=None) -> torch.Tensor:
    """Cell centres of the unit cube [-0.5, 0.5]^3 split into k^3 cells, flat C order.

    Returns:
        (k^3, 3): row ``(i * k + j) * k + l`` is ``((i, j, l) + 0.5) / k - 0.5``; multiply by the
        cube side for metres in the box frame.
    """
    axis = (torch.arange(k, dtype=dtype, device=device) + 0.5) / k - 0.5
    gi, gj, gl = torch.meshgrid(axis, axis, axis, indexing="ij")
    return torch.stack([gi, gj, gl], -1).reshape(-1, 3)


def cell_positions(k: int, dtype=torch.float32, device=None) -> torch.Tensor:
    """Normalised cell-centre coordinates in [-1, 1] (box frame, cube units), flat C order.

    Returns:
        (k^3, 3) ``2 * cell_offsets(k)``: what the transformer's positional encoding reads.
    """
    return 2.0 * cell_offsets(k, dtype, device)


def cell_centres(centre, rotation, side, k: int) -> torch.Tensor:
    """Cell centres of boxes' k^3 code grids in the camera frame.

    Args:
        centre: (..., 3) box centres, metres, camera frame.
        rotation: (..., 3, 3) box frame -> camera.
        side: (...) or float, cube side in metres (:func:`cube_side`).
        k: cells per axis.

    Returns:
        (..., k^3, 3) metres, camera frame, flat C order of the cells.
    """
    centre, rotation = torch.as_tensor(centre), torch.as_tensor(rotation)
    side = torch.as_tensor(side, dtype=centre.dtype, device=centre.device)
    local = cell_offsets(k, centre.dtype, centre.device) * side[..., None, None]  # (..., M, 3)
    return local @ rotation.transpose(-1, -2) + centre[..., None, :]


def cell_corners(centre, rotation, side, k: int) -> torch.Tensor:
    """The 8 corners of every cell, camera frame, in the corner order of geometry/boxes.py.

    Each cell is a cube of edge ``side / k`` with the box's rotation, so its corners are the
    corners of the box (cell centre, (side / k,) * 3, R).

    Returns:
        (..., k^3, 8, 3) metres.
    """
    centre, rotation = torch.as_tensor(centre), torch.as_tensor(rotation)
    side = torch.as_tensor(side, dtype=centre.dtype, device=centre.device)
    centres = cell_centres(centre, rotation, side, k)  # (..., M, 3)
    signs = torch.as_tensor(CORNER_SIGNS, dtype=centre.dtype, device=centre.device)  # (8, 3)
    offsets = (signs * 0.5) * (side / k)[..., None, None]  # (..., 8, 3) box frame
    offsets = offsets @ rotation.transpose(-1, -2)  # (..., 8, 3) camera frame
    return centres[..., :, None, :] + offsets[..., None, :, :]


def project(points, K) -> torch.Tensor:
    """Pinhole projection (geometry/camera.py convention) with depth clamped to MIN_DEPTH.

    Args:
        points: (..., P, 3) camera frame, metres.
        K: (..., 3, 3) intrinsics, pixels (one per leading index).

    Returns:
        (..., P, 2) pixels (u, v); pixel (i, j)'s centre is at (i, j).
    """
    K = torch.as_tensor(K, dtype=points.dtype, device=points.device)
    z = points[..., 2:3].clamp_min(MIN_DEPTH)
    focal = torch.stack([K[..., 0, 0], K[..., 1, 1]], -1)[..., None, :]
    principal = torch.stack([K[..., 0, 2], K[..., 1, 2]], -1)[..., None, :]
    return focal * points[..., :2] / z + principal


def cell_rects(centre, rotation, side, k: int, K) -> torch.Tensor:
    """Pixel rectangles holding the projections of each cell's 8 corners.

    Args:
        centre, rotation, side, k: as in :func:`cell_centres`.
        K: (..., 3, 3) intrinsics of the image each box is seen in.

    Returns:
        (..., k^3, 4) ``(u_min, v_min, u_max, v_max)`` in pixels.
    """
    corners = cell_corners(centre, rotation, side, k)  # (..., M, 8, 3)
    shape = corners.shape
    K = torch.as_tensor(K, dtype=corners.dtype, device=corners.device)
    uv = project(corners.reshape(*shape[:-3], -1, 3), K).reshape(*shape[:-1], 2)
    return torch.cat([uv.amin(-2), uv.amax(-2)], -1)


def sample_cell_features(feature_map, rects, image_size, n: int = 3) -> torch.Tensor:
    """Mean of n x n bilinear samples of a feature map inside each cell's pixel rectangle.

    The feature map covers the whole image (a CNN's output at any stride): pixel coordinate u
    maps to the normalised coordinate ``(u + 0.5) / W * 2 - 1`` of ``grid_sample`` with
    ``align_corners=False``, which is the pixel-centre convention of geometry/camera.py at
    every resolution. Samples sit at the centres of an n x n split of the rectangle. Samples
    outside the image read zeros (no image evidence there).

    Args:
        feature_map: (B, C, h, w) one map per object (index a per-image map with the object's
            image index first; the CNN itself runs once per image).
        rects: (B, M, 4) ``(u_min, v_min, u_max, v_max)`` pixels of the image (:func:`cell_rects`).
        image_size: (W, H) of the image the rectangles are in, pixels.
        n: samples per rectangle side.

    Returns:
        (B, M, C) features, dtype of the feature map.
    """
    B, C = feature_map.shape[:2]
    M = rects.shape[1]
    W, H = image_size
    frac = (torch.arange(n, dtype=rects.dtype, device=rects.device) + 0.5) / n  # (n,)
    u = rects[..., 0:1] + (rects[..., 2:3] - rects[..., 0:1]) * frac  # (B, M, n)
    v = rects[..., 1:2] + (rects[..., 3:4] - rects[..., 1:2]) * frac  # (B, M, n)
    gu = (u + 0.5) / W * 2.0 - 1.0
    gv = (v + 0.5) / H * 2.0 - 1.0
    grid = torch.stack(
        [gu[..., None, :].expand(B, M, n, n), gv[..., :, None].expand(B, M, n, n)], -1
    ).reshape(B, M, n * n, 2)
    # Far-off cells give huge coordinates; clamp well outside [-1, 1] to keep them finite.
    grid = grid.clamp(-4.0, 4.0).to(feature_map.dtype)
    samples = F.grid_sample(feature_map, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return samples.mean(-1).transpose(1, 2)  # (B, C, M, n*n) -> (B, M, C)


# ----------------------------------------------------------------------------- Fourier features


def fourier_features(x, n_freqs: int, include_input: bool = True) -> torch.Tensor:
    """Trigonometric encoding ``[x, sin(2^f pi x), cos(2^f pi x)]`` for f = 0 .. n_freqs - 1.

    Args:
        x: (..., D) values, best scaled to about [-1, 1].
        n_freqs: F.

    Returns:
        (..., D * (2F + include_input)), grouped [x | sin of all (d, f) | cos of all (d, f)].
    """
    freqs = math.pi * (2.0 ** torch.arange(n_freqs, dtype=x.dtype, device=x.device))  # (F,)
    angles = (x[..., :, None] * freqs).flatten(-2)  # (..., D*F)
    parts = [x] if include_input else []
    return torch.cat(parts + [torch.sin(angles), torch.cos(angles)], -1)


def fourier_dim(d: int, n_freqs: int, include_input: bool = True) -> int:
    """Output size of :func:`fourier_features` for D = d inputs."""
    return d * (2 * n_freqs + int(include_input))


def joint_distances(centres, joints) -> torch.Tensor:
    """Euclidean distances from cell centres to body joints.

    Args:
        centres: (..., M, 3) metres, camera frame.
        joints: (..., J, 3) metres, same frame.

    Returns:
        (..., M, J) metres.
    """
    return (centres[..., :, None, :] - joints[..., None, :, :]).norm(dim=-1)


def pose_features(centres, joints, n_freqs: int, scale: float = 1.0) -> torch.Tensor:
    """The distance part of the human-pose encoding: Fourier features of cell-joint distances.

    Args:
        centres: (..., M, 3) cell centres, metres.
        joints: (..., J, 3) body joints, metres, same frame.
        n_freqs: F.
        scale: metres mapped to 1 before the encoding (the lowest frequency has period
            2 * scale).

    Returns:
        (..., M, J * (2F + 1)); the module's linear layer takes it from here.
    """
    return fourier_features(joint_distances(centres, joints) / scale, n_freqs)


def object_conditions(feature_map, image_size, K, centre, rotation, side, k: int, joints,
                      n_samples: int = 3, pose_freqs: int = 4, pose_scale: float = 1.0):
    """Both per-cell inputs of a batch of objects, from one CNN feature map per object.

    Args:
        feature_map: (B, C, h, w) the CNN map of each object's image.
        image_size: (W, H) pixels of the images (the CNN's input size).
        K: (B, 3, 3) intrinsics of those images.
        centre, rotation: (B, 3), (B, 3, 3) object boxes, camera frame.
        side: (B,) cube sides, metres (:func:`cube_side`).
        k: cells per axis.
        joints: (B, J, 3) body joints, camera frame, metres.
        n_samples, pose_freqs, pose_scale: see :func:`sample_cell_features`, :func:`pose_features`.

    Returns:
        image features (B, M, C) and pose features (B, M, J * (2 pose_freqs + 1)).
    """
    rects = cell_rects(centre, rotation, side, k, K)
    image = sample_cell_features(feature_map, rects, image_size, n_samples)
    pose = pose_features(cell_centres(centre, rotation, side, k), joints, pose_freqs, pose_scale)
    return image, pose.to(image.dtype)


# ----------------------------------------------------------------------------- generation orders


def generation_order(kind: str, k: int, batch: int, generator: torch.Generator | None = None,
                     device=None) -> torch.Tensor:
    """The order in which cells are generated, one row per sequence.

    ``order[b, t]`` is the flat cell index generated at step t of sequence b. Training (teacher
    forcing) and decoding both take this tensor, so they use the same mechanism.

    Args:
        kind: 'raster' (every row is 0, 1, ..., M - 1: C order, z fastest) or 'random' (an
            independent uniform permutation per row, AutoSDF's choice, drawn from
            ``generator``).
        k: cells per axis, M = k^3.
        batch: rows.
        generator: required for 'random'; its state advances.

    Returns:
        (batch, M) int64.
    """
    M = k ** 3
    if kind == "raster":
        return torch.arange(M, device=device).expand(batch, M).clone()
    if kind == "random":
        if generator is None:
            raise ValueError("generation_order('random') needs a torch.Generator (seeded); none was given")
        return torch.stack([torch.randperm(M, generator=generator) for _ in range(batch)]).to(device)
    raise ValueError(f"unknown generation order {kind!r}; expected one of {ORDERS}")


def to_generation_order(codes, order) -> torch.Tensor:
    """Codes in cell order (B, M) (``codes.reshape(B, -1)``) -> generation order (B, M)."""
    return torch.gather(codes, 1, order)


def to_cell_order(tokens, order) -> torch.Tensor:
    """Inverse of :func:`to_generation_order`: tokens (B, M) in generation order -> cell order."""
    out = torch.empty_like(tokens)
    return out.scatter_(1, order, tokens)
