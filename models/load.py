"""The chamber pressures that hold a static load: eq. (5) at rest, (8), (15) and (66) solved for the pressures.

Once a constant end-effector force F = (F_ex, F_ey) has settled at the loaded pose q (the
pose each controller's static law gives: :mod:`birthsim.statics`; ``K_cart^-1 F`` from the
reference for the full-model controller), the velocities are zero and the friction of
eq. (9) vanishes (its smoothed sign tanh(v / v_sgn) is 0 at v = 0), so eq. (5) with the
external force of eq. (66) is the joint force balance

    f_pneu = F_pneu - F_pext = G(q) - J(q)^T F                          (5), (9), (66)

whatever the controller (each controller's force loop has driven F_pneu there: its
integrator leaves no force error at rest).  Each controller also holds its pneumatic
stiffness at the reference K_pneud (its stiffness loop, steps 4 and 8 of section 5: the
K_pneu it tracks, eq. 15, or eq. 15 on the effective lengths of the chambers with dead
volumes for the full-model controller, :mod:`control_model_full`).  Per cylinder these are
two linear equations in the two chamber pressures,

    F_pneu  = P_p S_p - P_n S_n                                           (8)
    K_pneud = k (P_p S_p / L_p + P_n S_n / L_n)                           (15)

solved by :func:`control_model.pressures_from_FK`; F_pext = P_atm (S_p - S_n) (8).  The
result is what the chambers must reach to hold F at the requested stiffness; the runtime
compares it with [P_atm, P_s] (``birthsim.feasibility``).  Project's own derivation from
the paper's equations.
"""
from __future__ import annotations

import casadi as ca

from . import control_model as cm
from . import control_model_full as cmf
from . import dynamics
from . import kinematics as kin
from ._sym import ParamView


def static_joint_forces(q, F_cart, P: ParamView):
    """f_pneu = G(q) - J(q)^T F (N): the pneumatic joint forces that hold F at rest at q, eq. (5) with (66)."""
    return dynamics.gravity(q, P) - kin.jacobian(q, P).T @ F_cart


def chamber_pressures(q, F_cart, K_pneud, P: ParamView, dead: bool = False):
    """(P_p1, P_n1, P_p2, P_n2) (Pa) holding F_cart at rest at q with K_pneu = K_pneud (module doc).

    ``dead``: K_pneu on the effective chamber lengths (the full-model controller's, with the
    dead volumes V0); otherwise eq. (15) as printed (the paper's control model, no dead volume).
    """
    f = static_joint_forces(q, F_cart, P)
    F_ext = dynamics.rod_atmosphere_forces(P)          # F_pext_i = P_atm (S_pi - S_ni), eq. (8)
    out = []
    for i in (1, 2):
        S_p, S_n, l, V0_p, V0_n = cmf.cylinder_params(P, i)
        d = cmf.dead_lengths(S_p, S_n, V0_p, V0_n) if dead else None
        P_p, P_n = cm.pressures_from_FK(q[i - 1], f[i - 1] + F_ext[i - 1], K_pneud[i - 1], S_p, S_n, l, P.ctl_k, d)
        out += [P_p, P_n]
    return ca.vertcat(*out)
