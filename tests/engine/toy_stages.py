"""Tiny stages used only by the engine tests.

Each stage counts its runs and item calls in files under $HOI_TEST_COUNTER_DIR, so that tests
can assert what ran (also when items run in other processes).
"""

from __future__ import annotations

import functools
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hoi_pipeline.engine.params import param

VERSION = 1


def _count(name: str) -> None:
    d = os.environ.get("HOI_TEST_COUNTER_DIR")
    if d:
        with open(Path(d) / name, "a") as f:
            f.write("x")


def count(name: str, counter_dir: Path) -> int:
    try:
        return len((counter_dir / name).read_text())
    except FileNotFoundError:
        return 0


@dataclass(frozen=True)
class Params:
    n: int = 6
    scale: float = 1.0
    comment: str = param("", help="hashed, but does not change the output")
    fail_at: int = param(-1, hashed=False, help="raise on this item (crash injection)")
    sleep: float = param(0.0, hashed=False, help="seconds per item")
    workers: int = param(2, hashed=False, minimum=1)


def square(i: int, scale: float, fail_at: int, sleep: float) -> float:
    _count("source.items")
    if sleep:
        time.sleep(sleep)
    if i == fail_at:
        raise RuntimeError(f"injected failure at item {i}")
    return scale * i * i


def run(ctx, p: Params) -> dict:
    _count("source.runs")
    scratch = ctx.scratch_path("progress.txt")  # as a training loop keeps its state to resume from
    if scratch.exists():
        _count("source.resumed")
    scratch.write_text("started")
    values = ctx.array("values", shape=(p.n,), dtype="float64", chunks=(2,), attrs={"units": "1"})

    def write(start: int, results: list) -> None:
        values[start:start + len(results)] = np.asarray(results)

    fn = functools.partial(square, scale=p.scale, fail_at=p.fail_at, sleep=p.sleep)
    ctx.map(fn, range(p.n), chunk_size=2, write=write)
    return {"n": p.n, "sum": float(np.asarray(values[:]).sum())}
