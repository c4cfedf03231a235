"""The dataset stage on the tiny profile: schema, geometry consistency, splits, determinism."""

import re

import numpy as np
import pytest

from hoi_pipeline.data import synthetic
from hoi_pipeline.data.categories import CATEGORY_NAMES
from hoi_pipeline.data.schema import FRAME_FIELDS, SPLIT_IDS, SPLITS
from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.geometry.boxes import points_in_box

pytestmark = pytest.mark.slow  # end to end: stages through the real Runner (make test-fast leaves it out)


@pytest.fixture(scope="module")
def dataset(tiny):
    tiny.run("dataset")
    return tiny.artifact("dataset")


def _shape(g, i):
    v0, v1 = g["shapes/vertex_offsets"][i:i + 2]
    f0, f1 = g["shapes/face_offsets"][i:i + 2]
    return np.asarray(g["shapes/vertices"][v0:v1], np.float64), np.asarray(g["shapes/faces"][f0:f1])


def test_every_split_has_the_full_schema(dataset):
    manifest, g = dataset
    for split in SPLITS:
        n = g[split]["image"].shape[0]
        for f in FRAME_FIELDS:
            assert g[split][f.name].shape[0] == n, (split, f.name)
            assert g[split][f.name].attrs["units"] == f.units
        assert manifest["summary"]["splits"][split]["frames"] == n
    assert g["body/faces"].shape == (27420, 3)


def test_train_and_test_shapes_are_disjoint(dataset):
    _, g = dataset
    ids = np.asarray(g["shapes/shape_id"][:])
    split = np.asarray(g["shapes/split"][:])
    train, test = set(ids[split == SPLIT_IDS["train"]]), set(ids[split == SPLIT_IDS["test"]])
    assert train and test and not train & test
    used_test = set(np.asarray(g["test/shape_index"][:]).tolist())
    assert all(split[i] == SPLIT_IDS["test"] for i in used_test)
    # different seeds: no test shape is a copy of a train shape
    train_sizes = {tuple(np.round(np.ptp(_shape(g, i)[0], axis=0), 5)) for i in np.flatnonzero(split == 0)}
    assert not any(tuple(np.round(np.ptp(_shape(g, i)[0], axis=0), 5)) in train_sizes for i in used_test)


@pytest.mark.parametrize("split", SPLITS)
def test_boxes_contain_their_object_and_body(dataset, split):
    _, g = dataset[0], dataset[1][split]
    for i in range(g["image"].shape[0]):
        verts, _ = _shape(dataset[1], int(g["shape_index"][i]))
        cam = verts @ np.asarray(g["object_R"][i], np.float64).T + np.asarray(g["object_t"][i], np.float64)
        box = [np.asarray(g[f"object_box_{k}"][i], np.float64) for k in ("center", "dims", "R")]
        assert points_in_box(cam, *box, tolerance=1e-4).all()
        hbox = [np.asarray(g[f"human_box_{k}"][i], np.float64) for k in ("center", "dims", "R")]
        assert points_in_box(np.asarray(g["human_vertices"][i], np.float64), *hbox, tolerance=1e-4).all()


@pytest.mark.parametrize("split", SPLITS)
def test_visibility_and_depth_agree_with_masks(dataset, split):
    g = dataset[1][split]
    for i in range(g["image"].shape[0]):
        visible, full = np.asarray(g["object_mask"][i]), np.asarray(g["object_mask_full"][i])
        vis = float(g["visibility"][i])
        assert 0.0 <= vis <= 1.0
        assert vis == pytest.approx(visible.sum() / max(full.sum(), 1), abs=1e-6)
        assert not (visible & ~full).any()
        depth = np.asarray(g["depth"][i])
        assert (depth[visible | np.asarray(g["human_mask"][i])] > 0).all()


def test_contact_and_penetration_in_every_frame(dataset):
    """The person touches the object (some body vertex within 3 cm of its surface) and no body
    vertex is deeper than 2 cm inside it, measured on the stored arrays."""
    from hoi_pipeline.geometry.sdf import signed_distance

    _, g = dataset
    for split in SPLITS:
        s = g[split]
        for i in range(s["image"].shape[0]):
            verts, faces = _shape(g, int(s["shape_index"][i]))
            R, t = np.asarray(s["object_R"][i], np.float64), np.asarray(s["object_t"][i], np.float64)
            body_in_object = (np.asarray(s["human_vertices"][i], np.float64) - t) @ R  # canonical frame
            d = signed_distance(body_in_object, verts, faces)
            assert np.abs(d).min() <= 0.03, (split, i)
            assert d.min() >= -0.02 - 1e-3, (split, i, d.min())


def test_keypoints_project_with_K(dataset):
    g = dataset[1]["test"]
    for i in range(g["image"].shape[0]):
        k3 = np.asarray(g["human_keypoints3d"][i], np.float64)
        uv = k3 @ np.asarray(g["K"][i], np.float64).T
        np.testing.assert_allclose(uv[:, :2] / uv[:, 2:], g["human_keypoints2d"][i], atol=1e-3)


@pytest.mark.parametrize("split", ["bogus", "shapes"])  # shapes: a group of the artifact, not a split
def test_inspect_of_an_unknown_split_names_the_valid_ones(tiny, dataset, tmp_path, split):
    from stages import dataset as stage

    runner = tiny.runner()
    _, folder = runner.artifact("dataset")
    with pytest.raises(ConfigError, match=f"^--split {split}: not a split of the dataset; valid: train, val, test$"):
        stage.inspect_png(folder, 0, tmp_path / "x.png", runner.params["dataset"], split)


def test_every_category_appears_in_each_split_of_the_small_profile():
    from hoi_pipeline.engine.config import load_pipeline
    from tests.conftest import REPO

    small = load_pipeline(REPO / "pipeline.yaml").profiles["small"]["dataset"]
    per_cat = small["shapes_per_category"]
    shapes = [{"split": SPLIT_IDS[s.split], "category": CATEGORY_NAMES.index(s.category),
               "vertices": None, "faces": None, "contacts": {}} for s in synthetic.plan_shapes(0, per_cat)]
    for split in SPLITS:
        frames = synthetic.plan_frames(0, split, small[f"n_{split}"], shapes, (320, 240), 1)
        assert {f.category for f in frames} == set(CATEGORY_NAMES), split


def test_same_seed_same_bytes(tiny, tmp_path_factory):
    from tests.conftest import Project

    sets = ["dataset.n_train=3", "dataset.n_val=1", "dataset.n_test=2"]
    hashes = []
    for name in ("a", "b"):
        p = Project(tmp_path_factory.mktemp(f"same-seed-{name}"))
        p.run("dataset", sets=sets)
        hashes.append(p.artifact("dataset", sets=sets)[0]["content_hash"])
    assert hashes[0] == hashes[1]
    other = Project(tmp_path_factory.mktemp("other-seed"))
    other.run("dataset", sets=sets + ["dataset.seed=1"])
    assert other.artifact("dataset", sets=sets + ["dataset.seed=1"])[0]["content_hash"] != hashes[0]


def test_rig_cameras_change_the_cameras_not_the_scenes(dataset, tmp_path_factory):
    from hoi_pipeline.engine.errors import ConfigError
    from tests.conftest import Project

    _, orbit = dataset
    n = orbit["test"]["image"].shape[0]
    sets = ["dataset.cameras=rig", "dataset.rig_height=1.3"]
    p = Project(tmp_path_factory.mktemp("rig"))
    p.run("dataset", sets=sets)
    manifest, rig = p.artifact("dataset", sets=sets)
    assert manifest["summary"]["cameras"] == "rig"
    assert rig["test"]["image"].shape[0] == n
    for i in range(n):
        R, t = np.asarray(rig["test"]["R_cw"][i]), np.asarray(rig["test"]["t_cw"][i])
        assert (-R.T @ t)[2] == pytest.approx(1.3)
        # The same person in the same pose with the same object: only the camera moved.
        np.testing.assert_array_equal(rig["test"]["human_phenotypes"][i], orbit["test"]["human_phenotypes"][i])
        np.testing.assert_array_equal(rig["test"]["shape_index"][i], orbit["test"]["shape_index"][i])
        to_world = lambda g: (np.asarray(g["test"]["human_joints"][i]) - np.asarray(g["test"]["t_cw"][i])) @ np.asarray(g["test"]["R_cw"][i])
        np.testing.assert_allclose(to_world(rig), to_world(orbit), atol=1e-5)
    with pytest.raises(ConfigError, match="rig_height: read with cameras=rig only"):
        p.run("dataset", sets=["dataset.rig_height=1.3"])
    with pytest.raises(ConfigError, match="is not one of orbit, rig, world"):
        p.run("dataset", sets=["dataset.cameras=fixed"])


def test_corrupt_extra_shape_is_skipped_with_a_warning(tmp_path_factory):
    import trimesh

    from tests.conftest import Project

    corpus = tmp_path_factory.mktemp("corpus")
    trimesh.creation.box((0.3, 0.2, 0.1)).export(corpus / "good.ply")
    (corpus / "broken.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 9\nend_header\n1 2\n")
    sets = ["dataset.n_train=0", "dataset.n_val=0", "dataset.n_test=0", f"dataset.extra_shapes={corpus}"]
    p = Project(tmp_path_factory.mktemp("extra"))
    p.run("dataset", sets=sets)
    assert any("skipping corpus file" in line and "broken.ply" in line for line in p.logs)
    manifest, g = p.artifact("dataset", sets=sets)
    extra = manifest["summary"]["extra_shapes"]
    assert extra["read"] == 1 and len(extra["skipped"]) == 1 and "broken.ply" in extra["skipped"][0]
    ids = list(np.asarray(g["shapes/shape_id"][:]))
    assert "extra/good.ply" in ids and not any("broken" in i for i in ids)
    assert int(np.asarray(g["shapes/split"][:])[ids.index("extra/good.ply")]) == 3
    (corpus / "good.ply").unlink()  # nothing usable left: an error, not zero extra shapes
    with pytest.raises(MissingInputError, match=r"dataset.extra_shapes: .* holds no usable mesh \(1 file\(s\) skipped"):
        p.run("dataset", sets=sets)


def test_extra_shapes_units_and_up_axis_are_the_users_to_set_and_odd_sizes_are_reported(tmp_path_factory):
    import trimesh

    from tests.conftest import Project

    corpus = tmp_path_factory.mktemp("corpus-units")
    trimesh.creation.box((450.0, 300.0, 900.0)).export(corpus / "chair_mm.ply")  # millimetres, Z up
    for name, data in trimesh.creation.box((0.4, 0.9, 0.3)).export(file_type="gltf").items():  # glTF: Y up
        (corpus / name).write_bytes(data)
    base = ["dataset.n_train=0", "dataset.n_val=0", "dataset.n_test=0", f"dataset.extra_shapes={corpus}"]
    p = Project(tmp_path_factory.mktemp("extra-units"))
    p.run("dataset", sets=base)
    manifest, _ = p.artifact("dataset", sets=base)
    odd = manifest["summary"]["extra_shapes"]["implausible_size"]
    assert len(odd) == 1 and odd[0].startswith("extra/chair_mm.ply: largest side 900 m")
    assert any("extra_shapes_largest_side" in line for line in p.logs)
    sets = base + ["dataset.extra_shapes_largest_side=0.9", "dataset.extra_shapes_up=y"]
    p.run("dataset", sets=sets)
    manifest, g = p.artifact("dataset", sets=sets)
    assert manifest["summary"]["extra_shapes"]["implausible_size"] == []
    ids = [str(i) for i in g["shapes/shape_id"][:]]
    voff = np.asarray(g["shapes/vertex_offsets"][:])
    extents = {}
    for i, shape_id in enumerate(ids):
        v = np.asarray(g["shapes/vertices"][voff[i]:voff[i + 1]], np.float64)
        extents[shape_id] = v.max(0) - v.min(0)
    np.testing.assert_allclose(extents["extra/model.gltf"], [0.4, 0.3, 0.9], atol=1e-5)  # Y up turned to Z up
    np.testing.assert_allclose(extents["extra/chair_mm.ply"].max(), 0.9, atol=1e-5)  # scaled to 0.9 m


def test_extra_shapes_that_cannot_be_read_fail_first_and_say_why(tmp_path_factory, monkeypatch):
    import stages.dataset
    from hoi_pipeline.engine.errors import ConfigError
    from tests.conftest import Project

    def no_synthetic_shapes_first(self, ctx):
        raise AssertionError("the synthetic shapes were built before the extra corpus was read")

    monkeypatch.setattr(stages.dataset._SyntheticSource, "shapes", no_synthetic_shapes_first)

    folder = tmp_path_factory.mktemp("corpus-notes")
    (folder / "notes.txt").write_text("not a mesh")
    p = Project(tmp_path_factory.mktemp("extra-bad"))
    sets = ["dataset.n_train=0", "dataset.n_val=0", "dataset.n_test=0"]
    with pytest.raises(ConfigError, match="dataset.extra_shapes: .*notes.txt is not a folder"):
        p.run("dataset", sets=sets + [f"dataset.extra_shapes={folder / 'notes.txt'}"])
    assert not any(": running" in line for line in p.logs)  # refused before the stage ran
    with pytest.raises(MissingInputError, match=r"holds no usable mesh; mesh files are read with the suffixes "
                                                r".*\.gltf \(found others: \.txt\)"):
        p.run("dataset", sets=sets + [f"dataset.extra_shapes={folder}"])


def test_behave_fixture_through_the_stage(tmp_path_factory):
    from tests.conftest import Project
    from tests.data.test_behave import SEQ_TEST, SEQ_TRAIN, write_fixture

    root = tmp_path_factory.mktemp("behave-root")
    write_fixture(root)
    sets = ["dataset.source=behave", f"dataset.root={root}", "dataset.image_width=64", "dataset.image_height=48",
            "dataset.n_train=-1", "dataset.n_val=-1", "dataset.n_test=-1", "dataset.registration_steps=10"]
    p = Project(tmp_path_factory.mktemp("behave-cache"))
    p.run("dataset", sets=sets)
    manifest, g = p.artifact("dataset", sets=sets)
    assert g["train/image"].shape == (2, 48, 64, 3) and g["test/image"].shape == (1, 48, 64, 3)
    assert "human_root_R" not in g["test"]  # Anny parameters are absent for BEHAVE
    # the bodies (SMPL-free fits of 54,848 vertices) are stored registered to Anny, as synthetic ones are
    assert g["train/human_vertices"].shape == (2, 13718, 3) and g["test/human_joints"].shape == (1, 21, 3)
    assert int(np.asarray(g["body/faces"]).max()) == 13717 and g["val/human_joints"].shape == (0, 21, 3)
    residual = np.asarray(g["train/human_registration_residual_cm"][:])
    registration = manifest["summary"]["registration"]
    assert registration["frames"] == 3 and registration["steps"] == 10
    assert registration["splits"]["train"]["residual_cm_mean"] == pytest.approx(residual.mean(), abs=1e-3)
    assert registration["splits"]["train"]["warm_started"] == 1 and registration["residual_cm_max"] > 0
    assert registration["seconds_per_frame"] > 0
    ids = list(np.asarray(g["shapes/shape_id"][:]))
    assert ids == ["behave/boxlarge", "behave/chairwood"]
    assert int(g["test/shape_index"][0]) == ids.index("behave/" + SEQ_TEST.split("_")[2])
    assert int(g["train/category"][0]) == CATEGORY_NAMES.index(SEQ_TRAIN.split("_")[2])
    assert g["train/human_keypoints2d"].shape == (2, 23, 2)
    assert np.isnan(np.asarray(g["train/human_keypoints2d"][:])).all()  # no OpenPose files there
    assert manifest["summary"]["splits"]["test"]["frames"] == 1


def test_behave_frames_missing_files_are_refused_before_any_frame_is_read(tmp_path_factory, monkeypatch):
    from hoi_pipeline.data import behave
    from stages.dataset import Params, _BehaveSource
    from tests.conftest import Project
    from tests.data.test_behave import SEQ_TEST, SEQ_TRAIN, write_fixture

    def no_frame_read(item):
        raise AssertionError(f"frame {item[1]} read before the missing files were reported")

    monkeypatch.setattr(behave, "read_frame_for_store", no_frame_read)
    root = tmp_path_factory.mktemp("behave-root-missing")
    write_fixture(root)
    colour = root / "sequences" / SEQ_TRAIN / "t0004.000" / "k1.color.jpg"  # the last train frame's
    colour.unlink()
    body = root / "sequences" / SEQ_TEST / "t0010.000" / "person" / "fit02" / "person_fit.ply"
    body.write_bytes(b"")
    sets = ["dataset.source=behave", f"dataset.root={root}", "dataset.image_width=64", "dataset.image_height=48",
            "dataset.n_train=-1", "dataset.n_val=-1", "dataset.n_test=-1"]
    with pytest.raises(MissingInputError, match=re.escape(f"dataset.root: 2 file(s) that the selected BEHAVE frames "
                                                          f"need are missing or empty: {colour}, {body} (")):
        Project(tmp_path_factory.mktemp("behave-cache-missing")).run("dataset", sets=sets)
    # frames left out need none of their files
    _BehaveSource(root, (64, 48), {"train": 1, "val": 0, "test": 0}, Params(source="behave", root=str(root)))


def test_unhashed_chunk_size_changes_no_byte(tmp_path_factory):
    from tests.conftest import Project

    sets = ["dataset.n_train=0", "dataset.n_val=0", "dataset.n_test=3"]
    hashes = set()
    for chunk in (1, 2):
        p = Project(tmp_path_factory.mktemp(f"chunk{chunk}"))
        p.run("dataset", sets=sets + [f"dataset.chunk_size={chunk}"])
        hashes.add(p.artifact("dataset", sets=sets)[0]["content_hash"])
    assert len(hashes) == 1


def test_a_shape_no_pose_fits_falls_back_to_another_of_its_category(monkeypatch):
    from hoi_pipeline.data import scene

    stools = [synthetic.build_shape(s) for s in synthetic.plan_shapes(0, 2) if s.category == "stool" and s.split == "train"]
    candidates = tuple(synthetic.FrameShape(10 + i, s["vertices"], s["faces"], s["contacts"]) for i, s in enumerate(stools))
    spec = synthetic.FrameSpec("train", 0, 123, "stool", candidates, (64, 48), max_tries=3)
    real = scene.compose

    def picky(mesh, *args, **kw):  # the drawn shape fits no pose
        if np.array_equal(np.asarray(mesh.vertices, np.float32), candidates[0].vertices):
            raise scene.CompositionRejected("sit", "thighs", "penetration", "test")
        return real(mesh, *args, **kw)

    monkeypatch.setattr(scene, "compose", picky)
    frame = synthetic.generate_frame(spec)
    assert int(frame["shape_index"]) == 11
    assert int(frame["attempts"]) >= 3 + 1
    monkeypatch.setattr(scene, "compose", lambda *a, **k: (_ for _ in ()).throw(
        scene.CompositionRejected("sit", "thighs", "penetration", "test")))
    with pytest.raises(synthetic.FrameFailed, match=r"stool, shapes \[10, 11\]\): no acceptable composition"):
        synthetic.generate_frame(spec)
