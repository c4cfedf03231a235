"""The code transformer: causality, cached step == full pass, shapes, teacher forcing learns."""

import pytest
import torch

from hoi_pipeline.reconstruction import conditioning as C
from hoi_pipeline.reconstruction.transformer import (CodeTransformer, HOICodeModel, ImageEncoder, PAPER_TRANSFORMER,
                                             TransformerConfig)

TINY = TransformerConfig(n_codes=32, cells=3, d_model=32, n_heads=4, n_layers=2, d_ff=64, dropout=0.0,
                         token_dim=16, pe_freqs=2, image_channels=6, n_joints=5, pose_freqs=2, pose_dim=8)
M = 27


def _inputs(model, B=3, seed=0, kind="random"):
    g = torch.Generator().manual_seed(seed)
    cond = model.encode_condition(torch.randn(B, M, 6, generator=g), torch.randn(B, M, model.pose_in_dim, generator=g))
    order = C.generation_order(kind, 3, B, g)
    tokens = torch.randint(0, 32, (B, M), generator=g)
    return tokens, order, cond


def _model(seed=0):
    torch.manual_seed(seed)
    return CodeTransformer(TINY).eval()


def test_config_sizes():
    model = _model()
    assert model.cond_dim == 6 + 8 and model.pose_in_dim == 5 * 5 and model.cell_pe.shape == (M, 3 * 5)
    assert TransformerConfig(**PAPER_TRANSFORMER).d_model == 768  # the paper profile builds as a config
    with pytest.raises(ValueError, match="multiple"):
        CodeTransformer(TINY, n_heads=5)


def test_image_encoder_shapes_and_stride():
    enc = ImageEncoder(widths=(8, 16, 16), out_channels=12)
    assert enc.stride == 8
    out = enc(torch.rand(2, 3, 48, 64))
    assert out.shape == (2, 12, 6, 8)


def test_forward_shapes_and_input_checks():
    model = _model()
    tokens, order, cond = _inputs(model)
    assert model(tokens, order, cond).shape == (3, M, 32)
    assert model(tokens[:, :5], order, cond).shape == (3, 5, 32)
    with pytest.raises(ValueError, match="cells"):
        model(tokens, order[:, :10], cond)
    with pytest.raises(ValueError, match="cond"):
        model(tokens, order, cond[..., :3])


@pytest.mark.parametrize("kind", ["raster", "random"])
def test_causal_mask_is_causal(kind):
    """Row t predicts order[t] from tokens[:t]: changing token p moves only rows > p; changing the
    condition of cell order[p] moves only rows >= p."""
    model = _model()
    tokens, order, cond = _inputs(model, kind=kind)
    base = model(tokens, order, cond)
    for p in (0, 7, 20, M - 1):
        changed = tokens.clone()
        changed[:, p] = (changed[:, p] + 1) % 32
        out = model(changed, order, cond)
        assert torch.equal(out[:, :p + 1], base[:, :p + 1]), p
        if p < M - 1:
            assert (out[:, p + 1:] - base[:, p + 1:]).abs().amax() > 1e-4
        cond2 = cond.clone()
        cond2[torch.arange(3), order[:, p]] += 1.0
        out = model(tokens, order, cond2)
        torch.testing.assert_close(out[:, :p], base[:, :p], rtol=0, atol=1e-6)
        assert (out[:, p] - base[:, p]).abs().amax() > 1e-4


@pytest.mark.parametrize("kind", ["raster", "random"])
def test_cached_steps_equal_the_full_pass(kind):
    model = _model(1)
    tokens, order, cond = _inputs(model, seed=2, kind=kind)
    full = model(tokens, order, cond)
    cache = model.new_cache(3)
    prev = None
    for t in range(M):
        step = model.step(prev, order, cond, cache)
        torch.testing.assert_close(step, full[:, t], rtol=0, atol=1e-5)
        prev = tokens[:, t]
    assert cache.length == M
    with pytest.raises(ValueError, match="cache"):
        model.step(prev, order, cond, cache)


def _toy_batch(B, g):
    """Codes over raster order that need both the cell condition and the previous token:
    a_m = argmax of the first 4 image channels of cell m, code_m = 4 a_m + a_{m-1} (a_{-1} = 0)."""
    M_ = 8
    image = torch.randn(B, M_, 6, generator=g)
    a = image[..., :4].argmax(-1)
    prev_a = torch.cat([torch.zeros(B, 1, dtype=torch.long), a[:, :-1]], 1)
    return image, 4 * a + prev_a


def test_teacher_forcing_lowers_the_loss_on_a_toy_conditional_dataset():
    torch.manual_seed(0)
    cfg = TransformerConfig(n_codes=16, cells=2, d_model=32, n_heads=2, n_layers=2, d_ff=64, dropout=0.0,
                            token_dim=16, pe_freqs=2, image_channels=6, n_joints=3, pose_freqs=1, pose_dim=4)
    model = CodeTransformer(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    order = C.generation_order("raster", 2, 64)
    pose = torch.zeros(64, 8, model.pose_in_dim)

    def loss_on(image, codes):
        return model.loss(codes, order, model.encode_condition(image, pose))

    held_image, held_codes = _toy_batch(64, torch.Generator().manual_seed(99))
    with torch.no_grad():
        before = loss_on(held_image, held_codes).item()
    for _ in range(150):
        image, codes = _toy_batch(64, g)
        loss = loss_on(image, codes)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        after = loss_on(held_image, held_codes).item()
    assert before > 2.5  # about log(16) = 2.77 at initialisation
    # Below log(4) = 1.39, the floor of a model that ignores earlier steps (a_{m-1} unknown).
    assert after < 1.0, (before, after)


def test_full_model_runs_the_cnn_once_per_image_and_trains_end_to_end():
    torch.manual_seed(0)
    model = HOICodeModel(TINY, cnn_widths=(8, 8), feature_samples=2)
    calls = []
    model.image_encoder.register_forward_hook(lambda mod, inp, out: calls.append(inp[0].shape[0]))
    images = torch.rand(2, 3, 48, 64)
    K = torch.tensor([[60.0, 0, 32], [0, 60, 24], [0, 0, 1]]).expand(3, 3, 3)
    centre = torch.tensor([[0.0, 0.0, 2.0], [0.2, 0.1, 2.5], [-0.2, 0.0, 3.0]])
    cond = model.condition(images, K, centre, torch.eye(3).expand(3, 3, 3), torch.full((3, 3), 0.6),
                           torch.randn(3, 5, 3), image_index=torch.tensor([0, 1, 1]))
    assert calls == [2] and cond.shape == (3, M, model.transformer.cond_dim)
    codes = torch.randint(0, 32, (3, M))
    loss = model.transformer.loss(codes, C.generation_order("raster", 3, 3), cond)
    loss.backward()
    assert model.image_encoder.stem[0].weight.grad.abs().sum() > 0
    assert model.transformer.pose_proj.weight.grad.abs().sum() > 0


def test_category_embedding_is_required_and_changes_every_cell_of_its_object():
    torch.manual_seed(0)
    model = CodeTransformer(TINY, n_categories=4, category_dim=5).eval()
    assert model.cond_dim == 6 + 8 + 5
    g = torch.Generator().manual_seed(1)
    image, pose = torch.randn(2, M, 6, generator=g), torch.randn(2, M, model.pose_in_dim, generator=g)
    a = model.encode_condition(image, pose, torch.tensor([0, 1]))
    b = model.encode_condition(image, pose, torch.tensor([0, 2]))
    torch.testing.assert_close(a[0], b[0])  # object 0 kept its category
    assert not torch.allclose(a[1, :, -5:], b[1, :, -5:])  # object 1's embedding moved, in every cell
    torch.testing.assert_close(a[1, :, :-5], b[1, :, :-5])  # the image and pose parts did not
    with pytest.raises(ValueError, match="category"):
        model.encode_condition(image, pose)
    with pytest.raises(ValueError, match="no category"):
        _model().encode_condition(image, pose, torch.tensor([0, 1]))


def test_cell_head_reads_only_its_own_cell():
    torch.manual_seed(0)
    model = CodeTransformer(TINY, cell_head=True).eval()
    _, _, cond = _inputs(model)
    base = model.cell_logits(cond)
    assert base.shape == (3, M, 32)
    moved = cond.clone()
    moved[1, 7] += 1.0
    diff = (model.cell_logits(moved) - base).abs().amax(-1)
    assert diff[1, 7] > 0 and diff[1, :7].max() == 0 and diff[1, 8:].max() == 0 and diff[[0, 2]].max() == 0
    codes = torch.randint(0, 32, (3, M), generator=torch.Generator().manual_seed(2))
    assert model.cell_loss(codes, cond).item() == pytest.approx(torch.nn.functional.cross_entropy(
        base.reshape(-1, 32), codes.reshape(-1)).item())
    with pytest.raises(ValueError, match="cell head"):
        _model().cell_logits(cond)
