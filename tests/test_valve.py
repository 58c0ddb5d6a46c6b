"""Acceptance 4 (c): the servovalve map and its inverse (section 3.4, Fig. 5, NOTES 2).

- valve_flow is strictly increasing in the voltage at every fixed pressure (the inverse
  exists row by row, NOTES 2);
- at 5 V (mid position, flow blocked: Festo, NOTES 2) the net flow is leakage only;
- valve_voltage inverts valve_flow within what the valve can deliver at that pressure
  and saturates a request outside it (q_sat).
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import assert_close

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
