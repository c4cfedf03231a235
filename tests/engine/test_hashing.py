"""Tree hashes and stat fingerprints (engine/hashing.py) against a naive reference."""

import hashlib
import os

import pytest

from hoi_pipeline.engine.hashing import changed_files, file_hashes, sha256_file, sha256_tree, stat_fingerprint, tree_digest


def _naive_tree_hash(root):
    """The documented formula, walked with os.walk: sorted (relative path, sha256 of the file)."""
    rows = []
    for folder, _, names in os.walk(root):
        for name in names:
            path = os.path.join(folder, name)
            rows.append((os.path.relpath(path, root).replace(os.sep, "/"), sha256_file(path)))
    h = hashlib.sha256()
    for rel, digest in sorted(rows):
        h.update(rel.encode() + b"\0" + digest.encode() + b"\n")
    return h.hexdigest()


def _tree(root):
    (root / "a" / "b").mkdir(parents=True)
    (root / "top.txt").write_text("top")
    (root / "a" / "one.bin").write_bytes(b"\x00\x01")
    (root / "a" / "b" / "two.txt").write_text("two")
    return root


def test_a_tree_hash_is_the_sorted_file_hashes_and_an_empty_folder_changes_it(tmp_path):
    root = _tree(tmp_path / "t")
    before, fingerprint = sha256_tree(root), stat_fingerprint(root)
    assert before == _naive_tree_hash(root)  # no empty folder: files alone, as always
    (root / "a" / "Date01_Sub00_boxlarge_hand").mkdir()  # BEHAVE lists sequence folders
    assert sha256_tree(root) != before and stat_fingerprint(root) != fingerprint
    (root / "a" / "Date01_Sub00_boxlarge_hand").rmdir()
    assert sha256_tree(root) == before and stat_fingerprint(root) == fingerprint


def test_a_file_edit_changes_the_hash_and_a_copy_keeps_it(tmp_path):
    import shutil

    root = _tree(tmp_path / "t")
    before = sha256_tree(root)
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    assert sha256_tree(copy) == before
    (copy / "a" / "b" / "two.txt").write_text("tw0")
    assert sha256_tree(copy) != before


def test_excluded_paths_and_symlinked_folders(tmp_path):
    root = _tree(tmp_path / "t")
    before = sha256_tree(root)
    (root / "manifest.json").write_text("{}")
    assert sha256_tree(root, exclude=["manifest.json"]) == before
    outside = _tree(tmp_path / "outside")
    (root / "linked").symlink_to(outside, target_is_directory=True)
    with_link = sha256_tree(root, exclude=["manifest.json"])
    assert with_link != before  # the linked folder's files count
    (outside / "a" / "one.bin").write_bytes(b"changed")
    assert sha256_tree(root, exclude=["manifest.json"]) != with_link
    (outside / "loop").symlink_to(outside, target_is_directory=True)  # a cycle ends
    assert isinstance(sha256_tree(root), str)


def test_file_hashes_give_the_tree_hash_and_name_what_changed(tmp_path):
    root = _tree(tmp_path / "t")
    recorded = {rel: h[:16] for rel, h in file_hashes(root).items()}  # the artifact's listing keeps 16 digits
    assert tree_digest(file_hashes(root)) == sha256_tree(root)
    assert changed_files(recorded, file_hashes(root)) == {"changed": [], "added": [], "deleted": []}
    (root / "a" / "one.bin").write_bytes(b"\x00\x02")
    (root / "top.txt").unlink()
    (root / "a" / "new.txt").write_text("new")
    (root / "empty").mkdir()
    assert changed_files(recorded, file_hashes(root)) == {
        "changed": ["a/one.bin"], "added": ["a/new.txt", "empty/"], "deleted": ["top.txt"]}


@pytest.mark.parametrize("memo", ["[1, 2]", "null", '{"FILE": 3}', '{"FILE": [1]}', "{not json"])
def test_a_damaged_hash_memo_is_read_as_empty_and_rehashes(tmp_path, memo):
    from hoi_pipeline.engine.hashing import HashMemo

    f = tmp_path / "data.bin"
    f.write_bytes(b"abc")
    (tmp_path / "memo.json").write_text(memo.replace("FILE", str(f.resolve())))  # an entry for the file itself
    assert HashMemo(tmp_path / "memo.json")(f) == sha256_file(f)
