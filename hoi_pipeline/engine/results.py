"""Summary metrics of a configuration's artifacts, read from the cache's manifests, and several
configurations side by side: ``hoi results`` and ``hoi compare`` (as ``dvc metrics show`` and
``dvc exp show``).

Nothing runs and nothing is written but the runner's file-hash memo: a stage whose artifact for
the configuration is not in the cache is shown as missing. A configuration is either a profile
with ``--set`` overrides, resolved as ``hoi run`` resolves it (so its artifacts are those a run
would skip), or an artifact key: that artifact and the artifacts it was made from, with the
params their manifests recorded.

A stage's metrics are the scalar leaves (number, string, bool, null) of its manifest's summary,
named by their dotted path (``splits.test.frames``); lists in a summary are per-item records,
not metrics.
"""

from __future__ import annotations

import json
import string
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

from .config import Pipeline, resolve_params
from .errors import ConfigError, PipelineError
from .params import as_dict
from .runner import FRESH, MISSING, Runner
from .store import MANIFEST, ArtifactStore

_MIN_KEY_PREFIX = 4  # hex digits of an artifact key a configuration must give


@dataclass(frozen=True)
class Configuration:
    """A profile (None: pipeline.yaml's stage params alone) with ``--set`` overrides, or an
    artifact key (a prefix of its hex digits)."""

    profile: str | None = None
    sets: tuple[str, ...] = ()
    key: str | None = None

    @property
    def label(self) -> str:
        if self.key is not None:
            return f"key {self.key}"
        return " ".join([f"--profile {self.profile}" if self.profile else "(no profile)"]
                        + [f"--set {s}" for s in self.sets])


@dataclass
class StageResult:
    """What the cache holds of one stage for a configuration."""

    stage: str
    status: str  # fresh (its artifact is in the cache) or missing
    reason: str  # why it is missing (the runner's state of the stage); "" when fresh
    key: str | None  # the artifact's key (a missing one: the key it would have, when known)
    params: dict[str, Any]  # JSON-able: resolved, or as the artifact's manifest recorded them
    metrics: dict[str, Any] = field(default_factory=dict)  # dotted path -> value (flatten_summary)


def parse_configurations(words: Sequence[str]) -> list[Configuration]:
    """Configurations from command-line words, in order: ``--profile P`` (or ``-p P``) opens
    one, each ``--set stage.param=value`` (or ``-s``) after it adds to it, and a word of hex
    digits is an artifact key.

    Raises:
        ConfigError: for an unknown option, a --set with no --profile before it, or a word that
            is no key.
    """
    configs: list[Configuration] = []
    it = iter(words)
    for word in it:
        option, _, inline = word.partition("=") if word.startswith("--") else (word, "", "")
        if option in ("--profile", "-p", "--set", "-s"):
            value = inline or next(it, None)
            if not value:
                raise ConfigError(f"{option}: expected a value after it")
            if option in ("--profile", "-p"):
                configs.append(Configuration(profile=value))
            elif not configs or configs[-1].key is not None:
                raise ConfigError(f"--set {value}: a --set changes the --profile before it; give one first")
            else:
                last = configs[-1]
                configs[-1] = Configuration(profile=last.profile, sets=last.sets + (value,))
        elif word.startswith("-"):
            raise ConfigError(f"unknown option '{word}'; a configuration is --profile P [--set stage.param=value ...] "
                              "or an artifact key")
        elif len(word) >= _MIN_KEY_PREFIX and all(c in string.hexdigits for c in word):
            configs.append(Configuration(key=word.lower()))
        else:
            raise ConfigError(f"'{word}': not an artifact key (at least {_MIN_KEY_PREFIX} hex digits); name a "
                              "profile with --profile")
    return configs


def flatten_summary(summary: dict, prefix: str = "") -> dict[str, Any]:
    """The scalar leaves of a manifest's summary, by dotted path, in the summary's order."""
    out: dict[str, Any] = {}
    for name, value in summary.items():
        path = f"{prefix}{name}"
        if isinstance(value, dict):
            out.update(flatten_summary(value, path + "."))
        elif value is None or isinstance(value, (str, int, float, bool)):
            out[path] = value
    return out


def stage_results(runner: Runner, targets: Iterable[str] | None = None) -> list[StageResult]:
    """Each stage the targets need (default: those ``hoi run`` brings up to date, with the
    optional ones they read), in pipeline order, with the metrics of its artifact for the
    runner's params, or missing (and why) when the cache has none."""
    out = []
    for st in runner.plan(targets):
        params = as_dict(runner.params[st.name])
        if st.status != FRESH:
            why = st.reason if st.status == MISSING else f"{st.status}: {st.reason}"
            out.append(StageResult(st.name, MISSING, why, st.key, params))
            continue
        manifest = runner.store.manifest(st.name, st.key)
        out.append(StageResult(st.name, FRESH, "", st.key, params, flatten_summary(manifest.get("summary") or {})))
    return out


def find_artifact(pipeline: Pipeline, prefix: str) -> tuple[str, str]:
    """(stage, full key) of the one artifact in the cache whose key starts with ``prefix``.

    Raises:
        PipelineError: when no artifact's key, or more than one, starts with it.
    """
    store = ArtifactStore(pipeline.cache_root)
    found = []
    for stage in pipeline.stages:
        for folder in store.artifacts(stage):
            if not folder.name.startswith(prefix[:16]):
                continue
            try:
                key = json.loads((folder / MANIFEST).read_text()).get("key", "")
            except (OSError, ValueError):
                continue  # not a complete artifact
            if key.startswith(prefix):
                found.append((stage, key))
    if not found:
        raise PipelineError(f"no artifact in {pipeline.cache_root} has a key starting with '{prefix}'")
    if len(found) > 1:
        raise PipelineError(f"key '{prefix}' is ambiguous: " + ", ".join(f"{s} {k[:16]}" for s, k in found))
    return found[0]


def lineage_results(pipeline: Pipeline, prefix: str) -> list[StageResult]:
    """The artifact whose key starts with ``prefix`` and every artifact it was made from (its
    manifest's inputs, and theirs), in pipeline order, with the params and metrics their
    manifests recorded; an input no longer in the cache is missing."""
    store = ArtifactStore(pipeline.cache_root)
    results: dict[str, StageResult] = {}
    todo = [find_artifact(pipeline, prefix)]
    while todo:
        stage, key = todo.pop()
        if stage in results:
            continue
        manifest = store.manifest(stage, key)
        if manifest is None:
            results[stage] = StageResult(stage, MISSING, "not in the cache", key, {})
            continue
        results[stage] = StageResult(stage, FRESH, "", key, manifest.get("params") or {},
                                     flatten_summary(manifest.get("summary") or {}))
        todo += [(entry.get("stage", name), entry["key"]) for name, entry in (manifest.get("inputs") or {}).items()]
    order = [s for s in pipeline.stages if s in results] + sorted(s for s in results if s not in pipeline.stages)
    return [results[s] for s in order]


def configuration_results(pipeline: Pipeline, config: Configuration, split: str | None = None) -> list[StageResult]:
    """:func:`stage_results` of a profile configuration (with ``--split``), or
    :func:`lineage_results` of a key."""
    if config.key is not None:
        return lineage_results(pipeline, config.key)
    params = resolve_params(pipeline, profile=config.profile, sets=config.sets, split=split)
    return stage_results(Runner(pipeline, params, log=lambda _msg: None))


@dataclass(frozen=True)
class Row:
    """One param or metric of one stage across the configurations compared."""

    stage: str
    name: str  # the param, the metric's dotted path, or "key" (the artifact key, or "missing")
    values: tuple  # per configuration; None where it has no such value (see present)
    present: tuple[bool, ...]  # whether the configuration has the value
    differences: tuple  # per configuration after the first: value - the first's (numbers only), else None


@dataclass(frozen=True)
class Comparison:
    labels: tuple[str, ...]  # the configurations, in order
    params: tuple[Row, ...]  # the params whose values differ between configurations that have the stage
    metrics: tuple[Row, ...]  # each stage's key row, then its metrics


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _row(stage: str, name: str, cells: list[tuple[bool, Any]]) -> Row:
    present = tuple(p for p, _ in cells)
    values = tuple(v if p else None for p, v in cells)
    first_ok, first = cells[0]
    diffs = tuple(v - first if first_ok and p and _number(first) and _number(v) else None for p, v in cells[1:])
    return Row(stage, name, values, present, diffs)


def side_by_side(labels: Sequence[str], results: Sequence[list[StageResult]], stage_order: Sequence[str] = ()) -> Comparison:
    """Line up several configurations' :class:`StageResult` lists: the params that differ, and
    every metric side by side with its difference to the first configuration's.

    Args:
        labels: one per configuration.
        results: one list per configuration.
        stage_order: the stages' order (pipeline.yaml's); stages it lacks follow in order seen.
    """
    by_stage = [{r.stage: r for r in rs} for rs in results]
    seen = [s for rs in results for s in (r.stage for r in rs)]
    stages = [s for s in stage_order if s in seen] + [s for s in dict.fromkeys(seen) if s not in stage_order]
    params, metrics = [], []
    for stage in stages:
        of = [m.get(stage) for m in by_stage]
        for name in dict.fromkeys(k for r in of if r is not None for k in r.params):
            cells = [(r is not None and name in r.params, r.params.get(name) if r else None) for r in of]
            if len({json.dumps(v, sort_keys=True) for p, v in cells if p}) > 1:
                params.append(_row(stage, name, cells))
        metrics.append(Row(stage, "key", tuple(None if r is None else r.key if r.status == FRESH else MISSING
                                               for r in of), tuple(r is not None for r in of), (None,) * (len(of) - 1)))
        for name in dict.fromkeys(k for r in of if r is not None for k in r.metrics):
            metrics.append(_row(stage, name, [(r is not None and name in r.metrics, r.metrics.get(name) if r else None)
                                              for r in of]))
    return Comparison(tuple(labels), tuple(params), tuple(metrics))


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, str):
        return value or '""'
    return json.dumps(value)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    return ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in [header, *rows]]


def format_results(results: list[StageResult]) -> list[str]:
    """One line per (stage, metric) with the artifact key (12 digits), and one per missing stage
    with why; a header line first."""
    rows = []
    for r in results:
        key = r.key[:12] if r.key else "-"
        if r.status != FRESH:
            rows.append([r.stage, key, MISSING, r.reason])
        elif not r.metrics:
            rows.append([r.stage, key, "-", "(no metrics)"])
        else:
            rows += [[r.stage, key, name, _cell(v)] for name, v in r.metrics.items()]
    return _table(["stage", "key", "metric", "value"], rows)


def format_comparison(c: Comparison) -> list[str]:
    """The configurations as columns A, B, ... (a legend first), the params that differ, then
    every stage's key and metrics with each column's difference to A ("-": the configuration
    has no such stage or metric)."""
    names = [chr(ord("A") + i) if i < 26 else f"C{i}" for i in range(len(c.labels))]
    lines = [f"{n}: {label}" for n, label in zip(names, c.labels)]

    def cells(row: Row) -> list[str]:
        shown = []
        for p, v in zip(row.present, row.values):
            if not p:
                shown.append("-")
            elif row.name == "key" and isinstance(v, str) and v != MISSING:
                shown.append(v[:12])
            else:
                shown.append(_cell(v))
        return shown

    lines += ["", "params that differ"]
    if c.params:
        lines += _table(["stage", "param", *names], [[r.stage, r.name, *cells(r)] for r in c.params])
    else:
        lines.append("(none)")
    diff_names = [f"{n}-{names[0]}" for n in names[1:]]
    lines += ["", "metrics"]
    lines += _table(["stage", "metric", *names, *diff_names],
                    [[r.stage, r.name, *cells(r), *("" if d is None else f"{d:+.6g}" for d in r.differences)]
                     for r in c.metrics])
    return lines
