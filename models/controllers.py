"""The two controllers as the rig sees them: measurements + references -> four voltages.

Both share one interface (inputs ``meas`` (8), ``ref`` (12), ``sched`` (4), ``xi`` (2),
``p``) and one output stage: the four virtual flows (q_mA2, q_mT2, q_mA1, q_mT1) go
through the inverse A-T transform (14) to chamber mass flows, then through the inverse
valve map (saturated to what each valve can deliver at its chamber pressure) to the
voltages (U_p1, U_n1, U_p2, U_n2).

- ``meas`` = (y1, y2, v1, v2, P_p1, P_n1, P_p2, P_n2): what a rig measures or estimates.
- ``ref`` = :data:`backstepping.REF_NAMES`: joint references with their derivatives.
- ``sched`` = (K_clx, K_cly, B_cl1, B_cl2): the closed-loop stiffness/damping schedule;
  the gains of eq. (63) are evaluated at the reference position (y_d1, y_d2), where the
  transformation (67) is valid (the unloaded equilibrium, section 7.2).
- ``xi`` = the controller's two integrator states; ``xi_dot`` is returned and the caller
  integrates it over the control period.
"""
from __future__ import annotations

import casadi as ca

from . import backstepping as bs
from . import control_model as cm
from . import dynamics, tuning, valve
from ._sym import ParamView

IMPEDANCE_ERROR_NAMES = ("e_y2", "e_v2", "e_F2", "e_K2", "e_y1", "e_v1", "e_F1", "e_K1")


def output_stage(table: valve.ValveTable, meas, u_AT, P: ParamView):
    """(q_mA2, q_mT2, q_mA1, q_mT1) -> requested chamber flows, voltages, delivered flows."""
    y1, y2 = meas[0], meas[1]
    q_p1, q_n1 = cm.at_inverse(y1, u_AT[2], u_AT[3], P.l1)
    q_p2, q_n2 = cm.at_inverse(y2, u_AT[0], u_AT[1], P.l2)
    q_req = ca.vertcat(q_p1, q_n1, q_p2, q_n2)
    U, q_sat = [], []
    for i in range(4):
        ui, qi = valve.map_voltage(table, q_req[i], meas[4 + i])
        U.append(ui)
        q_sat.append(qi)
    return q_req, ca.vertcat(*U), ca.vertcat(*q_sat)


def scheduled_gains(ref, sched, P: ParamView):
    """Gains (C1, C2, C5, C6), (K_cl1, K_cl2) and eq. (64) margins at the reference position."""
    q_d = ca.vertcat(ref[0], ref[4])
    return tuning.gains(q_d, sched[0:2], sched[2:4], P)


class _Symbols:
    def __init__(self):
        self.X = ca.SX.sym("X", 8)
        self.U = ca.SX.sym("U", 4)
        self.ref = ca.SX.sym("ref", bs.N_REF)
        self.C = ca.SX.sym("C", 4)
        self.xi = ca.SX.sym("xi", 2)
        self.sgn = ca.SX.sym("sgn", 2)


def backstepping_laws(P: ParamView, p):
    """A CasADi function (X, ref, C, xi, sgn, p) -> (z, u, F2s, dF2s, F1s, dF1s) of section 5."""
    s = _Symbols()
    d = bs.derive(s.X, s.U, s.ref, s.C, s.xi, s.sgn, P)
    return ca.Function("backstepping_laws", [s.X, s.ref, s.C, s.xi, s.sgn, p],
                       [d["z"], d["u"], d["F2s"], d["dF2s"], d["F1s"], d["dF1s"]],
                       ["X", "ref", "C", "xi", "sgn", "p"], ["z", "u", "F2s", "dF2s", "F1s", "dF1s"])


def backstepping(table: valve.ValveTable, meas, ref, sched, xi, P: ParamView, p):
    """The backstepping controller of section 5 (Fig. 6)."""
    laws = backstepping_laws(P, p)
    C, K_cl, _ = scheduled_gains(ref, sched, P)
    X = cm.state_from_measurements(meas, P)
    z, u_AT, *_ = laws(X, ref, C, xi, cm.coulomb_direction(X, P), p)
    q_req, U, q_sat = output_stage(table, meas, u_AT, P)
    xi_dot = ca.vertcat(z[2], z[6])
    return dict(U=U, xi_dot=xi_dot, z=z, u_AT=u_AT, q_req=q_req, q_sat=q_sat,
                gains=ca.vertcat(C, K_cl))


def impedance(table: valve.ValveTable, meas, ref, sched, xi, P: ParamView, p):
    """Linear joint-space impedance controller with gravity compensation (section 7, Fig. 7).

    The paper's Fig. 7 is not in the text; this is the design used here, stated fully:

    - outer loop, per cylinder i, a spring-damper about the reference plus the model
      forces (atmosphere on the rod, eq. 8, gravity G(q) of eq. 9, and the friction D of
      eq. 9 scaled by ``ctl_imp_friction``), no force sensor::

          F_di = F_pext_i + G_i(q) + c_f D_i(v) - K_cl_i (y_i - y_di) - B_cl_i (v_i - v_di)

      Friction compensation is not stated in the paper; without it (c_f = 0) Coulomb
      friction holds the pistons short of F/K_cl during the slow end of each disturbance
      plateau and the measured single-axis stiffness of Table 4 comes out 6-68 % high
      (docs/findings.md), where the paper finds the two controllers alike (section 7.2);
      with K_cl_i from eq. (67) evaluated at the measured position (y1, y2) and B_cl_i
      from the schedule.  The paper writes the joint stiffnesses as K_cl(y1, y2) through
      J(y1, y2) (eqs. 65, 67).  Evaluated at the reference instead, the controller is a
      joint spring of fixed stiffness: under the diagonal load of Table 4 the arm
      r2 = y2 + k2 shortens by about 30 mm at 50 N, the tangential Cartesian stiffness
      grows as 1/r2^2 and the diagonal E_y comes out near +9.5 % where the paper prints
      -10.06 %.  At the measured position K_cl1(q) ~ K_cly r2^2 (dtheta1/dy1)^2 follows
      the arm and the diagonal E_y has the paper's sign and size (-9.07 % at 1500 N/m;
      docs/findings.md, :mod:`birthsim.statics`).  The logged ``gains`` are C1, C2, C5, C6
      at the reference (used by no law here; kept for the log) and the K_cl1, K_cl2
      actually applied;
    - inner pneumatic force loop through the A-T transform: PI on the force error with the
      compression term of (16) compensated, no feedforward of dF_di/dt (that is what makes
      it linear)::

          q_mAi = l_i / (2 k r T) (K_pneui v_i - C_F e_Fi - K_iF int e_Fi),  e_Fi = F_pneui - F_di

      with (C_F, K_iF) = (C3, K_i3) for cylinder 2 and (C7, K_i7) for cylinder 1;
    - pneumatic stiffness loop: the same law as steps 4 and 8 of the backstepping
      controller (dK_pneui/dt = dK_pneudi/dt - C e_Ki through the control model), so both
      controllers track K_pneud alike and differ only in the position/force loops.
    """
    s = _Symbols()
    Xdot = cm.rhs(s.X, s.U, P)
    X = cm.state_from_measurements(meas, P)
    q = ca.vertcat(meas[0], meas[1])
    K_cl = ca.vertcat(*tuning.joint_stiffness(q, sched[0:2], P))      # eq. (67) at the measured (y1, y2)
    G = dynamics.gravity(q, P)
    Fext1 = P.P_atm * (P.S_p1 - P.S_n1)
    Fext2 = P.P_atm * (P.S_p2 - P.S_n2)
    y2, v2, F2, K2, y1, v1, F1, K1 = (X[i] for i in range(8))
    sgn = cm.coulomb_direction(X, P)
    Ff1 = P.ctl_imp_friction * (P.F_c1 * sgn[0] + P.F_v1 * v1)
    Ff2 = P.ctl_imp_friction * (P.F_c2 * sgn[1] + P.F_v2 * v2)
    F1d = Fext1 + G[0] + Ff1 - K_cl[0] * (meas[0] - ref[0]) - B_of(sched, 0) * (meas[2] - ref[1])
    F2d = Fext2 + G[1] + Ff2 - K_cl[1] * (meas[1] - ref[4]) - B_of(sched, 1) * (meas[3] - ref[5])
    e = ca.vertcat(y2 - ref[4], v2 - ref[5], F2 - F2d, K2 - ref[10],
                   y1 - ref[0], v1 - ref[1], F1 - F1d, K1 - ref[8])
    rT = P.r * P.ctl_T
    qA2 = P.l2 / (2 * P.ctl_k * rT) * (K2 * v2 - P.C3 * e[2] - P.Ki3 * xi[0])
    qA1 = P.l1 / (2 * P.ctl_k * rT) * (K1 * v1 - P.C7 * e[6] - P.Ki7 * xi[1])
    # stiffness loops: solve the control model's dK/dt for q_mT (affine), as in steps 4, 8
    dK = ca.substitute(ca.vertcat(Xdot[3], Xdot[7]), s.X, X)
    dK = ca.substitute(dK, ca.vertcat(s.U[0], s.U[2]), ca.vertcat(qA2, qA1))
    a2, b2 = bs.affine(dK[0], s.U[1])
    a1, b1 = bs.affine(dK[1], s.U[3])
    qT2 = (ref[11] - P.C4 * e[3] - a2) / b2
    qT1 = (ref[9] - P.C8 * e[7] - a1) / b1
    u_AT = ca.vertcat(qA2, qT2, qA1, qT1)
    q_req, U, q_sat = output_stage(table, meas, u_AT, P)
    C, _, _ = scheduled_gains(ref, sched, P)
    return dict(U=U, xi_dot=ca.vertcat(e[2], e[6]), z=e, u_AT=u_AT, q_req=q_req, q_sat=q_sat,
                gains=ca.vertcat(C, K_cl))


def B_of(sched, i):
    """B_cl1 (i = 0) or B_cl2 (i = 1) of the schedule (K_clx, K_cly, B_cl1, B_cl2)."""
    return sched[2 + i]
