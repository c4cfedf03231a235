"""placement_frames -> placement_detect / placement_human -> train_placement -> decode
(placement=learned) through the real Runner on the real pipeline.yaml tiny profile."""

import json

import numpy as np
import pytest

from hoi_pipeline import checkpoints
from hoi_pipeline.engine.errors import ConfigError
from hoi_pipeline.engine.params import as_dict
from hoi_pipeline.placement import placement_mlp
from hoi_pipeline.placement.learned import placement_inputs

pytestmark = pytest.mark.slow  # end to end: stages through the real Runner (make test-fast leaves it out)

LEARNED = ["decode.box_mode=predicted", "decode.placement=learned"]


@pytest.fixture(scope="module")
def trained(tiny):
    tiny.run("train_placement")
    runner = tiny.runner()
    state, folder = runner.artifact("train_placement")
    assert folder is not None, state.reason
    return runner.store.manifest("train_placement", state.key), folder


def test_the_placement_copies_run_on_their_own_frames_with_the_profiles_params(tiny, trained):
    manifest, _ = trained
    assert {k: v["stage"] for k, v in manifest["inputs"].items()} == {
        "dataset": "placement_frames", "detect": "placement_detect", "human": "placement_human"}
    det_manifest, det = tiny.artifact("placement_detect")
    hum_manifest, hum = tiny.artifact("placement_human")
    assert det.attrs["split"] == "train" and hum.attrs["split"] == "train"
    assert det["object/center"].shape[0] == hum["joints"].shape[0] == 8  # placement_frames' train split
    assert tiny.runner().pipeline.stages["placement_human"].source("detect") == "placement_detect"
    profile = tiny.runner().params
    inherited = json.loads(json.dumps(as_dict(profile["detect"])))  # as the manifest stores it (tuples as lists)
    assert det_manifest["params"] == {**inherited, "split": "train"}
    assert hum_manifest["params"]["align_steps"] == profile["human"].align_steps == 30


def test_train_placement_holds_out_frames_and_keeps_its_best_validation(trained):
    manifest, folder = trained
    ckpt = checkpoints.load_checkpoint(folder / "model.pt", "PlacementMLP")
    h, summary = ckpt["history"], manifest["summary"]
    assert summary["train_frames"] == 7 and summary["val_frames"] == 1
    assert [len(h[part]["members"]) for part in ("centre", "dims", "rotation")] == [2, 1, 1]
    for part in ("centre", "dims", "rotation"):
        for m in h[part]["members"]:
            assert [e["epoch"] for e in m["epochs"]] == [10, 20]
            assert m["best_epoch"] == min(m["epochs"], key=lambda e: e["val"])["epoch"]
    assert summary["best_epochs"] == [m["best_epoch"] for m in h["centre"]["members"]]
    assert summary["val_cm"] == round(h["centre"]["best_val"], 3)
    assert summary["val_dims_log_pct"] == round(h["dims"]["best_val"], 3)
    assert summary["val_rotation_deg"] == round(float(np.degrees(h["rotation"]["best_val"] / 100)), 3)
    assert ckpt["config"]["anchor_shift"] == 0.5 and ckpt["config"]["n_features"] == 12 + 20 + 63 + 3
    config = ckpt["config"]
    assert (config["members"], config["dims_members"], config["rotation_members"], config["mirror"]) == (2, 1, 1, True)
    assert ckpt["data"]["dataset"] == manifest["inputs"]["dataset"]["key"][:16]


def test_decode_learned_moves_scales_and_turns_detects_box_as_the_model_says(tiny, trained):
    _, folder = trained
    tiny.run("decode", sets=LEARNED)
    manifest, d = tiny.artifact("decode", sets=LEARNED)
    assert manifest["inputs"]["train_placement"]["key"] == trained[0]["key"]
    _, det = tiny.artifact("detect")
    _, hum = tiny.artifact("human")
    ckpt = checkpoints.load_checkpoint(folder / "model.pt")
    inputs = placement_inputs(det, hum, ckpt["config"]["anchor_shift"])
    out = placement_mlp.predict(placement_mlp.load_model(ckpt), inputs["X"])
    offset, log_dims, turn = out[:, :3], out[:, 3:6], out[:, 6:]
    np.testing.assert_allclose(d["box/placement_offset"][:], offset, atol=1e-6)
    np.testing.assert_allclose(d["box/placement_log_dims"][:], log_dims, atol=1e-6)
    np.testing.assert_allclose(d["box/placement_turn"][:], turn, atol=1e-6)
    want = inputs["centre"] + np.einsum("nij,nj->ni", inputs["F"], offset)
    np.testing.assert_allclose(d["box/center"][:], want, atol=1e-5)
    np.testing.assert_allclose(d["box/dims"][:], det["object/dims"][:] * np.exp(log_dims), rtol=1e-5)
    np.testing.assert_allclose(d["box/R"][:], placement_mlp.turn_boxes(det["object/R"][:], turn, inputs["F"]), atol=1e-5)
    assert d.attrs["placement"] == "learned" and d.attrs["anchor_shift"] == 0.5
    assert min(np.abs(offset).max(), np.abs(log_dims).max(), np.abs(turn).max()) > 0


def test_the_learned_placement_is_read_only_where_it_is_used(tiny):
    runner = tiny.runner(sets=LEARNED)
    assert "train_placement" in runner.used_inputs("decode")
    assert "train_placement" not in tiny.runner(sets=["decode.box_mode=predicted"]).used_inputs("decode")
    gt = tiny.runner(sets=["decode.placement=learned"])
    assert "train_placement" not in gt.used_inputs("decode")
    assert "placement" not in gt.key_material("decode", dict.fromkeys(gt.used_inputs("decode"), "x"))["params"]
    learned = runner.key_material("decode", dict.fromkeys(runner.closure(["decode"]), "x"))["params"]
    assert "anchor" not in learned and "anchor_shift" not in learned  # the model anchors as it was trained
    shipped = tiny.runner(sets=LEARNED + ["train_placement.weights=x.pt"])
    assert "placement_frames" not in shipped.closure(["decode"])
    with pytest.raises(ConfigError, match="decode.placement: 'nearest' is not one of"):
        tiny.run("decode", sets=["decode.box_mode=predicted", "decode.placement=nearest"])


def test_the_placement_lineage_names_the_frames_it_was_learned_from(tiny, trained):
    from hoi_pipeline.engine.store import upstream_dir

    _, folder = trained
    lineage = checkpoints.lineage(folder)
    assert {"placement_frames", "placement_detect", "placement_human", "train_detector", "train_human"} <= set(lineage)
    assert lineage["placement_frames"]["params"]["seed"] == 2  # not the dataset's frames
    assert upstream_dir(folder, "dataset").parent.name == "placement_frames"
