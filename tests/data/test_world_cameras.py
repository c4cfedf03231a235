"""The dataset stage's world cameras (cameras=world, hoi_pipeline/data/viewpoints.py WorldCameras)
and the shift profile that scores the shipped weights on them."""

import dataclasses

import numpy as np
import pytest

from hoi_pipeline.data.viewpoints import (
    MIN_BODY_IN_FRAME,
    MIN_OBJECT_IN_FRAME,
    WorldCameras,
    aim_camera,
    camera_stats,
    crop_hfov_deg,
    world_intrinsics,
)

NEW_FIELDS = ("world_hfov", "world_distance", "world_height", "world_pitch", "world_roll", "light_elevation",
              "background_cells")


def test_aimed_camera_sees_the_target_on_the_pixel_with_the_roll_and_pitch_drawn():
    rng = np.random.default_rng(3)
    size = (320, 240)
    checked = 0
    for _ in range(300):
        K = world_intrinsics(rng.uniform(40, 90), 4 / 3, size)
        eye = np.array([rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(0.3, 2.5)])
        target = np.array([0.0, 0.0, rng.uniform(0.3, 1.2)])
        u, v, roll = rng.uniform(0, 319), rng.uniform(0, 239), rng.uniform(-0.15, 0.15)
        aimed = aim_camera(eye, target, np.linalg.solve(K, [u, v, 1.0]), roll)
        if aimed is None or abs(aimed[1]) > np.deg2rad(70):
            continue
        R_cw, pitch = aimed
        np.testing.assert_allclose(R_cw @ R_cw.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R_cw) == pytest.approx(1.0)
        cam = R_cw @ (target - eye)
        assert cam[2] > 0
        np.testing.assert_allclose((K @ cam)[:2] / cam[2], [u, v], atol=1e-7)
        stats = camera_stats(K[None], R_cw[None], (-R_cw @ eye)[None], target[None], size)
        assert stats["roll_deg"][0] == pytest.approx(abs(np.rad2deg(roll)), abs=1e-7)
        assert stats["pitch_deg"][0] == pytest.approx(np.rad2deg(pitch), abs=1e-7)
        assert stats["height_m"][0] == pytest.approx(eye[2])
        assert stats["distance_m"][0] == pytest.approx(np.hypot(*eye[:2]))
        checked += 1
    assert checked > 200


@pytest.mark.parametrize("aspect", [4 / 3, 3 / 4, 1.0, 16 / 9, 3 / 2])
def test_intrinsics_are_those_of_the_sensors_centre_crop(aspect):
    size, hfov = (128, 96), 70.0
    K = world_intrinsics(hfov, aspect, size)
    crop = crop_hfov_deg(hfov, aspect, size)
    assert K[0, 0] == pytest.approx((size[0] / 2) / np.tan(np.deg2rad(crop) / 2)) and K[1, 1] == K[0, 0]
    assert (K[0, 2], K[1, 2]) == pytest.approx(((size[0] - 1) / 2, (size[1] - 1) / 2))
    if aspect <= 4 / 3:  # the sensor is no wider than the image: its whole width is kept
        assert crop == pytest.approx(hfov)
    else:  # its whole height is kept: tan(crop / 2) = tan(hfov / 2) / aspect * 4 / 3
        assert np.tan(np.deg2rad(crop) / 2) == pytest.approx(np.tan(np.deg2rad(hfov) / 2) / aspect * 4 / 3)
        assert crop < hfov


def test_no_existing_profile_keys_the_new_dataset_params():
    """The default dataset and every profile but shift and world keep their keys: the new params
    stay out of them (omit_default, at their defaults); world's detector frames key them."""
    from hoi_pipeline.engine.config import load_pipeline, resolve_params
    from hoi_pipeline.engine.params import in_key
    from tests.conftest import REPO

    pipe = load_pipeline(REPO / "pipeline.yaml")
    dataset_stages = [name for name, s in pipe.stages.items() if s.module_name == "stages.dataset"]
    assert {"dataset", "detector_frames", "placement_frames"} <= set(dataset_stages)
    for profile in [None, *sorted(set(pipe.profiles) - {"shift", "world"})]:
        params = resolve_params(pipe, profile=profile)
        for stage in dataset_stages:
            p = params[stage]
            fields = {f.name: f for f in dataclasses.fields(p)}
            assert p.cameras in ("orbit", "rig"), (profile, stage)
            keyed = [n for n in NEW_FIELDS if in_key(fields[n], getattr(p, n))]
            assert not keyed, (profile, stage, keyed)
    shift = resolve_params(pipe, profile="shift")["dataset"]
    fields = {f.name: f for f in dataclasses.fields(shift)}
    assert shift.cameras == "world" and all(in_key(fields[n], getattr(shift, n)) for n in NEW_FIELDS)
    world = resolve_params(pipe, profile="world")
    assert world["detector_frames"].cameras == "world" and world["detector_frames"].appearance == "varied"
    assert world["dataset"] == resolve_params(pipe, profile="small")["dataset"]


def test_shift_profile_resolves_with_the_shipped_weights_in_both_box_modes(tmp_path):
    """`hoi run score --profile shift --dry-run` (and with decode.box_mode=gt): every stage's check
    passes, the training stages install the shipped weights, and the split shares no seed with the
    frames the weights were trained on."""
    from tests.conftest import Project

    project = Project(tmp_path)
    for sets in ([], ["decode.box_mode=gt"]):
        runner = project.runner(profile="shift", sets=sets)
        states = {s.name: s for s in runner.run(["score"], dry_run=True)}
        assert "score" in states and "dataset" in states
        params = runner.params
        for stage in ("train_detector", "train_human", "train_decoder", "train_pvqvae"):
            assert params[stage].weights.endswith(f"models/{stage}.pt"), stage
    small = project.runner(profile="small").params
    training_seeds = {small[s].seed for s in ("dataset", "detector_frames", "placement_frames")}
    shift = project.runner(profile="shift").params["dataset"]
    assert shift.seed not in training_seeds and shift.n_train == 0 and shift.n_test == 100
    # beyond the training rig's camera: BEHAVE k1's 92.5 degree field of view
    assert shift.world_hfov[1] < 90.0 < 92.0


@pytest.mark.slow
def test_world_frames_on_the_tiny_profile(tiny, tmp_path_factory):
    """World cameras render valid frames: the person and the object in view, K that of the field of
    view drawn (one value here, so each frame's is one of the aspects' crops), the cameras in their
    ranges; the scenes are those of the orbit cameras."""
    from tests.conftest import Project

    hfov = 60.0
    sets = ["dataset.n_train=2", "dataset.n_val=1", "dataset.n_test=6", "dataset.cameras=world",
            f"dataset.world_hfov=[{hfov}, {hfov}]", "dataset.world_height=[0.5, 2.0]", "dataset.world_roll=4"]
    p = Project(tmp_path_factory.mktemp("world"))
    p.run("dataset", sets=sets)
    manifest, g = p.artifact("dataset", sets=sets)
    assert manifest["summary"]["cameras"] == "world"
    t = g["test"]
    n = t["image"].shape[0]
    assert n == 6
    W, H = t["image"].shape[2], t["image"].shape[1]
    crops = sorted({crop_hfov_deg(hfov, a, (W, H)) for a in WorldCameras().aspects})
    stats = camera_stats(t["K"][:], t["R_cw"][:], t["t_cw"][:], t["human_root_t"][:], (W, H))
    for i in range(n):
        K = np.asarray(t["K"][i], np.float64)
        assert K[0, 0] == K[1, 1]
        assert min(abs(stats["hfov_deg"][i] - c) for c in crops) < 1e-6, (stats["hfov_deg"][i], crops)
        assert abs(K[0, 2] - (W - 1) / 2) <= 0.02 * W + 1e-9 and abs(K[1, 2] - (H - 1) / 2) <= 0.02 * H + 1e-9
        assert 0.5 - 1e-9 <= stats["height_m"][i] <= 2.0 + 1e-9
        assert -30.0 - 1e-6 <= stats["pitch_deg"][i] <= 60.0 + 1e-6 and stats["roll_deg"][i] <= 4.0 + 1e-6
        # the person and the object are seen: rendered pixels, and the projected shares required
        assert t["human_mask"][i].sum() > 20 and t["object_mask_full"][i].sum() > 5 and t["visibility"][i] > 0
        kp = np.asarray(t["human_keypoints2d"][i])
        inside = (kp[:, 0] >= -0.5) & (kp[:, 0] <= W - 0.5) & (kp[:, 1] >= -0.5) & (kp[:, 1] <= H - 0.5)
        assert inside.mean() > 0.0
        verts = np.asarray(t["human_vertices"][i], np.float64)
        uv = verts[:, :2] / verts[:, 2:] * K[[0, 1], [0, 1]] + K[[0, 1], [2, 2]]
        in_frame = ((uv[:, 0] >= -0.5) & (uv[:, 0] <= W - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= H - 0.5)).mean()
        assert verts[:, 2].min() >= 0.3 and in_frame >= MIN_BODY_IN_FRAME
        # the depth map agrees with the camera: the body's pixels lie at the body's depths
        depth = np.asarray(t["depth"][i])[np.asarray(t["human_mask"][i])]
        assert verts[:, 2].min() - 1e-3 <= depth.min() and depth.max() <= verts[:, 2].max() + 1e-3
    assert MIN_OBJECT_IN_FRAME > 0
    summary = manifest["summary"]["splits"]["test"]["cameras"]
    assert summary["height_m"][0] >= 0.5 - 1e-9 and summary["height_m"][2] <= 2.0 + 1e-9
    # other cameras, the same scenes as the orbit cameras' frames of these params
    orbit_sets = [s for s in sets if "world" not in s]
    p.run("dataset", sets=orbit_sets)
    _, orbit = p.artifact("dataset", sets=orbit_sets)
    np.testing.assert_array_equal(orbit["test"]["shape_index"][:], t["shape_index"][:])
    np.testing.assert_array_equal(orbit["test"]["human_phenotypes"][:], t["human_phenotypes"][:])
    assert not np.allclose(orbit["test"]["K"][:], t["K"][:])
