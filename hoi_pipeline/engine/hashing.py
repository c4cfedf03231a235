"""Content hashes for cache keys: canonical JSON of small records, sha256 of files and folders."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Iterable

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


def _files_under(root: Path, exclude: Iterable[str]) -> list[Path]:
    excluded = set(exclude)
    files = []
    for dirpath, dirnames, filenames in os.walk(root):
        rel_dir = Path(dirpath).relative_to(root)
        dirnames[:] = sorted(d for d in dirnames if (rel_dir / d).as_posix() not in excluded)
        files.extend(rel_dir / n for n in sorted(filenames) if (rel_dir / n).as_posix() not in excluded)
    return sorted(files, key=lambda p: p.as_posix())


def sha256_tree(path: Path, exclude: Iterable[str] = ()) -> str:
    """Hash of a file, or of a folder as the sorted list of (relative path, file hash).

    ``exclude`` lists relative POSIX paths (files or folders) to leave out, e.g. the manifest
    that itself records the hash.
    """
    path = Path(path)
    if path.is_file():
        return sha256_file(path)
    if not path.is_dir():
        raise FileNotFoundError(path)
    h = hashlib.sha256()
    for rel in _files_under(path, exclude):
        h.update(rel.as_posix().encode() + b"\0" + sha256_file(path / rel).encode() + b"\n")
    return h.hexdigest()
