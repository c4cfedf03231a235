"""The artifact store on disk.

    <root>/<stage>/<key[:16]>/            a complete artifact (exists only after an atomic rename)
        data.zarr/                        arrays (zarr v3)
        manifest.json                     key, params, inputs, summary, timings, versions, the
                                          content hash and stat fingerprint of the other files, and
                                          the hash of the manifest's own content
        manifest.files.json               each other file's hash (16 hex digits) and size in bytes,
                                          so that a run checks cheaply that a fresh artifact is
                                          whole and a damaged one's message names the files
        ...                               other files a stage writes (checkpoints, reports)
    <root>/<stage>/.partial-<key[:16]>/   work in progress; kept after a crash so a rerun resumes
        .chunks/                          per-chunk completion markers of ctx.map
    <root>/<stage>/current                the key of the artifact last produced or used
    <root>/<stage>/.locks/<key[:16]>      held (flock) while a run works on that key of the stage

The partial folder is named by key, not by a random id, so that a rerun with the same inputs
finds the chunks a killed run finished.
The lock is per key, so two runs of one stage with other params (a sweep, or two machines sharing
the cache) work side by side, while a second run of the same key waits and then finds it made.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import time
import uuid
from pathlib import Path
from typing import Iterator

from .errors import LockedError, MissingInputError, PipelineError
from .files import write_refused
from .hashing import changed_files, file_hashes, sha256_json, stat_fingerprint, tree_digest

MANIFEST = "manifest.json"
FILES = "manifest.files.json"
CHUNKS = ".chunks"
# What an artifact's content hash and stat fingerprint leave out: the records of them, and markers.
UNHASHED = (MANIFEST, FILES, CHUNKS)
LOCKS = ".locks"
# Manifest fields that its own hash leaves out: the hash, and the fingerprint that verify rewrites
# when a copy lost the mtimes.
UNSEALED = ("manifest_hash", "stat_fingerprint")
# Bump when the layout of artifacts changes: every key changes with it.
STORE_FORMAT_VERSION = 1


def manifest_hash(manifest: dict) -> str:
    """sha256 of a manifest's content (key material, params, inputs, summary, ...), as JSON
    reads it back, leaving out :data:`UNSEALED`: an edited summary or param changes it."""
    return sha256_json({k: v for k, v in json.loads(json.dumps(manifest)).items() if k not in UNSEALED})


def _rebuild(stage: str) -> str:
    return f"rebuild it with `hoi run {stage} --force` and the same profile and --set options"


def _try_lock(f) -> str | None:
    """Take the exclusive flock of the open lock file ``f`` if it is free (None), else return who
    holds it, as the holder wrote it ("pid N since HH:MM:SS")."""
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return None
    except BlockingIOError:
        f.seek(0)
        return f.read().strip() or "another process"


class ArtifactStore:
    def __init__(self, root: str | Path):
        self.root = Path(root)

    def stage_dir(self, stage: str) -> Path:
        return self.root / stage

    def artifact_dir(self, stage: str, key: str) -> Path:
        return self.stage_dir(stage) / key[:16]

    def partial_dir(self, stage: str, key: str) -> Path:
        return self.stage_dir(stage) / f".partial-{key[:16]}"

    def manifest(self, stage: str, key: str) -> dict | None:
        """The manifest of a complete artifact with exactly this key, else None."""
        path = self.artifact_dir(stage, key) / MANIFEST
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        return doc if doc.get("key") == key else None

    def artifacts(self, stage: str) -> list[Path]:
        d = self.stage_dir(stage)
        if not d.is_dir():
            return []
        return sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith("."))

    def current_key(self, stage: str) -> str | None:
        try:
            return (self.stage_dir(stage) / "current").read_text().strip() or None
        except OSError:
            return None

    def set_current(self, stage: str, key: str) -> None:
        """Record ``key`` as the stage's artifact last produced or used (skipped when it is)."""
        if self.current_key(stage) != key:
            self._write_atomic(self.stage_dir(stage) / "current", key + "\n")

    def note_used(self, stage: str, key: str) -> None:
        """:meth:`set_current` for an artifact a run used without making it; a cache that cannot
        be written (a read-only mount) keeps the old pointer, which only explains staleness."""
        try:
            self.set_current(stage, key)
        except OSError as e:
            if write_refused(e) is None:
                raise

    def current_manifest(self, stage: str) -> dict | None:
        key = self.current_key(stage)
        return self.manifest(stage, key) if key else None

    def open_partial(self, stage: str, key: str) -> Path:
        """The work folder for (stage, key), reusing what a killed run left there."""
        d = self.partial_dir(stage, key)
        (d / CHUNKS).mkdir(parents=True, exist_ok=True)
        return d

    def content_hash(self, folder: Path) -> str:
        """Hash of an artifact's files, leaving out the manifest (which records it) and markers."""
        return tree_digest(file_hashes(folder, exclude=UNHASHED))

    def verify(self, stage: str, key: str) -> None:
        """Check that a complete artifact's files are still those its manifest recorded.

        The fast test compares the stat fingerprint (paths, sizes, mtimes; no file read). Only
        when that differs (an edit, a truncation, a deleted chunk, or a copy that lost the
        mtimes) are the files hashed again: the same content hash means a copy, and the new
        fingerprint is recorded; another one means the artifact was damaged.

        Raises:
            MissingInputError: naming the artifact and the command that rebuilds it.
        """
        folder = self.artifact_dir(stage, key)
        manifest = self._sealed_manifest(stage, key)
        fingerprint = stat_fingerprint(folder, exclude=UNHASHED)
        if manifest.get("stat_fingerprint") == fingerprint:
            return
        hashes = file_hashes(folder, exclude=UNHASHED)
        if tree_digest(hashes) != manifest.get("content_hash"):
            raise MissingInputError(
                f"{stage}: the artifact {folder} changed on disk after it was made ({self._damage(folder, hashes)}: "
                f"its content no longer matches its manifest); {_rebuild(stage)}")
        try:  # the new fingerprint saves the next check a hashing; a read-only cache goes without
            # the temporary file goes beside the folder, not into it, where a concurrent verify would count it
            self._write_atomic(folder / MANIFEST, json.dumps({**manifest, "stat_fingerprint": fingerprint}, indent=2,
                                                             sort_keys=True) + "\n", tmp_dir=folder.parent)
        except OSError as e:
            if write_refused(e) is None:
                raise

    def check_whole(self, stage: str, key: str) -> None:
        """The cheap check of a complete artifact that a run uses as fresh: its manifest's own
        hash, and every file of its files listing there with the size recorded (stat only, no
        file read; an edit of the same size is left to :meth:`verify`). A file missing or of
        another size hands over to :meth:`verify`, whose hashes name what changed. An artifact
        whose listing is lost or holds no sizes (made before listings did) is checked by its
        manifest alone.

        Raises:
            MissingInputError: naming the artifact, the files and the command that rebuilds it.
        """
        folder = self.artifact_dir(stage, key)
        self._sealed_manifest(stage, key)
        try:
            listing = json.loads((folder / FILES).read_text())
        except (OSError, ValueError):
            return
        if not (isinstance(listing, dict) and all(isinstance(v, list) and len(v) == 2 for v in listing.values())):
            return
        for rel, (_, size) in listing.items():
            try:
                st = os.stat(folder / rel)
            except OSError:
                break
            if not rel.endswith("/") and st.st_size != size:
                break
        else:
            return
        self.verify(stage, key)

    def _sealed_manifest(self, stage: str, key: str) -> dict:
        """The manifest of a complete artifact, checked against its own hash (a manifest made
        before manifests were sealed has none to check)."""
        folder = self.artifact_dir(stage, key)
        manifest = self.manifest(stage, key)
        if manifest is None:
            raise MissingInputError(f"{stage}: no complete artifact {folder} (run `hoi run {stage}`)")
        sealed = manifest.get("manifest_hash")
        if sealed is not None and sealed != manifest_hash(manifest):
            raise MissingInputError(
                f"{stage}: the manifest {folder / MANIFEST} was edited after the artifact was made (its summary, "
                f"params or other records no longer match their hash); {_rebuild(stage)}")
        return manifest

    @staticmethod
    def _damage(folder: Path, hashes: dict[str, str], shown: int = 3) -> str:
        """The files of a damaged artifact that differ from its files listing, a few named per kind.
        Artifacts made before the listing existed (or with it lost) get the general description."""
        try:
            listing = json.loads((folder / FILES).read_text())
        except (OSError, ValueError):
            listing = None
        if not (isinstance(listing, dict) and all(isinstance(v, list) and v and isinstance(v[0], str)
                                                  for v in listing.values())):
            return "a file in it was edited, truncated, added or deleted"  # no listing, or a damaged one
        recorded = {rel: v[0] for rel, v in listing.items()}
        parts = []
        for kind, paths in changed_files(recorded, hashes).items():
            if paths:
                more = f" and {len(paths) - shown} more" if len(paths) > shown else ""
                parts.append(f"{kind}: {', '.join(paths[:shown])}{more}")
        return "; ".join(parts) or "its files listing matches but the content hash does not"

    def commit(self, stage: str, key: str, manifest: dict) -> Path:
        """Write the files listing and the manifest (with the files' content hash and stat
        fingerprint, for :meth:`verify`, and its own hash) and atomically move the partial folder
        into place."""
        partial = self.partial_dir(stage, key)
        shutil.rmtree(partial / CHUNKS, ignore_errors=True)
        hashes = file_hashes(partial, exclude=UNHASHED)
        listing = {rel: [h[:16], 0 if rel.endswith("/") else os.stat(partial / rel).st_size]
                   for rel, h in hashes.items()}
        self._write_atomic(partial / FILES, json.dumps(listing) + "\n")
        manifest = {**manifest, "content_hash": tree_digest(hashes)}
        manifest = {**manifest, "manifest_hash": manifest_hash(manifest),
                    "stat_fingerprint": stat_fingerprint(partial, exclude=UNHASHED)}
        self._write_atomic(partial / MANIFEST, json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        final = self.artifact_dir(stage, key)
        if final.exists():  # a forced rerun replaces the old artifact
            trash = final.with_name(f".trash-{uuid.uuid4().hex[:8]}")
            os.rename(final, trash)
            os.rename(partial, final)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(partial, final)
        self.set_current(stage, key)
        return final

    @contextlib.contextmanager
    def lock(self, stage: str, key: str, wait: bool = True, on_wait=None) -> Iterator[None]:
        """Exclusive lock of one key of a stage across processes (flock on <stage>/.locks/<key[:16]>)."""
        d = self.stage_dir(stage) / LOCKS
        try:  # the first write of a run that makes this artifact
            d.mkdir(parents=True, exist_ok=True)
            f = open(d / key[:16], "a+")
        except OSError as e:
            why = write_refused(e)
            if why is None:
                raise
            raise PipelineError(f"stage '{stage}' must run, and the cache {self.root} cannot be written ({why}: "
                                f"{e.filename}); run with a writable --cache") from None
        with f:
            holder = _try_lock(f)
            if holder is not None:
                if not wait:
                    raise LockedError(f"stage '{stage}' (key {key[:12]}) is being run by {holder}; "
                                      "try again when it finishes")
                if on_wait:
                    on_wait(holder)
                fcntl.flock(f, fcntl.LOCK_EX)
            f.seek(0)
            f.truncate()
            f.write(f"pid {os.getpid()} since {time.strftime('%H:%M:%S')}\n")
            f.flush()
            try:
                yield
            finally:
                f.seek(0)
                f.truncate()
                fcntl.flock(f, fcntl.LOCK_UN)

    def holder(self, stage: str, key: str) -> str | None:
        """Who runs this key of the stage now ("pid N since HH:MM:SS"), or None if no run does.
        Takes and drops the lock at once when it is free; makes no lock file."""
        path = self.stage_dir(stage) / LOCKS / key[:16]
        try:
            f = open(path)  # flock needs no write access: a read-only cache answers too
        except OSError:  # no lock file: no run has held this key
            return None
        with f:
            holder = _try_lock(f)
            if holder is None:
                fcntl.flock(f, fcntl.LOCK_UN)
            return holder

    @staticmethod
    def _write_atomic(path: Path, text: str, tmp_dir: Path | None = None) -> None:
        """Write through a temporary file in ``tmp_dir`` (default: path's folder; the same
        filesystem either way) and an atomic rename."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = (tmp_dir or path.parent) / f".{path.parent.name}.{path.name}.{uuid.uuid4().hex[:8]}.tmp"
        tmp.write_text(text)
        os.replace(tmp, path)


def upstream_dir(folder: str | Path, name: str) -> Path:
    """The folder of the artifact that input ``name`` of the artifact in ``folder`` was made from
    (its manifest names the key, and the stage where pipeline.yaml mapped the input to another
    stage's artifact), in the same store. For inspect and export, which open upstream data."""
    folder = Path(folder)
    entry = json.loads((folder / MANIFEST).read_text())["inputs"][name]
    return folder.parent.parent / entry.get("stage", name) / entry["key"][:16]
