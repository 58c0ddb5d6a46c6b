"""Rigid-body dynamics of the robot, eq. (5), derived from a Lagrangian (section 3.2).

Assumptions of section 3.2: rigid links, no friction in the revolute joints, only the
end-effector mass M as a point mass at O2 (no inertia).  Then with ``pos = fkm(q)``

    T = M/2 |d pos/dt|^2 = 1/2 qdot^T M(q) qdot,     M(q) = M J^T J,
    V = M g y_c,

and Lagrange's equations give eq. (5)

    M(q) qddot + C(q, qdot) + D(qdot) + G(q) = f_pneu + f_e,

with ``C = (dM/dt) qdot - 1/2 d(qdot^T M qdot)/dq`` and ``G = dV/dq``.  Nothing of
eq. (6) or the G of eq. (9) is typed here: the tests compare these derivations with the
paper's closed forms.  Joint order: (cylinder 1, cylinder 2) = (y1, y2).
"""
from __future__ import annotations

import casadi as ca

from . import kinematics as kin
from ._sym import ParamView, smooth_sign


def mass_matrix(q, P: ParamView):
    """M(q) = M J^T J of the point mass at O2 (2x2, kg for y1 and y2 in m)."""
    J = kin.jacobian(q, P)
    return P.M * (J.T @ J)


def coriolis(q, qdot, P: ParamView):
    """Centrifugal and Coriolis vector C(q, qdot) of eq. (5) (N), from the Lagrangian."""
    Mq = mass_matrix(q, P)
    Mdot_qdot = ca.jtimes(Mq @ qdot, q, qdot)          # (dM/dt) qdot
    kinetic = 0.5 * qdot.T @ Mq @ qdot
    return Mdot_qdot - ca.gradient(kinetic, q)


def potential(q, P: ParamView):
    """Gravity potential M g y_c (J)."""
    return P.M * P.g * kin.fkm(q, P)[1]


def gravity(q, P: ParamView):
    """G(q) = dV/dq of eq. (5) (N)."""
    return ca.gradient(potential(q, P), q)


def friction_forces(qdot, sgn, P: ParamView):
    """F_f1, F_f2 of eq. (9) for a given Coulomb direction ``sgn`` = (sgn v1, sgn v2) (N).

    The one friction law of the project: the plant (:func:`friction`), the control model
    and the controllers call it, each with the sign it uses (the controllers hold theirs
    constant when they differentiate, see :mod:`backstepping`).
    """
    return (P.F_c1 * sgn[0] + P.F_v1 * qdot[0],
            P.F_c2 * sgn[1] + P.F_v2 * qdot[1])


def friction(qdot, P: ParamView):
    """D(qdot) of eq. (9): Coulomb + viscous friction of the pistons (N).

    sgn(v) is replaced by tanh(v / v_sgn): the force is continuous and zero at rest, so a
    fixed-step integrator does not chatter; for |v| >> v_sgn it is the paper's model.
    Stiction is not modelled (the paper's model has none either).
    """
    sgn = (smooth_sign(qdot[0], P.v_sgn), smooth_sign(qdot[1], P.v_sgn))
    return ca.vertcat(*friction_forces(qdot, sgn, P))


def rod_atmosphere_forces(P: ParamView):
    """F_pext1, F_pext2 of eq. (8): the atmosphere on the rod side areas (N)."""
    return P.P_atm * (P.S_p1 - P.S_n1), P.P_atm * (P.S_p2 - P.S_n2)


def pneumatic_forces(Pch, P: ParamView):
    """F_pneu_i and F_pext_i of eq. (8), Pch = (P_p1, P_n1, P_p2, P_n2) absolute (Pa)."""
    F1 = Pch[0] * P.S_p1 - Pch[1] * P.S_n1
    F2 = Pch[2] * P.S_p2 - Pch[3] * P.S_n2
    return ca.vertcat(F1, F2), ca.vertcat(*rod_atmosphere_forces(P))


def f_pneu(Pch, P: ParamView):
    """f_pneu of eq. (9): F_pneu_i - F_pext_i (N)."""
    F, Fext = pneumatic_forces(Pch, P)
    return F - Fext


def external_joint_forces(q, F_cart, P: ParamView):
    """f_e = J^T (F_ex, F_ey) of eq. (66) (N)."""
    return kin.jacobian(q, P).T @ F_cart


def end_stop_forces(q, qdot, P: ParamView):
    """Stroke end stops: a penalty spring-damper beyond y_i = +/- l_i/2 (N).

    Not in the paper (its simulations stay inside the stroke); it keeps the state
    finite when a controller drives a piston into its cap.
    """
    out = []
    for y, v, l in ((q[0], qdot[0], P.l1), (q[1], qdot[1], P.l2)):
        over = ca.fmax(y - l / 2, 0)
        under = ca.fmin(y + l / 2, 0)
        pen = over + under                                  # signed penetration
        contact = ca.if_else(pen != 0, 1, 0)
        out.append(-P.k_stop * pen - P.b_stop * v * contact)
    return ca.vertcat(*out)


def acceleration(q, qdot, Pch, F_cart, P: ParamView):
    """qddot from eq. (5) with f_pneu (9), f_e (66) and the end stops."""
    rhs = (f_pneu(Pch, P) + external_joint_forces(q, F_cart, P) + end_stop_forces(q, qdot, P)
           - coriolis(q, qdot, P) - friction(qdot, P) - gravity(q, P))
    return ca.solve(mass_matrix(q, P), rhs)
