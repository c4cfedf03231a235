"""Checkpoints of the training stages: one format, one loader, one device rule.

A checkpoint is a torch file holding {"format", "model", "config", "state", "history", "data"}:
the model class name and its constructor kwargs ("config"), the state dict, the training
history, and what made it ("data": the key of the dataset artifact and anything else the stage
records). A training stage may instead be given shipped weights (its ``weights`` param, a path
whose content hash enters the key): it then validates and copies them rather than training.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from hoi_pipeline.engine.errors import MissingInputError

FORMAT = "hoi-checkpoint-1"
_WORKER_MODULES: dict = {}  # per process: checkpoint digest -> built module


def pick_device(requested: str = "auto") -> str:
    """'auto' -> 'cuda' when a GPU is present, else 'cpu'; anything else is used as given."""
    import torch

    if requested == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return requested


def save_checkpoint(path: Path, *, model: str, config: dict, state: dict, history: dict, data: dict) -> None:
    """Write a checkpoint (state tensors moved to the CPU, so it loads anywhere)."""
    import torch

    cpu_state = {k: v.detach().cpu() if hasattr(v, "detach") else v for k, v in state.items()}
    torch.save({"format": FORMAT, "model": model, "config": config, "state": cpu_state,
                "history": history, "data": data}, path)


def load_checkpoint(path: Path, model: str | None = None) -> dict:
    """Read and check a checkpoint; ``model`` names the class it must hold."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise MissingInputError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises many kinds on a truncated or foreign file
        raise MissingInputError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise MissingInputError(f"{path}: not a {FORMAT} checkpoint")
    if model is not None and ckpt.get("model") != model:
        raise MissingInputError(f"{path}: holds a {ckpt.get('model')} model, expected {model}")
    return ckpt


def install_weights(src: str | Path, dest: Path, model: str) -> dict:
    """Use shipped weights instead of training: validate ``src`` and copy it to ``dest``."""
    ckpt = load_checkpoint(Path(src), model)
    shutil.copyfile(src, dest)
    return ckpt


def build(ckpt: dict, cls: type) -> Any:
    """Instantiate ``cls(**config)`` and load the checkpoint's state into it."""
    module = cls(**ckpt["config"])
    module.load_state_dict(ckpt["state"])
    return module


def worker_module(digest: str, ckpt: dict, cls: type, device: str = "auto", threads: int = 0) -> Any:
    """``cls`` built from ``ckpt`` once per (worker) process and kept while its tasks bring the
    checkpoint with this ``digest``; another digest replaces it. ``threads`` > 0 sets torch's
    CPU threads first. The module is on ``pick_device(device)``, in eval mode."""
    if digest not in _WORKER_MODULES:
        import torch

        if threads > 0:
            torch.set_num_threads(threads)
        _WORKER_MODULES.clear()
        _WORKER_MODULES[digest] = build(ckpt, cls).to(pick_device(device)).eval()
    return _WORKER_MODULES[digest]
