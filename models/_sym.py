"""Small helpers shared by the model builders (symbolic, no I/O)."""
from __future__ import annotations

import casadi as ca

from . import params as _params


class ParamView:
    """Attribute access to the entries of a symbolic parameter vector ``p``.

    ``P = ParamView(p); P.M`` is ``p[index of 'M']``; an unknown name raises.
    """

    def __init__(self, p: ca.SX):
        if p.shape != (_params.N_PARAMS, 1):
            raise ValueError(f"parameter vector must be {_params.N_PARAMS}x1, got {p.shape}")
        self._p = p

    def __getattr__(self, name: str) -> ca.SX:
        if name.startswith("_"):
            raise AttributeError(name)
        return self._p[_params.INDEX[_params.lookup(name).name]]


def p_sym(name: str = "p") -> ca.SX:
    """A fresh symbolic parameter vector of the table's length."""
    return ca.SX.sym(name, _params.N_PARAMS)


def smooth_sign(v, v_eps):
    """sgn(v) replaced by tanh(v / v_eps): equal to sgn for |v| >> v_eps, 0 at v = 0."""
    return ca.tanh(v / v_eps)
