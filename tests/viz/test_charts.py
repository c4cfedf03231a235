"""Training curves and SDF slices (hoi_pipeline/viz/drawing.py) and each training stage's curves picture,
drawn from the histories the shipped checkpoints under models/ keep."""

import importlib
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from hoi_pipeline import checkpoints
from hoi_pipeline.viz import drawing

REPO = Path(__file__).resolve().parents[2]
CHARTS = {"train_detector": 3, "train_category": 2, "train_human": 2, "train_pvqvae": 3, "train_placement": 3,
          "train_decoder": 3}


def test_a_line_chart_draws_a_diagonal_through_its_centre_and_skips_non_finite_points():
    x = np.array([0.0, 0.5, 1.0, 2.0])
    W, H, m = 200, 144, 44  # m: the chart's margin, the axes span [m, W - m] x [m, H - m]
    img = drawing.line_chart([("up", x, np.array([0.0, 0.5, 1.0, np.nan]), drawing.RED)], "t", "step", size=(W, H))

    def red_near(u, v):
        patch = img[v - 2:v + 3, u - 2:u + 3].reshape(-1, 3).astype(int)
        return bool(((patch[:, 0] > 150) & (patch[:, 1] < 120)).any())

    assert red_near(W // 2, H // 2)  # (0.5, 0.5) at the middle of the axes
    assert red_near(W - m, m)  # (1, 1) at the top right: the axes end at the last finite point, not at x = 2
    assert not red_near((m + W - m) // 2, m + 3)  # nothing at (1, 1) of an axis running to x = 2


def test_record_series_gives_nan_where_a_record_lacks_the_entry():
    records = [{"epoch": 1, "val": {"object": {"iou": 0.2}}}, {"epoch": 2}, {"epoch": 3, "val": {"object": {"iou": 0.4}}}]
    got = checkpoints.record_series(records, "val", "object", "iou")
    assert got[0] == 0.2 and math.isnan(got[1]) and got[2] == 0.4
    assert checkpoints.record_series(records, "epoch") == [1.0, 2.0, 3.0]


@pytest.mark.parametrize("stage", sorted(CHARTS))
def test_each_training_stage_draws_its_curves_from_the_checkpoint(stage, tmp_path):
    module = importlib.import_module(f"stages.{stage}")
    folder = tmp_path / "artifact"
    folder.mkdir()
    (folder / module.CHECKPOINT).symlink_to(REPO / "models" / f"{stage}.pt")  # as an installed artifact holds it
    png = tmp_path / "curves.png"
    module.inspect_png(folder, 0, png, module.Params())
    img = cv2.imread(str(png))[..., ::-1]
    assert img.shape[1] == 480 * CHARTS[stage]  # one chart each
    for i in range(CHARTS[stage]):  # each chart's first series is drawn, not only its axes
        blue = (np.abs(img[:, 480 * i:480 * (i + 1)].astype(int) - drawing.BLUE).sum(-1) < 60).sum()
        assert blue > 200, (i, blue)


def test_the_placement_curves_leave_out_a_head_trained_with_no_members(tmp_path):
    import torch

    from stages import train_placement

    ckpt = torch.load(REPO / "models" / "train_placement.pt", weights_only=True)
    del ckpt["history"]["dims"]  # as dims_members=0 leaves it
    (tmp_path / "a").mkdir()
    torch.save(ckpt, tmp_path / "a" / train_placement.CHECKPOINT)
    train_placement.inspect_png(tmp_path / "a", 0, tmp_path / "c.png", train_placement.Params())
    assert cv2.imread(str(tmp_path / "c.png")).shape[1] == 2 * 480  # centre and rotation


def test_sdf_slices_put_inside_blue_outside_red_and_the_surface_black():
    c = (np.arange(32) + 0.5) / 32 - 0.5
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    grid = np.clip(np.sqrt(x ** 2 + y ** 2 + (z / 0.5) ** 2) - 0.3, -0.1, 0.1)  # squashed in z
    img = drawing.sdf_slices(grid, 0.1, size=192)
    top, front = img[:, :192], img[:, 196:388]
    assert top[96, 96, 2] > 200 and top[96, 96, 0] < 100  # inside
    assert top[5, 180, 0] > 200 and top[5, 180, 2] < 100  # outside
    # the front slice is z up: the surface is at 0.3 x 0.5 = 0.15 above the centre, 0.3 to the side
    column = (front[:, 96].sum(-1) == 0).nonzero()[0]
    row = (front[96].sum(-1) == 0).nonzero()[0]
    assert abs(96 - column.min() - 0.15 / 1.0 * 192) < 6 and abs(row.max() - 96 - 0.3 * 192) < 6
