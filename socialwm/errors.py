"""User-facing errors: a stage prints them as one line and exits with code 2 (docs/artifacts.md, "Errors")."""


class PipelineError(Exception):
    """Bad input a user can fix: params, a missing or corrupt artifact, a missing checkpoint."""


class ArtifactError(PipelineError):
    """A missing or corrupt artifact of an earlier stage; the message names the file."""
