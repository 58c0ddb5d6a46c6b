"""Errors the runtime raises for bad input; each message names the value and the bound."""
from pathlib import Path

from birthsim_models.params import ParameterError  # noqa: F401  (re-exported)


class OutputError(OSError):
    """An output folder that cannot be made (a regular file on its way, no permission)."""


def output_dir(path, flag: str = "--out") -> Path:
    """Make the output folder ``path`` (and its parents); OutputError naming the flag, the path and why."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{flag} {path}: cannot create the folder: {exc.strerror or exc}") from None
    return path


class InfeasibleGainsError(ValueError):
    """A stiffness/damping request that violates eq. (64)."""


class WorkspaceError(ValueError):
    """A position outside the robot's workspace."""


class ScenarioError(ValueError):
    """A malformed or infeasible scenario."""


class DivergenceError(RuntimeError):
    """A simulation that left the physical range; carries the time, the state and the log so far."""

    def __init__(self, message, t=None, state=None, log=None):
        super().__init__(message)
        self.t, self.state, self.log = t, state, log
