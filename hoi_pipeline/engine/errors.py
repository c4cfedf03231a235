"""Errors the CLI reports as one line (no traceback) with a non-zero exit code."""


class PipelineError(Exception):
    """Base class: a problem with the user's input, config or cache, not a bug."""


class ConfigError(PipelineError):
    """pipeline.yaml, a profile or a --set override is invalid."""


class MissingInputError(PipelineError):
    """A stage's upstream artifact or external file is missing or unreadable."""


class LockedError(PipelineError):
    """Another run holds the lock of a stage and we were told not to wait."""


class StageFailed(PipelineError):
    """A stage raised; its partial work is kept for resuming, nothing is marked complete."""


class Interrupted(PipelineError):
    """The run was stopped by Ctrl-C (SIGINT); what it finished is kept, and a rerun resumes."""


class WorkersLost(PipelineError):
    """The dask cluster had no workers for longer than the run waits for one."""
