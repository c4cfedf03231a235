"""The body-anchored object box (placement/anchor.py)."""

import numpy as np
import pytest

from hoi_pipeline.geometry.boxes import box_from_points
from hoi_pipeline.placement.anchor import anchor_to_body


def test_anchor_scales_by_the_body_box_depth_over_the_detected_human_depth_and_shifts_with_the_gap():
    rng = np.random.default_rng(4)
    c, s_ = np.cos(0.7), np.sin(0.7)
    R = np.stack([np.eye(3), np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])])
    body = rng.normal(size=(2, 50, 3)) * 0.3 + np.array([0.2, 0.1, 3.0])
    centre, _ = box_from_points(body, R)
    obj = centre + np.array([[0.4, 0.2, -0.1], [-0.3, 0.1, 0.2]])
    detected = centre * np.array([[1, 1, 1.25], [1, 1, 0.8]])  # the detector 25 % too far, 20 % too near
    anchored, scale = anchor_to_body(obj, detected, R, body)
    np.testing.assert_allclose(scale, [1 / 1.25, 1 / 0.8])
    np.testing.assert_allclose(anchored, obj * scale[:, None])
    # a body exactly at detect's depth leaves the box where it is
    np.testing.assert_allclose(anchor_to_body(obj, centre, R, body)[0], obj)
    # a human box beside the body: the shift moves the object that share of the gap, in the body's depth
    beside = centre + np.array([[0.1, -0.05, 0.0], [0.0, 0.08, 0.0]])
    for shift in (0.0, 0.5, 1.0):
        moved, scale = anchor_to_body(obj, beside, R, body, shift)
        np.testing.assert_allclose(moved, obj * scale[:, None] + shift * (centre - beside * scale[:, None]))
    np.testing.assert_allclose(moved - obj * scale[:, None], centre - beside * scale[:, None])
    with pytest.raises(ValueError, match="2 human boxes, 1 bodies"):
        anchor_to_body(obj, centre, R, body[:1])
