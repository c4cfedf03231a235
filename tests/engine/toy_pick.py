"""Engine-test stage: the doubled values, plus the total when ``with_total`` (inputs_used)."""

from dataclasses import dataclass

import numpy as np

from tests.engine.toy_stages import _count

VERSION = 1


@dataclass(frozen=True)
class Params:
    with_total: bool = False
    peek: bool = False        # read total although inputs_used leaves it out (an error)
    undeclared: bool = False  # inputs_used names an input pipeline.yaml does not list (an error)


def inputs_used(p: Params) -> tuple[str, ...]:
    if p.undeclared:
        return ("double", "source")
    return ("double", "total") if p.with_total else ("double",)


def run(ctx, p: Params) -> dict:
    _count("pick.runs")
    values = np.asarray(ctx.input("double")["values"][:])
    if p.with_total or p.peek:
        values = values + float(ctx.input_dir("total").joinpath("total.txt").read_text())
    ctx.array("values", shape=values.shape, dtype="float64")[:] = values
    return {}
