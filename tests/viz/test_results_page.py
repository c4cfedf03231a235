"""The results page (viz/results_page.py) in a real headless browser, and the GLB scenes it
shows (viz/scene_glb.py)."""

import io

import cv2
import numpy as np
import pytest
import trimesh

from hoi_pipeline.viz.results_page import FrameRow, markdown_to_html, results_page
from hoi_pipeline.viz.scene_glb import OPENCV_TO_GLTF, BoxPart, MeshPart, scene_glb
from tests.viz.browser import body_attributes, needs_chromium, screenshot

K = np.array([[200.0, 0, 80], [0, 200.0, 60], [0, 0, 1]])


def two_sphere_scene() -> bytes:
    sphere = trimesh.creation.icosphere(2)
    return scene_glb([MeshPart("human_reconstructed", sphere.vertices * 0.3 + [0, 0, 3], sphere.faces),
                      MeshPart("object_reconstructed", sphere.vertices * 0.2 + [0.5, 0, 3], sphere.faces),
                      MeshPart("object_gt", np.zeros((0, 3)), np.zeros((0, 3), int))],  # empty: left out
                     [BoxPart("object_box_gt", np.array([0.5, 0, 3]), np.full(3, 0.4), np.eye(3))], K, (160, 120))


def test_the_scene_has_named_nodes_in_the_camera_frame():
    scene = trimesh.load(io.BytesIO(two_sphere_scene()), file_type="glb")
    assert sorted(scene.graph.nodes_geometry) == ["camera", "human_reconstructed", "object_box_gt",
                                                  "object_reconstructed"]
    assert isinstance(scene.geometry["human_reconstructed"], trimesh.Trimesh)
    assert isinstance(scene.geometry["object_box_gt"], trimesh.path.Path3D)
    assert len(scene.geometry["object_box_gt"].vertices) == 24  # 12 edges, 2 end points each
    # a node's own coordinates are the camera frame's; its world transform is the root's turn
    transform, _ = scene.graph.get("human_reconstructed")
    np.testing.assert_allclose(transform, OPENCV_TO_GLTF)
    centre = scene.geometry["human_reconstructed"].vertices.mean(0)
    np.testing.assert_allclose(centre, [0, 0, 3], atol=1e-6)


def test_report_markdown_tables_become_html_tables_and_text_is_escaped():
    out = markdown_to_html("# Title\n\n| a | b |\n|---|:-:|\n| 1 | <x> |\n\nsee **this** and `hoi run`")
    assert "<h1>Title</h1>" in out
    assert "<table class='report'><tr><th>a</th><th>b</th></tr><tr><td>1</td><td>&lt;x&gt;</td></tr></table>" in out
    assert "<p>see <b>this</b> and <code>hoi run</code></p>" in out


def _page(tmp_path):
    picture = cv2.imencode(".png", np.full((60, 80, 3), 128, np.uint8))[1].tobytes()
    rows = [FrameRow(0, picture, {"category": "chairwood", "visibility": 0.8, "object Chamfer (cm)": 4.2},
                     two_sphere_scene()),
            FrameRow(1, picture, {"category": "stool", "visibility": 0.2, "object Chamfer (cm)": float("nan")}, None)]
    page = tmp_path / "index.html"
    page.write_text(results_page("results", "# Report\n\n| a | b |\n|---|---|\n| 1 | 2 |", rows), encoding="utf-8")
    return page


@pytest.mark.slow  # a browser starts
@needs_chromium
def test_the_page_opens_from_disk_and_draws_the_clicked_frame(tmp_path):
    page = _page(tmp_path)
    state = body_attributes(page, "", tmp_path / "profile")
    assert state == {"status": "ready", "errors": ""}
    state = body_attributes(page, "#frame=0", tmp_path / "profile")
    assert state == {"status": "rendered 2 meshes", "errors": ""}
    assert body_attributes(page, "#frame=1", tmp_path / "profile")["errors"] == ""  # no scene: said, not an error

    shot = cv2.imread(str(screenshot(page, "#frame=0", tmp_path / "shot.png", tmp_path / "profile")))
    view = shot[:, shot.shape[1] // 2:].astype(int)  # the 3D view is the right half
    saturation = view.max(-1) - view.min(-1)
    # the page and the canvas background are grey-white, the text black: colour is the meshes
    assert (saturation > 60).sum() > 2000
