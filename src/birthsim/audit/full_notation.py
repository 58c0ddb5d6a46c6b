"""Symbols of the full-model design (``models/backstepping_full.py``; not in the paper).

The design is audited at two levels (see :mod:`.full_derivations`):

- **the mechanism**: the point-mass mechanics (5) of :func:`.derivations.point_mass_dynamics`
  in the joint coordinates, with its kinematic radicals (exact, but large expressions);
- **the design algebra**: the same mechanics written through named quantities of the
  mechanism -- the Jacobian J (``J11`` .. ``J22`` of :mod:`.notation`), its rate along the
  motion dJ/dt, the Coriolis vector C and the gravity vector G of (5) -- which the design's
  steps combine linearly.  A sample point assigns them from the mechanism at its (q, qdot)
  (:mod:`.full_space`), so both levels are evaluated at the same points; an exact proof at this
  level holds for every invertible J, the robot's included.

Base symbols (assigned by a sample point): the off-diagonal entry of a symmetric K_cart,
the entries of a symmetric B_cart, the Cartesian reference jet, the external Cartesian force,
the force-loop integral gain, the named rates of F*, the mechanism's dJ/dt, C, G, and the rates of
those along the motion (for the product's dF*/dt: dJ/dq, dC/dqdot, ..., the reference's jerk, dB_cart/dt).
Parameters: the dead volumes of the chambers (NOTES 1) and the tuning's bandwidth ratio (values
from the product's table).
Design symbols (bound by the checks): the errors e, de, z_F, z_K, the virtual force F*, the
gain G_F = d pddot/dF_pneu, and the inertia matrix M(q).

Joint order (cylinder 1, cylinder 2) as in ``models/``; the integrators follow the product's
layout ``xi``: ``z7i`` = int z_F1 dt, ``z3i`` = int z_F2 dt (the paper's names of the same loops).
"""
from __future__ import annotations

import sympy as sp

from birthsim_models import params as _params


def _pos(names: str):
    return sp.symbols(names, positive=True)


def _real(names: str):
    return sp.symbols(names, real=True)


# --- parameters: dead volumes of the chambers (NOTES 1), the tuning's bandwidth ratio ------------
V0_p1, V0_n1, V0_p2, V0_n2 = _pos("V0_p1 V0_n1 V0_p2 V0_n2")
bw_ratio = sp.Symbol("ctl_full_bw_ratio", positive=True)   # force loops at least this much faster than sqrt(K/M)
PARAMS = (V0_p1, V0_n1, V0_p2, V0_n2, bw_ratio)


def param_values() -> dict[sp.Symbol, float]:
    """Their values: the product's defaults (named as in its parameter table)."""
    d = _params.as_dict(_params.defaults())
    return {s: d[s.name] for s in PARAMS}


PARAM_VALUES = param_values()

# --- base symbols -------------------------------------------------------------------------
K_clxy = sp.Symbol("K_clxy", real=True)                  # off-diagonal of K_cart (the product's schedule: 0)
B_xx, B_xy, B_yy = _real("B_xx B_xy B_yy")               # B_cart, symmetric
x_d, y_d, vx_d, vy_d, ax_d, ay_d = _real("x_d y_d vx_d vy_d ax_d ay_d")   # p_d and its two rates
F_cx, F_cy = _real("F_cx F_cy")                           # external Cartesian force on O2 (N)
K_iF = sp.Symbol("K_iF", positive=True)                   # force-loop integral gain (ctl_full_Ki)
dFs1, dFs2 = _real("dFs1 dFs2")                           # the exact rates of F*_1, F*_2 (named, as (47) names its own)
dJ11, dJ12, dJ21, dJ22 = _real("dJ11 dJ12 dJ21 dJ22")    # dJ/dt along qdot: sum_k dJ/dq_k qdot_k
Cq1, Cq2, Gq1, Gq2 = _real("Cq1 Cq2 Gq1 Gq2")              # C(q, qdot) and G(q) of eq. (5)
# the rates of those along the motion, for dF*/dt (the product's cross-check of dF*/dt and of the real controls):
# d(dJ_ij)/dt = ddJ_ij + sum_k dJ_ij/dq_k qddot_k, dC_i/dt = Cdq_i + sum_k dC_i/dv_k qddot_k, dG_i/dt = Gd_i
JQ = {(i, j, k_): sp.Symbol(f"dJ{i}{j}_dq{k_}", real=True) for i in (1, 2) for j in (1, 2) for k_ in (1, 2)}
ddJ11, ddJ12, ddJ21, ddJ22 = _real("ddJ11 ddJ12 ddJ21 ddJ22")      # sum_k d(dJ_ij)/dq_k qdot_k
Cdq1, Cdq2, Gd1, Gd2 = _real("Cdq1 Cdq2 Gd1 Gd2")                  # sum_k dC_i/dq_k qdot_k, sum_k dG_i/dq_k qdot_k
CV = {(i, k_): sp.Symbol(f"dC{i}_dv{k_}", real=True) for i in (1, 2) for k_ in (1, 2)}
jx_d, jy_d = _real("jx_d jy_d")                                    # the rate of pddot_d
dB_xx, dB_xy, dB_yy = _real("dB_xx dB_xy dB_yy")                   # the rate of B_cart (it follows q_d)

# --- design symbols (bound by the checks) ---------------------------------------------------
e_x, e_y, de_x, de_y = _real("e_x e_y de_x de_y")
zF1, zF2, zK1, zK2 = _real("zF1 zF2 zK1 zK2")
Fs1, Fs2 = _real("Fs1 Fs2")                               # F*_1, F*_2
GF11, GF12, GF21, GF22 = _real("GF11 GF12 GF21 GF22")    # G_F = d pddot / dF_pneu
Mq11, Mq12, Mq22 = _real("Mq11 Mq12 Mq22")                # M(q) of eq. (5), symmetric


def matrix(a, b, c, d) -> sp.Matrix:
    """[[a, b], [c, d]]."""
    return sp.Matrix([[a, b], [c, d]])


def vector(a, b) -> sp.Matrix:
    return sp.Matrix([a, b])
