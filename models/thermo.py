"""Chamber thermodynamics of the simulation model, eq. (11) (section 3.3).

Each of the four chambers (P1, N1, P2, N2) is a perfect-gas volume with convective heat
exchange and no leakage (leakage lives in the valve map):

    dP/dt = gamma/V (r T_m q_m - P dV/dt) + (gamma - 1)/V h S_conv (T_env - T)
    dT/dt = T/(P V) ((1 - gamma) P dV/dt + r (gamma T_m - T) q_m + (gamma - 1) h S_conv (T_env - T))
    T_m = T_s if q_m > 0 (filling), T_m = T otherwise.

Volumes include the dead volume V0 of each chamber (NOTES 1), so they never reach zero:
``V_p = V0_p + S_p max(l/2 + y, 0)`` and ``V_n = V0_n + S_n max(l/2 - y, 0)`` (the
``max`` only matters when an end stop is penetrated).  The convective surface is the
wetted wall (NOTES 1): the barrel over the chamber length plus the dead volume's
equivalent length, both end faces, and on the N side the rod.
"""
from __future__ import annotations

import casadi as ca

from ._sym import ParamView

CHAMBERS = ("p1", "n1", "p2", "n2")


def chamber_geometry(q, qdot, P: ParamView):
    """Volumes V (m^3), their rates dV/dt (m^3/s) and convective surfaces (m^2), chamber order P1, N1, P2, N2."""
    out_V, out_dV, out_S = [], [], []
    for cyl, (y, v) in enumerate(((q[0], qdot[0]), (q[1], qdot[1])), start=1):
        l = getattr(P, f"l{cyl}")
        rod = getattr(P, f"rod_perim{cyl}")
        for side, sgn in (("p", 1), ("n", -1)):
            S = getattr(P, f"S_{side}{cyl}")
            V0 = getattr(P, f"V0_{side}{cyl}")
            L = l / 2 + sgn * y
            Lc = ca.fmax(L, 0)
            V = V0 + S * Lc
            dV = ca.if_else(L > 0, sgn * S * v, 0)
            wall = ca.pi * P.D_bore * (Lc + V0 / S) + 2 * S
            if side == "n":
                wall = wall + rod * Lc
            out_V.append(V)
            out_dV.append(dV)
            out_S.append(wall)
    return ca.vertcat(*out_V), ca.vertcat(*out_dV), ca.vertcat(*out_S)


def chamber_rates(Pc, Tc, V, dV, S_conv, qm, P: ParamView):
    """dP/dt and dT/dt of eq. (11) for one chamber (scalars or element-wise vectors)."""
    g = P.gamma
    Tm = ca.if_else(qm > 0, P.T_s, Tc)
    heat = P.h * S_conv * (P.T_env - Tc)
    dP = g / V * (P.r * Tm * qm - Pc * dV) + (g - 1) / V * heat
    dT = Tc / (Pc * V) * ((1 - g) * dV * Pc + P.r * (g * Tm - Tc) * qm + heat * (g - 1))
    return dP, dT


def gas_internal_energy(Pc, V, P: ParamView):
    """Internal energy of a perfect gas volume, c_v m T = P V / (gamma - 1) (J)."""
    return Pc * V / (P.gamma - 1)
