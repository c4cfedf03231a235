"""Shared by the benches: a profile's artifacts, brought up to date through the Runner."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def profile_parser(doc: str, frames: int | None, cache: bool = False):
    """An argparse parser with the options the per-split benches share: ``--profile`` (demo),
    ``--frames`` (first N frames of the split, 0 = all; no such option when ``frames`` is None, for
    a bench that reads a stage's whole-split summary), ``--set`` and, with ``cache``, ``--cache``
    (another cache root, as `hoi --cache`: a test runs the bench in its own); described by doc's
    first line."""
    import argparse

    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--profile", default="demo")
    if frames is not None:
        ap.add_argument("--frames", type=int, default=frames, help="first N frames of the split (0 = all)")
    # As in `hoi run`: e.g. a training stage's weights, so that the bench installs shipped weights
    # instead of training.
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="STAGE.PARAM=VALUE",
                    help="parameter override, as hoi run --set (repeatable)")
    if cache:
        ap.add_argument("--cache", default=None, help="cache root (default: pipeline.yaml's, cache/)")
    return ap


def first_n(frames: int, total: int) -> int:
    """How many of a split's ``total`` frames ``--frames`` asks for (0 or less: all)."""
    return total if frames <= 0 else min(frames, total)


def artifact_folders(profile: str, stages: list[str], sets: tuple[str, ...] | list[str] = (),
                     cache: str | None = None) -> dict[str, Path]:
    """Run ``stages`` of ``profile`` with the ``sets`` overrides (and the stale stages they need;
    sync, quiet) in ``cache`` (default: pipeline.yaml's) and return each one's artifact folder.
    Exits naming the stage if one has no artifact."""
    from hoi_pipeline.engine.config import load_pipeline, resolve_params
    from hoi_pipeline.engine.runner import Runner

    pipe = load_pipeline(REPO / "pipeline.yaml", cache_root=cache)
    runner = Runner(pipe, resolve_params(pipe, profile=profile, sets=list(sets)), scheduler="sync", workers=1,
                    log=lambda line: None)
    runner.run(list(stages))
    folders = {}
    for stage in stages:
        state, folder = runner.artifact(stage)
        if folder is None:
            raise SystemExit(f"{stage}: no artifact for profile {profile} ({state.status}: {state.reason}); run it first")
        folders[stage] = folder
    return folders


def stage_params(profile: str, stage: str, sets: tuple[str, ...] | list[str] = ()):
    """The Params a stage of ``profile`` runs with, after the ``sets`` overrides."""
    from hoi_pipeline.engine.config import load_pipeline, resolve_params

    return resolve_params(load_pipeline(REPO / "pipeline.yaml"), profile=profile, sets=list(sets))[stage]


def split_artifacts(profile: str, split: str, sets: tuple[str, ...] | list[str] = ()) -> tuple:
    """dataset, detect and human of ``profile`` on one split, brought up to date (detect and human
    run on ``split``): (detect's zarr group, human's, the dataset's group of that split)."""
    import zarr

    sets = [*sets, f"detect.split={split}", f"human.split={split}"]
    folders = artifact_folders(profile, ["dataset", "detect", "human"], sets)
    det, hum, data = (zarr.open_group(str(folders[s] / "data.zarr"), mode="r") for s in ("detect", "human", "dataset"))
    return det, hum, data[split]
