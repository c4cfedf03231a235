"""Param values a stage refuses are refused before any stage runs, by a dry run too, with a
message naming the key: through the real Runner on the real pipeline.yaml tiny profile."""

import re

import pytest

from hoi_pipeline.engine.errors import ConfigError
from tests.conftest import Project

BAD = [
    ("mesh.split=bogus", "mesh.split: 'bogus' is not one of train, val, test"),
    ("mesh.select=bogus", "mesh.select: 'bogus' is not one of consensus, likely"),
    ("mesh.fill_weight=-1", "mesh.fill_weight: -1.0 is below its minimum 0.0"),
    ("score.split=bogus", "score.split: 'bogus' is not one of train, val, test"),
    ("score.samples=0", "score.samples: 0 is below its minimum 100"),
    ("score.fscore_threshold=-1", "score.fscore_threshold: -1.0 must be > 0"),
    ("score.fscore_threshold=0", "score.fscore_threshold: 0.0 must be > 0"),
    ("score.figures=-2", "score.figures: -2 is below its minimum 0"),
    ("score.figure_size=0", "score.figure_size: 0 is below its minimum 1"),
    ("score.seed=-1", "score.seed: -1 is below its minimum 0"),
    ("encode.chamfer_samples=0", "encode.chamfer_samples: 0 is below its minimum 1"),
    ("encode.seed=-1", "encode.seed: -1 is below its minimum 0"),
    ("encode.threads=-1", "encode.threads: -1 is below its minimum 0"),
    ("train_category.epochs=0", "train_category.epochs: 0 is below its minimum 1"),
    ("train_category.width=0", "train_category.width: 0 is below its minimum 1"),
    ("train_category.crop_size=7", "train_category.crop_size: 7 is below its minimum 8"),
    ("train_category.batch_size=1", "train_category.batch_size: 1 is below its minimum 2"),
    ("train_category.weight_decay=-0.1", "train_category.weight_decay: -0.1 is below its minimum 0.0"),
    ("train_category.seed=-1", "train_category.seed: -1 is below its minimum 0"),
    ("train_category.context=0", "train_category.context: 0.0 must be > 0"),
    ("train_category.dropout=1", "train_category.dropout: 1.0 is not in [0, 1)"),
    ("train_category.lr=0", "train_category.lr: 0.0 must be > 0"),
    ("train_placement.anchor_shift=3", "train_placement.anchor_shift: 3.0 is not in [0, 1]"),
    ("train_placement.val_fraction=1", "train_placement.val_fraction: 1.0 is not in (0, 1)"),
    ("train_placement.dropout=-0.1", "train_placement.dropout: -0.1 is not in [0, 1)"),
    ("train_placement.lr=-1", "train_placement.lr: -1.0 must be > 0"),
    ("train_placement.epochs=0", "train_placement.epochs: 0 is below its minimum 1"),
    ("train_placement.batch_size=0", "train_placement.batch_size: 0 is below its minimum 1"),
    ("train_placement.hidden=0", "train_placement.hidden: 0 is below its minimum 1"),
    ("train_placement.members=0", "train_placement.members: 0 is below its minimum 1"),
    ("train_placement.dims_members=-1", "train_placement.dims_members: -1 is below its minimum 0"),
    ("train_placement.rotation_members=-1", "train_placement.rotation_members: -1 is below its minimum 0"),
    ("train_placement.eval_every=0", "train_placement.eval_every: 0 is below its minimum 1"),
    ("train_placement.weight_decay=-1", "train_placement.weight_decay: -1.0 is below its minimum 0.0"),
    ("train_placement.seed=-1", "train_placement.seed: -1 is below its minimum 0"),
]


@pytest.mark.parametrize("dry_run", [True, False], ids=["dry-run", "run"])
@pytest.mark.parametrize("setting, message", BAD, ids=[s for s, _ in BAD])
def test_a_bad_value_is_refused_naming_its_key_before_any_stage_runs(tmp_path, setting, message, dry_run):
    project = Project(tmp_path)
    with pytest.raises(ConfigError, match=re.escape(message)):
        project.runner(sets=[setting]).run([setting.split(".")[0]], dry_run=dry_run)
    assert not any(": running" in line for line in project.logs), project.logs
