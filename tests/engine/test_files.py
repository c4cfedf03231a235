"""hoi_pipeline/engine/files.py: a file appears whole under its name, or not at all."""

import pytest

from hoi_pipeline.engine.files import atomic_path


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
