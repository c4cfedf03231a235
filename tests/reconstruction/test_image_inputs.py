"""The decoder CNN's inputs: crops around the object's code cube with their exact intrinsics."""

import numpy as np
import pytest

from hoi_pipeline.geometry.camera import project_points
from hoi_pipeline.reconstruction import image_inputs

K_FRAME = np.array([[260.0, 0.0, 159.5], [0.0, 260.0, 119.5], [0.0, 0.0, 1.0]])


def _boxes(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    centre = np.stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.3, 0.4, n), rng.uniform(2.0, 4.0, n)], 1)
    angle = rng.uniform(0, 2 * np.pi, n)
    R = np.zeros((n, 3, 3))
    R[:, 0, 0] = R[:, 2, 2] = np.cos(angle)
    R[:, 0, 2], R[:, 2, 0] = np.sin(angle), -np.sin(angle)
    R[:, 1, 1] = 1.0
    dims = rng.uniform(0.2, 0.8, (n, 3))
    return centre, R, dims


def test_crop_intrinsics_move_every_point_with_the_crop():
    """A 3D point projects by the crop's K exactly where the crop's affine map sends its
    projection by the frame's K (a = size / side, shift size / 2 - a * centre)."""
    rng = np.random.default_rng(1)
    squares = np.array([[100.0, 80.0, 50.0], [200.0, 150.0, 120.0], [10.0, 230.0, 30.0]])
    K = np.repeat(K_FRAME[None], 3, 0)
    Kc = image_inputs.crop_intrinsics(K, squares, 64)
    points = np.stack([rng.uniform(-1, 1, (3, 20)), rng.uniform(-1, 1, (3, 20)), rng.uniform(1, 5, (3, 20))], -1)
    uv = project_points(points, K[:, None])
    a = 64 / squares[:, 2]
    expected = a[:, None, None] * uv + (32 - a[:, None] * squares[:, :2])[:, None]
    np.testing.assert_allclose(project_points(points, Kc[:, None]), expected, atol=1e-9)


def test_crop_shows_the_object_at_its_cells():
    """A frame painted white inside the object box's projection and black elsewhere: the crop is
    white at the projected box centre and every cell centre lands inside the crop."""
    import cv2

    from hoi_pipeline.geometry.boxes import box_corners
    from hoi_pipeline.reconstruction.conditioning import cell_centres, cube_side

    centre, R, dims = _boxes(4)
    frames = np.zeros((4, 240, 320, 3), np.uint8)
    for i in range(4):
        uv = project_points(box_corners(centre[i], dims[i], R[i]), K_FRAME)
        cv2.fillConvexPoly(frames[i], cv2.convexHull(np.round(uv).astype(np.int32)), (255, 255, 255))
    cfg = {"crop_size": 48, "crop_context": 1.1, "padding": 1.1, "input_size": [160, 120]}
    crops, Kc = image_inputs.decoder_images(frames, np.repeat(K_FRAME[None], 4, 0), centre, R, dims, cfg)
    assert crops.shape == (4, 48, 48, 3) and Kc.dtype == np.float32
    for i in range(4):
        u, v = np.round(project_points(centre[i][None], Kc[i].astype(np.float64))[0]).astype(int)
        assert crops[i, v, u].min() > 200
        cells = cell_centres(centre[i], R[i], float(cube_side(dims[i], 1.1)), 8).numpy()
        uv = project_points(cells, Kc[i].astype(np.float64))
        assert (uv > -0.5).all() and (uv < 47.5).all()


def test_whole_frame_mode_resizes():
    centre, R, dims = _boxes(2)
    frames = np.random.default_rng(0).integers(0, 255, (2, 240, 320, 3)).astype(np.uint8)
    images, K = image_inputs.decoder_images(frames, np.repeat(K_FRAME[None], 2, 0), centre, R, dims,
                                            {"input_size": [160, 120], "padding": 1.1})
    assert images.shape == (2, 120, 160, 3)
    np.testing.assert_allclose(K[0, 0, 0], 130.0)


@pytest.mark.parametrize("share", [0.0, 0.5])
def test_conditioning_dropout_zeroes_the_dropped_inputs(share):
    """batch_condition with dropout: a dropped object's condition equals its condition computed
    with zero joint distances and a zero category embedding; kept objects are unchanged."""
    import torch

    from hoi_pipeline.reconstruction import decoder_training as T

    cfg = T.model_config(8, 4, 3, 1.1, d_model=16, n_heads=2, n_layers=1, d_ff=32, token_dim=8, pe_freqs=2,
                         image_channels=8, pose_freqs=2, pose_dim=8, cnn_widths=(8,), input_size=(32, 24),
                         n_categories=5)
    model = T.build_model(cfg, seed=0).eval()
    n = 64
    rng = np.random.default_rng(0)
    centre, R, dims = _boxes(n)
    data = T.DecoderData(rng.integers(0, 255, (n, 24, 32, 3)).astype(np.uint8),
                         np.repeat((K_FRAME / 10)[None], n, 0).astype(np.float32), centre.astype(np.float32),
                         R.astype(np.float32), dims.astype(np.float32),
                         (centre[:, None] + rng.normal(0, 0.3, (n, 3, 3))).astype(np.float32),
                         np.zeros((n, 64), np.int64), rng.integers(0, 5, n))
    idx = np.arange(n)
    with torch.no_grad():
        full = T.batch_condition(model, data, idx, "cpu")
        dropped = T.batch_condition(model, data, idx, "cpu", (share, share), torch.Generator().manual_seed(3))
    C, P = model.transformer.config.image_channels, model.transformer.config.pose_dim
    np.testing.assert_allclose(dropped[..., :C], full[..., :C])  # the image is never dropped
    same_pose = torch.isclose(dropped[..., C:C + P], full[..., C:C + P], atol=1e-6).all(-1).all(-1)
    bias_only = torch.isclose(dropped[..., C:C + P], model.transformer.pose_proj.bias.expand_as(full[..., C:C + P]),
                              atol=1e-6).all(-1).all(-1)
    zero_cat = (dropped[..., C + P:] == 0).all(-1).all(-1)
    same_cat = torch.isclose(dropped[..., C + P:], full[..., C + P:]).all(-1).all(-1)
    assert bool((same_pose | bias_only).all()) and bool((same_cat | zero_cat).all())
    if share == 0.0:
        assert bool(same_pose.all()) and bool(same_cat.all())
    else:  # about half of 64 dropped, each flag drawn apart
        assert 16 < int(bias_only.sum()) < 48 and 16 < int(zero_cat.sum()) < 48
        assert bool((bias_only != zero_cat).any())
