"""Engine-test stage that reads only the shapes of its input (INPUT_PARTS), see toy_parts.py."""

from dataclasses import dataclass

import numpy as np

from hoi_pipeline.engine.params import param
from tests.engine.toy_stages import _count

VERSION = 1
INPUT_PARTS = {"scene": ("shapes",)}


@dataclass(frozen=True)
class Params:
    peek: bool = param(False, omit_default=True, help="also read the frames (which the key does not cover)")


def run(ctx, p: Params) -> dict:
    _count("prior.runs")
    scene = ctx.input("scene")
    sizes = np.asarray(scene["shapes/size"][:])
    if p.peek:
        scene["frames/value"]
    ctx.array("mean", shape=(1,), dtype="float64")[:] = sizes.mean()
    return {"shapes": len(sizes)}
