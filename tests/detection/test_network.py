"""The Detector nn.Module: documented output shapes, input checks, priors, gradients, rebuild."""

import pytest
import torch

from hoi_pipeline import checkpoints
from hoi_pipeline.detection.network import HUMAN_CHANNELS, HUMAN_SLICES, OBJECT_SLICES, Detector, object_slices

SMALL = dict(input_size=(64, 48), stem=8, widths=(8, 16, 16, 32), head_width=16)


def _input(model, b=2, seed=0):
    w, h = model.input_size
    return torch.randn(b, 5, h, w, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("stem_stride,stride", [(2, 4), (2, 8), (4, 8), (4, 16)])
def test_output_shapes_follow_the_docstring(stem_stride, stride):
    model = Detector(**SMALL, stem_stride=stem_stride, out_stride=stride).eval()
    out = model(_input(model, b=3))
    gh, gw = 48 // stride, 64 // stride
    assert model.grid_size == (gw, gh)
    assert out["heatmap"].shape == (3, 2, gh, gw)
    assert out["human"].shape == (3, HUMAN_CHANNELS, gh, gw)
    assert out["object"].shape == (3, 9 + 3 * 20, gh, gw)
    assert out["category"].shape == (3, 20, gh, gw)


def test_slices_cover_the_regression_channels_without_overlap():
    for slices, n in ((HUMAN_SLICES, HUMAN_CHANNELS), (OBJECT_SLICES, 69), (object_slices(3), 18)):
        covered = sorted(i for s in slices.values() for i in range(s.start, s.stop))
        assert covered == list(range(n))


def test_input_size_not_a_multiple_of_16_works_and_wrong_input_is_refused():
    model = Detector(**{**SMALL, "input_size": (40, 24)}).eval()  # strides 16 / 32 round up
    assert model(_input(model))["heatmap"].shape == (2, 2, 3, 5)
    with pytest.raises(ValueError, match="detector input"):
        model(torch.zeros(1, 3, 24, 40))
    with pytest.raises(ValueError, match="multiples of out_stride"):
        Detector(**{**SMALL, "input_size": (60, 48)})
    with pytest.raises(ValueError, match="out_stride must be 8 or 16"):
        Detector(**SMALL, stem_stride=4, out_stride=4)
    with pytest.raises(ValueError, match="object_mean_dims"):
        Detector(**SMALL, object_mean_dims=((0.1, 0.2, 0.3),))


@pytest.mark.parametrize("shared_head", [False, True])
def test_priors_are_buffers_and_a_checkpoint_rebuilds_the_same_model(tmp_path, shared_head):
    mean = [[0.1 * (i + 1), 0.2, 0.3] for i in range(20)]
    config = dict(SMALL, shared_head=shared_head, human_mean_dims=[0.5, 0.4, 1.7], object_mean_dims=mean,
                  log_depth_mean=2.5)
    model = Detector(**config).eval()
    assert torch.allclose(model.object_mean_dims[3], torch.tensor([0.4, 0.2, 0.3]))
    assert model.log_depth_mean == 2.5
    path = tmp_path / "model.pt"
    checkpoints.save_checkpoint(path, model="Detector", config=config, state=model.state_dict(), history={}, data={})
    again = checkpoints.build(checkpoints.load_checkpoint(path, "Detector"), Detector).eval()
    x = _input(model)
    with torch.no_grad():
        a, b = model(x), again(x)
    for k in a:
        assert torch.equal(a[k], b[k]), k


@pytest.mark.parametrize("shared_head", [False, True])
def test_every_parameter_gets_a_gradient(shared_head):
    model = Detector(**SMALL, shared_head=shared_head).train()
    out = model(_input(model, b=4))
    sum(v.square().mean() for v in out.values()).backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not missing


def test_rotation_bias_starts_upright():
    from hoi_pipeline.detection.boxes3d import rotation_from_6d

    model = Detector(**SMALL).eval()
    with torch.no_grad():
        out = model(_input(model))
    R = rotation_from_6d(out["object"][:, 3:9].permute(0, 2, 3, 1))
    # box z (up) = camera -y, box x = camera x, box y (back) = camera +z
    expected = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    assert torch.allclose(R, expected.expand_as(R), atol=0.05)


def test_a_shared_head_replaces_the_four_3x3_convs_by_one():
    separate, shared = Detector(**SMALL).eval(), Detector(**SMALL, shared_head=True).eval()
    x = _input(separate, b=2)
    with torch.no_grad():
        a, b = separate(x), shared(x)
    assert {k: v.shape for k, v in a.items()} == {k: v.shape for k, v in b.items()}
    heads = (shared.heatmap, shared.human, shared.object, shared.category)
    assert all(h.conv is None for h in heads) and separate.head_trunk is None
    conv3 = 16 * 16 * 9 + 16  # one 3x3 conv of head_width channels, with its bias
    n_separate, n_shared = (sum(p.numel() for p in m.parameters()) for m in (separate, shared))
    assert n_separate - n_shared == 3 * conv3
