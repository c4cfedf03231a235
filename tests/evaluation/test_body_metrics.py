"""Body metrics (evaluation/body_metrics.py) on known transforms."""

import numpy as np
import pytest

from hoi_pipeline.evaluation.body_metrics import mpjpe, pa_mpjpe, per_vertex_error, procrustes_chamfer_cm
from hoi_pipeline.geometry.rotation import axis_angle_to_matrix


@pytest.fixture(scope="module")
def body():
    from hoi_pipeline.human.anny_body import get_body

    return get_body()


def test_metrics_on_known_transforms(body):
    rng = np.random.default_rng(10)
    gt = rng.normal(0, 0.4, (3, 21, 3))
    R = axis_angle_to_matrix(rng.normal(0, 1, (3, 3)))
    moved = 1.3 * gt @ R.transpose(0, 2, 1) + 0.5
    np.testing.assert_allclose(mpjpe(gt + [0.1, 0.2, 0.3], gt), 0.0, atol=1e-12)
    np.testing.assert_allclose(pa_mpjpe(moved, gt), 0.0, atol=1e-9)
    assert mpjpe(moved, gt).min() > 0.05
    shifted = gt.copy()
    shifted[:, 5] += [0.21, 0.0, 0.0]
    np.testing.assert_allclose(mpjpe(shifted, gt), 0.01, atol=1e-12)  # one joint of 21 off by 21 cm
    np.testing.assert_allclose(per_vertex_error(gt + [0.0, 0.03, 0.04], gt), 0.05, atol=1e-12)
    # Chamfer after Procrustes: a similarity copy of the body scores the sampling floor only
    V = body(body.identity_params()).vertices[0].double().numpy()
    faces = body.faces.numpy()
    copy = 0.9 * V @ R[0].T + [1.0, 2.0, 3.0]
    floor = procrustes_chamfer_cm(copy, V, faces, np.random.default_rng(0))
    assert floor < 1.5
    bent = V + np.where(V[:, 2:3] > 0.3, [0.1, 0.0, 0.0], 0.0)  # the upper body shifted by 10 cm
    assert procrustes_chamfer_cm(bent, V, faces, np.random.default_rng(0)) > floor + 1.0


def test_split_pa_mpjpe_is_the_mean_over_frames_in_cm_and_none_without_gt_joints():
    from scipy.spatial.transform import Rotation

    from hoi_pipeline.evaluation.body_metrics import split_pa_mpjpe_cm

    rng = np.random.default_rng(0)
    gt = rng.normal(size=(5, 21, 3))
    R = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    pred = 2.0 * gt @ R.T + 1.0  # a similarity of the GT: no error after Procrustes
    assert split_pa_mpjpe_cm(pred, {"human_joints": gt}) == pytest.approx(0.0, abs=1e-9)
    noisy = pred.copy()
    noisy[0, 0] += 1.0  # one frame, one joint
    value = split_pa_mpjpe_cm(noisy, {"human_joints": gt}, chunk=2)
    assert 0 < value < 100 * 1.0 / 21 / 5 * 2  # below twice the mean error before the alignment
    assert split_pa_mpjpe_cm(pred, {}) is None and split_pa_mpjpe_cm(pred[:, :5], {"human_joints": gt}) is None
