"""Engine-test stage: the doubled values, plus the total when ``with_total`` (inputs_used), weighted
by ``total_weight``, which only then enters the key (params_unused)."""

from dataclasses import dataclass

import numpy as np

from tests.engine.toy_stages import _count

VERSION = 1


@dataclass(frozen=True)
class Params:
    with_total: bool = False
    peek: bool = False        # read total although inputs_used leaves it out (an error)
    undeclared: bool = False  # inputs_used names an input pipeline.yaml does not list (an error)
    total_weight: float = 1.0  # read only with the total (params_unused)
    unknown_param: bool = False  # params_unused names a param Params does not have (an error)


def inputs_used(p: Params) -> tuple[str, ...]:
    if p.undeclared:
        return ("double", "source")
    return ("double", "total") if p.with_total else ("double",)


def params_unused(p: Params) -> tuple[str, ...]:
    if p.unknown_param:
        return ("no_such_param",)
    return () if p.with_total else ("total_weight",)


def run(ctx, p: Params) -> dict:
    _count("pick.runs")
    values = np.asarray(ctx.input("double")["values"][:])
    if p.with_total or p.peek:
        values = values + p.total_weight * float(ctx.input_dir("total").joinpath("total.txt").read_text())
    ctx.array("values", shape=values.shape, dtype="float64")[:] = values
    return {}
