"""Text descriptions: of an artifact's arrays (path, shape, dtype, units/frame, stats), for
``hoi inspect``; and of every stage's parameters, the tables docs/stages.md holds, for
``hoi stages --params``."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

from .errors import PipelineError

# Stats of large arrays are taken over a bounded prefix so that inspect stays quick.
_STATS_MAX_ELEMENTS = 5_000_000


def _stats(arr, sample: int | None) -> str:
    import numpy as np

    if arr.size == 0:
        return "empty"
    if sample is not None and arr.ndim >= 1:
        if sample >= arr.shape[0]:
            return f"(no sample {sample}: {arr.shape[0]} rows)"
        data = np.asarray(arr[sample])
    else:
        rows = max(1, _STATS_MAX_ELEMENTS // max(1, int(np.prod(arr.shape[1:]))))
        data = np.asarray(arr[:rows]) if arr.ndim >= 1 else np.asarray(arr[()])
    if data.dtype.kind in "biuf":
        finite = data[np.isfinite(data)] if data.dtype.kind == "f" else data
        nan = int(data.size - finite.size)
        if finite.size == 0:
            return f"all NaN/inf ({nan})"
        s = f"min {finite.min():.4g} max {finite.max():.4g} mean {finite.astype(np.float64).mean():.4g}"
        if nan:
            s += f" non-finite {nan}"
        if sample is not None and data.size <= 12:
            s = f"value {np.array2string(data, precision=4, separator=', ')}"
        return s
    if data.size <= 4:
        return f"value {data.tolist()}"
    return f"{data.dtype}"


def _rows(arrays) -> int | None:
    """A group's per-sample row count: the first dimension that most of its arrays share (the
    smaller on a tie). Arrays with another first dimension (concatenated mesh vertices and faces
    beside their per-shape offsets) are not indexed by ``--sample``."""
    from collections import Counter

    counts = Counter(a.shape[0] for a in arrays if a.ndim >= 1)
    if not counts:
        return None
    return max(counts.items(), key=lambda kv: (kv[1], -kv[0]))[0]


def describe_zarr(path: Path, sample: int | None = None) -> list[str]:
    """One line per array of the zarr group at ``path`` (recursively). With ``sample``, the
    group's per-sample arrays (:func:`_rows`) show that row; the others their whole stats."""
    import zarr

    root = zarr.open_group(str(path), mode="r")
    lines, group_rows = [], []

    def walk(group, prefix: str) -> None:
        members = sorted(group.members(), key=lambda kv: kv[0])
        rows = _rows([m for _, m in members if not isinstance(m, zarr.Group)])
        if rows is not None:
            group_rows.append(rows)
        for name, member in members:
            full = f"{prefix}{name}"
            if isinstance(member, zarr.Group):
                walk(member, full + "/")
                continue
            attrs = dict(member.attrs)
            meta = ", ".join(f"{k}={attrs[k]}" for k in ("units", "frame") if k in attrs)
            per_sample = sample is not None and member.ndim >= 1 and member.shape[0] == rows
            stats = _stats(member, sample if per_sample else None)
            if sample is not None and not per_sample:
                stats += "  (not per-sample: whole array)"
            lines.append(f"{full:<32} {str(tuple(member.shape)):<20} {str(member.dtype):<8} "
                         f"{meta + '  ' if meta else ''}{stats}")

    walk(root, "")
    if sample is not None and group_rows and sample >= max(group_rows):
        # a row no group has: an error, not a screen of "(no sample ...)" lines
        most = max(group_rows)
        rows = f"rows 0 to {most - 1}" if most else "no rows"
        raise PipelineError(f"--sample {sample}: no such row; the artifact's per-sample arrays have "
                            f"{most} rows at most ({rows})")
    return lines


# The section of docs/stages.md that `hoi stages --params --update docs/stages.md` writes.
PARAMS_BEGIN = ("<!-- BEGIN PARAMS: generated from each stage's Params by `make stage-docs`; "
                "edit the dataclasses, not this section -->")
PARAMS_END = "<!-- END PARAMS -->"


def _type_text(tp, minimum) -> str:
    name = getattr(tp, "__name__", None) if typing.get_origin(tp) is None else None
    text = name or str(tp).replace("typing.", "").replace("NoneType", "None")
    return text if minimum is None else f"{text} >= {minimum:g}"


def _value_text(value) -> str:
    """A value as pipeline.yaml or --set writes it."""
    if isinstance(value, bool) or value is None:
        return "`" + {True: "true", False: "false", None: "null"}[value] + "`"
    if isinstance(value, tuple):
        value = list(value)
    return f"`{value}`" if value != "" else '`""`'


def _key_text(field: dataclasses.Field) -> str:
    """How the field enters the cache key (hoi_pipeline/engine/params.py)."""
    if not field.metadata.get("hashed", True):
        return "no"
    if field.metadata.get("path", False):
        return "file content"
    if field.metadata.get("omit_default", False):
        return "unless default"
    return "yes"


def params_markdown(pipeline) -> str:
    """The parameter tables of every stage module as markdown, between :data:`PARAMS_BEGIN` and
    :data:`PARAMS_END`: per module, each param's name, type (with its minimum), default (the
    dataclass's, under pipeline.yaml's stage params), how it enters the cache key, and help.
    A stage that runs a module an earlier stage ran gets a line naming that stage and its own
    pipeline.yaml params instead of a second table."""
    lines = [PARAMS_BEGIN, "", "## Parameters", "",
             "Each stage's `Params` dataclass, the defaults before any profile (pipeline.yaml's `profiles`) "
             "or `--set`. key: whether a value enters the cache key (no: an execution detail; file content: "
             "the content of the file or folder it names; unless default: only a value other than the "
             "default)."]
    first_of: dict[str, str] = {}
    for name, spec in pipeline.stages.items():
        own = ", ".join(f"{k}: {_value_text(v)}" for k, v in spec.defaults.items())
        if spec.module_name in first_of:
            origin = spec.params_from or first_of[spec.module_name]
            via = "starts from the params of" if spec.params_from else "has the params of"
            lines += ["", f"**{name}** ({spec.module_name}) {via} {origin}"
                      + (f"; pipeline.yaml sets {own}." if own else ".")]
            continue
        first_of[spec.module_name] = name
        hints = typing.get_type_hints(spec.params_cls)
        lines += ["", f"### {name} ({spec.module_name})", "", "| param | type | default | key | help |",
                  "|---|---|---|---|---|"]
        for f in dataclasses.fields(spec.params_cls):
            default = spec.defaults.get(f.name, f.default)
            help_text = " ".join(f.metadata.get("help", "").split()).replace("|", "\\|")
            lines.append(f"| `{f.name}` | {_type_text(hints[f.name], f.metadata.get('minimum'))} | "
                         f"{_value_text(default)} | {_key_text(f)} | {help_text} |")
    return "\n".join(lines + ["", PARAMS_END]) + "\n"


def with_params_section(text: str, section: str) -> str:
    """``text`` (docs/stages.md) with the part from :data:`PARAMS_BEGIN` to :data:`PARAMS_END`
    replaced by ``section``, or ``section`` appended after a blank line when it has none."""
    start, end = text.find(PARAMS_BEGIN), text.find(PARAMS_END)
    if start < 0 or end < start:
        return text.rstrip("\n") + "\n\n" + section
    return text[:start] + section + text[end + len(PARAMS_END):].lstrip("\n")


def params_section(text: str) -> str | None:
    """The generated part of ``text``, markers included (None if it has none)."""
    start, end = text.find(PARAMS_BEGIN), text.find(PARAMS_END)
    return None if start < 0 or end < start else text[start:end + len(PARAMS_END)] + "\n"
