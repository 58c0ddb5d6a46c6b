"""An external-force observer: the end-effector force estimated from the model, with no force sensor.

The paper's control model leaves the external forces out ("defined as disturbances and
they are not measured", end of section 4), and its conclusion (section 9) proposes "a
robust observer for the external disturbance force".  This is a generalized-momentum
observer (A. De Luca, R. Mattone, "Sensorless robot collision detection and hybrid
force/motion control", ICRA 2005, eqs. 4-6; De Luca, Albu-Schaeffer, Haddadin,
Hirzinger, IROS 2006) of the rigid-body model (5), written for the end-effector force of
eq. (66) instead of the joint torques.

Derivation.  Eq. (5) with the external force ``f_e = J^T F_e`` (eq. 66):

    M(q) qddot = f_pneu - D(qdot) - C(q, qdot) - G(q) + J(q)^T F_e.

Take the *Cartesian momentum* ``pi = J(q)^-T M(q) qdot`` (N s; for the point mass of
section 3.2, M(q) = M J^T J and pi = M J qdot = M pdot, the end effector's momentum).  Its
rate along (5) is

    dpi/dt = n(q, qdot, P) + F_e,     n = d pi/dq qdot + J^-T (f_pneu - D - C - G)

because ``d pi/d qdot M^-1 J^T = J^-T M M^-1 J^T = I`` for *any* M(q): F_e enters with the
identity, and no acceleration appears (``n`` is built from the measured pressures,
positions and velocities only; CasADi's ``jtimes`` gives d pi/dq qdot, nothing is typed).
The observer has the state ``s`` (N s) and the output

    F_hat = K_O (pi - s),      ds/dt = n + F_hat,      s(0) = pi(0)

so that ``dF_hat/dt = K_O (F_e - F_hat)``: F_hat is the external force through a first-order
low-pass of bandwidth K_O (1/s, parameter ``ctl_obs_bw``), exactly, whatever the motion,
as long as the model (5) with the controller's friction D (eq. 9, Coulomb sign smoothed as
the controllers') holds.  Whatever the model misses shows up in F_hat as a force at the end
effector: friction beyond D, the end stops, gravity or mass error.

Bandwidth and noise (``ctl_obs_bw``).  The output is K_O (pi - s): the velocity enters
through pi = M J qdot *unfiltered*, with gain K_O M, while the pressures enter through the
integral (low-passed).  White velocity noise of RMS sigma_v therefore appears in F_hat
with RMS about K_O M sigma_v at high frequency (0.4 N per 1 mm/s of velocity noise at
K_O = 200 1/s and M = 2 kg), while the estimate lags a force ramp of rate dF/dt by
(dF/dt) / K_O.  A fast observer renders the transients closer to the requested impedance
(the controller differentiates along F_hat); a slow one is quieter under rig sensing,
where the estimator's velocity is off by 15-17 mm/s RMS.  Measured on the disturbance
scenario (docs/findings.md): with the exact state the largest deviation from the ideal
impedance is 0.88 / 0.44 / 0.20 / 0.19 / 0.20 mm at K_O = 50 / 100 / 200 / 500 / 1000 1/s,
and under rig sensing (seed 1) F_hat departs from the low-passed push by 5.6 / 6.3 / 7.7 /
9.3 / 12.5 N RMS (benchmarks/observer_bandwidth.py): the default 200 1/s is where the
deviation stops improving.  The discrete update ``s += T ds/dt`` of
the loop is stable for K_O T < 2 (the estimate's error is multiplied by 1 - K_O T each
period); the bound of ``ctl_obs_bw`` keeps K_O T <= 1 at the 1 ms control period.
"""
from __future__ import annotations

import casadi as ca

from . import dynamics
from . import kinematics as kin
from ._sym import ParamView


def momentum(q, qdot, P: ParamView):
    """pi = J(q)^-T M(q) qdot: the generalized momentum carried to the end effector (N s)."""
    J = kin.jacobian(q, P)
    return ca.solve(J.T, dynamics.mass_matrix(q, P) @ qdot)


def known_rate(q, qdot, f_joint, P: ParamView):
    """n = dpi/dt along eq. (5) with F_e = 0 (N): ``d pi/dq qdot + J^-T (f_joint - C - G)``.

    ``f_joint`` = f_pneu - D (eq. 9, the controller's friction): every joint force the model
    knows but inertia, Coriolis and gravity.  No acceleration is needed: the qddot term of
    dpi/dt is J^-T (M qddot), which eq. (5) gives.
    """
    J = kin.jacobian(q, P)
    pi = momentum(q, qdot, P)
    rigid = f_joint - dynamics.coriolis(q, qdot, P) - dynamics.gravity(q, P)
    return ca.jtimes(pi, q, qdot) + ca.solve(J.T, rigid)


def observer(q, qdot, f_joint, s, P: ParamView):
    """(F_hat, ds/dt) of the module docstring: the estimate (N, Cartesian x, y) and the state's rate (N)."""
    F_hat = P.ctl_obs_bw * (momentum(q, qdot, P) - s)
    return F_hat, known_rate(q, qdot, f_joint, P) + F_hat
