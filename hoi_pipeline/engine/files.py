"""Files and folders that appear whole or not at all."""

import contextlib
import os
import shutil
import uuid
from pathlib import Path
from typing import Iterator


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write one file into, renamed onto ``path`` when the
    block ends and deleted if it raises. A writer killed midway leaves a dot-named ``.tmp`` file,
    never a torn file under the final name that would read as a complete (smaller) one. The
    temporary name keeps no suffix of ``path``: writers that infer the format from it need it
    given."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def staging_folder(dest: str | Path) -> Iterator[Path]:
    """An empty dot-named folder beside ``dest`` (the same filesystem, so its entries rename
    into ``dest``) for an export to write into; removed when the block ends, with whatever of
    it :func:`publish_folder` did not move. A killed export leaves only this folder, never a
    half-written ``dest``."""
    dest = Path(dest)
    staging = dest.with_name(f".{dest.name}.export-{uuid.uuid4().hex[:8]}")
    staging.mkdir()
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def publish_folder(staging: Path, dest: Path, merge: bool) -> None:
    """Move what an export wrote into ``staging`` to ``dest``.

    ``merge=False``: ``dest`` becomes exactly the staging folder's content (an existing ``dest``
    is swapped out whole, so no file of an earlier export stays beside the new ones).
    ``merge=True``: each top-level entry replaces the entry of the same name in ``dest``, and
    the rest of ``dest`` is kept (weights files, named by stage, share one folder).
    """
    staging, dest = Path(staging), Path(dest)
    if not merge:
        _swap_in(staging, dest)
        return
    dest.mkdir(parents=True, exist_ok=True)
    for entry in sorted(staging.iterdir()):
        _swap_in(entry, dest / entry.name)


def _swap_in(new: Path, target: Path) -> None:
    """Rename ``new`` onto ``target``; a folder (or a file where a folder is wanted) at
    ``target`` is first moved aside and then deleted."""
    if target.is_dir() or (new.is_dir() and target.exists()):
        old = target.with_name(f".{target.name}.old-{uuid.uuid4().hex[:8]}")
        os.rename(target, old)
        os.rename(new, target)
        if old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink(missing_ok=True)
    else:
        os.replace(new, target)
