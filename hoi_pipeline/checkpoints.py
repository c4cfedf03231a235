"""Checkpoints of the training stages: one format, one loader, one device rule.

A checkpoint is a torch file holding {"format", "model", "config", "state", "history", "data"}:
the model class name and its constructor kwargs ("config"), the state dict, the training
history, and what made it ("data": the key of the dataset artifact and anything else the stage
records). A training stage may instead be given shipped weights (its ``weights`` param, a path
whose content hash enters the key): it then validates and copies them rather than training.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Any, Callable

from hoi_pipeline.engine.errors import MissingInputError
from hoi_pipeline.engine.files import atomic_path

FORMAT = "hoi-checkpoint-1"
_PARTS = ("config", "state", "history", "data")  # dicts every checkpoint holds (save_checkpoint)
_WORKER_MODULES: dict = {}  # per process: checkpoint digest -> built module


def pick_device(requested: str = "auto") -> str:
    """'auto' -> 'cuda' when a GPU is present, else 'cpu'; anything else is used as given, once
    torch knows it and, for a GPU, one is there (torch's own errors come later, mid-stage)."""
    import torch

    from hoi_pipeline.engine.errors import ConfigError

    if requested == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    try:
        kind = torch.device(requested).type
    except (RuntimeError, TypeError):
        raise ConfigError(f"device {requested!r}: not a torch device; use auto, cpu, cuda or cuda:N") from None
    if kind == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {requested!r}: this machine has no CUDA GPU that torch can use; use auto or cpu")
    return requested


def training_device(requested: str = "auto") -> str:
    """:func:`pick_device` for a training loop, with torch's deterministic algorithms on where it
    trains on the CPU. There, with more than one thread, the backward of an indexed gather
    (index_put with accumulate: the PVQ-VAE's) adds in a varying order, so two seeded runs of
    train_pvqvae on 2 threads gave different weights; its deterministic version cost nothing
    measurable (0.85-0.88 against 0.89-0.90 s per small-profile step). On a GPU torch's default
    stays: deterministic convolutions are slower there."""
    import torch

    device = pick_device(requested)
    torch.use_deterministic_algorithms(torch.device(device).type == "cpu", warn_only=True)
    return device


def native_bf16(device: str) -> bool:
    """Whether ``device`` ('cpu', 'cuda', 'cuda:1') does bfloat16 math in hardware: a CUDA GPU
    that supports it, or a CPU with AMX or AVX-512 BF16 units (Linux /proc/cpuinfo flags; False
    where they cannot be read). Elsewhere bf16 autocast is emulated and slower than float32:
    0.14x on an AVX2-only CPU (bench/train_detector.py)."""
    import torch

    if str(device).startswith("cuda"):
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def save_checkpoint(path: Path, *, model: str, config: dict, state: dict, history: dict, data: dict) -> None:
    """Write a checkpoint (state tensors moved to the CPU, so it loads anywhere)."""
    import torch

    cpu_state = {k: v.detach().cpu() if hasattr(v, "detach") else v for k, v in state.items()}
    torch.save({"format": FORMAT, "model": model, "config": config, "state": cpu_state,
                "history": history, "data": data}, path)


def save_train_state(path: Path, state: dict) -> None:
    """Write a training loop's resumable state (tensors, numbers, lists, dicts) atomically: a run
    killed while writing leaves the previous state, never a torn file."""
    import torch

    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def _load_error(e: Exception) -> str:
    """One line for a failed ``torch.load(weights_only=True)``. torch's own text runs to several
    lines and advises loading with weights_only=False, which would run whatever code the file
    asks for; the line keeps only the reason its unpickler gave, or the first line of another error."""
    text = str(e)
    found = re.search(r"WeightsUnpickler error:\s*(.+)", text)
    if found:
        reason = found.group(1).split(". Please use")[0].strip().rstrip(".")
        if reason.startswith("Unsupported global"):
            return f"it asks to run code on load ({reason}), which is refused"
        return f"not a file torch.save wrote, or damaged ({reason})"
    return f"{type(e).__name__}: {text.strip().splitlines()[0] if text.strip() else 'no message'}"


def load_train_state(path: Path | None) -> dict | None:
    """The state :func:`save_train_state` wrote at ``path``, or None where there is none."""
    import torch

    if path is None or not Path(path).exists():
        return None
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - a damaged state is reported with its file, never half-used
        raise MissingInputError(f"{path}: unreadable training state ({_load_error(e)}); delete it to "
                                "train from the start") from None


def load_checkpoint(path: Path, model: str | None = None) -> dict:
    """Read and check a checkpoint; ``model`` names the class it must hold."""
    import torch

    path = Path(path)
    if path.is_dir():
        raise MissingInputError(f"{path}: is a folder, not a checkpoint file")
    if not path.is_file():
        raise MissingInputError(f"{path}: checkpoint not found")
    try:
        # weights_only: a checkpoint holds tensors, numbers, strings, lists and dicts, so torch's
        # restricted unpickler reads it; a shipped file that asks for anything else (code to run
        # on load) is refused instead of executed.
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds on a truncated or foreign file
        raise MissingInputError(f"{path}: not a readable checkpoint ({_load_error(e)})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise MissingInputError(f"{path}: not a {FORMAT} checkpoint")
    if model is not None and ckpt.get("model") != model:
        raise MissingInputError(f"{path}: holds a {ckpt.get('model')} model, expected {model}")
    for part in _PARTS:  # the stages index them without looking: a KeyError would not name the file
        if not isinstance(ckpt.get(part), dict):
            raise MissingInputError(f"{path}: a {FORMAT} checkpoint without its '{part}' dict (damaged or hand-made)")
    nonfinite = [k for k, v in ckpt["state"].items()
                 if torch.is_tensor(v) and v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if nonfinite:  # NaN weights give NaN boxes and bodies downstream, not an error
        raise MissingInputError(f"{path}: {len(nonfinite)} weight tensor(s) hold NaN or inf values (e.g. "
                                f"{nonfinite[0]}): the training that wrote it diverged, or the file was damaged")
    return ckpt


def training_history(folder: Path, checkpoint: str) -> dict:
    """The training history a training stage's checkpoint keeps (installed weights keep the one
    of the run that made them), for the stage's curves (`hoi inspect train_* --png`)."""
    return load_checkpoint(Path(folder) / checkpoint)["history"]


def record_series(records: list, *keys: str) -> list[float]:
    """``records[i][keys[0]][keys[1]]...`` for each record, NaN where a record lacks the entry
    (an epoch without validation, with ``eval_every`` > 1)."""
    out = []
    for record in records:
        for key in keys:
            record = record.get(key) if isinstance(record, dict) else None
        out.append(float(record) if isinstance(record, (int, float)) else float("nan"))
    return out


def check_fits(ckpt: dict, build: Callable[[dict], Any], path: Path) -> None:
    """Check that ``build(ckpt["config"])`` makes a module that ``ckpt["state"]`` loads into
    (same names and shapes), as the stages that read the checkpoint will build it. A checkpoint
    of another version of the model, or an edited one, fails here naming the file, rather than
    in a later stage with torch's list of every mismatched tensor."""
    import torch

    model = ckpt.get("model")
    try:
        with torch.random.fork_rng(devices=[]):  # initialisation draws: leave the caller's RNG alone
            module = build(ckpt["config"])
    except Exception as e:  # noqa: BLE001 - a config the model class does not take: the file's problem
        raise MissingInputError(f"{path}: its config does not make a {model} ({type(e).__name__}: {e})") from None
    want, got = module.state_dict(), ckpt["state"]
    missing = [k for k in want if k not in got]
    unexpected = [k for k in got if k not in want]
    shapes = [f"{k} is {tuple(got[k].shape)}, the model's {tuple(want[k].shape)}" for k in want
              if k in got and tuple(getattr(got[k], "shape", ())) != tuple(want[k].shape)]
    problems = ([f"{len(shapes)} tensor(s) of another shape, e.g. {shapes[0]}"] if shapes else []) + \
        ([f"{len(missing)} missing, e.g. {missing[0]}"] if missing else []) + \
        ([f"{len(unexpected)} unexpected, e.g. {unexpected[0]}"] if unexpected else [])
    if problems:
        raise MissingInputError(f"{path}: its weights do not fit the {model} its config describes "
                                f"({'; '.join(problems)}): a checkpoint of another version of the model, or edited")


def install_weights(src: str | Path, dest: Path, model: str, build: Callable[[dict], Any] | None = None) -> dict:
    """Use shipped weights instead of training: validate ``src`` and copy it to ``dest``.
    ``build`` (config -> module, as the stages that read the checkpoint make it) also checks
    that the weights load into the model (:func:`check_fits`)."""
    ckpt = load_checkpoint(Path(src), model)
    if build is not None:
        check_fits(ckpt, build, Path(src))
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


WEIGHTS_FORMAT = "weights"


def lineage(folder: Path) -> dict:
    """Every artifact a stage's artifact was made from, walked through the manifests of the
    cache it sits in: {stage: {"key", "params"}} for the artifact itself and all its ancestors."""
    from hoi_pipeline.engine.store import MANIFEST

    folder = Path(folder)
    root = folder.parent.parent
    out: dict = {}
    todo = [(folder.parent.name, folder)]
    while todo:
        stage, art = todo.pop()
        if stage in out:
            continue
        try:
            manifest = json.loads((art / MANIFEST).read_text())
        except (OSError, ValueError) as e:
            raise MissingInputError(f"{art / MANIFEST}: unreadable manifest ({e})") from None
        out[stage] = {"key": manifest["key"], "params": manifest.get("params", {})}
        for name, rec in manifest.get("inputs", {}).items():
            upstream = rec.get("stage", name)  # an input may read another stage's artifact (pipeline.yaml)
            todo.append((upstream, root / upstream / rec["key"][:16]))
    return out


def export_weights(folder: Path, fmt: str, dest: Path, checkpoint: str) -> int:
    """`hoi export <training stage> DIR --format weights`: copy the stage's ``checkpoint`` file
    to DIR/<stage>.pt and write DIR/<stage>.json beside it: the file's sha256 and size, the
    training summary, package versions, and the key and params of every artifact that made it
    (:func:`lineage`), so shipped weights say which config and data produced them."""
    from hoi_pipeline.engine.errors import PipelineError
    from hoi_pipeline.engine.hashing import sha256_file
    from hoi_pipeline.engine.store import MANIFEST

    if fmt != WEIGHTS_FORMAT:
        raise PipelineError(f"unknown export format {fmt!r} for a training stage (use '{WEIGHTS_FORMAT}')")
    src = Path(folder) / checkpoint
    load_checkpoint(src)  # refuse to ship a file that is not a checkpoint
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    stage = Path(folder).parent.name
    out, info = dest / f"{stage}.pt", dest / f"{stage}.json"
    # A killed export leaves either both files or a .pt without its .json, never a torn .pt or
    # an older export's .json beside a new .pt (its sha256 would not be the file's).
    info.unlink(missing_ok=True)
    with atomic_path(out) as tmp:
        shutil.copyfile(src, tmp)
    manifest = json.loads((Path(folder) / MANIFEST).read_text())
    record = {
        "file": out.name,
        "sha256": sha256_file(out),
        "bytes": out.stat().st_size,
        "stage": stage,
        "summary": manifest.get("summary", {}),
        "versions": manifest.get("versions", {}),
        "made_by": lineage(folder),
    }
    with atomic_path(info) as tmp:
        tmp.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    return 2
