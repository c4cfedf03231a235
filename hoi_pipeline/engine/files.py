"""Files and folders that appear whole or not at all."""

import contextlib
import errno
import os
import shutil
import uuid
from pathlib import Path
from typing import Iterator

from .errors import PipelineError


# Why a write was refused, in words, by errno: what a read-only mount or a folder of another user gives.
_REFUSED = {errno.EROFS: "read-only file system", errno.EACCES: "permission denied",
            errno.EPERM: "operation not permitted"}


def write_refused(e: OSError) -> str | None:
    """Why the file system refused a write, in words ("read-only file system", "permission
    denied"), or None for another error (a full disk, a file in the way)."""
    return _REFUSED.get(e.errno)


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


# What an export makes inside its DEST while it works: the folder it writes into and the one the
# old entries are moved to. A killed export leaves them; they are not part of an export.
_STAGING, _ASIDE = ".hoi-export-", ".hoi-old-"


def export_entries(dest: Path) -> list[Path]:
    """The entries of the folder ``dest``, leaving out what a killed export left in it."""
    return [e for e in Path(dest).iterdir() if not e.name.startswith((_STAGING, _ASIDE))]


@contextlib.contextmanager
def staging_folder(dest: str | Path) -> Iterator[Path]:
    """An empty dot-named folder on ``dest``'s own file system for an export to write into, so
    that its entries rename into ``dest`` (a real path): inside ``dest`` when it exists (it may be
    a mount point, a Docker volume say, whose parent is another file system: a rename from there
    fails with EXDEV), else beside it, where ``dest`` will be made. Removed when the block ends,
    with whatever of it :func:`publish_folder` did not move. An export killed while it writes
    leaves only this folder, never a half-written ``dest``."""
    dest = Path(dest)
    tag = uuid.uuid4().hex[:8]
    staging = dest / f"{_STAGING}{tag}" if dest.is_dir() else dest.with_name(f".{dest.name}{_STAGING}{tag}")
    staging.mkdir()
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def publish_folder(staging: Path, dest: Path, merge: bool) -> None:
    """Move what an export wrote into ``staging`` (from :func:`staging_folder`) to ``dest`` (a
    real path, not a symlink).

    ``merge=False``: ``dest`` ends up holding exactly the staging folder's content: a missing
    ``dest`` is the staging folder renamed; an existing one has its entries moved aside first
    (into a dot-named folder inside it, on its own file system; then deleted), so no file of an
    earlier export stays beside the new ones. ``dest`` itself is never renamed: it may be the
    working folder or a mount point.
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
    aside = dest / f"{_ASIDE}{uuid.uuid4().hex[:8]}"
    aside.mkdir()
    try:
        if not merge:
            for entry in dest.iterdir():
                if entry not in (staging, aside):
                    os.rename(entry, aside / entry.name)
        for entry in sorted(staging.iterdir(), key=lambda e: (e.lstat().st_mtime_ns, e.name)):
            target = dest / entry.name
            if target.is_symlink() or target.exists():
                os.rename(target, aside / entry.name)  # a link goes as a link, never what it points to
            os.rename(entry, target)
    finally:
        shutil.rmtree(aside)
