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
        raise OutputError(f"{flag} {path}: cannot create the folder: {why_not_a_folder(path, exc)}") from None
    return path


def why_not_a_folder(path: Path, exc: OSError) -> str:
    """Why ``path`` could not be made a folder: the regular file on its way, or the system's reason."""
    for p in (Path(path), *Path(path).parents):
        if p.exists() and not p.is_dir():
            return f"{p} is a file, not a folder"
    return exc.strerror or str(exc)


class InfeasibleGainsError(ValueError):
    """A stiffness/damping request that violates eq. (64)."""


class InfeasibleLoadError(InfeasibleGainsError):
    """A request whose static load needs chamber pressures beyond [P_atm, P_s] less a margin, or a loaded
    pose beyond a stroke end (:func:`birthsim.feasibility.check_load`)."""


class WorkspaceError(ValueError):
    """A position outside the robot's workspace."""


class ScenarioError(ValueError):
    """A malformed or infeasible scenario."""


class InfeasibleScenarioError(ScenarioError):
    """A well-formed scenario the robot cannot realise: a reference or an initial position outside the
    workspace, a reference beyond the valves' or the cylinders' capacity (:mod:`birthsim.trajectory`).

    A sweep records such a grid point as a row of status ``infeasible`` and goes on; a malformed
    scenario (any other :class:`ScenarioError`) stops it.
    """


class DivergenceError(RuntimeError):
    """A simulation that left the physical range; carries the time, the state and the log so far."""

    def __init__(self, message, t=None, state=None, log=None):
        super().__init__(message)
        self.t, self.state, self.log = t, state, log
