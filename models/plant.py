"""The simulation plant (section 3): mechanics (5)-(10) + chambers (11) + valve map (3.4).

State ``x`` (14), SI units, pressures absolute (layout ``state``)::

    x = (y1, y2, v1, v2, P_p1, P_n1, P_p2, P_n2, T_p1, T_n1, T_p2, T_n2, zb1, zb2)

``zb1, zb2`` are the bristle deflections of the LuGre friction law (parameter
``friction_lugre = 1``, :mod:`dynamics`); under the paper's eq. (9) (``friction_lugre =
0``, the default) they are not part of the model and stay exactly 0.

Inputs: ``u`` = the four valve voltages (U_p1, U_n1, U_p2, U_n2) in V (one valve per
chamber, 5 V closed), ``F_cart`` = (F_ex, F_ey) applied at the end effector (N).

The integrator is a classical fixed-step RK4 written out symbolically (the CasADi
``integrator`` cannot be code-generated); the voltages and forces are held over a step,
and the simulator's step (``plant_step`` in the registry) also holds the four valve
flows, read from the map at the start of each 0.1 ms step.  The bristles are split off
the RK4 step (:func:`split_step`).

A second step, ``plant_step_imex`` (:func:`imex_step`), is linearly implicit in the
mechanics and explicit in the chambers (a Rosenbrock W-method), for one step per 1 ms
control period.
"""
from __future__ import annotations

import casadi as ca

from . import dynamics, thermo, valve
from . import layout
from ._sym import ParamView



def rhs_flows(x, qm, F_cart, P: ParamView, bristles: bool = True, law: str | None = None):
    """dx/dt for given chamber mass flows ``qm`` (kg/s, order P1, N1, P2, N2).

    The bristle rates are LuGre's dz/dt under ``friction_lugre = 1``, 0 under eq. (9);
    ``bristles=False`` gives 0 for them in any case: the part of the vector field that
    :func:`split_step` integrates by RK4 (the bristles held).  ``law`` None: the
    friction law as ``friction_lugre`` selects; "eq9" or "lugre": that law only
    (:func:`dynamics.plant_friction`: the same numbers for that parameter value).
    """
    q, qdot, Pch, Tch, zb = (x[layout.STATE[g]] for g in ("q", "qdot", "P", "T", "zb"))
    qddot = dynamics.acceleration(q, qdot, Pch, F_cart, zb, P, law)
    V, dV, S = thermo.chamber_geometry(q, qdot, P)
    dP, dT = [], []
    for i in range(4):
        a, b = thermo.chamber_rates(Pch[i], Tch[i], V[i], dV[i], S[i], qm[i], P)
        dP.append(a)
        dT.append(b)
    if bristles and law is None:
        dzb = ca.if_else(P.friction_lugre > 0.5, dynamics.lugre_bristle_rate(qdot, zb, P), ca.DM.zeros(2))
    elif bristles and law == "lugre":
        dzb = dynamics.lugre_bristle_rate(qdot, zb, P)
    else:
        dzb = ca.DM.zeros(2)
    return ca.vertcat(qdot, qddot, *dP, *dT, dzb)


def valve_flows(lookup: valve.Lookup, u, Pch, valve_map: list, P: ParamView):
    """The four chamber mass flows of the plant's valves (kg/s): the map times valve_gain.

    ``valve_map`` is ``[the packed map]`` (:mod:`.valve_data`), an input of the generated
    functions, or ``[]`` for a lookup with its map built in; ``lookup`` reads it
    (:class:`valve.Lookup`).  The registry composes ``plant_rhs`` and ``plant_step`` from
    this and :func:`rhs_flows`.
    """
    return P.valve_gain * lookup.forward(u, Pch, *valve_map)


def rk4_step(f, x, h):
    """One classical Runge-Kutta step of x' = f(x) with step h."""
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def with_bristles(x, zb):
    """``x`` with its bristle states (layout group ``zb``) replaced by ``zb``; the rest untouched."""
    s = layout.STATE["zb"]
    return ca.vertcat(x[:s.start], zb, x[s.stop:])


def split_step(f_held, bristle_update, x, h):
    """One plant step: the bristles split off (Strang), the rest one RK4 step.

    The vector field is split in two parts whose sum is the plant's:

    A. the bristles alone, dz/dt of LuGre with everything else frozen; for the frozen
       velocity this is linear in z and solved exactly (``bristle_update(x, tau)``,
       :func:`dynamics.lugre_bristle_update`), stable for any step however stiff;
    B. everything else with the bristles held (``f_held``, :func:`rhs_flows` with
       ``bristles=False``): RK4, the friction force sigma0 z + sigma1 dz/dt + sigma2 v
       evaluated at each RK4 stage's velocity with z held.

    Step: A over h/2 at the velocity v_n of the step's start, B over h, A over h/2 at
    the velocity v_n+1 of its end.  Each half of A holds the one velocity known at its
    end of the step; the symmetric composition is second order (Strang splitting), and
    the mechanics sees the bristles at mid-step (for the stiff spring sigma0 z this is
    position Verlet).  Two half-steps in a row at the same velocity make one exact step:
    the scheme is the Lie splitting "A over h at v_n, then B", read half a step later.

    Stability.  B is explicit in the damping the friction puts on the velocity,
    d F_f / d v = sigma1 d(dz/dt)/dv + sigma2: sigma1 + sigma2 in stick, up to
    (1 + F_s / F_c) sigma1 + sigma2 in a reversal at speed (z = -z_ss), so RK4 needs
    h (d F_f / d v) / M_ii(q) below about 2.8.  Measured on the generated step (spectral
    radius of the (v_i, zb_i) block of its Jacobian against exp(h lambda) of the vector
    field, h = 0.1 ms, defaults): stable at rest for M_ii >= 0.06 kg, in a reversal at
    0.1 m/s for M_ii >= 0.12 kg (eq. 9's own step, with its slope F_c / v_sgn = 7500 N s/m
    at rest, needs about 0.19 kg).  M22 = M = 2 kg; M11(q) >= 0.69 kg along the
    scenarios, where for |v| <= 0.5 m/s the step's radius is below 1 wherever the vector
    field's exp(h lambda) is, its logarithm within 4e-3 of h lambda (2.3e-2 at v = 0,
    where |v| has no derivative; tests/test_lugre.py).  M11 falls to
    0.022 kg at the workspace's edge y2 -> -l2/2: there (y2 < -0.13 m) the step must be
    shortened.  Above about 0.7 m/s a reversal amplifies by up to 0.7 % per step for
    the one or two steps the bristles take to flip (time constant 75 us at 1 m/s).

    Under eq. (9) (friction_lugre = 0) A leaves the bristles as they are and B is the
    previous RK4 step: the other states are bit for bit what they were without the split.
    """
    x = with_bristles(x, bristle_update(x, h / 2))
    x = rk4_step(f_held, x, h)
    return with_bristles(x, bristle_update(x, h / 2))


# --- linearly implicit step (Rosenbrock W-method), one step per control period ------------

class Rosenbrock:
    """A Rosenbrock (W-)method's tableau in the form of Hairer & Wanner (Solving ODEs II, section IV.7).

    For x' = f(x) (autonomous: the inputs are held over a step), with W = I - gamma h J::

        W k_i = h f(x_n + sum_j<i alpha_ij k_j) + h J sum_j<i gamma_ij k_j,   x_n+1 = x_n + sum_i b_i k_i.

    ``alpha`` and ``gamma_`` are strictly lower triangular (rows of stages), ``gamma`` the diagonal.
    """

    def __init__(self, name, gamma, alpha, gamma_, b, source):
        self.name, self.gamma, self.alpha, self.gamma_, self.b, self.source = name, gamma, alpha, gamma_, b, source

    @property
    def stages(self) -> int:
        return len(self.b)


_G2 = 1.0 + 0.5 ** 0.5
# ROS2: J. G. Verwer, E. J. Spee, J. G. Blom, W. Hundsdorfer, "A second-order Rosenbrock method applied
# to photochemical dispersion problems", SIAM J. Sci. Comput. 20(4) (1999) 1456-1480: 2 stages, order 2
# for any J (a W-method), L-stable; not stiffly accurate.
ROS2 = Rosenbrock("ROS2", _G2, ((), (1.0,)), ((), (-2.0 * _G2,)), (0.5, 0.5), "Verwer et al. 1999")
# ROS34PW2: J. Rang, L. Angermann, "New Rosenbrock W-methods of order 3 for partial differential
# algebraic equations of index 1", BIT Numer. Math. 45 (2005) 761-787 (gamma = 0.435866521508459,
# the L-stable SDIRK3 value): 4 stages, order 3 for any J (a W-method: the title's claim, checked in
# tests/test_imex.py), L-stable and stiffly accurate (b = the last row of alpha + gamma: x_n+1 is the
# last stage's state).
ROS34PW2 = Rosenbrock(
    "ROS34PW2", 4.3586652150845900e-01,
    ((), (8.7173304301691801e-01,), (8.4457060015369423e-01, -1.1299064236484185e-01), (0.0, 0.0, 1.0)),
    ((), (-8.7173304301691801e-01,), (-9.0338057013044082e-01, 5.4180672388095326e-02),
     (2.4212380706095346e-01, -1.2232505839045147e+00, 5.4526025533510214e-01)),
    (2.4212380706095346e-01, -1.2232505839045147e+00, 1.5452602553351020e+00, 4.3586652150845900e-01),
    "Rang & Angermann 2005")
IMEX_METHOD = ROS34PW2      # the tableau of the generated plant_step_imex (imex_step says why)


def mechanics_indices() -> list[int]:
    """Positions of (y1, y2, v1, v2) in the state: the block :func:`imex_step` treats implicitly."""
    idx = [*range(layout.STATE.size)[layout.STATE["q"]], *range(layout.STATE.size)[layout.STATE["qdot"]]]
    if idx != list(range(len(idx))):
        raise ValueError("the mechanical states must lead the state layout")    # layout.STATE: y, v first
    return idx


def mechanics_jacobian(x, F_cart, P: ParamView, law: str | None = None):
    """d(qdot, qddot)/d(q, qdot) (4x4) of the held vector field (:func:`rhs_flows`, ``bristles=False``).

    Derived by CasADi (``ca.jacobian``), not by hand: it holds the stiff terms of the
    velocity equation, d(qddot)/d(qdot) of the friction (eq. 9's F_c tanh(v / v_sgn) + F_v v,
    or LuGre's sigma1 dz/dt + sigma2 v with the bristles held) and the end stops' penalty
    spring and damper (k_stop, b_stop), with the rest of the mechanics (Coriolis, gravity,
    the geometry of eq. 5): all of what :func:`imex_step` treats implicitly.  The chamber
    pressures, the temperatures and the valve flows are not in it (explicit).
    """
    xdot = rhs_flows(x, ca.DM.zeros(layout.FLOWS.size), F_cart, P, bristles=False, law=law)   # q, v rows: no flow
    mech = mechanics_indices()
    return ca.jacobian(xdot[mech], x)[:, mech]


def stiff_jacobian(x, P: ParamView, law: str | None = None):
    """(A_q, A_v), the stiff part of d qddot / d(q, qdot) (2x2 each, 1/s^2 and 1/s): M(q)^-1 d f_s / d(q, qdot).

    f_s = the end stops minus the friction (``law`` as in :func:`rhs_flows`, the bristles
    held): the only forces of eq. (5) whose slopes are stiff, eq. (9)'s smoothed Coulomb
    slope F_c / v_sgn, the stops' k_stop and b_stop, LuGre's sigma1.  M(q)^-1 maps a joint
    force to qddot in eq. (5) (:func:`dynamics.forward_dynamics`, M = M J^T J).  Derived by
    CasADi.  What it leaves out of :func:`mechanics_jacobian` (Coriolis, gravity, the
    geometry's slopes, F_cart through J^T) is slow: rates of order |qdot| / stroke and
    sqrt(g / stroke), tens of 1/s.
    """
    q, qdot, zb = (x[layout.STATE[g]] for g in ("q", "qdot", "zb"))
    f_s = dynamics.end_stop_forces(q, qdot, P) - dynamics.plant_friction(qdot, zb, P, law)
    M_q = dynamics.mass_matrix(q, P)
    return ca.solve(M_q, ca.jacobian(f_s, q)), ca.solve(M_q, ca.jacobian(f_s, qdot))


def imex_matrices(x, h, P: ParamView, method: Rosenbrock = IMEX_METHOD, law: str | None = None):
    """(J, W^-1) on the mechanical block (4x4 each) of the W-method, W = I - gamma h J.

    J = [[0, I], [A_q, A_v]] with (A_q, A_v) of :func:`stiff_jacobian`: d qdot / dq = 0 and
    d qdot / d qdot = I exactly, d qddot / d(q, qdot) in its stiff part only.  ROS34PW2 is a
    W-method, of order 3 for any J, and this J holds every stiff mode; what it changes is the
    size of the error where the friction mode is fast: the paper's scenarios move by less than
    0.0001 mm, the small-M11 runs by up to 0.02 mm at 1 ms, which sets the step's acceptance
    (scenario.IMEX_FRICTION_H_LAMBDA_MAX; docs/integrators.md).
    The end-effector force is not in it (it enters the exact :func:`mechanics_jacobian` through J^T).
    W^-1 by blocks: with g = gamma h and S = I - g A_v - g^2 A_q (2x2),

        W^-1 = [[I + g^2 S^-1 A_q, g S^-1], [g S^-1 A_q, S^-1]]

    (W [k_q; k_v] = [r_q; r_v] gives k_q = r_q + g k_v and S k_v = r_v + g A_q r_q): one 2x2
    inverse per step in place of a 4x4 one.
    ``law`` as in :func:`rhs_flows` (None: both friction laws, the parameter picks)."""
    A_q, A_v = stiff_jacobian(x, P, law)
    g = method.gamma * h
    eye, zero = ca.SX.eye(2), ca.SX.zeros(2, 2)
    S_inv = ca.inv(eye - g * A_v - g ** 2 * A_q)
    J = ca.vertcat(ca.horzcat(zero, eye), ca.horzcat(A_q, A_v))
    W_inv = ca.vertcat(ca.horzcat(eye + g ** 2 * S_inv @ A_q, g * S_inv), ca.horzcat(g * S_inv @ A_q, S_inv))
    return J, W_inv


def rosenbrock_step(method: Rosenbrock, f, J_mech, W_inv_mech, x, h):
    """One step of the Rosenbrock W-method ``method`` with J and W^-1 nonzero on the mechanical block only.

    Outside that block W = I and J = 0: there the stages are those of the explicit
    Runge-Kutta method (alpha, b) the tableau contains, so the chambers are integrated
    explicitly; inside it the step is linearly implicit (one 4x4 matrix for all stages,
    computed at the step's start: no Newton iteration).
    """
    n = J_mech.shape[0]
    k = []
    for i in range(method.stages):
        y = x
        for a, kj in zip(method.alpha[i], k, strict=True):
            if a:
                y = y + a * kj
        r = h * f(y)
        if i:
            gk = sum(g * kj[:n] for g, kj in zip(method.gamma_[i], k, strict=True))
            r = ca.vertcat(r[:n] + h * (J_mech @ gk), r[n:])
        k.append(ca.vertcat(W_inv_mech @ r[:n], r[n:]))
    return x + sum(b * ki for b, ki in zip(method.b, k, strict=True))


def imex_step(f_held, matrices, bristle_update, x, h, method: Rosenbrock = IMEX_METHOD):
    """One plant step of the linearly implicit scheme (:func:`rosenbrock_step`), LuGre bristles split off.

    Implicit in the mechanics (q, v), explicit in the chambers (eq. 11); ``f_held`` is the
    held vector field (the generated step holds the valve flows of the step's start, as
    plant_step does); ``matrices(x)`` gives (J, W^-1) of :func:`imex_matrices` at the
    step's start.

    Why this scheme.  The stiff modes of the plant are all in the velocity equation:
    eq. (9)'s smoothed Coulomb slope F_c / v_sgn over M11(y2) (4.2e3 to 3.4e5 1/s), the
    end stops' 1e6 N/m, LuGre's sigma1; the chambers are slow enough for an explicit 1 ms
    step (the valve's laminar patch over a chamber's capacitance: a few hundred 1/s within
    the stroke).  A Rosenbrock W-method keeps its order with the Jacobian restricted to
    that 4x4 block, needs no Newton iteration and is L-stable there.  Of those, ROS34PW2
    (4 stages) and not ROS2 (2 stages): the pistons spend much of the paper's runs
    creeping near the tanh zone (|v2| < 5 v_sgn for 90 % of the tracking run), where v
    follows a slow manifold of the stiff friction mode; a method that is not stiffly
    accurate (ROS2) lags it by O(h) and the controller's friction compensation (slope
    F_c / v_sgn) amplifies that velocity error (measured in docs/integrators.md: tracking max
    error 0.067 mm off RK4 at 1 ms, first order in h), while the last stage of a stiffly
    accurate method lies on it.  An IMEX Runge-Kutta pair (ARS(2,2,2)) would need the
    friction split additively out of the acceleration (the mass matrix couples it to
    everything) and a nonlinear solve per stage.

    Limit.  The friction force is linearised at the step's start: where h lambda of the
    friction mode at rest is large (small M11, y2 -> -l2/2) one step can cross the whole
    tanh zone, and the runs leave the accepted bounds; the simulator refuses the step there
    along the reference before a run (birthsim.sim.check_integrator) and stops a run whose
    pose gets there (the C driver's check after every period; layout.IMEX_FRICTION_H_LAMBDA_MAX).
    The same linearisation at v = 0 makes the start transient, where the pistons break away
    from rest: up to 0.067 mm from RK4 at 10 us in the first 0.3 s of the paper's runs at 1 ms
    (docs/integrators.md).

    The bristles (LuGre, ``friction_lugre = 1``) are split off as in :func:`split_step`
    (Strang): exact over h/2 at v_n, the Rosenbrock step over h with them held, exact over
    h/2 at v_n+1.  Under eq. (9) the bristle updates leave them as they are.
    """
    x = with_bristles(x, bristle_update(x, h / 2))
    J, W_inv = matrices(x)
    x = rosenbrock_step(method, f_held, J, W_inv, x, h)
    return with_bristles(x, bristle_update(x, h / 2))


def energy(x, P: ParamView):
    """Mechanical + pneumatic energy (J): kinetic + gravity + gas internal energy + atmosphere on the rods.

    Conserved without friction, heat exchange and mass flow: the gas does work
    -P dV/dt, the atmosphere does -P_atm (S_p - S_n) v_i on each rod (eq. 8).
    """
    q, qdot, Pch = (x[layout.STATE[g]] for g in ("q", "qdot", "P"))
    kinetic = 0.5 * qdot.T @ dynamics.mass_matrix(q, P) @ qdot
    V, _, _ = thermo.chamber_geometry(q, qdot, P)
    gas = sum(thermo.gas_internal_energy(Pch[i], V[i], P) for i in range(4))
    atm = P.P_atm * ((P.S_p1 - P.S_n1) * q[0] + (P.S_p2 - P.S_n2) * q[1])
    return kinetic + dynamics.potential(q, P) + gas + atm
