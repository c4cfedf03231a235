"""Engine-test stages for INPUT_PARTS: ``scene`` writes shapes and frames; ``prior`` (the module
``tests.engine.toy_parts_prior``) reads the shapes only, as sdf reads the dataset."""

from dataclasses import dataclass

import numpy as np

from tests.engine.toy_stages import _count

VERSION = 1


@dataclass(frozen=True)
class Params:
    n_shapes: int = 3
    n_frames: int = 4


def run(ctx, p: Params) -> dict:
    _count("scene.runs")
    ctx.array("shapes/size", shape=(p.n_shapes,), dtype="float64")[:] = np.arange(p.n_shapes) + 1.0
    ctx.array("frames/value", shape=(p.n_frames,), dtype="float64")[:] = np.arange(p.n_frames) * 10.0
    return {}
