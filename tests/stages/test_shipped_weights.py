"""`--set <train stage>.weights=FILE` with weights that do not fit: the training stage refuses
them naming the file (hoi_pipeline/checkpoints.py check_fits), rather than committing an
artifact that the next stage fails to load with torch's list of mismatched tensors."""

from pathlib import Path

import pytest
import torch

from hoi_pipeline.engine.errors import PipelineError

pytestmark = pytest.mark.slow  # end to end: stages through the real Runner (make test-fast leaves it out)

MODELS = Path(__file__).resolve().parents[2] / "models"
# a config entry of each model that changes its tensors' shapes
RESHAPING = {"train_human": "width", "train_detector": "head_width", "train_category": "width",
             "train_placement": "hidden"}


@pytest.mark.parametrize("stage", sorted(RESHAPING))
def test_shipped_weights_whose_config_does_not_fit_them_are_refused(tiny, tmp_path, stage):
    ckpt = torch.load(MODELS / f"{stage}.pt", map_location="cpu", weights_only=False)
    ckpt["config"][RESHAPING[stage]] //= 2
    bad = tmp_path / f"{stage}.pt"
    torch.save(ckpt, bad)
    sets = [f"{stage}.weights={bad}"]
    with pytest.raises(PipelineError, match=rf"{bad}: its weights do not fit the {ckpt['model']} its config describes"):
        tiny.run(stage, sets=sets)
    state, folder = tiny.runner(sets=sets).artifact(stage)
    assert folder is None and state.status != "fresh"


def test_shipped_weights_with_nan_are_refused(tiny, tmp_path):
    ckpt = torch.load(MODELS / "train_category.pt", map_location="cpu", weights_only=False)
    name = next(k for k, v in ckpt["state"].items() if v.is_floating_point())
    ckpt["state"][name].view(-1)[0] = float("nan")
    bad = tmp_path / "nan.pt"
    torch.save(ckpt, bad)
    with pytest.raises(PipelineError, match=rf"{bad}: 1 weight tensor\(s\) hold NaN or inf values \(e\.g\. {name}\)"):
        tiny.run("train_category", sets=[f"train_category.weights={bad}"])


def test_a_category_head_for_another_number_of_categories_is_refused(tiny, tmp_path):
    from hoi_pipeline import checkpoints
    from hoi_pipeline.detection.category_head import CategoryHead

    ckpt = torch.load(MODELS / "train_category.pt", map_location="cpu", weights_only=False)
    config = {**ckpt["config"], "n_categories": 5}
    other = tmp_path / "five.pt"
    checkpoints.save_checkpoint(other, model="CategoryHead", config=config, state=CategoryHead(**config).state_dict(),
                                history=ckpt["history"], data=ckpt["data"])
    with pytest.raises(PipelineError, match=rf"{other}: CategoryHead for 5 categories; the detector and the dataset have 20"):
        tiny.run("train_category", sets=[f"train_category.weights={other}"])
