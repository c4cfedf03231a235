"""Stage `detect`: detect human and object 3D boxes. Not implemented yet (issue #5)."""

from dataclasses import dataclass

from stages._pending import not_implemented

VERSION = 0
IMPLEMENTED = False


@dataclass(frozen=True)
class Params:
    split: str = "test"
    seed: int = 0


def run(ctx, p: Params) -> dict:
    not_implemented("detect", 5)
