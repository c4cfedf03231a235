"""Rows of the stores' tables (data/tables.py): ragged meshes and the shapes table."""

import numpy as np
import pytest

from hoi_pipeline.data.tables import mesh_row, mesh_rows, ragged_mesh_arrays, shape_row
from hoi_pipeline.engine.errors import PipelineError


def test_mesh_rows_reads_a_range_of_a_ragged_table_row_by_row_equal():
    import zarr


    rng = np.random.default_rng(0)
    sizes = [(4, 2), (0, 0), (7, 5), (3, 1), (5, 3)]  # (vertices, faces) per row; row 1 has no surface
    meshes = [(rng.normal(size=(nv, 3)), rng.integers(0, max(nv, 1), (nf, 3))) for nv, nf in sizes]
    g = zarr.open_group(zarr.storage.MemoryStore(), mode="w")
    g["m/vertex_offsets"] = np.cumsum([0] + [nv for nv, _ in sizes]).astype(np.int64)
    g["m/face_offsets"] = np.cumsum([0] + [nf for _, nf in sizes]).astype(np.int64)
    g["m/vertices"] = np.concatenate([v for v, _ in meshes]).astype(np.float32)
    g["m/faces"] = np.concatenate([f for _, f in meshes]).astype(np.int32)
    got = mesh_rows(g, "m", range(1, 4))
    assert len(got) == 3
    for (v, f), (v_ref, f_ref) in zip(got, meshes[1:4]):
        np.testing.assert_array_equal(v, v_ref.astype(np.float32).astype(np.float64))
        np.testing.assert_array_equal(f, f_ref)
        assert v.dtype == np.float64 and f.dtype == np.int64
    np.testing.assert_array_equal(mesh_row(g, "m", 4)[0], meshes[4][0].astype(np.float32))


def test_ragged_mesh_arrays_read_back_row_by_row():
    rng = np.random.default_rng(1)
    meshes = [{"vertices": rng.normal(size=(nv, 3)).astype(np.float32), "faces": rng.integers(0, 4, (nf, 3)).astype(np.int32)}
              for nv, nf in ((4, 2), (0, 0), (6, 3))]
    table = {f"t/{k}": v for k, v in ragged_mesh_arrays(meshes).items()}
    assert table["t/vertex_offsets"].tolist() == [0, 4, 4, 10] and table["t/face_offsets"].tolist() == [0, 2, 2, 5]
    for m, (v, f) in zip(meshes, mesh_rows(table, "t", range(3))):
        np.testing.assert_array_equal(v, m["vertices"])
        np.testing.assert_array_equal(f, m["faces"])
    empty = ragged_mesh_arrays([])
    assert empty["vertices"].shape == (0, 3) and empty["vertex_offsets"].tolist() == [0]


def test_shape_row_names_a_row_or_the_sample_of_a_split():
    splits = np.array([0, 0, 1, 2, 2, 3])  # train, train, val, test, test, extra
    assert shape_row(splits, 4, None, "sdf") == 4
    assert shape_row(splits, 1, "test", "sdf") == 4 and shape_row(splits, 0, "extra", "sdf") == 5
    with pytest.raises(PipelineError, match=r"sdf: no sample 6 \(6 shapes\)"):
        shape_row(splits, 6, None, "sdf")
    with pytest.raises(PipelineError, match=r"encode: no sample 1 in split val \(1 shapes\)"):
        shape_row(splits, 1, "val", "encode")
    with pytest.raises(PipelineError, match="unknown split 'bogus'"):
        shape_row(splits, 0, "bogus", "sdf")
