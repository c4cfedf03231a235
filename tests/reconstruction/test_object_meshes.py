"""Decoded grids -> object meshes (reconstruction/object_meshes.py)."""

import numpy as np

from hoi_pipeline.reconstruction.object_meshes import mesh_one


def test_mesh_clip_to_box_turns_a_grid_full_of_matter_into_its_box_and_can_be_switched_off():
    full = {"sdf": np.full((16, 16, 16), -0.1, np.float32), "centre": np.array([0.0, 0.0, 2.0]),
            "dims": np.array([0.6, 0.2, 0.4]), "R": np.eye(3), "label": "frame 0 sample 0"}
    r = mesh_one(full, 1.1, 0.0, clip_to_box=False)
    assert not r["ok"] and "no surface" in r["error"]  # all inside: nothing to mesh
    r = mesh_one(full, 1.1, 0.0, clip_to_box=True, tau=0.1)
    voxel = 0.6 * 1.1 / 16
    assert r["ok"]
    np.testing.assert_allclose(r["vertices"].max(0), full["centre"] + full["dims"] / 2, atol=voxel / 2 + 1e-5)
    np.testing.assert_allclose(r["vertices"].min(0), full["centre"] - full["dims"] / 2, atol=voxel / 2 + 1e-5)
