"""Stage `train_pvqvae`: train the patch-wise VQ-VAE. Not implemented yet (issue #4)."""

from dataclasses import dataclass

from stages._pending import not_implemented

VERSION = 0
IMPLEMENTED = False


@dataclass(frozen=True)
class Params:
    seed: int = 0


def run(ctx, p: Params) -> dict:
    not_implemented("train_pvqvae", 4)
