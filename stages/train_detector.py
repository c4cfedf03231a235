"""Stage `train_detector`: train the 3D box detector. Not implemented yet (issue #5)."""

from dataclasses import dataclass

from stages._pending import not_implemented

VERSION = 0
IMPLEMENTED = False


@dataclass(frozen=True)
class Params:
    seed: int = 0


def run(ctx, p: Params) -> dict:
    not_implemented("train_detector", 5)
