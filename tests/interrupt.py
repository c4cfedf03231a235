"""Stopping a training loop part-way, as a killed process would: for the resume tests."""

from pathlib import Path
from typing import Callable

import pytest


class Killed(Exception):
    """Raised through a training loop's log by :func:`kill_at`."""


def kill_at(train: Callable[[Callable[[str], None]], object], prefix: str, state_path: Path) -> None:
    """Run ``train(log)`` with a log that raises at the first message starting with ``prefix``;
    check that the run stopped there and left its saved state (and no half-written file)."""

    def log(message: str) -> None:
        if message.startswith(prefix):
            raise Killed(message)

    with pytest.raises(Killed):
        train(log)
    assert state_path.exists() and not list(state_path.parent.glob(".*.tmp"))
