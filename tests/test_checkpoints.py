"""hoi_pipeline/checkpoints.py: a damaged, hand-made or mismatched checkpoint is refused with
an error naming the file, before a stage installs it or builds a model from it."""

import re

import pytest
import torch
from torch import nn

from hoi_pipeline import checkpoints
from hoi_pipeline.engine.errors import MissingInputError


def _linear(cfg):
    return nn.Linear(**cfg)


def _save(path, config=None, state=None, drop=()):
    config = config or {"in_features": 3, "out_features": 2}
    state = state if state is not None else nn.Linear(3, 2).state_dict()
    checkpoints.save_checkpoint(path, model="Linear", config=config, state=state, history={}, data={})
    if drop:
        ckpt = torch.load(path, weights_only=False)
        for part in drop:
            del ckpt[part]
        torch.save(ckpt, path)
    return path


def test_a_good_checkpoint_is_installed(tmp_path):
    src = _save(tmp_path / "w.pt")
    ckpt = checkpoints.install_weights(src, tmp_path / "out.pt", "Linear", _linear)
    assert ckpt["config"]["out_features"] == 2
    assert (tmp_path / "out.pt").read_bytes() == src.read_bytes()


def test_a_folder_is_not_called_missing(tmp_path):
    with pytest.raises(MissingInputError, match=r"is a folder, not a checkpoint file"):
        checkpoints.load_checkpoint(tmp_path)


@pytest.mark.parametrize("part", ["history", "state", "config", "data"])
def test_a_checkpoint_without_one_of_its_parts_is_refused(tmp_path, part):
    src = _save(tmp_path / "w.pt", drop=[part])
    with pytest.raises(MissingInputError, match=rf"w\.pt: .*without its '{part}'"):
        checkpoints.load_checkpoint(src, "Linear")


class _RunsOnLoad:
    """Unpickling this calls a function: what a malicious weights file would do."""

    def __reduce__(self):
        return (print, ("code ran on load",))


def test_a_checkpoint_that_would_run_code_on_load_is_refused_unrun(tmp_path, capsys):
    path = tmp_path / "w.pt"
    torch.save({"format": checkpoints.FORMAT, "model": "Linear", "config": {}, "state": {}, "history": {},
                "data": {"payload": _RunsOnLoad()}}, path)
    with pytest.raises(MissingInputError, match=r"w\.pt: not a readable checkpoint \(it asks to run code on load "
                                                r"\(Unsupported global: GLOBAL print .*\), which is refused\)$") as e:
        checkpoints.load_checkpoint(path, "Linear")
    assert "code ran on load" not in capsys.readouterr().out
    assert "weights_only" not in str(e.value)  # torch's advice to load it anyway is not passed on


@pytest.mark.parametrize("content", [b"\x80\x02garbage" * 40, b'{"a": 1}\n', b""])
def test_a_file_torch_did_not_write_is_refused_in_one_line(tmp_path, content):
    path = tmp_path / "w.pt"
    path.write_bytes(content)
    with pytest.raises(MissingInputError, match=r"w\.pt: not a readable checkpoint \(") as e:
        checkpoints.load_checkpoint(path, "Linear")
    assert "\n" not in str(e.value) and "weights_only" not in str(e.value)


def test_nan_weights_are_refused(tmp_path):
    state = nn.Linear(3, 2).state_dict()
    state["bias"][1] = float("nan")
    src = _save(tmp_path / "w.pt", state=state)
    with pytest.raises(MissingInputError, match=r"w\.pt: 1 weight tensor\(s\) hold NaN or inf values \(e\.g\. bias\)"):
        checkpoints.install_weights(src, tmp_path / "out.pt", "Linear", _linear)
    assert not (tmp_path / "out.pt").exists()


def test_weights_that_do_not_fit_their_config_are_refused_before_they_are_installed(tmp_path):
    src = _save(tmp_path / "w.pt", config={"in_features": 4, "out_features": 2})
    with pytest.raises(MissingInputError, match=r"w\.pt: its weights do not fit the Linear its config describes "
                                                r"\(1 tensor\(s\) of another shape, e\.g\. weight is \(2, 3\), the model's \(2, 4\)\)"):
        checkpoints.install_weights(src, tmp_path / "out.pt", "Linear", _linear)
    assert not (tmp_path / "out.pt").exists()


def test_missing_and_unexpected_tensors_are_named(tmp_path):
    state = nn.Linear(3, 2).state_dict()
    state["extra"] = state.pop("bias")
    src = _save(tmp_path / "w.pt", state=state)
    with pytest.raises(MissingInputError, match=r"1 missing, e\.g\. bias; 1 unexpected, e\.g\. extra"):
        checkpoints.install_weights(src, tmp_path / "out.pt", "Linear", _linear)


def test_a_config_the_model_does_not_take_is_refused(tmp_path):
    src = _save(tmp_path / "w.pt", config={"in_features": 3, "out_features": 2, "bogus": 1})
    with pytest.raises(MissingInputError, match=r"w\.pt: its config does not make a Linear \(TypeError: "):
        checkpoints.install_weights(src, tmp_path / "out.pt", "Linear", _linear)


def test_checking_the_fit_leaves_the_global_rng_alone(tmp_path):
    src = _save(tmp_path / "w.pt")
    torch.manual_seed(0)
    expected = torch.rand(3)
    torch.manual_seed(0)
    checkpoints.install_weights(src, tmp_path / "out.pt", "Linear", _linear)
    assert torch.equal(torch.rand(3), expected)


def _artifact(root, stage="train_toy"):
    import json

    folder = root / "cache" / stage / ("a" * 16)
    folder.mkdir(parents=True)
    _save(folder / "model.pt")
    (folder / "manifest.json").write_text(json.dumps({"key": "a" * 64, "params": {}, "inputs": {}}))
    return folder


def test_a_killed_weights_export_leaves_no_torn_file_and_no_stale_record(tmp_path, monkeypatch):
    import json

    folder, dest = _artifact(tmp_path), tmp_path / "shipped"
    assert checkpoints.export_weights(folder, "weights", dest, "model.pt") == 2
    first = (dest / "train_toy.pt").read_bytes()
    assert json.loads((dest / "train_toy.json").read_text())["bytes"] == len(first)

    def torn_copy(src, dst):
        with open(dst, "wb") as f:
            f.write(open(src, "rb").read()[:10])
        raise KeyboardInterrupt  # the run killed mid-copy

    monkeypatch.setattr(checkpoints.shutil, "copyfile", torn_copy)
    with pytest.raises(KeyboardInterrupt):
        checkpoints.export_weights(folder, "weights", dest, "model.pt")
    assert (dest / "train_toy.pt").read_bytes() == first  # the previous export, whole
    assert not (dest / "train_toy.json").exists()  # no record that could describe another file
    assert sorted(p.name for p in dest.iterdir() if not p.name.startswith(".")) == ["train_toy.pt"]


@pytest.mark.parametrize("device, message", [
    ("bogus", "device 'bogus': not a torch device; use auto, cpu, cuda or cuda:N"),
    ("cuda:0", "device 'cuda:0': this machine has no CUDA GPU that torch can use; use auto or cpu"),
])
def test_a_device_torch_cannot_use_is_refused_by_name(device, message, monkeypatch):
    from hoi_pipeline.engine.errors import ConfigError

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)  # as on the machines CI runs on
    with pytest.raises(ConfigError, match=re.escape(message)):
        checkpoints.pick_device(device)
    assert checkpoints.pick_device("auto") == checkpoints.pick_device("cpu") == "cpu"


