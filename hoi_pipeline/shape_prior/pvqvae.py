"""Patch-wise VQ-VAE (PVQ-VAE, after AutoSDF) over truncated SDF grids: nn.Modules only.

Shapes (B batch, R grid resolution, k cells per axis, p = R / k voxels per cell side,
D code dimension, N codebook entries, C decoder channels, G = k * 2^upsample decoder feature
grid, P query points):

    x       (B, 1, R, R, R)  SDF divided by the truncation tau, so in [-1, 1]; [i, j, k] <-> (x, y, z)
    z       (B, D, k, k, k)  one vector per cell, each cell encoded from its own p^3 voxels only
    codes   (B, k, k, k)     int64 codebook indices in [0, N)
    q       (B, D, k, k, k)  codebook vectors (straight-through: gradients reach z)
    points  (B, P, 3)        query points in grid coordinates: the grid cube is [-1, 1]^3, so a
                             point at normalised position p_n sits at u = p_n / (side / 2)
    sdf     (B, P)           predicted SDF / tau at the points (not clamped)

The decoder is implicit so that training is cheap on a CPU: a few 3D convolutions over the
k^3 latent grid (optionally one x2 transposed-conv upsampling), then a small MLP evaluated at
query points on [trilinearly interpolated features | Fourier features of the point's position
inside its feature cell]. The Fourier features use whole multiples of the cell frequency, so
they are periodic in the cell: continuous across cell borders and equivariant to shifts by a
whole cell, like the convolutions. Training evaluates it at a few thousand points per shape
instead of decoding every voxel.

Nothing here reads files or touches global state: randomness comes from generators passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class PVQVAEConfig:
    """Architecture of the PVQ-VAE.

    resolution: R, voxels per axis of the input grid.
    cells: k, cells per axis (R must be a multiple of k and R / k a power of two).
    n_codes: N, codebook entries.
    code_dim: D, codebook vector size.
    encoder: 'mlp' (the cell's p^3 values flattened through an MLP of width enc_width: cheap
        on a CPU, fine for small cells) or 'conv' (a CNN with log2(p) stride-2 convolutions,
        enc_width channels first, doubled at each, at most 8x: AutoSDF's kind, for 8^3 cells).
    enc_width: see encoder.
    dec_channels: C, channels of the decoder's latent-grid convolutions.
    dec_blocks: residual conv blocks on the latent grid.
    dec_upsample: x2 transposed-conv upsamplings of the latent grid (0 or 1 are sensible).
    mlp_hidden, mlp_layers: the point MLP's width and number of hidden layers.
    fourier: frequencies m = 1..fourier of the in-cell Fourier features (0 disables them).
    beta: commitment loss weight.
    tau: the SDF truncation (normalised units) the grids were made with; the model's input and
        output are SDF / tau, and the library's wrappers use it to convert.
    """

    resolution: int = 32
    cells: int = 8
    n_codes: int = 256
    code_dim: int = 64
    encoder: str = "mlp"
    enc_width: int = 256
    dec_channels: int = 64
    dec_blocks: int = 2
    dec_upsample: int = 1
    mlp_hidden: int = 64
    mlp_layers: int = 2
    fourier: int = 2
    beta: float = 0.25
    tau: float = 0.1

    @property
    def patch(self) -> int:
        return self.resolution // self.cells

    def check(self) -> None:
        p = self.patch
        if self.resolution % self.cells or p < 1 or p & (p - 1):
            raise ValueError(f"resolution {self.resolution} must be cells ({self.cells}) x a power of two")
        if self.encoder not in ("mlp", "conv"):
            raise ValueError(f"encoder must be 'mlp' or 'conv', not {self.encoder!r}")


def _groups(channels: int) -> int:
    for g in (32, 16, 8, 4, 2, 1):
        if channels % g == 0 and channels // g >= 2:
            return g
    return 1


class PatchEncoder(nn.Module):
    """(B, 1, R, R, R) -> (B, D, k, k, k): every p^3 cell is encoded on its own.

    The grid is cut into B * k^3 patches that pass through one network; no information
    crosses cell borders. 'mlp': the p^3 values flattened, two hidden layers of enc_width.
    'conv': a small CNN (replicate padding, so a patch's border is not read as a surface),
    log2(p) stride-2 convolutions take p^3 to 1^3, and a linear layer gives the D-vector.
    """

    def __init__(self, cfg: PVQVAEConfig):
        super().__init__()
        self.k, self.p = cfg.cells, cfg.patch
        w = cfg.enc_width
        if cfg.encoder == "mlp":
            self.net = nn.Sequential(nn.Flatten(1), nn.Linear(self.p**3, w), nn.SiLU(), nn.Linear(w, w),
                                     nn.LayerNorm(w), nn.SiLU())
            self.head = nn.Linear(w, cfg.code_dim)
            return
        layers: list[nn.Module] = [nn.Conv3d(1, w, 3, padding=1, padding_mode="replicate"), nn.SiLU()]
        size, c = self.p, w
        while size > 1:
            c_out = min(2 * c, 8 * w)
            layers += [nn.Conv3d(c, c_out, 3, stride=2, padding=1, padding_mode="replicate"),
                       nn.GroupNorm(_groups(c_out), c_out), nn.SiLU()]
            size, c = (size + 1) // 2, c_out
        self.net = nn.Sequential(*layers)
        self.head = nn.Linear(c, cfg.code_dim)

    def patches(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 1, R, R, R) -> (B * k^3, 1, p, p, p), cells in (i, j, k) row-major order."""
        b, k, p = x.shape[0], self.k, self.p
        x = x.reshape(b, 1, k, p, k, p, k, p).permute(0, 2, 4, 6, 1, 3, 5, 7)
        return x.reshape(b * k**3, 1, p, p, p)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, k = x.shape[0], self.k
        h = self.net(self.patches(x)).flatten(1)
        z = self.head(h)  # (B k^3, D)
        return z.reshape(b, k, k, k, -1).permute(0, 4, 1, 2, 3).contiguous()


class VectorQuantizer(nn.Module):
    """Nearest-codebook-entry quantisation with the straight-through estimator.

    Loss = ||sg(z) - q||^2 (codebook) + beta ||z - sg(q)||^2 (commitment), means over elements.
    In training mode it counts how often each entry was chosen (``usage``, since the last
    :meth:`restart_dead`), so that the training loop can restart entries nobody uses:
    collapsed codebooks are the known failure of VQ-VAEs trained from scratch.
    """

    def __init__(self, n_codes: int, dim: int, beta: float = 0.25):
        super().__init__()
        self.n_codes, self.dim, self.beta = n_codes, dim, beta
        self.codebook = nn.Parameter(torch.empty(n_codes, dim).uniform_(-1.0 / n_codes, 1.0 / n_codes))
        self.register_buffer("usage", torch.zeros(n_codes))
        self.register_buffer("initialised", torch.tensor(False))

    @staticmethod
    def flatten(z: torch.Tensor) -> torch.Tensor:
        """(B, D, k, k, k) -> (B k^3, D), cells in row-major order."""
        return z.permute(0, 2, 3, 4, 1).reshape(-1, z.shape[1])

    def nearest(self, flat: torch.Tensor) -> torch.Tensor:
        """(M, D) -> (M,) int64 index of the nearest entry (squared L2)."""
        cb = self.codebook
        d = (flat.pow(2).sum(1, keepdim=True) - 2 * flat @ cb.t() + cb.pow(2).sum(1)[None])
        return d.argmin(1)

    def lookup(self, codes: torch.Tensor) -> torch.Tensor:
        """(B, k, k, k) int indices -> (B, D, k, k, k) codebook vectors."""
        return self.codebook[codes].permute(0, 4, 1, 2, 3).contiguous()

    def forward(self, z: torch.Tensor):
        """z (B, D, k, k, k) -> (q_st (B, D, k, k, k), codes (B, k, k, k), loss scalar)."""
        b, _, k = z.shape[:3]
        flat = self.flatten(z)
        idx = self.nearest(flat.detach())
        q = self.codebook[idx]
        loss = F.mse_loss(q, flat.detach()) + self.beta * F.mse_loss(flat, q.detach())
        if self.training:
            self.usage += torch.bincount(idx, minlength=self.n_codes).to(self.usage)
        q_st = flat + (q - flat).detach()
        q_st = q_st.reshape(b, k, k, k, -1).permute(0, 4, 1, 2, 3).contiguous()
        return q_st, idx.reshape(b, k, k, k), loss

    @torch.no_grad()
    def kmeans_init(self, flat: torch.Tensor, generator: torch.Generator, iters: int = 10) -> None:
        """Set the codebook to k-means centres of encoder outputs ``flat`` (M, D).

        Seeds by k-means++ (each next seed drawn with probability proportional to the squared
        distance to the nearest seed so far), so identical vectors (the many empty cells) get
        one centre rather than many; then Lloyd iterations. Entries left without members keep
        their seed.
        """
        flat = flat.detach().to(self.codebook)
        n = self.n_codes
        m = flat.shape[0]
        dev = flat.device
        first = torch.randint(m, (1,), generator=generator, device=generator.device).to(dev)
        centres = [flat[first]]
        d2 = (flat - centres[0]).pow(2).sum(1)
        for _ in range(1, n):
            total = d2.sum()
            if total <= 0:
                pick = torch.randint(m, (1,), generator=generator, device=generator.device).to(dev)
            else:
                pick = torch.multinomial((d2 / total).to(generator.device), 1, generator=generator).to(dev)
            c = flat[pick]
            centres.append(c)
            d2 = torch.minimum(d2, (flat - c).pow(2).sum(1))
        cb = torch.cat(centres)
        for _ in range(iters):
            assign = _nearest(flat, cb)
            sums = torch.zeros_like(cb).index_add_(0, assign, flat)
            counts = torch.bincount(assign, minlength=n).to(cb)
            has = counts > 0
            cb[has] = sums[has] / counts[has, None]
        self.codebook.data.copy_(cb)
        self.initialised.fill_(True)
        self.usage.zero_()

    @torch.no_grad()
    def restart_dead(self, flat: torch.Tensor, generator: torch.Generator, min_usage: float = 1.0) -> int:
        """Move entries chosen fewer than ``min_usage`` times since the last call onto encoder
        outputs of ``flat`` (M, D), drawn with probability proportional to their squared
        distance to the nearest live entry (badly served vectors first), plus a little noise.

        Returns the number of restarted entries; resets the usage counts.
        """
        dead = torch.nonzero(self.usage < min_usage).flatten()
        n_dead = int(dead.numel())
        if n_dead:
            flat = flat.detach().to(self.codebook)
            live = self.codebook[self.usage >= min_usage]
            if live.numel():
                d2 = (flat.pow(2).sum(1, keepdim=True) - 2 * flat @ live.t() + live.pow(2).sum(1)[None]).amin(1)
                d2 = d2.clamp_min(0)
            else:
                d2 = torch.ones(flat.shape[0], device=flat.device)
            w = d2 + 1e-12
            picks = torch.multinomial((w / w.sum()).to(generator.device), n_dead,
                                      replacement=n_dead > flat.shape[0], generator=generator).to(flat.device)
            scale = flat.std(0, keepdim=True).clamp_min(1e-6)
            noise = torch.randn(n_dead, self.dim, generator=generator, device=generator.device).to(flat.device)
            self.codebook.data[dead] = flat[picks] + 0.01 * scale * noise
        self.usage.zero_()
        return n_dead


def _nearest(flat: torch.Tensor, cb: torch.Tensor) -> torch.Tensor:
    return (flat.pow(2).sum(1, keepdim=True) - 2 * flat @ cb.t() + cb.pow(2).sum(1)[None]).argmin(1)


class _ResBlock(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.body = nn.Sequential(nn.GroupNorm(_groups(c), c), nn.SiLU(), nn.Conv3d(c, c, 3, padding=1),
                                  nn.GroupNorm(_groups(c), c), nn.SiLU(), nn.Conv3d(c, c, 3, padding=1))

    def forward(self, x):
        return x + self.body(x)


class ImplicitDecoder(nn.Module):
    """Decodes the whole latent grid jointly, then the SDF at any query point.

    ``features(q)``: (B, D, k, k, k) -> (B, C, G, G, G) by convolutions over the latent grid.
    ``query(feats, points)``: (B, C, G, G, G), (B, P, 3) grid coordinates -> (B, P) SDF / tau.
    """

    def __init__(self, cfg: PVQVAEConfig):
        super().__init__()
        c = cfg.dec_channels
        layers: list[nn.Module] = [nn.Conv3d(cfg.code_dim, c, 3, padding=1)]
        layers += [_ResBlock(c) for _ in range(cfg.dec_blocks)]
        for _ in range(cfg.dec_upsample):
            layers += [nn.GroupNorm(_groups(c), c), nn.SiLU(), nn.ConvTranspose3d(c, c, 4, stride=2, padding=1)]
        self.grid_net = nn.Sequential(*layers)
        self.grid_size = cfg.cells * 2**cfg.dec_upsample
        self.n_freq = cfg.fourier
        if self.n_freq:
            self.register_buffer("freqs", 2 * math.pi * torch.arange(1, self.n_freq + 1, dtype=torch.float32))
        dims = [c + 6 * self.n_freq] + [cfg.mlp_hidden] * cfg.mlp_layers
        mlp: list[nn.Module] = []
        for a, b in zip(dims[:-1], dims[1:]):
            mlp += [nn.Linear(a, b), nn.SiLU()]
        mlp.append(nn.Linear(dims[-1], 1))
        self.mlp = nn.Sequential(*mlp)

    def features(self, q: torch.Tensor) -> torch.Tensor:
        return self.grid_net(q)

    def query(self, feats: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        b, p = points.shape[:2]
        # grid_sample's last coordinate indexes the last (W) axis: our axes are (x, y, z).
        grid = points.flip(-1).reshape(b, p, 1, 1, 3).to(feats.dtype)
        f = F.grid_sample(feats, grid, mode="bilinear", padding_mode="border", align_corners=False)
        f = f.reshape(b, feats.shape[1], p).transpose(1, 2)  # (B, P, C)
        if self.n_freq:
            cell = (points.to(feats.dtype) + 1.0) * (self.grid_size / 2.0)  # feature-cell units
            ang = cell[..., None] * self.freqs  # (B, P, 3, M)
            f = torch.cat([f, torch.sin(ang).flatten(2), torch.cos(ang).flatten(2)], dim=-1)
        return self.mlp(f).squeeze(-1)


class PVQVAE(nn.Module):
    """Patch encoder + vector quantiser + implicit decoder (shapes in the module docstring)."""

    def __init__(self, cfg: PVQVAEConfig):
        super().__init__()
        cfg.check()
        self.cfg = cfg
        self.encoder = PatchEncoder(cfg)
        self.quantizer = VectorQuantizer(cfg.n_codes, cfg.code_dim, cfg.beta)
        self.decoder = ImplicitDecoder(cfg)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 1, R, R, R) -> z (B, D, k, k, k), before quantisation."""
        return self.encoder(x)

    def quantize(self, z: torch.Tensor):
        """z -> (q_st, codes, vq loss); see :class:`VectorQuantizer`."""
        return self.quantizer(z)

    def decode_points(self, q: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """q (B, D, k, k, k), points (B, P, 3) grid coordinates -> (B, P) SDF / tau."""
        return self.decoder.query(self.decoder.features(q), points)

    def forward(self, x: torch.Tensor, points: torch.Tensor):
        """Training pass: x (B, 1, R, R, R), points (B, P, 3) -> (sdf (B, P), codes, vq loss)."""
        q, codes, vq_loss = self.quantize(self.encode(x))
        return self.decode_points(q, points), codes, vq_loss

    @torch.no_grad()
    def encode_codes(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 1, R, R, R) -> (B, k, k, k) int64 codebook indices."""
        z = self.encode(x)
        b, _, k = z.shape[:3]
        return self.quantizer.nearest(self.quantizer.flatten(z)).reshape(b, k, k, k)

    @torch.no_grad()
    def decode_grid(self, q: torch.Tensor, resolution: int, chunk: int = 8192) -> torch.Tensor:
        """q (B, D, k, k, k) -> (B, R', R', R') SDF / tau at the voxel centres of an R'^3 grid
        spanning the same cube (R' = ``resolution``, any size).

        The field of :meth:`ImplicitDecoder.query` at those points (equal up to float rounding:
        :meth:`decode_grid_by_points` is the reference, tests/shape_prior/test_pvqvae.py),
        computed the way a regular grid allows. The point MLP's first layer is linear in the
        interpolated features, so its feature part is applied once on the G^3 feature grid and
        that is interpolated (trilinear, the weights ``grid_sample`` gives the voxel centres,
        border included: x by hand, then (y, z) by ``F.interpolate``); its Fourier part, the same
        for every grid and a sum of one term per axis, is added per slab. The grid is evaluated in slabs of x
        rows of about ``chunk`` points over the B grids, points first, so that the hidden
        activations (chunk x hidden floats) stay in a core's cache: on the CPU the MLP is bound
        by memory traffic, not arithmetic.
        """
        dec = self.decoder
        # channels-last: the convolutions run 1.1x faster, and the points-first MLP reads it as is
        feats = dec.features(q.contiguous(memory_format=torch.channels_last_3d))  # (B, C, G, G, G)
        b, c, g = feats.shape[0], feats.shape[1], feats.shape[2]
        r, plane = int(resolution), int(resolution) ** 2
        linears = [m for m in dec.mlp if isinstance(m, nn.Linear)]
        first, hidden = linears[0], linears[0].out_features
        centres = (torch.arange(r, device=q.device, dtype=feats.dtype) + 0.5) * (2.0 / r) - 1.0
        # The Fourier features of a point are per axis, so the first layer's Fourier part is a sum
        # of one (R', hidden) term per axis: the term of x per slab, (bias + y + z) per (y, z) plane.
        per_axis = [feats.new_zeros(r, hidden) for _ in range(3)]
        if dec.n_freq:
            ang = (centres + 1.0)[:, None] * (dec.grid_size / 2.0) * dec.freqs  # (R', n_freq)
            f, w_pe = dec.n_freq, first.weight[:, c:]  # pe columns: sin (x, y, z) x n_freq, then cos
            per_axis = [torch.sin(ang) @ w_pe[:, a * f:(a + 1) * f].t()
                        + torch.cos(ang) @ w_pe[:, (3 + a) * f:(4 + a) * f].t() for a in range(3)]
        plane_term = (first.bias + per_axis[1][:, None] + per_axis[2][None]).reshape(plane, hidden)
        proj = F.linear(feats.permute(0, 2, 3, 4, 1), first.weight[:, :c])  # (B, G, G, G, hidden)
        # grid_sample's source coordinate of each voxel centre along an axis, border-clamped
        src = (((centres + 1.0) * g - 1.0) / 2.0).clamp(0, g - 1)
        i0 = src.floor().long()
        i1 = (i0 + 1).clamp(max=g - 1)
        w1 = (src - i0)[:, None, None, None]
        out = torch.empty(b, r, plane, dtype=feats.dtype, device=q.device)
        rows = max(1, chunk // (b * plane))
        for s in range(0, r, rows):
            e = min(r, s + rows)
            px = torch.lerp(proj[:, i0[s:e]], proj[:, i1[s:e]], w1[s:e])  # (B, rows, G, G, hidden)
            up = F.interpolate(px.reshape(-1, g, g, hidden).permute(0, 3, 1, 2), size=(r, r), mode="bilinear",
                               align_corners=False)  # (B rows, hidden, R', R') channels last
            h = up.permute(0, 2, 3, 1).reshape(b, (e - s) * plane, hidden)
            term = (per_axis[0][s:e, None] + plane_term).reshape(1, (e - s) * plane, hidden)
            h = F.silu(h.add_(term), inplace=True)
            for layer in linears[1:-1]:
                h = F.silu(layer(h), inplace=True)
            out[:, s:e] = linears[-1](h).reshape(b, e - s, plane)
        return out.reshape(b, r, r, r)

    @torch.no_grad()
    def decode_grid_by_points(self, q: torch.Tensor, resolution: int, chunk: int = 65536) -> torch.Tensor:
        """The reference of :meth:`decode_grid`: :meth:`ImplicitDecoder.query` at the R'^3 voxel
        centres, ``chunk`` points at a time (the tests and bench/decode.py compare the two)."""
        feats = self.decoder.features(q)
        centres = (torch.arange(resolution, device=q.device, dtype=feats.dtype) + 0.5) * (2.0 / resolution) - 1.0
        pts = torch.stack(torch.meshgrid(centres, centres, centres, indexing="ij"), -1).reshape(1, -1, 3)
        out = torch.cat([self.decoder.query(feats, pts[:, s:s + chunk].expand(q.shape[0], -1, -1))
                         for s in range(0, pts.shape[1], chunk)], dim=1)
        return out.reshape(q.shape[0], resolution, resolution, resolution)

    @torch.no_grad()
    def decode_codes(self, codes: torch.Tensor, resolution: int | None = None, chunk: int = 65536) -> torch.Tensor:
        """(B, k, k, k) int indices -> (B, R', R', R') SDF / tau (R' defaults to the config's R)."""
        return self.decode_grid(self.quantizer.lookup(codes.long()), resolution or self.cfg.resolution, chunk)
