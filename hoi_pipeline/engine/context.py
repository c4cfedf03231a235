"""StageContext: what a stage's ``run(ctx, p)`` sees of the engine."""

from __future__ import annotations

import os
import pickle
import uuid
from pathlib import Path
from typing import Any, Callable, Sequence

from .distributed import Launch
from .errors import Interrupted, MissingInputError, WorkersLost
from .executor import Executor
from .store import CHUNKS

DATA = "data.zarr"


class StageContext:
    def __init__(
        self,
        stage: str,
        key: str,
        inputs: dict[str, Path],
        workdir: Path,
        executor: Executor,
        log: Callable[[str], None] = print,
        progress: Callable | None = None,
        parts: dict[str, tuple[str, ...]] | None = None,
        launch: Launch = Launch(),
    ):
        self.stage = stage
        self.key = key
        self.workdir = workdir
        self._inputs = inputs
        self._parts = parts or {}  # input -> the data.zarr entries the stage's key covers
        self._executor = executor
        self._log = log
        self._progress = progress
        self._map_calls = 0
        self._output = None
        self._launch = launch

    # --- inputs -----------------------------------------------------------------------------
    def _input_folder(self, name: str) -> Path:
        if name not in self._inputs:
            raise MissingInputError(
                f"stage '{self.stage}' reads '{name}', which is not among its inputs (pipeline.yaml, or "
                "the stage's inputs_used for these params)"
            )
        return self._inputs[name]

    def input_dir(self, name: str) -> Path:
        """Folder of the upstream artifact ``name`` (for files beside data.zarr, e.g. weights)."""
        folder = self._input_folder(name)
        if name in self._parts:
            raise MissingInputError(f"stage '{self.stage}' declares that it reads only {', '.join(self._parts[name])} "
                                    f"of '{name}' (INPUT_PARTS): read them with ctx.input, not the folder")
        return folder

    def input(self, name: str):
        """The upstream artifact's arrays as a read-only zarr group (only the INPUT_PARTS entries of
        an input the stage declares them for)."""
        import zarr

        parts = self._parts.get(name)
        path = self._input_folder(name) / DATA
        if not path.exists():
            raise MissingInputError(f"stage '{self.stage}': input '{name}' has no data at {path}")
        group = zarr.open_group(str(path), mode="r")
        return _Parts(group, parts, f"stage '{self.stage}'", name) if parts else group

    # --- outputs ----------------------------------------------------------------------------
    def output(self):
        """This stage's zarr group, inside the work folder (kept across a resumed run)."""
        if self._output is None:
            import zarr

            self._output = zarr.open_group(str(self.workdir / DATA), mode="a")
        return self._output

    def output_path(self, name: str) -> Path:
        """A file inside the artifact beside data.zarr (e.g. 'model.pt', 'report.md')."""
        path = self.workdir / name
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def array(self, path: str, shape: Sequence[int], dtype: Any, chunks: Sequence[int] | None = None,
              attrs: dict | None = None, fill_value: Any = 0):
        """Create an output array, or reuse the one a killed run created with the same layout.

        ``dtype=str`` makes a variable-length string array.

        Reuse matters for resuming: rows written by finished chunks must survive the rerun.
        """
        import numpy as np

        group = self.output()
        shape = tuple(int(s) for s in shape)
        text = dtype is str  # variable-length strings: zarr's string dtype, "" as fill
        dtype = str if text else np.dtype(dtype)
        if path in group:
            arr = group[path]
            same_dtype = arr.dtype.kind == "T" if text else arr.dtype == dtype
            if tuple(arr.shape) == shape and same_dtype:
                return arr
            del group[path]
        arr = group.create_array(path, shape=shape, dtype=dtype, chunks=tuple(chunks) if chunks else "auto",
                                 fill_value="" if text else fill_value)
        if attrs:
            arr.attrs.update(attrs)
        return arr

    def write_history(self, history: dict, group: str = "history") -> None:
        """A training history's series as float64 arrays ``<group>/<name>`` (one chunk each), so
        that `hoi inspect` lists them; scalar entries are left out (a history holds lists of
        numbers and scalars only)."""
        import numpy as np

        for name, values in history.items():
            a = np.asarray(values, dtype=np.float64)
            if a.ndim == 1:
                self.array(f"{group}/{name}", a.shape, "float64", chunks=(max(1, len(a)),))[:] = a

    def scratch_path(self, name: str) -> Path:
        """A file for work in progress (a training loop's state to resume from), kept in the
        partial folder when a run is killed, so that the rerun with the same key finds it, and
        deleted when the artifact is committed (it is not part of the artifact)."""
        folder = self.workdir / CHUNKS
        folder.mkdir(parents=True, exist_ok=True)
        return folder / name

    # --- per-sample work ----------------------------------------------------------------------
    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], *, chunk_size: int = 8,
            write: Callable[[int, list], None] | None = None, desc: str | None = None) -> list | None:
        """Run ``fn`` on every item through the executor, a chunk of items per task.

        With ``write``, each finished chunk's results go to ``write(start_index, results)`` in
        this process (typically into arrays made by :meth:`array`) and nothing is returned;
        without it the results come back as a list in item order. Either way a chunk is marked
        done only after its results are safe, and a rerun after a crash skips marked chunks.
        ``fn`` must be picklable (a module-level function or functools.partial of one).

        Raises:
            Interrupted: on Ctrl-C, saying how many chunks are kept for the rerun.
            WorkersLost: the cluster lost its workers (the same count is added).
        """
        items = list(items)
        call = self._map_calls
        self._map_calls += 1
        tag = f"m{call}-n{len(items)}-c{chunk_size}"
        marks = self.workdir / CHUNKS
        marks.mkdir(parents=True, exist_ok=True)
        starts = list(range(0, len(items), chunk_size))
        done = {i for i, s in enumerate(starts) if (marks / f"{tag}-{i}.done").exists()}
        todo = [(i, items[s:s + chunk_size]) for i, s in enumerate(starts) if i not in done]
        if done:
            self._log(f"  resuming: {len(done)} of {len(starts)} chunks already done")
        bar = self._progress(desc or self.stage, total=len(items), done=sum(
            len(items[starts[i]:starts[i] + chunk_size]) for i in done)) if self._progress else None
        kept = len(done)
        try:
            for index, chunk_results in self._executor.run(fn, todo):
                if write is not None:
                    write(starts[index], chunk_results)
                else:
                    _dump(marks / f"{tag}-{index}.pkl", chunk_results)
                (marks / f"{tag}-{index}.done").touch()
                kept += 1
                if bar:
                    bar(len(chunk_results))
        except KeyboardInterrupt:
            raise Interrupted(f"interrupted; {kept} of {len(starts)} chunks kept; rerun to resume") from None
        except WorkersLost as e:
            raise WorkersLost(f"{e} ({kept} of {len(starts)}); rerun to resume") from None
        finally:
            if bar:
                bar(None)
        if write is not None:
            return None
        out = []
        for i in range(len(starts)):
            out.extend(_load(marks / f"{tag}-{i}.pkl"))
        return out

    def log(self, message: str) -> None:
        self._log(f"  {message}")

    # --- training -----------------------------------------------------------------------------
    @property
    def world_size(self) -> int:
        """Processes a data-parallel stage trains with (``hoi run --nproc``; 1 for other stages)."""
        return self._launch.world_size

    def train(self, fn: Callable, *args, device: str, **kwargs) -> Any:
        """``fn(*args, device=device, log=<this stage's log>, **kwargs)``, a training loop: here,
        or with ``hoi run --nproc N`` in N processes (engine/distributed.py: each on its rank's
        device, rank 0's log lines here). Returns rank 0's result. ``fn`` and the arguments must
        pickle for N > 1 (a module-level function; functools.partial for a callback).

        Raises:
            NotMainNode: on a machine other than node 0 of a run on several (the runner's).
        """
        from .distributed import launch

        return launch(self._launch, fn, args, kwargs, device=device, log=self.log)


class _Parts:
    """An input group that hands out only the entries the stage's key covers (INPUT_PARTS): reading
    another would make the stage depend on data that does not rerun it when it changes."""

    def __init__(self, group, parts: tuple[str, ...], who: str, name: str):
        self._group, self._parts, self._who, self._name = group, parts, who, name

    def __getitem__(self, path: str):
        if path.strip("/").split("/")[0] not in self._parts:
            raise MissingInputError(f"{self._who} reads '{path}' of '{self._name}', but its key covers only "
                                    f"{', '.join(self._parts)} of it (INPUT_PARTS): declare it there")
        return self._group[path]

    def __contains__(self, path: str) -> bool:
        return path.strip("/").split("/")[0] in self._parts and path in self._group


def _dump(path: Path, obj: Any) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}")
    with open(tmp, "wb") as f:
        pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)


def _load(path: Path) -> Any:
    with open(path, "rb") as f:
        return pickle.load(f)
