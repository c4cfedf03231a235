"""Declaring stage parameters.

A stage's parameters are a frozen dataclass. Field metadata tells the runner how a field enters
the cache key:

- hashed (default): the value is part of the key, so changing it reruns the stage.
- ``hashed=False``: execution detail that does not change the result (workers, device, threads,
  batch and chunk sizes); torch's float32 kernels may round differently with them (about 1e-7
  relative, docs/ARCHITECTURE.md "Executor"), which is not a reason to rerun.
- ``path=True``: the value names an external file or folder; its *content* hash enters the key,
  so editing the file reruns the stage and moving it does not.
- ``omit_default=True``: for a param added to a stage that already has artifacts, whose default
  reproduces what the stage did before it existed: while it holds that default it stays out of
  the key, so adding it leaves those artifacts fresh; any other value enters the key. (Its
  default must then never change: that would change the output without changing the key.)
"""

from __future__ import annotations

import dataclasses
from typing import Any


def param(default: Any, *, hashed: bool = True, path: bool = False, omit_default: bool = False,
          minimum: float | None = None, help: str = "") -> Any:
    """A dataclass field with the runner's metadata (see the module docstring); ``minimum``: the
    smallest value allowed, checked when the params are resolved (a ConfigError naming the key)."""
    meta = {"hashed": hashed, "path": path, "omit_default": omit_default, "minimum": minimum, "help": help}
    if isinstance(default, (list, dict, set)):
        raise TypeError("mutable defaults are not allowed in frozen params; use a tuple")
    return dataclasses.field(default=default, metadata=meta)


def is_hashed(field: dataclasses.Field) -> bool:
    return field.metadata.get("hashed", True)


def in_key(field: dataclasses.Field, value: Any) -> bool:
    """Whether this value of the field enters the cache key."""
    if not is_hashed(field):
        return False
    return not (field.metadata.get("omit_default", False) and value == field.default)


def is_path(field: dataclasses.Field) -> bool:
    return field.metadata.get("path", False)


def as_dict(params: Any) -> dict[str, Any]:
    """All fields of a params instance as plain JSON-able values (tuples become lists)."""
    out = {}
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out
