"""A control model without the simplifications of eqs. (17), (18): the full-model controller's.

The paper's control model (section 4, :mod:`control_model`) linearises theta1 (17),
drops the weight and the Coriolis coupling of cylinder 2 and keeps only part of the
inertia of cylinder 1 (18), and has no dead volume in its chambers (13).  This one keeps
what the simulation model of section 3 has, as far as a controller can know it:

- **mechanics**: eq. (5) with the full M(q), C(q, qdot) and G(q) of the point-mass
  Lagrangian (:mod:`dynamics`: M11 varies with y1 and y2, C couples the cylinders, G acts
  on both), the friction law (9) with the Coulomb direction ``sgn`` given (held constant
  when differentiated, as the paper's b_2 = F_v2 of eq. 31), the atmospheric rod forces
  (8); no external force (not measured), or the observer's estimate of it (:mod:`observer`);
- **chambers**: the polytropic law (13) of constant temperature T, with the dead volume
  V0 of each chamber (NOTES 1): the effective lengths are ``L_p = l/2 + y + V0_p/S_p`` and
  ``L_n = l/2 - y + V0_n/S_n``;
- **A-T transform** (14) on the effective lengths, so that, exactly as in eq. (16),
  ``dF_pneu/dt = 2 k r T q_mA / l - K_pneu v`` with ``K_pneu = k (P_p S_p / L_p + P_n S_n / L_n)``
  (eq. 15 on the effective lengths); dK_pneu/dt is derived with SymPy.

State ``X`` (layout ``cmf_state``): (y1, y2, v1, v2, F_pneu1, F_pneu2, K_pneu1, K_pneu2);
input ``u`` (layout ``cm_input``): (q_mA2, q_mT2, q_mA1, q_mT1).  Strict-feedback form:
the mechanics depends on F_pneu, not on the flows; dF_pneu/dt on q_mA only; dK_pneu/dt on
(q_mA, q_mT) affinely.  :func:`rhs` checks it.
"""
from __future__ import annotations

import casadi as ca

from . import control_model as cm
from . import dynamics, layout
from ._sym import ParamView

_X = layout.CMF_STATE
_U = layout.CM_INPUT
_M = layout.MEAS


def cylinder_params(P: ParamView, i: int):
    """(S_p, S_n, l, V0_p, V0_n) of cylinder i."""
    return tuple(getattr(P, f"{n}{i}") for n in ("S_p", "S_n", "l", "V0_p", "V0_n"))


def dead_lengths(S_p, S_n, V0_p, V0_n):
    """(V0_p / S_p, V0_n / S_n): the dead volumes as lengths added to the chambers' (13)."""
    return V0_p / S_p, V0_n / S_n


def k_pneu(y, P_p, P_n, S_p, S_n, l, V0_p, V0_n, k):
    """K_pneu = k (P_p S_p / L_p + P_n S_n / L_n): eq. (15) on the effective lengths."""
    return cm.k_pneu(y, P_p, P_n, S_p, S_n, l, k, dead_lengths(S_p, S_n, V0_p, V0_n))


def pneumatic_FK_rates(y, v, F, K, q_A, q_T, S_p, S_n, l, V0_p, V0_n, k, rT):
    """dF_pneu/dt and dK_pneu/dt of one cylinder with dead volumes: eq. (16) derived on the effective lengths."""
    return cm.pneumatic_FK_rates(y, v, F, K, q_A, q_T, S_p, S_n, l, k, rT, dead_lengths(S_p, S_n, V0_p, V0_n))


def joint_forces(X, P: ParamView, sgn):
    """f_pneu - D = F_pneu - F_pext - D(qdot) (N): the joint forces of eq. (5) the model knows, but C and G."""
    Fext = ca.vertcat(*dynamics.rod_atmosphere_forces(P))
    D = ca.vertcat(*dynamics.friction_forces(X[_X["qdot"]], sgn, P))
    return X[_X["F"]] - Fext - D


def mechanics(X, P: ParamView, sgn, F_cart=None):
    """qddot = M(q)^-1 (F_pneu - F_pext - C(q, qdot) - D(qdot) - G(q) + J^T F_cart): eq. (5), full.

    ``F_cart``: an external force on the end effector (eq. 66), e.g. the observer's estimate
    (:mod:`observer`); None: F_e = 0, the paper's control model (it is not measured).
    """
    return dynamics.forward_dynamics(X[_X["q"]], X[_X["qdot"]], joint_forces(X, P, sgn), P, F_cart)


def rhs(X, U, P: ParamView, sgn, F_cart=None):
    """dX/dt of the full control model (layout ``cmf_state``); ``F_cart`` as in :func:`mechanics`."""
    qddot = mechanics(X, P, sgn, F_cart)
    rT = P.r * P.ctl_T
    rates = {"y1": X[_X["v1"]], "y2": X[_X["v2"]], "v1": qddot[0], "v2": qddot[1]}
    for i, (A, T) in ((1, ("q_mA1", "q_mT1")), (2, ("q_mA2", "q_mT2"))):
        S_p, S_n, l, V0_p, V0_n = cylinder_params(P, i)
        dF, dK = pneumatic_FK_rates(X[_X[f"y{i}"]], X[_X[f"v{i}"]], X[_X[f"F_pneu{i}"]], X[_X[f"K_pneu{i}"]],
                                    U[_U[A]], U[_U[T]], S_p, S_n, l, V0_p, V0_n, P.ctl_k, rT)
        rates[f"F_pneu{i}"], rates[f"K_pneu{i}"] = dF, dK
    Xdot = ca.vertcat(*(rates[n] for n in _X.names))
    if ca.depends_on(Xdot[_X["qdot"]], U) or ca.depends_on(Xdot[_X["F"]], U[_U[("q_mT1", "q_mT2")]]):
        raise AssertionError("the full control model is not in strict-feedback form")
    return Xdot


def coulomb_direction(X, P: ParamView):
    """(sgn v1, sgn v2), smoothed: tanh(v_i / ctl_v_sgn), as the paper's controller."""
    return cm.coulomb_direction(cm_state_view(X), P)


def cm_state_view(X):
    """X in the paper's control-model order (layout ``cm_state``), for what both models share."""
    return ca.vertcat(*(X[_X[n]] for n in layout.CM_STATE.names))


def state_from_measurements(meas, P: ParamView):
    """X from what a rig measures (layout ``meas``): F_pneu from eq. (8), K_pneu on the effective lengths."""
    X = {"y1": meas[_M["y1"]], "y2": meas[_M["y2"]], "v1": meas[_M["v1"]], "v2": meas[_M["v2"]]}
    for i, (Pp, Pn) in ((1, ("P_p1", "P_n1")), (2, ("P_p2", "P_n2"))):
        S_p, S_n, l, V0_p, V0_n = cylinder_params(P, i)
        X[f"F_pneu{i}"] = cm.f_pneu(meas[_M[Pp]], meas[_M[Pn]], S_p, S_n)
        X[f"K_pneu{i}"] = k_pneu(X[f"y{i}"], meas[_M[Pp]], meas[_M[Pn]], S_p, S_n, l, V0_p, V0_n, P.ctl_k)
    return ca.vertcat(*(X[n] for n in _X.names))


def chamber_flows(meas, u_AT, P: ParamView):
    """Chamber flows (layout ``q_req``: P1, N1, P2, N2) from (q_mA2, q_mT2, q_mA1, q_mT1)."""
    out = []
    for i, (A, T) in ((1, ("q_mA1", "q_mT1")), (2, ("q_mA2", "q_mT2"))):
        S_p, S_n, l, V0_p, V0_n = cylinder_params(P, i)
        out += list(cm.at_inverse(meas[_M[f"y{i}"]], u_AT[_U[A]], u_AT[_U[T]], l, dead_lengths(S_p, S_n, V0_p, V0_n)))
    return ca.vertcat(*out)
