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
