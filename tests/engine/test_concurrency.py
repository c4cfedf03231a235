"""Two concurrent runs of one stage leave one valid artifact and compute it once."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.engine.toy_stages import count


REPO = str(Path(__file__).resolve().parents[2])  # so subprocesses import the toy stages


@pytest.mark.slow  # two runs in processes of their own
def test_two_concurrent_runs_leave_one_valid_artifact(toy):
    env = dict(os.environ, HOI_TEST_COUNTER_DIR=str(toy.counters), PYTHONPATH=REPO)
    cmd = [sys.executable, "-m", "hoi_pipeline.cli", "run", "source", "--pipeline", str(toy.yaml),
           "--set", "source.sleep=0.15"]
    procs = [subprocess.Popen(cmd, env=env, cwd=toy.root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=120)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    assert count("source.runs", toy.counters) == 1, outs
    artifacts = [p for p in (toy.cache / "source").iterdir() if p.is_dir() and not p.name.startswith(".")]
    assert len(artifacts) == 1, artifacts
    manifest = json.loads((artifacts[0] / "manifest.json").read_text())
    assert manifest["summary"]["n"] == 6
    assert any("produced meanwhile by another run" in o for o in outs), outs


def test_a_run_of_another_key_does_not_wait_for_the_running_one(toy):
    """The lock is per key: a sweep's runs of one stage work side by side."""
    from hoi_pipeline.engine.store import ArtifactStore

    held = toy.runner(["source.sleep=0.15"]).plan(["source"])[0].key
    other = toy.runner(["source.sleep=0.15", "source.n=7"]).plan(["source"])[0].key
    assert held != other
    with ArtifactStore(toy.cache).lock("source", held, wait=False):  # as a run of that key would
        assert toy.run("source", sets=["source.sleep=0.15", "source.n=7"])["source"] == 1
        assert not any("waiting" in line for line in toy.logs), toy.logs
        # The held key itself cannot be taken meanwhile.
        import pytest

        from hoi_pipeline.engine.errors import LockedError

        with pytest.raises(LockedError, match=f"key {held[:12]}"):
            with ArtifactStore(toy.cache).lock("source", held, wait=False):
                pass
