"""One error hierarchy; every message is one line that names the valid choices."""


class GrareSimError(Exception):
    """Base class of every error grare-sim raises on purpose."""


class ConfigError(GrareSimError):
    """Bad user input: unknown name, malformed file, impossible request."""


class AssetError(GrareSimError):
    """A robot, cell or object asset is missing or cannot be built."""


class DetectorError(GrareSimError):
    """A detector cannot run (missing extra) or returned unusable output."""


class CheckpointError(GrareSimError):
    """A checkpoint is corrupt, of another format version, or mismatched."""


def unknown(kind: str, name: object, choices) -> ConfigError:
    """Build the standard 'unknown X' error listing the valid choices."""
    choices = sorted(str(c) for c in choices)
    shown = ", ".join(choices[:30]) + (f", ... ({len(choices)} in all)" if len(choices) > 30 else "")
    return ConfigError(f"unknown {kind} {name!r}; valid choices: {shown}")


class ActionError(GrareSimError, ValueError):
    """An env action of the wrong shape or dtype, non-finite, or outside the action space."""


class EnvStateError(GrareSimError, RuntimeError):
    """An env call in the wrong state: step() before reset() or after the episode ended."""


class OrderError(GrareSimError, ValueError):
    """An ordering policy's scores are unusable (wrong length, not numbers, non-finite)."""


class InputError(GrareSimError, ValueError):
    """Values handed to a grare-sim function that it cannot use (shape, length, non-finite, range)."""


class DataError(GrareSimError, ValueError):
    """A stored file (dataset shard, manifest) is damaged, of another version, or inconsistent."""


class PlanningError(GrareSimError, RuntimeError):
    """The cell cannot be planned in: a fixed pose of the protocol (observe, place) is unreachable."""


class StorageError(GrareSimError):
    """A result file cannot be written: no space left, a read-only or missing folder, a path that is a file."""
