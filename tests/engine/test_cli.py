"""The CLI: bad input gives a one-line error and a non-zero exit, and leaves the cache untouched."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hoi_pipeline.cli import app
from hoi_pipeline.engine.errors import PipelineError

cli = CliRunner()


REPO = str(Path(__file__).resolve().parents[2])  # so subprocesses import the toy stages


def _tree(path):
    return sorted(str(p.relative_to(path)) for p in path.rglob("*")) if path.exists() else []


def invoke(toy, *args):
    return cli.invoke(app, [*args, "--pipeline", str(toy.yaml)], catch_exceptions=False)


@pytest.mark.parametrize(
    "args, message",
    [
        (["run", "nosuch"], "unknown stage 'nosuch'"),
        (["run", "--set", "source.bogus=1"], "unknown parameter 'source.bogus'"),
        (["run", "--set", "source.n=many"], "source.n: expected int, got 'many'"),
        (["run", "--set", "total.extra=/does/not/exist"], "total.extra: '/does/not/exist' does not exist"),
        (["run", "--dry-run", "--set", "total.extra=/does/not/exist"], "total.extra: '/does/not/exist' does not exist"),
        (["run", "--workers", "0"], "--workers 0: must be at least 1"),
        (["run", "--profile", "nosuch"], "unknown profile 'nosuch'"),
        (["status", "--set", "double.x=1"], "unknown parameter 'double.x'"),
        (["inspect", "total"], "stage 'total' has no artifact for this config"),
    ],
)
def test_bad_input_one_line_error_cache_untouched(toy, args, message):
    toy.run("source")
    before = _tree(toy.cache)
    result = invoke(toy, *args)
    assert result.exit_code != 0
    err = result.stderr.strip()
    assert err.count("\n") == 0 and message in err, err
    assert _tree(toy.cache) == before


def test_unreadable_pipeline_yaml(tmp_path):
    bad = tmp_path / "pipeline.yaml"
    bad.write_text("stages: {a: [\n")
    result = cli.invoke(app, ["status", "--pipeline", str(bad)])
    assert result.exit_code != 0 and "not valid YAML" in result.stderr and result.stderr.strip().count("\n") == 0


def test_missing_upstream_data_is_reported(toy):
    toy.run()
    st = toy.runner().plan()[0]
    import shutil

    shutil.rmtree(toy.cache / "source" / st.key[:16] / "data.zarr")
    # the artifact's files changed under the runner: double's rerun must fail clearly, not crash
    result = invoke(toy, "run", "double", "--force")
    assert result.exit_code != 0
    assert "source: the artifact" in result.stderr and "changed on disk" in result.stderr
    assert "hoi run source --force" in result.stderr and "Traceback" not in result.stderr
    shown = invoke(toy, "inspect", "source")
    assert shown.exit_code != 0 and "changed on disk" in shown.stderr
    status = invoke(toy, "status", "--verify")
    assert status.exit_code == 1 and status.stdout.split("\n")[0].split()[:2] == ["source", "damaged"]
    assert invoke(toy, "status").exit_code == 0  # without --verify no file is read


def test_run_status_inspect_clean_roundtrip(toy):
    assert invoke(toy, "run").exit_code == 0
    status = invoke(toy, "status")
    assert [line.split()[1] for line in status.stdout.splitlines()] == ["fresh"] * 3
    shown = invoke(toy, "inspect", "source", "--sample", "3")
    assert "values" in shown.stdout and "value 9" in shown.stdout
    manifest = json.loads(invoke(toy, "inspect", "total", "--json").stdout)
    assert manifest["summary"]["total"] == 2 * sum(i * i for i in range(6))
    dry = invoke(toy, "run", "--set", "source.scale=2", "--dry-run")
    assert "source: would run (param scale: 1.0 -> 2.0)" in dry.stdout
    assert invoke(toy, "status").stdout.count("fresh") == 3  # dry run ran nothing
    assert invoke(toy, "run", "--set", "source.scale=2").exit_code == 0
    assert "deleted 3 folder(s)" in invoke(toy, "clean", "--unreferenced", "--yes").stdout
    assert "deleted 3 folder(s)" in invoke(toy, "clean", "--all", "--yes").stdout


def test_clean_leaves_a_key_that_a_run_holds_alone(toy):
    from hoi_pipeline.engine.store import ArtifactStore

    toy.run()
    key = {st.name: st.key for st in toy.runner().plan(["double"])}["double"]
    with ArtifactStore(toy.cache).lock("double", key, wait=False):  # as a run of double would
        out = invoke(toy, "clean", "--all", "--yes")
    assert f"stage 'double' (key {key[:12]}) is being run by" in out.stderr
    assert "deleted 2 folder(s)" in out.stdout
    assert [p.name for p in (toy.cache / "double").iterdir() if not p.name.startswith(".") and p.is_dir()]
    assert not [p for p in (toy.cache / "source").iterdir() if p.is_dir() and p.name != ".locks"]


def test_status_names_the_process_that_runs_a_key(toy):
    from hoi_pipeline.engine.store import ArtifactStore

    toy.run("source")
    key = {st.name: st.key for st in toy.runner().plan()}["double"]
    store = ArtifactStore(toy.cache)
    assert store.holder("double", key) is None  # no lock file yet: none made by asking
    assert not (toy.cache / "double" / ".locks").exists()
    with store.lock("double", key, wait=False):
        line = next(l for l in invoke(toy, "status").stdout.splitlines() if l.startswith("double"))
        assert f"running  {key[:12]}  by pid {os.getpid()} since" in line, line
    line = next(l for l in invoke(toy, "status").stdout.splitlines() if l.startswith("double"))
    assert line.split()[1] == "missing", line  # never run, its input fresh
    assert store.holder("double", key) is None


def test_force_with_no_stage_named_reruns_the_optional_stages_the_run_reads(toy):
    from tests.engine.test_runner import PICK

    text = toy.yaml.read_text().replace("profiles:", PICK.lstrip("\n") + "profiles:")
    toy.yaml.write_text(text.replace("    description: sums them\n", "    description: sums them\n    optional: true\n"))
    sets = ["--set", "pick.with_total=true"]  # pick, a default target, reads the optional total
    assert invoke(toy, "run", *sets).exit_code == 0
    before = toy.runs()
    assert invoke(toy, "run", "--force", *sets).exit_code == 0
    assert {k: v - before[k] for k, v in toy.runs().items()} == {"source": 1, "double": 1, "total": 1}


def test_inspect_names_the_run_that_makes_the_artifact_and_refuses_a_negative_row(toy):
    toy.run()
    out = invoke(toy, "inspect", "double", "--set", "double.factor=3", "--split", "val")
    hint = f"run `hoi run double --split val --set double.factor=3 --pipeline {toy.yaml}`"
    assert out.exit_code == 1 and hint in out.stderr
    other = toy.root / "other-cache"  # the command names the cache that was asked for
    out = invoke(toy, "inspect", "double", "--cache", str(other))
    assert out.exit_code == 1 and f"run `hoi run double --pipeline {toy.yaml} --cache {other}`" in out.stderr
    out = invoke(toy, "inspect", "source", "--sample", "-1")
    assert out.exit_code == 1 and "--sample -1: a row number must be >= 0" in out.stderr


def _one_line_error(out, *parts):
    err = out.stderr.strip()
    assert out.exit_code == 1 and err.count("\n") == 0 and "Traceback" not in out.output, out.output
    assert all(part in err for part in parts), err


def test_inspect_png_to_a_path_that_cannot_take_it_is_a_one_line_error(toy):
    toy.run()
    blocker = toy.root / "a-file"
    blocker.write_text("")
    for png, parts in [(toy.root, [f"{toy.root}: is a folder; name the picture's file"]),
                       (toy.root / "x.txt", ["x.txt: no image format for the suffix '.txt'; name a .png file"]),
                       (blocker / "x.png", [f"{blocker} or a folder above it is a file, not a folder"])]:
        _one_line_error(invoke(toy, "inspect", "total", "--png", str(png)), str(png), *parts)
    ok = toy.root / "pictures" / "total.png"
    out = invoke(toy, "inspect", "total", "--png", str(ok))
    assert out.exit_code == 0 and ok.stat().st_size > 0


def test_export_to_a_path_that_cannot_take_it_is_a_one_line_error(toy):
    toy.run()
    blocker = toy.root / "a-file"
    blocker.write_text("")
    _one_line_error(invoke(toy, "export", "total", str(blocker), "--format", "txt"), "exists and is not a folder")
    _one_line_error(invoke(toy, "export", "total", str(blocker / "sub"), "--format", "txt"),
                    f"{blocker / 'sub'}: {blocker} or a folder above it is a file, not a folder")
    out = invoke(toy, "export", "total", str(toy.root / "fresh" / "folder"), "--format", "csv")
    assert out.exit_code == 0 and (toy.root / "fresh" / "folder" / "total.csv").read_text().strip() == "110.0"


def test_an_export_replaces_a_folder_only_when_asked_and_leaves_nothing_of_the_last(toy):
    toy.run()
    dest = toy.root / "out"
    (dest / "frame_0099").mkdir(parents=True)  # what an export of a larger artifact left
    _one_line_error(invoke(toy, "export", "total", str(dest), "--format", "txt"),
                    f"{dest}: not empty; name a new or empty folder, or pass --overwrite")
    assert _tree(dest) == ["frame_0099"]
    assert invoke(toy, "export", "total", str(dest), "--format", "txt", "--overwrite").exit_code == 0
    assert _tree(dest) == ["total.txt"]
    assert [p.name for p in toy.root.iterdir() if p.name.startswith(".")] == []  # no staging folder left


def test_a_failed_export_leaves_the_folder_as_it_was_and_names_the_file(toy, monkeypatch):
    import errno

    from tests.engine import toy_total

    def fails_midway(folder, fmt, dest, params):
        (Path(dest) / "part.txt").write_text("half")
        raise OSError(errno.ENOSPC, "No space left on device", str(Path(dest) / "total.txt"))

    toy.run()
    monkeypatch.setattr(toy_total, "export", fails_midway)
    dest = toy.root / "out"
    _one_line_error(invoke(toy, "export", "total", str(dest), "--format", "txt"),
                    f"export to {dest} failed: No space left on device ({dest / 'total.txt'})")
    assert not dest.exists() and [p.name for p in toy.root.iterdir() if p.name.startswith(".")] == []


def test_inspect_sample_indexes_the_per_sample_arrays_only(tmp_path):
    import numpy as np
    import zarr

    from hoi_pipeline.engine.describe import describe_zarr

    g = zarr.open_group(str(tmp_path / "data.zarr"), mode="w")
    g.create_array("score", shape=(3,), dtype="float64")[:] = [0.5, 1.5, 2.5]
    g.create_array("ok", shape=(3,), dtype="bool")[:] = True
    g.create_array("faces", shape=(7, 3), dtype="int32")[:] = np.arange(21).reshape(7, 3)  # concatenated
    lines = {line.split()[0]: line for line in describe_zarr(tmp_path / "data.zarr", sample=1)}
    assert "value 1.5" in lines["score"]
    assert "(not per-sample: whole array)" in lines["faces"] and "max 20" in lines["faces"]
    with pytest.raises(PipelineError, match=r"--sample 3: no such row; .* 3 rows at most \(rows 0 to 2\)"):
        describe_zarr(tmp_path / "data.zarr", sample=3)


def test_stages_lists_graph(toy):
    out = invoke(toy, "stages").stdout
    assert "double" in out and "inputs: source" in out and "outputs: values" in out


def test_light_commands_import_no_heavy_modules(toy):
    """`hoi --help`, `hoi status` and a no-op run must not pay for torch/dask/zarr imports."""
    toy.run()
    probe = (
        "import sys; from hoi_pipeline.cli import app; from typer.testing import CliRunner;"
        f"r = CliRunner().invoke(app, {{args}} + ['--pipeline', {str(toy.yaml)!r}]);"
        "assert r.exit_code == 0, r.output;"
        "print(sorted(m for m in ('torch', 'dask', 'distributed', 'zarr', 'trimesh') if m in sys.modules))"
    )
    for args in (["status"], ["run"], ["stages"]):
        out = subprocess.run([sys.executable, "-c", probe.replace("{args}", repr(args))], capture_output=True,
                             text=True, env=dict(os.environ, HOI_TEST_COUNTER_DIR=str(toy.counters), PYTHONPATH=REPO))
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == "[]", (args, out.stdout)


def test_an_export_never_lands_in_or_around_the_cache_or_replaces_the_working_folder(toy, monkeypatch):
    toy.run()
    for dest in (toy.cache, toy.cache / "total", toy.root):  # the cache, inside it, a folder holding it
        _one_line_error(invoke(toy, "export", "total", str(dest), "--format", "txt", "--overwrite"),
                        "holds the cache", "or lies inside it")
    work = toy.root / "work"
    (work / "notes.txt").parent.mkdir()
    (work / "notes.txt").write_text("mine")
    monkeypatch.chdir(work)
    _one_line_error(invoke(toy, "export", "total", ".", "--format", "txt", "--overwrite"),
                    f"{work}: --overwrite would replace the folder you are working in")
    (work / "notes.txt").unlink()
    assert invoke(toy, "export", "total", ".", "--format", "txt").exit_code == 0  # '.' has a name once resolved
    assert _tree(work) == ["total.txt"] and Path(os.getcwd()) == work  # the folder itself was not renamed


def test_an_export_to_a_symlinked_folder_lands_where_it_points_and_keeps_the_link(toy):
    toy.run()
    real, link = toy.root / "scratch" / "out", toy.root / "out"
    real.mkdir(parents=True)
    link.symlink_to(real, target_is_directory=True)
    assert invoke(toy, "export", "total", str(link), "--format", "txt").exit_code == 0
    assert link.is_symlink() and _tree(real) == ["total.txt"]
    assert sorted(p.name for p in toy.root.iterdir() if p.name.startswith(".")) == []


def test_a_format_the_stage_does_not_offer_is_named_before_the_folder_is_looked_at(toy):
    toy.run()
    dest = toy.root / "out"
    (dest / "old.txt").parent.mkdir()
    (dest / "old.txt").write_text("x")
    _one_line_error(invoke(toy, "export", "total", str(dest), "--format", "pdf"),
                    "unknown export format 'pdf' for total (it exports txt, csv)")
