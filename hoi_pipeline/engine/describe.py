"""Text description of an artifact's arrays: path, shape, dtype, units/frame, stats."""

from __future__ import annotations

from pathlib import Path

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


def describe_zarr(path: Path, sample: int | None = None) -> list[str]:
    """One line per array of the zarr group at ``path`` (recursively)."""
    import zarr

    root = zarr.open_group(str(path), mode="r")
    lines = []

    def walk(group, prefix: str) -> None:
        for name, member in sorted(group.members(), key=lambda kv: kv[0]):
            full = f"{prefix}{name}"
            if isinstance(member, zarr.Group):
                walk(member, full + "/")
                continue
            attrs = dict(member.attrs)
            meta = ", ".join(f"{k}={attrs[k]}" for k in ("units", "frame") if k in attrs)
            lines.append(f"{full:<32} {str(tuple(member.shape)):<20} {str(member.dtype):<8} "
                         f"{meta + '  ' if meta else ''}{_stats(member, sample)}")

    walk(root, "")
    return lines
