"""The estimator's process model: the acceleration the pressures explain (eq. 5).

The control loop measures the four chamber pressures at the control rate, accurately
(0.2 % of span, NOTES 3), but the pose only at the tracker's rate and with noise.  The
Kalman estimator (``codegen/c/birthsim_sense.c``, ``est_kind`` 1) therefore predicts
the pistons between tracker samples with eq. (5) solved for the acceleration,

    q'' = M(q)^-1 (f_pneu(P) - C(q, q') - D(q') - G(q)) + d,

with the controller's friction D (eq. 9), where ``d`` collects what the loop cannot know:
the external force J^T F_e (eq. 66), the end stops and any model error (friction beyond the
model, stiction).  Without D in the prediction, ``d`` would have to follow the friction
force, which near rest switches as fast as the chamber force it balances.  The
estimator carries ``d`` as a slowly varying state corrected by the tracker's samples.  The
parameters are the controller's (the loop knows no other model).
"""
from __future__ import annotations

import casadi as ca

from . import dynamics
from ._sym import ParamView, smooth_sign


def known_acceleration(q, qdot, Pch, v_sgn, P: ParamView):
    """M^-1 (f_pneu - C - D - G): eq. (5) without the external force (m/s^2), and its Jacobians in qdot, q.

    D is the controller's friction model (eq. 9: F_c, F_v of ``P``) with the Coulomb sign
    smoothed by tanh(v / ``v_sgn``), the estimator's own smoothing (its setting ``v_sgn``):
    with the controllers' 2 mm/s the model would hold a slowly sliding piston at rest, and
    only a large d could move it (the velocity near rest would not be observable).  Near
    rest that term is stiff (F_c / v_sgn / M, hundreds to thousands of 1/s), so the
    estimator steps it linearly implicitly:
    dv = (I - dt A)^-1 dt (a + d) with A = da/dqdot; its covariance step needs da/dq as well.
    Both Jacobians are CasADi's (exact, not typed).
    """
    sgn = (smooth_sign(qdot[0], v_sgn), smooth_sign(qdot[1], v_sgn))
    friction = ca.vertcat(*dynamics.friction_forces(qdot, sgn, P))
    a = dynamics.forward_dynamics(q, qdot, dynamics.f_pneu(Pch, P) - friction, P)
    return a, ca.jacobian(a, qdot), ca.jacobian(a, q)
