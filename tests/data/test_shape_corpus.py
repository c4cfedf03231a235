import warnings

import numpy as np
import pytest
import trimesh

from hoi_pipeline.data.shape_corpus import (
    SHAPENET_LARGEST_SIDE,
    SkippedShapeWarning,
    iter_mesh_folder,
    iter_shapenet,
    normalise,
)


def _box(extents, centre=(0.0, 0.0, 0.0)):
    return trimesh.creation.box(extents=extents).apply_translation(centre)


def _chair_like_y_up():
    """A ShapeNet-style model: tall along +Y (up), with a bump on its front (-Z)."""
    body = _box([0.4, 0.8, 0.4], [0.0, 0.4, 0.0])
    front_bump = _box([0.1, 0.1, 0.1], [0.0, 0.4, -0.25])
    return trimesh.util.concatenate([body, front_bump])


@pytest.fixture
def mesh_folder(tmp_path):
    root = tmp_path / "corpus"
    (root / "chairs" / "deep").mkdir(parents=True)
    (root / "tables").mkdir()
    (root / "broken").mkdir()
    _box([1.0, 2.0, 3.0], [5.0, 5.0, 5.0]).export(root / "chairs" / "a.obj")
    trimesh.creation.icosphere(radius=0.5).export(root / "chairs" / "deep" / "b.PLY")
    _box([0.3, 0.3, 0.3]).export(root / "tables" / "c.stl")
    _box([0.2, 0.2, 0.2]).export(root / "d.off")
    two_parts = trimesh.Scene([_box([1.0, 1.0, 1.0]), _box([1.0, 1.0, 1.0], [3.0, 0.0, 0.0])])
    two_parts.export(root / "tables" / "scene.glb")
    truncated_ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 9\nproperty float x\nend_header\n\x00"
    (root / "broken" / "bad.ply").write_bytes(truncated_ply)
    (root / "empty.obj").write_text("")
    (root / "notes.txt").write_text("not a mesh")
    return root


def test_mesh_folder_reads_every_mesh_and_skips_broken_ones_with_a_warning(mesh_folder):
    with pytest.warns(SkippedShapeWarning) as record:
        shapes = list(iter_mesh_folder(mesh_folder))
    messages = [str(w.message) for w in record]
    assert len(messages) == 2
    assert any("bad.ply" in m for m in messages) and any("empty.obj" in m for m in messages)
    ids = ["chairs/a.obj", "chairs/deep/b.PLY", "d.off", "tables/c.stl", "tables/scene.glb"]
    assert [s.shape_id for s in shapes] == ids
    assert [s.label for s in shapes] == ["chairs", "chairs", "corpus", "tables", "tables"]
    for shape in shapes:
        np.testing.assert_allclose(shape.mesh.bounds.mean(axis=0), 0.0, atol=1e-9)


def test_mesh_folder_keeps_units_by_default_and_rescales_on_request(mesh_folder):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SkippedShapeWarning)
        kept = {s.shape_id: s.mesh for s in iter_mesh_folder(mesh_folder)}
        scaled = {s.shape_id: s.mesh for s in iter_mesh_folder(mesh_folder, largest_side=0.5)}
    np.testing.assert_allclose(kept["chairs/a.obj"].extents, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(scaled["chairs/a.obj"].extents, [1.0 / 6, 2.0 / 6, 0.5])
    # The scene's two boxes are concatenated with their transforms: 4 m along X.
    np.testing.assert_allclose(kept["tables/scene.glb"].extents, [4.0, 1.0, 1.0])
    assert len(kept["tables/scene.glb"].faces) == 24


def test_shape_ids_are_stable_across_reads(mesh_folder):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SkippedShapeWarning)
        first = [s.shape_id for s in iter_mesh_folder(mesh_folder)]
        second = [s.shape_id for s in iter_mesh_folder(mesh_folder)]
    assert first == second


def test_y_up_front_minus_z_becomes_z_up_front_minus_y():
    mesh = normalise(_chair_like_y_up(), up="y")
    np.testing.assert_allclose(mesh.extents, [0.4, 0.5, 0.8], atol=1e-9)  # tall along Z now
    bump_side = mesh.vertices[:, 1].min()
    assert bump_side == pytest.approx(-0.25)  # the front bump is on -Y
    assert mesh.volume > 0  # a rotation: a mirror would turn the solid inside out


@pytest.fixture
def shapenet_root(tmp_path):
    root = tmp_path / "ShapeNetCore.v2"
    good = root / "03001627" / "1a2b3c" / "models"
    good.mkdir(parents=True)
    _chair_like_y_up().export(good / "model_normalized.obj")
    broken = root / "03001627" / "4d5e6f" / "models"
    broken.mkdir(parents=True)
    (broken / "model_normalized.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    (root / "03001627" / "no_model_file").mkdir()
    unknown = root / "99999999" / "m1" / "models"
    unknown.mkdir(parents=True)
    _box([0.5, 0.5, 0.25]).export(unknown / "model_normalized.obj")
    return root


def test_a_mesh_with_one_non_finite_vertex_is_refused_not_read_with_holes(tmp_path):
    from hoi_pipeline.data.shape_corpus import UnusableMeshError, load_mesh

    box = _box([0.5, 0.4, 0.3])
    lines = [f"v {x} {y} {z}" for x, y, z in box.vertices] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in box.faces]
    lines[0] = "v nan nan nan"  # trimesh's processing would drop it and its faces: a box with holes
    path = tmp_path / "chair" / "corrupt.obj"
    path.parent.mkdir()
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(UnusableMeshError, match=r"corrupt.obj: non-finite vertex coordinates"):
        load_mesh(path)
    good = tmp_path / "chair" / "good.obj"
    box.export(good)
    mesh = load_mesh(good)
    assert len(mesh.vertices) == 8 and len(mesh.faces) == 12 and mesh.is_watertight  # processed as before


def test_coordinates_beyond_float32_are_refused_unless_scaled_into_its_range(tmp_path):
    box = _box([0.5, 0.4, 0.3])
    lines = [f"v {x} {y} {z}" for x, y, z in box.vertices] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in box.faces]
    lines[0] = "v 1e40 0 0"  # finite in float64, +inf in float32
    root = tmp_path / "corpus"
    root.mkdir()
    (root / "huge.obj").write_text("\n".join(lines) + "\n")
    box.export(root / "good.obj")
    with pytest.warns(SkippedShapeWarning, match=r"huge.obj: non-finite vertex coordinates as float32") as record:
        shapes = list(iter_mesh_folder(root))
    assert len([w for w in record if w.category is SkippedShapeWarning]) == 1  # trimesh's vertex merging warns too
    assert [s.shape_id for s in shapes] == ["good.obj"]
    scaled = {s.shape_id: s.mesh for s in iter_mesh_folder(root, largest_side=0.5)}  # stored within 0.5 m: fits
    assert scaled["huge.obj"].extents.max() == pytest.approx(0.5)


def test_shapenet_layout_is_read_rotated_and_scaled_to_a_real_size(shapenet_root):
    with pytest.warns(SkippedShapeWarning) as record:
        shapes = list(iter_shapenet(shapenet_root))
    messages = [str(w.message) for w in record]
    assert len(messages) == 2
    assert any("4d5e6f" in m and "model_normalized.obj" in m for m in messages)
    assert any("no_model_file" in m and "missing" in m for m in messages)
    assert [(s.shape_id, s.label) for s in shapes] == [("03001627/1a2b3c", "chair"), ("99999999/m1", "99999999")]
    chair = shapes[0].mesh
    assert chair.extents.argmax() == 2  # Y-up became Z-up
    assert chair.extents.max() == pytest.approx(SHAPENET_LARGEST_SIDE["chair"])
    assert chair.vertices[:, 1].min() == pytest.approx(-0.25 / 0.8 * SHAPENET_LARGEST_SIDE["chair"])
    np.testing.assert_allclose(chair.bounds.mean(axis=0), 0.0, atol=1e-9)
    assert shapes[1].mesh.extents.max() == pytest.approx(1.0)  # unlisted synset: fallback size


def test_shapenet_one_size_for_all_and_synset_filter(shapenet_root):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SkippedShapeWarning)
        shapes = list(iter_shapenet(shapenet_root, synsets=["99999999"], largest_side=2.0))
    assert [s.shape_id for s in shapes] == ["99999999/m1"]
    assert shapes[0].mesh.extents.max() == pytest.approx(2.0)
    with pytest.raises(FileNotFoundError, match="01234567"):
        list(iter_shapenet(shapenet_root, synsets=["01234567"]))


def test_shapenet_layout_tells_v2_from_v1_from_a_plain_folder(tmp_path):
    from hoi_pipeline.data.shape_corpus import shapenet_layout

    v1, v2, plain = tmp_path / "v1", tmp_path / "v2", tmp_path / "plain"
    (v1 / "03001627" / "abc").mkdir(parents=True)
    (v1 / "03001627" / "abc" / "model.obj").write_text("v 0 0 0\n")
    (v2 / "03001627" / "abc" / "models").mkdir(parents=True)
    (v2 / "03001627" / "abc" / "models" / "model_normalized.obj").write_text("v 0 0 0\n")
    (plain / "chair").mkdir(parents=True)
    (plain / "chair" / "a.obj").write_text("v 0 0 0\n")
    assert [shapenet_layout(r) for r in (v1, v2, plain)] == ["v1", "v2", None]
