"""The demo's results page as `make demo` writes it (hoi export score --format html on the demo
profile: the shipped weights, predicted boxes), on four test frames, opened from disk in a real
headless browser: a frame's 3D view shows the meshes and the page logs no error."""

import cv2
import pytest

from tests.viz.browser import body_attributes, needs_chromium, screenshot

pytestmark = pytest.mark.slow  # the demo profile's stages on four frames


@needs_chromium
def test_the_demo_page_shows_a_frames_meshes_in_3d(tmp_path):
    from stages import score
    from tests.conftest import Project

    sets = ["dataset.n_test=4", "dataset.shapes_per_category=1"]  # the demo, on fewer frames and shapes
    project = Project(tmp_path / "cache")
    project.run("score", profile="demo", sets=sets)
    _, folder = project.runner(profile="demo", sets=sets).artifact("score")
    assert score.export(folder, "html", tmp_path / "demo", project.runner(profile="demo", sets=sets).params["score"]) > 3
    page = tmp_path / "demo" / "index.html"
    assert page.read_text().count("<tr data-frame=") == 4
    assert body_attributes(page, "#frame=0", tmp_path / "profile") == {"status": "rendered 4 meshes", "errors": ""}
    shot = cv2.imread(str(screenshot(page, "#frame=0", tmp_path / "shot.png", tmp_path / "profile")))
    view = shot[:, shot.shape[1] // 2:].astype(int)
    assert ((view.max(-1) - view.min(-1)) > 60).sum() > 2000  # coloured pixels: the bodies and the objects
