"""bench/score.py end to end on the tiny profile: the stage's stored numbers and summary, run
through the Runner on a real cache, are the pair-by-pair reference's (frame_scores.
score_frame_reference), with an oracle over two samples."""

import json
import subprocess
import sys

import pytest

from tests.conftest import REPO

pytestmark = pytest.mark.slow  # the tiny profile through decode, mesh and score


def test_the_score_stage_stores_the_reference_numbers_on_a_real_cache(tiny):
    sets = ["decode.strategy=topk", "decode.top_k=5", "decode.samples=2"]  # two samples with surfaces: an oracle
    tiny.run("mesh", sets=sets)
    run = subprocess.run([sys.executable, "score.py", "--profile", "tiny", "--cache", str(tiny.cache),
                          "--scheduler", "sync", *(a for s in sets for a in ("--set", s))],
                         cwd=REPO / "bench", capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["bench"] == "score" and result["frames"] == 6 and result["S"] == 2
    assert result["errors_identical"]
    assert result["max_abs_diff_frame_numbers"] <= 1e-6
    assert result["summary_values_compared"] > 100 and result["max_abs_diff_summary"] <= 1e-6
    assert result["summary_values_over_1e-6"] == []
