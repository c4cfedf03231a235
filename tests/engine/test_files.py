"""hoi_pipeline/engine/files.py: a file or an export folder appears whole under its name, or not at all."""

from pathlib import Path

import pytest

from hoi_pipeline.engine.files import atomic_path, publish_folder, staging_folder


def test_the_file_appears_when_the_block_ends(tmp_path):
    out = tmp_path / "mesh.obj"
    with atomic_path(out) as tmp:
        tmp.write_text("v 0 0 0\n")
        assert not out.exists()  # nothing under the final name while it is being written
    assert out.read_text() == "v 0 0 0\n"
    assert [p.name for p in tmp_path.iterdir()] == ["mesh.obj"]


def test_a_writer_stopped_midway_leaves_the_old_file_and_no_torn_one(tmp_path):
    out = tmp_path / "mesh.obj"
    out.write_text("the previous export\n")
    with pytest.raises(KeyboardInterrupt):  # as Ctrl-C (or a kill) would stop it
        with atomic_path(out) as tmp:
            tmp.write_text("v 0 0")
            raise KeyboardInterrupt
    assert out.read_text() == "the previous export\n"
    assert [p.name for p in tmp_path.iterdir()] == ["mesh.obj"]


def test_the_temporary_name_is_hidden_and_beside_the_file(tmp_path):
    with atomic_path(tmp_path / "sub" / "a.h5") as tmp:
        assert tmp.parent == tmp_path / "sub" and tmp.name.startswith(".a.h5.") and tmp.suffix == ".tmp"
        tmp.parent.mkdir()
        tmp.write_bytes(b"x")
    assert (tmp_path / "sub" / "a.h5").read_bytes() == b"x"


def _tree(root):
    return {p.relative_to(root).as_posix(): p.read_text() for p in sorted(root.rglob("*")) if p.is_file()}


def _staged(dest, files):
    with staging_folder(dest) as staging:
        for rel, text in files.items():
            (staging / rel).parent.mkdir(parents=True, exist_ok=True)
            (staging / rel).write_text(text)
        yield staging


def test_publishing_a_staged_export_replaces_the_folder_or_merges_its_entries(tmp_path):
    dest = tmp_path / "models"
    dest.mkdir()
    (dest / "train_a.pt").write_text("old a")
    (dest / "train_b.pt").write_text("b")
    (dest / "figures").mkdir()
    (dest / "figures" / "stale.png").write_text("stale")
    for staging in _staged(dest, {"train_a.pt": "new a", "figures/new.png": "new"}):
        publish_folder(staging, dest, merge=True)  # same-named entries replaced whole, others kept
    assert _tree(dest) == {"train_a.pt": "new a", "train_b.pt": "b", "figures/new.png": "new"}
    for staging in _staged(dest, {"report.md": "r"}):
        publish_folder(staging, dest, merge=False)  # the folder becomes the export
    assert _tree(dest) == {"report.md": "r"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["models"]  # no staging or set-aside folder left


def test_a_merge_moves_entries_in_the_order_they_were_written_and_replaces_links_not_their_targets(tmp_path, monkeypatch):
    import os
    import time

    dest, elsewhere = tmp_path / "models", tmp_path / "elsewhere"
    dest.mkdir()
    elsewhere.mkdir()
    (elsewhere / "keep.pt").write_text("not mine")
    (dest / "train_a.pt").symlink_to(elsewhere / "keep.pt")
    moved = []
    real_rename = os.rename
    monkeypatch.setattr(os, "rename", lambda a, b: moved.append(Path(b)) or real_rename(a, b))
    with staging_folder(dest) as staging:
        (staging / "train_a.pt").write_text("new a")
        time.sleep(0.01)
        (staging / "train_a.json").write_text("its record")  # written after: must land after
        publish_folder(staging, dest, merge=True)
    landed = [p.name for p in moved if p.parent == dest]  # into models/, not aside
    assert landed.index("train_a.pt") < landed.index("train_a.json")
    assert (elsewhere / "keep.pt").read_text() == "not mine"  # the link went, not what it pointed to
    assert not (dest / "train_a.pt").is_symlink() and (dest / "train_a.pt").read_text() == "new a"


def test_replacing_a_folder_keeps_the_folder_itself(tmp_path):
    dest = tmp_path / "out"
    dest.mkdir()
    (dest / "stale.txt").write_text("old")
    inode = dest.stat().st_ino
    for staging in _staged(dest, {"report.md": "r"}):
        publish_folder(staging, dest, merge=False)
    assert dest.stat().st_ino == inode and _tree(dest) == {"report.md": "r"}  # the working folder could be it
