"""The photos profile end to end through the command line: a folder of three JPEGs without
intrinsics, the shipped weights, detect -> human -> decode -> mesh, a GLB scene per photo; score
says in one line that photos carry no ground truth."""

import io
import subprocess
import sys

import cv2
import numpy as np
import pytest
import trimesh

from tests.conftest import REPO

pytestmark = pytest.mark.slow  # the shipped networks on three photos through the real Runner


def _hoi(*args, cache):
    return subprocess.run([sys.executable, "-m", "hoi_pipeline.cli", *args, "--pipeline", str(REPO / "pipeline.yaml"),
                           "--cache", str(cache)], capture_output=True, text=True, cwd=REPO, timeout=900)


def test_three_photos_give_three_scenes_with_a_body_and_an_object(tiny, tmp_path):
    tiny.run("dataset")
    _, data = tiny.artifact("dataset")
    photos = tmp_path / "photos"
    photos.mkdir()
    for i in range(3):  # the tiny test frames, enlarged to a photo's size and saved without EXIF
        image = cv2.resize(np.asarray(data["test/image"][i]), (800, 600), interpolation=cv2.INTER_CUBIC)
        assert cv2.imwrite(str(photos / f"IMG_{i:04d}.jpg"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    root = [f"dataset.root={photos}"]
    cache = tmp_path / "cache"
    run = _hoi("run", "mesh", "--profile", "photos", "--set", *root, cache=cache)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]

    export = _hoi("export", "mesh", str(tmp_path / "glb"), "--format", "glb", "--profile", "photos", "--set", *root,
                  cache=cache)
    assert export.returncode == 0, export.stderr[-3000:]
    scenes = sorted((tmp_path / "glb").glob("*.glb"))
    assert [s.name for s in scenes] == ["frame_0000.glb", "frame_0001.glb", "frame_0002.glb"]
    for path in scenes:
        scene = trimesh.load(io.BytesIO(path.read_bytes()), file_type="glb")
        assert {"human_reconstructed", "object_reconstructed"} <= set(scene.graph.nodes_geometry), path
        body = scene.geometry["human_reconstructed"]
        assert len(body.vertices) == 13718 and 0.5 < np.median(body.vertices[:, 2]) < 20  # in front of the camera

    status = _hoi("inspect", "dataset", "--json", "--profile", "photos", "--set", *root, cache=cache)
    assert '"default": 3' in status.stdout  # no intrinsics.json, no EXIF: the documented default focal length
    score = _hoi("run", "score", "--profile", "photos", "--set", *root, cache=cache)
    assert score.returncode != 0
    assert score.stderr.strip().splitlines()[-1] == (
        "error: score: split 'test' has no ground truth to score against (photos carry none); its reconstructions "
        "are mesh's: hoi export mesh DEST --format glb")
