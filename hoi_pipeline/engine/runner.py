"""The runner: decides what is fresh, runs what is not, in dependency order.

A stage's cache key is the sha256 of its *key material*: stage name, the stage's VERSION, the
store format version, its hashed params, the content hash of every external file its
``path=True`` params name, and the content hash of each upstream artifact. Keying on upstream
*content* (not upstream keys) means an upstream rerun that reproduces identical bytes leaves
every downstream stage fresh, as in DVC.

Only the inputs a stage reads with its params count: a stage module may define
``inputs_used(p) -> tuple[str, ...]``, a subset of its pipeline.yaml inputs (decode with GT boxes
reads neither detect nor human), so that retraining the detector leaves GT-box experiments
fresh. Without it every declared input is used. Likewise ``params_unused(p) -> tuple[str, ...]``
names params that these params make the stage not read (decode's anchor_shift with GT boxes):
they stay out of the key, so changing them reruns nothing.

A stage that reads only some top-level entries of an input's data.zarr declares them:
``INPUT_PARTS = {"dataset": ("shapes",)}`` (sdf reads the shapes, not the frames). Its key then
holds the hash of those entries instead of the whole artifact's, so a new test split or other
cameras leave the shape prior fresh; ``ctx.input`` hands the stage those entries only.

A stage module that declares ``DATA_PARALLEL = "<its global batch param>"`` trains with the
run's ``parallel`` launch (``hoi run --nproc N``, engine/distributed.py): ``ctx.train`` runs its
loop in N processes, the batch param must be a multiple of the world size (checked before
anything runs), and its manifest and summary record the world size. The world size is not in
the key: like the thread count it changes the result by float rounding only.

An input is named as the module reads it (``ctx.input("dataset")``); pipeline.yaml may map that
name to another stage (``inputs: {dataset: placement_frames}``), so one module runs on several
artifacts. The key material and the manifest list inputs by that name; the manifest also names
the stage each came from.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import platform
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

from .config import Pipeline
from .context import StageContext
from .distributed import Launch, NotMainNode
from .errors import ConfigError, Interrupted, MissingInputError, PipelineError, StageFailed, WorkersLost
from .executor import WORKER_WAIT_S, Executor
from .hashing import HashMemo, sha256_json, sha256_tree
from .params import as_dict, in_key, is_path
from .store import STORE_FORMAT_VERSION, ArtifactStore

FRESH, STALE, MISSING, PENDING = "fresh", "stale", "missing", "pending"


@dataclass
class StageState:
    """What the runner knows of one stage before running it."""

    name: str
    status: str  # fresh | stale | missing | pending (an upstream must run first)
    reason: str
    key: str | None = None
    material: dict | None = None


@contextlib.contextmanager
def _torch_threads_restored():
    """Put torch's thread count back after a stage. Stages set it for the whole process (a
    ``threads`` param; a per-frame worker that runs in this process under the sync scheduler), and
    the next stage of the run must see what it would see in a process of its own: a training stage
    with ``threads: 0`` trained on 1 thread after an in-process dataset stage, on 2 without it, and
    gave other weights under the same key. torch is imported here, when a stage runs (never for
    status or a no-op run), so that its count is known before any stage can change it."""
    import torch

    before = torch.get_num_threads()
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


class Runner:
    def __init__(self, pipeline: Pipeline, params: dict[str, Any], *, scheduler: str = "sync",
                 workers: int = 2, log: Callable[[str], None] = print, progress: Callable | None = None,
                 worker_wait: float = WORKER_WAIT_S, parallel: Launch = Launch()):
        self.pipeline = pipeline
        self.parallel = parallel
        self.params = params
        self.store = ArtifactStore(pipeline.cache_root)
        self.executor = Executor(scheduler, workers, worker_wait)
        self.log = log
        self.progress = progress
        self._path_hashes: dict[str, str] = {}
        self._verified: set[tuple[str, str]] = set()  # (stage, key) checked by this runner
        self._memo = HashMemo(pipeline.cache_root / ".file-hashes.json")
        self._artifact_keys: dict[str, str] = {}  # stage -> key of the artifact whose hash the keys use

    # --- keys -----------------------------------------------------------------------------------
    def _resolve_path(self, value: str) -> Path:
        """A path param's value: relative paths are relative to pipeline.yaml's folder."""
        path = Path(value).expanduser()
        return path if path.is_absolute() else self.pipeline.path.resolve().parent / path

    def _stage_params(self, name: str):
        """The stage's params as its run() sees them: path params resolved (the key holds
        their content hash, not the name), so a run from another folder opens the same files."""
        p = self.params[name]
        paths = {f.name: str(self._resolve_path(getattr(p, f.name)))
                 for f in dataclasses.fields(p) if is_path(f) and getattr(p, f.name)}
        return dataclasses.replace(p, **paths) if paths else p

    def _external_hash(self, stage: str, field: str, value: str) -> str:
        path = self._resolve_path(value)
        if not path.exists():
            where = "" if Path(value).expanduser().is_absolute() else \
                f" ({path}: a relative path is read from pipeline.yaml's folder)"
            raise MissingInputError(f"{stage}.{field}: '{value}' does not exist{where}; the keys of {stage} and of "
                                    "every stage after it hash its content, so it must be readable (mounted) even "
                                    "to inspect their artifacts")
        if str(path) not in self._path_hashes:
            self._path_hashes[str(path)] = sha256_tree(path, file_hash=self._memo)
            self._memo.save()
        return self._path_hashes[str(path)]

    def used_inputs(self, name: str) -> tuple[str, ...]:
        """The declared inputs the stage reads with its params, in pipeline.yaml's order."""
        spec = self.pipeline.stages[name]
        chooser = getattr(spec.module, "inputs_used", None)
        if chooser is None:
            return tuple(spec.inputs)
        used = set(chooser(self.params[name]))
        unknown = used - set(spec.inputs)
        if unknown:
            raise PipelineError(f"stage '{name}': inputs_used names {', '.join(sorted(unknown))}, which "
                                f"pipeline.yaml does not list among its inputs ({', '.join(spec.inputs)})")
        return tuple(i for i in spec.inputs if i in used)

    def closure(self, targets: Iterable[str]) -> list[str]:
        """The targets and every stage whose output they read, in pipeline order."""
        needed: set[str] = set()
        todo = [self.pipeline.stage(t).name for t in targets]
        while todo:
            name = todo.pop()
            if name not in needed:
                needed.add(name)
                spec = self.pipeline.stages[name]
                todo.extend(spec.source(i) for i in self.used_inputs(name))
        return [n for n in self.pipeline.stages if n in needed]

    def unused_params(self, name: str) -> set[str]:
        """The params the stage does not read with these params (its ``params_unused``)."""
        p = self.params[name]
        chooser = getattr(self.pipeline.stages[name].module, "params_unused", None)
        unused = set(chooser(p)) if chooser is not None else set()
        unknown = unused - {f.name for f in dataclasses.fields(p)}
        if unknown:
            raise PipelineError(f"stage '{name}': params_unused names {', '.join(sorted(unknown))}, which its "
                                "Params does not have")
        return unused

    def input_parts(self, name: str) -> dict[str, tuple[str, ...]]:
        """The inputs of which the stage reads only some entries (its module's INPUT_PARTS)."""
        spec = self.pipeline.stages[name]
        parts = dict(getattr(spec.module, "INPUT_PARTS", {}))
        unknown = set(parts) - set(spec.inputs)
        if unknown:
            raise PipelineError(f"stage '{name}': INPUT_PARTS names {', '.join(sorted(unknown))}, which "
                                f"pipeline.yaml does not list among its inputs ({', '.join(spec.inputs)})")
        return parts

    def _input_hash(self, name: str, i: str, upstream_hashes: dict[str, str]) -> str:
        """What the key holds of input ``i``: the upstream artifact's content hash, or, for an input
        the stage reads only parts of, the hash of those parts' files (memoised by stat, so a
        status reads them once)."""
        source = self.pipeline.stages[name].source(i)
        parts = self.input_parts(name).get(i)
        key = self._artifact_keys.get(source)
        if not parts or key is None:  # no artifact yet (a placeholder hash while checking params)
            return upstream_hashes[source]
        data = self.store.artifact_dir(source, key) / "data.zarr"
        hashes = {}
        for part in parts:
            if not (data / part).exists():
                raise MissingInputError(f"stage '{name}' reads '{part}' of {source}, which its artifact {data} "
                                        "does not have")
            hashes[part] = sha256_tree(data / part, file_hash=self._memo)
        self._memo.save()
        return "parts " + sha256_json(hashes)

    def key_material(self, name: str, upstream_hashes: dict[str, str]) -> dict:
        spec = self.pipeline.stages[name]
        p = self.params[name]
        unused = self.unused_params(name)
        hashed, external = {}, {}
        for f in dataclasses.fields(p):
            value = getattr(p, f.name)
            if not in_key(f, value) or f.name in unused:
                continue
            if is_path(f) and value:
                # the file's content, not its name: the same file moved or named another way
                # (relative, absolute) keeps the key
                external[f.name] = self._external_hash(name, f.name, value)
                continue
            hashed[f.name] = list(value) if isinstance(value, tuple) else value
        return {
            "stage": name,
            "version": spec.module.VERSION,
            "format": STORE_FORMAT_VERSION,
            "params": hashed,
            "external": external,
            "inputs": {i: self._input_hash(name, i, upstream_hashes) for i in self.used_inputs(name)},
        }

    def state(self, name: str, upstream_hashes: dict[str, str]) -> StageState:
        spec = self.pipeline.stages[name]
        waiting = [spec.source(i) for i in self.used_inputs(name) if spec.source(i) not in upstream_hashes]
        if waiting:
            return StageState(name, PENDING, f"waits for {', '.join(waiting)}")
        material = self.key_material(name, upstream_hashes)
        key = sha256_json(material)
        if self.store.manifest(name, key):
            return StageState(name, FRESH, "up to date", key, material)
        current = self.store.current_manifest(name)
        if current is None:
            return StageState(name, MISSING, "no artifact yet", key, material)
        return StageState(name, STALE, _explain(current.get("key_material", {}), material), key, material)

    def plan(self, targets: Iterable[str] | None = None) -> list[StageState]:
        """State of every stage the targets need, assuming nothing is run."""
        names = self.closure(targets or self.pipeline.default_targets)
        hashes: dict[str, str] = {}
        states = []
        for name in names:
            st = self.state(name, hashes)
            if st.status == FRESH:
                hashes[name] = self.store.manifest(name, st.key)["content_hash"]
                self._artifact_keys[name] = st.key
            states.append(st)
        return states

    # --- running ----------------------------------------------------------------------------------
    def run(self, targets: Iterable[str] | None = None, force: Iterable[str] = (), dry_run: bool = False) -> list[StageState]:
        names = self.closure(targets or self.pipeline.default_targets)
        forced = set(force)
        for name in names:  # a missing external file fails before anything runs, or a dry run says so
            spec = self.pipeline.stages[name]
            self.key_material(name, {spec.source(i): "" for i in self.used_inputs(name)})
        states = self.plan(names)
        self._check_params(states, forced)  # and so does a param out of range
        self._check_parallel(states, forced, targets)  # and a world size the stages cannot train with
        if dry_run:
            for st in states:
                if st.status == FRESH and st.name not in forced:
                    self.store.check_whole(st.name, st.key)
                verb = "fresh, would skip" if st.status == FRESH and st.name not in forced else "would run"
                why = "forced" if st.name in forced else st.reason
                self.log(f"{st.name}: {verb} ({why})")
            return states
        hashes: dict[str, str] = {}
        keys: dict[str, str] = {}
        done = []
        try:
            for name in names:
                st = self.state(name, hashes)
                assert st.status != PENDING, f"{name} scheduled before its inputs"
                if st.status == FRESH and name not in forced:
                    self.store.check_whole(name, st.key)  # fresh must mean whole: no chunk deleted
                    self.log(f"{name}: fresh, skipped (key {st.key[:12]})")
                    self.store.note_used(name, st.key)
                elif self.parallel.node_rank > 0:  # another machine's rank 0 writes it (_check_parallel)
                    self._execute_follower(name, st, keys)
                    break
                else:
                    why = "forced" if name in forced else st.reason
                    self.log(f"{name}: running ({why})")
                    self._execute(name, st, hashes, keys, force=name in forced)
                hashes[name] = self.store.manifest(name, st.key)["content_hash"]
                keys[name] = self._artifact_keys[name] = st.key
                done.append(st)
        finally:
            self.executor.close()
        return done

    def _check_params(self, states: list[StageState], forced: set[str]) -> None:
        """Run each stage's ``check(params)`` (a ConfigError for a value out of range) for the
        stages that will run, before the first of them does. Fresh stages are not checked: a
        no-op run imports no stage's dependencies."""
        for st in states:
            if st.status != FRESH or st.name in forced:
                check = getattr(self.pipeline.stages[st.name].module, "check", None)
                if check is not None:
                    check(self._stage_params(st.name))  # path params resolved, as run() gets them

    def data_parallel(self, name: str) -> str | None:
        """The global batch param of a data-parallel stage (its module's DATA_PARALLEL), else None."""
        return getattr(self.pipeline.stages[name].module, "DATA_PARALLEL", None)

    def _check_parallel(self, states: list[StageState], forced: set[str], targets) -> None:
        """With a world of more than one process: every stage named must train data-parallel,
        every data-parallel stage that runs must have a global batch the world divides, and a run
        on several machines must have one stage to run, a data-parallel one (the machines train
        it together; each must find its inputs fresh)."""
        spec = self.parallel
        try:
            spec.check()
        except ValueError as e:
            raise ConfigError(str(e)) from None
        w = spec.world_size
        if w == 1:
            return
        option = f"--nproc {spec.nproc}" + (f" --nnodes {spec.nnodes}" if spec.nnodes > 1 else "")
        parallel = [n for n in self.pipeline.stages if self.data_parallel(n)]
        for t in targets or ():
            name = self.pipeline.stage(t).name
            if not self.data_parallel(name):
                raise ConfigError(f"{option}: {name} does not train data-parallel (those that do: "
                                  f"{', '.join(parallel)}); run it without --nproc")
        to_run = [st.name for st in states if st.status != FRESH or st.name in forced]
        for name in to_run:
            field = self.data_parallel(name)
            if field:
                batch = getattr(self.params[name], field)
                if batch % w:
                    raise ConfigError(f"{name}.{field} {batch} does not split into {w} equal shards ({option}: a "
                                      f"world of {w} processes, each taking {field} / {w} per step); set a multiple "
                                      f"of {w}")
        if spec.nnodes > 1 and (len(to_run) != 1 or not self.data_parallel(to_run[0])):
            raise ConfigError(f"{option}: a run on several machines trains one data-parallel stage whose inputs are "
                              f"fresh; this one would run {', '.join(to_run) or 'nothing'} (bring the inputs up to "
                              "date first, on every machine)")

    def _launch_for(self, name: str) -> Launch:
        return self.parallel if self.data_parallel(name) else Launch()

    def _execute_follower(self, name: str, st: StageState, keys: dict[str, str]) -> None:
        """A data-parallel stage on a machine other than node 0: its processes train with the
        others in a scratch folder outside the cache, and nothing is committed (node 0's rank 0
        writes the artifact). No lock is taken: node 0 holds it, on a shared cache too."""
        spec = self.pipeline.stages[name]
        used = self.used_inputs(name)
        for i in used:
            self._verify(spec.source(i), keys[spec.source(i)])
        workdir = Path(tempfile.mkdtemp(prefix=f"hoi-{name}-node{self.parallel.node_rank}-"))
        inputs = {i: self.store.artifact_dir(spec.source(i), keys[spec.source(i)]) for i in used}
        ctx = StageContext(name, st.key, inputs, workdir, self.executor, log=self.log, progress=self.progress,
                           parts=self.input_parts(name), launch=self.parallel)
        self.log(f"{name}: training as node {self.parallel.node_rank} of {self.parallel.nnodes} "
                 f"(key {st.key[:12]}; node 0 writes the artifact)")
        try:
            with _torch_threads_restored():
                spec.module.run(ctx, self._stage_params(name))
        except NotMainNode:
            self.log(f"{name}: this machine's part done; the artifact is node 0's")
        except KeyboardInterrupt:
            raise Interrupted(f"{name}: interrupted") from None
        except PipelineError:
            raise
        except Exception as e:
            raise StageFailed(f"stage '{name}' failed: {type(e).__name__}: {e}") from e
        else:
            raise StageFailed(f"stage '{name}': node {self.parallel.node_rank} ended with rank 0's result; "
                              "check --node-rank")
        finally:
            shutil.rmtree(workdir, ignore_errors=True)

    def _execute(self, name: str, st: StageState, hashes: dict[str, str], keys: dict[str, str], force: bool) -> None:
        spec = self.pipeline.stages[name]
        with self.store.lock(name, st.key, on_wait=lambda who: self.log(f"{name}: waiting for {who} to finish")):
            if not force and self.store.manifest(name, st.key):
                self.log(f"{name}: produced meanwhile by another run, skipped")
                self.store.set_current(name, st.key)
                return
            used = self.used_inputs(name)
            for i in used:  # a damaged input must not be read as if it were complete
                self._verify(spec.source(i), keys[spec.source(i)])
            workdir = self.store.open_partial(name, st.key)
            inputs = {i: self.store.artifact_dir(spec.source(i), keys[spec.source(i)]) for i in used}
            launch = self._launch_for(name)
            ctx = StageContext(name, st.key, inputs, workdir, self.executor, log=self.log, progress=self.progress,
                               parts=self.input_parts(name), launch=launch)
            started, t0 = time.strftime("%Y-%m-%dT%H:%M:%S%z"), time.perf_counter()
            try:
                with _torch_threads_restored():
                    summary = spec.module.run(ctx, self._stage_params(name)) or {}
            except (Interrupted, WorkersLost) as e:  # from ctx.map, with its count of the chunks kept
                raise type(e)(f"{name}: {e}") from None
            except PipelineError:
                raise
            except KeyboardInterrupt:  # outside ctx.map: a training loop keeps its last saved state
                raise Interrupted(f"{name}: interrupted; the work it finished is kept in {workdir}; "
                                  "rerun to resume") from None
            except Exception as e:
                raise StageFailed(
                    f"stage '{name}' failed: {type(e).__name__}: {e} (the work it finished is kept in {workdir}: "
                    "a rerun with the same inputs and params resumes from it)"
                ) from e
            missing = [o for o in spec.outputs if not _output_exists(workdir, o)]
            if missing:
                raise StageFailed(f"stage '{name}' did not write its declared output(s): {', '.join(missing)}")
            seconds = time.perf_counter() - t0
            if self.data_parallel(name):
                summary = {**summary, "world_size": launch.world_size}
            manifest = {
                "stage": name,
                "key": st.key,
                "key_material": st.material,
                "params": as_dict(self.params[name]),
                "inputs": {i: {"stage": spec.source(i), "key": keys[spec.source(i)],
                               "content_hash": hashes[spec.source(i)]} for i in used},
                "summary": _jsonable(summary),
                "timings": {"started": started, "seconds": round(seconds, 3)},
                "versions": _versions(),
            }
            if self.data_parallel(name):
                manifest["distributed"] = {"world_size": launch.world_size, "nproc_per_node": launch.nproc,
                                           "nnodes": launch.nnodes}
            self.store.commit(name, st.key, manifest)
            self._verified.add((name, st.key))  # just fingerprinted by the commit
            self.log(f"{name}: done in {seconds:.1f} s (key {st.key[:12]})")

    def artifact(self, name: str) -> tuple[StageState, Path | None]:
        """The state of ``name`` and its artifact folder if fresh (for inspect/export), verified
        against its manifest (ArtifactStore.verify)."""
        states = {s.name: s for s in self.plan([name])}
        st = states[name]
        if st.status != FRESH:
            return st, None
        self._verify(name, st.key)
        return st, self.store.artifact_dir(name, st.key)

    def _verify(self, stage: str, key: str) -> None:
        """ArtifactStore.verify, once per artifact and runner: the dataset, read by most stages,
        is walked once per run, and an artifact this runner committed is not walked at all."""
        if (stage, key) not in self._verified:
            self.store.verify(stage, key)
            self._verified.add((stage, key))


def _output_exists(workdir: Path, output: str) -> bool:
    return (workdir / output).exists() or (workdir / "data.zarr" / output).exists()


def _explain(old: dict, new: dict) -> str:
    """Why the artifact on record does not match: the first differences, in words."""
    if not old:
        return "artifact on record predates key material"
    reasons = []
    if old.get("version") != new["version"]:
        reasons.append(f"stage version {old.get('version')} -> {new['version']}")
    if old.get("format") != new["format"]:
        reasons.append(f"store format {old.get('format')} -> {new['format']}")
    op, np_ = old.get("params", {}), new["params"]
    eo, en = old.get("external", {}), new["external"]
    files_changed = {k for k in set(eo) | set(en) if eo.get(k) != en.get(k)}
    for k in sorted(set(op) | set(np_)):
        # a path param's value is keyed by its file's hash (the path itself is left out, so
        # that moving the file changes nothing): the file line below says it
        if op.get(k) != np_.get(k) and k not in files_changed:
            reasons.append(f"param {k}: {json.dumps(op.get(k))} -> {json.dumps(np_.get(k))}")
    for k in sorted(files_changed):
        reasons.append(f"file of {k} now given" if k not in eo else
                       f"file of {k} no longer given" if k not in en else f"file of {k} changed")
    oi, ni = old.get("inputs", {}), new["inputs"]
    for k in sorted(set(oi) | set(ni)):
        if k not in ni:
            reasons.append(f"input {k} not read")
        elif k not in oi:
            reasons.append(f"input {k} now read")
        elif oi[k] != ni[k]:
            parts_now = str(ni[k]).startswith("parts ") and not str(oi[k]).startswith("parts ")
            reasons.append(f"input {k} now keyed on the parts the stage reads (INPUT_PARTS)" if parts_now
                           else f"input {k} changed")
    return "; ".join(reasons) or "key differs"


def _jsonable(obj: Any) -> Any:
    """Summaries may hold numpy scalars or NaN: make them strict JSON (NaN -> null)."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):
        try:
            obj = obj.item()
        except (ValueError, TypeError):
            return str(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)


def _versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for mod in ("hoi_pipeline", "numpy", "zarr", "dask", "torch", "trimesh", "anny"):
        m = sys.modules.get(mod)
        if m is None and mod in ("hoi_pipeline", "numpy", "zarr"):
            try:
                m = __import__(mod)
            except ImportError:
                continue
        if m is not None:
            out[mod] = getattr(m, "__version__", "unknown")
    return out
