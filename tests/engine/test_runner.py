"""What reruns and what does not, as "did run / didn't run" tables over a toy pipeline."""

import json
import os
import re
import shutil

import pytest

from hoi_pipeline.engine.errors import ConfigError, MissingInputError, PipelineError, StageFailed
from hoi_pipeline.engine.store import FILES, UNHASHED
from tests.engine import toy_double
from tests.engine.toy_stages import count

ALL = {"source": 1, "double": 1, "total": 1}
NONE = {"source": 0, "double": 0, "total": 0}


def test_first_run_runs_all_second_run_nothing(toy):
    assert toy.run() == ALL
    assert toy.run() == NONE
    assert any("fresh, skipped" in line for line in toy.logs)


@pytest.mark.parametrize(
    "sets, expected",
    [
        # a hashed param that changes the output reruns the stage and everything downstream
        (["source.scale=2.0"], ALL),
        (["double.factor=3"], {"source": 0, "double": 1, "total": 1}),
        (["total.offset=1"], {"source": 0, "double": 0, "total": 1}),
        # unhashed params (workers, sleep) rerun nothing
        (["source.workers=7"], NONE),
        (["source.sleep=0.001"], NONE),
        # an upstream rerun with identical output lets downstream stages skip
        (["source.comment=hello"], {"source": 1, "double": 0, "total": 0}),
    ],
)
def test_what_reruns_after_a_change(toy, sets, expected):
    toy.run()
    assert toy.run(sets=sets) == expected


def test_an_omit_default_param_at_its_default_stays_out_of_the_key(toy):
    runner = toy.runner()
    runner.run()
    hashes = {"source": runner.state("source", {}).key}
    assert "offset" not in runner.key_material("double", hashes)["params"]  # as before the param existed
    assert "factor" in runner.key_material("double", hashes)["params"]
    assert toy.run(sets=["double.offset=0.5"]) == {"source": 0, "double": 1, "total": 1}
    assert toy.runner(["double.offset=0.5"]).key_material("double", hashes)["params"]["offset"] == 0.5
    assert toy.run(sets=["double.offset=0.0"]) == NONE  # back at the default: the first artifacts


def test_reason_for_rerun_is_reported(toy):
    toy.run()
    toy.logs.clear()
    toy.run(sets=["source.scale=2.0"])
    assert any("source: running (param scale: 1.0 -> 2.0)" in line for line in toy.logs), toy.logs
    assert any("double: running (input source changed)" in line for line in toy.logs), toy.logs


def test_the_reason_for_a_path_param_names_its_file_not_the_keyed_value(toy):
    extra = toy.root / "extra.txt"
    extra.write_text("a")
    toy.run()
    without = toy.runner().plan()[2].key
    toy.logs.clear()
    toy.run(sets=[f"total.extra={extra}"])
    assert "total: running (file of extra now given)" in toy.logs, toy.logs
    extra.write_text("b")
    toy.run(sets=[f"total.extra={extra}"])
    assert "total: running (file of extra changed)" in toy.logs, toy.logs
    shutil.rmtree(toy.cache / "total" / without[:16])  # else the first artifact is fresh again
    toy.run()
    assert "total: running (file of extra no longer given)" in toy.logs, toy.logs


def test_deleted_artifact_reruns(toy):
    toy.run()
    key = toy.runner().plan()[1].key
    shutil.rmtree(toy.cache / "double" / key[:16])
    # double reruns; its output is the same bytes, so total stays fresh
    assert toy.run() == {"source": 0, "double": 1, "total": 0}


def test_force_reruns_named_stage_only(toy):
    toy.run()
    assert toy.run("double", force=["double"]) == {"source": 0, "double": 1, "total": 0}


def test_external_file_content_enters_the_key(toy):
    extra = toy.root / "extra.txt"
    extra.write_text("a")
    toy.run(sets=[f"total.extra={extra}"])
    assert toy.run(sets=[f"total.extra={extra}"]) == NONE
    extra.write_text("b")
    assert toy.run(sets=[f"total.extra={extra}"]) == {"source": 0, "double": 0, "total": 1}


def _files(folder):
    return sorted(f for f in folder.rglob("*") if f.is_file() and f.name not in UNHASHED)


@pytest.mark.parametrize("damage", ["truncate", "delete", "rewrite"])
def test_a_damaged_upstream_artifact_is_refused_before_a_stage_reads_it(toy, damage):
    toy.run()
    key = toy.runner().plan()[0].key
    chunk = max(_files(toy.cache / "source" / key[:16]), key=lambda f: f.stat().st_size)
    if damage == "truncate":
        chunk.write_bytes(chunk.read_bytes()[:5])
    elif damage == "delete":
        chunk.unlink()  # zarr would read the fill value in its place, silently
    else:
        chunk.write_bytes(bytes(reversed(chunk.read_bytes())))  # same size, other bytes
    kind = "deleted" if damage == "delete" else "changed"
    rel = re.escape(chunk.relative_to(toy.cache / "source" / key[:16]).as_posix())
    with pytest.raises(MissingInputError, match=rf"source: the artifact .* changed on disk after it was made \({kind}: {rel}: its content .* "
                                                rf"`hoi run source --force`"):
        toy.run("double", force=["double"])
    assert toy.run("source", force=["source"]) == {"source": 1, "double": 0, "total": 0}
    assert toy.run("double", force=["double"]) == {"source": 0, "double": 1, "total": 0}  # rebuilt: read again


def test_the_damage_message_names_added_files_and_counts_the_rest(toy):
    toy.run()
    folder = toy.cache / "source" / toy.runner().plan()[0].key[:16]
    for i in range(5):
        (folder / f"stray{i}.txt").write_text("x")
    with pytest.raises(MissingInputError, match=r"\(added: stray0.txt, stray1.txt, stray2.txt and 2 more: "):
        toy.run("double", force=["double"])


def test_an_artifact_without_a_files_listing_still_reports_its_damage(toy):
    toy.run()  # an artifact made before the listing existed, or with it lost
    folder = toy.cache / "source" / toy.runner().plan()[0].key[:16]
    (folder / FILES).unlink()
    assert toy.run("double", force=["double"]) == {"source": 0, "double": 1, "total": 0}  # not damage by itself
    (folder / "stray.txt").write_text("x")
    for listing in (None, "[1, 2]", '{"a": 3}'):  # lost, or damaged itself (it is in no hash)
        if listing is not None:
            (folder / FILES).write_text(listing)
        with pytest.raises(MissingInputError, match=r"changed on disk after it was made \(a file in it was edited"):
            toy.run("double", force=["double"])


def test_a_run_checks_each_input_artifact_once_and_not_those_it_made(toy, monkeypatch):
    from hoi_pipeline.engine.store import ArtifactStore

    checked = []
    real = ArtifactStore.verify
    monkeypatch.setattr(ArtifactStore, "verify", lambda self, stage, key: checked.append(stage) or real(self, stage, key))
    toy.run()
    assert checked == []  # every input was committed by this very run
    runner = toy.runner()
    runner.run(force=["double", "total"])
    assert checked == ["source"]  # double's input; total reads the double this run made
    runner.artifact("source")
    assert checked == ["source"]  # already checked by this runner


def test_a_copy_that_lost_the_mtimes_is_not_taken_for_damage(toy):
    toy.run()
    key = toy.runner().plan()[0].key
    folder = toy.cache / "source" / key[:16]
    before = json.loads((folder / "manifest.json").read_text())["stat_fingerprint"]
    for f in _files(folder):
        os.utime(f, ns=(1, 1))  # what `cp -r` without -p does to every file
    assert toy.run("double", force=["double"]) == {"source": 0, "double": 1, "total": 0}
    after = json.loads((folder / "manifest.json").read_text())
    assert after["stat_fingerprint"] != before  # the content hash matched: the new stat is recorded
    assert sorted(p.name for p in folder.parent.iterdir() if p.name.endswith(".tmp")) == []


def test_a_param_out_of_range_fails_before_any_stage_runs(toy):
    with pytest.raises(ConfigError, match="double.factor: -1.0 must be > 0"):
        toy.run(sets=["double.factor=-1"])
    assert not (toy.cache / "source").exists()  # source would have run first
    with pytest.raises(ConfigError, match="double.factor: -1.0 must be > 0"):
        toy.runner(sets=["double.factor=-1"]).run(dry_run=True)
    toy.run()
    assert toy.run(sets=["double.offset=1.0"]) == {"source": 0, "double": 1, "total": 1}  # checked, valid


def test_a_path_param_keys_on_the_content_not_the_name(toy):
    first = toy.root / "extra.txt"
    first.write_text("a")
    toy.run(sets=[f"total.extra={first}"])
    moved = toy.root / "sub" / "renamed.txt"
    moved.parent.mkdir()
    first.rename(moved)
    assert toy.run(sets=[f"total.extra={moved}"]) == NONE  # moved: the same content, the same key
    assert toy.run(sets=["total.extra=sub/renamed.txt"]) == NONE  # relative to pipeline.yaml: the same file
    moved.write_text("b")
    assert toy.run(sets=["total.extra=sub/renamed.txt"]) == {"source": 0, "double": 0, "total": 1}


def test_a_relative_path_param_names_the_same_file_from_any_working_directory(toy, tmp_path, monkeypatch):
    (toy.root / "extra.txt").write_text("beside pipeline.yaml")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    toy.run(sets=["total.extra=extra.txt"])
    runner = toy.runner(sets=["total.extra=extra.txt"])
    state, _ = runner.artifact("total")
    manifest = runner.store.manifest("total", state.key)
    assert manifest["summary"]["extra"] == "beside pipeline.yaml"  # the stage opened the same file
    assert manifest["params"]["extra"] == "extra.txt"  # the key keeps the value as written


def test_a_stage_that_sets_torchs_threads_leaves_the_next_stage_the_count_it_found(toy, monkeypatch):
    """Under the sync scheduler a stage's per-item work runs in this process: a thread count it
    sets must not carry over to the stages after it (they would compute other bytes)."""
    import torch

    import tests.engine.toy_stages as toy_stages

    real, seen = toy_stages.square, []

    def one_thread_square(i, **kw):
        torch.set_num_threads(1)  # as the dataset's frame generator does
        return real(i, **kw)

    def double_run(ctx, p, run=toy_double.run):
        seen.append(torch.get_num_threads())
        return run(ctx, p)

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        monkeypatch.setattr(toy_stages, "square", one_thread_square)
        monkeypatch.setattr(toy_double, "run", double_run)
        toy.run("double")
        assert seen == [2] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_crash_leaves_no_complete_artifact_and_rerun_resumes_chunks(toy):
    # n=6 in chunks of 2: chunk 0 (items 0, 1) finishes, chunk 1 fails on item 3
    with pytest.raises(StageFailed, match="injected failure at item 3"):
        toy.run("source", sets=["source.fail_at=3"])
    source_dir = toy.cache / "source"
    assert [p.name for p in source_dir.iterdir() if not p.name.startswith(".")] == []  # no artifact, no current
    partial = list(source_dir.glob(".partial-*"))
    assert len(partial) == 1 and (partial[0] / ".chunks" / "progress.txt").exists()  # the stage's scratch is kept
    assert toy.items("source") == 4  # items 0..3 were called; 3 raised
    assert count("source.resumed", toy.counters) == 0

    assert toy.run("source") == {"source": 1, "double": 0, "total": 0}
    assert toy.items("source") == 4 + 4  # only chunks 1 and 2 (items 2..5) ran again
    assert count("source.resumed", toy.counters) == 1  # the rerun found the scratch file
    assert list(source_dir.glob(".partial-*")) == []
    assert not list(source_dir.rglob("progress.txt"))  # and the committed artifact does not hold it
    manifest = json.loads(next(p for p in source_dir.iterdir() if p.is_dir() and not p.name.startswith(".")).joinpath("manifest.json").read_text())
    assert manifest["summary"] == {"n": 6, "sum": float(sum(i * i for i in range(6)))}


def test_manifest_records_key_params_inputs_summary_timings_versions(toy):
    toy.run()
    st = toy.runner().plan()[1]
    m = json.loads((toy.cache / "double" / st.key[:16] / "manifest.json").read_text())
    assert m["key"] == st.key
    assert m["params"] == {"factor": 2.0, "offset": 0.0}  # every param is recorded, keyed or not
    assert set(m["inputs"]) == {"source"} and len(m["inputs"]["source"]["content_hash"]) == 64
    assert m["summary"] == {"n": 6}
    assert m["timings"]["seconds"] >= 0
    assert "numpy" in m["versions"] and "python" in m["versions"]
    assert (toy.cache / "double" / "current").read_text().strip() == st.key


def test_status_reports_fresh_stale_missing_pending(toy):
    states = {s.name: s.status for s in toy.runner().plan()}
    assert states == {"source": "missing", "double": "pending", "total": "pending"}
    toy.run()
    assert {s.name: s.status for s in toy.runner().plan()} == {"source": "fresh", "double": "fresh", "total": "fresh"}
    stale = {s.name: s for s in toy.runner(sets=["double.factor=5"]).plan()}
    assert stale["double"].status == "stale" and "factor" in stale["double"].reason
    assert stale["total"].status == "pending"


def test_external_folder_hash_is_memoised_and_tracks_edits(toy, monkeypatch):
    import hoi_pipeline.engine.hashing as hashing

    folder = toy.root / "ext"
    folder.mkdir()
    (folder / "a.bin").write_bytes(b"1" * 100)
    (folder / "b.bin").write_bytes(b"2" * 100)
    reads = []
    real = hashing.sha256_file
    monkeypatch.setattr(hashing, "sha256_file", lambda p: reads.append(p.name) or real(p))
    sets = [f"total.extra={folder}"]
    toy.run(sets=sets)
    assert sorted(reads) == ["a.bin", "b.bin"]
    reads.clear()
    assert toy.run(sets=sets) == NONE and reads == []  # a new runner re-reads nothing unchanged
    (folder / "b.bin").write_bytes(b"3" * 101)
    assert toy.run(sets=sets) == {"source": 0, "double": 0, "total": 1}
    assert reads == ["b.bin"]


def test_an_external_folder_keys_on_the_files_behind_its_symlinked_folders(toy, tmp_path):
    data = tmp_path / "elsewhere" / "sequences"
    data.mkdir(parents=True)
    (data / "frame.jpg").write_bytes(b"1")
    root = toy.root / "root"
    root.mkdir()
    (root / "sequences").symlink_to(data)  # large datasets are often linked in
    (data / "loop").symlink_to(root)  # a link cycle must end
    sets = [f"total.extra={root}"]
    toy.run(sets=sets)
    assert toy.run(sets=sets) == NONE
    (data / "frame.jpg").write_bytes(b"2")
    assert toy.run(sets=sets) == {"source": 0, "double": 0, "total": 1}


PICK = """
  pick:
    module: tests.engine.toy_pick
    description: reads total only when asked
    inputs: [double, total]
    outputs: [values]
"""


def test_an_input_the_params_do_not_read_neither_runs_nor_enters_the_key(toy):
    toy.yaml.write_text(toy.yaml.read_text().replace("profiles:", PICK.lstrip("\n") + "profiles:"))

    def run_pick(*sets):
        before = count("pick.runs", toy.counters), toy.runs()["total"]
        toy.runner(sets).run(["pick"])
        return count("pick.runs", toy.counters) - before[0], toy.runs()["total"] - before[1]

    assert toy.runner().closure(["pick"]) == ["source", "double", "pick"]
    assert toy.runner(["pick.with_total=true"]).closure(["pick"]) == ["source", "double", "total", "pick"]
    # without the total: total never runs, and a change of it leaves pick fresh
    assert run_pick() == (1, 0)
    assert run_pick("total.offset=1") == (0, 0)
    manifest = json.loads(next((toy.cache / "pick").glob("*/manifest.json")).read_text())
    assert set(manifest["inputs"]) == {"double"} and set(manifest["key_material"]["inputs"]) == {"double"}
    # with it: total runs first, enters the key, and a change of it reruns pick
    toy.logs.clear()
    assert run_pick("pick.with_total=true") == (1, 1)
    assert any("pick: running (param total_weight: null -> 1.0; param with_total: false -> true; input total now read)" in line for line in toy.logs)
    assert run_pick("pick.with_total=true", "total.offset=1") == (1, 1)
    assert run_pick("pick.with_total=true", "total.offset=1") == (0, 0)
    with pytest.raises(MissingInputError, match="'pick' reads 'total', which is not among its inputs"):
        run_pick("pick.peek=true")
    with pytest.raises(PipelineError, match="inputs_used names source"):
        toy.runner(["pick.undeclared=true"]).run(["pick"])


def test_a_param_the_params_make_unused_stays_out_of_the_key(toy):
    toy.yaml.write_text(toy.yaml.read_text().replace("profiles:", PICK.lstrip("\n") + "profiles:"))

    def pick_runs(*sets):
        before = count("pick.runs", toy.counters)
        toy.runner(sets).run(["pick"])
        return count("pick.runs", toy.counters) - before

    assert pick_runs() == 1
    assert pick_runs("pick.total_weight=2") == 0  # not read without the total: the same key
    manifest = json.loads(next((toy.cache / "pick").glob("*/manifest.json")).read_text())
    assert "total_weight" not in manifest["key_material"]["params"]
    assert pick_runs("pick.with_total=true") == 1
    assert pick_runs("pick.with_total=true", "pick.total_weight=2") == 1  # read now: a new key
    assert pick_runs("pick.with_total=true", "pick.total_weight=2") == 0
    with pytest.raises(PipelineError, match="params_unused names no_such_param"):
        toy.runner(["pick.unknown_param=true"]).run(["pick"])


def test_an_optional_stage_runs_only_when_named_or_read(toy):
    text = toy.yaml.read_text().replace("profiles:", PICK.lstrip("\n") + "profiles:")
    toy.yaml.write_text(text.replace("    description: sums them\n", "    description: sums them\n    optional: true\n"))
    assert toy.runner().pipeline.default_targets == ["source", "double", "pick"]
    assert toy.run() == {"source": 1, "double": 1, "total": 0}
    assert toy.run(sets=["pick.with_total=true"]) == {"source": 0, "double": 0, "total": 1}
    assert toy.run("total", sets=["total.offset=1"]) == {"source": 0, "double": 0, "total": 1}
