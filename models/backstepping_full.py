"""A backstepping position and stiffness controller derived on the full model, stiffness in Cartesian space.

Not in the paper: the paper's design (section 5, :mod:`backstepping`) is derived on the
simplified control model (17), (18) and renders its stiffness in joint coordinates
through eq. (67), which holds only at the unloaded reference pose.  This design keeps
the structure of section 5 -- position errors, a virtual pneumatic force, a force loop
with an integrator, a pneumatic stiffness loop, each step solving the model for the
control that gives a chosen closed loop -- on the full control model of
:mod:`control_model_full`, over the vector of both cylinders at once (M(q) and
C(q, qdot) couple them), with the errors defined through the FKM:

1. ``e = fkm(q) - p_d`` and ``de = J(q) qdot - pdot_d`` (Cartesian position and velocity
   errors; ``p_d = fkm(q_d)`` and its derivatives from the joint reference jet, eq. 22).
2. **Virtual force** F* (joint pneumatic forces, N) solves the model's Cartesian
   acceleration for the wanted closed loop

       M (pddot - pddot_d) = -K_cart e - B_cart de                          (a)

   where ``pddot = d/dt (J qdot)`` along the full mechanics, affine in F_pneu (checked).
   Equivalently F* = F_pext + D + G + J^T (M pddot_d - K_cart e - B_cart de) - (M J^T Jdot
   qdot - C): the plant's own rigid-body dynamics (5) with the controller's spring and
   damper acting at the end effector.  At rest under an external Cartesian force F_c
   the plant satisfies (5) with f_e = J^T F_c; with F_pneu = F*, (a) gives
   ``K_cart e = F_c``: the deflection is ``K_cart^-1 F_c`` for the full nonlinear kinematics,
   at any pose, with no linearisation at the reference (the deflection law).
3. **Force loop**: ``z_F = F_pneu - F*``, ``xi = int z_F dt``; q_mA solves
   ``dz_F/dt = -C_F z_F - K_iF xi - (M G_F)^T de`` with ``G_F = d pddot / dF_pneu`` (the term
   that cancels the coupling of z_F into (a)); C_F = diag(C7, C3), the paper's gains of
   the same loops (section 7), and K_iF = ctl_full_Ki I (3000 1/s^2 by default, twice the
   paper's K_i3 = K_i7: with the exact feedforward dF*/dt the integrator has only the
   chamber-model mismatch to reject, and a faster one lowers the tracking error of 7.1 by
   30-44 %; at equal integral gains it is 0.52 / 0.48 (x / y) of the impedance controller's:
   docs/findings.md gives both).  dF*/dt is the chain rule along the
   full control model and the reference rates, with the Coulomb direction held constant
   (as the paper's b_2 = F_v2), the model carrying the external force observed by
   :mod:`observer` (F_hat, parameter ``ctl_full_obs``; :func:`derive` says why F* itself does
   not change, so the law still yields to a push).
4. **Pneumatic stiffness loop**: q_mT solves ``dz_K/dt = -C_K z_K`` with ``z_K = K_pneu - K_pneud``,
   C_K = diag(C8, C4) (as steps 4 and 8 of the paper).

Lyapunov function (:func:`lyapunov`)::

    V = 1/2 M de^T de + 1/2 e^T K_cart e + 1/2 z_F^T z_F + 1/2 xi^T K_iF xi + 1/2 z_K^T z_K

and along the nominal closed loop -- the control model of :mod:`control_model_full`
closed by these laws, applied continuously, with K_cart constant and the Coulomb direction
sgn held constant --

    dV/dt = -de^T B_cart de - z_F^T C_F z_F - z_K^T C_K z_K <= 0            (b)

negative semi-definite (the position error enters only through de).  That is what is
proven (symbolically by the verifier, ``full.lyapunov``; along trajectories of that model
by the tests), and all that is: for a constant reference (autonomous nominal loop) with
K_cart and B_cart positive definite, LaSalle's invariance principle gives asymptotic
convergence (de = 0, z_F = 0 and (a) give e = 0); tracking a moving reference makes the
loop time-varying, which LaSalle does not cover (Barbalat's lemma gives de, z_F, z_K -> 0
on the nominal model).  It is not a statement about the implemented loop: there the plant
is not the control model, the controller re-evaluates sgn every period and holds its
controls over the 1 ms period, and V increases over 43.5 % of the periods of tracking 7.1
and 34.6 % of the disturbance run 7.2 (measured along the paper's runs: docs/findings.md, the Lyapunov rate).

The weights are the paper's (unit weights on the squared errors, eqs. 32, 48, 55): V
adds an energy (J) to squared forces (N^2), and the cross term of step 3 adds a velocity
to a force rate; each cancellation is exact in SI units, so the claim (b) holds, but V
is a Lyapunov function, not an energy.

**Damping in Cartesian coordinates.**  ``B_cart = J(q_d)^-T diag(B_cl1, B_cl2) J(q_d)^-1``:
the schedule's joint dampings (the paper's B_cl1, B_cl2 of eq. 62) carried to the end
effector by the congruence at the reference, so that one schedule means the same physical
damping for every controller near the reference pose, while the damping force is a
Cartesian viscous force (passive, and (b) holds for any positive definite B_cart).  The
stiffness is Cartesian by construction: ``K_cart = [[K_clx, K_clxy], [K_clxy, K_cly]]``,
any symmetric positive definite matrix (the paper's diagonal one with K_clxy = 0).
"""
from __future__ import annotations

import casadi as ca

from . import backstepping as bs
from . import control_model_full as cmf
from . import kinematics as kin
from . import layout
from ._sym import ParamView

_X, _U, _R, _S = layout.CMF_STATE, layout.CM_INPUT, layout.REF, layout.SCHED


def cartesian_reference(ref, P: ParamView):
    """(p_d, pdot_d) of the joint reference (eqs. 3, 65): fkm(q_d) and J(q_d) v_d."""
    q_d = ref[_R[("y_d1", "y_d2")]]
    v_d = ref[_R[("v_d1", "v_d2")]]
    return kin.fkm(q_d, P), kin.jacobian(q_d, P) @ v_d


def stiffness_matrix(sched):
    """K_cart (2x2, N/m) of the schedule: [[K_clx, K_clxy], [K_clxy, K_cly]] (symmetric)."""
    Kx, Ky, Kxy = (sched[_S[n]] for n in ("K_clx", "K_cly", "K_clxy"))
    return ca.blockcat([[Kx, Kxy], [Kxy, Ky]])


def damping_matrix(ref, sched, P: ParamView):
    """B_cart = J(q_d)^-T diag(B_cl1, B_cl2) J(q_d)^-1 (N s/m): the joint dampings at the end effector."""
    J = kin.jacobian(ref[_R[("y_d1", "y_d2")]], P)
    Jinv = ca.inv(J)
    return Jinv.T @ ca.diag(sched[_S["B_cl"]]) @ Jinv


def derive(X, U, ref, sched, xi, sgn, P: ParamView, F_hat=None) -> dict:
    """The laws as expressions in the symbols X (cmf_state), U (cm_input), ref, sched, xi, sgn (and F_hat).

    ``xi`` is the integrator layout (xi1 = int z_F2, xi2 = int z_F1, as the paper's z3i,
    z7i); ``sgn`` = (sgn v1, sgn v2) of the Coulomb friction, held constant in the
    derivatives; ``F_hat`` (N, Cartesian) the external force the model is given
    (the observer's estimate, :mod:`observer`; None: none, the model of the paper's section
    4), held constant in the derivatives.  Returns e, de, F* (joint order), dF*/dt, z_F,
    z_K, the real controls ``u`` (layout cm_input) as functions of (X, ref, sched, xi, sgn,
    F_hat), the model's Xdot and the pieces of the Lyapunov function.

    **With the external force in the model** (step 2 of the module docstring), the wanted
    closed loop is the requested mass-spring-damper driven by that force,
    ``M (pddot - pddot_d) = -K_cart e - B_cart de + F_e``, and the model's acceleration
    gains ``J M(q)^-1 J^T F_e = F_e / M`` (the point mass, M(q) = M J^T J): F_e is on both
    sides, so F* does not depend on it -- the law renders the stiffness, it yields to the
    push instead of rejecting it, and the static deflection stays K_cart^-1 F_e.  F* is
    therefore solved on the model without F_e (the same expression) and only its
    derivative changes: dF*/dt is the chain rule along the model *with* F_hat, whose
    qddot carries M(q)^-1 J^T F_hat.  Without it, under a push the model sees an
    acceleration -M(q)^-1 J^T F_e that does not exist, dF*/dt carries it through
    dF*/dqdot, and the integrator has to cancel it (K_iF xi ~ -7e3 N/s at rest under 50 N,
    docs/findings.md): the transients depart from the requested impedance.
    """
    Xdot0 = cmf.rhs(X, U, P, sgn)
    Xdot = Xdot0 if F_hat is None else cmf.rhs(X, U, P, sgn, F_hat)
    refdot = bs.ref_rate(ref)
    dt0 = lambda expr: ca.jtimes(expr, X, Xdot0) + ca.jtimes(expr, ref, refdot)   # noqa: E731
    dt = lambda expr: ca.jtimes(expr, X, Xdot) + ca.jtimes(expr, ref, refdot)     # noqa: E731
    q, qdot, F, K = (X[_X[g]] for g in ("q", "qdot", "F", "K"))
    p_d, pdot_d = cartesian_reference(ref, P)
    pddot_d = ca.jtimes(pdot_d, ref, refdot)
    pos, J = kin.fkm(q, P), kin.jacobian(q, P)
    e, de = pos - p_d, J @ qdot - pdot_d
    Kc, Bc = stiffness_matrix(sched), damping_matrix(ref, sched, P)
    # step 2: the model's Cartesian acceleration is affine in F_pneu: solve (a) for F*
    pddot = dt0(J @ qdot)
    G_F = ca.jacobian(pddot, F)
    if ca.depends_on(G_F, F):
        raise AssertionError("pddot is not affine in F_pneu")
    a0 = ca.substitute(pddot, F, ca.SX.zeros(2))
    target = pddot_d - (Kc @ e + Bc @ de) / P.M
    F_star = ca.solve(G_F, target - a0)
    if ca.depends_on(F_star, ref[_R[bs.NOT_DIFFERENTIATED]]):
        raise AssertionError("F* depends on a reference whose rate is not supplied")
    dF_star = dt(F_star)
    if ca.depends_on(dF_star, U):
        raise AssertionError("dF*/dt depends on the controls: the model is not in strict-feedback form")
    # step 3: force loop, one q_mA per cylinder (each dF_pneu_i/dt is affine in its q_mA_i)
    z_F = F - F_star
    xi_F = ca.vertcat(xi[layout.XI["xi2"]], xi[layout.XI["xi1"]])          # (int z_F1, int z_F2)
    C_F, Ki_F, C_K = ca.vertcat(P.C7, P.C3), ca.vertcat(P.ctl_full_Ki, P.ctl_full_Ki), ca.vertcat(P.C8, P.C4)
    cross = (P.M * G_F).T @ de
    dzF_want = -C_F * z_F - Ki_F * xi_F - cross
    flows = {}
    for i, A in enumerate(("q_mA1", "q_mA2")):
        a, b = bs.affine(Xdot[_X["F"]][i], U[_U[A]])
        flows[A] = (dF_star[i] + dzF_want[i] - a) / b
    # step 4: stiffness loop, q_mT after q_mA is known
    K_d = ref[_R[("K_pneud1", "K_pneud2")]]
    dK_d = ref[_R[("dK_pneud1", "dK_pneud2")]]
    z_K = K - K_d
    for i, (A, T) in enumerate((("q_mA1", "q_mT1"), ("q_mA2", "q_mT2"))):
        a, b = bs.affine(ca.substitute(Xdot[_X["K"]][i], U[_U[A]], flows[A]), U[_U[T]])
        flows[T] = (dK_d[i] - C_K[i] * z_K[i] - a) / b
    u = ca.vertcat(*(flows[n] for n in _U.names))
    if ca.depends_on(u, U):
        raise AssertionError("a real control depends on a control not yet designed")
    return dict(e=e, de=de, F_star=F_star, dF_star=dF_star, z_F=z_F, z_K=z_K, xi_F=xi_F, u=u, Xdot=Xdot,
                K_cart=Kc, B_cart=Bc, C_F=C_F, Ki_F=Ki_F, C_K=C_K, G_F=G_F,
                F_hat=ca.SX.zeros(2) if F_hat is None else F_hat)


def lyapunov(d: dict, P: ParamView):
    """V of the module docstring, from the dict of :func:`derive`."""
    e, de, z_F, z_K, xi_F = d["e"], d["de"], d["z_F"], d["z_K"], d["xi_F"]
    return (0.5 * P.M * ca.dot(de, de) + 0.5 * ca.dot(e, d["K_cart"] @ e) + 0.5 * ca.dot(z_F, z_F)
            + 0.5 * ca.dot(xi_F, d["Ki_F"] * xi_F) + 0.5 * ca.dot(z_K, z_K))


def lyapunov_rate_claimed(d: dict):
    """dV/dt as claimed in (b): -de^T B_cart de - z_F^T C_F z_F - z_K^T C_K z_K (+ de^T F_hat, see below).

    Along the model with the external force F_hat of :func:`derive` the closed loop is
    M (pddot - pddot_d) = -K_cart e - B_cart de + M G_F z_F + F_hat, so (b) gains the power
    de^T F_hat the force puts in: the loop is passive from F_e to the end effector's velocity error.
    """
    de, z_F, z_K = d["de"], d["z_F"], d["z_K"]
    return (-ca.dot(de, d["B_cart"] @ de) - ca.dot(z_F, d["C_F"] * z_F) - ca.dot(z_K, d["C_K"] * z_K)
            + ca.dot(de, d["F_hat"]))


def lyapunov_rate(d: dict, X, ref, xi, U, P: ParamView):
    """dV/dt along the nominal closed loop (control model, sgn held): the chain rule of V with U = u (the laws)
    and dxi/dt = z_F."""
    V = lyapunov(d, P)
    refdot = bs.ref_rate(ref)
    Xdot_cl = ca.substitute(d["Xdot"], U, d["u"])
    rates = {"xi1": d["z_F"][1], "xi2": d["z_F"][0]}              # layout xi: (int z_F2, int z_F1, observer)
    xidot = ca.vertcat(*(rates.get(n, ca.SX(0)) for n in layout.XI.names))   # V does not read the observer
    return ca.jtimes(V, X, Xdot_cl) + ca.jtimes(V, ref, refdot) + ca.jtimes(V, xi, xidot)
