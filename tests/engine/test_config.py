"""Profiles, --set overrides and their validation."""

import pytest

from hoi_pipeline.engine.config import load_pipeline, resolve_params
from hoi_pipeline.engine.errors import ConfigError


def test_layers_apply_in_order(toy):
    pipe = load_pipeline(toy.yaml)
    p = resolve_params(pipe, profile="big", sets=["source.n=11"])
    assert p["source"].n == 11          # --set beats profile 'tiny' (inherited)
    assert p["source"].scale == 3.0     # profile 'big'
    assert p["double"].factor == 2.0    # dataclass default
    assert isinstance(resolve_params(pipe, sets=["source.scale=2"])["source"].scale, float)
    # YAML 1.1 reads 1e-4 (no dot) as a string; a float param takes it as the number
    assert resolve_params(pipe, sets=["source.scale=1e-4"])["source"].scale == 1e-4


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"sets": ["sourc.n=3"]}, "unknown stage 'sourc'; valid stages: source, double, total"),
        ({"sets": ["source.m=3"]}, "unknown parameter 'source.m'; valid for source: n, scale, comment"),
        ({"sets": ["source.n=abc"]}, "source.n: expected int, got 'abc'"),
        ({"sets": ["source.n=1.5"]}, "source.n: expected int, got 1.5"),
        ({"sets": ["source.n"]}, "expected stage.param=value"),
        ({"sets": ["source.scale=.nan"]}, "source.scale: expected a finite number, got nan"),
        ({"sets": ["source.scale=-.inf"]}, "source.scale: expected a finite number, got -inf"),
        ({"profile": "huge"}, "unknown profile 'huge'; valid profiles: tiny, big"),
        ({"sets": ["source.workers=0"]}, "source.workers: 0 is below its minimum 1"),
    ],
)
def test_bad_overrides_name_the_problem(toy, kwargs, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        resolve_params(load_pipeline(toy.yaml), **kwargs)


def test_bad_pipeline_files(tmp_path):
    bad = tmp_path / "pipeline.yaml"
    bad.write_text("stages: [unclosed\n")
    with pytest.raises(ConfigError, match="is not valid YAML at line"):
        load_pipeline(bad)
    bad.write_text("stages:\n  b:\n    module: x\n    inputs: [a]\n")
    with pytest.raises(ConfigError, match="takes input 'a', which is not a stage defined before it"):
        load_pipeline(bad)
    bad.write_text("stages:\n  a:\n    module: x\n    colour: red\n")
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['colour'\]"):
        load_pipeline(bad)
    bad.write_text("stages:\n  a:\n    module: x\n    optional: maybe\n")
    with pytest.raises(ConfigError, match="stage 'a': optional must be true or false, got 'maybe'"):
        load_pipeline(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_pipeline(tmp_path / "nope.yaml")


@pytest.mark.parametrize("entry, message", [
    ("    module: 3\n", "stage 'a': module must be a module name, got 3"),
    ("    module: x\n    params: 3\n", "stage 'a': params must be a mapping of param -> value, got 3"),
    ("    module: x\n    params: [seed, 1]\n", "stage 'a': params must be a mapping"),
    ("    module: x\n    inputs: 3\n", "stage 'a': inputs must be a list of stage names or a mapping"),
    ("    module: x\n    inputs: sdf\n", "stage 'a': inputs must be a list of stage names or a mapping"),
    ("    module: x\n    outputs: 5\n", "stage 'a': outputs must be a list of names, got 5"),
])
def test_badly_typed_stage_fields_name_the_stage_and_key(tmp_path, entry, message):
    bad = tmp_path / "pipeline.yaml"
    bad.write_text("stages:\n  a:\n" + entry)
    with pytest.raises(ConfigError, match=message):
        load_pipeline(bad)


@pytest.mark.parametrize("profile, message", [
    ("  odd: 3\n", "profile 'odd' must be a mapping of stage -> params, got 3"),
    ("  odd: {extends: nosuch}\n", "profile 'odd' extends unknown profile 'nosuch'"),
    ("  odd: {source: {n: sixteen}}\n", "profile 'odd': source.n: expected int, got 'sixteen'"),
])
def test_badly_typed_profiles_name_the_profile(toy, profile, message):
    toy.yaml.write_text(toy.yaml.read_text() + profile)
    with pytest.raises(ConfigError, match=message):
        resolve_params(load_pipeline(toy.yaml), profile="odd")


def test_profile_naming_unknown_stage(toy):
    toy.yaml.write_text(toy.yaml.read_text() + "  odd:\n    sorce: {n: 1}\n")
    with pytest.raises(ConfigError, match="profile 'odd': unknown stage 'sorce'"):
        resolve_params(load_pipeline(toy.yaml), profile="odd")


def test_a_bad_key_in_an_extended_profile_names_that_profile_and_the_file(toy):
    toy.yaml.write_text(toy.yaml.read_text() + "  base: {source: {m: 1}}\n  mid: {extends: base}\n  odd: {extends: mid}\n")
    with pytest.raises(ConfigError, match=rf"^{toy.yaml}: profile 'base' \(extended by 'mid'\): unknown parameter 'source\.m'"):
        resolve_params(load_pipeline(toy.yaml), profile="odd")


@pytest.mark.parametrize("extra, key", [
    ("  odd: {source: {n: 1}}\n  odd: {source: {n: 2}}\n", "odd"),  # a profile given twice
    ("  odd: {source: {n: 1, n: 2}}\n", "n"),  # a param given twice
])
def test_a_key_given_twice_in_the_pipeline_file_is_an_error(toy, extra, key):
    toy.yaml.write_text(toy.yaml.read_text() + extra)
    line = len(toy.yaml.read_text().splitlines())
    with pytest.raises(ConfigError, match=rf"is not valid YAML at line {line}: duplicate key '{key}'"):
        load_pipeline(toy.yaml)



def test_yaml_merge_keys_still_work_and_an_unhashable_key_is_named(toy):
    text = toy.yaml.read_text()
    toy.yaml.write_text(text + "  base: &base {source: {n: 4}}\n  merged: {<<: *base, double: {factor: 3.0}}\n")
    p = resolve_params(load_pipeline(toy.yaml), profile="merged")
    assert p["source"].n == 4 and p["double"].factor == 3.0
    toy.yaml.write_text(text + "  odd: {? [1, 2] : 3}\n")
    with pytest.raises(ConfigError, match="is not valid YAML at line .*: a key must be a name, not list"):
        load_pipeline(toy.yaml)


def test_every_shipped_profile_resolves_and_orbit_is_the_small_profile_on_the_orbit_cameras():
    """Each profile of the real pipeline.yaml gives valid params for every stage; the orbit
    profile differs from small in exactly the params of the orbit runs docs/detection.md measured
    (so its artifacts are theirs); the demo sees its frames from the cameras of the small profile,
    whose weights it runs."""
    from dataclasses import asdict

    from tests.conftest import REPO

    pipe = load_pipeline(REPO / "pipeline.yaml")
    resolved = {name: resolve_params(pipe, profile=name) for name in pipe.profiles}
    assert {"tiny", "demo", "small", "orbit", "paper"} <= set(resolved)
    small, orbit = resolved["small"], resolved["orbit"]
    changed = {(stage, key): value for stage in small for key, value in asdict(orbit[stage]).items()
               if asdict(small[stage])[key] != value}
    assert changed == {("dataset", "cameras"): "orbit", ("detector_frames", "cameras"): "orbit",
                       ("placement_frames", "cameras"): "orbit", ("train_detector", "epochs"): 33,
                       ("train_detector", "zoom"): 0.2}
    assert resolved["demo"]["dataset"].cameras == small["dataset"].cameras == "rig"


def test_small_demo_and_paper_extend_the_method_and_share_its_choices():
    """The method profile holds how detect, human, decode and mesh use the trained models: the
    profile that trains the shipped weights (small), the one that runs them (demo) and the paper
    settings extend it, and resolve its values (demo adds only its protocol: predicted boxes and
    the body cropped around detect's human box)."""
    from dataclasses import asdict

    from tests.conftest import REPO

    pipe = load_pipeline(REPO / "pipeline.yaml")
    assert all(pipe.profiles[name]["extends"] == "method" for name in ("small", "shipped", "paper"))
    assert pipe.profiles["demo"]["extends"] == pipe.profiles["photos"]["extends"] == "shipped"
    method = resolve_params(pipe, profile="method")
    assert asdict(method["decode"]) | {"strategy": "topk", "top_k": 30, "samples": 8, "empty_bias": 2.0,
                                       "anchor_shift": 0.5, "placement": "learned"} == asdict(method["decode"])
    assert (method["mesh"].fill_weight, method["detect"].category_fusion, method["human"].heading_fusion) == \
        (0.5, 0.7, "spread")
    stages = ("detect", "human", "decode", "mesh", "placement_detect", "placement_human")
    for name in ("small", "demo", "orbit", "paper"):
        resolved = resolve_params(pipe, profile=name)
        for stage, body in pipe.profiles["method"].items():
            assert {k: getattr(resolved[stage], k) for k in body} == body, (name, stage)
    small, demo = resolve_params(pipe, profile="small"), resolve_params(pipe, profile="demo")
    differ = {(s, k) for s in stages for k, v in asdict(demo[s]).items() if asdict(small[s])[k] != v}
    assert differ == {("human", "crop_source"), ("decode", "box_mode"), ("placement_human", "crop_source")}
    # photos runs the demo's method and weights on a folder of photos: only the dataset differs
    photos = resolve_params(pipe, profile="photos", sets=["dataset.root=."])
    assert {s for s in demo if asdict(demo[s]) != asdict(photos[s])} == {"dataset"}
