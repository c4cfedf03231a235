"""Progress lines (engine/progress.py): a line per 10 % in a log, one line redrawn on a
terminal, the rate and ETA from this run's items only."""

import io

from hoi_pipeline.engine.progress import Progress, format_seconds, rate_and_eta


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_a_log_gets_a_line_per_ten_percent_with_rate_and_eta():
    out, clock = io.StringIO(), Clock()
    bar = Progress("test frames", 50, stream=out, tty=False, clock=clock)
    for _ in range(50):
        clock.t += 0.5  # 2 frames/s
        bar(1)
    bar(None)
    lines = out.getvalue().splitlines()
    assert len(lines) == 10
    assert lines[0] == "  test frames: 5/50 (10 %), 2/s, ETA 22 s"
    assert lines[-1] == "  test frames: 50/50 (100 %), 2/s, 25 s"


def test_resumed_items_count_as_done_but_not_into_the_rate():
    out, clock = io.StringIO(), Clock()
    bar = Progress("shapes", 100, done=80, stream=out, tty=False, clock=clock)
    clock.t += 10.0
    bar(10)
    assert out.getvalue() == "  shapes: 90/100 (90 %), 1/s, ETA 10 s\n"


def test_a_terminal_line_is_redrawn_in_place_and_closed():
    out, clock = io.StringIO(), Clock()
    bar = Progress("frames", 1000, stream=out, tty=True, clock=clock)
    for _ in range(1000):
        clock.t += 0.001
        bar(1)
    bar(None)
    text = out.getvalue()
    assert "\n" not in text[:-1] and text.endswith("\n")
    assert 4 <= text.count("\r") <= 8  # one redraw per 0.2 s over 1 s, the last, the close
    assert "frames: 1000/1000 (100 %), 1e+03/s, 1 s" in text


def test_seconds_read_as_people_read_them():
    assert [format_seconds(s) for s in (42, 185, 7620)] == ["42 s", "3 min 05 s", "2 h 07 min"]


def test_a_training_loops_rate_and_eta():
    assert rate_and_eta(0, 100, 0.0, "steps") == ""
    assert rate_and_eta(50, 200, 10.0, "steps") == "5 steps/s, ETA 30 s"
    assert rate_and_eta(3, 44, 360.0, "epochs") == "120 s per epoch, ETA 1 h 22 min"
    assert rate_and_eta(44, 44, 360.0, "epochs") == "8.18 s per epoch"  # done: no ETA
