"""bench/conditioning.py end to end on the tiny profile (that it runs and reports every ablation;
its numbers are the bench's, on the demo and shift splits, not the test's)."""

import json
import subprocess
import sys

import pytest

from tests.conftest import REPO

pytestmark = pytest.mark.slow  # decodes the tiny test frames six times


def test_the_conditioning_ablation_runs_and_reports_every_variant(tiny):
    sets = ["decode.strategy=topk", "decode.top_k=5", "decode.samples=2"]  # top-k draws give surfaces
    tiny.run("train_decoder", sets=sets)
    run = subprocess.run([sys.executable, "conditioning.py", "--profile", "tiny", "--frames", "4", "--seeds", "0",
                          "--cache", str(tiny.cache), *(a for s in sets for a in ("--set", s))],
                         cwd=REPO / "bench", capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(run.stdout.strip().splitlines()[-1])
    variants = ("unchanged", "grey", "shuffled", "other_body", "zero_joints", "wrong_category")
    assert result["bench"] == "conditioning" and result["frames"] == 4
    assert all(k in result for k in variants)
    assert result["common_frames"] >= 1  # frames every variant gave a surface
    assert all(isinstance(result[k], float) for k in variants)
    assert set(result["paired"]) == set(variants) - {"unchanged"}
