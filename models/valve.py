"""Servovalve Festo MPYE-5-M5-010-B: the characterization map of Fig. 5 and its inverse.

The paper's plant uses an experimental map (chamber mass flow versus set-point voltage
and chamber pressure, Fig. 5) whose data is not in the text.  Two layers here:

1. :func:`synthetic_flow` writes the physics that NOTES 2 gives, once, symbolically: per
   chamber, one 5/3 spool with a filling edge (supply -> chamber) and an exhausting edge
   (chamber -> atmosphere), each an ISO 6358 restriction whose conductance follows
   Festo's opening curve (mirrored below 5 V) plus a leak conductance.  The map file is
   this model sampled on a grid (``make valve-map``); a measured map in the same file
   format replaces it.
2. :class:`Lookup` is what the plant and the controllers use: bilinear interpolation in
   the map's table, and its row-wise inverse (the tables of
   :class:`birthsim_models.valve_data.ValveTable`), with the map an input of the
   generated functions (:mod:`.valve_data`: data read at run time, not constants).

Sign convention: positive mass flow enters the chamber (as q_m in eq. 11).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import valve_data as D
from .valve_data import ValveTable

__all__ = ["Lookup", "ValveTable", "iso6358_flow", "opening_fraction", "signed_edge_flow", "synthesize_table",
           "synthetic_flow"]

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


class Lookup:
    """The valve-map lookup the registry's functions call, with the map as an input.

    ``forward``: (U[4], P[4], valve_map) -> q_m[4], the chamber mass flows of the map,
    bilinear in (U, P), both clamped to the grid; ``inverse``: (q_m[4], P[4], valve_map)
    -> (U[4], q_sat[4]), the voltages for the requested flows, saturated to what each
    valve can deliver at its pressure.  ``valve_map`` is the packed vector of
    :mod:`.valve_data`.

    Implementations of the same arithmetic: :meth:`external` (the C kernels of
    ``codegen/c/birthsim_vmap.c``, called by name from the generated code: the compiled
    path), :meth:`symbolic` (CasADi's parametric linear interpolants over the map input:
    any map, even a symbolic one: ``birthsim.symbolic.functions``) and :meth:`baked` (one
    map's tables as interpolant constants: what the CasADi path evaluates).  ``tests/test_valve_maps.py`` holds them
    to each other.
    """

    def __init__(self, forward: ca.Function, inverse: ca.Function):
        self.forward, self.inverse = forward, inverse
        self.takes_map = forward.n_in() == 3      # False: the map is built in (baked), no input

    @classmethod
    def external(cls, library: str) -> "Lookup":
        """The C kernels ``birthsim_vmap_forward``/``_inverse`` of a compiled ``library`` (the generator's)."""
        return cls(ca.external("birthsim_vmap_forward", library), ca.external("birthsim_vmap_inverse", library))

    @classmethod
    def baked(cls, vector) -> "Lookup":
        """One map's lookup with its tables as constants of CasADi interpolants, no ``valve_map``
        input (``forward(U, P)``, ``inverse(q_m, P)``): what the generated code held before maps
        became inputs, for the CasADi simulator, where the parametric :meth:`symbolic` lookup
        (and any map input: CasADi's virtual machine copies its inputs) would copy the whole
        packed map at every call.  Lookup modes and sizes from the vector's header."""
        d = D.unpack(vector)
        h = d["header"]
        modes = lambda *names: {"lookup_mode": ["exact" if h[f"mode_{n}"] == D.LOOKUP_UNIFORM else "binary"  # noqa
                                                for n in names]}
        table2 = ca.interpolant("vmap_table2", "linear", [d["U"].tolist(), d["P"].tolist()],
                                d["Q"].reshape(-1).tolist(), modes("U", "P"))
        inv2 = ca.interpolant("vmap_inverse_table2", "linear", [d["S"].tolist(), d["PI"].tolist()],
                              d["INV"].reshape(-1).tolist(), modes("S", "PI"))
        qmax_f = ca.interpolant("vmap_qmax", "linear", [d["PI"].tolist()], d["QMAX"].tolist(), modes("PI"))
        qmin_f = ca.interpolant("vmap_qmin", "linear", [d["PI"].tolist()], d["QMIN"].tolist(), modes("PI"))
        U, P, q = ca.MX.sym("U", 4), ca.MX.sym("P", 4), ca.MX.sym("q_m", 4)
        clamp = lambda x, lo, hi: ca.fmin(ca.fmax(x, float(h[lo])), float(h[hi]))  # noqa: E731
        fwd = [table2(ca.vertcat(clamp(U[i], "U_lo", "U_hi"), clamp(P[i], "P_lo", "P_hi"))) for i in range(4)]
        forward = ca.Function("vmap_forward", [U, P], [ca.vertcat(*fwd)], ["U", "P"], ["q_m"])
        volts, q_sat = [], []
        for i in range(4):
            pc = clamp(P[i], "PI_lo", "PI_hi")
            u, qs = _saturated_inverse(q[i], pc, qmax_f(pc), qmin_f(pc), lambda sigma, pc: inv2(ca.vertcat(sigma, pc)))
            volts.append(u)
            q_sat.append(qs)
        inverse = ca.Function("vmap_inverse", [q, P], [ca.vertcat(*volts), ca.vertcat(*q_sat)], ["q_m", "P"],
                              ["U", "q_sat"])
        return cls(forward, inverse)

    @classmethod
    def symbolic(cls) -> "Lookup":
        """The lookup in CasADi: linear interpolants whose grids and values are slices of the map input.

        The interpolants span the full arrays of the layout (the maxima; past the actual
        sizes the grids continue and the tables repeat their last entry, never weighted)
        and search by bisection; the compiled kernels use the actual sizes and, on uniform
        grids, casadi_low's computed index: the two agree to rounding.
        """
        U, P, q = ca.MX.sym("U", 4), ca.MX.sym("P", 4), ca.MX.sym("q_m", 4)
        m = ca.MX.sym("valve_map", D.N)
        blk = lambda name: m[D.OFFSET[name]:D.OFFSET[name] + D.SIZE[name]]  # noqa: E731
        hdr = lambda name: m[D.HEADER[name]]  # noqa: E731
        clamp = lambda x, lo, hi: ca.fmin(ca.fmax(x, hdr(lo)), hdr(hi))  # noqa: E731
        opts = lambda n: {"lookup_mode": ["binary"] * n}  # noqa: E731
        table2 = ca.interpolant("vmap_table2", "linear", [D.U_MAX, D.P_MAX], 1, opts(2))
        inv2 = ca.interpolant("vmap_inverse_table2", "linear", [D.S_MAX, D.P_MAX], 1, opts(2))
        row1 = ca.interpolant("vmap_row1", "linear", [D.P_MAX], 1, opts(1))
        g_fwd, v_fwd = ca.vertcat(blk("U"), blk("P")), blk("Q")
        fwd = [table2(ca.vertcat(clamp(U[i], "U_lo", "U_hi"), clamp(P[i], "P_lo", "P_hi")), g_fwd, v_fwd)
               for i in range(4)]
        forward = ca.Function("vmap_forward", [U, P, m], [ca.vertcat(*fwd)], ["U", "P", "valve_map"], ["q_m"])
        volts, q_sat = [], []
        g_inv, v_inv = ca.vertcat(blk("S"), blk("PI")), blk("INV")
        pi, qmax_v, qmin_v = blk("PI"), blk("QMAX"), blk("QMIN")
        table = lambda sigma, pc: inv2(ca.vertcat(sigma, pc), g_inv, v_inv)  # noqa: E731
        for i in range(4):
            pc = clamp(P[i], "PI_lo", "PI_hi")
            u, qs = _saturated_inverse(q[i], pc, row1(pc, pi, qmax_v), row1(pc, pi, qmin_v), table)
            volts.append(u)
            q_sat.append(qs)
        inverse = ca.Function("vmap_inverse", [q, P, m], [ca.vertcat(*volts), ca.vertcat(*q_sat)],
                              ["q_m", "P", "valve_map"], ["U", "q_sat"])
        return cls(forward, inverse)


def _saturated_inverse(q, pc, qmax, qmin, table):
    """(U, q_sat) of one valve: the request saturated to [q_min, q_max] at that pressure, as a
    signed fraction s, and the voltage of sigma = sgn(s) sqrt|s| from ``table(sigma, pc)``."""
    s = ca.if_else(q >= 0, q / qmax, q / (-qmin))
    s = ca.fmin(ca.fmax(s, -1), 1)
    q_sat = ca.if_else(s >= 0, s * qmax, -s * qmin)
    sigma = ca.sign(s) * ca.sqrt(ca.fabs(s))
    return table(sigma, pc), q_sat
