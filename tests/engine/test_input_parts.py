"""INPUT_PARTS: a stage that reads some entries of an input keys on those entries only."""

import textwrap

import pytest

from hoi_pipeline.engine.config import load_pipeline, resolve_params
from hoi_pipeline.engine.errors import MissingInputError, PipelineError
from hoi_pipeline.engine.runner import Runner
from tests.engine.toy_stages import count

PIPELINE = """
cache_root: cache
stages:
  scene:
    module: tests.engine.toy_parts
    outputs: [shapes, frames]
  prior:
    module: tests.engine.toy_parts_prior
    inputs: [scene]
    outputs: [mean]
"""


@pytest.fixture
def project(tmp_path, monkeypatch):
    (tmp_path / "pipeline.yaml").write_text(textwrap.dedent(PIPELINE))
    (tmp_path / "counters").mkdir()
    monkeypatch.setenv("HOI_TEST_COUNTER_DIR", str(tmp_path / "counters"))
    return tmp_path


def _runner(root, sets=(), text=None):
    if text is not None:
        (root / "pipeline.yaml").write_text(textwrap.dedent(text))
    pipe = load_pipeline(root / "pipeline.yaml")
    return Runner(pipe, resolve_params(pipe, sets=list(sets)), log=lambda line: None)


def _states(root, sets=()):
    return {st.name: st for st in _runner(root, sets).plan()}


def test_other_frames_leave_the_shape_reader_fresh(project):
    _runner(project).run()
    prior_key = _states(project)["prior"].key
    more_frames = ["scene.n_frames=9"]
    states = _states(project, more_frames)
    assert states["scene"].status == "stale"
    _runner(project, more_frames).run()
    assert count("scene.runs", project / "counters") == 2 and count("prior.runs", project / "counters") == 1
    states = _states(project, more_frames)
    assert states["prior"].status == "fresh" and states["prior"].key == prior_key
    assert states["prior"].material["inputs"]["scene"].startswith("parts ")


def test_other_shapes_rerun_it(project):
    _runner(project).run()
    _runner(project, ["scene.n_shapes=5"]).run()
    assert count("prior.runs", project / "counters") == 2
    states = _states(project, ["scene.n_shapes=5"])
    assert states["prior"].status == "fresh"


def test_reading_an_entry_the_key_does_not_cover_is_an_error_naming_it(project):
    with pytest.raises(MissingInputError, match=r"reads 'frames/value' of 'scene', but its key covers only shapes"):
        _runner(project, ["prior.peek=true"]).run()


def test_a_declared_part_the_upstream_lacks_is_named(project):
    _runner(project).run()
    text = PIPELINE.replace("outputs: [shapes, frames]", "outputs: [frames]")
    import tests.engine.toy_parts_prior as prior

    old = prior.INPUT_PARTS
    prior.INPUT_PARTS = {"scene": ("shapes", "lights")}
    try:
        with pytest.raises(MissingInputError, match=r"stage 'prior' reads 'lights' of scene, which its artifact"):
            _runner(project, text=text).plan()
        prior.INPUT_PARTS = {"scenery": ("shapes",)}
        with pytest.raises(PipelineError, match=r"INPUT_PARTS names scenery"):
            _runner(project).plan()
    finally:
        prior.INPUT_PARTS = old


def test_a_key_made_before_the_parts_were_declared_says_so(project):
    import tests.engine.toy_parts_prior as prior

    old = prior.INPUT_PARTS
    prior.INPUT_PARTS = {}
    try:
        _runner(project).run()
    finally:
        prior.INPUT_PARTS = old
    assert _states(project)["prior"].reason == "input scene now keyed on the parts the stage reads (INPUT_PARTS)"


def test_the_folder_of_a_parts_input_is_refused_and_an_undeclared_input_is_named(tmp_path):
    from hoi_pipeline.engine.context import StageContext

    ctx = StageContext("prior", "k" * 64, {"scene": tmp_path}, tmp_path / "work", executor=None,
                       parts={"scene": ("shapes",)})
    with pytest.raises(MissingInputError, match=r"reads only shapes of 'scene' \(INPUT_PARTS\)"):
        ctx.input_dir("scene")
    with pytest.raises(MissingInputError, match=r"reads 'lights', which is not among its inputs"):
        ctx.input("lights")
