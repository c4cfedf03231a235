"""A module run on another stage's artifact (inputs as a mapping) with another stage's params
(params_from), as placement_detect runs detect on placement_frames."""

import json
import textwrap

import numpy as np
import pytest
import zarr

from hoi_pipeline.engine.config import load_pipeline, resolve_params
from hoi_pipeline.engine.errors import ConfigError
from hoi_pipeline.engine.runner import Runner

PIPELINE = """
cache_root: cache
stages:
  source:
    module: tests.engine.toy_stages
    outputs: [values]
  other_source:
    module: tests.engine.toy_stages
    optional: true
    params: {n: 3, scale: 10.0}
    outputs: [values]
  double:
    module: tests.engine.toy_double
    inputs: [source]
    outputs: [values]
  double_other:
    module: tests.engine.toy_double
    optional: true
    params_from: double
    inputs: {source: other_source}
    outputs: [values]
"""


def _runner(tmp_path, sets=(), text=PIPELINE):
    (tmp_path / "pipeline.yaml").write_text(textwrap.dedent(text))
    pipe = load_pipeline(tmp_path / "pipeline.yaml")
    return Runner(pipe, resolve_params(pipe, sets=sets), log=lambda line: None)


def _values(runner, stage):
    _, folder = runner.artifact(stage)
    return np.asarray(zarr.open_group(str(folder / "data.zarr"), mode="r")["values"][:]), folder


@pytest.fixture(autouse=True)
def _counters(tmp_path, monkeypatch):
    (tmp_path / "counters").mkdir()
    monkeypatch.setenv("HOI_TEST_COUNTER_DIR", str(tmp_path / "counters"))


def test_a_mapped_input_reads_the_other_stage_and_says_so(tmp_path):
    runner = _runner(tmp_path)
    runner.run(["double_other", "double"])
    other, _ = _values(runner, "other_source")
    mine, folder = _values(runner, "double_other")
    np.testing.assert_allclose(mine, 2.0 * other)
    assert len(mine) == 3 and len(_values(runner, "double")[0]) == 6
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["inputs"]["source"]["stage"] == "other_source"
    assert set(manifest["key_material"]["inputs"]) == {"source"}
    assert runner.closure(["double_other"]) == ["other_source", "double_other"]


def test_params_from_follows_the_other_stage_and_its_own_layers_win(tmp_path):
    runner = _runner(tmp_path, sets=["double.factor=3"])
    assert runner.params["double_other"].factor == 3.0
    runner.run(["double_other"])
    other, _ = _values(runner, "other_source")
    np.testing.assert_allclose(_values(runner, "double_other")[0], 3.0 * other)
    own = _runner(tmp_path, sets=["double.factor=3", "double_other.factor=5"])
    assert own.params["double_other"].factor == 5.0 and own.params["double"].factor == 3.0
    text = PIPELINE.replace("    params_from: double\n", "    params_from: double\n    params: {offset: 1.0}\n")
    yaml_own = _runner(tmp_path, sets=["double.offset=7"], text=text)
    assert yaml_own.params["double_other"].offset == 1.0  # its pipeline.yaml params over the inherited ones


def test_a_change_of_the_other_stages_params_reruns_the_copy(tmp_path):
    _runner(tmp_path).run(["double_other"])
    states = {s.name: s.status for s in _runner(tmp_path, sets=["double.factor=3"]).plan(["double_other"])}
    assert states == {"other_source": "fresh", "double_other": "stale"}
    assert {s.status for s in _runner(tmp_path).plan(["double_other"])} == {"fresh"}


@pytest.mark.parametrize("edit, message", [
    (("params_from: double", "params_from: nowhere"), "params_from 'nowhere' is not a stage defined before it"),
    (("params_from: double", "params_from: source"), "runs module 'tests.engine.toy_stages'"),
    (("{source: other_source}", "{source: missing}"), "takes input 'source' from 'missing'"),
])
def test_bad_mappings_are_refused_by_name(tmp_path, edit, message):
    with pytest.raises(ConfigError, match=message):
        _runner(tmp_path, text=PIPELINE.replace(*edit))


def test_split_leaves_a_params_from_stage_on_its_own_split():
    from tests.conftest import REPO

    pipe = load_pipeline(REPO / "pipeline.yaml")
    params = resolve_params(pipe, profile="small", split="val")
    assert params["detect"].split == "val" and params["human"].split == "val"
    assert params["placement_detect"].split == "train" and params["placement_human"].split == "train"
    assert params["placement_human"].heading_fusion == params["human"].heading_fusion == "spread"
