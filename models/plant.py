"""The simulation plant (section 3): mechanics (5)-(10) + chambers (11) + valve map (3.4).

State ``x`` (12), SI units, pressures absolute::

    x = (y1, y2, v1, v2, P_p1, P_n1, P_p2, P_n2, T_p1, T_n1, T_p2, T_n2)

Inputs: ``u`` = the four valve voltages (U_p1, U_n1, U_p2, U_n2) in V (one valve per
chamber, 5 V closed), ``F_cart`` = (F_ex, F_ey) applied at the end effector (N).

The integrator is a classical fixed-step RK4 written out symbolically (the CasADi
``integrator`` cannot be code-generated); the voltages and forces are held over a step,
and the simulator's step (``plant_step`` in the registry) also holds the four valve
flows, read from the map at the start of each 0.1 ms step.
"""
from __future__ import annotations

import casadi as ca

from . import dynamics, thermo, valve
from . import layout
from ._sym import ParamView



def rhs_flows(x, qm, F_cart, P: ParamView):
    """dx/dt for given chamber mass flows ``qm`` (kg/s, order P1, N1, P2, N2)."""
    q, qdot, Pch, Tch = (x[layout.STATE[g]] for g in ("q", "qdot", "P", "T"))
    qddot = dynamics.acceleration(q, qdot, Pch, F_cart, P)
    V, dV, S = thermo.chamber_geometry(q, qdot, P)
    dP, dT = [], []
    for i in range(4):
        a, b = thermo.chamber_rates(Pch[i], Tch[i], V[i], dV[i], S[i], qm[i], P)
        dP.append(a)
        dT.append(b)
    return ca.vertcat(qdot, qddot, *dP, *dT)


def valve_flows(table: valve.ValveTable, u, Pch, P: ParamView):
    """The four chamber mass flows of the plant's valves (kg/s): the map times valve_gain."""
    return P.valve_gain * ca.vertcat(*[valve.map_flow(table, u[i], Pch[i]) for i in range(4)])


def rhs(table: valve.ValveTable, x, u, F_cart, P: ParamView):
    """dx/dt with the chamber flows from the valve map."""
    return rhs_flows(x, valve_flows(table, u, x[layout.STATE["P"]], P), F_cart, P)


def rk4_step(f, x, h):
    """One classical Runge-Kutta step of x' = f(x) with step h."""
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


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
