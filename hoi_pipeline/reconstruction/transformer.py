"""The shape-code transformer (paper Sec. 3.2, after AutoSDF) and its image CNN: nn.Modules only.

Shapes (B sequences = objects x samples, k cells per axis, M = k^3 cells, T <= M steps, N codebook
entries, C image-feature channels, J body joints, d = d_model, H heads, dh = d / H):

    images      (B, 3, H_img, W_img)  float RGB in [0, 1]
    feature map (B, C, H_img / s, W_img / s)   :class:`ImageEncoder`, s = its ``stride``
    codes       (B, M)   int64 in [0, N), CELL order: ``codes[b, m]`` is cell m of the flat C-order
                         (k, k, k) grid of docs/CONVENTIONS.md (``codes3d.reshape(B, -1)``)
    order       (B, M)   int64 permutation of [0, M): ``order[b, t]`` = cell generated at step t
    tokens      (B, T)   int64 codes in GENERATION order: ``tokens[b, t]`` = code of ``order[b, t]``
    category    (B,)     int64 object category id (models with n_categories > 0 only)
    cond        (B, M, Dc)  per-cell condition in CELL order, Dc = C + pose_dim (+ category_dim)
                         (:meth:`CodeTransformer.encode_condition`)
    logits      (B, T, N)   row t = distribution of the code of cell ``order[b, t]`` given
                         ``tokens[b, :t]`` (and the conditions); it never sees ``tokens[b, t:]``

The input of step t (one token per step) is the concatenation

    [ embedding of tokens[t - 1] (a learned START token at t = 0)
    | Fourier PE of the current cell order[t - 1] (a learned start vector at t = 0)
    | Fourier PE of the next cell order[t], the one this step predicts
    | cond[order[t]]: image features and pose encoding of that next cell ]

projected to d_model, then pre-LayerNorm blocks of causal multi-head self-attention and an MLP,
and a linear head to N logits. Attention is torch's fused ``scaled_dot_product_attention`` on
both paths: :meth:`CodeTransformer.step` feeds one new token, appends its keys and values to a
per-layer :class:`KVCache` and attends over the cache (the same tokens as the full pass, tested).
:meth:`CodeTransformer.forward` is the full teacher-forcing pass with a causal mask.

The Fourier positional encoding reads the cell centre in normalised box coordinates [-1, 1]^3
(:func:`hoi_pipeline.reconstruction.conditioning.cell_positions`). Nothing here reads files or holds global
state.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from hoi_pipeline.reconstruction import conditioning as cond_lib


# ----------------------------------------------------------------------------- image CNN


class BasicBlock(nn.Module):
    """ResNet basic block: 3x3 conv - GN - ReLU - 3x3 conv - GN, plus a (projected) shortcut."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1, groups: int = 8):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.norm1 = nn.GroupNorm(math.gcd(groups, c_out), c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.norm2 = nn.GroupNorm(math.gcd(groups, c_out), c_out)
        self.shortcut = nn.Identity()
        if stride != 1 or c_in != c_out:
            self.shortcut = nn.Sequential(
                nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.GroupNorm(math.gcd(groups, c_out), c_out)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, c_in, h, w) -> (B, c_out, ceil(h / stride), ceil(w / stride))."""
        y = F.relu(self.norm1(self.conv1(x)))
        return F.relu(self.norm2(self.conv2(y)) + self.shortcut(x))


class ImageEncoder(nn.Module):
    """A small ResNet-style CNN: image -> feature map, run once per image.

    Stem: 3x3 conv stride 2. Then one stage per entry of ``widths`` (``blocks`` basic blocks
    each; every stage after the first halves the resolution), then a 1x1 conv to
    ``out_channels``. Total stride ``s = 2 ** len(widths)``.

    Args:
        widths: channels per stage.
        blocks: basic blocks per stage.
        out_channels: C, channels of the output map.
        groups: GroupNorm groups (GroupNorm, not BatchNorm: small batches on a CPU).
    """

    def __init__(self, widths=(32, 64, 128), blocks: int = 1, out_channels: int = 64, groups: int = 8):
        super().__init__()
        widths = tuple(int(w) for w in widths)
        self.stem = nn.Sequential(
            nn.Conv2d(3, widths[0], 3, 2, 1, bias=False), nn.GroupNorm(math.gcd(groups, widths[0]), widths[0]), nn.ReLU()
        )
        layers, c = [], widths[0]
        for i, w in enumerate(widths):
            for b in range(blocks):
                layers.append(BasicBlock(c, w, stride=2 if (i > 0 and b == 0) else 1, groups=groups))
                c = w
        self.stages = nn.Sequential(*layers)
        self.head = nn.Conv2d(c, out_channels, 1)
        self.out_channels = int(out_channels)
        self.stride = 2 ** len(widths)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, 3, H, W) float in [0, 1] -> feature map (B, C, ceil(H / s), ceil(W / s))."""
        x = (images - 0.5) / 0.25
        return self.head(self.stages(self.stem(x)))


# ----------------------------------------------------------------------------- causal transformer


@dataclass(frozen=True)
class TransformerConfig:
    """Architecture of :class:`CodeTransformer`.

    n_codes: N, codebook entries (the PVQ-VAE's).
    cells: k, cells per axis (M = k^3 steps).
    d_model, n_heads, n_layers, d_ff, dropout: the transformer (pre-LN, GELU MLP of width d_ff).
    token_dim: size of the previous-token embedding.
    pe_freqs: frequencies of the cells' Fourier PE (3 * (2 pe_freqs + 1) numbers per cell).
    image_channels: C, per-cell image features (the ImageEncoder's out_channels).
    n_joints: J body joints; pose_freqs: Fourier frequencies per distance; pose_dim: size of
        the linear layer's output on the J * (2 pose_freqs + 1) distance features.
    n_categories, category_dim: with n_categories > 0 every cell's condition also carries a
        learned embedding (category_dim) of the object's category (GT in training, the
        detector's at inference), the class Cube R-CNN predicts with the box.
    cell_head: a per-cell classifier of the code from the cell's condition and position alone
        (no previous tokens), trained as an auxiliary loss (:meth:`CodeTransformer.cell_loss`)
        so that the condition has to carry the shape, not only the context.
    """

    n_codes: int = 256
    cells: int = 8
    d_model: int = 128
    n_heads: int = 4
    n_layers: int = 2
    d_ff: int = 256
    dropout: float = 0.1
    token_dim: int = 64
    pe_freqs: int = 4
    image_channels: int = 32
    n_joints: int = 24
    pose_freqs: int = 4
    pose_dim: int = 32
    n_categories: int = 0
    category_dim: int = 16
    cell_head: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


PAPER_TRANSFORMER = dict(n_codes=512, cells=8, d_model=768, n_heads=12, n_layers=12, d_ff=256, dropout=0.1,
                         token_dim=256, pe_freqs=4, image_channels=256, pose_dim=128)
"""AutoSDF's transformer sizes (REFERENCE.md A: d_model 768, 12 heads, 12 layers, FFN 256,
dropout 0.1, 512 codes over 8^3 cells), for a GPU."""

SMALL_TRANSFORMER = dict(n_codes=256, cells=8, d_model=128, n_heads=4, n_layers=2, d_ff=256, dropout=0.1,
                         token_dim=64, pe_freqs=4, image_channels=32, pose_dim=32)
"""A CPU-sized model (the TransformerConfig defaults)."""


class KVCache:
    """Per-layer cached keys and values of the steps fed so far, and the step inputs that do not
    depend on the tokens.

    ``keys[l], values[l]``: (B, H, M, dh) preallocated; positions [0, length) are filled.
    ``inputs``: (B, M, 2 P + Dc) or None, set by :meth:`CodeTransformer.step` at t = 0: every
    step's input but the previous token's embedding (the current and next cells' encodings and
    the next cell's condition), gathered once, so that a step only prepends its token.
    """

    def __init__(self, n_layers: int, batch: int, n_heads: int, max_len: int, head_dim: int,
                 dtype=torch.float32, device=None):
        shape = (batch, n_heads, max_len, head_dim)
        self.keys = [torch.zeros(shape, dtype=dtype, device=device) for _ in range(n_layers)]
        self.values = [torch.zeros(shape, dtype=dtype, device=device) for _ in range(n_layers)]
        self.length = 0
        self.max_len = max_len
        self.inputs: torch.Tensor | None = None


class CausalSelfAttention(nn.Module):
    """Multi-head self-attention with a causal mask; optional KV cache.

    Attention itself is torch's fused ``scaled_dot_product_attention``. There is no dropout on
    the attention probabilities (dropout stays on the output projection, the MLP and the input):
    with it torch falls back to its unfused kernel: 7x slower forward + backward on the CPU at the
    small profile's sizes (bench/attention.py, docs/transformer.md).
    """

    def __init__(self, d_model: int, n_heads: int, dropout: float):
        super().__init__()
        if d_model % n_heads:
            raise ValueError(f"d_model {d_model} is not a multiple of n_heads {n_heads}")
        self.n_heads, self.head_dim = n_heads, d_model // n_heads
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.proj = nn.Linear(d_model, d_model)
        self.proj_drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, cache: KVCache | None = None, layer: int = 0) -> torch.Tensor:
        """x (B, T, d) -> (B, T, d).

        Without a cache the T tokens are positions 0 .. T - 1 and token i attends to 0 .. i.
        With a cache the T tokens are positions ``cache.length .. cache.length + T - 1``: their
        keys/values are written into the cache (the caller advances ``cache.length``) and
        token i attends to every cached position up to its own.
        """
        B, T, d = x.shape
        q, k, v = self.qkv(x).split(d, dim=-1)
        q, k, v = (t.view(B, T, self.n_heads, self.head_dim).transpose(1, 2) for t in (q, k, v))  # (B, H, T, dh)
        start = 0
        if cache is not None:
            start = cache.length
            if start + T > cache.max_len:
                raise ValueError(f"KV cache of {cache.max_len} positions cannot take {T} more after {start}")
            cache.keys[layer][:, :, start:start + T] = k
            cache.values[layer][:, :, start:start + T] = v
            k = cache.keys[layer][:, :, :start + T]
            v = cache.values[layer][:, :, :start + T]
        if T == 1:  # one query (a decoding step) over every position so far: no mask
            y = F.scaled_dot_product_attention(q, k, v)
        elif start == 0:  # positions 0 .. T - 1 over themselves
            y = F.scaled_dot_product_attention(q, k, v, is_causal=T > 1)
        else:  # new positions start .. start + T - 1 over every cached one up to their own
            qpos = torch.arange(start, start + T, device=x.device)[:, None]
            kpos = torch.arange(start + T, device=x.device)[None, :]
            y = F.scaled_dot_product_attention(q, k, v, attn_mask=kpos <= qpos)
        y = y.transpose(1, 2).reshape(B, T, d)  # (B, T, d)
        return self.proj_drop(self.proj(y))


class Block(nn.Module):
    """Pre-LN transformer block: x + attn(LN(x)), then x + MLP(LN(x))."""

    def __init__(self, d_model: int, n_heads: int, d_ff: int, dropout: float):
        super().__init__()
        self.ln1 = nn.LayerNorm(d_model)
        self.attn = CausalSelfAttention(d_model, n_heads, dropout)
        self.ln2 = nn.LayerNorm(d_model)
        self.mlp = nn.Sequential(nn.Linear(d_model, d_ff), nn.GELU(), nn.Linear(d_ff, d_model), nn.Dropout(dropout))

    def forward(self, x: torch.Tensor, cache: KVCache | None = None, layer: int = 0) -> torch.Tensor:
        """(B, T, d) -> (B, T, d); see :meth:`CausalSelfAttention.forward` for the cache."""
        x = x + self.attn(self.ln1(x), cache, layer)
        return x + self.mlp(self.ln2(x))


class CodeTransformer(nn.Module):
    """Autoregressive prior over a k^3 grid of codebook indices, conditioned per cell.

    See the module docstring for shapes and the step input. ``START = n_codes`` is the token
    index of the start token.
    """

    def __init__(self, config: TransformerConfig | None = None, **overrides):
        super().__init__()
        cfg = config or TransformerConfig()
        if overrides:
            cfg = TransformerConfig(**{**cfg.to_dict(), **overrides})
        self.config = cfg
        self.n_codes, self.n_cells = cfg.n_codes, cfg.cells ** 3
        self.start_token = cfg.n_codes
        pe = cond_lib.fourier_features(cond_lib.cell_positions(cfg.cells), cfg.pe_freqs)  # (M, P)
        self.register_buffer("cell_pe", pe, persistent=False)
        pe_dim = pe.shape[1]
        self.start_pe = nn.Parameter(torch.zeros(pe_dim))
        self.token_emb = nn.Embedding(cfg.n_codes + 1, cfg.token_dim)
        self.pose_in_dim = cond_lib.fourier_dim(cfg.n_joints, cfg.pose_freqs)
        self.pose_proj = nn.Linear(self.pose_in_dim, cfg.pose_dim)
        self.category_emb = nn.Embedding(cfg.n_categories, cfg.category_dim) if cfg.n_categories > 0 else None
        self.cond_dim = cfg.image_channels + cfg.pose_dim + (cfg.category_dim if cfg.n_categories > 0 else 0)
        self.cell_head = None
        if cfg.cell_head:
            self.cell_head = nn.Sequential(nn.Linear(self.cond_dim + pe_dim, cfg.d_ff), nn.GELU(),
                                           nn.Linear(cfg.d_ff, cfg.n_codes))
        self.in_proj = nn.Linear(cfg.token_dim + 2 * pe_dim + self.cond_dim, cfg.d_model)
        self.in_drop = nn.Dropout(cfg.dropout)
        self.blocks = nn.ModuleList(Block(cfg.d_model, cfg.n_heads, cfg.d_ff, cfg.dropout) for _ in range(cfg.n_layers))
        self.ln_f = nn.LayerNorm(cfg.d_model)
        self.head = nn.Linear(cfg.d_model, cfg.n_codes)
        self.apply(self._init)

    @staticmethod
    def _init(module):
        if isinstance(module, nn.Linear):
            nn.init.normal_(module.weight, std=0.02)
            if module.bias is not None:
                nn.init.zeros_(module.bias)
        elif isinstance(module, nn.Embedding):
            nn.init.normal_(module.weight, std=0.02)

    # -- conditioning

    def encode_condition(self, image_features: torch.Tensor, pose_features: torch.Tensor,
                         category: torch.Tensor | None = None, keep_pose: torch.Tensor | None = None,
                         keep_category: torch.Tensor | None = None) -> torch.Tensor:
        """Per-cell condition: [image features | linear layer on the pose Fourier features
        | category embedding (models with n_categories > 0)].

        Args:
            image_features: (B, M, C) (:func:`hoi_pipeline.reconstruction.conditioning.sample_cell_features`).
            pose_features: (B, M, J * (2 pose_freqs + 1)) (:func:`hoi_pipeline.reconstruction.conditioning.pose_features`).
            category: (B,) int64 category ids in [0, n_categories); required iff the model has
                categories.
            keep_pose, keep_category: (B,) bool or None (all kept): conditioning dropout in
                training; an object whose flag is False gets zero pose features (before the linear
                layer) or a zero category embedding, so that its shape has to come from the image.

        Returns:
            cond (B, M, Dc), cell order.
        """
        if keep_pose is not None:
            pose_features = pose_features * keep_pose.to(pose_features.dtype)[:, None, None]
        parts = [image_features, self.pose_proj(pose_features)]
        if self.category_emb is not None:
            if category is None:
                raise ValueError("this model is conditioned on the object category: pass category (B,)")
            emb = self.category_emb(torch.as_tensor(category, dtype=torch.long, device=image_features.device))
            if keep_category is not None:
                emb = emb * keep_category.to(emb.dtype)[:, None]
            parts.append(emb[:, None].expand(-1, image_features.shape[1], -1))
        elif category is not None:
            raise ValueError("this model has no category embedding (n_categories = 0); pass category=None")
        return torch.cat(parts, -1)

    def cell_logits(self, cond: torch.Tensor) -> torch.Tensor:
        """The auxiliary per-cell head: cond (B, M, Dc) cell order -> logits (B, M, N), each cell
        from its own condition and positional encoding only."""
        if self.cell_head is None:
            raise ValueError("this model has no cell head (TransformerConfig.cell_head is False)")
        pe = self.cell_pe.expand(cond.shape[0], -1, -1)
        return self.cell_head(torch.cat([cond, pe], -1))

    def cell_loss(self, codes: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Cross-entropy (mean over B x M) of the cell head against codes (B, M), cell order."""
        logits = self.cell_logits(cond)
        return F.cross_entropy(logits.reshape(-1, self.n_codes), codes.reshape(-1))

    # -- shared input construction

    def _step_inputs(self, prev_tokens, cur_cells, next_cells, cond_next) -> torch.Tensor:
        """(B, T) previous tokens, (B, T) current cells (-1 = start), (B, T) next cells,
        (B, T, Dc) conditions of the next cells -> (B, T, d_model)."""
        pe_cur = torch.where((cur_cells >= 0)[..., None], self.cell_pe[cur_cells.clamp_min(0)], self.start_pe)
        x = torch.cat([self.token_emb(prev_tokens), pe_cur, self.cell_pe[next_cells], cond_next], -1)
        return self.in_drop(self.in_proj(x))

    def _check(self, order, cond):
        if order.shape[1] != self.n_cells:
            raise ValueError(f"order has {order.shape[1]} cells; the model has k^3 = {self.n_cells}")
        if cond.shape[1:] != (self.n_cells, self.cond_dim):
            raise ValueError(f"cond is {tuple(cond.shape)}; expected (B, {self.n_cells}, {self.cond_dim})")

    # -- full pass

    def forward(self, tokens: torch.Tensor, order: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Teacher-forcing pass over the first T steps.

        Args:
            tokens: (B, T) codes in generation order (T <= M). Row t of the output does not
                depend on tokens[:, t:] (so tokens[:, T - 1] may be a placeholder when only the
                last row is wanted).
            order: (B, M) generation order.
            cond: (B, M, Dc) per-cell conditions, cell order.

        Returns:
            logits (B, T, N).
        """
        self._check(order, cond)
        B, T = tokens.shape
        start_tok = torch.full((B, 1), self.start_token, dtype=tokens.dtype, device=tokens.device)
        prev = torch.cat([start_tok, tokens[:, :T - 1]], 1)
        cur = torch.cat([torch.full_like(order[:, :1], -1), order[:, :T - 1]], 1)
        nxt = order[:, :T]
        cond_next = torch.gather(cond, 1, nxt[..., None].expand(-1, -1, cond.shape[-1]))
        x = self._step_inputs(prev, cur, nxt, cond_next)
        for block in self.blocks:
            x = block(x)
        return self.head(self.ln_f(x))

    def loss(self, codes: torch.Tensor, order: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Teacher-forcing cross-entropy (mean over B x M) of codes (B, M) in CELL order."""
        tokens = cond_lib.to_generation_order(codes, order)
        logits = self(tokens, order, cond)
        return F.cross_entropy(logits.reshape(-1, self.n_codes), tokens.reshape(-1))

    # -- incremental pass

    def new_cache(self, batch: int, dtype=None, device=None) -> KVCache:
        """An empty KV cache for ``batch`` sequences of up to M steps."""
        ref = self.head.weight
        return KVCache(len(self.blocks), batch, self.config.n_heads, self.n_cells,
                       self.config.d_model // self.config.n_heads, dtype or ref.dtype, device or ref.device)

    def step(self, prev_token: torch.Tensor | None, order: torch.Tensor, cond: torch.Tensor,
             cache: KVCache) -> torch.Tensor:
        """One incremental step at t = cache.length: logits for cell order[:, t].

        Args:
            prev_token: (B,) code chosen at step t - 1 (ignored, may be None, at t = 0).
            order: (B, M) generation order; cond: (B, M, Dc) per-cell conditions.
            cache: this sequence batch's cache; its keys/values gain position t and its length
                becomes t + 1.

        Returns:
            logits (B, N), equal (up to float rounding) to row t of :meth:`forward`.
        """
        t = cache.length
        B = order.shape[0]
        if t >= min(cache.max_len, order.shape[1]):
            raise ValueError(f"KV cache already holds all {t} steps of the sequence; start a new cache")
        if t == 0:
            # Everything of the step inputs but the previous token, for all M steps at once: the
            # same numbers the per-step gathers give, so in_proj sees the same input as in forward.
            cur = torch.cat([torch.full_like(order[:, :1], -1), order[:, :-1]], 1)
            cond_next = torch.gather(cond, 1, order[..., None].expand(-1, -1, cond.shape[-1]))
            pe_cur = torch.where((cur >= 0)[..., None], self.cell_pe[cur.clamp_min(0)], self.start_pe)
            cache.inputs = torch.cat([pe_cur, self.cell_pe[order], cond_next], -1)  # (B, M, 2 P + Dc)
            prev = torch.full((B, 1), self.start_token, dtype=torch.long, device=order.device)
        else:
            prev = prev_token.reshape(B, 1)
        x = self.in_drop(self.in_proj(torch.cat([self.token_emb(prev), cache.inputs[:, t:t + 1]], -1)))  # (B, 1, d)
        for i, block in enumerate(self.blocks):
            x = block(x, cache, i)
        cache.length = t + 1
        return self.head(self.ln_f(x))[:, 0]


# ----------------------------------------------------------------------------- the full model


class HOICodeModel(nn.Module):
    """Image CNN + code transformer: what the train_decoder stage trains.

    Args:
        transformer: TransformerConfig (its image_channels must equal the CNN's out_channels).
        cnn_widths, cnn_blocks: :class:`ImageEncoder` stages.
        feature_samples: n, bilinear samples per side of each cell's projected rectangle.
        pose_scale: metres mapped to 1 before the distance Fourier features.
        padding: code/SDF cube side / largest box side (the shape prior's padding).
    """

    def __init__(self, transformer: TransformerConfig | None = None, cnn_widths=(32, 64, 128), cnn_blocks: int = 1,
                 feature_samples: int = 3, pose_scale: float = 1.0, padding: float = 1.1):
        super().__init__()
        self.transformer = CodeTransformer(transformer)
        cfg = self.transformer.config
        self.image_encoder = ImageEncoder(cnn_widths, cnn_blocks, cfg.image_channels)
        self.feature_samples, self.pose_scale, self.padding = int(feature_samples), float(pose_scale), float(padding)

    def condition(self, images, K, centre, rotation, dims, joints, image_index=None, category=None,
                  zero_pose: bool = False, keep_pose=None, keep_category=None) -> torch.Tensor:
        """Per-cell conditions of objects; the CNN runs once per image.

        Args:
            images: (I, 3, H, W) float in [0, 1].
            K: (B, 3, 3) intrinsics of each object's image at this resolution, pixels.
            centre, rotation, dims: (B, 3), (B, 3, 3), (B, 3) object boxes, camera frame, metres.
            joints: (B, J, 3) body joints, camera frame, metres.
            image_index: (B,) int64 image of each object (default: object b is in image b).
            category: (B,) int64 object categories (models with n_categories > 0 only).
            zero_pose: the joint-distance features set to zero (bench/conditioning.py's ablation).
            keep_pose, keep_category: (B,) bool, conditioning dropout (:meth:`CodeTransformer.encode_condition`).

        Returns:
            cond (B, M, Dc) cell order.
        """
        fmap = self.image_encoder(images)
        if image_index is not None:
            fmap = fmap[image_index]
        dtype = fmap.dtype
        centre, rotation, dims, joints, K = (torch.as_tensor(a, dtype=dtype, device=fmap.device)
                                             for a in (centre, rotation, dims, joints, K))
        side = cond_lib.cube_side(dims, self.padding)
        img, pose = cond_lib.object_conditions(
            fmap, (images.shape[-1], images.shape[-2]), K, centre, rotation, side, self.transformer.config.cells,
            joints, self.feature_samples, self.transformer.config.pose_freqs, self.pose_scale)
        return self.transformer.encode_condition(img, torch.zeros_like(pose) if zero_pose else pose, category,
                                                 keep_pose, keep_category)

    def forward(self, tokens, order, cond):
        """See :meth:`CodeTransformer.forward`."""
        return self.transformer(tokens, order, cond)
