"""Shared refusal for stages whose issue has not landed yet: a clear error, never fake output."""

from hoi_pipeline.engine.errors import PipelineError


def not_implemented(stage: str, issue: int):
    raise PipelineError(f"stage '{stage}' is not implemented yet (tracked in issue #{issue})")
