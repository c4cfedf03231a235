"""Shared by the benches: a profile's artifacts, brought up to date through the Runner."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def add_set_option(ap) -> None:
    """``--set stage.param=value`` (repeatable), as in `hoi run`: e.g. a training stage's
    ``weights`` so that the bench installs shipped weights instead of training."""
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="STAGE.PARAM=VALUE",
                    help="parameter override, as hoi run --set (repeatable)")


def artifact_folders(profile: str, stages: list[str], sets: tuple[str, ...] | list[str] = ()) -> dict[str, Path]:
    """Run ``stages`` of ``profile`` with the ``sets`` overrides (and the stale stages they need;
    sync, quiet) and return each one's artifact folder. Exits naming the stage if one has no
    artifact."""
    from hoi_pipeline.engine.config import load_pipeline, resolve_params
    from hoi_pipeline.engine.runner import Runner

    pipe = load_pipeline(REPO / "pipeline.yaml")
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
