"""Stage `human`: regress and align the body. Not implemented yet (issue #6)."""

from dataclasses import dataclass

from stages._pending import not_implemented

VERSION = 0
IMPLEMENTED = False


@dataclass(frozen=True)
class Params:
    split: str = "test"
    seed: int = 0


def run(ctx, p: Params) -> dict:
    not_implemented("human", 6)
