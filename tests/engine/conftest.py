import textwrap
from pathlib import Path

import pytest

from hoi_pipeline.engine.config import load_pipeline, resolve_params
from hoi_pipeline.engine.runner import Runner
from tests.engine.toy_stages import count

TOY_PIPELINE = """
cache_root: cache
stages:
  source:
    module: tests.engine.toy_stages
    description: squares of 0..n-1
    outputs: [values]
  double:
    module: tests.engine.toy_double
    description: doubles them
    inputs: [source]
    outputs: [values]
  total:
    module: tests.engine.toy_total
    description: sums them
    inputs: [double]
    outputs: [total.txt]
profiles:
  tiny:
    source: {n: 4}
  big:
    extends: tiny
    source: {scale: 3.0}
"""


class Toy:
    """A toy project in a temporary folder, with helpers to run it and count what ran."""

    def __init__(self, root: Path):
        self.root = root
        root.mkdir(parents=True, exist_ok=True)
        self.yaml = root / "pipeline.yaml"
        self.yaml.write_text(textwrap.dedent(TOY_PIPELINE))
        self.counters = root / "counters"
        self.counters.mkdir()
        self.cache = root / "cache"
        self.logs: list[str] = []

    def runner(self, sets=(), profile=None, scheduler="sync"):
        pipe = load_pipeline(self.yaml)
        params = resolve_params(pipe, profile=profile, sets=sets)
        return Runner(pipe, params, scheduler=scheduler, log=self.logs.append)

    def run(self, *targets, sets=(), force=(), scheduler="sync") -> dict[str, int]:
        """Run and return how many times each stage's run() was called by this run."""
        before = self.runs()
        self.runner(sets, scheduler=scheduler).run(list(targets) or None, force=force)
        after = self.runs()
        return {k: after[k] - before[k] for k in after}

    def runs(self) -> dict[str, int]:
        return {s: count(f"{s}.runs", self.counters) for s in ("source", "double", "total")}

    def items(self, stage: str) -> int:
        return count(f"{stage}.items", self.counters)


@pytest.fixture
def toy(tmp_path, monkeypatch):
    t = Toy(tmp_path)
    monkeypatch.setenv("HOI_TEST_COUNTER_DIR", str(t.counters))
    return t
