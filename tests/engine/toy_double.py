"""Engine-test stage: doubles the upstream values (results gathered as a list)."""

from dataclasses import dataclass

import numpy as np

from hoi_pipeline.engine.errors import ConfigError
from hoi_pipeline.engine.params import param
from tests.engine.toy_stages import _count

VERSION = 1


@dataclass(frozen=True)
class Params:
    factor: float = 2.0
    offset: float = param(0.0, omit_default=True, help="added to every value; out of the key at 0")


def check(p: Params) -> None:
    if p.factor <= 0:
        raise ConfigError(f"double.factor: {p.factor} must be > 0")


def times(x: float, factor: float, offset: float) -> float:
    _count("double.items")
    return x * factor + offset


def run(ctx, p: Params) -> dict:
    import functools

    _count("double.runs")
    values = np.asarray(ctx.input("source")["values"][:])
    out = ctx.map(functools.partial(times, factor=p.factor, offset=p.offset), values.tolist(), chunk_size=3)
    ctx.array("values", shape=values.shape, dtype="float64")[:] = np.asarray(out)
    return {"n": len(out)}
