"""Content hashes for cache keys: canonical JSON of small records, sha256 of files and folders."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable, Iterable

_BLOCK = 1 << 20


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no whitespace: equal records give equal strings."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def sha256_json(obj: Any) -> str:
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(_BLOCK):
            h.update(block)
    return h.hexdigest()


def _files_under(root: Path, exclude: Iterable[str]) -> list[str]:
    """The files under root as relative POSIX paths, sorted, and each empty folder below root as
    its path with a trailing "/": a reader may list folders (BEHAVE's splits are its sequence
    folders), so adding an empty one must change the hash; a tree without empty folders hashes as
    if folders were not listed. Symlinked folders are followed (large datasets are often linked
    in), each real folder once, so a link cycle ends.

    Strings and os.scandir rather than Path objects: an artifact holds tens of thousands of zarr
    chunk files in as many folders, and this runs before every stage that reads one.
    """
    excluded = set(exclude)
    files, seen, todo = [], set(), [("", os.fspath(root))]
    while todo:
        rel, folder = todo.pop()
        st = os.stat(folder)
        if (st.st_dev, st.st_ino) in seen:
            continue
        seen.add((st.st_dev, st.st_ino))
        empty = True
        with os.scandir(folder) as entries:
            for entry in entries:
                name = f"{rel}/{entry.name}" if rel else entry.name
                if name in excluded:
                    continue
                empty = False
                if entry.is_dir(follow_symlinks=True):
                    todo.append((name, entry.path))
                else:
                    files.append(name)
        if empty and rel:
            files.append(rel + "/")
    return sorted(files)


def stat_fingerprint(path: Path, exclude: Iterable[str] = ()) -> str:
    """sha256 of a folder's sorted (relative path, size, mtime) list: reads no file, so it is
    cheap for an artifact of many gigabytes, and any write, truncation, addition or deletion
    changes it. A copy that does not keep mtimes changes it too: callers fall back to
    :func:`sha256_tree` to tell a copy from a change."""
    root = os.fspath(path)
    rows = []
    for rel in _files_under(Path(root), exclude):
        if rel.endswith("/"):  # an empty folder: its name is its content
            rows.append([rel, 0, 0])
            continue
        st = os.stat(os.path.join(root, rel))
        rows.append([rel, st.st_size, st.st_mtime_ns])
    return sha256_json(rows)


def file_hashes(path: Path, exclude: Iterable[str] = (),
                file_hash: Callable[[Path], str] = sha256_file) -> dict[str, str]:
    """Each file under a folder (relative POSIX path) with its hash, in sorted order; an empty
    folder is listed as its path with a trailing "/" and an empty hash (its name is its content).
    ``exclude`` and ``file_hash`` as in :func:`sha256_tree`."""
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(path)
    return {rel: "" if rel.endswith("/") else file_hash(path / rel) for rel in _files_under(path, exclude)}


def tree_digest(hashes: dict[str, str]) -> str:
    """The folder hash of :func:`sha256_tree` from its :func:`file_hashes`."""
    h = hashlib.sha256()
    for rel in sorted(hashes):
        h.update(rel.encode() + b"\0" + hashes[rel].encode() + b"\n")
    return h.hexdigest()


def sha256_tree(path: Path, exclude: Iterable[str] = (), file_hash: Callable[[Path], str] = sha256_file) -> str:
    """Hash of a file, or of a folder as the sorted list of (relative path, file hash).

    ``exclude`` lists relative POSIX paths (files or folders) to leave out, e.g. the manifest
    that itself records the hash. ``file_hash`` may be a memoising hasher (:class:`HashMemo`).
    """
    path = Path(path)
    if path.is_file():
        return file_hash(path)
    return tree_digest(file_hashes(path, exclude, file_hash))


def changed_files(recorded: dict[str, str], now: dict[str, str]) -> dict[str, list[str]]:
    """The paths that differ between two :func:`file_hashes` listings, by kind (sorted lists):
    ``changed`` (in both, another hash), ``added`` and ``deleted``. Recorded hashes may be
    prefixes of the full ones (an artifact's files listing keeps 16 hex digits)."""
    return {
        "changed": sorted(r for r in recorded.keys() & now.keys() if not now[r].startswith(recorded[r])),
        "added": sorted(now.keys() - recorded.keys()),
        "deleted": sorted(recorded.keys() - now.keys()),
    }


class HashMemo:
    """File hashes remembered by (size, mtime, inode), as DVC does, so that a large external
    dataset (BEHAVE is hundreds of GB) is read once, not at every `hoi status`."""

    def __init__(self, path: Path):
        self.path = Path(path)
        try:
            memo = json.loads(self.path.read_text())
        except (OSError, ValueError):
            memo = None
        # a damaged memo only costs a rehash: anything but a mapping is read as empty
        self._memo = memo if isinstance(memo, dict) else {}
        self._dirty = False

    def __call__(self, file: Path) -> str:
        st = os.stat(file)
        sig = [st.st_size, st.st_mtime_ns, st.st_ino]
        key = str(Path(file).resolve())
        hit = self._memo.get(key)
        if isinstance(hit, list) and len(hit) == 2 and hit[0] == sig and isinstance(hit[1], str):
            return hit[1]
        digest = sha256_file(file)
        self._memo[key] = [sig, digest]
        self._dirty = True
        return digest

    def save(self) -> None:
        """Write the memo if it learnt a hash. It only saves rehashing: a cache that cannot be
        written (a read-only mount, a full disk) goes without, and every command still reads."""
        if not self._dirty:
            return
        self._dirty = False
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(self._memo))
            os.replace(tmp, self.path)
        except OSError:
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
