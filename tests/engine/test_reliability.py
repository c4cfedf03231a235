"""Faults a user meets, produced for real: a read-only cache, an export into a mount point or a
read-only folder, a damaged artifact that looks fresh, a cluster that loses its workers, Ctrl-C,
and parameters that cannot work. Where a bind mount cannot be made (not root, or no permission),
a stand-in makes the same writes fail with the same errno."""

import builtins
import contextlib
import errno
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hoi_pipeline.cli import app
from hoi_pipeline.engine.config import load_pipeline, resolve_params
from hoi_pipeline.engine.errors import ConfigError
from tests.engine.conftest import Toy

REPO = Path(__file__).resolve().parents[2]
cli = CliRunner()


def invoke(toy, *args, cache=None):
    extra = ["--cache", str(cache)] if cache else []
    return cli.invoke(app, [*args, "--pipeline", str(toy.yaml), *extra], catch_exceptions=False)


def _one_line(result, *parts):
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 1 and len(lines) == 1, result.output
    assert "Traceback" not in result.output
    for part in parts:
        assert part in lines[0], lines[0]


def _mount(*args) -> bool:
    return subprocess.run(["mount", *args], capture_output=True).returncode == 0


@contextlib.contextmanager
def _stand_in(folder: Path, error: int):
    """What a read-only mount does to this process: every write under ``folder`` raises
    OSError(error)."""
    folder = str(folder.resolve())

    def inside(path) -> bool:
        return isinstance(path, (str, os.PathLike)) and os.path.abspath(os.fspath(path)).startswith(folder)

    def refuse(path):
        raise OSError(error, os.strerror(error), os.fspath(path))

    def guard(real, writes):
        def wrapper(*args, **kwargs):
            for path in writes(*args, **kwargs):
                if inside(path):
                    refuse(path)
            return real(*args, **kwargs)
        return wrapper

    def opened(file, mode="r", *args, **kwargs):
        return [file] if any(c in mode for c in "wax+") else []

    with pytest.MonkeyPatch.context() as m:
        m.setattr(builtins, "open", guard(builtins.open, opened))
        m.setattr(io, "open", guard(io.open, opened))
        m.setattr(os, "open", guard(os.open, lambda path, flags, *a, **k:
                                    [path] if flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT) else []))
        for name in ("mkdir", "unlink", "rmdir", "utime"):
            m.setattr(os, name, guard(getattr(os, name), lambda path, *a, **k: [path]))
        for name in ("rename", "replace"):
            m.setattr(os, name, guard(getattr(os, name), lambda a, b, *r, **k: [a, b]))
        yield


@contextlib.contextmanager
def read_only(folder: Path, mount: bool = True):
    """``folder`` read-only: a read-only bind mount onto itself where this runs as root (and
    ``mount``), else the stand-in (in this process only)."""
    if mount and os.geteuid() == 0 and _mount("--bind", str(folder), str(folder)):
        try:
            if not _mount("-o", "remount,ro,bind", str(folder)):
                raise RuntimeError("could not remount read-only")
            yield
        finally:
            _mount_off(folder)
    else:
        with _stand_in(folder, errno.EROFS):
            yield


def _mount_off(folder: Path) -> None:
    subprocess.run(["umount", str(folder)], check=True)


def _files(folder: Path) -> dict[str, float]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in sorted(folder.rglob("*"))}


# --- a read-only cache ---------------------------------------------------------------------------

@pytest.mark.parametrize("mount", [True, False], ids=["mount", "stand-in"])
@pytest.mark.parametrize("copied", [False, True], ids=["in place", "a copy with other inodes and mtimes"])
def test_a_read_only_cache_is_fully_readable(toy, tmp_path, copied, mount):
    extra = toy.root / "extra.txt"  # a path param: its hash goes through the stat memo
    extra.write_text("e")
    sets = ["--set", f"total.extra={extra}"]
    assert invoke(toy, "run", *sets).exit_code == 0
    cache = toy.cache
    if copied:  # `cp -r`: new inodes, new mtimes; the memo and the fingerprints no longer match
        cache = tmp_path / "copy"
        subprocess.run(["cp", "-r", str(toy.cache), str(cache)], check=True)
    before = _files(cache)
    dest = tmp_path / "exported"
    with read_only(cache, mount):
        for args in (["status"], ["status", "--verify"], ["inspect", "total"], ["inspect", "source", "--json"],
                     ["run"], ["run", "--dry-run"], ["export", "total", str(dest), "--format", "txt"]):
            result = invoke(toy, *args, *sets, cache=cache)
            assert result.exit_code == 0, (args, result.output)
            assert "Traceback" not in result.output
        assert "fresh" in invoke(toy, "status", *sets, cache=cache).stdout
        assert (dest / "total.txt").read_text() == "110.0\n"
        must_write = invoke(toy, "run", "--set", "source.n=5", cache=cache)  # a stage must run
        _one_line(must_write, "stage 'source' must run", f"the cache {cache} cannot be written",
                  "read-only file system", "writable --cache")
    assert _files(cache) == before  # nothing was written, not even tried halfway


def test_a_no_op_run_leaves_the_current_pointers_alone(toy):
    toy.run()
    pointers = {p: p.stat().st_mtime_ns for p in toy.cache.glob("*/current")}
    time.sleep(0.01)
    assert invoke(toy, "run").exit_code == 0
    assert {p: p.stat().st_mtime_ns for p in toy.cache.glob("*/current")} == pointers


# --- exports into a mount point or a folder that cannot be written -------------------------------

@pytest.fixture
def mount_point(tmp_path, monkeypatch):
    """An empty folder that is a mount point (a Docker volume, say): a bind mount where this runs
    as root, else a stand-in that refuses renames across it, as the kernel does (EXDEV)."""
    volume, point = tmp_path / "volume", tmp_path / "mnt"
    volume.mkdir()
    point.mkdir()
    if os.geteuid() == 0 and _mount("--bind", str(volume), str(point)):
        yield point
        _mount_off(point)
        return
    real = os.rename

    def rename(a, b, *args, **kwargs):
        if (str(point) in os.fspath(a)) != (str(point) in os.fspath(b)):
            raise OSError(errno.EXDEV, os.strerror(errno.EXDEV), os.fspath(a))
        return real(a, b, *args, **kwargs)

    monkeypatch.setattr(os, "rename", rename)
    yield point


def test_an_export_into_a_mount_point_stages_on_its_file_system(toy, mount_point):
    toy.run()
    assert invoke(toy, "export", "total", str(mount_point), "--format", "txt").exit_code == 0
    assert sorted(p.name for p in mount_point.iterdir()) == ["total.txt"]
    again = invoke(toy, "export", "total", str(mount_point), "--format", "csv", "--overwrite")
    assert again.exit_code == 0, again.output
    assert sorted(p.name for p in mount_point.iterdir()) == ["total.csv"]  # nothing of the first left
    assert [p.name for p in mount_point.parent.iterdir() if p.name.startswith(".")] == []


def test_leftovers_of_a_killed_export_do_not_make_the_folder_its_own(toy, tmp_path):
    toy.run()
    dest = tmp_path / "out"
    (dest / ".hoi-export-0123abcd").mkdir(parents=True)  # what an export killed midway left in it
    assert invoke(toy, "export", "total", str(dest), "--format", "txt").exit_code == 0
    assert sorted(p.name for p in dest.iterdir()) == ["total.txt"]


def test_an_export_to_a_read_only_folder_says_so_in_one_line(toy, tmp_path):
    toy.run()
    dest = tmp_path / "out"
    dest.mkdir()
    with read_only(dest):
        _one_line(invoke(toy, "export", "total", str(dest), "--format", "txt"),
                  f"{dest}: cannot be written (read-only file system", "export to a writable folder")
        _one_line(invoke(toy, "export", "total", str(dest / "sub"), "--format", "txt"),
                  "read-only file system")
    assert list(dest.iterdir()) == []


def test_an_export_to_a_folder_of_another_user_says_so_in_one_line(toy, tmp_path):
    toy.run()
    dest = tmp_path / "theirs"
    dest.mkdir()
    with _stand_in(dest, errno.EACCES):  # root may write anywhere: the errno a user gets
        _one_line(invoke(toy, "export", "total", str(dest), "--format", "txt"),
                  f"{dest}: cannot be written (permission denied")


# --- a fresh artifact must be whole --------------------------------------------------------------

def test_a_plain_run_refuses_a_fresh_artifact_that_lost_a_chunk(toy):
    toy.run()
    folder = toy.cache / "source" / toy.runner().plan()[0].key[:16]
    chunk = folder / "data.zarr" / "values" / "c" / "1"
    chunk.unlink()  # zarr would read the fill value in its place
    result = invoke(toy, "run")
    _one_line(result, f"source: the artifact {folder} changed on disk", "deleted: data.zarr/values/c/1",
              "`hoi run source --force`")
    assert "fresh, skipped" not in result.stdout
    assert invoke(toy, "run", "source", "--force").exit_code == 0
    assert invoke(toy, "run").exit_code == 0


def test_an_edited_manifest_is_damage(toy):
    toy.run()
    folder = toy.cache / "total" / toy.runner().plan()[-1].key[:16]
    path = folder / "manifest.json"
    manifest = json.loads(path.read_text())
    path.write_text(json.dumps({**manifest, "summary": {**manifest["summary"], "total": 1.0}}, indent=2))
    status = invoke(toy, "status", "--verify")
    assert status.exit_code == 1 and "total            damaged" in status.stdout
    assert f"the manifest {path} was edited after the artifact was made" in status.stdout
    _one_line(invoke(toy, "inspect", "total"), "was edited after the artifact was made", "hoi run total --force")
    _one_line(invoke(toy, "run"), "was edited after the artifact was made")
    path.write_text(json.dumps({**manifest, "params": {**manifest["params"], "offset": 5.0}}, indent=2))
    _one_line(invoke(toy, "export", "total", str(toy.root / "out"), "--format", "txt"), "was edited")


# --- a cluster that loses its workers; Ctrl-C --------------------------------------------------

def _env(toy: Toy) -> dict:
    return dict(os.environ, HOI_TEST_COUNTER_DIR=str(toy.counters), PYTHONPATH=str(REPO))


def _default_sigint() -> None:
    # A suite started in the background by a non-interactive shell (CI's, `cmd &`) inherits SIGINT
    # ignored, and Python then keeps it ignored: give the run a terminal job's default, as Ctrl-C
    # finds it.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _hoi(toy: Toy, *args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hoi_pipeline.cli", *args, "--pipeline", str(toy.yaml)],
                            env=_env(toy), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,  # its own process group, as a terminal's job is
                            preexec_fn=_default_sigint)


def _wait_for_items(toy: Toy, n: int, process: subprocess.Popen, timeout: float = 120) -> None:
    end = time.monotonic() + timeout
    while toy.items("source") < n:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < end, "the run made no progress"
        time.sleep(0.05)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow  # a dask cluster, and the wait for its lost workers
def test_losing_every_worker_of_a_cluster_ends_the_stage_after_a_bounded_wait(toy):
    address = f"tcp://127.0.0.1:{_free_port()}"
    dask = [str(Path(sys.executable).parent / "dask")]
    scheduler = subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                                         "--no-dashboard"], env=_env(toy), stderr=subprocess.DEVNULL)
    worker = subprocess.Popen(dask + ["worker", address, "--no-nanny", "--nthreads", "1", "--no-dashboard"],
                              env=_env(toy), stderr=subprocess.DEVNULL)
    try:
        run = _hoi(toy, "run", "source", "--scheduler", address, "--worker-wait", "3",
                   "--set", "source.n=40", "--set", "source.sleep=0.3")
        _wait_for_items(toy, 5, run)
        worker.kill()  # SIGKILL: the cluster's only worker is gone for good
        worker.wait()
        killed = time.monotonic()
        out, err = run.communicate(timeout=60)
        assert time.monotonic() - killed < 30  # a bounded wait, not forever
        lines = [line for line in err.splitlines() if line.strip() and not line.startswith("  ")]  # not progress lines
        assert run.returncode == 1 and len(lines) == 1 and "Traceback" not in err, err
        assert f"the dask scheduler {address} has had no worker for 3 s" in lines[0]
        assert "the stage stops, keeping the chunks it finished (" in lines[0] and "rerun to resume" in lines[0]
        kept = int(lines[0].split("finished (")[1].split(" of ")[0])
        assert kept >= 1
        markers = list((toy.cache / "source").glob(".partial-*/.chunks/*.done"))
        assert len(markers) == kept
    finally:
        for p in (worker, scheduler):
            p.kill()
            p.wait()
    before = toy.items("source")
    assert toy.run("source", sets=["source.n=40", "source.sleep=0.3"]) == {"source": 1, "double": 0, "total": 0}
    assert toy.items("source") - before <= 40 - 2 * kept  # resumed: the kept chunks are not redone


@pytest.mark.slow  # a run in a process of its own, stopped by SIGINT
@pytest.mark.parametrize("scheduler", ["sync", "processes"])
def test_ctrl_c_says_in_one_line_what_was_kept_and_exits_130(toy, scheduler):
    run = _hoi(toy, "run", "source", "--scheduler", scheduler, "--set", "source.n=40", "--set", "source.sleep=0.2")
    _wait_for_items(toy, 4, run)
    time.sleep(0.3)
    os.killpg(run.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole foreground group
    out, err = run.communicate(timeout=60)
    assert run.returncode == 130, err
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("  ")]  # not progress lines
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("source: interrupted; ") and lines[0].endswith(" of 20 chunks kept; rerun to resume")
    kept = int(lines[0].split("; ")[1].split(" of ")[0])
    assert len(list((toy.cache / "source").glob(".partial-*/.chunks/*.done"))) == kept


# --- parameters that cannot work -----------------------------------------------------------------

def test_an_empty_profile_name_is_refused_naming_the_option(toy):
    result = invoke(toy, "run", "--profile", "")
    _one_line(result, "--profile '': an empty profile name", "valid profiles: tiny, big")
    assert not toy.cache.exists()
    with pytest.raises(ConfigError, match="an empty profile name"):
        resolve_params(load_pipeline(toy.yaml), profile="  ")


@pytest.mark.parametrize("expr, message", [
    ("dataset.image_width=0", "dataset.image_width: 0 is below its minimum 32"),
    ("dataset.image_height=12", "dataset.image_height: 12 is below its minimum 24"),
    ("dataset.n_test=-2", "dataset.n_test: -2 is below its minimum -1"),
    ("dataset.shapes_per_category=0", "dataset.shapes_per_category: 0 is below its minimum 1"),
    ("dataset.max_tries=0", "dataset.max_tries: 0 is below its minimum 1"),
    ("dataset.chunk_size=-1", "dataset.chunk_size: -1 is below its minimum 1"),
])
def test_dataset_sizes_and_counts_that_cannot_work_are_refused_naming_the_key(tmp_path, expr, message):
    yaml = tmp_path / "pipeline.yaml"
    yaml.write_text(textwrap.dedent("""
        stages:
          dataset:
            module: stages.dataset
    """))
    pipe = load_pipeline(yaml)
    with pytest.raises(ConfigError, match=f"^{message}$"):
        resolve_params(pipe, sets=[expr])
    resolve_params(pipe, sets=["dataset.image_width=32", "dataset.image_height=24", "dataset.n_train=-1"])


def test_the_stand_in_refuses_what_a_read_only_mount_refuses(tmp_path):
    """The stand-in used where no mount can be made, checked against the kinds of writes the
    engine does."""
    folder = tmp_path / "ro"
    folder.mkdir()
    (folder / "a").write_text("a")
    with _stand_in(folder, errno.EROFS):
        assert (folder / "a").read_text() == "a"
        for write in (lambda: (folder / "b").write_text("b"), lambda: (folder / "d").mkdir(),
                      lambda: os.replace(folder / "a", folder / "c"), lambda: (folder / "e").touch(),
                      lambda: open(folder / "a", "a+")):
            with pytest.raises(OSError) as caught:
                write()
            assert caught.value.errno == errno.EROFS
    shutil.rmtree(folder)
