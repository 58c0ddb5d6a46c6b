"""The paper's notation as SymPy symbols, shared by the printed forms and the derivations.

Three kinds of symbols:

- **parameters** (Table 3 and the control model's k, T): positive symbols; their numerical
  values (:data:`PARAM_VALUES`) are read from the product's parameter table, so a numerical
  comparison uses the same numbers as the product's functions;
- **base symbols**: the independent quantities a point of the comparison assigns (states of
  eq. (20), references of eq. (22), gains, Coulomb signs, virtual flows, ...);
- **paper symbols**: quantities the paper writes as names (theta_1, z_5, F_f1, cos theta_5,
  the rate symbols with a dot) which a check binds to expressions in the base symbols.

Names follow the paper: ``F_pneu1`` is F_pneu1, ``dK_pneud1`` is the rate of K_pneud1,
``dF_pneu1_star`` is the time derivative of F*_pneu1, ``dth5`` is theta_5 dot, ``dr4`` is
r_4 dot.  Joint order follows eq. (1): cylinder 1 (r4 = y1 + k1, vertical) then cylinder 2
(r2 = y2 + k2, horizontal).
"""
from __future__ import annotations

import sympy as sp

from birthsim_models import params as _params


def _pos(names: str):
    return sp.symbols(names, positive=True)


def _real(names: str):
    return sp.symbols(names, real=True)


# --- parameters (Table 3; k and T of the control model (13)) -----------------------------
(M, g, F_c1, F_c2, F_v1, F_v2, S_p1, S_n1, S_p2, S_n2, d3, d6, k1, k2, l1, l2,
 r, T, k, P_atm) = _pos("M g F_c1 F_c2 F_v1 F_v2 S_p1 S_n1 S_p2 S_n2 d3 d6 k1 k2 l1 l2 r T k P_atm")
gamma3 = sp.Symbol("gamma3", real=True)

PARAMS = (M, g, F_c1, F_c2, F_v1, F_v2, S_p1, S_n1, S_p2, S_n2, d3, d6, k1, k2, l1, l2, r, T, k, P_atm, gamma3)

# symbol -> name in the product's parameter table (birthsim_models.params)
_PRODUCT_NAME = {T: "ctl_T", k: "ctl_k"}


def param_values() -> dict[sp.Symbol, float]:
    """Numerical values of the parameters: the product's defaults (Table 3, NOTES 1)."""
    d = _params.as_dict(_params.defaults())
    return {s: d[_PRODUCT_NAME.get(s, s.name)] for s in PARAMS}


PARAM_VALUES = param_values()

# --- base symbols ------------------------------------------------------------------------
# joint positions and velocities (eq. 10), accelerations where a printed form names them
y1, y2, v1, v2 = _real("y1 y2 v1 v2")
dv1, dv2 = _real("dv1 dv2")
# pneumatic states (eqs. 8, 15, 20) and chamber pressures
F_pneu1, F_pneu2, K_pneu1, K_pneu2 = _real("F_pneu1 F_pneu2 K_pneu1 K_pneu2")
P_p1, P_n1, P_p2, P_n2 = _pos("P_p1 P_n1 P_p2 P_n2")
# mass flows: chamber flows and the virtual flows of the A-T transform (14)
q_mp1, q_mn1, q_mp2, q_mn2 = _real("q_mp1 q_mn1 q_mp2 q_mn2")
q_mA1, q_mT1, q_mA2, q_mT2 = _real("q_mA1 q_mT1 q_mA2 q_mT2")
# references (eq. 22) and pneumatic stiffness references with their rates
y_d1, v_d1, a_d1, j_d1, y_d2, v_d2, a_d2, j_d2 = _real("y_d1 v_d1 a_d1 j_d1 y_d2 v_d2 a_d2 j_d2")
K_pneud1, dK_pneud1, K_pneud2, dK_pneud2 = _real("K_pneud1 dK_pneud1 K_pneud2 dK_pneud2")
# backstepping gains (sections 5, 7) and the integral errors z3i, z7i
C1, C2, C3, C4, C5, C6, C7, C8, K_i3, K_i7 = _pos("C1 C2 C3 C4 C5 C6 C7 C8 K_i3 K_i7")
z3i, z7i = _real("z3i z7i")
# Coulomb friction directions sgn(v1), sgn(v2) (constant where v != 0)
sgn1, sgn2 = _real("sgn1 sgn2")
# time derivative of F*_pneu1 (Appendix A) where a law uses it as a named quantity
dF_pneu1_star = sp.Symbol("dF_pneu1_star", real=True)
# closed-loop stiffness and damping (section 6) and their Cartesian counterparts (67)
K_cl1, K_cl2, B_cl1, B_cl2, K_clx, K_cly = _pos("K_cl1 K_cl2 B_cl1 B_cl2 K_clx K_cly")
# Cartesian position (eqs. 3, 4), a Cartesian reference jet (its rates), and time (section 7)
x_c, y_c, t = _real("x_c y_c t")
vx_c, vy_c, ax_c, ay_c, jx_c, jy_c = _real("vx_c vy_c ax_c ay_c jx_c jy_c")

# --- paper symbols (bound by the checks) ---------------------------------------------------
r2, r4 = _pos("r2 r4")                       # active joint variables, eq. (1)
dr2, dr4 = _real("dr2 dr4")                  # their rates
th1, th3, th5 = _real("theta1 theta3 theta5")
dth1, dth5, ddth1 = _real("dtheta1 dtheta5 ddtheta1")
z1, z2, z3, z4, z5, z6, z7, z8 = _real("z1 z2 z3 z4 z5 z6 z7 z8")
dz1, dz5 = _real("dz1 dz5")                  # z1 dot, z5 dot as printed in (27), (43)
F_f1, F_f2, F_pext1, F_pext2 = _real("F_f1 F_f2 F_pext1 F_pext2")
F_e1, F_e2 = _real("F_e1 F_e2")
dF_pneu1, dF_pneu2 = _real("dF_pneu1 dF_pneu2")          # F_pneu dot as printed in (30), (46)
dK_pneu1, dK_pneu2 = _real("dK_pneu1 dK_pneu2")          # K_pneu dot as printed in (36), (51), (52)
b2 = sp.Symbol("b2", real=True)                          # b_2 of (30), (31), not defined in the paper
R_undefined = sp.Symbol("R", positive=True)              # the 'R' of f_2 in (31), not defined either
q_ma1 = sp.Symbol("q_ma1", real=True)                    # the 'q_ma1' of (52) (lower-case a)
J11, J12, J21, J22 = _real("J11 J12 J21 J22")            # entries of the Jacobian J of (65)

CYL = {1: dict(y=y1, v=v1, F=F_pneu1, K=K_pneu1, P_p=P_p1, P_n=P_n1, S_p=S_p1, S_n=S_n1, l=l1,
               q_p=q_mp1, q_n=q_mn1, q_A=q_mA1, q_T=q_mT1, K_d=K_pneud1, dK_d=dK_pneud1,
               F_c=F_c1, F_v=F_v1, sgn=sgn1),
       2: dict(y=y2, v=v2, F=F_pneu2, K=K_pneu2, P_p=P_p2, P_n=P_n2, S_p=S_p2, S_n=S_n2, l=l2,
               q_p=q_mp2, q_n=q_mn2, q_A=q_mA2, q_T=q_mT2, K_d=K_pneud2, dK_d=dK_pneud2,
               F_c=F_c2, F_v=F_v2, sgn=sgn2)}
"""Per-cylinder symbols, so that a relation written once serves both cylinders."""
