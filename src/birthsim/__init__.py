"""birthsim: the BirthSIM 2-DOF pneumatic robot (Herzig et al., Control Engineering Practice 2018).

``birthsim.load()`` gives the generated functions (see :mod:`birthsim.loader`).
"""
from . import errors, feasibility, workspace
from .loader import EvaluationError, Library, Outputs, StaleLibraryError, load

__all__ = ["errors", "feasibility", "workspace", "load", "Library", "Outputs", "StaleLibraryError", "EvaluationError"]
