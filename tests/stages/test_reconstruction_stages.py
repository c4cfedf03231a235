"""train_decoder -> decode -> mesh -> score through the real Runner on the real pipeline.yaml tiny
profile (the whole pipeline end to end), in both box modes; failures recorded, never crashes."""

import json
import shutil

import numpy as np
import pytest

from hoi_pipeline import checkpoints
from hoi_pipeline.engine.errors import PipelineError
from hoi_pipeline.placement.anchor import anchor_to_body
from tests.viz.browser import body_attributes, needs_chromium, screenshot

pytestmark = pytest.mark.slow  # end to end: stages through the real Runner (make test-fast leaves it out)

PREDICTED = ["decode.box_mode=predicted", "decode.strategy=topk", "decode.top_k=5", "decode.samples=2"]
NO_SURFACE = ["mesh.level=0.5"]  # above tau = 0.1: no grid can cross it


@pytest.fixture(scope="module")
def scored(tiny):
    tiny.run("score")
    return tiny.artifact("score")


@pytest.fixture(scope="module")
def scored_predicted(tiny, scored):
    tiny.run("score", sets=PREDICTED)
    return tiny.artifact("score", sets=PREDICTED)


def _folder(tiny, stage, **kw):
    runner = tiny.runner(**kw)
    state, folder = runner.artifact(stage)
    assert folder is not None, f"{stage}: {state.status} ({state.reason})"
    return folder


def _key(tiny, stage, **kw):
    state, _ = tiny.runner(**kw).artifact(stage)
    return state.key


# ------------------------------------------------------------------------------ train_decoder


def test_train_decoder_checkpoint_matches_the_shape_prior_and_records_its_training(tiny, scored):
    ckpt = checkpoints.load_checkpoint(_folder(tiny, "train_decoder") / "model.pt", "HOICodeModel")
    pv = checkpoints.load_checkpoint(_folder(tiny, "train_pvqvae") / "pvqvae.pt", "PVQVAE")
    tf = ckpt["config"]["transformer"]
    assert (tf["n_codes"], tf["cells"]) == (pv["config"]["n_codes"], pv["config"]["cells"])
    assert ckpt["config"]["body_joints"] == 21 and ckpt["config"]["box_corners"] and tf["n_joints"] == 21 + 8
    assert tf["d_model"] == 32 and ckpt["config"]["input_size"] == [64, 48]
    assert ckpt["config"]["padding"] == pv["data"]["padding"]
    assert ckpt["data"]["order"] == "random" and ckpt["data"]["train_frames"] == 20
    h = ckpt["history"]
    assert h["eval_step"] == [15, 30] and h["step"] == [0, 10, 20, 29]
    assert ckpt["data"]["best_val_ce"] == pytest.approx(min(h["val_ce"]))
    manifest, g = tiny.artifact("train_decoder")
    s = manifest["summary"]
    assert s["train_frames"] == 20 and s["val_frames"] == 4 and s["order"] == "random"
    # learnt something in 30 steps (the training loss adds the cell head's CE; val CE is the transformer's)
    assert s["best_val_ce"] < s["uniform_ce"] and s["final_loss"] < s["first_loss"]
    assert set(s["val_free_run"]) == {"accuracy", "minority_accuracy", "pred_minority_share", "gt_minority_share"}
    np.testing.assert_allclose(g["history/val_ce"][:], h["val_ce"])


def test_shipped_decoder_weights_are_installed_instead_of_training(tiny, scored, tmp_path):
    shipped = tmp_path / "decoder.pt"
    shutil.copyfile(_folder(tiny, "train_decoder") / "model.pt", shipped)
    sets = [f"train_decoder.weights={shipped}"]
    tiny.logs.clear()
    tiny.run("decode", sets=sets)
    assert (_folder(tiny, "train_decoder", sets=sets) / "model.pt").read_bytes() == shipped.read_bytes()
    assert any(line.startswith("decode: fresh") for line in tiny.logs)  # same bytes: downstream fresh
    bad = tmp_path / "pvqvae.pt"
    shutil.copyfile(_folder(tiny, "train_pvqvae") / "pvqvae.pt", bad)
    with pytest.raises(PipelineError, match="holds a PVQVAE model"):
        tiny.run("train_decoder", sets=[f"train_decoder.weights={bad}"])


# ------------------------------------------------------------------------------ decode


def test_decode_gt_mode_decodes_in_the_gt_boxes_with_the_gt_joints(tiny, scored):
    from hoi_pipeline.shape_prior import sdf_prior
    from stages.encode import load_pvqvae

    manifest, d = tiny.artifact("decode")
    _, data = tiny.artifact("dataset")
    model, ckpt = load_pvqvae(_folder(tiny, "train_pvqvae"))
    n, k, N, R = 6, model.cfg.cells, model.cfg.n_codes, model.cfg.resolution
    assert d["codes"].shape == (n, 1, k, k, k) and d["codes"].dtype == np.int16
    codes = np.asarray(d["codes"][:])
    assert codes.min() >= 0 and codes.max() < N
    assert d["sdf"].shape == (n, 1, R, R, R) and d["log_prob"].shape == (n, 1)
    assert sorted(np.asarray(d["order"][0, 0]).tolist()) == list(range(k ** 3))
    assert d.attrs["box_mode"] == "gt" and d.attrs["split"] == "test"
    for f in ("center", "dims", "R"):
        np.testing.assert_array_equal(d[f"box/{f}"][:], data[f"test/object_box_{f}"][:])
    np.testing.assert_array_equal(d["joints"][:], data["test/human_joints"][:])
    np.testing.assert_array_equal(d["category"][:], data["test/category"][:])
    # the SDF is the PVQ-VAE decoding of the codes
    sdf = sdf_prior.codes_to_sdf(model, codes[:, 0])
    np.testing.assert_allclose(d["sdf"][:, 0].astype(np.float32), sdf, atol=2e-3)
    assert (np.asarray(d["log_prob"][:]) <= 0).all()
    s = manifest["summary"]
    assert s["box_mode"] == "gt" and s["n"] == n and s["strategy"] == "greedy" and s["samples"] == 1


def test_decode_predicted_mode_uses_detect_and_human_and_is_cached_beside_gt(tiny, scored, scored_predicted):
    _, d = tiny.artifact("decode", sets=PREDICTED)
    _, det = tiny.artifact("detect")
    _, hum = tiny.artifact("human")
    assert d.attrs["box_mode"] == "predicted" and d.attrs["anchor"] == "human" and d["codes"].shape[1] == 2
    for f in ("dims", "R"):
        np.testing.assert_array_equal(d[f"box/{f}"][:], det[f"object/{f}"][:])
    # anchor=human: detect's centre moved along its ray by the body / detect human-box depth ratio
    _, scale = anchor_to_body(det["object/center"][:], det["human/center"][:], det["human/R"][:], hum["vertices"][:])
    np.testing.assert_allclose(d["box/anchor_scale"][:], scale, rtol=1e-6)
    np.testing.assert_allclose(d["box/center"][:], det["object/center"][:] * scale[:, None], rtol=1e-5, atol=1e-6)
    assert "anchor_shift" not in d.attrs  # off by default
    np.testing.assert_array_equal(d["category"][:], det["category"][:])
    np.testing.assert_array_equal(d["joints"][:], hum["joints"][:])
    lp = np.asarray(d["log_prob"][:])
    assert (np.diff(lp, axis=1) <= 0).all()  # samples sorted, most likely first
    # box_mode lives in decode: decode, mesh and score get new keys; both modes stay fresh
    for stage in ("decode", "mesh", "score"):
        assert _key(tiny, stage) != _key(tiny, stage, sets=PREDICTED), stage
    tiny.logs.clear()
    tiny.run("score")
    tiny.run("score", sets=PREDICTED)
    assert sum(line.startswith("score: fresh") for line in tiny.logs) == 2


def test_decode_anchor_shift_moves_the_predicted_boxes_and_is_checked(tiny, scored_predicted):
    sets = PREDICTED + ["decode.anchor_shift=0.5"]
    tiny.run("decode", sets=sets)
    _, d = tiny.artifact("decode", sets=sets)
    _, det = tiny.artifact("detect")
    _, hum = tiny.artifact("human")
    expected, _ = anchor_to_body(det["object/center"][:], det["human/center"][:], det["human/R"][:],
                                 hum["vertices"][:], 0.5)
    np.testing.assert_allclose(d["box/center"][:], expected, rtol=1e-5, atol=1e-6)
    assert d.attrs["anchor_shift"] == 0.5
    # read with predicted boxes only: the GT-box decoding keeps its key (params_unused)
    assert _key(tiny, "decode", sets=["decode.anchor_shift=0.5"]) == _key(tiny, "decode")
    assert _key(tiny, "decode", sets=["decode.anchor=none"]) == _key(tiny, "decode")
    greedy = ["decode.strategy=greedy"]  # the argmax reads neither top_k nor temperature
    assert _key(tiny, "decode", sets=greedy + ["decode.top_k=3", "decode.temperature=0.5"]) == _key(tiny, "decode", sets=greedy)
    topk = ["decode.strategy=topk"]
    assert _key(tiny, "decode", sets=topk + ["decode.top_k=3"]) != _key(tiny, "decode", sets=topk)
    assert _key(tiny, "decode", sets=sets + ["decode.anchor=none"]) == \
        _key(tiny, "decode", sets=PREDICTED + ["decode.anchor=none"])
    assert _key(tiny, "decode", sets=sets) != _key(tiny, "decode", sets=PREDICTED)
    with pytest.raises(PipelineError, match=r"decode.anchor_shift: -0.1 is not in \[0, 1\]"):
        tiny.run("decode", sets=PREDICTED + ["decode.anchor_shift=-0.1"])


def test_decode_anchor_none_keeps_detect_boxes_and_a_bad_anchor_is_refused(tiny, scored_predicted):
    sets = PREDICTED + ["decode.anchor=none"]
    tiny.run("decode", sets=sets)
    _, d = tiny.artifact("decode", sets=sets)
    _, det = tiny.artifact("detect")
    np.testing.assert_array_equal(d["box/center"][:], det["object/center"][:])
    np.testing.assert_array_equal(d["box/anchor_scale"][:], 1.0)
    with pytest.raises(PipelineError, match="decode.anchor: 'pelvis'"):
        tiny.run("decode", sets=PREDICTED + ["decode.anchor=pelvis"])


def test_decode_empty_bias_rules_out_the_empty_cell_code(tiny, scored):
    from hoi_pipeline.shape_prior import sdf_prior

    sets = ["decode.empty_bias=10000.0"]
    tiny.run("decode", sets=sets)
    _, d = tiny.artifact("decode", sets=sets)
    _, plain = tiny.artifact("decode")
    _, pv_folder = tiny.runner().artifact("train_pvqvae")
    empty = sdf_prior.empty_code(sdf_prior.load_model(checkpoints.load_checkpoint(pv_folder / "pvqvae.pt", "PVQVAE")))
    assert d.attrs["empty_bias"] == 10000.0
    assert (np.asarray(plain["codes"][:]) == empty).any() and not (np.asarray(d["codes"][:]) == empty).any()


def test_top_k_decoding_is_seeded(tiny, scored):
    import functools

    from hoi_pipeline.reconstruction.inference import decode_batch

    tf = checkpoints.load_checkpoint(_folder(tiny, "train_decoder") / "model.pt", "HOICodeModel")
    pv = checkpoints.load_checkpoint(_folder(tiny, "train_pvqvae") / "pvqvae.pt", "PVQVAE")
    _, data = tiny.artifact("dataset")
    from hoi_pipeline.detection.boxes3d import resize_images

    images, K = resize_images(np.asarray(data["test/image"][:3]), np.asarray(data["test/K"][:3]), (64, 48))
    item = {"start": 0, "images": images, "K": K, "centre": data["test/object_box_center"][:3],
            "R": data["test/object_box_R"][:3], "dims": data["test/object_box_dims"][:3],
            "joints": data["test/human_joints"][:3], "category": np.asarray(data["test/category"][:3], np.int64)}
    settings = {"device": "cpu", "threads": 0, "seed": 0, "samples": 3, "order": "random", "strategy": "topk",
                "top_k": 8, "temperature": 1.0, "resolution": 0, "empty_bias": 0.0}
    run = functools.partial(decode_batch, "test-digest", tf, pv)
    a, b = run(settings, item), run(settings, item)
    np.testing.assert_array_equal(a["codes"], b["codes"])
    c = run({**settings, "seed": 1}, item)
    assert not np.array_equal(a["codes"], c["codes"])
    assert a["codes"].shape == (3, 3, 8, 8, 8) and a["sdf"].dtype == np.float16
    assert tf["config"]["transformer"]["cell_head"] and tf["config"]["transformer"]["n_categories"] == 20
    # The batch decoded in parts (objects 0-1, then 2), as the decode stage's tasks: the same codes.
    parts = [run(settings, {**item, "objects": span}) for span in ((0, 2), (2, 3))]
    for name in ("codes", "order"):
        np.testing.assert_array_equal(np.concatenate([p[name] for p in parts]), a[name])
    np.testing.assert_allclose(np.concatenate([p["log_prob"] for p in parts]), a["log_prob"], rtol=0, atol=1e-4)
    np.testing.assert_allclose(np.concatenate([p["sdf"] for p in parts]).astype(np.float32),
                               a["sdf"].astype(np.float32), rtol=0, atol=2e-3)


# ------------------------------------------------------------------------------ mesh


def _row(g, prefix, row):
    from hoi_pipeline.data.tables import mesh_row

    return mesh_row(g, prefix, row)


def test_mesh_places_each_surface_in_its_box_and_records_the_rest_as_failed(tiny, scored_predicted):
    from hoi_pipeline.geometry.boxes import box_corners

    for sets in ((), PREDICTED):
        manifest, m = tiny.artifact("mesh", sets=sets)
        _, d = tiny.artifact("decode", sets=sets)
        n, S = m["object/ok"].shape
        assert (n, S) == d["log_prob"].shape and m.attrs["box_mode"] == d.attrs["box_mode"]
        ok = np.asarray(m["object/ok"][:])
        level = float(m.attrs["level"])
        for i in range(n):
            c, dims, R = (np.asarray(d[f"box/{f}"][i], np.float64) for f in ("center", "dims", "R"))
            for s in range(S):
                grid = np.asarray(d["sdf"][i, s], np.float32)
                err = str(m["object/error"][i * S + s])
                assert ok[i, s] == (grid.min() < level < grid.max())
                assert (err == "") == ok[i, s] and (ok[i, s] or "no surface" in err)
                v, f = _row(m, "object", i * S + s)
                assert (len(f) > 0) == ok[i, s]
                if ok[i, s]:  # inside the cube of side max(dims) x padding around the box
                    local = (v - c) @ R
                    assert np.abs(local).max() <= dims.max() * float(m.attrs["padding"]) / 2 + 1e-4
            sel = int(m["selected"][i])
            assert sel == (int(np.flatnonzero(ok[i])[0]) if ok[i].any() else -1)
        assert manifest["summary"]["samples_failed"] == int((~ok).sum())
        assert np.asarray(m["category_mean/ok"][:]).all()  # every category has a train shape in tiny
        v, f = _row(m, "category_mean", 0)
        corners = box_corners(*(np.asarray(d[f"box/{k}"][0], np.float64) for k in ("center", "dims", "R")))
        assert len(f) and np.linalg.norm(v.mean(0) - corners.mean(0)) < np.asarray(d["box/dims"][0]).max()


def test_mesh_copies_decode_boxes_with_their_units_and_frames(tiny, scored):
    _, m = tiny.artifact("mesh")
    _, d = tiny.artifact("decode")
    for f, frame in (("center", "camera"), ("dims", "box"), ("R", "box->camera")):
        np.testing.assert_array_equal(m[f"box/{f}"][:], d[f"box/{f}"][:])
        assert m[f"box/{f}"].attrs["frame"] == d[f"box/{f}"].attrs["frame"] == frame, f
        assert m[f"box/{f}"].attrs["units"] == d[f"box/{f}"].attrs["units"], f


def test_mesh_selects_the_consensus_sample_or_the_most_likely(tiny, scored):
    from hoi_pipeline.shape_prior import sdf_prior

    four = ["decode.strategy=topk", "decode.top_k=8", "decode.samples=4"]
    tiny.run("mesh", sets=four)
    tiny.run("mesh", sets=four + ["mesh.select=likely"])
    fuller = four + ["mesh.fill_weight=1000000.0"]  # the weight alone decides: the fullest grid
    tiny.run("mesh", sets=fuller)
    _, m = tiny.artifact("mesh", sets=four)
    _, likely = tiny.artifact("mesh", sets=four + ["mesh.select=likely"])
    _, full = tiny.artifact("mesh", sets=fuller)
    _, d = tiny.artifact("decode", sets=four)
    ok = np.asarray(m["object/ok"][:])
    tau, padding = float(d["sdf"].attrs["tau"]), float(m.attrs["padding"])
    for i in range(ok.shape[0]):
        dims = np.asarray(d["box/dims"][i], np.float64)
        grids = np.stack([sdf_prior.clip_to_box(np.asarray(d["sdf"][i, s], np.float32), dims, padding, tau)
                          for s in range(4)])
        want = [int(s) for s in sdf_prior.consensus_ranking(grids) if ok[i, s]]
        assert int(m["selected"][i]) == (want[0] if want else -1)
        assert int(likely["selected"][i]) == (int(np.flatnonzero(ok[i])[0]) if ok[i].any() else -1)
        want_full = [int(s) for s in sdf_prior.consensus_ranking(grids, 0.0, 1e6) if ok[i, s]]
        assert int(full["selected"][i]) == (want_full[0] if want_full else -1)
        if want_full:
            occupied = (grids < 0).reshape(4, -1).sum(1)
            assert occupied[want_full[0]] == occupied[ok[i]].max()
    assert m.attrs["select"] == "consensus" and likely.attrs["select"] == "likely"
    assert m.attrs["fill_weight"] == 0.0 and full.attrs["fill_weight"] == 1e6


def test_an_empty_sdf_is_a_recorded_failure_not_a_crash(tiny, scored):
    from hoi_pipeline.reconstruction.object_meshes import mesh_one

    empty = {"sdf": np.full((16, 16, 16), 0.1, np.float32), "centre": np.zeros(3), "dims": np.ones(3),
             "R": np.eye(3), "label": "frame 7 sample 0"}
    r = mesh_one(empty, 1.1, 0.0)
    assert not r["ok"] and r["vertices"].shape == (0, 3) and "frame 7 sample 0: no surface" in r["error"]
    r = mesh_one({**empty, "sdf": np.full((16, 16, 16), np.nan, np.float32)}, 1.1, 0.0)
    assert not r["ok"] and "NaN" in r["error"]
    # through the Runner: no decoded grid crosses level 0.5, every sample fails, score still runs
    tiny.run("score", sets=NO_SURFACE)
    manifest, m = tiny.artifact("mesh", sets=NO_SURFACE)
    assert not np.asarray(m["object/ok"][:]).any() and (np.asarray(m["selected"][:]) == -1).all()
    assert all("no surface at level 0.5" in str(e) for e in np.asarray(m["object/error"][:]).tolist())
    assert manifest["summary"]["frames_without_surface"] == 6
    s, g = tiny.artifact("score", sets=NO_SURFACE)
    s = s["summary"]
    assert s["object"]["chamfer_cm"]["failed"] == 6 and s["object"]["chamfer_cm"]["mean"] is None
    assert s["failed_frames"] == 6 and s["baselines"]["box"]["chamfer_cm"]["n"] == 6
    assert np.isnan(np.asarray(g["object/chamfer_cm"][:])).all()
    assert all("no surface" in str(e) for e in np.asarray(g["error"][:]).tolist())


def test_the_gt_shape_grid_placed_through_the_gt_box_is_the_gt_object(tiny, scored):
    """Checks the chain of conventions: SDF grid in the AABB unit cube, box = canonical AABB in
    the camera frame, placement v_cam = R v_box + centre."""
    from hoi_pipeline.evaluation import behave_protocol
    from hoi_pipeline.reconstruction.object_meshes import mesh_one

    _, data = tiny.artifact("dataset")
    _, sdf = tiny.artifact("sdf")
    g, shapes = data["test"], data["shapes"]
    voff, foff = np.asarray(shapes["vertex_offsets"][:]), np.asarray(shapes["face_offsets"][:])
    pad = float(sdf["sdf"].attrs["padding"])
    dists = []
    for i in range(g["image"].shape[0]):
        si = int(g["shape_index"][i])
        v = np.asarray(shapes["vertices"][voff[si]:voff[si + 1]], np.float64)
        gt = (v @ np.asarray(g["object_R"][i], np.float64).T + g["object_t"][i], shapes["faces"][foff[si]:foff[si + 1]])
        r = mesh_one({"sdf": sdf["sdf"][si], "centre": g["object_box_center"][i], "dims": g["object_box_dims"][i],
                      "R": g["object_box_R"][i], "label": str(i)}, pad, 0.0)
        if r["ok"]:
            dists.append(behave_protocol.mesh_distance((r["vertices"].astype(np.float64), r["faces"]), gt,
                                               np.random.default_rng(0), n=3000)["chamfer_cm"])
    # R = 16 loses thin parts (chair legs), but the median shape is a few cm off at most
    assert len(dists) >= 4 and np.median(dists) < 5.0


def test_export_writes_object_and_human_meshes_per_image(tiny, scored_predicted, tmp_path):
    import trimesh

    from stages import mesh as stage

    for sets, fmt in (((), "ply"), (PREDICTED, "obj")):
        folder = _folder(tiny, "mesh", sets=sets)
        _, m = tiny.artifact("mesh", sets=sets)
        dest = tmp_path / fmt
        count = stage.export(folder, fmt, dest, tiny.runner(sets=sets).params["mesh"])
        ok = np.asarray(m["object/ok"][:])
        failed = int((np.asarray(m["selected"][:]) < 0).sum())
        assert count == 6 + int(ok.sum()) + failed == len([f for f in dest.rglob("*") if f.is_file()])
        for i in range(6):
            human = trimesh.load(dest / f"frame_{i:04d}" / f"human.{fmt}", process=False)
            assert len(human.vertices) == 13718
            sel = int(m["selected"][i])
            assert (dest / f"frame_{i:04d}" / f"object.{fmt}").exists() == (sel >= 0)
            assert (dest / f"frame_{i:04d}" / "failed.txt").exists() == (sel < 0)
        _, data = tiny.artifact("dataset")
        _, hum = tiny.artifact("human")
        body = trimesh.load(dest / "frame_0000" / f"human.{fmt}", process=False).vertices
        expected = data["test/human_vertices"][0] if not sets else hum["vertices"][0].astype(np.float32)
        np.testing.assert_allclose(body, expected, atol=1e-5)
    with pytest.raises(PipelineError, match="ply, obj"):
        stage.export(_folder(tiny, "mesh"), "stl", tmp_path / "x", tiny.runner().params["mesh"])


def test_glb_export_writes_one_scene_per_frame_with_named_nodes(tiny, scored_predicted, tmp_path):
    import io

    import trimesh

    from stages import mesh as stage

    folder = _folder(tiny, "mesh", sets=PREDICTED)
    _, m = tiny.artifact("mesh", sets=PREDICTED)
    _, hum = tiny.artifact("human")
    assert stage.export(folder, "glb", tmp_path / "glb", tiny.runner(sets=PREDICTED).params["mesh"]) == 6
    assert sorted(f.name for f in (tmp_path / "glb").iterdir()) == [f"frame_{i:04d}.glb" for i in range(6)]
    for i in range(6):
        scene = trimesh.load(io.BytesIO((tmp_path / "glb" / f"frame_{i:04d}.glb").read_bytes()), file_type="glb")
        nodes = set(scene.graph.nodes_geometry)
        has_object = int(m["selected"][i]) >= 0
        assert nodes == {"human_reconstructed", "object_box_predicted", "camera"} | (
            {"object_reconstructed"} if has_object else set())
        body = scene.geometry["human_reconstructed"]
        assert len(body.faces) == 27420
        np.testing.assert_allclose(np.sort(body.vertices, 0), np.sort(hum["vertices"][i].astype(np.float64), 0),
                                   atol=1e-5)


# ------------------------------------------------------------------------------ score


def _summary_key(summary, dotted):
    node = summary
    for part in dotted.split("."):
        node = node[part]
    return node


KEYS = ("object.chamfer_cm.mean", "object.chamfer_cm.std", "object.chamfer_cm.vis_ge_30", "object.chamfer_cm.vis_lt_30",
        "object.fscore_5cm", "human.chamfer_cm.mean", "baselines.box.chamfer_cm.mean",
        "baselines.category_mean.chamfer_cm.mean")


def test_score_writes_summary_tables_results_and_figures(tiny, scored, scored_predicted):
    for sets, (manifest, g) in (((), scored), (PREDICTED, scored_predicted)):
        s = manifest["summary"]
        for key in KEYS:
            _summary_key(s, key)  # present (None where nothing to average, e.g. < 30% in tiny)
        assert isinstance(s["human"]["chamfer_cm"]["mean"], float)
        assert isinstance(s["baselines"]["box"]["chamfer_cm"]["mean"], float)
        assert isinstance(s["baselines"]["category_mean"]["chamfer_cm"]["mean"], float)
        assert s["box_mode"] == ("predicted" if sets else "gt") and s["n"] == 6
        folder = _folder(tiny, "score", sets=sets)
        report = (folder / "report.md").read_text()
        assert "Table 2 layout" in report and ("| GT |" in report or "| Predicted |" in report)
        assert "3D box" in report and "category mean shape" in report and "F-score" in report
        bins = s["frames_by_visibility"]
        assert bins["all"] == 6 == bins["vis_ge_30"] + bins["vis_lt_30"] and " | All (6 frames) | " in report
        row = next(line for line in report.splitlines() if " | All (6 frames) | " in line)
        n_ours = s["object"]["chamfer_cm"]["n"]  # a mean over fewer frames than the bin's says so
        assert (f"(n = {n_ours})" in row.split(" | ")[2]) == (0 < n_ours < 6)
        results = json.loads((folder / "results.json").read_text())
        assert len(results["frames"]) == 6 and results["summary"]["box_mode"] == s["box_mode"]
        figs = sorted((folder / "figures").glob("*.png"))
        assert [f.name for f in figs] == ["frame_0000.png", "frame_0005.png"]
        ch = np.asarray(g["object/chamfer_cm"][:], np.float64)
        ok = np.isfinite(ch)
        assert s["object"]["chamfer_cm"]["failed"] == int((~ok).sum())
        if ok.any():
            assert s["object"]["chamfer_cm"]["mean"] == pytest.approx(ch[ok].mean(), rel=1e-5)
    assert "oracle_chamfer_cm" in scored_predicted[0]["summary"]["object"]  # S = 2
    assert scored_predicted[0]["summary"]["object"]["chamfer_cm"]["n"] > 0  # top-k draws give surfaces


def test_score_reports_hdms_normalised_fscores_for_the_method_and_both_baselines(tiny, scored_predicted):
    from hoi_pipeline.evaluation.chamfer import NORMALISED_FSCORES

    manifest, _ = scored_predicted  # top-k draws give surfaces
    summary = manifest["summary"]
    for method in (summary["object"], summary["baselines"]["box"], summary["baselines"]["category_mean"]):
        values = [method[k] for k in NORMALISED_FSCORES]
        if method["chamfer_cm"]["n"] == 0:  # no frame scored (tiny's category means can all fail)
            assert values == [None] * 3
            continue
        assert all(0.0 <= v <= 1.0 for v in values) and values == sorted(values)  # looser thresholds count more
    assert summary["object"]["chamfer_cm"]["n"] > 0
    report = (_folder(tiny, "score", sets=PREDICTED) / "report.md").read_text()
    assert "| Methods | Object Chamfer ↓ (cm) | F-score @ 5 cm ↑ | F-score @ 1% ↑ | F-score @ 2% ↑ | F-score @ 5% ↑ |" in report


def test_score_report_export_copies_tables_results_and_figures(tiny, scored, tmp_path):
    from stages import score

    folder = _folder(tiny, "score")
    n = score.export(folder, "report", tmp_path / "out", tiny.runner().params["score"])
    got = sorted(str(p.relative_to(tmp_path / "out")) for p in (tmp_path / "out").rglob("*") if p.is_file())
    assert n == 4 and got == ["figures/frame_0000.png", "figures/frame_0005.png", "report.md", "results.json"]
    assert (tmp_path / "out/report.md").read_text() == (folder / "report.md").read_text()
    with pytest.raises(PipelineError, match="unknown export format 'pdf'"):
        score.export(folder, "pdf", tmp_path / "x", tiny.runner().params["score"])


@needs_chromium
def test_the_html_export_opens_from_disk_and_shows_a_frames_meshes(tiny, scored_predicted, tmp_path):
    """The results page of a real run (predicted boxes), opened from disk in headless chromium:
    one row per frame, a frame's 3D view drawn (both bodies and objects), no script error."""
    import cv2

    from stages import score

    folder = _folder(tiny, "score", sets=PREDICTED)
    n = score.export(folder, "html", tmp_path / "out", tiny.runner(sets=PREDICTED).params["score"])
    page = tmp_path / "out" / "index.html"
    assert n == 5 and page.is_file()
    html = page.read_text()
    frames = json.loads((folder / "results.json").read_text())["frames"]
    assert html.count("<tr data-frame=") == len(frames)
    assert body_attributes(page, "", tmp_path / "profile") == {"status": "ready", "errors": ""}
    drawn = next(i for i, f in enumerate(frames) if f["object_chamfer_cm"] is not None)
    state = body_attributes(page, f"#frame={drawn}", tmp_path / "profile")
    assert state == {"status": "rendered 4 meshes", "errors": ""}  # two bodies, two objects
    shot = cv2.imread(str(screenshot(page, f"#frame={drawn}", tmp_path / "shot.png", tmp_path / "profile")))
    view = shot[:, shot.shape[1] // 2:].astype(int)
    assert ((view.max(-1) - view.min(-1)) > 60).sum() > 500  # coloured pixels: the meshes


def test_score_box_baseline_is_the_protocol_on_the_decoded_box(tiny, scored):
    """Frame 0 recomputed by hand: GT object from the shapes table, box mesh from decode's box,
    identity alignment (box_mode=gt), 2,000 samples from the stage's seed stream."""
    from hoi_pipeline.evaluation import behave_protocol

    _, g = scored
    _, data = tiny.artifact("dataset")
    _, d = tiny.artifact("decode")
    shapes, t = data["shapes"], data["test"]
    si = int(t["shape_index"][0])
    voff, foff = np.asarray(shapes["vertex_offsets"][:]), np.asarray(shapes["face_offsets"][:])
    v = np.asarray(shapes["vertices"][voff[si]:voff[si + 1]], np.float64)
    gt = (v @ np.asarray(t["object_R"][0], np.float64).T + np.asarray(t["object_t"][0], np.float64),
          np.asarray(shapes["faces"][foff[si]:foff[si + 1]]))
    box = behave_protocol.box_mesh(*(np.asarray(d[f"box/{k}"][0], np.float64) for k in ("center", "dims", "R")))
    expected = behave_protocol.mesh_distance(box, gt, np.random.default_rng([0, 0]), None, 2000)
    assert float(g["box/chamfer_cm"][0]) == pytest.approx(expected["chamfer_cm"], rel=1e-5)
    assert float(g["box/fscore"][0]) == pytest.approx(expected["fscore"], rel=1e-5)


def test_inspect_pictures_of_the_four_stages(tiny, scored, tmp_path):
    import cv2

    from stages import decode, mesh, score, train_decoder

    runner = tiny.runner()
    for name, module in (("train_decoder", train_decoder), ("decode", decode), ("mesh", mesh), ("score", score)):
        png = tmp_path / f"{name}.png"
        module.inspect_png(_folder(tiny, name), 1, png, runner.params[name])
        pic = cv2.imread(str(png))
        assert pic is not None and pic.shape[0] > 40, name
    with pytest.raises(PipelineError, match="sample 99"):
        score.inspect_png(_folder(tiny, "score"), 99, tmp_path / "x.png", runner.params["score"])


def test_a_split_mismatch_is_refused_before_anything_runs_wrong(tiny, scored):
    with pytest.raises(PipelineError, match="detect ran on split 'test'"):
        tiny.run("decode", sets=["decode.split=val", "decode.box_mode=predicted"])


# ------------------------------------------------------------------------------ shipped weights

TRAINED = ("train_pvqvae", "train_detector", "train_category", "train_human", "train_decoder")


def test_exported_weights_carry_their_lineage_and_reproduce_the_pipeline(tiny, scored, scored_predicted, tmp_path):
    """What `make weights` and `make demo` do: export the trained models to models/ with `hoi export
    --format weights`, then run the pipeline with them installed: nothing downstream reruns."""
    from typer.testing import CliRunner

    from hoi_pipeline.cli import app
    from hoi_pipeline.engine.hashing import sha256_file
    from tests.conftest import REPO

    shipped = tmp_path / "weights"
    for stage in TRAINED:
        res = CliRunner().invoke(app, ["export", stage, str(shipped), "--format", "weights", "--profile", "tiny",
                                       "--pipeline", str(REPO / "pipeline.yaml"), "--cache", str(tiny.cache)])
        assert res.exit_code == 0, res.output
        record = json.loads((shipped / f"{stage}.json").read_text())
        assert record["sha256"] == sha256_file(shipped / f"{stage}.pt") and record["stage"] == stage
        assert record["made_by"][stage]["key"] == _key(tiny, stage)
        assert record["made_by"]["dataset"]["key"] == _key(tiny, "dataset")  # the data, however far up
        assert record["made_by"]["dataset"]["params"]["n_train"] == 20
    assert set(json.loads((shipped / "train_pvqvae.json").read_text())["made_by"]) == {"dataset", "sdf", "train_pvqvae"}
    sets = [f"{stage}.weights={shipped / stage}.pt" for stage in TRAINED] + PREDICTED
    tiny.logs.clear()
    tiny.run("score", sets=sets)
    runner = tiny.runner(sets=sets)
    for stage in TRAINED:  # installed, now or by an earlier test with the same file (the key is its content)
        state, _ = runner.artifact(stage)
        assert "installed" in runner.store.manifest(stage, state.key)["summary"], stage
        assert state.key != _key(tiny, stage)
    for stage in ("detect", "human", "decode", "mesh", "score"):
        assert any(line.startswith(f"{stage}: fresh") for line in tiny.logs), stage
    assert not any(line.startswith("encode:") for line in tiny.logs)  # installing the transformer reads no codes
    res = CliRunner().invoke(app, ["export", "train_human", str(shipped), "--format", "ply", "--profile", "tiny",
                                   "--pipeline", str(REPO / "pipeline.yaml"), "--cache", str(tiny.cache)])
    assert res.exit_code == 1 and "unknown export format 'ply'" in res.output


@pytest.mark.slow
def test_the_behave_profile_scores_a_behave_root_in_both_box_modes_with_no_other_flag(tmp_path_factory):
    """`--profile behave --set dataset.root=ROOT` alone, on a root of another writer's (SMPL-free
    bodies of 54,848 vertices, the converted fit names): every test frame, the shipped weights,
    predicted boxes, the body registered to Anny and scored against it vertex to vertex, the
    category-mean baseline named as the GT template it is there; the report's command for the
    other box mode runs as written and scores GT boxes (the registered body's joints), and
    `hoi inspect score --json` reports the human and normalised object numbers."""
    import shlex

    from typer.testing import CliRunner

    from hoi_pipeline.cli import app
    from tests.conftest import REPO, Project
    from tests.data.test_behave import write_fixture

    root = tmp_path_factory.mktemp("behave-root")
    write_fixture(root)
    sets = [f"dataset.root={root}"]
    p = Project(tmp_path_factory.mktemp("behave-profile"))
    where = ["--pipeline", str(REPO / "pipeline.yaml"), "--cache", str(p.cache)]
    res = CliRunner().invoke(app, ["run", "score", "--profile", "behave", "--set", sets[0], *where])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(app, ["inspect", "score", "--profile", "behave", "--set", sets[0], "--json", *where])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output[res.output.index("{"):])["summary"]
    assert (summary["box_mode"], summary["n"], summary["body_alignment"]) == ("predicted", 1, "registered")
    assert summary["human"]["alignment"] == "registered" and 0 < summary["human"]["pa_mpjpe_cm"] < 50
    assert np.isfinite(summary["human"]["chamfer_cm"]["mean"])
    assert all(0 <= summary["object"][f"fscore_normalised_{k}pct"] <= 1 for k in (1, 2, 5))
    assert summary["baselines"]["category_mean"]["is_gt_template"] is True
    report = (p.runner(profile="behave", sets=sets).artifact("score")[1] / "report.md").read_text()
    assert "| GT template (oracle) |" in report and "category mean shape" not in report
    assert "Body alignment: similarity Procrustes, vertex to vertex (BEHAVE protocol), onto the GT body's Anny " \
           "registration" in report
    command = f"hoi run score --profile behave --set dataset.root={root} --set decode.box_mode=gt"
    assert f"The other box mode: `{command}`" in report
    res = CliRunner().invoke(app, shlex.split(command)[1:] + where)
    assert res.exit_code == 0, res.output
    assert not any(line.startswith(("dataset: running", "human: running")) for line in res.output.splitlines())
    gt_sets = sets + ["decode.box_mode=gt"]
    manifest, _ = p.artifact("score", profile="behave", sets=gt_sets)
    gt = manifest["summary"]
    assert gt["box_mode"] == "gt" and gt["human"]["alignment"] == "registered" and np.isfinite(gt["human"]["pa_mpjpe_cm"])
    assert np.isfinite(gt["object"]["chamfer_cm"]["mean"])
    assert gt["other_box_mode_command"] == f"hoi run score --profile behave --set dataset.root={root} " \
                                           "--set decode.box_mode=predicted"


def test_the_chore_profile_scores_chores_split_with_full_masks_and_its_main_number(tmp_path_factory):
    """--profile chore with CHORE's split file: its sequences are the test split, a frame without
    k1.obj_rend_full is skipped and counted, visibility is the native masks', and the report leads
    with the frames >= 30 % visible."""
    from tests.conftest import Project
    from tests.data.test_behave import SEQ_TRAIN, write_fixture

    root = tmp_path_factory.mktemp("chore-root")
    write_fixture(root)
    split = root / "chore_test.json"
    split.write_text(json.dumps({"seqs": [f"/chore/data/sequences/{SEQ_TRAIN}"]}))  # CHORE lists paths
    sets = [f"dataset.root={root}", f"dataset.test_sequences={split}"]
    p = Project(tmp_path_factory.mktemp("chore-profile"))
    p.run("score", profile="chore", sets=sets)
    dataset, data = p.artifact("dataset", profile="chore", sets=sets)
    assert dataset["summary"]["skipped_no_full_mask"] == {"train": 1, "val": 0, "test": 0}  # the Date03 frame
    assert np.asarray(data["test/visibility"][:]).tolist() == [0.625, 0.625]  # 120 of 192 native pixels
    manifest, _ = p.artifact("score", profile="chore", sets=sets)
    assert manifest["summary"]["protocol"] == "chore" and manifest["summary"]["n"] == 2
    report = (p.runner(profile="chore", sets=sets).artifact("score")[1] / "report.md").read_text()
    assert "**CHORE protocol**: object Chamfer" in report and "over the 2 frames >= 30 % visible" in report
    assert f"`hoi run score --profile chore --set dataset.root={root} --set dataset.test_sequences={split} " \
           "--set decode.box_mode=gt`" in report  # the other box mode, with the profile and sets it was made with


def test_behave_read_data_runs_to_the_score_with_shipped_weights(tmp_path_factory):
    """A BEHAVE root (bodies of another topology, registered to Anny by the dataset stage) through
    every stage to the score with the weights under models/: the decoder takes its joint count from
    the body model, and the score aligns the Anny reconstruction to the registered body vertex to
    vertex."""
    from tests.conftest import REPO, Project
    from tests.data.test_behave import write_fixture

    root = tmp_path_factory.mktemp("behave-root")
    write_fixture(root)
    models = REPO / "models"
    sets = ["dataset.source=behave", f"dataset.root={root}", "dataset.image_width=64", "dataset.image_height=48",
            "dataset.n_train=-1", "dataset.n_val=-1", "dataset.n_test=-1", "sdf.resolution=32",
            *(f"{stage}.weights={models / stage}.pt" for stage in
              ("train_pvqvae", "train_detector", "train_category", "train_human", "train_decoder")),
            "decode.box_mode=predicted", "decode.samples=2", "score.samples=2000", "score.figures=1",
            "dataset.registration_steps=10"]
    p = Project(tmp_path_factory.mktemp("behave-score"))
    p.run("score", sets=sets)
    manifest, g = p.artifact("score", sets=sets)
    summary = manifest["summary"]
    assert summary["body_alignment"] == "registered" and summary["n"] == 1
    _, human = p.artifact("human", sets=sets)
    assert human["faces"].shape[1] == 3 and int(np.asarray(human["faces"]).max()) == human["vertices"].shape[1] - 1
    # the body was scored: the error names no alignment failure
    assert np.isfinite(g["human/chamfer_cm"][0]) and "alignment" not in str(g["error"][0])
    assert np.isfinite(g["box/chamfer_cm"][0])
    assert "Body alignment: similarity Procrustes, vertex to vertex" in \
        (p.runner(sets=sets).artifact("score")[1] / "report.md").read_text()
