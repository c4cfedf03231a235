"""Autoregressive decoding of shape codes: greedy and top-k sampling, batched over objects.

One loop, two ways of getting the next step's logits:

- ``use_cache=True`` (what the pipeline uses): :meth:`CodeTransformer.step` feeds one token per
  step and keeps per-layer keys/values in a :class:`KVCache`: M steps of one token each.
- ``use_cache=False`` (the reference, for the test and bench/decode.py only): step t re-runs
  the full causal forward over the t + 1 inputs and keeps the last row: M full passes, the
  way AutoSDF samples.

Both share the token choice, the random draws and the generation order, so with the same
``torch.Generator`` they give the same tokens (exactly, barring float ties).

The cached loop can decode the B x S sequences in groups of ``rows`` (all steps of one group,
then the next) so that a group's KV cache stays in the CPU's caches instead of being streamed
from memory at every step. The rows do not interact, and top-k's draws are taken from the
generator first, for every step and row in the order the full-batch loop draws them
(:func:`draw_noise`: the exponential variates ``torch.multinomial`` itself draws), so the tokens
do not depend on ``rows`` (tested). By default all rows decode together: with two decoding
processes on the 2-core machine, as the pipeline runs, groups of 16 or 8 of the 64 rows were
1.3-1.5x slower (smaller matrix products, more steps; bench/decode.py --rows, docs/transformer.md).
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import torch

from hoi_pipeline.reconstruction.conditioning import generation_order, to_cell_order

Strategy = Literal["greedy", "topk"]


class Decoded(NamedTuple):
    """Result of :func:`decode`.

    codes: (B, S, M) int64 codebook indices, cell order.
    log_prob: (B, S) float64, sum over steps of log p(chosen token) under the model at
        temperature 1 (for ranking the S hypotheses).
    order: (B, S, M) int64 generation order of each sample.
    """

    codes: torch.Tensor
    log_prob: torch.Tensor
    order: torch.Tensor


def sample_orders(kind: str, k: int, objects: int, samples: int = 1,
                  generator: torch.Generator | None = None, device=None) -> torch.Tensor:
    """Generation orders for S samples of B objects, (B, S, k^3) int64: one independent
    permutation per sample for 'random' (so greedy hypotheses differ too), 0..M-1 for 'raster'."""
    order = generation_order(kind, k, objects * samples, generator, device)
    return order.reshape(objects, samples, k ** 3)


def choose(logits: torch.Tensor, strategy: Strategy = "greedy", top_k: int = 30, temperature: float = 1.0,
           generator: torch.Generator | None = None, noise: torch.Tensor | None = None) -> torch.Tensor:
    """Next tokens from logits (B, N) -> (B,) int64.

    greedy: argmax. topk: keep the ``top_k`` largest logits, divide by ``temperature``, draw
    one from their softmax with ``generator`` (``top_k = 1`` is greedy). ``noise`` (B, min(top_k,
    N)): that draw's exponential variates, taken beforehand (:func:`draw_noise`); the pick is
    then argmax(p / noise), which is how ``torch.multinomial`` draws one sample (the same token
    for the same generator state, tests/reconstruction/test_decoding.py).
    """
    if strategy == "greedy":
        return logits.argmax(-1)
    if strategy == "topk":
        if temperature <= 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        values, index = torch.topk(logits, min(int(top_k), logits.shape[-1]), dim=-1)
        probs = torch.softmax(values / temperature, dim=-1)
        if noise is None:
            pick = torch.multinomial(probs, 1, generator=generator)
        else:
            pick = torch.argmax(probs / noise, dim=-1, keepdim=True)
        return index.gather(-1, pick)[:, 0]
    raise ValueError(f"unknown decoding strategy {strategy!r}; expected 'greedy' or 'topk'")


def draw_noise(steps: int, rows: int, width: int, generator: torch.Generator | None = None,
               device=None) -> torch.Tensor:
    """The exponential variates of ``steps`` calls of ``torch.multinomial(probs, 1, generator)``
    on (rows, width) float32 probabilities, in the order those calls draw them: (steps, rows,
    width) float32, one ``exponential_`` of a (rows, width) tensor per step, as torch's
    multinomial does for one sample (it returns argmax(probs / q), q ~ Exp(1))."""
    noise = torch.empty(steps, rows, width, dtype=torch.float32, device=device)
    for t in range(steps):
        noise[t].exponential_(1, generator=generator)
    return noise


def _transformer(model):
    return getattr(model, "transformer", model)


@torch.inference_mode()
def decode(model, cond: torch.Tensor, order: torch.Tensor, *, strategy: Strategy = "greedy", top_k: int = 30,
           temperature: float = 1.0, samples: int = 1, generator: torch.Generator | None = None,
           use_cache: bool = True, code_bias: torch.Tensor | None = None, rows: int | None = None,
           noise: torch.Tensor | None = None) -> Decoded:
    """Decode S code grids per object.

    Args:
        model: a :class:`~hoi_pipeline.reconstruction.transformer.CodeTransformer` (or a module with one
            as ``.transformer``); it is run in eval mode (its mode is restored afterwards).
        cond: (B, M, Dc) per-cell conditions (:meth:`CodeTransformer.encode_condition`).
        order: (B, M) one order per object, shared by its samples, or (B, S, M) one per sample
            (:func:`sample_orders`).
        strategy, top_k, temperature, generator: see :func:`choose`.
        samples: S hypotheses per object (all rows of the batch decode together).
        use_cache: KV cache (True) or full re-forward at every step (False, reference only).
        code_bias: (N,) or None, added to every step's logits (e.g. a negative value at the
            empty cell's code to correct free-running decoding's excess of empty cells);
            ``log_prob`` is then that of the biased distribution.
        rows: the cached loop's sequences per group (None: all B S together; see the module
            docstring); the tokens do not depend on it.
        noise: (M, B S, min(top_k, N)) top-k's draws taken beforehand (:func:`draw_noise`),
            instead of drawing them from ``generator``: e.g. these objects' rows of the draws of
            a larger batch, which then decodes in parts with its own tokens (cached loop only).

    Returns:
        :class:`Decoded`.
    """
    tf = _transformer(model)
    B, M = cond.shape[0], cond.shape[1]
    S = int(samples)
    if order.dim() == 2 and order.shape == (B, M):
        order = order[:, None].expand(B, S, M)
    if order.shape != (B, S, M):
        raise ValueError(f"order is {tuple(order.shape)}; expected ({B}, {M}) or ({B}, {S}, {M})")
    if strategy == "topk" and temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    flat_order = order.reshape(B * S, M).to(cond.device)
    flat_cond = cond.repeat_interleave(S, 0)
    BS = B * S
    was_training = tf.training
    tf.eval()
    try:
        tokens = torch.zeros(BS, M, dtype=torch.long, device=cond.device)
        log_prob = torch.zeros(BS, dtype=torch.float64, device=cond.device)
        if not use_cache:
            for t in range(M):
                # Row t depends on tokens[:, :t] only; tokens[:, t] is still the zero placeholder.
                logits = tf(tokens[:, :t + 1], flat_order, flat_cond)[:, -1]
                if code_bias is not None:
                    logits = logits + code_bias
                prev = choose(logits, strategy, top_k, temperature, generator)
                tokens[:, t] = prev
                log_prob += torch.log_softmax(logits.double(), -1).gather(-1, prev[:, None])[:, 0]
        else:
            if strategy == "topk" and noise is None:
                noise = draw_noise(M, BS, min(int(top_k), tf.n_codes), generator, cond.device)
            elif strategy != "topk":
                noise = None
            step = BS if rows is None else max(1, int(rows))
            for r0 in range(0, BS, step):
                r = slice(r0, min(BS, r0 + step))
                _decode_rows(tf, flat_order[r], flat_cond[r], tokens[r], log_prob[r],
                             None if noise is None else noise[:, r], strategy, top_k, temperature, code_bias)
    finally:
        tf.train(was_training)
    codes = to_cell_order(tokens, flat_order)
    return Decoded(codes.reshape(B, S, M), log_prob.reshape(B, S), flat_order.reshape(B, S, M))


def _decode_rows(tf, order, cond, tokens, log_prob, noise, strategy, top_k, temperature, code_bias) -> None:
    """The cached loop over all M steps of R rows: order (R, M), cond (R, M, Dc); fills tokens
    (R, M) and adds to log_prob (R,) in place; noise (M, R, w) top-k's draws or None."""
    cache = tf.new_cache(order.shape[0])
    prev = None
    for t in range(order.shape[1]):
        logits = tf.step(prev, order, cond, cache)
        if code_bias is not None:
            logits = logits + code_bias
        prev = choose(logits, strategy, top_k, temperature, noise=None if noise is None else noise[t])
        tokens[:, t] = prev
        log_prob += torch.log_softmax(logits.double(), -1).gather(-1, prev[:, None])[:, 0]
