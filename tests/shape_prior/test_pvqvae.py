import pytest
import torch

from hoi_pipeline.shape_prior.pvqvae import PVQVAE, PVQVAEConfig, VectorQuantizer

SMALL = dict(resolution=16, cells=8, n_codes=16, code_dim=8, enc_width=16, dec_channels=8, dec_blocks=1,
             mlp_hidden=16)


def model(**kw) -> PVQVAE:
    torch.manual_seed(0)
    return PVQVAE(PVQVAEConfig(**{**SMALL, **kw}))


@pytest.mark.parametrize("encoder", ["mlp", "conv"])
def test_shapes_and_cells_are_encoded_independently(encoder):
    m = model(encoder=encoder).eval()
    x = torch.rand(2, 1, 16, 16, 16) * 2 - 1
    z = m.encode(x)
    assert z.shape == (2, 8, 8, 8, 8)
    # Change the voxels of cell (3, 5, 1) only (cells of 2^3 voxels): only its vector moves.
    y = x.clone()
    y[0, 0, 6:8, 10:12, 2:4] = -y[0, 0, 6:8, 10:12, 2:4]
    changed = (m.encode(y) - z).abs().amax(1) > 1e-6  # (B, k, k, k)
    assert changed[0, 3, 5, 1] and changed.sum() == 1


def test_bad_configs_are_refused():
    with pytest.raises(ValueError, match="power of two"):
        PVQVAE(PVQVAEConfig(**{**SMALL, "resolution": 24}))
    with pytest.raises(ValueError, match="encoder"):
        PVQVAE(PVQVAEConfig(**{**SMALL, "encoder": "transformer"}))


def test_quantiser_picks_the_nearest_entry_and_passes_gradients_straight_through():
    torch.manual_seed(0)
    vq = VectorQuantizer(n_codes=10, dim=4, beta=0.25)
    z = torch.randn(3, 4, 2, 2, 2, requires_grad=True)
    q, codes, loss = vq(z)
    assert codes.shape == (3, 2, 2, 2) and codes.dtype == torch.int64
    assert codes.min() >= 0 and codes.max() < 10
    flat = z.detach().permute(0, 2, 3, 4, 1).reshape(-1, 4)
    brute = torch.cdist(flat, vq.codebook.detach()).argmin(1)
    assert torch.equal(codes.flatten(), brute)
    # Forward value: the codebook vectors; backward: the identity onto z.
    torch.testing.assert_close(q.detach(), vq.lookup(codes).detach())
    weights = torch.randn_like(q)
    (q * weights).sum().backward(retain_graph=True)
    torch.testing.assert_close(z.grad, weights)
    # The codebook learns from the codebook loss, the encoder from the commitment term.
    z.grad = None
    loss.backward()
    assert vq.codebook.grad.abs().sum() > 0 and z.grad.abs().sum() > 0


def test_usage_counts_and_dead_code_restart():
    vq = VectorQuantizer(n_codes=8, dim=2)
    with torch.no_grad():
        vq.codebook.copy_(torch.tensor([[0.0, 0.0]] + [[100.0 + i, 100.0] for i in range(7)]))
    data = torch.randn(64, 2) * 0.1 + torch.tensor([5.0, -5.0])
    z = data.reshape(1, 4, 4, 4, 2).permute(0, 4, 1, 2, 3)  # 64 cells, all nearest to entry 0
    vq.train()
    vq(z)
    assert vq.usage[0] == 64 and vq.usage[1:].sum() == 0
    n = vq.restart_dead(data, torch.Generator().manual_seed(0))
    assert n == 7 and vq.usage.sum() == 0
    torch.testing.assert_close(vq.codebook[0].detach(), torch.zeros(2))
    # Restarted entries sit on the data now, so they win cells.
    assert (vq.codebook[1:] - torch.tensor([5.0, -5.0])).norm(dim=1).max() < 1.0
    _, codes, _ = vq(z)
    assert len(torch.unique(codes)) > 1


def test_kmeans_init_finds_separated_clusters():
    gen = torch.Generator().manual_seed(0)
    centres = torch.tensor([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    data = torch.cat([c + 0.1 * torch.randn(50, 2, generator=gen) for c in centres])
    vq = VectorQuantizer(n_codes=4, dim=2)
    vq.kmeans_init(data, gen)
    assert bool(vq.initialised)
    distances = torch.cdist(centres, vq.codebook.detach())
    assert distances.amin(1).max() < 0.1  # every cluster got its own entry


def test_decoder_grid_equals_points_and_is_continuous_across_cell_borders():
    m = model(fourier=2, dec_upsample=1).eval()
    q = torch.randn(1, 8, 8, 8, 8)
    grid = m.decode_grid(q, 16, chunk=1000)
    assert grid.shape == (1, 16, 16, 16)
    c = (torch.arange(16) + 0.5) / 8 - 1
    pts = torch.stack(torch.meshgrid(c, c, c, indexing="ij"), -1).reshape(1, -1, 3)
    torch.testing.assert_close(grid.reshape(1, -1), m.decode_points(q, pts))
    # Index order: grid[i, j, k] is the point (x_i, y_j, z_k).
    one = m.decode_points(q, torch.tensor([[[c[3], c[5], c[11]]]]))
    torch.testing.assert_close(grid[0, 3, 5, 11], one[0, 0])
    # Feature-cell border at u = 0.125 (G = 16 cells over [-1, 1]): no jump.
    eps = 1e-4
    border = torch.tensor([[[0.125 - eps, 0.3, -0.2], [0.125 + eps, 0.3, -0.2]]])
    a, b = m.decode_points(q, border)[0]
    assert abs(a - b) < 1e-2


def test_encode_decode_round_trip_shapes_and_codes_in_range():
    m = model().eval()
    x = torch.rand(3, 1, 16, 16, 16) * 2 - 1
    codes = m.encode_codes(x)
    assert codes.shape == (3, 8, 8, 8) and codes.min() >= 0 and codes.max() < 16
    assert m.decode_codes(codes).shape == (3, 16, 16, 16)
    assert m.decode_codes(codes, resolution=24).shape == (3, 24, 24, 24)
    # The training pass agrees with encode -> quantise -> decode.
    pts = torch.rand(3, 50, 3) * 2 - 1
    sdf, codes2, _ = m(x, pts)
    assert torch.equal(codes, codes2)
    torch.testing.assert_close(sdf, m.decode_points(m.quantizer.lookup(codes), pts))


@pytest.mark.parametrize("kw, resolution", [(dict(fourier=2, dec_upsample=1), 16), (dict(fourier=2, dec_upsample=1), 13),
                                            (dict(fourier=0, dec_upsample=0), 20), (dict(fourier=3, mlp_layers=3), 7),
                                            (dict(fourier=1, mlp_layers=1, dec_upsample=1), 40)])
def test_decode_grid_equals_the_point_query_at_the_voxel_centres(kw, resolution):
    """decode_grid's regular-grid evaluation (first layer folded before the interpolation,
    Fourier part per axis, slabs) gives the field of ImplicitDecoder.query at the voxel centres,
    for resolutions above, below and off multiples of the feature grid's, any slab size."""
    m = model(**kw).eval()
    q = torch.randn(3, 8, 8, 8, 8, generator=torch.Generator().manual_seed(1))
    ref = m.decode_grid_by_points(q, resolution)
    for chunk in (1, 700, 1 << 20):
        torch.testing.assert_close(m.decode_grid(q, resolution, chunk=chunk), ref, rtol=0, atol=2e-6)
