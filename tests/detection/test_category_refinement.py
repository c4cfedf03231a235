"""Crops around projected boxes, the category head and the fusion of its categories with the detector's."""

from dataclasses import replace

import numpy as np
import torch

from hoi_pipeline.detection.category_refinement import CropSet, accuracy, fuse, train
from hoi_pipeline.detection.category_head import CategoryHead, log_probs
from hoi_pipeline.detection.object_crops import MIN_SIDE_PX, crop_images, crop_squares
from stages.train_category import Params as TrainCategory, train_config

K = np.array([[100.0, 0.0, 50.0], [0.0, 100.0, 40.0], [0.0, 0.0, 1.0]])


def test_the_square_of_an_axis_aligned_cube_is_its_projected_near_face_times_the_context():
    # A cube of side 0.2 m centred 2 m in front of the camera: its near face (z = 1.9) projects
    # to a square of side 100 x 0.2 / 1.9 pixels about the principal point.
    sq = crop_squares(np.array([[0.0, 0.0, 2.0]]), np.full((1, 3), 0.2), np.eye(3)[None], K[None], context=1.5)
    np.testing.assert_allclose(sq[0], [50.0, 40.0, 1.5 * 100 * 0.2 / 1.9], rtol=1e-9)


def test_a_far_box_gets_the_smallest_side_and_jitter_is_seeded():
    far = crop_squares(np.array([[0.0, 0.0, 100.0]]), np.full((1, 3), 0.1), np.eye(3)[None], K[None], context=1.0)
    assert far[0, 2] == MIN_SIDE_PX
    args = (np.array([[0.1, 0.0, 2.0]] * 4), np.full((4, 3), 0.3), np.repeat(np.eye(3)[None], 4, 0), np.repeat(K[None], 4, 0), 1.6)
    a = crop_squares(*args, np.random.default_rng(3))
    np.testing.assert_array_equal(a, crop_squares(*args, np.random.default_rng(3)))
    assert not np.allclose(a, crop_squares(*args))


def test_a_crop_puts_the_square_centre_at_the_crop_centre():
    image = np.zeros((80, 100, 3), np.uint8)
    image[30:34, 60:64] = 255  # a 4 x 4 white block centred at (u, v) = (62, 32)
    crop = crop_images(image[None], np.array([[62.0, 32.0, 16.0]]), 32)[0]
    assert crop.shape == (32, 32, 3)
    bright = np.argwhere(crop[:, :, 0] > 128)
    np.testing.assert_allclose(bright.mean(0), [15.5, 15.5], atol=0.6)  # the block, doubled, in the middle
    assert 40 <= len(bright) <= 90  # 8 x 8 pixels, give or take the bilinear edge


def test_fusion_weights_interpolate_between_the_two_distributions():
    rng = np.random.default_rng(0)
    det = rng.dirichlet(np.ones(5), size=4)
    head = np.log(rng.dirichlet(np.ones(5), size=4))
    np.testing.assert_allclose(fuse(det, head, 0.0), det, rtol=1e-5)
    np.testing.assert_allclose(fuse(det, head, 1.0), np.exp(head), rtol=1e-5)
    half = fuse(det, head, 0.5)
    np.testing.assert_allclose(half.sum(1), 1.0, rtol=1e-6)
    naive = np.sqrt(det * np.exp(head))
    np.testing.assert_allclose(half, naive / naive.sum(1, keepdims=True), rtol=1e-5)


def test_head_log_probs_are_the_same_for_a_crop_and_its_mirror():
    torch.manual_seed(0)
    model = CategoryHead(width=4, n_categories=3, crop_size=16).eval()
    crops = np.random.default_rng(1).integers(0, 255, (5, 16, 16, 3), dtype=np.uint8)
    lp = log_probs(model, crops)
    assert lp.shape == (5, 3)
    np.testing.assert_allclose(lp.exp().sum(1).numpy(), 1.0, rtol=1e-5)
    np.testing.assert_allclose(log_probs(model, crops[:, :, ::-1].copy()).numpy(), lp.numpy(), atol=1e-6)


def _coloured_frames(n: int, seed: int) -> CropSet:
    """Frames of a box whose colour names its category (0 red, 1 blue) on a grey background."""
    rng = np.random.default_rng(seed)
    category = rng.integers(0, 2, n)
    images = np.full((n, 80, 100, 3), 120, np.uint8)
    centre = np.array([[0.1, 0.0, 2.0]]) + rng.normal(0, 0.05, (n, 3))
    sq = crop_squares(centre, np.full((n, 3), 0.3), np.repeat(np.eye(3)[None], n, 0), np.repeat(K[None], n, 0), 1.0)
    for i, (u, v, side) in enumerate(sq):
        half = side / 2 / np.sqrt(2)  # inside the cube's outline
        images[i, int(v - half):int(v + half), int(u - half):int(u + half)] = (200, 30, 30) if category[i] == 0 else (30, 30, 200)
    return CropSet(images, np.repeat(K[None], n, 0), centre, np.full((n, 3), 0.3), np.repeat(np.eye(3)[None], n, 0), category)


def test_a_short_training_run_learns_colours_and_is_seeded():
    train_set, val_set = _coloured_frames(64, 0), _coloured_frames(16, 1)
    cfg = replace(train_config(TrainCategory()), epochs=6, batch_size=16, lr=1e-2)

    def fit():
        torch.manual_seed(0)
        model = CategoryHead(width=4, n_categories=2, crop_size=16, context=1.6)
        state, history = train(model, train_set, val_set, cfg, seed=0, log=lambda m: None)
        return model, state, history

    model, state, history = fit()
    assert len(history["epochs"]) == 6 and history["best_val"] == max(e["val_accuracy"] for e in history["epochs"])
    assert history["epochs"][-1]["loss"] < history["epochs"][0]["loss"]
    model.load_state_dict(state)
    assert accuracy(model, val_set.crops(16, 1.6), val_set.category) >= 0.9
    _, state2, _ = fit()
    for k in state:
        torch.testing.assert_close(state[k], state2[k])


def test_a_killed_training_run_resumes_to_the_same_bytes(tmp_path):
    """The loop saves its state after every epoch (model, AdamW, the one-cycle schedule, the crop
    generator and torch's); a run killed after epoch 3 and restarted from that file ends with the
    same weights, losses and best epoch as one run straight through."""
    from tests.interrupt import kill_at

    torch.set_num_threads(1)
    train_set, val_set = _coloured_frames(32, 0), _coloured_frames(8, 1)
    cfg = replace(train_config(TrainCategory()), epochs=5, batch_size=8, lr=1e-2)

    def fit(log, state_path=None):
        torch.manual_seed(0)  # the model's initialisation; a resumed run overwrites it from the file
        model = CategoryHead(width=4, n_categories=2, crop_size=16, context=1.6)
        return train(model, train_set, val_set, cfg, seed=0, log=log, state_path=state_path)

    straight, straight_hist = fit(lambda m: None)
    path = tmp_path / "train_state.pt"
    kill_at(lambda log: fit(log, path), "epoch 4:", path)  # epochs 1-3 saved
    logged = []
    torch.manual_seed(123)  # the global RNG's state does not leak into the run
    resumed, hist = fit(logged.append, path)
    assert logged[0].startswith("resuming after epoch 3 of 5") and len(logged) == 3
    assert [e["loss"] for e in hist["epochs"]] == [e["loss"] for e in straight_hist["epochs"]]
    assert hist["best_epoch"] == straight_hist["best_epoch"] and hist["best_val"] == straight_hist["best_val"]
    for k in straight:
        assert torch.equal(resumed[k], straight[k]), k
