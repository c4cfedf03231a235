import copy

import numpy as np
import pytest
import torch
import trimesh

from hoi_pipeline.shape_prior import sdf_prior as sp
from hoi_pipeline.geometry.meshing import NoSurfaceError
from hoi_pipeline.geometry.sdf import DegenerateMeshError, EmptyMeshError, MeshError
from hoi_pipeline.shape_prior.pvqvae import PVQVAEConfig
from stages import train_pvqvae

TINY_MODEL = PVQVAEConfig(resolution=16, cells=8, n_codes=16, code_dim=8, enc_width=32, dec_channels=16,
                          dec_blocks=1, mlp_hidden=32, tau=0.2)


def box_sdf(points, half):
    q = np.abs(points) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(-1), 0.0)


def test_sphere_grid_within_half_a_voxel_of_the_closed_form():
    radius, centre = 0.3, np.array([1.0, -2.0, 0.5])  # metres, off the origin
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    mesh.apply_translation(centre)
    tau = 0.2
    s = sp.mesh_to_sdf_grid(mesh.vertices, mesh.faces, resolution=24, padding=1.2, tau=tau)
    assert s.sdf.shape == (24, 24, 24) and s.sdf.dtype == np.float32
    np.testing.assert_allclose(s.normalisation.centre, centre, atol=1e-3)
    assert s.normalisation.scale == pytest.approx(2 * radius, rel=1e-3)
    points = sp.normalised_grid(24, 1.2).points()
    analytic = np.clip(np.linalg.norm(points, axis=-1) - 0.5, -tau, tau)  # radius 0.5 normalised
    half_voxel = 1.2 / 24 / 2
    assert np.abs(s.sdf - analytic).max() <= half_voxel
    assert s.sdf.min() >= -tau and s.sdf.max() <= tau and (s.sdf <= -tau + 1e-6).any()


def test_box_grid_matches_closed_form_and_keeps_the_real_dims():
    extents = np.array([0.8, 0.4, 0.2])
    mesh = trimesh.creation.box(extents=extents)
    s = sp.mesh_to_sdf_grid(mesh.vertices, mesh.faces, resolution=16, padding=1.25, tau=0.3)
    np.testing.assert_allclose(s.box_dims, extents)
    points = sp.normalised_grid(16, 1.25).points()
    analytic = np.clip(box_sdf(points, extents / 0.8 / 2), -0.3, 0.3)
    np.testing.assert_allclose(s.sdf, analytic, atol=1e-6)


def test_open_topped_box_is_inside_in_its_cavity():
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    open_top = trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.5], process=False)
    assert not open_top.is_watertight
    s = sp.mesh_to_sdf_grid(open_top.vertices, open_top.faces, resolution=16, padding=1.25, tau=0.2)
    points = sp.normalised_grid(16, 1.25).points()
    cavity = np.all(np.abs(points) < 0.4, axis=-1)
    outside = np.any(np.abs(points) > 0.55, axis=-1)
    assert (s.sdf[cavity] < 0).all() and (s.sdf[outside] > 0).all()


@pytest.mark.parametrize("vertices, faces, error", [
    (np.zeros((0, 3)), np.zeros((0, 3), int), EmptyMeshError),
    ([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], DegenerateMeshError),
])
def test_empty_and_degenerate_meshes_raise_mesh_errors(vertices, faces, error):
    with pytest.raises(error):
        sp.mesh_to_sdf_grid(vertices, faces, 8)
    assert issubclass(error, MeshError)


def test_grid_to_mesh_is_metric_in_the_box_frame():
    radius = 0.25
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    s = sp.mesh_to_sdf_grid(mesh.vertices, mesh.faces, resolution=32, padding=1.2, tau=0.2)
    v, f = sp.grid_to_mesh(s.sdf, s.box_dims, padding=1.2)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), radius, atol=0.2 * 1.2 * 0.5 / 32)
    with pytest.raises(NoSurfaceError):
        sp.grid_to_mesh(np.full((8, 8, 8), 0.1), [1, 1, 1])


def test_iou_and_codebook_statistics():
    a = np.ones((4, 4, 4))
    a[:2] = -1
    b = np.ones((4, 4, 4))
    b[1:3] = -1
    assert sp.occupancy_iou(a, b) == pytest.approx(1 / 3)
    assert sp.occupancy_iou(a, a) == 1.0
    assert np.isnan(sp.occupancy_iou(np.ones(8), np.ones(8)))
    st = sp.codebook_stats(np.arange(8).repeat(3), n_codes=16)
    assert st["codes_used"] == 8 and st["usage"] == 0.5 and st["perplexity"] == pytest.approx(8.0)
    assert sp.codebook_stats(np.zeros(10, int), 4)["perplexity"] == pytest.approx(1.0)


def test_reconstruction_metrics_of_the_ground_truth_grid():
    mesh = trimesh.creation.box(extents=(0.6, 0.3, 0.4))
    mesh.apply_translation([0.1, 0.2, 0.3])
    s = sp.mesh_to_sdf_grid(mesh.vertices, mesh.faces, resolution=16, padding=1.2, tau=0.2)
    m = sp.reconstruction_metrics(s.sdf, s.sdf, mesh.vertices, mesh.faces, s.normalisation, 1.2, 2000,
                                  np.random.default_rng(0))
    assert m["iou"] == 1.0 and m["chamfer_cm"] < 1.0 and m["error"] == ""
    empty = sp.reconstruction_metrics(np.full_like(s.sdf, 0.2), s.sdf, mesh.vertices, mesh.faces,
                                      s.normalisation, 1.2, 100, np.random.default_rng(0))
    assert empty["iou"] == 0.0 and np.isnan(empty["chamfer_cm"]) and "no surface" in empty["error"]


def primitive_grids(n: int, seed: int) -> np.ndarray:
    """Analytic SDFs of random boxes and spheres on the 16^3 normalised grid, tau 0.2."""
    rng = np.random.default_rng(seed)
    pts = sp.normalised_grid(16, 1.1).points()
    out = []
    for i in range(n):
        c = rng.uniform(-0.1, 0.1, 3)
        if i % 2:
            d = np.linalg.norm(pts - c, axis=-1) - rng.uniform(0.2, 0.4)
        else:
            d = box_sdf(pts - c, rng.uniform(0.1, 0.4, 3))
        out.append(np.clip(d, -0.2, 0.2))
    return np.stack(out).astype(np.float32)


def test_tiny_training_lowers_the_loss_and_resumes_exactly():
    torch.set_num_threads(1)
    train, val = primitive_grids(12, 0), primitive_grids(4, 1)
    params = train_pvqvae.Params(steps=60, batch_size=4, points_per_shape=512, lr=3e-3, warmup=5, sign_weight=0.0,
                                 restart_every=20, eval_every=30, log_every=10, seed=3)
    cfg = train_pvqvae.train_config(params, TINY_MODEL)
    saved = []
    ck, hist = sp.train_pvqvae(train, val, cfg, device="cpu", log=lambda m: None,
                               save=lambda st: saved.append(copy.deepcopy(st)), save_every=30)
    assert hist["recon"][-1] < 0.5 * hist["recon"][0]
    assert ck["best_step"] in (30, 60) and ck["best_val"] == hist["val_iou"].max()
    assert len(hist["eval_step"]) == 2 and len(saved) == 1 and saved[0]["step"] == 30
    model = sp.load_model(ck)
    codes = sp.encode_sdf(model, val)
    assert codes.shape == (4, 8, 8, 8) and codes.dtype == np.int16
    assert codes.min() >= 0 and codes.max() < 16
    rec = sp.codes_to_sdf(model, codes)
    assert rec.shape == val.shape and rec.dtype == np.float32 and np.abs(rec).max() <= 0.2 + 1e-6
    assert sp.codes_to_sdf(model, codes[:1], resolution=24).shape == (1, 24, 24, 24)
    with pytest.raises(ValueError, match="outside"):
        sp.codes_to_sdf(model, codes + 16)
    # Resuming from the step-30 state ends where the uninterrupted run ended.
    ck2, hist2 = sp.train_pvqvae(train, val, cfg, device="cpu", log=lambda m: None, resume=saved[0])
    for k, v in ck["state"].items():
        torch.testing.assert_close(ck2["state"][k], v, rtol=0, atol=0)
    np.testing.assert_array_equal(hist2["loss"], hist["loss"])


def test_clip_to_box_keeps_what_is_inside_the_box_and_removes_the_rest():
    from hoi_pipeline.shape_prior import sdf_prior

    R, padding, tau = 32, 1.2, 0.1
    dims = np.array([0.6, 0.2, 0.4])  # a thin box: most of the 0.72 m cube lies outside it
    full = np.full((R, R, R), -tau, np.float32)  # a grid that is matter everywhere
    clipped = sdf_prior.clip_to_box(full, dims, padding, tau)
    v, _ = sdf_prior.grid_to_mesh(clipped, dims, padding)
    voxel = 0.6 * padding / R
    np.testing.assert_allclose(v.max(0), dims / 2, atol=voxel / 2 + 1e-6)  # the mesh is the box
    np.testing.assert_allclose(v.min(0), -dims / 2, atol=voxel / 2 + 1e-6)
    # a shape well inside its box is untouched near its surface
    pts = sdf_prior.box_grid(dims, R, padding).points() / dims.max()
    ball = (np.linalg.norm(pts, axis=-1) - 0.12).astype(np.float32)
    out = sdf_prior.clip_to_box(ball, dims, padding, tau)
    near = np.abs(ball) < 0.03
    np.testing.assert_array_equal(out[near], ball[near])
    assert (out >= ball).all()  # an intersection only removes matter
    assert out.max() <= max(ball.max(), 0.1)  # truncated like the grid: no level above tau gains a surface


def test_consensus_ranking_puts_the_sample_most_like_the_others_first():
    from hoi_pipeline.shape_prior.sdf_prior import consensus_ranking

    R = 8
    x = np.arange(R)[:, None, None] + np.zeros((R, R, R))
    half = x - 3.5  # occupied: x < 3.5 (half the grid)
    near = x - 4.5  # a little more
    other = 3.5 - x  # the other half
    grids = np.stack([other, half, near, half + 0.0])
    ranking = consensus_ranking(grids)
    assert set(ranking[:2]) == {1, 3} and ranking[-1] == 0  # the two equal halves lead, the odd one is last
    assert list(consensus_ranking(np.stack([half, other]))) == [0, 1]  # two samples: a tie keeps the order
    assert list(consensus_ranking(half[None])) == [0]


def test_consensus_fill_weight_turns_the_choice_to_the_fuller_of_agreeing_samples():
    from hoi_pipeline.shape_prior.sdf_prior import consensus_ranking

    R = 8
    x = np.arange(R)[:, None, None] + np.zeros((R, R, R))
    grids = np.stack([x - 3.5, x - 4.5, x - 2.5])  # 4, 5 and 3 of 8 slabs occupied
    # mean IoU with the others: 4 slabs (0.8 + 0.75) / 2, 5 slabs (0.8 + 0.6) / 2, 3 slabs (0.75 + 0.6) / 2
    assert list(consensus_ranking(grids)) == [0, 1, 2]
    # log1p(5 * 64) - log1p(4 * 64) = 0.222 outweighs the IoU gap 0.075 once the weight passes 0.34
    assert list(consensus_ranking(grids, fill_weight=0.3)) == [0, 1, 2]
    assert list(consensus_ranking(grids, fill_weight=0.4))[:2] == [1, 0]
    assert consensus_ranking(grids, fill_weight=100.0)[0] == 1  # the weight alone: the fullest


def test_clip_to_box_of_a_stack_equals_clipping_each_grid():
    from hoi_pipeline.shape_prior.sdf_prior import clip_to_box

    grids = np.random.default_rng(0).normal(0, 0.05, (3, 8, 8, 8)).astype(np.float32)
    dims = np.array([0.6, 0.3, 0.2])
    stacked = clip_to_box(grids, dims, 1.1, 0.1)
    assert stacked.shape == grids.shape
    for g, c in zip(grids, stacked):
        np.testing.assert_array_equal(c, clip_to_box(g, dims, 1.1, 0.1))
    assert not np.array_equal(stacked, grids)  # the box removed something


def test_empty_code_is_the_code_of_a_grid_without_matter():
    model = sp.build_model(TINY_MODEL).eval()
    R, tau = model.cfg.resolution, model.cfg.tau
    code = sp.empty_code(model)
    assert isinstance(code, int) and 0 <= code < TINY_MODEL.n_codes
    assert (sp.encode_sdf(model, np.full((2, R, R, R), tau, np.float32)) == code).all()
