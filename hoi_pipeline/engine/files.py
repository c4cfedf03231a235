"""Files that appear whole or not at all."""

import contextlib
import os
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
