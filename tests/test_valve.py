"""Acceptance 4 (c): the servovalve map and its inverse (section 3.4, Fig. 5, NOTES 2).

- valve_flow is strictly increasing in the voltage at every fixed pressure (the inverse
  exists row by row, NOTES 2);
- at 5 V (mid position, flow blocked: Festo, NOTES 2) the net flow is leakage only;
- valve_voltage inverts valve_flow within what the valve can deliver at that pressure
  and saturates a request outside it (q_sat);
- at Festo's nominal condition the map delivers the catalogue's standard nominal flow.
"""
from __future__ import annotations

import numpy as np
import pytest

from birthsim_models import params
from conftest import assert_close

# Festo MPYE-5-M5-010-B (NOTES 2): standard nominal flow 100 l/min +/- 10 %, measured at
# p1 = 6 bar gauge (7 bar abs) with a 1 bar pressure drop, given at DIN 1343 normal
# conditions: 0 degC, 1.01325 bar, where dry air has rho_n = 1.293 kg/m^3.
FESTO_QN_L_MIN = 100.0
FESTO_QN_TOL = 0.10
FESTO_P1_PA, FESTO_DP_PA = 7.0e5, 1.0e5           # absolute supply, pressure drop
DIN1343_P_PA, DIN1343_T_K, DIN1343_RHO = 101325.0, 273.15, 1.293
U_FULL = 10.0                                     # V, full opening towards the working port
U_FINE = np.linspace(0.0, 10.0, 4001)          # 2.5 mV, 20 points per cell of the 0.05 V map grid
P_ROWS = [1.0e5, 1.013e5, 1.5e5, 2.0e5, 3.33e5, 4.0e5, 5.0e5, 6.0e5, 6.9e5, 7.0e5]


def flow_at(lib, U, Pc):
    """valve_flow of one chamber pressure Pc for each voltage in U (all four valves alike)."""
    out = lib.valve_flow.batch(U=np.repeat(np.asarray(U, float)[:, None], 4, axis=1), P=np.full(4, Pc))
    assert_close(out, np.repeat(out[:, :1], 4, axis=1), rtol=0, what="the four valves differ")
    return out[:, 0]


@pytest.mark.parametrize("Pc", P_ROWS)
def test_flow_strictly_increasing_in_voltage(lib, Pc):
    q = flow_at(lib, U_FINE, Pc)
    dq = np.diff(q)
    assert np.all(dq > 0), f"at P = {Pc:g} Pa the flow does not increase between " \
                           f"{U_FINE[np.argmin(dq)]:.4f} and {U_FINE[np.argmin(dq) + 1]:.4f} V (dq = {dq.min():.3e})"


@pytest.mark.parametrize("Pc", P_ROWS)
def test_mid_position_flow_is_leakage_only(lib, Pc):
    """|q(5 V)| <= 7 % of the full flow: NOTES 2, maximum leakage 7 l/min for 100 l/min nominal."""
    q0, q5, q10 = flow_at(lib, [0.0, 5.0, 10.0], Pc)
    full = max(abs(q0), abs(q10))
    assert abs(q5) <= 0.07 * full, f"q(5 V) = {q5:.3e} kg/s, full flow {full:.3e} kg/s at {Pc:g} Pa"


@pytest.mark.parametrize("Pc", [1.2e5, 3.0e5, 5.0e5, 6.8e5])
def test_fills_above_and_exhausts_below_mid_position(lib, Pc):
    """Between P_atm and P_s: 10 V fills, 0 V exhausts, and the full flows are of the size of
    NOTES 2 (about 3.7 g/s choked at 7 bar: no more than 5 g/s)."""
    q0, q10 = flow_at(lib, [0.0, 10.0], Pc)
    assert q10 > 0 > q0, (q0, q10)
    assert max(-q0, q10) < 5e-3, (q0, q10)


def test_voltage_inverts_flow_within_the_deliverable_range(lib, rng):
    """valve_flow(valve_voltage(q, P), P) = q for q_min(P) <= q <= q_max(P), and q_sat = q.

    Tolerance 0.2 % of the deliverable range q_max - q_min: the inverse is a table of 401
    nodes in the normalised flow (spacing 0.5 % of the range) interpolated linearly, also
    in the pressure (valve.py, ValveTable); it is exact on its nodes only.
    """
    n = 500
    Pc = rng.uniform(1.05e5, 6.95e5, (n, 4))         # inside the rows that can fill and exhaust
    q_max = lib.valve_flow.batch(U=np.full((n, 4), 10.0), P=Pc)
    q_min = lib.valve_flow.batch(U=np.zeros((n, 4)), P=Pc)
    q = q_min + rng.uniform(0, 1, (n, 4)) * (q_max - q_min)
    inv = lib.valve_voltage.batch(q_m=q, P=Pc)
    assert np.all((inv.U >= 0) & (inv.U <= 10)), "voltage outside 0-10 V"
    assert_close(inv.q_sat, q, rtol=1e-12, scale=q_max - q_min, what="q_sat inside the range")
    back = lib.valve_flow.batch(U=inv.U, P=Pc)
    err = np.abs(back - q) / (q_max - q_min)
    assert err.max() <= 2e-3, f"round trip error {err.max():.2e} of the range at P = {Pc.flat[err.argmax()]:g} Pa, " \
                              f"q = {q.flat[err.argmax()]:.4e} kg/s"


@pytest.mark.parametrize("factor, U_expected, side", [(1.5, 10.0, "q_max"), (-1.5, 0.0, "q_min"),
                                                       (50.0, 10.0, "q_max"), (-50.0, 0.0, "q_min")])
def test_voltage_saturates_outside_the_deliverable_range(lib, rng, factor, U_expected, side):
    """A request beyond q_max(P) (or below q_min(P)) gives q_sat = q_max (q_min) and U = 10 V (0 V)."""
    n = 100
    Pc = rng.uniform(1.05e5, 6.95e5, (n, 4))
    q_max = lib.valve_flow.batch(U=np.full((n, 4), 10.0), P=Pc)
    q_min = lib.valve_flow.batch(U=np.zeros((n, 4)), P=Pc)
    bound = q_max if side == "q_max" else q_min
    # beyond the bound by |factor| - 1 times the deliverable range
    q = bound + np.sign(factor) * (abs(factor) - 1) * (q_max - q_min)
    inv = lib.valve_voltage.batch(q_m=q, P=Pc)
    assert_close(inv.q_sat, bound, rtol=1e-9, scale=q_max - q_min, what=f"q_sat = {side}")
    assert np.all(np.abs(inv.U - U_expected) <= 1e-9), f"saturated voltage {inv.U[np.abs(inv.U - U_expected) > 1e-9]}"


def test_nominal_flow_at_festo_condition(lib):
    """10 V, supply 7 bar abs into a chamber at 6 bar abs: Festo's 100 l/min (DIN 1343) +/- 10 %.

    100 l/min at rho_n = 1.293 kg/m^3 is 2.155 g/s.  The map's net chamber flow there is
    2.121 g/s = 98.4 l/min (-1.6 %): the open filling edge gives +2.3 % (C_max of NOTES 2,
    scaled from the 1/4 size data) and the closed exhausting edge leaks -3.9 % (C_leak,
    NOTES 2).  Festo's own +/- 10 % covers both, so the bound is the catalogue's.  (In
    ISO 6358 reference units, rho_0 = 1.185 kg/m^3 at 20 degC, the same flow reads
    107 l/min: the catalogue figure is DIN 1343, not ISO 6358's reference.)
    """
    # the map's supply is Festo's test supply (the default map's synthesis parameter)
    synth = {q.name: q.default for q in params.VALVE_SYNTH}
    assert synth["P_s"] == FESTO_P1_PA
    # DIN 1343's density is that of air (r of Table 3) at its normal state, to 0.1 %
    r = params.BY_NAME["r"].default
    assert DIN1343_RHO == pytest.approx(DIN1343_P_PA / (r * DIN1343_T_K), rel=1e-3)
    q_nominal = FESTO_QN_L_MIN * 1e-3 / 60.0 * DIN1343_RHO          # kg/s
    q_map = flow_at(lib, [U_FULL], FESTO_P1_PA - FESTO_DP_PA)[0]
    assert abs(q_map / q_nominal - 1) <= FESTO_QN_TOL, (
        f"map {q_map * 1e3:.4f} g/s = {q_map / DIN1343_RHO * 60e3:.1f} l/min (DIN 1343), "
        f"Festo {q_nominal * 1e3:.4f} g/s")
