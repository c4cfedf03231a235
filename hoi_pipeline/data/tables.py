"""Rows of the stores' tables: ragged meshes and the shapes table.

A ragged mesh table (docs/CONVENTIONS.md) holds many meshes as ``<prefix>/vertices`` (V, 3) and
``<prefix>/faces`` (F, 3), the rows concatenated, with ``<prefix>/vertex_offsets`` and
``<prefix>/face_offsets`` (rows + 1,) int64: row r is vertices[vo[r]:vo[r + 1]] and
faces[fo[r]:fo[r + 1]], its faces indexing its own vertices. The readers take any mapping of
names to arrays (a zarr group, a dict of numpy arrays).
"""

from __future__ import annotations

import numpy as np

from hoi_pipeline.engine.errors import PipelineError


def ragged_mesh_arrays(meshes: list[dict]) -> dict[str, np.ndarray]:
    """The four arrays of a ragged mesh table holding ``meshes`` in order.

    Args:
        meshes: [{"vertices": (V, 3) float32, "faces": (F, 3) int32}]; a row may be empty.

    Returns:
        {"vertices": (sum V, 3) float32, "faces": (sum F, 3) int32, "vertex_offsets",
        "face_offsets": (len(meshes) + 1,) int64}.
    """
    nv = np.array([len(m["vertices"]) for m in meshes], np.int64)
    nf = np.array([len(m["faces"]) for m in meshes], np.int64)
    return {"vertices": np.concatenate([m["vertices"] for m in meshes]) if meshes else np.zeros((0, 3), np.float32),
            "faces": np.concatenate([m["faces"] for m in meshes]) if meshes else np.zeros((0, 3), np.int32),
            "vertex_offsets": np.concatenate([[0], np.cumsum(nv)]).astype(np.int64),
            "face_offsets": np.concatenate([[0], np.cumsum(nf)]).astype(np.int64)}


def mesh_rows(g, prefix: str, rows: range) -> list[tuple[np.ndarray, np.ndarray]]:
    """[(vertices (V, 3) float64, faces (F, 3) int64)] of the contiguous ``rows`` of the ragged
    mesh table ``prefix`` of ``g``, read with one slice per array (a zarr read per row costs
    milliseconds)."""
    a, b = rows.start, rows.stop
    voff = np.asarray(g[f"{prefix}/vertex_offsets"][a:b + 1], np.int64)
    foff = np.asarray(g[f"{prefix}/face_offsets"][a:b + 1], np.int64)
    vertices = np.asarray(g[f"{prefix}/vertices"][voff[0]:voff[-1]], np.float64)
    faces = np.asarray(g[f"{prefix}/faces"][foff[0]:foff[-1]], np.int64)
    return [(vertices[voff[k] - voff[0]:voff[k + 1] - voff[0]], faces[foff[k] - foff[0]:foff[k + 1] - foff[0]])
            for k in range(b - a)]


def mesh_row(g, prefix: str, row: int) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int64) of row ``row`` of a ragged mesh table."""
    return mesh_rows(g, prefix, range(row, row + 1))[0]


def shape_row(splits, sample: int, split: str | None, stage: str) -> int:
    """The row of the shapes table that ``--sample`` names: the row itself, or with ``split``
    the sample-th shape of that split (train, val, test, or extra: an extra corpus's shapes).

    Args:
        splits: the table's (S,) split ids (data.schema.SHAPE_SPLITS).
        stage: the stage asking, for the messages.

    Raises:
        PipelineError: naming what exists, for a row or a split that does not.
    """
    from hoi_pipeline.data.schema import SHAPE_SPLITS

    splits = np.asarray(splits)
    if split is None:
        if not 0 <= sample < len(splits):
            raise PipelineError(f"{stage}: no sample {sample} ({len(splits)} shapes)")
        return sample
    if split not in SHAPE_SPLITS:
        raise PipelineError(f"{stage}: unknown split '{split}'; valid: {', '.join(SHAPE_SPLITS)}")
    rows = np.flatnonzero(splits == SHAPE_SPLITS[split])
    if not 0 <= sample < len(rows):
        raise PipelineError(f"{stage}: no sample {sample} in split {split} ({len(rows)} shapes)")
    return int(rows[sample])
