"""hoi_pipeline.detection.boxes3d: input, targets, decoding, symmetry, losses, flips, metrics, training."""

import dataclasses

import cv2
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from hoi_pipeline.detection import boxes3d as D
from hoi_pipeline.detection import detector_training as T
from hoi_pipeline.data.categories import CATEGORY_NAMES, category_id
from hoi_pipeline.engine.errors import MissingInputError
from hoi_pipeline.geometry.boxes import box_corners, rotation_error_deg, virtual_from_metric_depth
from hoi_pipeline.geometry.camera import behave_k1_intrinsics, pixel_rays, project_points
from hoi_pipeline.detection.network import Detector
from tests.interrupt import kill_at
from stages import train_detector

W, H = 64, 48
UPRIGHT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # box z up in an OpenCV camera


def rot_z(deg):
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def toy_set(n: int, seed: int, size=(W, H)) -> T.DetectionSet:
    """Frames of a person-sized and an object-sized upright box in front of a BEHAVE-like camera,
    drawn as filled rectangles (blue person, red object) on grey: signal a tiny net can learn."""
    rng = np.random.default_rng(seed)
    K = behave_k1_intrinsics(*size)
    boxes = {k: [] for k in ("human_center", "human_dims", "human_R", "object_center", "object_dims", "object_R")}
    images = np.full((n, size[1], size[0], 3), 120, np.uint8)
    category = rng.integers(0, 20, n)
    for i in range(n):
        z = rng.uniform(2.0, 4.0)
        hc = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.1), z])
        oc = hc + np.array([rng.uniform(-0.6, 0.6), rng.uniform(0.1, 0.5), rng.uniform(-0.4, 0.4)])
        for who, c, d, colour in (("human", hc, np.array([0.5, 0.35, 1.7]) * rng.uniform(0.9, 1.1), (40, 60, 220)),
                                  ("object", oc, np.array([0.5, 0.4, 0.45]) * rng.uniform(0.7, 1.3, 3), (220, 50, 40))):
            R = UPRIGHT @ rot_z(rng.uniform(-60, 60))
            boxes[f"{who}_center"].append(c)
            boxes[f"{who}_dims"].append(d)
            boxes[f"{who}_R"].append(R)
            uv = project_points(box_corners(c, d, R), K)
            lo, hi = np.floor(uv.min(0)).astype(int), np.ceil(uv.max(0)).astype(int)
            cv2.rectangle(images[i], tuple(int(v) for v in lo), tuple(int(v) for v in hi), colour, -1)
    return T.DetectionSet(images, np.repeat(K[None], n, 0), {k: np.asarray(v) for k, v in boxes.items()}, category)


def toy_model(data: T.DetectionSet, **kw) -> Detector:
    f = data.K_net[:, 1, 1]
    priors = D.fit_priors(data.boxes["human_dims"], data.boxes["object_dims"], data.category,
                          virtual_from_metric_depth(data.boxes["human_center"][:, 2], f),
                          virtual_from_metric_depth(data.boxes["object_center"][:, 2], f))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        return Detector(input_size=(W, H), stem=8, widths=(8, 16, 16, 32), head_width=16, **priors, **kw)


def perfect_output(model, batch) -> dict:
    """Detector output maps that decode exactly to the GT boxes at every cell (each cell's
    offset points at the true centre), with the heatmap peaks and category logits at the GT."""
    x = D.network_input(batch["images"], batch["K_net"])
    with torch.no_grad():
        out = {k: v.clone() for k, v in model(x).items()}
    b = x.shape[0]
    gw, gh = model.grid_size
    cat = batch["category"]
    ys, xs = torch.meshgrid(torch.arange(gh), torch.arange(gw), indexing="ij")
    for who in D.WHO:
        t = D.box_targets(batch[f"{who}_centre"], batch[f"{who}_dims"], batch[f"{who}_R"], batch["K_net"],
                          model.grid_size, model.out_stride)
        md = model.human_mean_dims.expand(b, 3) if who == "human" else model.object_mean_dims[cat]
        raw = D.encode_regression(t, md, model.log_depth_mean)
        c = t["cell"].float() + t["offset"]  # centre in continuous cells
        out[who][:, 0] = c[:, 0, None, None] - xs
        out[who][:, 1] = c[:, 1, None, None] - ys
        out[who][:, 2] = raw["depth"][:, None, None]
        out[who][:, 3:9] = raw["rot6d"][:, :, None, None]
        for i in range(b):
            d0 = 9 if who == "human" else 9 + 3 * int(cat[i])
            out[who][i, d0:d0 + 3] = raw["dims"][i][:, None, None]
            ix, iy = t["cell"][i]
            if who == "object":
                out["category"][i] = -30.0
                out["category"][i, cat[i]] = 30.0
            out["heatmap"][i, D.WHO.index(who)] = -30.0
            out["heatmap"][i, D.WHO.index(who), iy, ix] = 30.0
    return out


@pytest.fixture(scope="module")
def data():
    return toy_set(12, seed=1)


@pytest.fixture(scope="module")
def batch(data):
    return T._batch_tensors(data, np.arange(len(data)), "cpu")


# --- input --------------------------------------------------------------------------------------

def test_network_input_ray_channels_are_pixel_rays():
    K = behave_k1_intrinsics(W, H)
    images = torch.randint(0, 256, (2, H, W, 3), dtype=torch.uint8)
    x = D.network_input(images, torch.as_tensor(np.stack([K, K * [[1, 1, 1.1], [1, 1, 0.9], [1, 1, 1]]])))
    assert x.shape == (2, 5, H, W)
    np.testing.assert_allclose(x[0, 3:].numpy(), pixel_rays(K, H, W), atol=1e-6)
    assert x[0, :3].min() >= -0.5 and x[0, :3].max() <= 0.5
    assert not torch.allclose(x[0, 3:], x[1, 3:])


def test_resize_images_keeps_virtual_depth_of_the_network_input():
    rng = np.random.default_rng(0)
    big = rng.integers(0, 256, (3, 96, 128, 3), dtype=np.uint8)
    K = behave_k1_intrinsics(128, 96)
    small, K_net = D.resize_images(big, K, (W, H))
    assert small.shape == (3, H, W, 3) and small.dtype == np.uint8
    np.testing.assert_allclose(K_net[0], behave_k1_intrinsics(W, H), rtol=1e-9, atol=1e-9)
    # the same point seen in the two images: same 3D point, the network's virtual depth is that of K_net
    centre = torch.tensor([[0.2, -0.1, 3.0]], dtype=torch.float64)
    t = D.box_targets(centre, torch.ones(1, 3, dtype=torch.float64), torch.eye(3, dtype=torch.float64)[None],
                      torch.as_tensor(K_net[:1]), (8, 6), 8)
    assert float(t["z_virtual"]) == pytest.approx(3.0 * 512 / K_net[0, 1, 1])


# --- targets and decoding ------------------------------------------------------------------------

def test_encode_decode_regression_round_trip(batch):
    model = toy_model(toy_set(4, seed=2))
    for who in D.WHO:
        t = D.box_targets(batch[f"{who}_centre"].double(), batch[f"{who}_dims"].double(), batch[f"{who}_R"].double(),
                          batch["K_net"].double(), model.grid_size, model.out_stride)
        md = torch.ones(len(t["cell"]), 3, dtype=torch.float64) * 0.7
        raw = D.encode_regression(t, md, 3.1)
        box = D.decode_regression(raw, t["cell"], batch["K_net"].double(), md, 3.1, model.out_stride)
        torch.testing.assert_close(box["centre"], t["centre"])
        torch.testing.assert_close(box["dims"], t["dims"])
        torch.testing.assert_close(box["rotation"], t["rotation"])
        torch.testing.assert_close(box["uv"], t["uv"])


def test_targets_clip_centres_outside_the_grid_and_keep_the_rest_in_the_offset():
    K = torch.as_tensor(behave_k1_intrinsics(W, H))[None]
    centre = torch.tensor([[5.0, 0.0, 2.0]], dtype=torch.float64)  # far right, outside the image
    t = D.box_targets(centre, torch.ones(1, 3, dtype=torch.float64), torch.eye(3, dtype=torch.float64)[None], K, (8, 6), 8)
    assert t["cell"][0, 0] == 7
    assert float(t["offset"][0, 0]) > 1.0
    assert float(D.cell_to_pixel(t["cell"][0, 0] + t["offset"][0, 0], 8)) == pytest.approx(float(t["uv"][0, 0]))


def test_rotation_6d_layout_round_trip():
    R = torch.as_tensor(Rotation.random(5, random_state=0).as_matrix())
    torch.testing.assert_close(D.rotation_from_6d(D.rotation_to_6d(R)), R)


# --- symmetry --------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind,count", [("none", 1), ("z2", 2), ("z4", 4), ("zinf", 4), ("full", 24)])
def test_symmetric_descriptions_are_the_same_box(kind, count):
    rots = D.symmetry_rotations(kind)
    assert len(rots) == count
    c, d, R = np.array([0.1, 0.2, 3.0]), np.array([0.3, 0.5, 0.8]), Rotation.random(random_state=1).as_matrix()
    gt = box_corners(c, d, R)
    for S in rots:
        d_alt = np.abs(S.T) @ d  # dims along the new axes
        alt = box_corners(c, d_alt, R @ S)
        np.testing.assert_allclose(alt, gt[D.corner_permutation(S)], atol=1e-12)
    assert len({tuple(D.corner_permutation(S)) for S in rots}) == count


def test_permutation_table_rows():
    table = D.symmetry_permutation_table()
    assert table.shape == (21, 24, 8)
    assert (table[D.HUMAN_SYMMETRY_ROW] == np.arange(8)).all()
    assert len({tuple(r) for r in table[category_id("chairwood")]}) == 1
    assert len({tuple(r) for r in table[category_id("boxlarge")]}) == 2
    assert len({tuple(r) for r in table[category_id("basketball")]}) == 24


# --- losses ----------------------------------------------------------------------------------------

def test_corner_losses_are_zero_at_the_ground_truth(data, batch):
    model = toy_model(data)
    _, parts = D.detection_loss(perfect_output(model, batch), batch, model)
    for name, value in parts.items():
        if not name.endswith("heatmap"):
            assert value < 1e-4, (name, value)
    assert parts["category"] < 1e-6


def test_neighbour_cells_weights_sum_to_one_and_skip_cells_outside_the_grid():
    cell = torch.tensor([[0, 0], [3, 2]])
    grid_xy = torch.tensor([[0.0, 0.0], [3.2, 2.0]])
    cells, w = D.neighbour_cells(cell, grid_xy, torch.tensor([1.0, 1.0]), (8, 6), 1)
    assert cells.shape == (2, 9, 2)
    torch.testing.assert_close(w.sum(1), torch.ones(2))
    assert int((w[0] > 0).sum()) == 4  # a corner cell has 4 neighbours inside the grid
    assert int((w[1] > 0).sum()) == 9
    assert w[1].argmax() == 4 and torch.equal(cells[1, 4], cell[1])  # the GT cell weighs most
    assert (cells >= 0).all()
    only, w0 = D.neighbour_cells(cell, grid_xy, torch.tensor([1.0, 1.0]), (8, 6), 0)
    assert torch.equal(only[:, 0], cell) and torch.equal(w0, torch.ones(2, 1))


def test_heatmap_loss_is_smallest_at_the_ground_truth_cell(data, batch):
    model = toy_model(data)
    out = perfect_output(model, batch)
    _, good = D.detection_loss(out, batch, model)
    out["heatmap"] = out["heatmap"].roll(2, dims=3)
    _, bad = D.detection_loss(out, batch, model)
    assert bad["object.heatmap"] > good["object.heatmap"] + 1.0


def test_corner_loss_grows_with_each_group_error(data, batch):
    model = toy_model(data)
    base = perfect_output(model, batch)
    for ch, name in ((2, "depth"), (0, "center"), (9 + 3 * 0, "dims")):
        out = {k: v.clone() for k, v in base.items()}
        out["human"][:, ch] += 0.2
        _, parts = D.detection_loss(out, batch, model)
        assert parts[f"human.{name}"] > 1e-3 and parts["human.joint"] > 1e-3, name
        others = {"depth", "center", "dims"} - {name}
        assert all(parts[f"human.{o}"] < 1e-4 for o in others), (name, parts)


def test_chamfer_rotation_term_ignores_a_half_turn_the_joint_term_does_not_for_asymmetric_objects():
    c = torch.tensor([[0.0, 0.2, 3.0]], dtype=torch.float64)
    d = torch.tensor([[0.5, 0.3, 0.8]], dtype=torch.float64)
    R = torch.as_tensor(UPRIGHT @ rot_z(20))[None]
    turned = R @ torch.as_tensor(rot_z(180))[None]
    gt, pred = box_corners(c, d, R), box_corners(c, d, turned)
    assert float(D.corner_chamfer(pred, gt)) < 1e-6
    assert float(D.corner_l1(pred, gt)) > 0.1
    table = torch.as_tensor(D.symmetry_permutation_table())
    chair, box = category_id("chairwood"), category_id("boxlarge")
    assert float(D.symmetric_corner_l1(pred, gt, table[[chair]])) > 0.1
    assert float(D.symmetric_corner_l1(pred, gt, table[[box]])) < 1e-9


# --- flips -------------------------------------------------------------------------------------------

def test_flip_mirrors_images_intrinsics_and_boxes_consistently(batch):
    flip = torch.tensor([True, False] * (len(batch["category"]) // 2))
    out = T.flip_batch(batch, flip)
    assert torch.equal(out["images"][0], batch["images"][0].flip(1))
    assert torch.equal(out["images"][1], batch["images"][1])
    for who in D.WHO:
        c0 = box_corners(batch[f"{who}_centre"], batch[f"{who}_dims"], batch[f"{who}_R"])
        c1 = box_corners(out[f"{who}_centre"], out[f"{who}_dims"], out[f"{who}_R"])
        uv0 = project_points(c0, batch["K_net"][:, None])
        uv1 = project_points(c1, out["K_net"][:, None])
        # corner sets project mirrored: u -> W - 1 - u, v unchanged
        for i in (0, 2):
            a = torch.stack([W - 1 - uv0[i, :, 0], uv0[i, :, 1]], -1)
            torch.testing.assert_close(torch.sort(a[:, 0])[0], torch.sort(uv1[i, :, 0])[0], atol=1e-3, rtol=0)
        torch.testing.assert_close(uv0[1], uv1[1])
        R = out[f"{who}_R"]
        torch.testing.assert_close(torch.linalg.det(R), torch.ones(len(R)), atol=1e-5, rtol=0)
        # F R F: the box's up axis is mirrored with the image (z column -> F z), still a rotation
        z0, z1 = batch[f"{who}_R"][:, :, 2], R[:, :, 2]
        torch.testing.assert_close(z1, torch.where(flip[:, None], z0 * torch.tensor([-1.0, 1.0, 1.0]), z0))


def test_zoom_moves_the_image_and_the_intrinsics_together(data, batch):
    scale = torch.tensor([1.25, 0.8] * (len(batch["category"]) // 2))
    centre = torch.tensor([[W / 2 - 3.0, H / 2 + 2.0]]).expand(len(scale), 2)
    out = T.zoom_batch(batch, scale, centre)
    for k in ("object_centre", "object_dims", "object_R", "category"):
        assert torch.equal(out[k], batch[k])  # the 3D boxes stay: only the camera changed
    torch.testing.assert_close(out["K_net"][:, 0, 0], batch["K_net"][:, 0, 0] * scale)
    def red_box(image):
        img = image.numpy().astype(int)
        ys, xs = np.nonzero((img[..., 0] > 150) & (img[..., 2] < 100))
        return np.array([xs.min(), ys.min()]), np.array([xs.max(), ys.max()])

    checked = 0
    for i in range(len(scale)):
        s, c = float(scale[i]), centre[i].numpy()
        corners = box_corners(batch["object_centre"][i].double(), batch["object_dims"][i].double(),
                              batch["object_R"][i].double())
        uv = project_points(corners, batch["K_net"][i].double()).numpy()
        uv_zoomed = project_points(corners, out["K_net"][i].double()).numpy()
        np.testing.assert_allclose(uv_zoomed, s * (uv - c) + c, atol=1e-3)  # u' = s (u - c) + c
        lo, hi = red_box(batch["images"][i])
        lo_z, hi_z = s * (lo - c) + c, s * (hi - c) + c
        if lo_z.min() < 1 or hi_z[0] > W - 2 or hi_z[1] > H - 2:
            continue  # partly outside the zoomed image
        lo2, hi2 = red_box(out["images"][i])  # the drawn rectangle moved with the same map
        np.testing.assert_allclose(lo2, lo_z, atol=1.0)
        np.testing.assert_allclose(hi2, hi_z, atol=1.0)
        checked += 1
    assert checked >= 3
    same = T.zoom_batch(batch, torch.ones(len(scale)), centre)
    assert torch.equal(same["images"], batch["images"]) and torch.allclose(same["K_net"], batch["K_net"])


# --- metrics -----------------------------------------------------------------------------------------

def test_evaluate_perfect_and_symmetric_predictions(data):
    gt = data.gt()
    gt["category"] = np.full(len(data), category_id("boxlarge"))
    pred = {k: v.copy() for k, v in gt.items()}
    summary, per_frame = D.evaluate(pred, gt)
    assert summary["object"]["iou_mean"] == pytest.approx(1.0)
    assert summary["human"]["iou_ge_050"] == 1.0
    assert summary["object"]["center_err_cm_median"] == pytest.approx(0.0, abs=1e-9)
    assert summary["category_accuracy"] == 1.0
    assert per_frame["object_iou"].shape == (len(data),)
    # a half turn about z: the same box, and no rotation error for a z2-symmetric box
    pred["object_R"] = gt["object_R"] @ rot_z(180)
    pred["human_R"] = gt["human_R"] @ rot_z(180)
    summary, _ = D.evaluate(pred, gt)
    assert summary["object"]["iou_mean"] == pytest.approx(1.0)
    assert summary["object"]["rot_err_deg_median"] == pytest.approx(0.0, abs=1e-6)
    assert summary["human"]["rot_err_deg_median"] == pytest.approx(180.0)
    assert set(summary["object"]["by_category"]) == {"boxlarge"}
    # shifted boxes: IoU drops and centre errors are in cm
    pred["object_center"] = gt["object_center"] + [0.1, 0.0, 0.0]
    summary, _ = D.evaluate(pred, gt)
    assert summary["object"]["center_err_cm_median"] == pytest.approx(10.0)
    assert summary["object"]["iou_mean"] < 0.9


def test_fit_priors_per_class_mean_and_fallback():
    dims = np.array([[1.0, 1.0, 1.0], [3.0, 1.0, 1.0], [0.5, 0.5, 0.5]])
    cats = np.array([2, 2, 5])
    p = D.fit_priors(dims, dims, cats, np.array([10.0, 20.0, 40.0]), np.array([10.0, 20.0, 40.0]))
    assert p["object_mean_dims"][2] == [2.0, 1.0, 1.0]
    assert p["object_mean_dims"][5] == [0.5, 0.5, 0.5]
    np.testing.assert_allclose(p["object_mean_dims"][0], dims.mean(0))  # absent category
    assert p["log_depth_mean"] == pytest.approx(np.log([10.0, 20.0, 40.0]).mean())
    assert len(p["object_mean_dims"]) == len(CATEGORY_NAMES)


# --- prediction and training ---------------------------------------------------------------------------

def test_predict_decodes_the_peak_cell_exactly(data, batch):
    model = toy_model(data).eval()
    out = perfect_output(model, batch)
    model.forward = lambda x: out  # a model whose maps are perfect
    res = D.predict_batch(model, D.network_input(batch["images"], batch["K_net"]), batch["K_net"])
    for who in D.WHO:
        torch.testing.assert_close(res[f"{who}_center"], batch[f"{who}_centre"], atol=1e-4, rtol=0)
        torch.testing.assert_close(res[f"{who}_dims"], batch[f"{who}_dims"], atol=1e-5, rtol=0)
        err = rotation_error_deg(res[f"{who}_R"].double(), batch[f"{who}_R"].double())
        assert float(err.max()) < 0.01
        assert (res[f"{who}_score"] > 0.99).all()
    assert torch.equal(res["category"], batch["category"])


def test_predict_shapes_including_no_images(data):
    model = toy_model(data)
    pred = D.predict(model, data.images[:5], data.K_net[:5], batch_size=2)
    assert pred["object_R"].shape == (5, 3, 3) and pred["category_scores"].shape == (5, 20)
    assert pred["category"].dtype == np.int16
    np.testing.assert_allclose(pred["category_scores"].sum(1), 1.0, rtol=1e-5)
    assert pred["object_dims_per_class"].shape == (5, 20, 3)
    # object dims: the expectation of the per-category dims under the category posterior
    np.testing.assert_allclose(pred["object_dims"], D.expected_dims(pred["object_dims_per_class"],
                                                                    pred["category_scores"]), rtol=1e-5)
    empty = D.predict(model, data.images[:0], data.K_net[:0])
    assert empty["human_center"].shape == (0, 3) and empty["category_scores"].shape == (0, 20)
    assert empty["object_dims_per_class"].shape == (0, 20, 3)


def test_expected_dims_weighs_each_categorys_dims_by_its_probability():
    per_class = np.array([[[1.0, 2.0, 3.0], [3.0, 2.0, 1.0]]])
    np.testing.assert_allclose(D.expected_dims(per_class, np.array([[0.25, 0.75]])), [[2.5, 2.0, 1.5]])
    np.testing.assert_allclose(D.expected_dims(per_class, np.array([[0.0, 1.0]])), per_class[:, 1])


def _as_prediction(data, category) -> dict:
    pred = {k: np.asarray(v, np.float64) for k, v in data.boxes.items()}
    n = len(category)
    pred["category"] = np.asarray(category)
    pred["category_scores"] = np.eye(20)[category]
    pred["human_score"] = pred["object_score"] = np.full(n, 0.9)
    # every category's dims those of the box, but the last category's twice as large
    pred["object_dims_per_class"] = np.repeat(pred["object_dims"][:, None], 20, 1) * np.r_[np.ones(19), 2.0][:, None]
    return pred


def _mirrored(pred: dict) -> dict:
    """The prediction for the mirror image that is consistent with pred (as flip_batch maps boxes)."""
    F_ = np.diag([-1.0, 1.0, 1.0])
    out = dict(pred)
    for who in D.WHO:
        out[f"{who}_center"] = pred[f"{who}_center"] * np.diag(F_)
        out[f"{who}_R"] = F_ @ pred[f"{who}_R"] @ F_
    return out


def test_mirror_average_of_a_consistent_pair_is_the_prediction_even_across_a_symmetry_turn(data):
    n = len(data)
    pred = _as_prediction(data, np.full(n, category_id("stool")))  # z4: quarter turns about z
    mirrored = _mirrored(pred)
    # the mirror pass describes the same square box a quarter turn on, with its x and y sides swapped
    mirrored["object_R"] = mirrored["object_R"] @ rot_z(90)
    mirrored["object_dims"] = mirrored["object_dims"][:, [1, 0, 2]]
    mirrored["object_dims_per_class"] = mirrored["object_dims_per_class"][:, :, [1, 0, 2]]
    out = D.average_with_mirror(pred, mirrored)
    np.testing.assert_allclose(out["object_dims_per_class"], pred["object_dims_per_class"], atol=1e-5)
    for who in D.WHO:
        np.testing.assert_allclose(out[f"{who}_center"], pred[f"{who}_center"], atol=1e-5)
        np.testing.assert_allclose(out[f"{who}_dims"], pred[f"{who}_dims"], atol=1e-5)
        np.testing.assert_allclose(out[f"{who}_R"], pred[f"{who}_R"], atol=1e-5)
    assert out["category"].dtype == np.int16 and (out["category"] == pred["category"]).all()


def test_mirror_average_reports_how_far_the_two_human_headings_lie_apart(data):
    pred = _as_prediction(data, np.full(len(data), category_id("chairwood")))
    mirrored = _mirrored(pred)
    out = D.average_with_mirror(pred, mirrored)
    np.testing.assert_allclose(out["human_flip_spread_deg"], 0.0, atol=1e-4)  # a consistent pair
    # the mirror pass's human box turned 40 degrees about its own up (z) axis
    mirrored["human_R"] = mirrored["human_R"] @ rot_z(40)
    out = D.average_with_mirror(pred, mirrored)
    np.testing.assert_allclose(out["human_flip_spread_deg"], 40.0, atol=1e-3)


def test_mirror_average_takes_the_geometric_mean_depth_and_the_mean_ray(data):
    pred = _as_prediction(data, np.full(len(data), category_id("chairwood")))
    mirrored = _mirrored(pred)
    mirrored["human_center"] = mirrored["human_center"] * 1.21  # same ray, depth x 1.21
    mirrored["human_dims"] = mirrored["human_dims"] * 1.44
    out = D.average_with_mirror(pred, mirrored)
    np.testing.assert_allclose(out["human_center"], pred["human_center"] * 1.1, rtol=1e-5)
    np.testing.assert_allclose(out["human_dims"], pred["human_dims"] * 1.2, rtol=1e-5)


def test_flip_test_prediction_is_mirror_equivariant(data):
    model = toy_model(data)
    mirror_K = D.mirror_intrinsics(data.K_net, W)
    a = D.predict(model, data.images, data.K_net, flip_test=True)
    b = _mirrored(D.predict(model, data.images[:, :, ::-1], mirror_K, flip_test=True))
    plain = D.predict(model, data.images, data.K_net)
    np.testing.assert_allclose(a["category_scores"], b["category_scores"], atol=1e-5)
    for k in ("human_center", "human_dims", "human_R", "object_center"):
        np.testing.assert_allclose(a[k], b[k], atol=1e-4)
    assert not np.allclose(a["human_center"], plain["human_center"], atol=1e-4)
    empty = D.predict(model, data.images[:0], data.K_net[:0], flip_test=True)
    assert empty["object_R"].shape == (0, 3, 3)


def train_config(**kw) -> T.TrainConfig:
    """The stage's training config (its Params' defaults) with ``kw`` replaced."""
    return dataclasses.replace(train_detector.train_config(train_detector.Params(), "cpu"), **kw)


def test_a_tiny_training_run_lowers_the_loss_and_is_seeded():
    torch.set_num_threads(1)
    train_set, val_set = toy_set(32, seed=3), toy_set(8, seed=4)
    cfg = train_config(epochs=8, batch_size=8, lr=5e-3, eval_every=4)
    runs = []
    for _ in range(2):
        model = toy_model(train_set)
        state, hist = T.train(model, train_set, val_set, cfg, torch.Generator().manual_seed(0), log=lambda m: None)
        runs.append((state, hist))
    losses = [e["loss"] for e in runs[0][1]["epochs"]]
    assert losses[-1] < 0.75 * losses[0], losses
    assert runs[0][1]["best_epoch"] in (4, 8)
    assert "val" in runs[0][1]["epochs"][3] and "val" not in runs[0][1]["epochs"][0]
    assert [e["loss"] for e in runs[1][1]["epochs"]] == losses
    for k in runs[0][0]:
        assert torch.equal(runs[0][0][k], runs[1][0][k]), k
        assert runs[0][0][k].is_contiguous(), k  # trained channels-last, saved NCHW


def test_a_killed_training_run_resumes_to_the_same_bytes(tmp_path):
    """The loop saves its state after every epoch; a run killed after epoch 3 and restarted with
    the same state file ends with the same weights, losses and best epoch as one run straight
    through (the state holds the optimiser's moments and the generator that draws the order and
    the augmentation)."""
    torch.set_num_threads(1)
    train_set, val_set = toy_set(16, seed=3), toy_set(8, seed=4)
    cfg = train_config(epochs=5, batch_size=8, lr=5e-3, eval_every=2, zoom=0.2)
    straight, straight_hist = T.train(toy_model(train_set), train_set, val_set, cfg,
                                      torch.Generator().manual_seed(0), log=lambda m: None)
    path = tmp_path / "train_state.pt"
    kill_at(lambda log: T.train(toy_model(train_set), train_set, val_set, cfg, torch.Generator().manual_seed(0),
                                log=log, state_path=path), "epoch 3/", path)
    logged = []
    # a fresh model and generator: everything the run needs comes from the state file
    resumed, hist = T.train(toy_model(train_set), train_set, val_set, cfg, torch.Generator().manual_seed(99),
                            log=logged.append, state_path=path)
    assert logged[0].startswith("resuming after epoch 3 of 5") and len(logged) == 3
    assert [e["loss"] for e in hist["epochs"]] == [e["loss"] for e in straight_hist["epochs"]]
    assert hist["best_epoch"] == straight_hist["best_epoch"] and hist["best_val"] == straight_hist["best_val"]
    for k in straight:
        assert torch.equal(resumed[k], straight[k]), k
    path.write_bytes(b"not a torch file")
    with pytest.raises(MissingInputError, match="train_state.pt: unreadable training state"):
        T.train(toy_model(train_set), train_set, val_set, cfg, torch.Generator(), log=lambda m: None, state_path=path)


def test_channels_last_forward_matches_the_default_layout():
    """Training runs NHWC on the CPU (faster); it is the same network to float32 rounding."""
    torch.set_num_threads(1)
    data = toy_set(4, seed=5)
    x = D.network_input(torch.from_numpy(data.images), torch.from_numpy(data.K_net).float())
    model = toy_model(data).eval()
    with torch.no_grad():
        nchw = T.forward(model, x)
        nhwc = T.forward(model.to(memory_format=torch.channels_last), x, channels_last=True)
    for k in nchw:
        torch.testing.assert_close(nhwc[k], nchw[k], atol=1e-4, rtol=1e-4)


@pytest.mark.slow  # a longer training run (make test-fast leaves it out)
def test_bf16_autocast_training_lowers_the_loss_is_seeded_and_saves_nchw_float32():
    torch.set_num_threads(1)
    train_set, val_set = toy_set(32, seed=3), toy_set(8, seed=4)
    cfg = train_config(epochs=8, batch_size=8, lr=5e-3, eval_every=4, amp=True)
    runs = [T.train(toy_model(train_set), train_set, val_set, cfg, torch.Generator().manual_seed(0),
                    log=lambda m: None) for _ in range(2)]
    losses = [e["loss"] for e in runs[0][1]["epochs"]]
    assert losses[-1] < 0.75 * losses[0], losses
    assert [e["loss"] for e in runs[1][1]["epochs"]] == losses
    for k, v in runs[0][0].items():
        assert torch.equal(v, runs[1][0][k]), k
        assert v.is_contiguous() and (not v.is_floating_point() or v.dtype == torch.float32), k
    x = D.network_input(torch.from_numpy(train_set.images[:4]), torch.from_numpy(train_set.K_net[:4]).float())
    model = toy_model(train_set).eval()
    with torch.no_grad():
        full, mixed = model(x), T.forward(model, x, amp=True)
    for k in full:  # the same network: bf16 rounding only
        assert mixed[k].dtype == torch.float32
        torch.testing.assert_close(mixed[k], full[k], atol=0.1 * float(full[k].abs().max()) + 1e-3, rtol=0.05)
