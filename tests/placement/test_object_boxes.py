"""The boxes and joints decoding is conditioned on (placement/object_boxes.py)."""

import numpy as np
import pytest

from hoi_pipeline.engine.errors import MissingInputError
from hoi_pipeline.placement.object_boxes import boxes_and_joints


class _Group(dict):
    """A dict of arrays with zarr's attrs, standing in for an artifact's group."""

    def __init__(self, arrays, **attrs):
        super().__init__(arrays)
        self.attrs = attrs


def test_a_nan_object_centre_or_a_flat_box_is_refused_naming_its_frame():
    n = 3
    centre = np.tile([0.1, 0.0, 3.0], (n, 1))
    centre[1, 2] = np.nan
    detect = _Group({"object/center": centre, "object/dims": np.ones((n, 3)), "object/R": np.tile(np.eye(3), (n, 1, 1)),
                     "category": np.zeros(n), "human/center": np.tile([0.0, 0.0, 3.0], (n, 1)),
                     "human/R": np.tile(np.eye(3), (n, 1, 1))}, split="test")
    human = _Group({"joints": np.zeros((n, 21, 3)), "vertices": np.random.default_rng(0).normal(size=(n, 10, 3)) + [0, 0, 3]},
                   split="test")
    data = {"test": {"image": np.zeros((n, 2, 2, 3), np.uint8)}}
    for anchor in ("none", "human"):
        with pytest.raises(MissingInputError, match=r"no finite object centre.* on frames \[1\]"):
            boxes_and_joints(data, "test", "predicted", detect, human, anchor)
    centre[1, 2] = 3.0
    detect["object/dims"][2, 0] = 0.0
    with pytest.raises(MissingInputError, match=r"positive box dims.* on frames \[2\]"):
        boxes_and_joints(data, "test", "predicted", detect, human, "none")
