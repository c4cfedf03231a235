"""The `hoi` command. Each command parses and validates, then calls a plain function.

Heavy modules (torch, dask, zarr, trimesh) are imported only by the stages that use them, so
`hoi --help`, `hoi status` and a no-op `hoi run` stay fast.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shlex
import shutil
import sys
from pathlib import Path
from typing import List, Optional

import typer

from .checkpoints import WEIGHTS_FORMAT
from .engine.config import load_pipeline, resolve_params
from .engine.describe import params_markdown, with_params_section
from .engine.distributed import Launch
from .engine.errors import Interrupted, LockedError, PipelineError
from .engine.executor import WORKER_WAIT_S, check_scheduler
from .engine.files import export_entries, make_folder, publish_folder, staging_folder, write_refused
from .engine.progress import Progress
from .engine.results import (configuration_results, format_comparison, format_results, parse_configurations,
                             side_by_side, stage_results)
from .engine.runner import Runner
from .engine.store import LOCKS

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="hoi_pipeline: 3D human-object interaction reconstruction, as cached stages.")

PipelineOpt = typer.Option(os.environ.get("HOI_PIPELINE", "pipeline.yaml"), "--pipeline", help="The stage graph.")
CacheOpt = typer.Option(os.environ.get("HOI_CACHE"), "--cache", help="Cache root (default: pipeline.yaml's cache_root).")
ProfileOpt = typer.Option(None, "--profile", "-p", help="Profile of pipeline.yaml (tiny, demo, shift, photos, "
                          "behave, chore, small, orbit, world, crops, paper; method: the shipped method's choices, which "
                          "the others extend; README's Profiles).")
SplitOpt = typer.Option(None, "--split", help="Dataset split for the per-image stages (train, val, test).")
SetOpt = typer.Option(None, "--set", "-s", help="Override one param: stage.param=value (repeatable).")


def _runner(pipeline: str, cache: Optional[str], profile: Optional[str], sets: Optional[List[str]],
            split: Optional[str], scheduler: str = "sync", workers: int = 2,
            worker_wait: float = WORKER_WAIT_S, parallel: Launch = Launch()) -> Runner:
    pipe = load_pipeline(pipeline, cache_root=cache)
    params = resolve_params(pipe, profile=profile, sets=sets or (), split=split)
    return Runner(pipe, params, scheduler=check_scheduler(scheduler), workers=workers, log=_log, progress=_progress,
                  worker_wait=worker_wait, parallel=parallel)


def _log(msg: str) -> None:
    print(msg, flush=True)


def _progress(desc: str, total: int, done: int = 0) -> Progress:
    """Progress on stderr: rate and ETA, redrawn on a terminal, a line per 10 % in a log."""
    return Progress(desc, total, done, stream=sys.stderr)


def _run_hint(stage: str, profile: str | None, split: str | None, sets: list[str] | None,
              pipeline: str, cache: str | None) -> str:
    """The `hoi run` command that makes the artifact inspect or export was asked for (with the
    --pipeline and --cache it was asked in, unless they are the defaults the command would use)."""
    words = ["hoi", "run", stage] + (["--profile", profile] if profile else []) + (["--split", split] if split else [])
    for expr in sets or ():
        words += ["--set", shlex.quote(expr)]
    if pipeline != PipelineOpt.default:
        words += ["--pipeline", shlex.quote(pipeline)]
    if cache is not None and cache != CacheOpt.default:
        words += ["--cache", shlex.quote(cache)]
    return " ".join(words)


def _fail(e: Exception) -> None:
    if isinstance(e, Interrupted):  # Ctrl-C: what was kept, not an error; 130 as a shell reports SIGINT
        typer.echo(str(e), err=True)
        raise typer.Exit(130)
    typer.echo(f"error: {e}", err=True)
    raise typer.Exit(1)


@app.command()
def run(
    stages: Optional[List[str]] = typer.Argument(None, help="Stages to bring up to date (default: all but the optional ones)."),
    profile: Optional[str] = ProfileOpt,
    split: Optional[str] = SplitOpt,
    set_: Optional[List[str]] = SetOpt,
    force: bool = typer.Option(False, "--force", help="Rerun the named stages even if fresh (none named: every "
                               "stage the run brings up to date, the optional ones it reads included)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Print what would run and why; run nothing."),
    scheduler: str = typer.Option("sync", "--scheduler", help="sync | threads | processes | tcp://HOST:PORT"),
    workers: int = typer.Option(2, "--workers", help="Local workers for threads/processes."),
    worker_wait: float = typer.Option(WORKER_WAIT_S, "--worker-wait", help="Seconds a stage waits for a cluster "
                                      "that has lost all its workers before it stops (its finished chunks kept)."),
    nproc: int = typer.Option(1, "--nproc", help="Processes per machine that each data-parallel training stage "
                              "(train_pvqvae, train_decoder) trains with, through torch.distributed (gloo on the "
                              "CPU, nccl on GPUs: one GPU each); its batch_size is the global batch, split among "
                              "them. A named stage that is not data-parallel is refused."),
    nnodes: int = typer.Option(1, "--nnodes", help="Machines training together; run the same command on each, "
                               "with its --node-rank."),
    node_rank: int = typer.Option(0, "--node-rank", help="This machine's rank in [0, --nnodes); node 0 writes the "
                                  "artifact."),
    rdzv_endpoint: str = typer.Option("", "--rdzv-endpoint", help="HOST:PORT of node 0, where the machines meet "
                                      "(torch's static rendezvous; --nnodes > 1)."),
    pipeline: str = PipelineOpt,
    cache: Optional[str] = CacheOpt,
) -> None:
    """Run stages (and the stale stages they need), skipping what is fresh."""
    try:
        if workers < 1:
            raise PipelineError(f"--workers {workers}: must be at least 1")
        if worker_wait <= 0:
            raise PipelineError(f"--worker-wait {worker_wait:g}: must be > 0 seconds")
        parallel = Launch(nproc=nproc, nnodes=nnodes, node_rank=node_rank, rdzv_endpoint=rdzv_endpoint)
        runner = _runner(pipeline, cache, profile, set_, split, scheduler, workers, worker_wait, parallel)
        targets = stages or runner.pipeline.default_targets
        for t in targets:
            runner.pipeline.stage(t)
        forced = (targets if stages else runner.closure(targets)) if force else ()
        # named stages only: with none named the data-parallel ones among the defaults use --nproc
        runner.run(stages or None, force=forced, dry_run=dry_run)
    except KeyboardInterrupt:  # outside a stage (planning, hashing): nothing of a stage to keep
        _fail(Interrupted("interrupted; rerun to resume"))
    except PipelineError as e:
        _fail(e)


@app.command()
def status(
    profile: Optional[str] = ProfileOpt,
    split: Optional[str] = SplitOpt,
    set_: Optional[List[str]] = SetOpt,
    verify: bool = typer.Option(False, "--verify", help="Also check that each fresh artifact's files are still "
                                "those its manifest recorded (a damaged one shows as 'damaged'; exit code 1)."),
    pipeline: str = PipelineOpt,
    cache: Optional[str] = CacheOpt,
) -> None:
    """Each stage: fresh, stale (and why), missing, running (by another process), or pending on an
    upstream stage."""
    try:
        runner = _runner(pipeline, cache, profile, set_, split)
        damaged = 0
        for st in runner.plan():  # no stage checks: they may import torch, and status stays light
            key = st.key[:12] if st.key else "-" * 12
            status, reason = st.status, st.reason
            if verify and status == "fresh":
                try:
                    runner.store.verify(st.name, st.key)
                except PipelineError as e:
                    status, reason, damaged = "damaged", str(e), damaged + 1
            holder = runner.store.holder(st.name, st.key) if st.key and status != "fresh" else None
            if holder:  # another process works on this very key: a run now would wait for it
                status, reason = "running", f"by {holder} ({reason})"
            typer.echo(f"{st.name:<16} {status:<8} {key}  {reason}")
    except PipelineError as e:
        _fail(e)
    if damaged:
        raise typer.Exit(1)


@app.command()
def stages(
    params: bool = typer.Option(False, "--params", help="Print every stage's parameters instead, as the markdown "
                                "tables of docs/stages.md (name, type, default, key, help)."),
    update: Optional[Path] = typer.Option(None, "--update", help="With --params: write the tables into this "
                                          "markdown file, replacing the section they wrote there before."),
    pipeline: str = PipelineOpt,
) -> None:
    """List the stages: name, description, inputs, outputs; or their parameters."""
    section = None
    try:
        pipe = load_pipeline(pipeline)
        if update is not None and not params:
            raise PipelineError("--update FILE goes with --params")
        if params:
            section = params_markdown(pipe)
        if update is not None:
            try:
                update.write_text(with_params_section(update.read_text(), section))
            except OSError as e:
                raise PipelineError(f"{update}: {e.strerror or e}") from None
    except PipelineError as e:
        _fail(e)
    if update is not None:
        typer.echo(f"wrote the parameter tables into {update}")
        return
    if section is not None:
        typer.echo(section, nl=False)
        return
    for spec in pipe.stages.values():
        typer.echo(f"{spec.name:<16} {spec.description}")
        inputs = [i if spec.source(i) == i else f"{i}={spec.source(i)}" for i in spec.inputs]
        typer.echo(f"{'':<16} inputs: {', '.join(inputs) or '-'}   outputs: {', '.join(spec.outputs) or '-'}"
                   + ("   (optional: runs when named or read)" if spec.optional else "")
                   + (f"   (params of {spec.params_from})" if spec.params_from else ""))


@app.command()
def results(
    stages: Optional[List[str]] = typer.Argument(None, help="Stages to show, with the stages they read (default: "
                                                 "those `hoi run` brings up to date)."),
    profile: Optional[str] = ProfileOpt,
    split: Optional[str] = SplitOpt,
    set_: Optional[List[str]] = SetOpt,
    as_json: bool = typer.Option(False, "--json", help="Print each stage's key, status, params and metrics as JSON."),
    pipeline: str = PipelineOpt,
    cache: Optional[str] = CacheOpt,
) -> None:
    """Every stage's summary metrics for a configuration, with the artifact key, read from the
    cache; nothing runs, and a stage without an artifact shows as missing."""
    try:
        runner = _runner(pipeline, cache, profile, set_, split)
        for t in stages or ():
            runner.pipeline.stage(t)
        rows = stage_results(runner, stages or None)
    except PipelineError as e:
        _fail(e)
    if as_json:
        typer.echo(json.dumps([dataclasses.asdict(r) for r in rows], indent=2))
    else:
        typer.echo("\n".join(format_results(rows)))


@app.command(context_settings={"ignore_unknown_options": True, "allow_extra_args": True})
def compare(
    configs: Optional[List[str]] = typer.Argument(None, metavar="CONFIG...", help="Two or more configurations, "
                                                  "each `--profile P [--set stage.param=value ...]` (a --set changes "
                                                  "the --profile before it) or an artifact key (hex digits)."),
    split: Optional[str] = SplitOpt,
    as_json: bool = typer.Option(False, "--json", help="Print the params that differ and the metrics as JSON."),
    pipeline: str = PipelineOpt,
    cache: Optional[str] = CacheOpt,
) -> None:
    """Configurations side by side, read from the cache: the params that differ, and every
    stage's key and metrics with their difference to the first configuration (nothing runs; a
    stage without an artifact shows as missing)."""
    try:
        configurations = parse_configurations(configs or [])
        if len(configurations) < 2:
            raise PipelineError(f"compare needs two or more configurations, got {len(configurations)}: "
                                "--profile P [--set stage.param=value ...] or an artifact key, each")
        pipe = load_pipeline(pipeline, cache_root=cache)
        comparison = side_by_side([c.label for c in configurations],
                                  [configuration_results(pipe, c, split) for c in configurations], list(pipe.stages))
    except PipelineError as e:
        _fail(e)
    if as_json:
        typer.echo(json.dumps(dataclasses.asdict(comparison), indent=2))
    else:
        typer.echo("\n".join(format_comparison(comparison)))


@app.command()
def inspect(
    stage: str = typer.Argument(..., help="Stage whose artifact to show."),
    sample: Optional[int] = typer.Option(None, "--sample", help="Show one sample (row) of per-sample arrays."),
    png: Optional[Path] = typer.Option(None, "--png", help="Write a picture of the sample to this file."),
    as_json: bool = typer.Option(False, "--json", help="Print the manifest (params, inputs, summary) as JSON."),
    profile: Optional[str] = ProfileOpt,
    split: Optional[str] = SplitOpt,
    set_: Optional[List[str]] = SetOpt,
    pipeline: str = PipelineOpt,
    cache: Optional[str] = CacheOpt,
) -> None:
    """Arrays of a stage's artifact with shapes, dtypes, units and stats; optionally a PNG."""
    try:
        if sample is not None and sample < 0:
            raise PipelineError(f"--sample {sample}: a row number must be >= 0")
        runner = _runner(pipeline, cache, profile, set_, split)
        spec = runner.pipeline.stage(stage)
        st, folder = runner.artifact(stage)
        if folder is None:
            raise PipelineError(f"stage '{stage}' has no artifact for this config ({st.status}: {st.reason}); "
                                f"run `{_run_hint(stage, profile, split, set_, pipeline, cache)}`")
        manifest = runner.store.manifest(stage, st.key)
        if as_json:
            typer.echo(json.dumps(manifest, indent=2, sort_keys=True))
        else:
            from .engine.describe import describe_zarr

            typer.echo(f"{stage} {st.key[:16]}  {folder}")
            typer.echo(f"summary: {json.dumps(manifest.get('summary', {}), sort_keys=True)}")
            if (folder / "data.zarr").exists():
                for line in describe_zarr(folder / "data.zarr", sample):
                    typer.echo("  " + line)
        if png is not None:
            hook = getattr(spec.module, "inspect_png", None)
            if hook is None:
                raise PipelineError(f"stage '{stage}' has no picture to draw")
            hook(folder, 0 if sample is None else sample, png, runner.params[stage], split=split)
            typer.echo(f"wrote {png}")
    except PipelineError as e:
        _fail(e)


@app.command()
def export(
    stage: str = typer.Argument(..., help="Stage whose artifact to export (e.g. sdf, mesh)."),
    dest: Path = typer.Argument(..., help="Output folder."),
    fmt: str = typer.Option(..., "--format", help="Format the stage offers (e.g. autosdf-h5, ply, obj)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the content of a folder that is not "
                                   "empty (weights exports add their stage's files to the folder instead)."),
    profile: Optional[str] = ProfileOpt,
    split: Optional[str] = SplitOpt,
    set_: Optional[List[str]] = SetOpt,
    pipeline: str = PipelineOpt,
    cache: Optional[str] = CacheOpt,
) -> None:
    """Write a stage's artifact in an external format."""
    try:
        runner = _runner(pipeline, cache, profile, set_, split)
        spec = runner.pipeline.stage(stage)
        hook = getattr(spec.module, "export", None)
        if hook is None:
            raise PipelineError(f"stage '{stage}' exports nothing")
        formats = getattr(spec.module, "FORMATS", None)  # without it the hook alone checks the format
        if formats is not None and fmt not in formats:
            raise PipelineError(f"unknown export format '{fmt}' for {stage} (it exports {', '.join(formats)})")
        # the real folder: a symlinked DEST gets the export where it points, and '.' has a name
        dest = Path(os.path.realpath(dest))
        if dest.exists() and not dest.is_dir():
            raise PipelineError(f"{dest}: exists and is not a folder; name a folder to write into")
        cache_root = Path(os.path.realpath(runner.pipeline.cache_root))
        if dest == cache_root or cache_root in dest.parents or dest in cache_root.parents:
            raise PipelineError(f"{dest}: holds the cache ({cache_root}) or lies inside it; export to a folder "
                                "outside the cache")
        # Weights files are named by stage, so every training stage exports into one folder
        # (models/); other exports own their folder, and an earlier export's files left beside
        # the new ones would read as part of it.
        merge = fmt == WEIGHTS_FORMAT
        if not merge and dest.is_dir() and export_entries(dest):
            if not overwrite:
                raise PipelineError(f"{dest}: not empty; name a new or empty folder, or pass --overwrite to "
                                    "replace its content with this export")
            cwd = Path(os.path.realpath(os.getcwd()))
            if dest == cwd or dest in cwd.parents:
                raise PipelineError(f"{dest}: --overwrite would replace the folder you are working in; name "
                                    "another folder")
        st, folder = runner.artifact(stage)
        if folder is None:
            raise PipelineError(f"stage '{stage}' has no artifact for this config ({st.status}: {st.reason}); "
                                f"run `{_run_hint(stage, profile, split, set_, pipeline, cache)}`")
        make_folder(dest.parent, dest)
        try:
            with staging_folder(dest) as staging:  # a killed export leaves dest as it was
                try:
                    n = hook(folder, fmt, staging, runner.params[stage])
                except OSError as e:  # a file the hook writes: its path under dest, not a traceback
                    where = f" ({str(e.filename).replace(str(staging), str(dest))})" if e.filename else ""
                    raise PipelineError(f"export to {dest} failed: {e.strerror or e}{where}") from None
                publish_folder(staging, dest, merge)
        except OSError as e:  # the staging folder, or the renames into dest
            why = write_refused(e)
            if why is not None:
                raise PipelineError(f"{dest}: cannot be written ({why}: {e.filename}); export to a writable "
                                    "folder") from None
            raise PipelineError(f"export to {dest} failed: {e.strerror or e} ({e.filename})") from None
        typer.echo(f"wrote {n} file(s) to {dest}")
    except PipelineError as e:
        _fail(e)


@app.command()
def clean(
    stages: Optional[List[str]] = typer.Argument(None, help="Stages whose artifacts to delete."),
    unreferenced: bool = typer.Option(False, "--unreferenced", help="Delete artifacts no `current` pointer names, "
                                      "and the partial work killed runs left (a rerun would resume from it)."),
    all_: bool = typer.Option(False, "--all", help="Delete every artifact of every stage."),
    yes: bool = typer.Option(False, "--yes", "-y", help="Do not ask."),
    pipeline: str = PipelineOpt,
    cache: Optional[str] = CacheOpt,
) -> None:
    """Delete cached artifacts (and leftovers of killed runs)."""
    try:
        pipe = load_pipeline(pipeline, cache_root=cache)
        for s in stages or ():
            pipe.stage(s)
    except PipelineError as e:
        _fail(e)
    from .engine.runner import ArtifactStore

    store = ArtifactStore(pipe.cache_root)
    if not (stages or unreferenced or all_):
        _fail(PipelineError("name stages, or pass --unreferenced or --all"))
    victims: dict[str, list] = {}
    for name in pipe.stages:
        if stages and name not in stages:
            continue
        d = store.stage_dir(name)
        if not d.is_dir():
            continue
        current = store.current_key(name)
        for p in sorted(d.iterdir()):
            if p.name in (".lock", LOCKS, "current"):  # .lock: the per-stage lock of older caches
                continue
            leftover = p.name.startswith((".partial-", ".trash-"))
            if unreferenced and not leftover and current and current.startswith(p.name):
                continue
            victims.setdefault(name, []).append(p)
    n = sum(map(len, victims.values()))
    if not n:
        typer.echo("nothing to delete")
        return
    if not yes and not typer.confirm(f"delete {n} artifact folder(s)?"):
        raise typer.Exit(1)
    deleted = 0
    for name, paths in victims.items():
        for p in paths:
            # A key that a run holds: its partial folder is work in progress, leave the key alone.
            # A .trash- folder is a replaced artifact a commit is deleting: no key of its own.
            key = p.name.removeprefix(".partial-")
            held = contextlib.nullcontext() if p.name.startswith(".trash-") else store.lock(name, key, wait=False)
            try:
                with held:
                    shutil.rmtree(p) if p.is_dir() else p.unlink()
                deleted += 1
            except LockedError as e:
                typer.echo(f"skipped {p}: {e}", err=True)
    typer.echo(f"deleted {deleted} folder(s)")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
