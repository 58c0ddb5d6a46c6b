"""Errors the runtime raises for bad input; each message names the value and the bound."""
from birthsim_models.params import ParameterError  # noqa: F401  (re-exported)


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
