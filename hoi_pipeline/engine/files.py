"""Files and folders that appear whole or not at all."""

import contextlib
import os
import shutil
import uuid
from pathlib import Path
from typing import Iterator

from .errors import PipelineError


def make_folder(folder: Path, for_path: Path) -> None:
    """``mkdir -p folder`` for writing ``for_path``; a file in the way, or a folder that cannot be
    made, is a PipelineError naming ``for_path`` (the CLI reports it in one line)."""
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise PipelineError(f"{for_path}: {folder} or a folder above it is a file, not a folder") from None
    except OSError as e:
        raise PipelineError(f"{for_path}: cannot make its folder {folder} ({e.strerror or e})") from None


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
    """An empty dot-named folder beside ``dest`` (a real path: beside it is the same filesystem,
    so its entries rename into ``dest``) for an export to write into; removed when the block
    ends, with whatever of it :func:`publish_folder` did not move. An export killed while it
    writes leaves only this folder, never a half-written ``dest``."""
    dest = Path(dest)
    staging = dest.with_name(f".{dest.name}.export-{uuid.uuid4().hex[:8]}")
    staging.mkdir()
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def publish_folder(staging: Path, dest: Path, merge: bool) -> None:
    """Move what an export wrote into ``staging`` to ``dest`` (a real path, not a symlink).

    ``merge=False``: ``dest`` ends up holding exactly the staging folder's content: a missing
    ``dest`` is the staging folder renamed; an existing one has its entries moved aside first
    (then deleted), so no file of an earlier export stays beside the new ones. ``dest`` itself
    is never renamed: it may be the working folder or a mount point.
    ``merge=True``: each top-level entry replaces the entry of the same name in ``dest``, and
    the rest of ``dest`` is kept (weights files, named by stage, share one folder).
    Entries move in the order the export wrote them, so that a record written after its data
    (a weights file's .json after its .pt) never lands beside an older copy of that data.
    """
    staging, dest = Path(staging), Path(dest)
    if not merge and not dest.exists():
        os.rename(staging, dest)
        return
    dest.mkdir(parents=True, exist_ok=True)
    aside = dest.with_name(f".{dest.name}.old-{uuid.uuid4().hex[:8]}")
    aside.mkdir()
    try:
        if not merge:
            for entry in dest.iterdir():
                os.rename(entry, aside / entry.name)
        for entry in sorted(staging.iterdir(), key=lambda e: (e.lstat().st_mtime_ns, e.name)):
            target = dest / entry.name
            if target.is_symlink() or target.exists():
                os.rename(target, aside / entry.name)  # a link goes as a link, never what it points to
            os.rename(entry, target)
    finally:
        shutil.rmtree(aside)
