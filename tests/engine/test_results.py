"""`hoi results` and `hoi compare`: metrics read from the cache's manifests, nothing run."""

import json
import os
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from hoi_pipeline.cli import app
from hoi_pipeline.engine.config import load_pipeline
from hoi_pipeline.engine.errors import ConfigError, PipelineError
from hoi_pipeline.engine.results import (Configuration, configuration_results, flatten_summary, format_comparison,
                                         format_results, lineage_results, parse_configurations, side_by_side,
                                         stage_results)
from tests.conftest import REPO

cli = CliRunner()


def invoke(toy, *args):
    return cli.invoke(app, [*args, "--pipeline", str(toy.yaml)], catch_exceptions=False)


def test_parse_configurations_binds_each_set_to_the_profile_before_it():
    words = ["--profile", "tiny", "-p", "big", "--set", "source.n=3", "-s", "x", "--set=double.factor=3", "AB12cd"]
    assert parse_configurations(words) == [
        Configuration(profile="tiny"),
        Configuration(profile="big", sets=("source.n=3", "x", "double.factor=3")),
        Configuration(key="ab12cd"),
    ]
    assert Configuration(profile="big", sets=("source.n=3",)).label == "--profile big --set source.n=3"


@pytest.mark.parametrize("words, message", [
    (["--set", "source.n=3"], "a --set changes the --profile before it"),
    (["ab12cd", "--set", "source.n=3"], "a --set changes the --profile before it"),
    (["--profile"], "--profile: expected a value"),
    (["--colour", "red"], "unknown option '--colour'"),
    (["tiny"], "'tiny': not an artifact key"),
    (["ab1"], "'ab1': not an artifact key (at least 4 hex digits)"),
])
def test_parse_configurations_names_a_bad_word(words, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse_configurations(words)


def test_flatten_summary_keeps_the_scalar_leaves_by_dotted_path():
    summary = {"n": 3, "object": {"chamfer_cm": {"mean": 1.5}, "ok": True}, "errors": ["x"], "note": None}
    assert flatten_summary(summary) == {"n": 3, "object.chamfer_cm.mean": 1.5, "object.ok": True, "note": None}


def test_stage_results_read_the_manifests_and_show_the_rest_missing(toy):
    toy.run("source")
    rows = stage_results(toy.runner())
    assert [(r.stage, r.status) for r in rows] == [("source", "fresh"), ("double", "missing"), ("total", "missing")]
    source = rows[0]
    assert source.metrics == {"n": 6, "sum": float(sum(i * i for i in range(6)))}
    assert source.key == toy.runner().plan(["source"])[0].key and source.params["n"] == 6
    assert rows[1].reason == "no artifact yet" and rows[2].reason == "pending: waits for double"
    assert toy.runs() == {"source": 1, "double": 0, "total": 0}  # nothing ran
    lines = format_results(rows)
    assert lines[0].split() == ["stage", "key", "metric", "value"]
    assert lines[1].split() == ["source", source.key[:12], "n", "6"]
    assert lines[-1].split() == ["total", "-", "missing", "pending:", "waits", "for", "double"]


def test_lineage_of_a_key_is_the_artifact_and_what_it_was_made_from(toy):
    toy.run()
    keys = {st.name: st.key for st in toy.runner().plan()}
    rows = lineage_results(load_pipeline(toy.yaml), keys["double"][:8])
    assert [(r.stage, r.key, r.status) for r in rows] == [("source", keys["source"], "fresh"),
                                                          ("double", keys["double"], "fresh")]
    assert rows[1].metrics == {"n": 6} and rows[1].params == {"factor": 2.0, "offset": 0.0}
    with pytest.raises(PipelineError, match="no artifact in .* has a key starting with 'ffff0000'"):
        lineage_results(load_pipeline(toy.yaml), "ffff0000")


def test_side_by_side_gives_the_params_that_differ_and_each_metric_with_its_difference(toy):
    toy.run(sets=["source.n=4"])
    pipe = load_pipeline(toy.yaml)
    configs = parse_configurations(["--profile", "tiny", "--profile", "tiny", "--set", "source.scale=2"])
    c = side_by_side([k.label for k in configs], [configuration_results(pipe, k) for k in configs], list(pipe.stages))
    assert [(r.stage, r.name, r.values) for r in c.params] == [("source", "scale", (1.0, 2.0))]
    rows = {(r.stage, r.name): r for r in c.metrics}
    assert rows["source", "sum"].values == (14.0, None) and rows["source", "sum"].present == (True, False)
    assert rows["source", "key"].values[1] == "missing" and rows["total", "total"].values[0] == 28.0
    toy.run(sets=["source.n=4", "source.scale=2"])
    c = side_by_side(["A", "B"], [configuration_results(pipe, k) for k in configs], list(pipe.stages))
    rows = {(r.stage, r.name): r for r in c.metrics}
    assert rows["source", "sum"].differences == (14.0,) and rows["source", "n"].differences == (0,)
    lines = format_comparison(c)
    assert lines[:2] == ["A: A", "B: B"] and "params that differ" in lines
    assert next(line for line in lines if line.startswith("total ") and " total " in line).split() == \
        ["total", "total", "28", "56", "+28"]


def test_hoi_results_and_compare_on_the_toy(toy):
    toy.run(sets=["source.n=4"])
    out = invoke(toy, "results", "--profile", "tiny")
    assert out.exit_code == 0 and "double" in out.stdout and "missing" not in out.stdout
    doc = json.loads(invoke(toy, "results", "--profile", "big", "--json").stdout)
    assert [(r["stage"], r["status"]) for r in doc] == [("source", "missing"), ("double", "missing"),
                                                        ("total", "missing")]
    assert invoke(toy, "results", "double").stdout.count("\n") == 1 + 2  # header, source n and sum
    out = invoke(toy, "compare", "--profile", "tiny", "--profile", "tiny", "--set", "source.scale=2", "--json")
    doc = json.loads(out.stdout)
    assert doc["labels"] == ["--profile tiny", "--profile tiny --set source.scale=2"]
    assert [(r["stage"], r["name"]) for r in doc["params"]] == [("source", "scale")]
    key = toy.runner(sets=["source.n=4"]).plan()[-1].key
    out = invoke(toy, "compare", "--profile", "tiny", key[:10])
    assert out.exit_code == 0 and "params that differ\n(none)" in out.stdout


@pytest.mark.parametrize("args, message", [
    (["compare", "--profile", "tiny"], "compare needs two or more configurations, got 1"),
    (["compare", "--profile", "tiny", "--profile", "nosuch"], "unknown profile 'nosuch'"),
    (["compare", "--profile", "tiny", "0123abcd"], "has a key starting with '0123abcd'"),
    (["results", "nosuch"], "unknown stage 'nosuch'"),
    (["results", "--set", "source.bogus=1"], "unknown parameter 'source.bogus'"),
])
def test_bad_input_is_one_line(toy, args, message):
    out = invoke(toy, *args)
    assert out.exit_code == 1 and out.stderr.count("\n") == 1 and message in out.stderr, out.stderr


def test_results_and_compare_import_no_heavy_modules(toy):
    toy.run()
    key = toy.runner().plan()[-1].key
    probe = (
        "import sys; from hoi_pipeline.cli import app; from typer.testing import CliRunner;"
        f"r = CliRunner().invoke(app, {{args}} + ['--pipeline', {str(toy.yaml)!r}]);"
        "assert r.exit_code == 0, r.output;"
        "print(sorted(m for m in ('torch', 'dask', 'distributed', 'zarr', 'trimesh') if m in sys.modules))"
    )
    for args in (["results"], ["compare", "--profile", "tiny", key[:12]]):
        out = subprocess.run([sys.executable, "-c", probe.replace("{args}", repr(args))], capture_output=True,
                             text=True, env=dict(os.environ, HOI_TEST_COUNTER_DIR=str(toy.counters),
                                                 PYTHONPATH=str(REPO)))
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == "[]", (args, out.stdout)


def test_demo_and_small_on_an_empty_cache_are_listed_missing(tmp_path):
    """The shipped profiles: every stage shown, none computed, exit 0."""
    where = ["--pipeline", str(REPO / "pipeline.yaml"), "--cache", str(tmp_path)]
    out = cli.invoke(app, ["results", "--profile", "demo", "--json", *where], catch_exceptions=False)
    assert out.exit_code == 0, out.stderr
    rows = json.loads(out.stdout)
    assert {r["status"] for r in rows} == {"missing"} and {"dataset", "decode", "score"} <= {r["stage"] for r in rows}
    out = cli.invoke(app, ["compare", "--profile", "demo", "--profile", "small", *where], catch_exceptions=False)
    assert out.exit_code == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[:2] == ["A: --profile demo", "B: --profile small"]
    assert next(line for line in lines if line.startswith("decode ") and "box_mode" in line).split() == \
        ["decode", "box_mode", "predicted", "gt"]
    assert next(line for line in lines if line.startswith("score ")).split() == ["score", "key", "missing", "missing"]
    assert not [p for p in tmp_path.iterdir() if p.name != ".file-hashes.json"]  # no artifact, no stage folder


@pytest.mark.slow
def test_results_and_compare_on_the_tiny_cache(tiny):
    tiny.run("score")
    where = ["--pipeline", str(REPO / "pipeline.yaml"), "--cache", str(tiny.cache)]
    out = cli.invoke(app, ["results", "score", "--profile", "tiny", *where], catch_exceptions=False)
    assert out.exit_code == 0, out.stderr
    rows = [line.split(maxsplit=3) for line in out.stdout.splitlines()[1:]]
    assert "missing" not in {r[2] for r in rows}
    # with no stage named: every stage `hoi run` would make, those no test here ran shown missing
    everything = json.loads(cli.invoke(app, ["results", "--profile", "tiny", "--json", *where]).stdout)
    assert [(r["stage"], r["status"]) for r in everything] == \
        [(st.name, "fresh" if st.status == "fresh" else "missing") for st in tiny.runner().plan()]
    state = {st.name: st.key for st in tiny.runner().plan(["score"])}
    assert {r[0]: r[1] for r in rows} == {name: key[:12] for name, key in state.items()}
    assert ["score", state["score"][:12], "object.chamfer_cm.mean"] in [r[:3] for r in rows]
    doc = json.loads(cli.invoke(app, ["results", "score", "--profile", "tiny", "--json", *where]).stdout)
    score = tiny.runner().store.manifest("score", state["score"])["summary"]
    assert doc[-1]["metrics"]["object.chamfer_cm.mean"] == score["object"]["chamfer_cm"]["mean"]
    out = cli.invoke(app, ["compare", "--profile", "tiny", "--profile", "tiny", "--set", "score.figures=1", "--json",
                           *where], catch_exceptions=False)
    assert out.exit_code == 0, out.stderr
    doc = json.loads(out.stdout)
    assert [(r["stage"], r["name"], r["values"]) for r in doc["params"]] == [("score", "figures", [2, 1])]
    keys = {r["stage"]: r["values"] for r in doc["metrics"] if r["name"] == "key"}
    assert keys["score"] == [state["score"], "missing"]  # another key, never run
    assert all(keys[stage] == [key] * 2 for stage, key in state.items() if stage != "score")  # score reads them
