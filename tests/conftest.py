"""Shared fixtures: the project's own pipeline.yaml run into a temporary cache."""

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# Anny builds a cache on first construction (about a minute): reuse the project's.
os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / "cache" / "anny"))


class Project:
    """The real pipeline.yaml with its cache in a temporary folder."""

    def __init__(self, cache: Path):
        self.cache = cache
        self.logs: list[str] = []

    def runner(self, profile="tiny", sets=(), split=None, scheduler="sync"):
        from hoi_pipeline.engine.config import load_pipeline, resolve_params
        from hoi_pipeline.engine.runner import Runner

        pipe = load_pipeline(REPO / "pipeline.yaml", cache_root=self.cache)
        params = resolve_params(pipe, profile=profile, sets=sets, split=split)
        return Runner(pipe, params, scheduler=scheduler, log=self.logs.append)

    def run(self, *stages, **kw):
        runner = self.runner(**kw)
        runner.run(list(stages))
        return runner

    def artifact(self, stage, **kw):
        """(manifest, zarr group) of a fresh artifact."""
        import zarr

        runner = self.runner(**kw)
        state, folder = runner.artifact(stage)
        assert folder is not None, f"{stage} is {state.status}: {state.reason}"
        return runner.store.manifest(stage, state.key), zarr.open_group(str(folder / "data.zarr"), mode="r")


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    """The tiny profile, run once per test session as far as tests ask for it."""
    return Project(tmp_path_factory.mktemp("tiny-cache"))
