"""Glue the stage modules share: opening an upstream artifact from an artifact folder (for the
inspect and export hooks, which get a folder, not a StageContext), and the set-up every
training stage repeats (its ``weights``, ``device`` and ``threads`` params, the torch threads
and device, a seeded model, the ``extra_frames`` input, the weights export).

Not a stage: pipeline.yaml names no module ``_common``. Imports no torch or zarr at module
level, so the stage modules that import it stay light (`hoi --help`, `hoi status`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

from hoi_pipeline.engine.errors import MissingInputError
from hoi_pipeline.engine.params import param

# ------------------------------------------------------------------------------ upstream artifacts


def manifest(folder: str | Path) -> dict:
    """The manifest.json of the artifact in ``folder`` (key, params, inputs, summary)."""
    from hoi_pipeline.engine.store import MANIFEST

    return json.loads((Path(folder) / MANIFEST).read_text())


def upstream_artifact(folder: str | Path, name: str) -> Path:
    """The folder of the artifact that input ``name`` of the artifact in ``folder`` was made from
    (engine.store.upstream_dir: the manifest's key, and the stage pipeline.yaml maps the input
    to), checked to still hold its data.zarr: a MissingInputError naming it where it is gone."""
    from hoi_pipeline.engine.store import upstream_dir

    path = upstream_dir(folder, name)
    if not (path / "data.zarr").exists():
        stage = Path(folder).parent.name
        raise MissingInputError(f"{stage}: the {path.parent.name} artifact {path.name} it was made from is gone "
                                f"({path}); rerun `hoi run {path.parent.name}` with the same settings")
    return path


def upstream_group(folder: str | Path, name: str):
    """The data.zarr group, read-only, of the artifact that input ``name`` of the artifact in
    ``folder`` was made from (:func:`upstream_artifact`)."""
    import zarr

    return zarr.open_group(str(upstream_artifact(folder, name) / "data.zarr"), mode="r")


# ------------------------------------------------------------------------------ training stages


def weights_param(model: str) -> Any:
    """The ``weights`` param of a training stage: a shipped ``model`` checkpoint to install
    instead of training ("" = train). Its content hash enters the key."""
    return param("", path=True, help=f"shipped {model} checkpoint to install instead of training (\"\" = train)")


def device_param() -> Any:
    """The ``device`` param of a training stage (checkpoints.pick_device)."""
    return param("auto", hashed=False, help="auto (the GPU when one is present, else the CPU) | cpu | cuda | cuda:N")


def threads_param(default: int = 0, why: str = "") -> Any:
    """The ``threads`` param of a training stage; ``why`` gives the reason for a default other than 0."""
    return param(default, hashed=False, help="torch CPU threads (0 = torch's default)" + (f". {why}" if why else ""))


def extra_frames_param(what: str) -> Any:
    """The ``extra_frames`` switch of a stage that may also train on detector_frames' train split."""
    return param(False, omit_default=True, help=f"also train on detector_frames' train split ({what})")


def extra_frames_inputs(p) -> tuple[str, ...]:
    """``inputs_used`` of a stage with ``extra_frames`` and ``weights``: detector_frames is read
    only to train with extra_frames, not to install shipped weights."""
    return ("dataset", "detector_frames") if p.extra_frames and not p.weights else ("dataset",)


def training_device(p) -> str:
    """Set torch's CPU threads to ``p.threads`` (where > 0) and pick the device ``p.device`` for a
    training loop (checkpoints.training_device: deterministic algorithms on the CPU)."""
    import torch

    from hoi_pipeline import checkpoints

    if p.threads > 0:
        torch.set_num_threads(p.threads)
    return checkpoints.training_device(p.device)


def seeded_module(cls: type, config: dict, seed: int) -> Any:
    """``cls(**config)`` initialised from torch seed ``seed``; the global RNG is left as it was."""
    import torch

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return cls(**config)


def weights_export(checkpoint: str) -> Callable:
    """The ``export`` hook of a training stage whose checkpoint file is ``checkpoint``."""

    def export(folder, fmt: str, dest, params) -> int:
        """`hoi export <stage> DIR --format weights`: DIR/<stage>.pt and its lineage DIR/<stage>.json
        (checkpoints.export_weights)."""
        from hoi_pipeline import checkpoints

        return checkpoints.export_weights(folder, fmt, dest, checkpoint)

    return export
