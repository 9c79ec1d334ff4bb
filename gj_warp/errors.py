"""The error hierarchy: every error gj_warp raises on bad input is a GjWarpError."""


class GjWarpError(Exception):
    """Base of every error gj_warp raises on purpose."""


class ConfigError(GjWarpError, ValueError):
    """A configuration field holds a value outside what is allowed."""


class UnknownKeywordError(ConfigError, TypeError):
    """A keyword argument that the callee does not take: a TypeError in Python's wording, as every client expects
    (torchrl probes gymnasium.make with keywords and catches the TypeError), and a ConfigError like gj_warp's others."""


class ActionError(GjWarpError, ValueError):
    """Actions passed to step() have the wrong shape, dtype or device, or are not finite."""


class StateError(GjWarpError, ValueError):
    """Arrays passed to set_state() do not fit the environment."""


class EpisodeLogError(GjWarpError):
    """An episode log (MCAP) is truncated, corrupt or not a gj_warp log."""


class CheckpointError(GjWarpError):
    """A checkpoint is missing, corrupt or does not fit the model or config."""


class TrainingError(GjWarpError, RuntimeError):
    """Training hit a non-finite loss, gradient or parameter."""


class RunInUseError(GjWarpError):
    """A run folder is held by another writer (a train or resume still running); the message names it."""


class StorageError(GjWarpError, OSError):
    """A write failed (disk full, folder read-only, quota): the message names the path and the cause; what was
    written before stays as it was. An OSError too, so handlers of failed writes still see it as one."""

    def __init__(self, path, cause: OSError, hint: str = "files written before it are unchanged"):
        super().__init__(cause.errno, cause.strerror or str(cause), str(path))
        self.cause = cause
        self.message = f"cannot write {path}: {cause.strerror or cause}; {hint}"

    def __str__(self) -> str:
        return self.message
