"""train_detector and detect through the real Runner on the real pipeline.yaml tiny profile."""

import shutil

import numpy as np
import pytest

from hoi_pipeline import checkpoints
from hoi_pipeline.engine.errors import PipelineError

pytestmark = pytest.mark.slow  # end to end: stages through the real Runner (make test-fast leaves it out)

SUMMARY_KEYS = ("iou_mean", "iou_ge_025", "iou_ge_050", "center_err_cm_median", "rot_err_deg_median")


@pytest.fixture(scope="module")
def detected(tiny):
    tiny.run("detect")
    return tiny.artifact("detect")


def _manifest(tiny, stage, **kw):
    runner = tiny.runner(**kw)
    state, folder = runner.artifact(stage)
    assert folder is not None, state.reason
    return runner.store.manifest(stage, state.key)


def _model_path(tiny, **kw):
    runner = tiny.runner(**kw)
    _, folder = runner.artifact("train_detector")
    return folder / "model.pt"


def test_train_detector_checkpoint_holds_the_priors_of_the_training_split(tiny, detected):
    ckpt = checkpoints.load_checkpoint(_model_path(tiny), "Detector")
    cfg = ckpt["config"]
    assert cfg["input_size"] == [64, 48]
    _, data = tiny.artifact("dataset")
    cats = np.asarray(data["train/category"][:])
    dims = np.asarray(data["train/object_box_dims"][:], np.float64)
    for c in set(cats.tolist()):
        np.testing.assert_allclose(cfg["object_mean_dims"][c], dims[cats == c].mean(0), rtol=1e-5)
    np.testing.assert_allclose(cfg["human_mean_dims"], np.asarray(data["train/human_box_dims"][:]).mean(0), rtol=1e-5)
    assert len(ckpt["history"]["epochs"]) == 2 and ckpt["history"]["best_epoch"] in (1, 2)
    assert ckpt["data"]["train_frames"] == data["train/image"].shape[0]
    manifest = _manifest(tiny, "train_detector")
    assert manifest["summary"]["train_frames"] == 20 and manifest["summary"]["val_frames"] == 4


def test_detect_writes_both_boxes_category_and_scores_per_test_image(detected):
    manifest, g = detected
    n = 6
    for who in ("human", "object"):
        assert g[f"{who}/center"].shape == (n, 3) and g[f"{who}/dims"].shape == (n, 3)
        assert g[f"{who}/R"].shape == (n, 3, 3) and g[f"{who}/score"].shape == (n,)
        R = np.asarray(g[f"{who}/R"][:], np.float64)
        np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-4)
        assert (np.asarray(g[f"{who}/dims"][:]) > 0).all()
        assert g[f"{who}/center"].attrs["units"] == "m"
        iou = np.asarray(g[f"{who}/iou"][:])
        assert ((iou >= 0) & (iou <= 1)).all()
    assert g["category"].shape == (n,) and g["category"].dtype == np.int16
    np.testing.assert_allclose(np.asarray(g["category_scores"][:]).sum(1), 1.0, rtol=1e-5)
    s = manifest["summary"]
    assert s["split"] == "test" and s["n"] == n
    for who in ("human", "object"):
        for k in SUMMARY_KEYS:
            assert isinstance(s[who][k], float), (who, k)
    assert 0.0 <= s["category_accuracy"] <= 1.0
    assert s["object"]["iou_mean"] == pytest.approx(float(np.asarray(g["object/iou"][:]).mean()), rel=1e-5)


def test_detect_runs_on_another_split_without_retraining(tiny, detected):
    tiny.logs.clear()
    tiny.run("detect", sets=["detect.split=val"])
    assert any(line.startswith("train_detector: fresh") for line in tiny.logs)
    manifest, g = tiny.artifact("detect", sets=["detect.split=val"])
    assert g["object/center"].shape == (4, 3) and manifest["summary"]["split"] == "val"
    # unhashed execution details do not rerun it
    tiny.logs.clear()
    tiny.run("detect", sets=["detect.split=val", "detect.batch_size=3", "detect.threads=1"])
    assert any(line.startswith("detect: fresh") for line in tiny.logs)


def test_detect_picture_has_the_image_and_the_top_view(tiny, detected, tmp_path):
    import cv2

    from stages import detect

    runner = tiny.runner()
    _, folder = runner.artifact("detect")
    png = tmp_path / "d.png"
    detect.inspect_png(folder, 2, png, runner.params["detect"])
    pic = cv2.imread(str(png))
    assert pic.shape[0] == 96 and pic.shape[1] == 128 + 96
    with pytest.raises(PipelineError, match="sample 99"):
        detect.inspect_png(folder, 99, png, runner.params["detect"])


def test_shipped_weights_are_installed_instead_of_training(tiny, detected, tmp_path):
    shipped = tmp_path / "detector.pt"
    shutil.copyfile(_model_path(tiny), shipped)
    sets = [f"train_detector.weights={shipped}"]
    tiny.logs.clear()
    tiny.run("detect", sets=sets)
    assert _model_path(tiny, sets=sets).read_bytes() == shipped.read_bytes()
    manifest = _manifest(tiny, "train_detector", sets=sets)
    # the key is the weights' content: another test may have installed the same bytes from another path
    assert manifest["summary"]["installed"].endswith(".pt")
    _, g_shipped = tiny.artifact("detect", sets=sets)
    # same weights, same bytes of content: detect is fresh (keys follow upstream content)
    assert any(line.startswith("detect: fresh") for line in tiny.logs)
    _, g = detected
    np.testing.assert_array_equal(g_shipped["object/center"][:], g["object/center"][:])


def test_detect_fuses_the_crop_heads_categories_with_the_detectors(tiny, detected):
    from hoi_pipeline.detection.category_refinement import crop_head_log_probs, fuse

    manifest, g = detected
    assert manifest["params"]["category_fusion"] == 0.5 and "train_category" in manifest["inputs"]
    runner = tiny.runner()
    _, folder = runner.artifact("train_category")
    head = checkpoints.load_checkpoint(folder / "model.pt", "CategoryHead")
    assert len(head["history"]["epochs"]) == 2 and head["config"]["crop_size"] == 24
    _, data = tiny.artifact("dataset")
    boxes = [np.asarray(g[f"object/{k}"][:], np.float64) for k in ("center", "dims", "R")]
    expected = fuse(g["category_scores_detector"][:], crop_head_log_probs(head, data["test"], *boxes), 0.5)
    np.testing.assert_allclose(g["category_scores"][:], expected, rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(g["category"][:], expected.argmax(1))
    accuracy = float((np.asarray(g["category"][:]) == np.asarray(data["test/category"][:])).mean())
    assert manifest["summary"]["category_accuracy"] == pytest.approx(accuracy)


def test_fused_detect_sizes_the_object_box_by_the_fused_categories(tiny, detected):
    from hoi_pipeline.detection.boxes3d import expected_dims

    _, g = detected
    per_class = np.asarray(g["object/dims_per_class"][:], np.float64)
    assert per_class.shape == (g["category"].shape[0], 20, 3)
    np.testing.assert_allclose(g["object/dims"][:], expected_dims(per_class, g["category_scores"][:]), rtol=1e-5)
    off = ["detect.category_fusion=0"]
    tiny.run("detect", sets=off)
    _, own = tiny.artifact("detect", sets=off)
    # the same network's boxes: the per-category dims and the centres are the detector's either way
    np.testing.assert_array_equal(own["object/dims_per_class"][:], per_class)
    np.testing.assert_array_equal(own["object/center"][:], g["object/center"][:])
    assert not np.allclose(own["object/dims"][:], g["object/dims"][:], rtol=1e-4)


def test_without_fusion_detect_keeps_the_detectors_categories_and_never_reads_the_head(tiny, detected):
    off = ["detect.category_fusion=0"]
    assert "train_category" not in tiny.runner(sets=off).closure(["detect"])
    tiny.run("detect", sets=off)
    manifest, g = tiny.artifact("detect", sets=off)
    assert "category_scores_detector" not in g and "train_category" not in manifest["inputs"]
    _, fused = detected
    np.testing.assert_array_equal(g["category_scores"][:], fused["category_scores_detector"][:])
    tiny.logs.clear()
    tiny.run("detect", sets=off + ["train_category.seed=1"])  # another head: detect stays fresh
    assert any(line.startswith("detect: fresh") for line in tiny.logs)


@pytest.mark.parametrize("weight", [-0.1, 1.5])
def test_a_fusion_weight_outside_0_1_is_refused(weight, tiny):
    with pytest.raises(PipelineError, match="category_fusion"):
        tiny.run("detect", sets=[f"detect.category_fusion={weight}"])


EXTRA = ["train_detector.extra_frames=true", "train_detector.epochs=1", "detector_frames.n_train=6",
         "detector_frames.shapes_per_category=1", "detector_frames.image_width=128", "detector_frames.image_height=96"]


def test_extra_frames_join_the_training_split_of_the_detector_alone(tiny, detected):
    tiny.logs.clear()
    tiny.run("detect", sets=EXTRA)
    # in the run's plan (running, or fresh when another test's run made the same frames)
    assert any(line.startswith("detector_frames: ") for line in tiny.logs)
    manifest = _manifest(tiny, "train_detector", sets=EXTRA)
    assert manifest["summary"]["train_frames"] == 20 + 6 and set(manifest["inputs"]) == {"dataset", "detector_frames"}
    _, data = tiny.artifact("dataset")
    _, extra = tiny.artifact("detector_frames", sets=EXTRA)
    ckpt = checkpoints.load_checkpoint(_model_path(tiny, sets=EXTRA), "Detector")
    assert ckpt["data"]["detector_frames"] == manifest["inputs"]["detector_frames"]["key"][:16]
    both = np.concatenate([np.asarray(g["train/human_box_dims"][:], np.float64) for g in (data, extra)])
    np.testing.assert_allclose(ckpt["config"]["human_mean_dims"], both.mean(0), rtol=1e-5)
    # the other stages never read them, nor does installing shipped weights
    runner = tiny.runner(sets=EXTRA)
    assert "detector_frames" not in runner.closure(["human", "train_decoder", "score"])
    assert "detector_frames" not in tiny.runner(sets=EXTRA + ["train_detector.weights=x.pt"]).closure(["detect"])


FRAMES = EXTRA[2:]  # the detector_frames params alone, so the two tests share one artifact
CATEGORY_EXTRA = ["train_category.extra_frames=true", *FRAMES]


def test_extra_frames_join_the_category_heads_training_split(tiny):
    from hoi_pipeline.detection.category_refinement import load_crop_set

    tiny.run("train_category", sets=CATEGORY_EXTRA)
    manifest = _manifest(tiny, "train_category", sets=CATEGORY_EXTRA)
    assert manifest["summary"]["train_frames"] == 20 + 6 and manifest["summary"]["val_frames"] == 4
    assert set(manifest["inputs"]) == {"dataset", "detector_frames"}
    runner = tiny.runner(sets=CATEGORY_EXTRA)
    _, folder = runner.artifact("train_category")
    head = checkpoints.load_checkpoint(folder / "model.pt", "CategoryHead")
    assert head["data"]["detector_frames"] == manifest["inputs"]["detector_frames"]["key"][:16]
    # the joined set is the dataset's frames, then detector_frames', boxes and images alike
    _, data = tiny.artifact("dataset")
    _, extra = tiny.artifact("detector_frames", sets=CATEGORY_EXTRA)
    joined = load_crop_set([("the dataset", data, "train"), ("detector_frames", extra, "train")], chunk=4)
    np.testing.assert_array_equal(joined.images, np.concatenate([data["train/image"][:], extra["train/image"][:]]))
    np.testing.assert_array_equal(joined.category, np.concatenate([data["train/category"][:], extra["train/category"][:]]))
    np.testing.assert_array_equal(joined.dims[20:], extra["train/object_box_dims"][:])
    # off (the default) or installing shipped weights, the frames are neither made nor an input of the key
    assert "detector_frames" not in tiny.runner().closure(["detect"])
    assert "detector_frames" not in tiny.runner(sets=CATEGORY_EXTRA + ["train_category.weights=x.pt"]).closure(["detect"])


def test_extra_frames_of_another_image_size_are_refused_naming_the_params(tiny):
    other = ["train_category.extra_frames=true", *FRAMES[:2], "detector_frames.image_width=160",
             "detector_frames.image_height=120"]
    with pytest.raises(PipelineError, match="differ in image size.*image_width and image_height"):
        tiny.run("train_category", sets=other)


def test_a_file_that_is_not_a_checkpoint_is_refused(tiny, tmp_path):
    bad = tmp_path / "not-a-model.pt"
    bad.write_bytes(b"hello")
    with pytest.raises(PipelineError, match="not a readable checkpoint"):
        tiny.run("train_detector", sets=[f"train_detector.weights={bad}"])


@pytest.mark.parametrize("native", [False, True])
def test_amp_trains_in_bf16_only_where_the_device_has_bf16_units(tiny, monkeypatch, native):
    """Emulated bf16 is slower than float32 (0.14x on an AVX2 CPU), so amp falls back there."""
    monkeypatch.setattr(checkpoints, "native_bf16", lambda device: native)
    sets = ["train_detector.amp=true", "train_detector.epochs=1", f"train_detector.seed={10 + native}"]
    tiny.run("train_detector", sets=sets)
    summary = _manifest(tiny, "train_detector", sets=sets)["summary"]
    assert summary["precision"] == ("bf16 autocast" if native else "float32")
    if not native:
        assert any("has no bf16 units" in line for line in tiny.logs)


def test_behave_read_data_through_both_stages(tmp_path_factory):
    from tests.conftest import Project
    from tests.data.test_behave import write_fixture

    root = tmp_path_factory.mktemp("behave-root")
    write_fixture(root)
    sets = ["dataset.source=behave", f"dataset.root={root}", "dataset.image_width=64", "dataset.image_height=48",
            "dataset.n_train=-1", "dataset.n_val=-1", "dataset.n_test=-1", "dataset.registration_steps=10"]
    p = Project(tmp_path_factory.mktemp("behave-detect"))
    p.run("detect", sets=sets)
    manifest, g = p.artifact("detect", sets=sets)
    assert g["object/center"].shape == (1, 3)
    assert manifest["summary"]["n"] == 1 and "iou_mean" in manifest["summary"]["object"]


@pytest.mark.parametrize("stage", ["detect", "human"])
def test_a_bad_split_is_refused_before_any_stage_runs(tiny, stage):
    from hoi_pipeline.engine.errors import ConfigError

    tiny.logs.clear()
    with pytest.raises(ConfigError, match=f"{stage}.split: 'bogus' is not one of"):
        tiny.run(stage, sets=[f"{stage}.split=bogus"])
    assert not any(": running" in line for line in tiny.logs), tiny.logs
