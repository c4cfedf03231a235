"""Decoding: KV-cache loop == full re-forward loop (same tokens), greedy/top-k, S samples."""

import pytest
import torch

from hoi_pipeline.reconstruction import conditioning as C
from hoi_pipeline.reconstruction.decoding import choose, decode, draw_noise, sample_orders
from hoi_pipeline.reconstruction.transformer import CodeTransformer, HOICodeModel, TransformerConfig

K = 4
M = K ** 3
CFG = TransformerConfig(n_codes=48, cells=K, d_model=48, n_heads=4, n_layers=2, d_ff=96, dropout=0.1,
                        token_dim=16, pe_freqs=3, image_channels=6, n_joints=5, pose_freqs=2, pose_dim=8)


@pytest.fixture(scope="module")
def setup():
    torch.manual_seed(0)
    model = CodeTransformer(CFG)
    with torch.no_grad():  # spread the logits a little beyond the 0.02-std initialisation
        model.head.weight.mul_(5.0)
    g = torch.Generator().manual_seed(1)
    cond = model.encode_condition(torch.randn(3, M, 6, generator=g), torch.randn(3, M, model.pose_in_dim, generator=g))
    return model, cond.detach()


@pytest.mark.parametrize("kind", ["raster", "random"])
def test_kv_cache_greedy_equals_full_reforward_greedy(setup, kind):
    model, cond = setup
    order = sample_orders(kind, K, 3, 2, torch.Generator().manual_seed(2))
    fast = decode(model, cond, order, samples=2)
    slow = decode(model, cond, order, samples=2, use_cache=False)
    assert fast.codes.shape == (3, 2, M) and fast.codes.dtype == torch.long
    assert torch.equal(fast.codes, slow.codes)
    assert torch.equal(fast.order, slow.order)
    torch.testing.assert_close(fast.log_prob, slow.log_prob, rtol=0, atol=1e-4)
    assert model.training  # mode restored (decoding itself ran in eval mode: dropout off)


@pytest.mark.parametrize("kind", ["raster", "random"])
def test_greedy_tokens_are_the_argmax_of_a_teacher_forced_pass_over_themselves(setup, kind):
    model, cond = setup
    order = C.generation_order(kind, K, 3, torch.Generator().manual_seed(3))
    out = decode(model, cond, order)
    tokens = C.to_generation_order(out.codes[:, 0], order)
    model.eval()
    try:
        with torch.no_grad():
            logits = model(tokens, order, cond)
    finally:
        model.train()
    assert torch.equal(logits.argmax(-1), tokens)


def test_top_k_with_k_1_is_greedy(setup):
    model, cond = setup
    order = sample_orders("random", K, 3, 2, torch.Generator().manual_seed(4))
    greedy = decode(model, cond, order, samples=2)
    top1 = decode(model, cond, order, samples=2, strategy="topk", top_k=1, temperature=0.7,
                  generator=torch.Generator().manual_seed(0))
    assert torch.equal(greedy.codes, top1.codes)


def test_top_k_sampling_same_seed_same_tokens_with_and_without_cache(setup):
    model, cond = setup
    order = C.generation_order("raster", K, 3)
    kw = dict(samples=4, strategy="topk", top_k=5, temperature=1.0)
    a = decode(model, cond, order, generator=torch.Generator().manual_seed(7), **kw)
    b = decode(model, cond, order, generator=torch.Generator().manual_seed(7), use_cache=False, **kw)
    c = decode(model, cond, order, generator=torch.Generator().manual_seed(8), **kw)
    assert torch.equal(a.codes, b.codes)
    assert not torch.equal(a.codes, c.codes)
    # S hypotheses per object differ from each other, and log p ranks them.
    assert not torch.equal(a.codes[:, 0], a.codes[:, 1])
    assert a.log_prob.shape == (3, 4) and (a.log_prob < 0).all()
    torch.testing.assert_close(a.log_prob, b.log_prob, rtol=0, atol=1e-4)


def test_top_k_draws_only_among_the_k_largest():
    logits = torch.tensor([[0.0, 5.0, 4.0, -1.0, 3.0]]).expand(200, 5)
    picks = choose(logits, "topk", top_k=2, generator=torch.Generator().manual_seed(0))
    assert set(picks.tolist()) == {1, 2}
    assert torch.equal(choose(logits, "greedy"), torch.ones(200, dtype=torch.long))
    with pytest.raises(ValueError, match="strategy"):
        choose(logits, "beam")
    with pytest.raises(ValueError, match="temperature"):
        choose(logits, "topk", temperature=0.0)


def test_top_k_draws_follow_the_softmax_of_the_kept_logits_over_the_temperature():
    logits = torch.tensor([[0.0, 1.0, 2.0, -3.0]]).expand(20000, 4)
    for temperature in (0.5, 2.0):
        picks = choose(logits, "topk", top_k=3, temperature=temperature, generator=torch.Generator().manual_seed(0))
        freq = torch.bincount(picks, minlength=4).double() / len(picks)
        expected = torch.softmax(torch.tensor([0.0, 1.0, 2.0]) / temperature, 0).double()
        assert freq[3] == 0  # outside the top 3
        # binomial standard error of a frequency from 20,000 draws is <= 0.0036: 5 of them
        torch.testing.assert_close(freq[:3], expected, rtol=0, atol=0.018)
    cold = choose(logits, "topk", top_k=3, temperature=0.05, generator=torch.Generator().manual_seed(0))
    assert (cold == 2).double().mean() > 0.999


def test_log_prob_is_the_sum_of_the_chosen_tokens_log_softmax():
    """log_prob against an independent teacher-forced pass over the decoded tokens (greedy, raster)."""
    torch.manual_seed(0)
    model = CodeTransformer(CFG)
    model.eval()
    g = torch.Generator().manual_seed(5)
    cond = model.encode_condition(torch.randn(2, M, 6, generator=g), torch.randn(2, M, model.pose_in_dim, generator=g))
    order = C.generation_order("raster", K, 2, torch.Generator().manual_seed(6))
    with torch.no_grad():
        out = decode(model, cond, order)
        tokens = C.to_generation_order(out.codes[:, 0], order)
        logits = model(tokens, order, cond).double()
    expected = torch.log_softmax(logits, -1).gather(-1, tokens[..., None])[..., 0].sum(-1)
    torch.testing.assert_close(out.log_prob[:, 0], expected, rtol=0, atol=1e-4)


def test_decode_takes_the_full_model_and_checks_order_shape(setup):
    _, cond = setup
    torch.manual_seed(0)
    full = HOICodeModel(CFG, cnn_widths=(8,))
    order = C.generation_order("raster", K, 3)
    out = decode(full, cond, order, samples=2)
    assert out.codes.shape == (3, 2, M)
    assert torch.equal(out.codes[:, 0], out.codes[:, 1])  # greedy, shared order: identical samples
    with pytest.raises(ValueError, match="order"):
        decode(full, cond, order[:2])


def test_code_bias_shifts_the_logits_and_can_rule_a_code_out(setup):
    model, cond = setup
    order = sample_orders("random", K, 3, 1, torch.Generator().manual_seed(2))
    plain = decode(model, cond, order)
    assert torch.equal(decode(model, cond, order, code_bias=torch.zeros(CFG.n_codes)).codes, plain.codes)
    common = int(plain.codes.flatten().mode().values)
    bias = torch.zeros(CFG.n_codes)
    bias[common] = -1e4
    ruled_out = decode(model, cond, order, code_bias=bias)
    assert (ruled_out.codes != common).all() and (plain.codes == common).any()
    # a greedy step with the bias is the argmax of the biased teacher-forced logits, cached or not
    assert torch.equal(ruled_out.codes, decode(model, cond, order, code_bias=bias, use_cache=False).codes)
    boosted = bias.clone()
    boosted[common] = 1e4
    assert (decode(model, cond, order, code_bias=boosted).codes == common).all()


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("rows, width", [(64, 30), (3, 5), (1, 1), (257, 48)])
def test_drawn_noise_gives_torch_multinomials_picks(rows, width, threads):
    """draw_noise + choose(noise=...) picks what torch.multinomial picks from the same generator
    state, call after call (so decoding in row groups keeps the tokens), whatever the threads."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        g = torch.Generator().manual_seed(rows * 100 + width)
        logits = torch.randn(5, rows, 512, generator=g) * 3
        a, b = torch.Generator().manual_seed(9), torch.Generator().manual_seed(9)
        noise = draw_noise(5, rows, width, b)
        for t in range(5):
            expected = choose(logits[t], "topk", top_k=width, temperature=0.8, generator=a)
            assert torch.equal(choose(logits[t], "topk", top_k=width, temperature=0.8, noise=noise[t]), expected)
        assert torch.equal(a.get_state(), b.get_state())  # the generator consumed alike
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("strategy", ["topk", "greedy"])
def test_row_groups_do_not_change_the_tokens(setup, strategy):
    """The cached loop in groups of rows (1, 4, all) gives the tokens of the full re-forward
    reference, top-k draws and code bias included."""
    model, cond = setup
    order = sample_orders("random", K, 3, 3, torch.Generator().manual_seed(12))
    bias = torch.zeros(CFG.n_codes)
    bias[3] = -2.0
    kw = dict(samples=3, strategy=strategy, top_k=6, code_bias=bias)
    ref = decode(model, cond, order, generator=torch.Generator().manual_seed(4), use_cache=False, **kw)
    for rows in (1, 4, 9):
        out = decode(model, cond, order, generator=torch.Generator().manual_seed(4), rows=rows, **kw)
        assert torch.equal(out.codes, ref.codes)
        torch.testing.assert_close(out.log_prob, ref.log_prob, rtol=0, atol=1e-4)
