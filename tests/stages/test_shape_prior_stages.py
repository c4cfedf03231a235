"""sdf -> train_pvqvae -> encode through the real Runner, on the tiny profile's params of the real
pipeline.yaml, fed by a test-only `dataset` stage (this module) that writes a few primitive
shapes in the dataset's shapes layout (plus an empty and a degenerate mesh)."""

from __future__ import annotations

import json
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml

from hoi_pipeline.data.tables import mesh_row

pytestmark = pytest.mark.slow  # end to end: stages through the real Runner (make test-fast leaves it out)

REPO = Path(__file__).resolve().parents[2]
VERSION = 1
# (kind, split): split 0 train, 1 val, 2 test, 3 extra corpus
SHAPES = [("box", 0), ("sphere", 0), ("cylinder", 0), ("open_box", 0), ("box", 0), ("sphere", 0),
          ("cylinder", 0), ("box", 0), ("sphere", 3), ("box", 1), ("sphere", 1),
          ("box", 2), ("sphere", 2), ("empty", 2), ("cylinder", 2), ("degenerate", 0)]
TEST_ROWS = [i for i, (_, s) in enumerate(SHAPES) if s == 2]
EMPTY, DEGENERATE = 13, 15


@dataclass(frozen=True)
class Params:
    seed: int = 0


def _mesh(kind: str, rng: np.random.Generator):
    import trimesh

    if kind == "box":
        m = trimesh.creation.box(extents=rng.uniform(0.1, 0.6, 3))
    elif kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=3, radius=rng.uniform(0.1, 0.3))
    elif kind == "cylinder":
        m = trimesh.creation.cylinder(radius=rng.uniform(0.05, 0.2), height=rng.uniform(0.2, 0.6), sections=24)
    elif kind == "open_box":
        b = trimesh.creation.box(extents=(0.4, 0.3, 0.3))
        m = trimesh.Trimesh(b.vertices, b.faces[b.face_normals[:, 2] < 0.5], process=False)
    elif kind == "empty":
        return np.zeros((0, 3)), np.zeros((0, 3), int)
    else:  # degenerate: collinear vertices
        return np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float), np.array([[0, 1, 2]])
    v = m.vertices - m.bounds.mean(0)  # AABB-centred, as the dataset's canonical frame
    return v, m.faces


def run(ctx, p: Params) -> dict:
    rng = np.random.default_rng(p.seed)
    meshes = [_mesh(kind, rng) for kind, _ in SHAPES]
    voff = np.concatenate([[0], np.cumsum([len(v) for v, _ in meshes])]).astype(np.int64)
    foff = np.concatenate([[0], np.cumsum([len(f) for _, f in meshes])]).astype(np.int64)
    ctx.array("shapes/vertices", (voff[-1], 3), "float32")[:] = np.concatenate([v for v, _ in meshes])
    ctx.array("shapes/faces", (foff[-1], 3), "int32")[:] = np.concatenate([f for _, f in meshes])
    ctx.array("shapes/vertex_offsets", voff.shape, "int64")[:] = voff
    ctx.array("shapes/face_offsets", foff.shape, "int64")[:] = foff
    ctx.array("shapes/category", (len(SHAPES),), "int16")[:] = np.arange(len(SHAPES)) % 20
    ctx.array("shapes/split", (len(SHAPES),), "int8")[:] = [s for _, s in SHAPES]
    ids = ctx.output().create_array("shapes/shape_id", shape=(len(SHAPES),), dtype=str)
    ids[:] = np.array([f"{kind}/{i:02d}" for i, (kind, _) in enumerate(SHAPES)])
    return {"shapes": len(SHAPES)}


def _tiny_profile() -> dict:
    doc = yaml.safe_load((REPO / "pipeline.yaml").read_text())
    tiny = doc["profiles"]["tiny"]
    return {s: tiny.get(s, {}) for s in ("sdf", "train_pvqvae", "encode")}


class Project:
    def __init__(self, root: Path):
        self.root = root
        self.yaml = root / "pipeline.yaml"
        profile = json.dumps(_tiny_profile())
        self.yaml.write_text(textwrap.dedent(f"""
            cache_root: cache
            stages:
              dataset: {{module: tests.stages.test_shape_prior_stages, outputs: [shapes]}}
              sdf: {{module: stages.sdf, inputs: [dataset], outputs: [sdf, ok, error, mesh]}}
              train_pvqvae: {{module: stages.train_pvqvae, inputs: [sdf], outputs: [pvqvae.pt, history]}}
              encode: {{module: stages.encode, inputs: [sdf, train_pvqvae], outputs: [codes, iou, chamfer_cm]}}
            profiles:
              tiny: {profile}
            """))
        self.logs: list[str] = []

    def runner(self, sets=()):
        from hoi_pipeline.engine.config import load_pipeline, resolve_params
        from hoi_pipeline.engine.runner import Runner

        pipe = load_pipeline(self.yaml)
        return Runner(pipe, resolve_params(pipe, profile="tiny", sets=sets), log=self.logs.append)

    def folder(self, stage, sets=()):
        state, folder = self.runner(sets).artifact(stage)
        assert folder is not None, state.reason
        return folder

    def group(self, stage, sets=()):
        import zarr

        return zarr.open_group(str(self.folder(stage, sets) / "data.zarr"), mode="r")

    def manifest(self, stage, sets=()):
        return json.loads((self.folder(stage, sets) / "manifest.json").read_text())


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    import torch

    torch.set_num_threads(1)
    pr = Project(tmp_path_factory.mktemp("shape-prior"))
    pr.runner().run(["encode"])
    return pr


def test_sdf_grids_errors_and_mesh_copy(project):
    g = project.group("sdf")
    n, r = len(SHAPES), 16
    assert g["sdf"].shape == (n, r, r, r) and g["sdf"].dtype == np.float16
    ok = np.asarray(g["ok"][:])
    assert not ok[EMPTY] and not ok[DEGENERATE] and ok.sum() == n - 2
    errors = np.array([str(x) for x in np.asarray(g["error"][:]).tolist()])
    assert "EmptyMeshError" in errors[EMPTY] and "empty/13" in errors[EMPTY]
    assert "DegenerateMeshError" in errors[DEGENERATE]
    assert all(e == "" for e in errors[ok])
    assert np.isnan(np.asarray(g["sdf"][EMPTY], np.float32)).all()
    attrs = dict(g["sdf"].attrs)
    tau, padding = attrs["tau"], attrs["padding"]
    # The sphere (row 1): within half a voxel (+ float16) of the closed form, radius 0.5 normalised.
    from hoi_pipeline.shape_prior.sdf_prior import normalised_grid

    pts = normalised_grid(r, padding).points()
    analytic = np.clip(np.linalg.norm(pts, axis=-1) - 0.5, -tau, tau)
    assert np.abs(np.asarray(g["sdf"][1], np.float32) - analytic).max() <= padding / r / 2 + 1e-3
    # Open-topped box (row 3): its cavity is inside.
    assert np.asarray(g["sdf"][3], np.float32)[r // 2, r // 2, r // 2] < 0
    assert g["has_surface"][1] and not g["has_surface"][EMPTY]
    d = project.group("dataset")
    np.testing.assert_array_equal(g["mesh/vertices"][:], d["shapes/vertices"][:])
    np.testing.assert_array_equal(g["split"][:], d["shapes/split"][:])
    s = project.manifest("sdf")["summary"]
    assert s["ok"] == n - 2 and s["failed"] == 2 and len(s["errors"]) == 2


def test_sdf_picture_shows_the_slices_of_the_chosen_shape(project, tmp_path):
    import cv2

    from hoi_pipeline.engine.errors import PipelineError
    from stages import sdf

    params = project.runner().params["sdf"]
    png = tmp_path / "slices.png"
    sdf.inspect_png(project.folder("sdf"), 1, png, params)  # row 1: the sphere
    pic = cv2.imread(str(png))[..., ::-1]
    body = pic[18:, :192]  # the top view below the caption line
    centre, corner = body[96, 96].astype(int), body[182, 182].astype(int)
    assert centre[2] > centre[0] + 100 and corner[0] > corner[2] + 100  # blue inside, red outside
    assert (body.sum(-1) == 0).sum() > 100  # the zero level drawn in black
    sdf.inspect_png(project.folder("sdf"), 0, png, params, split="val")  # the val split's first shape
    with pytest.raises(PipelineError, match=r"sdf: sample 13 has no grid \(shape 13 \(empty/13\): EmptyMeshError"):
        sdf.inspect_png(project.folder("sdf"), EMPTY, png, params)
    with pytest.raises(PipelineError, match=r"sdf: no sample 2 in split val \(2 shapes\)"):
        sdf.inspect_png(project.folder("sdf"), 2, png, params, split="val")
    with pytest.raises(PipelineError, match=r"sdf: unknown split 'bogus'; valid: train, val, test, extra"):
        sdf.inspect_png(project.folder("sdf"), 0, png, params, split="bogus")


def test_a_grid_with_non_finite_values_is_a_failed_shape_not_an_ok_one(monkeypatch):
    import trimesh

    import hoi_pipeline.shape_prior.sdf_prior as shape_prior
    from stages.sdf import compute_one

    real = shape_prior.mesh_to_sdf_grid

    def with_a_nan(*args):
        grid = real(*args)
        grid.sdf[0, 0, 0] = np.nan  # what a numerical failure of the SDF would leave
        return grid

    monkeypatch.setattr(shape_prior, "mesh_to_sdf_grid", with_a_nan)
    box = trimesh.creation.box((0.4, 0.3, 0.2))
    out = compute_one({"vertices": box.vertices, "faces": box.faces, "index": 4, "shape_id": "boxsmall/train/0000"},
                      16, 1.1, 0.1)
    assert not out["ok"] and "boxsmall/train/0000" in out["error"] and "1 non-finite SDF value(s)" in out["error"]


def test_train_pvqvae_checkpoint_and_history(project):
    from hoi_pipeline import checkpoints
    from hoi_pipeline.shape_prior import sdf_prior

    ckpt = checkpoints.load_checkpoint(project.folder("train_pvqvae") / "pvqvae.pt", "PVQVAE")
    tiny = _tiny_profile()["train_pvqvae"]
    assert ckpt["config"]["resolution"] == 16 and ckpt["config"]["n_codes"] == tiny["n_codes"]
    assert ckpt["data"]["train_shapes"] == 9  # train + extra, the degenerate one left out
    assert ckpt["data"]["val_shapes"] == 2
    sdf_prior.load_model(ckpt)
    h = project.group("train_pvqvae")
    loss = np.asarray(h["history/recon"][:])
    assert loss[-1] < loss[0]
    assert h["history/val_iou"].shape[0] >= 1
    assert not list(project.folder("train_pvqvae").rglob("resume.pt"))  # the scratch state went at commit


def test_train_pvqvae_on_two_threads_gives_the_same_weights_twice(tmp_path):
    import torch

    own = Project(tmp_path)  # not the module's project: retraining would make its encode stale

    def weights():
        own.runner(sets=["train_pvqvae.threads=2"]).run(["train_pvqvae"], force=["train_pvqvae"])
        state = torch.load(own.folder("train_pvqvae") / "pvqvae.pt", weights_only=False)["state"]
        return {k: v.clone() for k, v in state.items()}

    try:
        first, second = weights(), weights()
    finally:
        torch.set_num_threads(1)  # as the module's fixture left it
    assert first.keys() == second.keys()
    assert all(torch.equal(first[k], second[k]) for k in first)  # the indexed gathers' backward in a fixed order


def test_encode_codes_metrics_and_summary(project):
    g = project.group("encode")
    n_codes = _tiny_profile()["train_pvqvae"]["n_codes"]
    codes = np.asarray(g["codes"][:])
    assert codes.shape == (len(SHAPES), 8, 8, 8) and codes.dtype == np.int16
    ok = np.asarray(project.group("sdf")["ok"][:])
    assert (codes[~ok] == -1).all() and codes[ok].min() >= 0 and codes[ok].max() < n_codes
    iou, ch = np.asarray(g["iou"][:]), np.asarray(g["chamfer_cm"][:])
    assert np.isnan(iou[EMPTY]) and np.isnan(ch[EMPTY])
    assert "no SDF grid" in str(g["error"][EMPTY])
    assert np.isfinite(iou[ok]).all() and ((iou[ok] >= 0) & (iou[ok] <= 1)).all()
    s = project.manifest("encode")["summary"]
    for key in ("iou_mean", "chamfer_cm_mean", "codes_used", "codebook_size", "perplexity"):
        assert key in s, key
    test_ok = [i for i in TEST_ROWS if ok[i]]
    assert s["n"] == len(TEST_ROWS) and s["n_failed"] == 1 and s["codebook_size"] == n_codes
    assert s["iou_mean"] == pytest.approx(float(np.nanmean(iou[test_ok])), rel=1e-5)
    assert s["codes_used"] == len(np.unique(codes[test_ok]))
    assert 1.0 <= s["perplexity"] <= s["codes_used"]
    assert set(s["splits"]) == {"train", "val", "test", "extra"}


def test_codes_decode_back_to_the_measured_reconstruction(project):
    """codes_to_sdf on the stored codes reproduces the IoU that encode recorded."""
    from hoi_pipeline.shape_prior import sdf_prior
    from stages.encode import load_pvqvae

    model, _ = load_pvqvae(project.folder("train_pvqvae"))
    codes = np.asarray(project.group("encode")["codes"][1:2])
    rec = sdf_prior.codes_to_sdf(model, codes)
    gt = np.asarray(project.group("sdf")["sdf"][1], np.float32)
    assert sdf_prior.occupancy_iou(rec[0], gt) == pytest.approx(float(project.group("encode")["iou"][1]), abs=1e-6)


def test_rerun_is_fresh_and_unhashed_params_do_not_rerun(project):
    project.logs.clear()
    project.runner(sets=["encode.batch=3", "encode.chunk_size=2", "train_pvqvae.threads=1",
                         "sdf.chunk_size=5", "train_pvqvae.device=cpu"]).run(["encode"])
    assert all(": fresh, skipped" in line for line in project.logs), project.logs


def _autosdf_loader(dataroot, phase):
    """What AutoSDF's datasets/snet_dataset.py does: info.json's categories, each one's file list,
    each model's h5 as (1, 64^3)-shaped pc_sdf_sample viewed [z, y, x] (here at its size)."""
    import h5py

    info = json.loads((dataroot / "ShapeNet" / "info.json").read_text())
    out = {}
    for cat in info["all_cats"]:
        synset = info["cats"][cat]
        lst = dataroot / "ShapeNet" / "filelists" / f"{synset}_{phase}.lst"
        if not lst.exists():
            continue
        for model_id in lst.read_text().splitlines():
            path = dataroot / "ShapeNet" / "SDF_v1_64" / synset / model_id / "ori_sample_grid.h5"
            with h5py.File(path, "r") as f:
                sample = f["pc_sdf_sample"][:].astype(np.float32)
                r = round(len(sample) ** (1 / 3))
                out[model_id] = (sample.reshape(1, r, r, r), f["norm_params"][:], f["sdf_params"][:])
    return out


def test_export_autosdf_h5(project, tmp_path):
    from stages import sdf

    runner = project.runner()
    n = sdf.export(project.folder("sdf"), "autosdf-h5", tmp_path, runner.params["sdf"])
    files = sorted(tmp_path.rglob("ori_sample_grid.h5"))
    assert len(files) == len(SHAPES) - 2  # the empty and the degenerate shape have no grid
    assert n == len(files) + 1 + len(list((tmp_path / "ShapeNet" / "filelists").iterdir()))  # + info.json
    g = project.group("sdf")
    read = {**_autosdf_loader(tmp_path, "train"), **_autosdf_loader(tmp_path, "val"), **_autosdf_loader(tmp_path, "test")}
    assert len(read) == len(files)
    grid, norm, params = read["sphere_01"]
    assert grid.shape == (1, 16, 16, 16) and grid.dtype == np.float32
    np.testing.assert_array_equal(grid[0].transpose(2, 1, 0), np.asarray(g["sdf"][1], np.float32))  # [z, y, x]
    np.testing.assert_allclose(norm[:3], g["centre"][1], atol=1e-6)
    assert norm[3] == pytest.approx(float(g["scale"][1]), rel=1e-6)
    h = 1.1 / 16
    np.testing.assert_allclose(params, [-0.55 + h / 2] * 3 + [0.55 - h / 2] * 3, atol=1e-6)
    from hoi_pipeline.engine.errors import PipelineError

    with pytest.raises(PipelineError, match="autosdf-h5"):
        sdf.export(project.folder("sdf"), "npz", tmp_path, runner.params["sdf"])


def test_export_in_autosdfs_own_normalisation_reads_as_its_loader_expects(project, tmp_path):
    """--format autosdf: 64^3 in AutoSDF's unit sphere. A sphere of radius r becomes the unit
    sphere (sdf = |p| - 1), and an elongated box's long side lies along x of [z, y, x]."""
    from stages import sdf

    sdf.export(project.folder("sdf"), "autosdf", tmp_path, project.runner().params["sdf"])
    read = {**_autosdf_loader(tmp_path, "train"), **_autosdf_loader(tmp_path, "val"), **_autosdf_loader(tmp_path, "test")}
    grid, norm, params = read["sphere_01"]
    assert grid.shape == (1, 64, 64, 64)
    np.testing.assert_allclose(params, [-1, -1, -1, 1, 1, 1])
    axis = np.linspace(-1, 1, 64)
    z, y, x = np.meshgrid(axis, axis, axis, indexing="ij")
    np.testing.assert_allclose(grid[0], np.sqrt(x ** 2 + y ** 2 + z ** 2) - 1.0, atol=0.03)  # the icosphere's facets
    g = project.group("sdf")
    radius = float(np.abs(mesh_row(g, "mesh", 1)[0]).max())
    assert norm[3] == pytest.approx(radius, rel=0.02) and np.abs(norm[:3]).max() < 0.01 * radius
    # a box's signed distance along each axis through the centre: the zero crossing is farthest
    # out along the box's longest side, whatever axis the file order puts it on
    box = next(k for k in read if k.startswith("box_"))
    v = mesh_row(g, "mesh", int(box.split("_")[1]))[0]
    longest = int(np.argmax(v.max(0) - v.min(0)))  # 0 = x
    b = read[box][0][0]
    lines = {0: b[32, 32, :], 1: b[32, :, 32], 2: b[:, 32, 32]}  # x, y, z of [z, y, x]
    inside = {a: int((line < 0).sum()) for a, line in lines.items()}
    assert max(inside, key=inside.get) == longest


def test_inspect_picture_and_cli_summary(project, tmp_path):
    import cv2
    from typer.testing import CliRunner

    from hoi_pipeline.cli import app
    from hoi_pipeline.engine.errors import PipelineError
    from stages import encode

    runner = project.runner()
    png = tmp_path / "e.png"
    encode.inspect_png(project.folder("encode"), 1, png, runner.params["encode"])
    pic = cv2.imread(str(png))
    assert pic.shape[0] == 256 and pic.shape[1] > 2 * 256
    # GT and reconstruction panels both show an object (not just background).
    assert (pic[:, :256] < 250).any() and (pic[:, 256:512] < 250).any()
    encode.inspect_png(project.folder("encode"), 0, png, runner.params["encode"], split="test")
    with pytest.raises(PipelineError, match="no codes"):
        encode.inspect_png(project.folder("encode"), EMPTY, png, runner.params["encode"])
    with pytest.raises(PipelineError, match="no sample 99"):
        encode.inspect_png(project.folder("encode"), 99, png, runner.params["encode"])
    res = CliRunner().invoke(app, ["inspect", "encode", "--profile", "tiny", "--json",
                                   "--pipeline", str(project.yaml)])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)["summary"]
    assert {"iou_mean", "chamfer_cm_mean", "codes_used", "codebook_size", "perplexity"} <= set(summary)


def test_a_killed_encode_resumes_to_the_same_arrays_errors_included(project, tmp_path, monkeypatch):
    """Errors written by the chunks that finished before a kill survive the rerun (the run used to
    reset the error array and only the rerun chunks wrote theirs back)."""
    import shutil

    import stages.encode as encode
    from hoi_pipeline.engine.errors import PipelineError

    own = Project(tmp_path)
    for stage in ("dataset", "sdf", "train_pvqvae"):
        shutil.copytree(project.root / "cache" / stage, tmp_path / "cache" / stage)
    real = encode.metrics_one

    def marked(item, **kw):  # a metric error in the first chunk, as "no surface" would be
        m = real(item, **kw)
        return {**m, "error": "shape 1: marked"} if item["index"] == 1 else m

    def killed(item, **kw):
        if item["index"] >= 9:
            raise RuntimeError("killed")
        return marked(item, **kw)

    sets = ["encode.chunk_size=2"]  # unhashed: the module project's key
    monkeypatch.setattr(encode, "metrics_one", killed)
    with pytest.raises(PipelineError, match="killed"):
        own.runner(sets).run(["encode"])
    monkeypatch.setattr(encode, "metrics_one", marked)
    own.runner(sets).run(["encode"])
    assert any("already done" in line for line in own.logs), own.logs
    resumed, straight = own.group("encode"), project.group("encode")
    expected = [str(e) for e in straight["error"][:]]
    expected[1] = "shape 1: marked"
    assert [str(e) for e in resumed["error"][:]] == expected
    for name in ("codes", "iou", "chamfer_cm"):
        np.testing.assert_array_equal(np.asarray(resumed[name][:]), np.asarray(straight[name][:]))
