"""Progress of a stage's items (frames, shapes, chunks of training data): a rate and an ETA.

On a terminal one line is rewritten in place (at most every REDRAW_S); in a log, or under CI,
a line is written each time another 10 % is done, so a log shows progress without thousands
of carriage returns. Items a killed run had finished count as done but not into the rate.
"""

from __future__ import annotations

import sys
import time
from typing import Callable, TextIO

REDRAW_S = 0.2
"""Seconds between two redraws of the terminal line."""


def format_seconds(seconds: float) -> str:
    """'42 s', '3 min 05 s' or '2 h 07 min'."""
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def rate_and_eta(done: int, total: int, elapsed_s: float, unit: str) -> str:
    """'12.5 steps/s, ETA 3 min 05 s' for a training loop's log line: ``done`` of ``total``
    ``unit`` in ``elapsed_s`` seconds (both counted across resumes); '' before the first."""
    if done <= 0 or elapsed_s <= 0:
        return ""
    rate = done / elapsed_s
    text = f"{rate:.3g} {unit}/s" if rate >= 1 else f"{1 / rate:.3g} s per {unit.rstrip('s')}"
    return text + (f", ETA {format_seconds((total - done) / rate)}" if done < total else "")


class Progress:
    """Call with the number of items just finished; with None when the work ends.

    Args:
        desc: what is counted, e.g. 'test frames'.
        total: items in all. done: items already finished before this run (resumed).
        stream: where the lines go; tty: whether it is a terminal (default: stream.isatty()).
        clock: seconds, monotonic (a test passes its own).
    """

    def __init__(self, desc: str, total: int, done: int = 0, stream: TextIO | None = None,
                 tty: bool | None = None, clock: Callable[[], float] = time.monotonic):
        self.desc, self.total, self.done, self.resumed = desc, total, done, done
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.clock = clock
        self.start = self.last_draw = clock()
        self.tenths = self._tenths()

    def _tenths(self) -> int:
        return 10 * self.done // self.total if self.total else 10

    def line(self) -> str:
        """'desc: 40/100 (40 %), 12.5/s, ETA 5 s'; no rate before the first item of this run."""
        pct = 100 * self.done // self.total if self.total else 100
        text = f"{self.desc}: {self.done}/{self.total} ({pct} %)"
        elapsed = self.clock() - self.start
        counted = self.done - self.resumed
        if counted > 0 and elapsed > 0:
            rate = counted / elapsed
            text += f", {rate:.3g}/s"
            if self.done < self.total:
                text += f", ETA {format_seconds((self.total - self.done) / rate)}"
            else:
                text += f", {format_seconds(elapsed)}"
        return text

    def __call__(self, n: int | None) -> None:
        if n is None:
            if self.tty:
                self.stream.write(f"\r  {self.line()}\n")
                self.stream.flush()
            return
        self.done += n
        if self.tty:
            now = self.clock()
            if now - self.last_draw >= REDRAW_S or self.done >= self.total:
                self.last_draw = now
                self.stream.write(f"\r  {self.line()}\x1b[K")
                self.stream.flush()
            return
        tenths = self._tenths()
        if tenths > self.tenths:
            self.tenths = tenths
            self.stream.write(f"  {self.line()}\n")
            self.stream.flush()
