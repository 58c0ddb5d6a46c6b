"""The product's symbolic functions (the registry's CasADi builders), evaluated at sample points.

The numerical comparisons use these as references: each registry function is built once
(``codegen/registry.py``, the same builders that generate the C) and evaluated with
``casadi.Function.map`` over the points.  Inputs are assembled from a sample by the
registry's input names; an input name this module does not know is an error (the check
then fails to run, which the verifier reports).
"""
from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from birthsim_models import params as _params

from . import full_notation as fn
from . import notation as n
from .engine import Sample

_GAIN_PARAMS = {"C3": n.C3, "C4": n.C4, "C7": n.C7, "C8": n.C8, "Ki3": n.K_i3, "Ki7": n.K_i7, "ctl_full_Ki": fn.K_iF}

_INPUTS = {
    "q": (n.y1, n.y2),
    "qdot": (n.v1, n.v2),
    "pos": (n.x_c, n.y_c),
    "P": (n.P_p1, n.P_n1, n.P_p2, n.P_n2),
    "X": (n.y2, n.v2, n.F_pneu2, n.K_pneu2, n.y1, n.v1, n.F_pneu1, n.K_pneu1),
    "u": (n.q_mA2, n.q_mT2, n.q_mA1, n.q_mT1),
    "ref": (n.y_d1, n.v_d1, n.a_d1, n.j_d1, n.y_d2, n.v_d2, n.a_d2, n.j_d2,
            n.K_pneud1, n.dK_pneud1, n.K_pneud2, n.dK_pneud2),
    "C": (n.C1, n.C2, n.C5, n.C6),
    "xi": (n.z3i, n.z7i),
    "sgn": (n.sgn1, n.sgn2),
    "K_cart": (n.K_clx, n.K_cly),
    "B_cl": (n.B_cl1, n.B_cl2),
    "pos_jet": (n.x_c, n.y_c, n.vx_c, n.vy_c, n.ax_c, n.ay_c, n.jx_c, n.jy_c),
    "sched": (n.K_clx, n.K_cly, n.B_cl1, n.B_cl2, 0.0),
    "K_clxy": (0.0,),
    "F_cart": (0.0, 0.0),
    "F_hat": (0.0, 0.0),
}
"""registry input name -> the base symbols it stacks (column-major for a matrix input); a number
is a constant entry: the off-diagonal K_clxy of the schedule is 0, the paper's diagonal K_cart."""

_CMF_STATE = (n.y1, n.y2, n.v1, n.v2, n.F_pneu1, n.F_pneu2, n.K_pneu1, n.K_pneu2)
_FUNCTION_INPUTS = {"full_control_model_rhs": {"X": _CMF_STATE}, "full_virtual_controls": {"X": _CMF_STATE},
                    "full_laws": {"X": _CMF_STATE, "xi": (n.z3i, n.z7i, 0.0, 0.0)}}
"""Inputs whose layout depends on the function: the full control model's state is in joint order
(layout ``cmf_state``), the paper's control model's in the order of eq. (20); the full-model laws
take the whole layout ``xi`` (the observer's states after the integrators, not read by the laws).
The claims are stated on the model without an external force (the paper's section 4): the
external-force inputs (``F_cart``, the observer's ``F_hat``) are 0."""


@functools.lru_cache(maxsize=None)
def function(name: str) -> ca.Function:
    """The registry's function ``name`` (built without a valve-map lookup: none of those used reads a map)."""
    from birthsim_codegen import registry
    specs = {s.name: s for s in registry.specs()}
    if name not in specs:
        raise KeyError(f"the product's registry has no function {name!r}")
    return specs[name].build(registry.Context(None))


def _param_matrix(values: Sample, size: int) -> np.ndarray:
    """Parameter vectors (defaults, the sampled controller gains), one column per point."""
    p = np.tile(_params.defaults()[:, None], (1, size))
    for pname, sym in _GAIN_PARAMS.items():
        if sym in values:
            p[_params.INDEX[pname], :] = values[sym]
    return p


def call(name: str, values: Sample) -> dict[str, np.ndarray]:
    """Evaluate the registry function at every point: output name -> (size, rows) array."""
    f = function(name)
    size = len(next(iter(values.values())))
    args = []
    for i in range(f.n_in()):
        iname = f.name_in(i)
        if iname == "p":
            args.append(_param_matrix(values, size))
            continue
        known = {**_INPUTS, **_FUNCTION_INPUTS.get(name, {})}
        if iname not in known:
            raise KeyError(f"{name}: unknown input {iname!r} (known: {', '.join(known)})")
        syms = known[iname]
        rows, cols = f.size1_in(i), f.size2_in(i)
        if rows * cols != len(syms):
            raise ValueError(f"{name}: input {iname!r} has {rows * cols} entries, expected {len(syms)}")
        A = np.vstack([np.broadcast_to(values[s] if not isinstance(s, float) else s, (size,))
                       for s in syms])                                            # (rows*cols, size)
        # Function.map takes the calls' matrices side by side: column block k is call k
        args.append(A.reshape(rows, cols, size, order="F").transpose(0, 2, 1).reshape(rows, size * cols))
    res = f.map(size).call(args)
    return {f.name_out(j): np.asarray(res[j], float).reshape(f.size1_out(j) * f.size2_out(j), size, order="F").T
            for j in range(f.n_out())}


def output(name: str, out: str, index: int = 0):
    """A reference callable: sample -> the ``index``-th entry of output ``out`` of function ``name``."""
    def ref(values: Sample) -> np.ndarray:
        return call(name, values)[out][:, index]
    ref.__name__ = f"{name}.{out}[{index}]"
    return ref
