"""Teacher-forcing training of the code transformer: a tiny run lowers the loss, seeded, best-on-val."""

import math

import numpy as np
import pytest
import torch

from hoi_pipeline.reconstruction import decoder_training as T
from stages import train_decoder
from tests.interrupt import kill_at

K_CELLS, N_CODES, J = 4, 8, 3


def _data(n: int, seed: int) -> T.DecoderData:
    """Frames whose codes are a function of the image colour and of the cell: red images hold
    pattern A, blue images pattern B (each cell's code = its x index (+ 4 for blue))."""
    rng = np.random.default_rng(seed)
    blue = rng.random(n) < 0.5
    images = np.zeros((n, 24, 32, 3), np.uint8)
    images[~blue, :, :, 0] = 220
    images[blue, :, :, 2] = 220
    images = np.clip(images + rng.integers(0, 30, images.shape), 0, 255).astype(np.uint8)
    K = np.tile(np.array([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]], np.float32), (n, 1, 1))
    centre = np.tile(np.array([0.0, 0.0, 2.0], np.float32), (n, 1)) + rng.normal(0, 0.05, (n, 3)).astype(np.float32)
    rotation = np.tile(np.eye(3, dtype=np.float32), (n, 1, 1))
    dims = np.tile(np.array([0.6, 0.5, 0.4], np.float32), (n, 1))
    joints = (centre[:, None] + rng.normal(0, 0.3, (n, J, 3))).astype(np.float32)
    x_index = np.repeat(np.arange(K_CELLS), K_CELLS * K_CELLS)  # flat C order: x slowest
    codes = np.where(blue[:, None], x_index[None] + 4, x_index[None]).astype(np.int64)
    return T.DecoderData(images, K, centre, rotation, dims, joints, codes)


def train_config(**kw) -> T.DecoderTrainConfig:
    """The stage's training config from its Params with ``kw``, teacher forcing plain (no token
    noise) and a progress line every 50 steps unless ``kw`` says otherwise."""
    return train_decoder.train_config(train_decoder.Params(**{"token_noise": 0.0, "log_every": 50, **kw}))


def _cfg():
    return T.model_config(N_CODES, K_CELLS, J, 1.1, d_model=32, n_heads=2, n_layers=1, d_ff=64, dropout=0.0,
                          token_dim=8, pe_freqs=2, image_channels=8, pose_freqs=2, pose_dim=8, cnn_widths=(8,),
                          input_size=(32, 24))


@pytest.fixture(scope="module")
def trained():
    torch.set_num_threads(1)
    cfg = train_config(steps=60, batch_size=8, order="raster", lr=3e-3, warmup=5, eval_every=20, log_every=10,
                               seed=3)
    lines = []
    ckpt, hist = T.train_decoder(_data(24, 0), _data(8, 1), _cfg(), cfg, log=lines.append, free_run_max=8)
    return ckpt, hist, cfg, lines


def test_a_tiny_training_run_lowers_the_loss_well_below_uniform(trained):
    ckpt, hist, _, lines = trained
    uniform = math.log(N_CODES)
    assert hist["loss"][0] == pytest.approx(uniform, abs=0.3)  # starts near uniform
    assert hist["loss"][-1] < 0.5 * hist["loss"][0]
    assert min(hist["val_ce"]) < 0.5 * uniform
    assert hist["eval_step"] == [20, 40, 60]
    assert any("(best)" in line for line in lines)


def test_the_best_validation_weights_are_kept(trained):
    ckpt, hist, _, _ = trained
    best = int(np.argmin(hist["val_ce"]))
    assert ckpt["best_step"] == hist["eval_step"][best]
    assert ckpt["best_val_ce"] == pytest.approx(hist["val_ce"][best])
    model = T.load_model({"config": ckpt["config"], "state": ckpt["state"]})
    again = T.evaluate(model, _data(8, 1), "raster", "cpu")
    assert again["ce"] == pytest.approx(ckpt["best_val_ce"], rel=1e-5)
    assert again["accuracy"] == pytest.approx(ckpt["best_val_accuracy"])


def test_training_is_seeded(trained):
    ckpt, hist, cfg, _ = trained
    ckpt2, hist2 = T.train_decoder(_data(24, 0), _data(8, 1), _cfg(), cfg, log=lambda s: None, free_run_max=8)
    assert hist2["loss"] == hist["loss"] and hist2["free_run_accuracy"] == hist["free_run_accuracy"]
    for k, v in ckpt["state"].items():
        assert torch.equal(v, ckpt2["state"][k]), k


def test_a_killed_training_run_resumes_to_the_same_bytes(tmp_path):
    """Random order and dropout draw from two RNGs (the order generator, torch's global one for
    dropout); both are in the state saved at every evaluation, with the batch order, so a run
    killed at step 20's validation restarts after step 10 and ends as one run straight through."""
    torch.set_num_threads(1)
    model_cfg = T.model_config(N_CODES, K_CELLS, J, 1.1, d_model=32, n_heads=2, n_layers=1, d_ff=64, dropout=0.1,
                               token_dim=8, pe_freqs=2, image_channels=8, pose_freqs=2, pose_dim=8, cnn_widths=(8,),
                               input_size=(32, 24))
    cfg = train_config(steps=30, batch_size=8, order="random", lr=3e-3, warmup=5, eval_every=10, log_every=5,
                               seed=3)
    train, val = _data(12, 0), _data(8, 1)
    straight, straight_hist = T.train_decoder(train, val, model_cfg, cfg, log=lambda s: None)
    path = tmp_path / "train_state.pt"
    kill_at(lambda log: T.train_decoder(train, val, model_cfg, cfg, log=log, state_path=path), "step 20: val", path)
    torch.manual_seed(99)  # the global RNG outside the run does not matter either
    logged = []
    resumed, hist = T.train_decoder(train, val, model_cfg, cfg, log=logged.append, state_path=path)
    assert logged[0].startswith("resuming after step 10 of 30")
    for key in ("step", "loss", "eval_step", "val_ce", "train_ce"):
        assert hist[key] == straight_hist[key], key
    assert resumed["best_step"] == straight["best_step"]
    for k, v in straight["state"].items():
        assert torch.equal(resumed["state"][k], v), k


def test_random_order_trains_too_and_the_image_matters():
    torch.set_num_threads(1)
    cfg = train_config(steps=40, batch_size=8, lr=3e-3, warmup=5, eval_every=40, order="random", seed=0)
    ckpt, hist = T.train_decoder(_data(24, 0), _data(8, 1), _cfg(), cfg, log=lambda s: None)
    assert hist["val_ce"][-1] < hist["loss"][0]
    # red vs blue images decide the codes: the trained model's greedy codes follow the colour
    from hoi_pipeline.reconstruction.decoding import decode, sample_orders

    model = T.load_model({"config": ckpt["config"], "state": ckpt["state"]})
    val = _data(8, 1)
    cond = T.batch_condition(model, val, np.arange(8), "cpu")
    out = decode(model, cond, sample_orders("random", K_CELLS, 8, 1, torch.Generator().manual_seed(0)))
    acc = (out.codes[:, 0].numpy() == val.codes).mean()
    assert acc > 0.8


def test_codes_outside_the_codebook_and_bad_orders_are_refused():
    cfg = train_config(steps=1, batch_size=2)
    bad = _data(4, 0)._replace(codes=np.full((4, K_CELLS ** 3), N_CODES))
    with pytest.raises(ValueError, match="outside"):
        T.train_decoder(bad, _data(2, 1), _cfg(), cfg, log=lambda s: None)
    with pytest.raises(ValueError, match="generation order"):
        T.train_decoder(_data(4, 0), _data(2, 1), _cfg(), train_config(steps=1, order="spiral"),
                        log=lambda s: None)


def test_token_noise_loss_is_plain_teacher_forcing_at_rate_zero_and_trains():
    from hoi_pipeline.reconstruction import conditioning as C

    torch.manual_seed(0)
    model = T.build_model(_cfg(), seed=0).eval()
    data = _data(4, 0)
    cond = T.batch_condition(model, data, np.arange(4), "cpu")
    codes = torch.as_tensor(data.codes)
    order = C.generation_order("random", K_CELLS, 4, torch.Generator().manual_seed(1))
    plain = model.transformer.loss(codes, order, cond)
    same = T.noisy_token_loss(model, codes, order, cond, 0.0, torch.Generator().manual_seed(2))
    noisy = T.noisy_token_loss(model, codes, order, cond, 0.5, torch.Generator().manual_seed(2))
    assert torch.allclose(plain, same) and not torch.allclose(plain, noisy)
    cfg = train_config(steps=40, batch_size=8, order="raster", lr=3e-3, warmup=5, eval_every=40,
                               token_noise=0.3, seed=0)
    _, hist = T.train_decoder(_data(24, 0), _data(8, 1), _cfg(), cfg, log=lambda s: None)
    assert hist["val_ce"][-1] < 0.6 * math.log(N_CODES)


def test_box_corners_join_the_joints_of_the_pose_encoding():
    cfg = T.model_config(N_CODES, K_CELLS, J, 1.1, d_model=32, n_heads=2, n_layers=1, d_ff=64, token_dim=8,
                         pe_freqs=2, image_channels=8, pose_freqs=2, pose_dim=8, cnn_widths=(8,), input_size=(32, 24),
                         box_corners=True)
    assert cfg["transformer"]["n_joints"] == J + 8 and cfg["body_joints"] == J
    model = T.build_model(cfg, seed=0).eval()
    data = _data(3, 0)
    cond = T.batch_condition(model, data, np.arange(3), "cpu")
    assert cond.shape == (3, K_CELLS ** 3, model.transformer.cond_dim)
    # moving a box corner (a wider box) changes the condition even with the same cube side
    wider = data._replace(dims=np.array([[0.6, 0.6, 0.4]] * 3, np.float32))  # y 0.5 -> 0.6, same max side
    assert not torch.allclose(cond, T.batch_condition(model, wider, np.arange(3), "cpu"))
    plain = T.build_model(_cfg(), seed=0).eval()  # without corners the cell grid alone cannot tell
    assert not getattr(plain, "box_corners") and plain.transformer.config.n_joints == J
    torch.testing.assert_close(T.batch_condition(plain, data, np.arange(3), "cpu"),
                               T.batch_condition(plain, wider, np.arange(3), "cpu"))


def test_box_corners_enter_as_the_boxs_own_corners_after_the_joints():
    """The corner points condition() appends are the box's corners (geometry/boxes.box_corners,
    camera frame), not just any points that change with the box."""
    from hoi_pipeline.geometry.boxes import box_corners
    from hoi_pipeline.geometry.rotation import axis_angle_to_matrix

    cfg = T.model_config(N_CODES, K_CELLS, J, 1.1, d_model=32, n_heads=2, n_layers=1, d_ff=64, token_dim=8,
                         pe_freqs=2, image_channels=8, pose_freqs=2, pose_dim=8, cnn_widths=(8,), input_size=(32, 24),
                         box_corners=True)
    model = T.build_model(cfg, seed=0).eval()
    seen = {}

    def record(images, K, centre, rotation, dims, joints, category=None, zero_pose=False, **dropout):
        seen["joints"] = joints
        return torch.zeros(1)

    model.condition = record
    centre, dims = torch.tensor([[0.2, -0.1, 2.5]]), torch.tensor([[0.6, 0.4, 0.3]])
    R = torch.as_tensor(axis_angle_to_matrix(np.array([0.2, 0.5, -0.3])), dtype=torch.float32)[None]
    joints = torch.randn(1, J, 3)
    T.condition(model, torch.zeros(1, 3, 24, 32), torch.eye(3)[None], centre, R, dims, joints)
    torch.testing.assert_close(seen["joints"][:, :J], joints)
    expected = box_corners(centre[0].double().numpy(), dims[0].double().numpy(), R[0].double().numpy())
    torch.testing.assert_close(seen["joints"][0, J:].double(), torch.as_tensor(expected), atol=1e-6, rtol=0)


def test_free_run_is_greedy_decoding_scored_against_the_codes(trained):
    from hoi_pipeline.reconstruction.decoding import decode, sample_orders

    ckpt, hist, _, lines = trained
    model = T.load_model({"config": ckpt["config"], "state": ckpt["state"]})
    val = _data(8, 1)
    majority = int(np.bincount(_data(24, 0).codes.reshape(-1)).argmax())
    fr = T.free_run(model, val, "raster", "cpu", majority, batch=3)
    assert hist["free_run_accuracy"] == [pytest.approx(fr["accuracy"])]
    out = decode(model, T.batch_condition(model, val, np.arange(8), "cpu"), sample_orders("raster", K_CELLS, 8))
    pred = out.codes[:, 0].numpy()
    assert fr["accuracy"] == pytest.approx((pred == val.codes).mean())
    assert fr["gt_minority_share"] == pytest.approx((val.codes != majority).mean())
    assert fr["pred_minority_share"] == pytest.approx((pred != majority).mean())
    assert any("greedy decoding of 8 val frames" in line for line in lines)


@pytest.mark.slow  # a longer training run (make test-fast leaves it out)
def test_a_category_model_learns_codes_the_image_does_not_show():
    """Grey images: only the category says which pattern the codes hold. The cell head, which
    sees no previous token, must read it from the condition."""
    torch.set_num_threads(1)

    def grey(n, seed):
        d = _data(n, seed)
        category = (d.codes[:, 0] >= 4).astype(np.int64)  # pattern B <-> category 1
        return d._replace(images=np.full_like(d.images, 128), category=category)

    cfg = T.model_config(N_CODES, K_CELLS, J, 1.1, d_model=32, n_heads=2, n_layers=1, d_ff=64, dropout=0.0,
                         token_dim=8, pe_freqs=2, image_channels=8, pose_freqs=2, pose_dim=8, cnn_widths=(8,),
                         input_size=(32, 24), n_categories=2, category_dim=4, cell_head=True)
    tcfg = train_config(steps=120, batch_size=8, order="random", lr=1e-2, warmup=5, eval_every=40,
                                log_every=20, cell_loss_weight=1.0, token_noise=0.1, seed=0)
    val = grey(8, 1)
    ckpt, hist = T.train_decoder(grey(24, 0), val, cfg, tcfg, log=lambda line: None)
    model = T.load_model(ckpt)
    ev = T.evaluate(model, val, "random", "cpu")
    assert ev["cell_accuracy"] > 0.95 and ev["accuracy"] > 0.95
    assert hist["val_cell_ce"][-1] < 0.5 * math.log(N_CODES)
    with pytest.raises(ValueError, match="category"):
        T.batch_condition(model, val._replace(category=None), np.arange(2), "cpu")
    blind_cfg = {**cfg, "transformer": {**cfg["transformer"], "n_categories": 0}}  # the control: no category
    blind, _ = T.train_decoder(grey(24, 0), val, blind_cfg, tcfg, log=lambda line: None)
    assert T.evaluate(T.load_model(blind), val, "random", "cpu")["cell_accuracy"] < 0.6
