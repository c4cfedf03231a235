"""train_human and human through the real Runner on the real pipeline.yaml tiny profile."""

import shutil

import numpy as np
import pytest

from hoi_pipeline import checkpoints
from hoi_pipeline.engine.errors import PipelineError

pytestmark = pytest.mark.slow  # end to end: stages through the real Runner (make test-fast leaves it out)

SUMMARY_KEYS = ("mpjpe_cm", "pa_mpjpe_cm", "pve_cm", "chamfer_cm", "residual_px_median")


@pytest.fixture(scope="module")
def humans(tiny):
    tiny.run("human")
    return tiny.artifact("human")


def _folder(tiny, stage, **kw):
    runner = tiny.runner(**kw)
    state, folder = runner.artifact(stage)
    assert folder is not None, state.reason
    return folder


def _manifest(tiny, stage, **kw):
    runner = tiny.runner(**kw)
    state, _ = runner.artifact(stage)
    return runner.store.manifest(stage, state.key)


def test_train_human_checkpoint_records_model_history_and_crop(tiny, humans):
    ckpt = checkpoints.load_checkpoint(_folder(tiny, "train_human") / "model.pt", "HumanRegressor")
    assert ckpt["config"]["input_size"] == 32 and ckpt["config"]["width"] == 8
    assert ckpt["data"]["crop"] == {"size": 32, "margin": 1.2, "source": "box"}
    h = ckpt["history"]
    assert len(h["loss"]) == 20 and h["val_step"] == [10, 20] and h["best_step"] in (10, 20)
    assert h["best_val"] == pytest.approx(min(h["val"]))
    s = _manifest(tiny, "train_human")["summary"]
    assert s["train_frames"] == 20 and s["val_frames"] == 4 and s["steps"] == 20
    assert s["val_mpjpe_cm"] == pytest.approx(h["best_val"], abs=1e-3)


EXTRA = ["train_human.extra_frames=true", "detector_frames.n_train=6", "detector_frames.shapes_per_category=1",
         "detector_frames.image_width=128", "detector_frames.image_height=96"]


def test_extra_frames_join_the_regressors_training_split(tiny, humans):
    tiny.run("train_human", sets=EXTRA)
    manifest = _manifest(tiny, "train_human", sets=EXTRA)
    assert manifest["summary"]["train_frames"] == 20 + 6 and manifest["summary"]["val_frames"] == 4
    assert set(manifest["inputs"]) == {"dataset", "detector_frames"}
    ckpt = checkpoints.load_checkpoint(_folder(tiny, "train_human", sets=EXTRA) / "model.pt", "HumanRegressor")
    assert ckpt["data"]["detector_frames"] == manifest["inputs"]["detector_frames"]["key"][:16]
    assert ckpt["data"]["train_frames"] == 26
    # off (the default) or installing shipped weights, the frames are neither made nor an input of the key
    assert "detector_frames" not in tiny.runner().closure(["human"])
    assert "detector_frames" not in tiny.runner(sets=EXTRA + ["train_human.weights=x.pt"]).closure(["train_human"])
    assert "detector_frames" not in _manifest(tiny, "train_human")["inputs"]


def test_human_writes_the_body_per_image_and_scores_it(tiny, humans):
    from hoi_pipeline.geometry.camera import project_points

    manifest, g = humans
    _, data = tiny.artifact("dataset")
    n = data["test/image"].shape[0]
    assert g["vertices"].shape == (n, 13718, 3) and g["vertices"].dtype == np.float16
    assert g["joints"].shape == (n, 21, 3) and g["keypoints3d"].shape == (n, 23, 3)
    assert g["bone_R"].shape == (n, 21, 3, 3) and g["phenotypes"].shape == (n, 6) and g["cam"].shape == (n, 3)
    assert g["residual_px"].shape == (n,) and g["vertices"].attrs["frame"] == "camera"
    R = np.asarray(g["root_R"][:], np.float64)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    K = np.asarray(data["test/K"][:], np.float64)
    np.testing.assert_allclose(project_points(np.asarray(g["keypoints3d"][:], np.float64), K[:, None]),
                               g["keypoints2d"][:], atol=1e-2)
    # the root is the first joint, and the mesh sits around it
    np.testing.assert_allclose(g["joints"][:, 0], g["root_t"][:], atol=1e-5)
    assert np.all(np.abs(np.asarray(g["vertices"][:], np.float64).mean(1) - g["root_t"][:]).max(-1) < 0.5)
    s = manifest["summary"]
    assert s["split"] == "test" and s["n"] == n
    for k in SUMMARY_KEYS:
        assert isinstance(s[k], float) and np.isfinite(s[k]) and s[k] >= 0, k
    assert s["pa_mpjpe_cm"] <= s["mpjpe_cm"] + 1e-6  # Procrustes can only help
    assert s["chamfer_cm"] == pytest.approx(float(np.mean(g["metrics/chamfer_cm"][:])), rel=1e-5)
    assert s["residual_px_median"] == pytest.approx(float(np.median(g["residual_px"][:])), rel=1e-5)
    assert set(s["closed_form"]) == {"pve_cm", "mpjpe_cm", "translation_cm_median"}


def test_human_runs_on_another_split_without_retraining(tiny, humans):
    tiny.logs.clear()
    tiny.run("human", sets=["human.split=val"])
    assert any(line.startswith("train_human: fresh") for line in tiny.logs)
    manifest, g = tiny.artifact("human", sets=["human.split=val"])
    assert g["vertices"].shape[0] == 4 and manifest["summary"]["split"] == "val"
    tiny.logs.clear()  # unhashed execution details do not rerun it
    tiny.run("human", sets=["human.split=val", "human.batch_size=3", "human.threads=1"])
    assert any(line.startswith("human: fresh") for line in tiny.logs)


def test_mask_crops_give_other_crops(tiny, humans):
    sets = ["human.crop_source=mask"]
    tiny.run("human", sets=sets)
    manifest, g = tiny.artifact("human", sets=sets)
    assert manifest["summary"]["crop_source"] == "mask"
    assert not np.allclose(g["crop_K"][:], humans[1]["crop_K"][:])


def test_detect_crops_follow_detects_human_boxes(tiny, humans):
    from hoi_pipeline.human.crops import make_crops

    sets = ["human.crop_source=detect"]
    tiny.run("human", sets=sets)
    manifest, g = tiny.artifact("human", sets=sets)
    assert manifest["summary"]["crop_source"] == "detect"
    _, data = tiny.artifact("dataset")
    _, det = tiny.artifact("detect")
    n = data["test/image"].shape[0]
    frames = {"image": data["test/image"][:], "K": data["test/K"][:],
              **{f"human_box_{k}": det[f"human/{k}"][:] for k in ("center", "dims", "R")}}
    _, crops = make_crops(frames, 0, n, "box", 32, 1.2)
    np.testing.assert_allclose(g["crop_K"][:], np.stack([c.K for c in crops]), rtol=1e-5)
    np.testing.assert_allclose(g["crop_R"][:], np.stack([c.R for c in crops]), atol=1e-6)
    assert not np.allclose(g["crop_K"][:], humans[1]["crop_K"][:])  # not the dataset's boxes


def test_detect_crops_need_detect_on_the_same_split(tiny, humans):
    with pytest.raises(PipelineError, match=r"crop_source=detect and heading_fusion=spread read detect's human boxes, of split 'val'"):
        tiny.run("human", sets=["human.crop_source=detect", "human.split=val"])


def test_the_dataset_builds_the_human_box_heading_from_the_body(tiny):
    from hoi_pipeline.human.fitting import camera_frame_root, heading_difference

    tiny.run("dataset")
    _, data = tiny.artifact("dataset")
    g = data["test"]
    root_R, _ = camera_frame_root(g["human_root_R"][:], g["human_root_t"][:], g["R_cw"][:], g["t_cw"][:])
    np.testing.assert_allclose(heading_difference(root_R, g["human_box_R"][:].astype(np.float64)), 0.0, atol=1e-5)


def _turned(tiny, humans, sets):
    """(manifest, group) of human run with ``sets``, detect's group, and the unturned bodies' group."""
    tiny.run("human", sets=sets)
    manifest, g = tiny.artifact("human", sets=sets)
    return manifest, g, tiny.artifact("detect")[1], humans[1]


def test_a_full_box_heading_weight_turns_the_bodies_to_detects_heading(tiny, humans):
    from hoi_pipeline.human.fitting import heading_difference, turn_to_box_heading

    tiny.run("detect")
    det, plain = tiny.artifact("detect")[1], humans[1]
    _, data = tiny.artifact("dataset")
    box_R = det["human/R"][:].astype(np.float64)
    before = heading_difference(plain["root_R"][:].astype(np.float64), box_R)
    bodies = {k: np.asarray(plain[k][:], np.float64) for k in ("root_R", "root_t", "vertices", "joints", "keypoints3d")}
    turned, turn = turn_to_box_heading(bodies, box_R, 1.0, np.asarray(data["test/K"][:], np.float64))
    np.testing.assert_allclose(heading_difference(turned["root_R"], box_R), 0.0, atol=1e-4)
    np.testing.assert_allclose(turn, before, atol=1e-4)
    assert np.abs(before).max() > 0.01  # the tiny regressor's heading was not detect's already
    with pytest.raises(ValueError, match=r"weights must be in \[0, 1\]"):
        turn_to_box_heading(bodies, box_R, 1.5, np.asarray(data["test/K"][:], np.float64))


def test_spread_fusion_weights_each_frame_by_the_two_flip_spreads(tiny, humans):
    from hoi_pipeline.human.fitting import heading_difference, spread_weights

    sets = ["human.heading_fusion=spread"]
    manifest, g, det, plain = _turned(tiny, humans, sets)
    weight = g["heading_weight"][:].astype(np.float64)
    expected = spread_weights(det["human/flip_spread_deg"][:], plain["flip_spread_deg"][:], (1.0, 1.0, 4.0, 2.0))
    np.testing.assert_allclose(weight, expected, rtol=1e-5)
    assert np.ptp(weight) > 0.01  # a weight per frame, not one for all
    d = heading_difference(plain["root_R"][:].astype(np.float64), det["human/R"][:].astype(np.float64))
    np.testing.assert_allclose(np.radians(g["heading_turn_deg"][:]),
                               np.arctan2(weight * np.sin(d), 1 - weight + weight * np.cos(d)), atol=1e-4)
    # the alignment's, untouched: equal to float32 rounding (torch's kernels on 2 threads can round
    # differently from one run to the next; a turn that reached the alignment would move pixels)
    np.testing.assert_allclose(g["residual_px"][:], plain["residual_px"][:], rtol=1e-5)
    np.testing.assert_allclose(manifest["summary"]["pa_mpjpe_cm"], humans[0]["summary"]["pa_mpjpe_cm"], rtol=1e-4)
    assert "heading_turn_deg" not in plain  # the default writes what it wrote before
    # the sigmas are read with spread fusion only, so without it they stay out of the key
    def key(extra):
        return tiny.runner(sets=sets + extra).artifact("human")[0].key

    assert key([]) == manifest["key"]
    assert key(["human.heading_sigmas=[1, 1, 8, 2]"]) != manifest["key"]
    assert tiny.runner(sets=["human.heading_sigmas=[1, 1, 8, 2]"]).artifact("human")[0].key == humans[0]["key"]
    with pytest.raises(PipelineError, match="unknown parameter 'human.box_heading_weight'"):
        tiny.runner(sets=["human.box_heading_weight=0.7"])


def test_spread_fusion_needs_both_flip_tests_and_four_valid_sigmas(tiny, humans):
    sets = ["human.heading_fusion=spread"]
    with pytest.raises(PipelineError, match="set human.flip_test=true"):
        tiny.run("human", sets=sets + ["human.flip_test=false"])
    with pytest.raises(PipelineError, match="set detect.flip_test=true"):
        tiny.run("human", sets=sets + ["detect.flip_test=false"])
    with pytest.raises(PipelineError, match="need 4 numbers"):
        tiny.run("human", sets=sets + ["human.heading_sigmas=[1, 1, 4]"])
    with pytest.raises(PipelineError, match="need a > 0"):
        tiny.run("human", sets=sets + ["human.heading_sigmas=[0, 1, 4, 2]"])
    with pytest.raises(PipelineError, match="heading_fusion: 'mean' is not"):
        tiny.run("human", sets=["human.heading_fusion=mean"])


def test_human_picture_has_the_overlay_and_the_side_view(tiny, humans, tmp_path):
    import cv2

    from stages import human

    runner = tiny.runner()
    folder = _folder(tiny, "human")
    png = tmp_path / "h.png"
    human.inspect_png(folder, 2, png, runner.params["human"])
    pic = cv2.imread(str(png))
    assert pic.shape[0] == 96 and pic.shape[1] == 128 + 96
    with pytest.raises(PipelineError, match="sample 99"):
        human.inspect_png(folder, 99, png, runner.params["human"])


def test_shipped_weights_are_installed_instead_of_training(tiny, humans, tmp_path):
    shipped = tmp_path / "human.pt"
    shutil.copyfile(_folder(tiny, "train_human") / "model.pt", shipped)
    sets = [f"train_human.weights={shipped}"]
    tiny.logs.clear()
    tiny.run("human", sets=sets)
    assert (_folder(tiny, "train_human", sets=sets) / "model.pt").read_bytes() == shipped.read_bytes()
    # the key is the weights' content: another test may have installed the same bytes from another path
    assert _manifest(tiny, "train_human", sets=sets)["summary"]["installed"].endswith(".pt")
    assert any(line.startswith("human: fresh") for line in tiny.logs)  # same weights, same content


def test_a_file_that_is_not_a_checkpoint_is_refused(tiny, tmp_path):
    bad = tmp_path / "not-a-model.pt"
    bad.write_bytes(b"hello")
    with pytest.raises(PipelineError, match="not a readable checkpoint"):
        tiny.run("train_human", sets=[f"train_human.weights={bad}"])


def test_behave_data_needs_shipped_weights_and_is_not_scored(tiny, humans, tmp_path_factory):
    from tests.conftest import Project
    from tests.data.test_behave import write_fixture

    root = tmp_path_factory.mktemp("behave-root")
    write_fixture(root)
    sets = ["dataset.source=behave", f"dataset.root={root}", "dataset.image_width=64", "dataset.image_height=48",
            "dataset.n_train=-1", "dataset.n_val=-1", "dataset.n_test=-1", "dataset.registration_steps=10"]
    p = Project(tmp_path_factory.mktemp("behave-human"))
    with pytest.raises(PipelineError, match="Anny ground truth"):
        p.run("train_human", sets=sets)
    weights = tmp_path_factory.mktemp("w") / "human.pt"
    shutil.copyfile(_folder(tiny, "train_human") / "model.pt", weights)
    sets.append(f"train_human.weights={weights}")
    p.run("human", sets=sets)
    manifest, g = p.artifact("human", sets=sets)
    assert g["vertices"].shape == (1, 13718, 3)
    assert manifest["summary"]["metrics"].startswith("skipped")
