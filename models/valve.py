"""Servovalve Festo MPYE-5-M5-010-B: the characterization map of Fig. 5 and its inverse.

The paper's plant uses an experimental map (chamber mass flow versus set-point voltage
and chamber pressure, Fig. 5) whose data is not in the text.  Two layers here:

1. :func:`synthetic_flow` writes the physics that NOTES 2 gives, once, symbolically: per
   chamber, one 5/3 spool with a filling edge (supply -> chamber) and an exhausting edge
   (chamber -> atmosphere), each an ISO 6358 restriction whose conductance follows
   Festo's opening curve (mirrored below 5 V) plus a leak conductance.  The map file is
   this model sampled on a grid (``make valve-map``); a measured map in the same file
   format replaces it.
2. :func:`map_flow` and :func:`map_voltage` are what the plant and the controllers use:
   bilinear interpolation in the map's table, and its row-wise inverse.

Sign convention: positive mass flow enters the chamber (as q_m in eq. 11).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

# Festo's normalised flow versus set-point (% of nominal flow), digitised (NOTES 2,
# [pub, digitised]).  The last point (10 V, 100 %) closes the curve at full opening
# [est: the catalogue curve ends at 98.4 % near 9.6 V].
OPENING_CURVE_V = (5.00, 5.36, 5.71, 5.94, 6.20, 6.43, 6.66, 6.86, 7.12, 7.47, 7.81, 8.16,
                   8.47, 8.81, 9.19, 9.62, 10.0)
OPENING_CURVE_PCT = (0.0, 1.0, 3.1, 6.1, 10.8, 17.9, 25.6, 31.2, 40.0, 47.7, 58.9, 67.1,
                     74.3, 82.0, 90.2, 98.4, 100.0)
U_MID = 5.0     # V, closed mid position (Festo operating instructions; NOTES 2)


def iso6358_flow(p_up, p_down, T_up, C, b, rho0, T0, lam_ratio):
    """ISO 6358 mass flow (kg/s) through a restriction of sonic conductance C, p_up >= p_down.

    Psi = 1 below the critical ratio b (choked), the elliptic law above it, and a linear
    (laminar) patch above ``lam_ratio`` so that d q / d p stays finite at equal pressures.
    """
    x = p_down / p_up
    ell = lambda s: ca.sqrt(ca.fmax(1 - ((s - b) / (1 - b)) ** 2, 0))
    psi_lam = ell(lam_ratio) * (1 - x) / (1 - lam_ratio)
    psi = ca.if_else(x <= b, 1, ca.if_else(x < lam_ratio, ell(x), psi_lam))
    return C * rho0 * p_up * ca.sqrt(T0 / T_up) * psi


def signed_edge_flow(p_a, p_b, T, C, b, rho0, T0, lam_ratio):
    """Flow from a to b (kg/s), either direction (the edge is a passive restriction)."""
    fwd = iso6358_flow(p_a, p_b, T, C, b, rho0, T0, lam_ratio)
    rev = iso6358_flow(p_b, p_a, T, C, b, rho0, T0, lam_ratio)
    return ca.if_else(p_a >= p_b, fwd, -rev)


def opening_fraction(u):
    """Normalised opening of the filling edge (u > 5 V) from Festo's curve, in [0, 1]."""
    curve = ca.interpolant("mpye_opening", "linear", [list(OPENING_CURVE_V)],
                           [c / 100.0 for c in OPENING_CURVE_PCT])
    return curve(ca.fmin(ca.fmax(u, U_MID), OPENING_CURVE_V[-1]))


def synthetic_flow(u, p_ch, V: dict):
    """Net chamber mass flow (kg/s) of the synthetic MPYE model, NOTES 2.

    ``V`` maps the names of :data:`birthsim_models.params.VALVE_SYNTH` to values.  The
    filling edge opens for u > 5 V, the exhausting edge for u < 5 V (mirror image of the
    curve about 5 V); both edges keep the leak conductance, so the flow at 5 V is the
    net leakage.  A tiny slope ``slope_min`` in u keeps each row strictly increasing where
    the edges alone are flat (chamber at P_atm or P_s), so the inverse exists row by row.
    """
    fill_C = V["C_max"] * opening_fraction(u) + V["C_leak"]
    exh_C = V["C_max"] * opening_fraction(2 * U_MID - u) + V["C_leak"]
    args = (V["b_crit"], V["rho0"], V["T0"], V["lam_ratio"])
    q_in = signed_edge_flow(V["P_s"], p_ch, V["T_s"], fill_C, *args)
    q_out = signed_edge_flow(p_ch, V["P_atm"], V["T_s"], exh_C, *args)
    return q_in - q_out + V["slope_min"] * (u - U_MID)


def synthesize_table(U_grid, P_grid, V: dict) -> np.ndarray:
    """The synthetic model sampled on a grid: Q[i, j] = flow at P_grid[i], U_grid[j] (kg/s)."""
    u, pc = ca.SX.sym("u"), ca.SX.sym("p")
    f = ca.Function("mpye_synth", [u, pc], [synthetic_flow(u, pc, V)])
    fm = f.map(len(U_grid) * len(P_grid))
    UU, PP = np.meshgrid(np.asarray(U_grid, float), np.asarray(P_grid, float))
    return np.asarray(fm(UU.reshape(1, -1), PP.reshape(1, -1))).reshape(PP.shape)


class ValveTable:
    """A forward map (U grid, P grid, Q[P, U]) and the inverse tables derived from it.

    The inverse is built row by row (fixed pressure): the flow is strictly increasing in
    the voltage, so it is inverted by linear interpolation, on a grid of the signed
    normalised flow ``s = q / q_max(P)`` (s >= 0) or ``q / |q_min(P)|`` (s < 0), s in
    [-1, 1].  The grid is uniform in ``sigma = sgn(s) sqrt(|s|)``: it is dense where the
    flows are small (slow motion, holding a position), where the voltage changes fastest
    with the flow (the dead band about 5 V); a uniform grid in s put the first cell at
    0.5 % of full flow and left position errors proportional to the velocity.  Rows where
    the valve cannot both fill and exhaust (chamber pressure at or below P_atm, at or above
    P_s) are left out: the inverse clamps the pressure to the
    rows it has.
    """

    def __init__(self, U_grid, P_grid, Q, n_s: int = 401):
        self.U = np.asarray(U_grid, float)
        self.P = np.asarray(P_grid, float)
        self.Q = np.asarray(Q, float)
        if self.Q.shape != (self.P.size, self.U.size):
            raise ValueError(f"map table is {self.Q.shape}, expected {(self.P.size, self.U.size)}")
        if np.any(np.diff(self.U) <= 0) or np.any(np.diff(self.P) <= 0):
            raise ValueError("map grids must be strictly increasing")
        dq = np.diff(self.Q, axis=1)
        if np.any(dq <= 0):
            i, j = np.argwhere(dq <= 0)[0]
            raise ValueError(f"map flow is not strictly increasing in voltage at P = {self.P[i]:g} Pa, "
                             f"U = {self.U[j]:g}..{self.U[j + 1]:g} V")
        ok = (self.Q[:, 0] < 0) & (self.Q[:, -1] > 0)
        if ok.sum() < 2:
            raise ValueError("map has fewer than two pressure rows where the valve can both fill and exhaust")
        first, last = np.argmax(ok), len(ok) - 1 - np.argmax(ok[::-1])
        if not ok[first:last + 1].all():
            raise ValueError("rows where the valve can both fill and exhaust must be contiguous")
        self.inv_P = self.P[first:last + 1]
        self.q_max = self.Q[first:last + 1, -1]
        self.q_min = self.Q[first:last + 1, 0]
        self.sigma = np.linspace(-1.0, 1.0, n_s)
        s_grid = np.sign(self.sigma) * self.sigma**2
        inv = np.empty((self.inv_P.size, n_s))
        for k, row in enumerate(self.Q[first:last + 1]):
            q = np.where(s_grid >= 0, s_grid * row[-1], -s_grid * row[0])
            inv[k] = np.interp(q, row, self.U)
        self.inv_U = inv

    def forward_interpolant(self):
        # Built once per table, so that generated code holds each data table once.
        # CasADi's linear interpolant takes values with the first grid dimension fastest.
        if getattr(self, "_fwd", None) is None:
            self._fwd = ca.interpolant("valve_map", "linear", [self.U.tolist(), self.P.tolist()],
                                       self.Q.reshape(-1).tolist(), _lookup(self.U, self.P))
        return self._fwd

    def inverse_interpolants(self):
        if getattr(self, "_inv", None) is not None:
            return self._inv
        inv = ca.interpolant("valve_map_inv", "linear", [self.sigma.tolist(), self.inv_P.tolist()],
                             self.inv_U.reshape(-1).tolist(), _lookup(self.sigma, self.inv_P))
        qmax = ca.interpolant("valve_qmax", "linear", [self.inv_P.tolist()], self.q_max.tolist(), _lookup(self.inv_P))
        qmin = ca.interpolant("valve_qmin", "linear", [self.inv_P.tolist()], self.q_min.tolist(), _lookup(self.inv_P))
        self._inv = (inv, qmax, qmin)
        return self._inv


def _lookup(*grids) -> dict:
    """Interpolant options: O(1) index lookup on uniform grids, binary search otherwise."""
    modes = []
    for g in grids:
        d = np.diff(np.asarray(g, float))
        modes.append("exact" if np.allclose(d, d[0], rtol=1e-9, atol=0) else "binary")
    return {"lookup_mode": modes}


def map_flow(table: ValveTable, u, p_ch):
    """Chamber mass flow (kg/s) from the map: bilinear in (U, P), inputs clamped to the grid."""
    f = table.forward_interpolant()
    uc = ca.fmin(ca.fmax(u, table.U[0]), table.U[-1])
    pc = ca.fmin(ca.fmax(p_ch, table.P[0]), table.P[-1])
    return f(ca.vertcat(uc, pc))


def map_voltage(table: ValveTable, qm, p_ch):
    """Inverse map: the voltage that gives flow ``qm`` at chamber pressure ``p_ch``.

    The request is saturated to what the valve can deliver at that pressure
    (q_min(P) <= qm <= q_max(P)); returns (U, q_delivered).
    """
    inv, qmax_f, qmin_f = table.inverse_interpolants()
    pc = ca.fmin(ca.fmax(p_ch, table.inv_P[0]), table.inv_P[-1])
    qmax, qmin = qmax_f(pc), qmin_f(pc)
    s = ca.if_else(qm >= 0, qm / qmax, qm / (-qmin))
    s = ca.fmin(ca.fmax(s, -1), 1)
    q_sat = ca.if_else(s >= 0, s * qmax, -s * qmin)
    sigma = ca.sign(s) * ca.sqrt(ca.fabs(s))
    return inv(ca.vertcat(sigma, pc)), q_sat
