"""Engine-test stage: doubles the upstream values (results gathered as a list)."""

from dataclasses import dataclass

import numpy as np

from tests.engine.toy_stages import _count

VERSION = 1


@dataclass(frozen=True)
class Params:
    factor: float = 2.0


def times(x: float, factor: float) -> float:
    _count("double.items")
    return x * factor


def run(ctx, p: Params) -> dict:
    import functools

    _count("double.runs")
    values = np.asarray(ctx.input("source")["values"][:])
    out = ctx.map(functools.partial(times, factor=p.factor), values.tolist(), chunk_size=3)
    ctx.array("values", shape=values.shape, dtype="float64")[:] = np.asarray(out)
    return {"n": len(out)}
