"""The controllers as the rig sees them: measurements + references -> four voltages.

All share one interface (inputs ``meas``, ``ref``, ``sched``, ``xi`` of :mod:`layout`,
``p``) and one output stage: the four virtual flows (q_mA2, q_mT2, q_mA1, q_mT1) go
through the inverse A-T transform (14) to the requested chamber mass flows ``q_req``;
the inverse valve map (saturated to what each valve can deliver at its chamber
pressure) turns them into the voltages (U_p1, U_n1, U_p2, U_n2).  The laws here stop at
``q_req``: the map is run-time data, an input of the generated controller, and the
registry (``codegen/registry.py``) appends the inverse map
(:class:`valve.Lookup`) to every law the same way.

- ``meas`` = (y1, y2, v1, v2, P_p1, P_n1, P_p2, P_n2): what a rig measures or estimates.
- ``ref`` = the ``ref`` layout (:mod:`layout`): joint references with their derivatives.
- ``sched`` = (K_clx, K_cly, B_cl1, B_cl2, K_clxy): the closed-loop stiffness/damping
  schedule; the backstepping's gains of eq. (63) are evaluated at the reference position
  (y_d1, y_d2), where the transformation (67) is valid (the unloaded equilibrium, section
  7.2); the impedance controller applies eq. (67) at the measured position (its
  docstring); the full-model controller renders K_cart directly (K_clxy is read by it
  alone).
- ``xi`` = the controller's states (layout ``xi``): its two force-loop integrators and the
  external-force observer's two states (:mod:`observer`, run by every controller; its
  estimate is in each law's dict as ``F_hat``, not among the generated outputs: the
  generated ``force_observer`` gives it from the logged meas and xi); ``xi_dot`` is
  returned and the caller integrates it over the control period.
- after the inverse valve map the registry appends the anti-windup stage to every law
  (:mod:`antiwindup`: conditional integration of the force integrators xi1, xi2 while a valve
  saturates or a piston is on its end stop; the observer's states are never held): each law
  here returns the unheld rates, the generated controllers the held ones and the flags ``aw``.
  All three laws have force-loop integrators (the impedance controller's PI integrates the
  same force errors).
"""
from __future__ import annotations

import casadi as ca

from . import backstepping as bs
from . import backstepping_full as bsf
from . import control_model as cm
from . import control_model_full as cmf
from . import dynamics, layout, tuning
from . import observer as obs
from ._sym import ParamView

_M, _R, _S, _X, _U = layout.MEAS, layout.REF, layout.SCHED, layout.CM_STATE, layout.U_AT


def output_stage(meas, u_AT, P: ParamView):
    """(q_mA2, q_mT2, q_mA1, q_mT1) -> the requested chamber flows (layout q_req)."""
    y1, y2 = meas[_M["y1"]], meas[_M["y2"]]
    q_p1, q_n1 = cm.at_inverse(y1, u_AT[_U["q_mA1"]], u_AT[_U["q_mT1"]], P.l1)
    q_p2, q_n2 = cm.at_inverse(y2, u_AT[_U["q_mA2"]], u_AT[_U["q_mT2"]], P.l2)
    return ca.vertcat(q_p1, q_n1, q_p2, q_n2)            # chamber order P1, N1, P2, N2 (layout q_req)


def force_observer(meas, xi, P: ParamView):
    """(F_hat, ds/dt): the external-force observer (:mod:`observer`) on the measurements, every controller's.

    The full control model's joint forces (f_pneu of the pressures, eq. 8, less the
    controller's friction D of eq. 9 with its smoothed Coulomb sign) and the observer state
    ``s`` = xi's group ``obs``.  Every controller runs it (F_hat is logged); the full-model
    controller also uses it (``ctl_full_obs``).
    """
    X = cmf.state_from_measurements(meas, P)
    f_joint = cmf.joint_forces(X, P, cmf.coulomb_direction(X, P))
    return obs.observer(meas[_M["q"]], meas[_M["qdot"]], f_joint, xi[layout.XI["obs"]], P)


def scheduled_gains(ref, sched, P: ParamView):
    """Gains (C1, C2, C5, C6), (K_cl1, K_cl2) and eq. (64) margins at the reference position."""
    q_d = ca.vertcat(ref[_R["y_d1"]], ref[_R["y_d2"]])
    return tuning.gains(q_d, sched[_S["K_cart"]], sched[_S["B_cl"]], P)


class _Symbols:
    def __init__(self):
        self.X = ca.SX.sym("X", _X.size)
        self.U = ca.SX.sym("U", layout.CM_INPUT.size)
        self.ref = ca.SX.sym("ref", _R.size)
        self.C = ca.SX.sym("C", 4)
        self.xi = ca.SX.sym("xi", 2)
        self.sgn = ca.SX.sym("sgn", 2)


def backstepping_laws(P: ParamView, p):
    """A CasADi function (X, ref, C, xi, sgn, f_e, p) -> (z, u, F2s, dF2s, F1s, dF1s) of section 5.

    ``f_e``: the external joint force its model is given (:func:`backstepping.derive`)."""
    s = _Symbols()
    f_e = ca.SX.sym("f_e", 2)
    d = bs.derive(s.X, s.U, s.ref, s.C, s.xi, s.sgn, P, f_e)
    return ca.Function("backstepping_laws", [s.X, s.ref, s.C, s.xi, s.sgn, f_e, p],
                       [d["z"], d["u"], d["F2s"], d["dF2s"], d["F1s"], d["dF1s"]],
                       ["X", "ref", "C", "xi", "sgn", "f_e", "p"], ["z", "u", "F2s", "dF2s", "F1s", "dF1s"])


def backstepping(meas, ref, sched, xi, P: ParamView, p):
    """The backstepping controller of section 5 (Fig. 6).

    With ``ctl_bs_obs`` = 1 (an option, off by default: the paper's design) its model is
    given the observed external force, f_e = J(q)^T F_hat (eq. 66), along which dF*/dt is
    taken (:func:`backstepping.derive`)."""
    laws = backstepping_laws(P, p)
    C, K_cl, _ = scheduled_gains(ref, sched, P)
    X = cm.state_from_measurements(meas, P)
    F_hat, s_dot = force_observer(meas, xi, P)
    f_e = P.ctl_bs_obs * dynamics.external_joint_forces(meas[_M["q"]], F_hat, P)
    z, u_AT, *_ = laws(X, ref, C, xi[layout.XI["force"]], cm.coulomb_direction(X, P), f_e, p)
    q_req = output_stage(meas, u_AT, P)
    xi_dot = ca.vertcat(z[layout.Z["z3"]], z[layout.Z["z7"]], s_dot)
    return dict(xi_dot=xi_dot, z=z, u_AT=u_AT, q_req=q_req, gains=ca.vertcat(C, K_cl), F_hat=F_hat)


def impedance(meas, ref, sched, xi, P: ParamView, p):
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
    q = meas[_M["q"]]
    K_cl = ca.vertcat(*tuning.joint_stiffness(q, sched[_S["K_cart"]], P))      # eq. (67) at the measured (y1, y2)
    G = dynamics.gravity(q, P)
    Fext1, Fext2 = dynamics.rod_atmosphere_forces(P)
    y2, v2, F2, K2, y1, v1, F1, K1 = (X[_X[n]] for n in
                                      ("y2", "v2", "F_pneu2", "K_pneu2", "y1", "v1", "F_pneu1", "K_pneu1"))
    sgn = cm.coulomb_direction(X, P)
    Ff1, Ff2 = (P.ctl_imp_friction * f for f in dynamics.friction_forces((v1, v2), sgn, P))
    r = {n: ref[_R[n]] for n in _R.names}
    F1d = (Fext1 + G[0] + Ff1 - K_cl[0] * (meas[_M["y1"]] - r["y_d1"])
           - sched[_S["B_cl1"]] * (meas[_M["v1"]] - r["v_d1"]))
    F2d = (Fext2 + G[1] + Ff2 - K_cl[1] * (meas[_M["y2"]] - r["y_d2"])
           - sched[_S["B_cl2"]] * (meas[_M["v2"]] - r["v_d2"]))
    err = {"z1": y2 - r["y_d2"], "z2": v2 - r["v_d2"], "z3": F2 - F2d, "z4": K2 - r["K_pneud2"],
           "z5": y1 - r["y_d1"], "z6": v1 - r["v_d1"], "z7": F1 - F1d, "z8": K1 - r["K_pneud1"]}
    e = ca.vertcat(*(err[n] for n in layout.Z.names))
    rT = P.r * P.ctl_T
    xi_F2, xi_F1 = xi[layout.XI["xi1"]], xi[layout.XI["xi2"]]
    qA2 = P.l2 / (2 * P.ctl_k * rT) * (K2 * v2 - P.C3 * err["z3"] - P.Ki3 * xi_F2)
    qA1 = P.l1 / (2 * P.ctl_k * rT) * (K1 * v1 - P.C7 * err["z7"] - P.Ki7 * xi_F1)
    # stiffness loops: solve the control model's dK/dt for q_mT (affine), as in steps 4, 8
    uA2, uT2, uA1, uT1 = (s.U[_U[n]] for n in ("q_mA2", "q_mT2", "q_mA1", "q_mT1"))
    dK = ca.substitute(ca.vertcat(Xdot[_X["K_pneu2"]], Xdot[_X["K_pneu1"]]), s.X, X)
    dK = ca.substitute(dK, ca.vertcat(uA2, uA1), ca.vertcat(qA2, qA1))
    a2, b2 = bs.affine(dK[0], uT2)
    a1, b1 = bs.affine(dK[1], uT1)
    qT2 = (r["dK_pneud2"] - P.C4 * err["z4"] - a2) / b2
    qT1 = (r["dK_pneud1"] - P.C8 * err["z8"] - a1) / b1
    flows = {"q_mA2": qA2, "q_mT2": qT2, "q_mA1": qA1, "q_mT1": qT1}
    u_AT = ca.vertcat(*(flows[n] for n in _U.names))
    q_req = output_stage(meas, u_AT, P)
    C, _, _ = scheduled_gains(ref, sched, P)
    F_hat, s_dot = force_observer(meas, xi, P)
    return dict(xi_dot=ca.vertcat(err["z3"], err["z7"], s_dot), z=e, u_AT=u_AT, q_req=q_req,
                gains=ca.vertcat(C, K_cl), F_hat=F_hat)


def backstepping_full(meas, ref, sched, xi, P: ParamView, p):
    """The full-model backstepping controller (:mod:`backstepping_full`): stiffness in Cartesian space.

    Not in the paper.  Same measurements and the same pneumatic inner loop as the paper's
    controller (F_pneu and K_pneu tracking, A-T transform, inverse valve map); its control
    model (:mod:`control_model_full`) keeps the full M, C, G, friction, the rod forces and
    the dead volumes, and its A-T transform works on the effective chamber lengths.  The
    logged ``gains`` are C1, C2, C5, C6 = 0 (this law has none) and the joint stiffnesses
    diag(J^T K_cart J) at the reference (eq. 67), which eq. (68) and the settling
    criterion read.
    """
    X_s, U_s = ca.SX.sym("X", layout.CMF_STATE.size), ca.SX.sym("U", layout.CM_INPUT.size)
    ref_s, sched_s, xi_s, sgn_s, F_s = (ca.SX.sym(n, m) for n, m in (("ref", _R.size), ("sched", _S.size),
                                                                    ("xi", layout.XI.size), ("sgn", 2),
                                                                    ("F_hat", layout.F_HAT.size)))
    d = bsf.derive(X_s, U_s, ref_s, sched_s, xi_s, sgn_s, P, F_s)
    err = lambda x, r: X_s[layout.CMF_STATE[x]] - ref_s[_R[r]]          # noqa: E731
    z_of = {"z1": err("y2", "y_d2"), "z2": err("v2", "v_d2"), "z3": d["z_F"][1], "z4": d["z_K"][1],
            "z5": err("y1", "y_d1"), "z6": err("v1", "v_d1"), "z7": d["z_F"][0], "z8": d["z_K"][0]}
    laws = ca.Function("backstepping_full_laws", [X_s, ref_s, sched_s, xi_s, sgn_s, F_s, p],
                       [ca.vertcat(*(z_of[n] for n in layout.Z.names)), d["u"]],
                       ["X", "ref", "sched", "xi", "sgn", "F_hat", "p"], ["z", "u"])
    X = cmf.state_from_measurements(meas, P)
    F_hat, s_dot = force_observer(meas, xi, P)
    z, u_AT = laws(X, ref, sched, xi, cmf.coulomb_direction(X, P), P.ctl_full_obs * F_hat, p)
    q_req = cmf.chamber_flows(meas, u_AT, P)
    q_d = ca.vertcat(ref[_R["y_d1"]], ref[_R["y_d2"]])
    K_cl = ca.vertcat(*tuning.joint_stiffness(q_d, sched[_S["K_cart"]], P, sched[_S["K_clxy"]]))
    xi_dot = ca.vertcat(z[layout.Z["z3"]], z[layout.Z["z7"]], s_dot)
    return dict(xi_dot=xi_dot, z=z, u_AT=u_AT, q_req=q_req, gains=ca.vertcat(ca.SX.zeros(4), K_cl), F_hat=F_hat)
