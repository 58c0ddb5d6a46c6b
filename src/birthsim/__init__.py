"""birthsim: the BirthSIM 2-DOF pneumatic robot (Herzig et al., Control Engineering Practice 2018).

``birthsim.load()`` gives the generated functions (see :mod:`birthsim.loader`).
"""
from . import errors, tuning, workspace
from .loader import EvaluationError, Library, Outputs, StaleLibraryError, load

__all__ = ["errors", "tuning", "workspace", "load", "Library", "Outputs", "StaleLibraryError", "EvaluationError"]
