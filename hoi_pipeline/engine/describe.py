"""Text description of an artifact's arrays: path, shape, dtype, units/frame, stats."""

from __future__ import annotations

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
