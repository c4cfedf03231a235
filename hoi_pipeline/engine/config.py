"""pipeline.yaml: the stage graph, profiles and parameter overrides, validated before anything runs.

Parameter values are resolved in this order, later wins:
dataclass defaults < ``params`` of the stage in pipeline.yaml < profile (following ``extends``)
< ``--split`` (sets ``split`` on every stage that has one) < ``--set stage.param=value``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import math
import types
import typing
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Iterable

import yaml

from .errors import ConfigError

_STAGE_KEYS = {"module", "description", "inputs", "outputs", "params", "optional", "params_from"}


@dataclass(frozen=True)
class StageSpec:
    """One stage of the graph as pipeline.yaml declares it."""

    name: str
    module_name: str
    description: str
    inputs: tuple[str, ...]  # the names the module reads its inputs by (ctx.input(name))
    outputs: tuple[str, ...]
    defaults: dict = field(default_factory=dict, hash=False, compare=False)
    # Optional stages run only when named, or when a stage that runs reads them (inputs_used):
    # a whole-pipeline run leaves out, e.g., the detector's extra frames unless the detector asks.
    optional: bool = False
    # The upstream stage behind each input name: itself for a list of inputs; a mapping
    # ``{dataset: placement_frames}`` runs a module on another stage's artifact.
    sources: dict = field(default_factory=dict, hash=False, compare=False)
    # Another stage of the same module whose resolved params this one starts from (then its own
    # params, profile entries and --set): the same detector settings on other frames.
    params_from: str | None = None

    def source(self, name: str) -> str:
        """The upstream stage that input ``name`` reads."""
        return self.sources.get(name, name)

    @cached_property
    def module(self) -> types.ModuleType:
        try:
            mod = importlib.import_module(self.module_name)
        except ImportError as e:
            raise ConfigError(f"stage '{self.name}': cannot import module '{self.module_name}': {e}") from e
        for attr in ("Params", "run", "VERSION"):
            if not hasattr(mod, attr):
                raise ConfigError(f"stage '{self.name}': module '{self.module_name}' has no '{attr}'")
        return mod

    @property
    def params_cls(self) -> type:
        return self.module.Params

    @property
    def param_names(self) -> list[str]:
        return [f.name for f in dataclasses.fields(self.params_cls)]


@dataclass(frozen=True)
class Pipeline:
    path: Path
    cache_root: Path
    stages: dict[str, StageSpec]
    profiles: dict[str, dict]

    @property
    def default_targets(self) -> list[str]:
        """What a run that names no stage brings up to date: every stage but the optional ones."""
        return [n for n, s in self.stages.items() if not s.optional]

    def stage(self, name: str) -> StageSpec:
        if name not in self.stages:
            raise ConfigError(f"unknown stage '{name}'; valid stages: {', '.join(self.stages)}")
        return self.stages[name]


class _UniqueKeyLoader(yaml.SafeLoader):
    """safe_load that refuses a key given twice in one mapping: PyYAML keeps the last one, so a
    second entry for a stage or param would silently replace the first."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":  # `<<: *anchor`: its keys may be overridden
                continue
            key = self.construct_object(key_node, deep=deep)
            try:
                duplicate = key in seen
                seen.add(key)
            except TypeError:  # a list or mapping as a key
                raise yaml.constructor.ConstructorError(
                    None, None, f"a key must be a name, not {type(key).__name__}", key_node.start_mark) from None
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (its first entry would be silently dropped)", key_node.start_mark)
        return super().construct_mapping(node, deep=deep)


def _read_yaml(path: Path) -> Any:
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read {path}: {e.strerror or e}") from e
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as e:
        where = getattr(e, "problem_mark", None)
        at = f" at line {where.line + 1}" if where else ""
        raise ConfigError(f"{path} is not valid YAML{at}: {getattr(e, 'problem', e)}") from e


def load_pipeline(path: str | Path = "pipeline.yaml", cache_root: str | Path | None = None) -> Pipeline:
    """Parse and check the graph: known keys, inputs defined earlier, no duplicate stages."""
    path = Path(path)
    doc = _read_yaml(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("stages"), dict):
        raise ConfigError(f"{path}: expected a mapping with a 'stages' mapping")
    unknown_top = set(doc) - {"stages", "profiles", "cache_root"}
    if unknown_top:
        raise ConfigError(f"{path}: unknown top-level key(s) {sorted(unknown_top)}; valid: cache_root, profiles, stages")
    stages: dict[str, StageSpec] = {}
    for name, body in doc["stages"].items():
        body = body or {}
        if not isinstance(body, dict):
            raise ConfigError(f"{path}: stage '{name}' must be a mapping")
        bad = set(body) - _STAGE_KEYS
        if bad:
            raise ConfigError(f"{path}: stage '{name}' has unknown key(s) {sorted(bad)}; valid: {sorted(_STAGE_KEYS)}")
        if "module" not in body:
            raise ConfigError(f"{path}: stage '{name}' names no module")
        _check_field_types(path, name, body)
        raw_inputs = body.get("inputs") or ()
        sources = dict(raw_inputs) if isinstance(raw_inputs, dict) else {i: i for i in raw_inputs}
        optional = body.get("optional", False)
        if not isinstance(optional, bool):
            raise ConfigError(f"{path}: stage '{name}': optional must be true or false, got {optional!r}")
        for role, upstream in sources.items():
            if upstream not in stages:
                via = f" from '{upstream}'" if upstream != role else ""
                raise ConfigError(f"{path}: stage '{name}' takes input '{role}'{via}, which is not a stage defined "
                                  "before it")
        params_from = body.get("params_from")
        if params_from is not None:
            if params_from not in stages:
                raise ConfigError(f"{path}: stage '{name}': params_from '{params_from}' is not a stage defined before it")
            if stages[params_from].module_name != body["module"]:
                raise ConfigError(f"{path}: stage '{name}': params_from '{params_from}' runs module "
                                  f"'{stages[params_from].module_name}', not '{body['module']}'")
        stages[name] = StageSpec(
            name=name,
            module_name=body["module"],
            description=str(body.get("description", "")).strip(),
            inputs=tuple(sources),
            outputs=tuple(body.get("outputs") or ()),
            defaults=dict(body.get("params") or {}),
            optional=optional,
            sources={r: u for r, u in sources.items() if r != u},
            params_from=params_from,
        )
    profiles = doc.get("profiles") or {}
    if not isinstance(profiles, dict):
        raise ConfigError(f"{path}: 'profiles' must be a mapping")
    root = Path(cache_root if cache_root is not None else doc.get("cache_root", "cache"))
    if not root.is_absolute():
        root = path.resolve().parent / root
    return Pipeline(path=path, cache_root=root, stages=stages, profiles=profiles)


def _names(value: Any) -> bool:
    return isinstance(value, list) and all(isinstance(v, str) for v in value)


def _check_field_types(path: Path, name: str, body: dict) -> None:
    """A stage entry's fields have the types load_pipeline reads them as (else one ConfigError
    naming the file, the stage and the key, not a TypeError from deep inside)."""
    inputs = body.get("inputs")
    expected = {
        "module": (isinstance(body["module"], str), "a module name"),
        "description": (isinstance(body.get("description", ""), str), "a string"),
        "inputs": (inputs is None or _names(inputs) or (isinstance(inputs, dict) and all(
            isinstance(k, str) and isinstance(v, str) for k, v in inputs.items())),
            "a list of stage names or a mapping of input name -> stage"),
        "outputs": (body.get("outputs") is None or _names(body["outputs"]), "a list of names"),
        "params": (body.get("params") is None or isinstance(body["params"], dict), "a mapping of param -> value"),
        "params_from": (body.get("params_from") is None or isinstance(body["params_from"], str), "a stage name"),
    }
    for key, (ok, what) in expected.items():
        if key in body and not ok:
            raise ConfigError(f"{path}: stage '{name}': {key} must be {what}, got {body[key]!r}")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def coerce(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against the annotation ``tp``; return it normalised (lists -> tuples).

    Supported annotations: bool, int, float, str, tuple[T, ...], and ``T | None``.
    """
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return coerce(value, a, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        (item_tp, *_rest) = typing.get_args(tp)
        return tuple(coerce(v, item_tp, f"{where}[{i}]") for i, v in enumerate(value))
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, str):  # YAML 1.1 reads 1e-4 (no dot) as a string
            with contextlib.suppress(ValueError):
                value = float(value)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):  # NaN / inf cannot be hashed into a key (strict JSON)
                raise ConfigError(f"{where}: expected a finite number, got {value!r}")
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    else:
        raise ConfigError(f"{where}: unsupported parameter type {_type_name(tp)}")
    raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r} ({type(value).__name__})")


def parse_set(expr: str, pipeline: Pipeline) -> tuple[str, str, Any]:
    """Parse ``stage.param=value``; the value is read as YAML (so 64 is an int, [1, 2] a list)."""
    if "=" not in expr or "." not in expr.split("=", 1)[0]:
        raise ConfigError(f"--set {expr!r}: expected stage.param=value")
    lhs, raw = expr.split("=", 1)
    stage, key = lhs.split(".", 1)
    pipeline.stage(stage)
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    hints = typing.get_type_hints(pipeline.stages[stage].params_cls)
    if hints.get(key) is str and not isinstance(value, str):
        value = raw  # e.g. a numeric-looking name or path
    return stage, key, value


def _profile_chain(pipeline: Pipeline, name: str) -> list[tuple[str, dict]]:
    """(profile name, its own body without ``extends``) from the root of the chain to ``name``."""
    chain, seen = [], set()
    while name is not None:
        if name in seen:
            raise ConfigError(f"profile '{name}' extends itself in a cycle")
        if name not in pipeline.profiles:
            raise ConfigError(f"unknown profile '{name}'; valid profiles: {', '.join(pipeline.profiles) or '(none)'}")
        seen.add(name)
        body = pipeline.profiles[name] or {}
        if not isinstance(body, dict):
            raise ConfigError(f"{pipeline.path}: profile '{name}' must be a mapping of stage -> params, got {body!r}")
        body = dict(body)
        child, name = name, body.pop("extends", None)
        if name is not None and name not in pipeline.profiles:
            raise ConfigError(f"{pipeline.path}: profile '{child}' extends unknown profile '{name}'; valid profiles: "
                              f"{', '.join(pipeline.profiles)}")
        chain.append((child, body))
    return chain[::-1]


def resolve_params(
    pipeline: Pipeline,
    profile: str | None = None,
    sets: Iterable[str] = (),
    split: str | None = None,
) -> dict[str, Any]:
    """Params instance per stage after applying every layer of overrides; validates all of them."""
    layers: list[tuple[str, dict]] = [(f"{pipeline.path}: stage params", {n: s.defaults for n, s in pipeline.stages.items()})]
    if profile is not None and not profile.strip():  # e.g. `--profile $PROFILE` with PROFILE unset
        raise ConfigError(f"--profile {profile!r}: an empty profile name (leave --profile out for the stage params "
                          f"alone); valid profiles: {', '.join(pipeline.profiles) or '(none)'}")
    if profile is not None:
        chain = _profile_chain(pipeline, profile)
        extended_by = [child for child, _ in chain[1:]] + [None]  # each layer's direct child
        layers += [(f"{pipeline.path}: profile '{name}'" + (f" (extended by '{child}')" if child else ""), body)
                   for (name, body), child in zip(chain, extended_by)]
    overrides: dict[str, dict] = {}
    for expr in sets:
        stage, key, value = parse_set(expr, pipeline)
        overrides.setdefault(stage, {})[key] = value
    for src, layer in layers:
        for stage in layer:
            if stage not in pipeline.stages:
                raise ConfigError(f"{src}: unknown stage '{stage}'; valid stages: {', '.join(pipeline.stages)}")
    resolved: dict[str, Any] = {}
    for name, spec in pipeline.stages.items():
        cls = spec.params_cls
        hints = typing.get_type_hints(cls)
        values: dict[str, Any] = {}
        if spec.params_from:  # the other stage's resolved params, then this stage's own layers
            values = {f.name: getattr(resolved[spec.params_from], f.name) for f in dataclasses.fields(cls)}
        stage_layers = [(src, layer.get(name) or {}) for src, layer in layers]
        if split is not None and "split" in hints and not spec.params_from:  # a copy keeps its own frames
            stage_layers.append(("--split", {"split": split}))
        stage_layers.append(("--set", overrides.get(name, {})))
        for src, body in stage_layers:
            if not isinstance(body, dict):
                raise ConfigError(f"{src}: entry for stage '{name}' must be a mapping")
            for key, value in body.items():
                if key not in hints:
                    raise ConfigError(
                        f"{src}: unknown parameter '{name}.{key}'; valid for {name}: {', '.join(spec.param_names)}"
                    )
                where = f"{name}.{key}" if src == "--set" else f"{src}: {name}.{key}"
                values[key] = coerce(value, hints[key], where)
        for f in dataclasses.fields(cls):
            least, value = f.metadata.get("minimum"), values.get(f.name, f.default)
            if least is not None and value is not None and value < least:
                raise ConfigError(f"{name}.{f.name}: {value!r} is below its minimum {least!r}")
        resolved[name] = cls(**values)
    return resolved
