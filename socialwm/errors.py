"""User-facing errors: a stage prints them as one line and exits with code 2 (docs/artifacts.md, "Errors")."""


class PipelineError(Exception):
    """Bad input a user can fix: params, a missing or corrupt artifact, a missing checkpoint."""


class ArtifactError(PipelineError):
    """A missing or corrupt artifact of an earlier stage; the message names the file.

    path / stage (set by `socialwm.io.artifact_error`): the file, and the stage that rebuilds it;
    `pipeline.stage` marks that stage out of date so that `make <stage>` reruns it."""

    path = None
    stage = None


class MissingArtifactError(ArtifactError, FileNotFoundError):
    """An artifact that is not there."""


class CorruptArtifactError(ArtifactError, ValueError):
    """An artifact that is there but truncated, corrupt, or in another format or shape."""


class LockedError(PipelineError):
    """Another run holds the profile's artifacts."""
