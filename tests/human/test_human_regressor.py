"""human/regressor.py: shapes, valid outputs, the head's starting point, a quick overfit."""

import pytest
import torch

from hoi_pipeline.geometry.rotation import axis_angle_to_matrix, matrix_to_rotation_6d, rotation_6d_to_matrix
from hoi_pipeline.human.regressor import HumanRegressor


@pytest.mark.parametrize("size,stem", [(64, 4), (32, 2)])
def test_output_shapes_and_ranges(size, stem):
    torch.manual_seed(0)
    model = HumanRegressor(input_size=size, width=8, hidden=32, stem_stride=stem).eval()
    out = model(torch.rand(3, 3, size, size))
    assert out["root_6d"].shape == (3, 6) and out["bones_6d"].shape == (3, 21, 6)
    assert out["root_R"].shape == (3, 3, 3) and out["bones_R"].shape == (3, 21, 3, 3)
    assert out["phenotypes"].shape == (3, 6) and out["cam"].shape == (3, 3)
    R = out["bones_R"]
    torch.testing.assert_close(R @ R.transpose(-1, -2), torch.eye(3).expand_as(R), atol=1e-5, rtol=0)
    assert torch.all(torch.linalg.det(R) > 0.99)
    assert torch.all((out["phenotypes"] > 0) & (out["phenotypes"] < 1)) and torch.all(out["cam"][:, 0] > 0)


def test_input_size_must_fit_the_strides():
    with pytest.raises(ValueError, match="multiple"):
        HumanRegressor(input_size=40, stem_stride=4)


def test_head_starts_at_the_given_mean():
    torch.manual_seed(0)
    model = HumanRegressor(input_size=32, width=8, hidden=32).eval()
    root = matrix_to_rotation_6d(torch.tensor([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]))
    bones = matrix_to_rotation_6d(axis_angle_to_matrix(torch.linspace(-0.5, 0.5, 63).reshape(21, 3)))  # one per bone
    pheno, cam = torch.full((6,), 0.3), torch.tensor([0.9, 0.05, -0.1])
    model.set_output_bias(root, bones, pheno, cam)
    out = model(torch.rand(2, 3, 32, 32))
    # the last layer's weights start at 1e-3 scale: outputs sit at the mean up to that
    torch.testing.assert_close(out["root_6d"], root.expand(2, 6), atol=0.02, rtol=0)
    torch.testing.assert_close(out["phenotypes"], pheno.expand(2, 6), atol=0.02, rtol=0)
    torch.testing.assert_close(out["cam"], cam.expand(2, 3), atol=0.02, rtol=0)
    torch.testing.assert_close(out["bones_6d"], bones.expand(2, 21, 6), atol=0.02, rtol=0)
    torch.testing.assert_close(out["bones_R"], rotation_6d_to_matrix(bones).expand(2, 21, 3, 3), atol=0.03, rtol=0)


def test_overfits_four_crops():
    torch.manual_seed(0)
    model = HumanRegressor(input_size=32, width=8, hidden=64)
    x = torch.rand(4, 3, 32, 32)
    target = torch.rand(4, 3) + torch.tensor([0.5, 0.0, 0.0])
    opt = torch.optim.Adam(model.parameters(), 3e-3)
    first = None
    for _ in range(100):
        loss = (model(x)["cam"] - target).abs().mean()
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.3 * first
