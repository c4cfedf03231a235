"""human/fitting.py (alignment, weak <-> full perspective, crops, Anny frames) and
human/regressor_training.py (crop sets, batches, the training loop)."""

import dataclasses

import numpy as np
import pytest
import torch

from hoi_pipeline.human import fitting as F
from hoi_pipeline.human import regressor_training as RT
from hoi_pipeline.geometry.camera import behave_k1_intrinsics, intrinsics_matrix, look_at, project_points
from hoi_pipeline.geometry.rotation import axis_angle_to_matrix, geodesic_angle
from stages import train_human
from tests.interrupt import kill_at

K320 = behave_k1_intrinsics(320, 240)


@pytest.fixture(scope="module")
def body():
    from hoi_pipeline.human.anny_body import get_body

    return get_body()


# --- heading from the human box ---------------------------------------------------------------

def _rz(theta):
    theta = np.asarray(theta, np.float64)
    return axis_angle_to_matrix(np.stack([np.zeros_like(theta), np.zeros_like(theta), theta], -1))


def _box_and_body(n=5, seed=0):
    """Random human boxes (box -> camera) and root rotations turned about each box's up axis by a
    known angle, with a lean about its x axis (which does not change the heading)."""
    rng = np.random.default_rng(seed)
    box_R = axis_angle_to_matrix(rng.normal(0, 0.4, (n, 3)))
    theta = rng.uniform(-3.0, 3.0, n)
    lean = axis_angle_to_matrix(np.stack([rng.uniform(-0.5, 0.5, n), np.zeros(n), np.zeros(n)], 1))
    root_R = box_R @ _rz(theta) @ lean
    return box_R, root_R, theta


def test_heading_difference_is_the_turn_about_the_box_up_axis():
    box_R, root_R, theta = _box_and_body()
    np.testing.assert_allclose(F.heading_difference(root_R, box_R), -theta, atol=1e-9)
    np.testing.assert_allclose(F.heading_difference(box_R, box_R), 0.0, atol=1e-12)


def _aligned(box_R, root_R, seed=1):
    rng = np.random.default_rng(seed)
    n = len(box_R)
    t = np.stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.3, 0.3, n), rng.uniform(2.5, 4.0, n)], 1)
    local = rng.normal(0, 0.3, (n, 50, 3))
    verts = local @ root_R.transpose(0, 2, 1) + t[:, None]
    kps = verts[:, :23]
    K = np.repeat(K320[None], n, 0)
    return {"root_R": root_R, "root_t": t, "vertices": verts, "joints": verts[:, :21], "keypoints3d": kps,
            "keypoints2d": project_points(kps, K[:, None]), "residual_px": np.arange(n, dtype=float)}, K


def test_turn_to_box_heading_turns_rigidly_about_the_vertical_to_the_weighted_mean_heading():
    box_R, root_R, theta = _box_and_body()
    out, K = _aligned(box_R, root_R)
    same, turn0 = F.turn_to_box_heading(out, box_R, 0.0, K)
    np.testing.assert_allclose(turn0, 0.0)
    for k in ("root_R", "root_t", "vertices", "keypoints2d"):
        np.testing.assert_allclose(same[k], out[k], atol=1e-9)
    half, turn = F.turn_to_box_heading(out, box_R, 0.5, K)
    np.testing.assert_allclose(turn, -0.5 * theta, atol=1e-9)
    np.testing.assert_allclose(F.heading_difference(half["root_R"], box_R), -0.5 * theta, atol=1e-9)
    # any weight: the new heading is the direction of the weighted sum of the two unit headings
    d = -theta
    _, turn = F.turn_to_box_heading(out, box_R, 0.7, K)
    np.testing.assert_allclose(0.3 * np.sin(-turn) + 0.7 * np.sin(d - turn), 0.0, atol=1e-9)
    assert np.all(np.cos(d - turn) > np.cos(turn))  # nearer the heavier heading
    full, _ = F.turn_to_box_heading(out, box_R, 1.0, K)
    np.testing.assert_allclose(F.heading_difference(full["root_R"], box_R), 0.0, atol=1e-9)
    # rigid: the body's own shape is kept, and the root moves with it
    np.testing.assert_allclose((full["vertices"] - full["root_t"][:, None]) @ full["root_R"],
                               (out["vertices"] - out["root_t"][:, None]) @ out["root_R"], atol=1e-9)
    # about the vertical: every point keeps its height along the box's up axis
    up = box_R[:, :, 2]
    np.testing.assert_allclose((full["vertices"] * up[:, None]).sum(-1), (out["vertices"] * up[:, None]).sum(-1),
                               atol=1e-9)
    np.testing.assert_allclose(full["keypoints2d"], project_points(full["keypoints3d"], K[:, None]), atol=1e-9)
    np.testing.assert_array_equal(full["residual_px"], out["residual_px"])
    with pytest.raises(ValueError, match="weights must be in"):
        F.turn_to_box_heading(out, box_R, 1.5, K)


def test_turn_to_box_heading_with_a_weight_per_body_turns_each_as_its_own_weight_would():
    box_R, root_R, _ = _box_and_body()
    out, K = _aligned(box_R, root_R)
    weights = np.array([0.0, 0.2, 0.5, 0.9, 1.0])
    each, turn = F.turn_to_box_heading(out, box_R, weights, K)
    for i, w in enumerate(weights):
        alone, turn_i = F.turn_to_box_heading(out, box_R, float(w), K)
        np.testing.assert_allclose(turn[i], turn_i[i], atol=1e-12)
        np.testing.assert_allclose(each["vertices"][i], alone["vertices"][i], atol=1e-12)
    with pytest.raises(ValueError, match="weights must be in"):
        F.turn_to_box_heading(out, box_R, np.array([0.5, 0.5, -0.1, 0.5, 0.5]), K)


def test_spread_weights_are_inverse_variance_weights_of_the_two_spreads():
    # equal sigmas: half each; sigma_box = 1 + 1 x 3 = 4 against sigma_body = 4 + 2 x 0 = 4
    np.testing.assert_allclose(F.spread_weights([3.0], [0.0], (1, 1, 4, 2)), [0.5])
    # sigma_box 2, sigma_body 4: the box weighs 16 / (16 + 4)
    np.testing.assert_allclose(F.spread_weights([1.0], [0.0], (1, 1, 4, 2)), [0.8])
    w = F.spread_weights([0.0, 10.0, 90.0, 10.0], [10.0, 10.0, 10.0, 90.0], (1, 1, 4, 2))
    assert w[0] > w[1] > w[2] and w[3] > w[1]  # the box counts less as its spread grows, more as the body's does
    assert ((w > 0) & (w < 1)).all()
    with pytest.raises(ValueError, match="need a > 0 and b >= 0"):
        F.spread_weights([1.0], [1.0], (0, 1, 4, 2))


# --- alignment --------------------------------------------------------------------------------

def test_alignment_recovers_a_known_rigid_transform():
    """Synthetic projections of known R, t (body-sized point clouds at 2-4.5 m in a BEHAVE-like
    camera); starting 10 degrees and 5-20 cm off, Adam recovers them to 1 mm and 0.1 degree."""
    rng = np.random.default_rng(0)
    B = 6
    points = rng.normal(0.0, 1.0, (B, 300, 3)) * [0.25, 0.5, 0.12]
    R = axis_angle_to_matrix(rng.normal(0.0, 1.5, (B, 3)))
    t = np.stack([rng.uniform(-0.6, 0.6, B), rng.uniform(-0.4, 0.4, B), rng.uniform(2.0, 4.5, B)], 1)
    K = np.broadcast_to(K320, (B, 3, 3))
    targets = project_points(points @ R.transpose(0, 2, 1) + t[:, None], K[:, None])
    axis = rng.normal(size=(B, 3))
    R0 = axis_angle_to_matrix(np.deg2rad(10.0) * axis / np.linalg.norm(axis, axis=1, keepdims=True)) @ R
    t0 = t + rng.normal(0.0, 1.0, (B, 3)) * [0.05, 0.05, 0.2]
    assert np.degrees(geodesic_angle(R0, R)).min() > 9.9

    result = F.align_rigid(points, targets, K, R0, t0, steps=300, lr=0.02)

    assert np.abs(result.t.numpy() - t).max() < 1e-3
    assert np.degrees(geodesic_angle(result.R.numpy(), R)).max() < 0.1
    assert result.residual_px.numpy().max() < 0.01


def test_alignment_is_independent_per_image():
    rng = np.random.default_rng(1)
    points = rng.normal(0.0, 0.3, (2, 50, 3))
    R = axis_angle_to_matrix(rng.normal(0.0, 1.0, (2, 3)))
    t = np.array([[0.1, 0.0, 3.0], [-0.3, 0.2, 2.5]])
    K = np.broadcast_to(K320, (2, 3, 3))
    targets = project_points(points @ R.transpose(0, 2, 1) + t[:, None], K[:, None])
    both = F.align_rigid(points, targets, K, R, t + 0.05, steps=50)
    first = F.align_rigid(points[:1], targets[:1], K[:1], R[:1], t[:1] + 0.05, steps=50)
    np.testing.assert_allclose(both.t[:1].numpy(), first.t.numpy(), atol=1e-9)


# --- weak <-> full perspective ----------------------------------------------------------------

def test_weak_to_full_matches_the_closed_form():
    """PARE / SPIN / CLIFF: tz = 2 f / (b s), tx' = tx + 2 (cx - px) / (b s), ty' likewise."""
    rng = np.random.default_rng(2)
    n = 50
    cam = np.stack([rng.uniform(0.5, 1.5, n), rng.normal(0, 0.1, n), rng.normal(0, 0.1, n)], 1)
    centre, b = rng.uniform(0, 2000, (n, 2)), rng.uniform(100, 800, n)
    f, p = rng.uniform(500, 1500, n), rng.uniform(500, 1000, (n, 2))
    K = np.stack([intrinsics_matrix(f[i], f[i], *p[i]) for i in range(n)])
    expected = np.stack([cam[:, 1] + 2 * (centre[:, 0] - p[:, 0]) / (b * cam[:, 0]),
                         cam[:, 2] + 2 * (centre[:, 1] - p[:, 1]) / (b * cam[:, 0]),
                         2 * f / (b * cam[:, 0])], 1)
    np.testing.assert_allclose(F.weak_to_full(cam, centre, b, K), expected, rtol=1e-12)
    # torch gives the same, and full_to_weak inverts it (also with fx != fy)
    np.testing.assert_allclose(F.weak_to_full(torch.tensor(cam), torch.tensor(centre), torch.tensor(b),
                                              torch.tensor(K)).numpy(), expected, rtol=1e-12)
    K[:, 1, 1] *= 1.01
    np.testing.assert_allclose(F.full_to_weak(F.weak_to_full(cam, centre, b, K), centre, b, K), cam, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("make_crop", [F.perspective_crop, F.plain_crop])
def test_weak_camera_places_the_root_where_the_crop_sees_it(make_crop):
    """The closed-form translation projects (real K) the root where the weak camera puts it in
    the crop; and for a body far away (weak perspective exact in the limit) every point does."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        T = np.array([rng.uniform(-1, 1), rng.uniform(-0.5, 0.5), rng.uniform(2.0, 4.0)])
        box = project_points(T + rng.normal(0, 0.4, (8, 3)), K320)
        crop = make_crop(box, K320, 64, 1.2)
        cam = np.array([rng.uniform(0.7, 1.3), rng.normal(0, 0.1), rng.normal(0, 0.1)])
        root = F.crop_translation(cam, crop)
        in_crop = F.normalised_to_crop_pixels(F.weak_project(np.zeros((1, 3)), cam), crop.size)
        # 1e-3 px: one s for both axes while BEHAVE's fx and fy differ by 0.006 %
        np.testing.assert_allclose(project_points(root, K320), crop.crop_to_image(in_crop)[0], atol=1e-3)
        np.testing.assert_allclose(F.crop_weak_camera(root, crop), cam, atol=1e-10)
    # a 1 cm object at 100 m: weak and full perspective agree to a thousandth of a pixel
    crop = F.perspective_crop(project_points(np.array([[3.0, 1.0, 100.0], [3.01, 1.01, 100.0]]), K320), K320, 64)
    cam = np.array([crop.K[0, 0] * 2 / 64 / 100.0, 0.0, 0.0])
    small = rng.normal(0, 0.003, (20, 3))
    root = F.crop_translation(cam, crop)
    full = project_points(small @ crop.R.T + root, K320)
    weak = crop.crop_to_image(F.normalised_to_crop_pixels(F.weak_project(small, cam), 64))
    np.testing.assert_allclose(weak, full, atol=1e-3)


# --- crops ------------------------------------------------------------------------------------

def test_perspective_crop_is_centred_on_its_points_and_covers_them():
    rng = np.random.default_rng(4)
    pts = np.array([[250.0, 30.0], [310.0, 30.0], [310.0, 150.0], [250.0, 150.0]])  # off-centre, wide angle
    crop = F.perspective_crop(pts, K320, 96, margin=1.25)
    uv = crop.image_to_crop(pts)
    lo, hi = uv.min(0), uv.max(0)
    np.testing.assert_allclose((lo + hi) / 2, crop.centre, atol=1e-6)  # centred
    assert max(hi - lo) == pytest.approx(96 / 1.25, rel=1e-6)  # margin around the larger side
    assert np.allclose(crop.R @ crop.R.T, np.eye(3)) and np.linalg.det(crop.R) == pytest.approx(1.0)
    ray = crop.R[:, 2]  # the crop's optical axis goes through the image point of its centre
    np.testing.assert_allclose(project_points(ray, K320), crop.crop_to_image(crop.centre), atol=1e-6)
    # round trip of random points
    q = rng.uniform(0, 320, (10, 2))
    np.testing.assert_allclose(crop.crop_to_image(crop.image_to_crop(q)), q, atol=1e-6)


def test_warp_crop_samples_the_image_through_the_homography():
    image = np.zeros((240, 320, 3), np.uint8)
    image[100:103, 200:203] = 255  # a 3 x 3 dot centred on pixel (201, 101)
    crop = F.perspective_crop(np.array([[170.0, 60.0], [240.0, 160.0]]), K320, 64, 1.2)
    out = F.warp_crop(image, crop)
    assert out.shape == (64, 64, 3) and out.dtype == np.uint8
    rows, cols = np.nonzero(out[..., 0] > 0)
    weights = out[rows, cols, 0].astype(float)
    found = np.array([(cols * weights).sum(), (rows * weights).sum()]) / weights.sum()
    np.testing.assert_allclose(found, crop.image_to_crop(np.array([201.0, 101.0])), atol=0.3)


def test_mask_points_is_the_pixel_extent():
    mask = np.zeros((10, 12), bool)
    mask[2:5, 3:9] = True
    np.testing.assert_allclose(F.mask_points(mask), [[2.5, 1.5], [8.5, 1.5], [8.5, 4.5], [2.5, 4.5]])
    with pytest.raises(ValueError, match="empty"):
        F.mask_points(np.zeros((4, 4), bool))


# --- Anny frames -------------------------------------------------------------------------------

def test_anny_identity_pose_seen_by_an_opencv_camera(body):
    """Z-up Anny to OpenCV: a camera at -Y looking along +Y (ANNY_TO_OPENCV) sees an identity-
    rooted body from the front, head up in the image, its left side on the image's right."""
    from hoi_pipeline.human.anny_body import ANNY_TO_OPENCV, MAIN_BONES, world_to_camera

    p = body.identity_params()
    out = body(p)
    eye = np.array([0.0, -3.0, 0.0])
    R_cw = ANNY_TO_OPENCV
    t_cw = -R_cw @ eye
    R_look, t_look = look_at(eye, np.zeros(3))
    np.testing.assert_allclose(R_look, R_cw, atol=1e-12)
    np.testing.assert_allclose(t_look, t_cw, atol=1e-12)
    joints = world_to_camera(out.joints[0].double().numpy(), R_cw, t_cw)
    kp = world_to_camera(out.keypoints[0].double().numpy(), R_cw, t_cw)
    j = {name: joints[i] for i, name in enumerate(MAIN_BONES)}
    names = list(body.keypoint_names)
    nose = kp[names.index("nose")]
    assert j["head"][1] < j["spine05"][1] < j["foot.L"][1]  # y down: head above pelvis above ankle
    assert j["upperarm01.L"][0] > j["upperarm01.R"][0]  # the body's left appears on image right
    assert nose[2] < j["spine05"][2] - 0.05  # faces the camera: the nose is nearer than the pelvis
    np.testing.assert_allclose(j["spine05"], [0.0, 0.0, 3.0], atol=1e-6)
    uv = project_points(np.stack([nose, j["foot.L"]]), K320)
    assert uv[0, 1] < K320[1, 2] < uv[1, 1]  # nose above, ankle below the principal point


def test_camera_frame_root_poses_the_body_in_the_camera():
    """Posing with camera_frame_root equals posing in the world then world_to_camera.

    In float64, so that the check is of the frame algebra and not of float32 rounding (which
    depends on the CPU's kernels: 8e-5 m on one host). Vertices and joints agree to 1e-15 m;
    anny's keypoint regression weights sum to 1 only to float32 precision, so its keypoints follow
    a rigid motion to ~1e-6 m, not exactly."""
    from hoi_pipeline.human.anny_body import AnnyBody, world_to_camera

    body = AnnyBody(dtype=torch.float64)

    rng = np.random.default_rng(5)
    R_w = axis_angle_to_matrix(np.array([0.0, 0.0, 2.0]))
    t_w = np.array([0.3, -0.2, 0.95])
    bones = axis_angle_to_matrix(rng.normal(0, 0.3, (1, 21, 3)))
    ph = rng.uniform(0, 1, (1, 6))
    R_cw, t_cw = look_at(np.array([2.0, -2.5, 1.4]), np.array([0.0, 0.0, 0.9]))
    world = F.pose_in_frame(body, R_w[None], t_w[None], bones, ph)
    R_c, t_c = F.camera_frame_root(R_w, t_w, R_cw, t_cw)
    cam = F.pose_in_frame(body, R_c[None], t_c[None], bones, ph)
    for a, b, atol in ((world.vertices, cam.vertices, 1e-10), (world.joints, cam.joints, 1e-10),
                       (world.keypoints, cam.keypoints, 1e-5)):
        assert a.dtype == torch.float64
        np.testing.assert_allclose(world_to_camera(a[0].numpy(), R_cw, t_cw), b[0].numpy(), rtol=0, atol=atol)


def test_perfect_predictions_align_close_to_the_truth(body):
    """Targets made from a GT body (crop_targets) fed back as predictions: the closed form is off by
    the body's depth relief, the alignment brings it back to a few cm and degrees, with a small
    residual (the weak- vs full-perspective mismatch)."""
    rng = np.random.default_rng(6)
    R_c = axis_angle_to_matrix(np.array([-np.pi / 2, 0.0, 0.0])) @ axis_angle_to_matrix(np.array([0.0, 0.0, 0.7]))
    T = np.array([0.4, 0.3, 3.2])
    bones = axis_angle_to_matrix(rng.normal(0, 0.15, (21, 3)))
    ph = np.full(6, 0.5)
    out = F.pose_in_frame(body, R_c[None], T[None], bones[None], ph[None])
    V, J, KP = (x[0].double().numpy() for x in (out.vertices, out.joints, out.keypoints))
    crop = F.perspective_crop(project_points(V, K320), K320, 64, 1.2)
    root_v, cam = F.crop_targets(crop, R_c, T, F.target_points(J, KP, V, 20))
    pred = {"root_R": root_v[None], "bones_R": bones[None], "phenotypes": ph[None], "cam": cam[None]}
    res = F.align_predictions(body, pred, [crop], F.AlignConfig(steps=150))
    init_error = np.linalg.norm(res["init_t"][0] - T)
    error = np.linalg.norm(res["root_t"][0] - T)
    assert error < 0.05 and error < init_error
    assert np.degrees(geodesic_angle(res["root_R"][0], R_c)) < 4.0
    assert res["residual_px"][0] < 1.5
    np.testing.assert_allclose(res["keypoints2d"][0], project_points(res["keypoints3d"][0], K320), atol=1e-9)


# --- training ---------------------------------------------------------------------------------

def _toy_crop_set(n: int, size: int, rng) -> RT.CropSet:
    """Random-noise pre-crops with random camera-frame bodies: enough to see a loss go down."""
    P = int(size * 1.25)
    crops, root_R, root_t = [], [], []
    for _ in range(n):
        T = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(2.5, 3.5)])
        crops.append(F.perspective_crop(project_points(T + rng.normal(0, 0.4, (8, 3)), K320), K320, P, 1.5))
        root_R.append(axis_angle_to_matrix(np.array([-np.pi / 2, 0, 0])) @ axis_angle_to_matrix(np.array([0, 0, rng.uniform(0, 6.3)])))
        root_t.append(T)
    root_R, root_t = np.stack(root_R), np.stack(root_t)
    points = (root_t[:, None] + rng.normal(0, 0.3, (n, 21 + 23 + 686, 3))).astype(np.float32)  # vertex stride 20
    return RT.CropSet(images=rng.integers(0, 255, (n, P, P, 3), dtype=np.uint8), crops=crops,
                     half_extent=np.array([P / (2 * c.K[0, 0]) / 1.25 for c in crops]), root_R=root_R, root_t=root_t,
                     bone_R=axis_angle_to_matrix(rng.normal(0, 0.3, (n, 21, 3))), phenotypes=rng.uniform(0, 1, (n, 6)),
                     joints=points[:, :21].astype(np.float64), points=points)


def _train_config(**kw) -> RT.TrainConfig:
    """train_human's training config (its Params' defaults) with ``kw`` replaced."""
    return dataclasses.replace(train_human.train_config(train_human.Params()), **kw)


@pytest.mark.slow  # a longer training run (make test-fast leaves it out)
def test_a_tiny_training_run_lowers_the_loss(body):
    from hoi_pipeline.human.regressor import HumanRegressor

    torch.manual_seed(0)
    data = _toy_crop_set(8, 32, np.random.default_rng(7))
    model = HumanRegressor(input_size=32, width=8, hidden=64)
    m = RT.mean_targets(data)
    model.set_output_bias(m["root_6d"], m["bones_6d"], m["phenotypes"], m["cam"])
    cfg = _train_config(steps=60, batch_size=8, lr=3e-3, body_batch=2, eval_every=30, log_every=1000,
                        jitter_scale=0.0, jitter_shift=0.0, colour=0.0, flip=False)  # noise images: memorise
    result = RT.train_regressor(model, data, data, cfg, torch.Generator().manual_seed(0), body=body, log=lambda s: None)
    loss = np.array(result.history["loss"])
    assert loss[-10:].mean() < 0.5 * loss[:5].mean()
    assert result.best_step in (30, 60) and np.isfinite(result.best_val)
    assert len(result.history["val"]) == 2


def test_training_is_seeded():
    from hoi_pipeline.human.regressor import HumanRegressor

    data = _toy_crop_set(6, 32, np.random.default_rng(8))
    cfg = _train_config(steps=3, batch_size=4, body_batch=0, log_every=1000)
    losses = []
    for _ in range(2):
        torch.manual_seed(0)
        model = HumanRegressor(input_size=32, width=8, hidden=32)
        r = RT.train_regressor(model, data, None, cfg, torch.Generator().manual_seed(3), log=lambda s: None)
        losses.append(r.history["loss"])
    assert losses[0] == losses[1]


def test_a_killed_training_run_resumes_to_the_same_bytes(tmp_path):
    """The state saved every eval_every steps (model, optimiser, generator, best, history)
    lets a run killed at step 4's validation restart after step 2 and end as one run straight through."""
    from hoi_pipeline.human.regressor import HumanRegressor

    data = _toy_crop_set(6, 32, np.random.default_rng(8))
    cfg = _train_config(steps=6, batch_size=4, body_batch=0, log_every=1000, eval_every=2)

    def run(log, generator_seed=3, state_path=None):
        torch.manual_seed(0)
        model = HumanRegressor(input_size=32, width=8, hidden=32)
        return RT.train_regressor(model, data, data, cfg, torch.Generator().manual_seed(generator_seed), log=log,
                                 state_path=state_path)

    straight = run(lambda s: None)
    path = tmp_path / "train_state.pt"
    kill_at(lambda log: run(log, state_path=path), "val @ 4", path)
    logged = []
    resumed = run(logged.append, generator_seed=99, state_path=path)  # the generator comes from the state
    assert logged[0].startswith("resuming after step 2 of 6")
    assert resumed.history == straight.history
    assert (resumed.best_step, resumed.best_val) == (straight.best_step, straight.best_val)
    for k, v in straight.best_state.items():
        assert torch.equal(resumed.best_state[k], v), k


def test_jittered_targets_follow_the_crop():
    """A jittered crop's targets are those of the same body seen in that crop: the weak camera
    puts the root's image point where the crop sees it (to the weak fit's accuracy)."""
    rng = np.random.default_rng(9)
    data = _toy_crop_set(4, 32, rng)
    data.points[:] = data.root_t[:, None].astype(np.float32) + rng.normal(0, 0.002, data.points.shape)  # a tiny body
    cfg = _train_config(jitter_scale=0.2, jitter_shift=0.2)
    _, tgt = RT.sample_batch(data, np.arange(4), 32, True, cfg, torch.Generator().manual_seed(0))
    for b in range(4):
        R = tgt["crop_R"][b]
        np.testing.assert_allclose(R.T @ data.root_R[b], tgt["root_R"][b], atol=1e-12)
        root = R.T @ data.root_t[b]  # the root in the jittered crop's frame, off its axis
        assert np.linalg.norm(root[:2]) > 1e-3
        np.testing.assert_allclose(tgt["cam"][b, 1:], root[:2], atol=2e-3)  # (tx, ty) = its offset


def test_mirrored_samples_are_the_mirror_image_of_the_body(body):
    """A flipped sample's targets, posed through Anny and gathered by point_index, give the GT
    target points mirrored (Anny is left-right symmetric; this checks the L/R swap, M D M on the
    bones, M R M on the root and the vertex map), and the flipped crop is the crop mirrored."""
    rng = np.random.default_rng(11)
    n = 2
    R_c = np.stack([axis_angle_to_matrix(np.array([-np.pi / 2, 0.0, 0.0])) @
                    axis_angle_to_matrix(np.array([0.0, 0.0, a])) for a in (0.5, 2.5)])
    T = np.array([[0.3, 0.2, 3.0], [-0.4, 0.1, 2.5]])
    bones = axis_angle_to_matrix(rng.normal(0, 0.3, (n, 21, 3)))
    ph = rng.uniform(0.2, 0.8, (n, 6))
    out = F.pose_in_frame(body, R_c, T, bones, ph)
    V, J, KP = (x.double().numpy() for x in (out.vertices, out.joints, out.keypoints))
    crops = [F.perspective_crop(project_points(V[i], K320), K320, 40, 1.5) for i in range(n)]
    data = RT.CropSet(images=rng.integers(0, 255, (n, 40, 40, 3), dtype=np.uint8), crops=crops,
                     half_extent=np.array([40 / (2 * c.K[0, 0]) / 1.25 for c in crops]), root_R=R_c, root_t=T,
                     bone_R=bones, phenotypes=ph, joints=J, points=F.target_points(J, KP, V, 20).astype(np.float32))
    mirror = F.mirror_maps(body)
    assert sorted(mirror.bones) == list(range(21)) and (mirror.bones[mirror.bones] == np.arange(21)).all()
    cfg = _train_config(jitter_scale=0.0, jitter_shift=0.0)
    plain, tgt0 = RT.sample_batch(data, np.arange(n), 32, True, cfg, torch.Generator().manual_seed(0), None)
    for seed in range(20):  # find a draw that flips the first sample and not the second
        crops_u8, tgt = RT.sample_batch(data, np.arange(n), 32, True, cfg, torch.Generator().manual_seed(seed), mirror)
        if tgt["flipped"].tolist() == [True, False]:
            break
    np.testing.assert_array_equal(crops_u8[0], plain[0][:, ::-1])
    np.testing.assert_array_equal(crops_u8[1], plain[1])
    posed = F.pose_in_frame(body, tgt["root_R"], np.zeros((n, 3)), tgt["bones_R"], tgt["phenotypes"])
    every = np.concatenate([x.double().numpy() for x in (posed.joints, posed.keypoints, posed.vertices)], 1)
    gathered = np.take_along_axis(every, tgt["point_index"][..., None], 1)
    assert np.abs(gathered - tgt["points"]).max() < 3e-3
    np.testing.assert_allclose(tgt["points"][0, :, 0], -tgt0["points"][0, :, 0], atol=1e-6)
    np.testing.assert_allclose(tgt["cam"][0], tgt0["cam"][0] * [1, -1, 1], atol=1e-12)


def test_flip_test_is_mirror_equivariant_and_returns_rotations():
    """Averaging a crop's regression with its mirror's (mirrored back) makes the regressor exactly
    mirror-equivariant: the flipped crop gives the mirrored output. A wrong un-mirroring (a
    missing bone swap, tx not negated) breaks it for a random network."""
    from hoi_pipeline.human.regressor import HumanRegressor

    torch.manual_seed(0)
    model = HumanRegressor(input_size=32, width=8, hidden=32).eval()
    crops = np.random.default_rng(0).integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    a = F.regress(model, crops, flip_test=True)
    b = F.regress(model, crops[:, :, ::-1].copy(), flip_test=True)
    swap = F.mirror_maps().bones
    M = F.MIRROR
    np.testing.assert_allclose(b["root_R"], M @ a["root_R"] @ M, atol=1e-5)
    np.testing.assert_allclose(b["bones_R"], M @ a["bones_R"][:, swap] @ M, atol=1e-5)
    np.testing.assert_allclose(b["cam"], a["cam"] * [1, -1, 1], atol=1e-6)
    np.testing.assert_allclose(b["phenotypes"], a["phenotypes"], atol=1e-6)
    for R in (a["root_R"], a["bones_R"]):
        np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    plain = F.regress(model, crops)
    assert set(plain) == set(a) - {"flip_spread_deg"} and not np.allclose(plain["root_R"], a["root_R"])
    # the spread: the angle between the facings regressed from a crop and from its mirror, mirrored
    # back; a mirror pair of crops gives the same spread, and it is > 0 for a random network
    np.testing.assert_allclose(b["flip_spread_deg"], a["flip_spread_deg"], atol=1e-3)
    assert (a["flip_spread_deg"] > 0).all() and (a["flip_spread_deg"] <= 180).all()
    x = torch.as_tensor(crops).permute(0, 3, 1, 2).float() / 255.0
    with torch.no_grad():
        direct, mirrored = model(x)["root_R"].double().numpy(), model(x.flip(-1))["root_R"].double().numpy()
    f1, f2 = direct @ F.ANNY_FORWARD, (M @ mirrored @ M) @ F.ANNY_FORWARD
    np.testing.assert_allclose(a["flip_spread_deg"], np.degrees(np.arccos(np.clip((f1 * f2).sum(-1), -1, 1))),
                               atol=1e-6)
