"""Transient metrics (issue 12, item 5): overshoot, 2 % settling time, rise time and steady-state error,
on synthetic responses with known values, per plateau and per reference step, in summary.json,
tables.txt and sweep rows."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from birthsim import metrics, run as run_cli, scenario, sim, transients
from birthsim.trajectory import FileReference

DT = 1e-3                       # s, the sampling of the synthetic responses
TIME_TOL = 1.5 * DT             # s: crossings interpolated between samples


def _first_order(t, tau):
    return np.where(t >= 0, 1 - np.exp(-np.clip(t, 0, None) / tau), 0.0)


def _second_order(t, zeta, wn):
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    tt = np.clip(t, 0, None)
    return np.where(t >= 0, 1 - np.exp(-zeta * wn * tt) * np.sin(wd * tt + phi) / math.sqrt(1 - zeta**2), 0.0)


def test_first_order_step():
    """y = 1 - exp(-t/tau): no overshoot, rise time tau ln 9, 2 % settling time tau ln 50."""
    tau = 0.1
    t = np.arange(-0.2, 3.0, DT)
    r = transients.step_response(t, 0.2 + 0.05 * _first_order(t, tau), 0.0, 3.0, 0.2, 0.5, target=0.25)
    assert r["overshoot_pct"] <= 1e-6
    assert abs(r["rise_time_s"] - tau * math.log(9)) <= TIME_TOL
    assert abs(r["settling_time_s"] - tau * math.log(50)) <= TIME_TOL
    assert abs(r["step"] - 0.05) <= 1e-9 and abs(r["ss_error"]) <= 1e-9


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_second_order_step(zeta, sign):
    """Underdamped second order: overshoot 100 exp(-pi zeta / sqrt(1 - zeta^2)); rise and settling
    times as solved on the analytic response (brentq; the last exit from the 2 % band on a fine grid)."""
    wn = 20.0
    t = np.arange(-0.1, 4.0, DT)
    y = -0.01 + sign * 0.03 * _second_order(t, zeta, wn)
    r = transients.step_response(t, y, 0.0, 4.0, -0.01, 0.5, target=-0.01 + sign * 0.03)
    assert abs(r["overshoot_pct"] - 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))) <= 0.05
    g = lambda x, lev: _second_order(np.array([x]), zeta, wn)[0] - lev        # noqa: E731
    t_peak = math.pi / (wn * math.sqrt(1 - zeta**2))
    rise = brentq(g, 1e-9, t_peak, args=(0.9,)) - brentq(g, 1e-9, t_peak, args=(0.1,))
    assert abs(r["rise_time_s"] - rise) <= TIME_TOL
    fine = np.arange(0.0, 4.0, 1e-6)
    out = np.flatnonzero(np.abs(_second_order(fine, zeta, wn) - 1) > transients.BAND)
    assert abs(r["settling_time_s"] - fine[out[-1] + 1]) <= TIME_TOL
    assert abs(r["ss_error"]) <= 1e-6 * 0.03


def test_unsettled_and_absent_steps():
    t = np.arange(0.0, 1.0, DT)
    slow = transients.step_response(t, _first_order(t, 0.5), 0.0, 1.0, 0.0, 0.5)     # still rising at the end
    assert slow["settling_time_s"] is None and slow["rise_time_s"] is not None
    flat = transients.step_response(t, np.full_like(t, 2.0), 0.0, 1.0, 2.0, 0.1, target=2.5, min_step=1e-6)
    assert flat["overshoot_pct"] is None and flat["settling_time_s"] is None and flat["ss_error"] == -0.5


def test_holds_and_steps():
    dt = 0.01
    r = np.r_[np.zeros(100), np.linspace(0, 1, 20), np.ones(30), np.linspace(1, 2, 3), np.full(100, 2.0)]
    h = transients.holds(r, np.gradient(r, dt), dt, 1e-3, 0.5)
    assert h == [(0, 100), (153, 253)]                  # the 0.3 s hold at 1 is too short


@pytest.fixture(scope="module")
def disturbance(lib):
    sc = scenario.load("disturbance", ["duration=20.0"])
    return sc, sim.simulate(lib, sc, "backstepping", progress=False)


def test_plateau_transients_against_the_stiffness(lib, disturbance):
    """Per plateau: the stepped axis only (F_ey on, then F_ex on, then F_ey off); the steady-state
    error is eq. (B.1)'s stiffness error as a length, F/K_meas - F/K_set, on the single-axis plateaus."""
    sc, res = disturbance
    tr = transients.plateaus(lib, res)
    st = {e["index"]: e for e in metrics.stiffness(res)}
    assert [(e["direction"], e["axis"]) for e in tr] == [("y", "y"), ("xy", "x"), ("x", "y")] * 2
    for e in tr:
        assert e["t_step"] == pytest.approx(next(p.t_on for p in res.inputs.plateaus if p.index == e["index"])
                                            - sc.force.ramp)
        assert e["settling_time_s"] is not None and 0 < e["rise_time_s"] < e["settling_time_s"] < 3.0
        s = st[e["index"]]
        if e["direction"] == "y":
            F, K, Kset = s["F_y"], s["K_meas_y"], s["K_set_y"]
            assert e["ss_error_mm"] == pytest.approx(1e3 * (F / K - F / Kset), abs=1e-6)
    # the stiffer the spring for one damping, the less damped: overshoot grows from 1500 to 3000 N/m
    y = [e["overshoot_pct"] for e in tr if e["direction"] == "y"]
    assert y[0] < y[1]


def test_reference_steps_of_a_file_reference(lib):
    """A position reference that holds, steps 10 mm along x and holds: one step, from and to its levels."""
    t = np.arange(0.0, 6.0 + 5e-4, 1e-3)
    s = np.clip((t - 2.0) / 0.5, 0, 1)
    x = 0.35 + 0.01 * (s * s * (3 - 2 * s))                              # a smooth 0.5 s step at 2 s
    base = scenario.validate({"scenario": {"name": "step", "duration": 6.0, "settle": 1.0},
                              "reference": {"type": "constant"}, "schedule": {"K_clx": 2000.0, "K_cly": 2000.0,
                                                                           "B_cl1": 300.0, "B_cl2": 400.0}})
    sc = FileReference.from_arrays(t, x, np.full_like(t, -0.005)).attach(base)
    res = sim.simulate(lib, sc, "backstepping", progress=False)
    steps = transients.reference_steps(lib, res)
    assert [e["signal"] for e in steps] == ["x_c"], steps
    e = steps[0]
    # the levels where the smoothed reference's holds end (below 0.1 mm/s): within 0.01 mm of the file's
    assert e["from"] == pytest.approx(350.0, abs=1e-2) and e["to"] == pytest.approx(360.0, abs=1e-2)
    assert 1.6 < e["t_step"] < 2.0 and 0.5 <= e["move_s"] < 1.3
    assert e["settling_time_s"] is not None and e["settling_time_s"] >= e["rise_time_s"] > 0
    assert abs(e["ss_error"]) < 0.2                      # mm


def test_tracking_stiffness_steps_are_found(lib):
    """The tracking scenario's random K_pneud steps (hold 4 s from 0.5 s): one step per hold after settle."""
    sc = scenario.load("tracking", ["duration=14.0"])
    res = sim.simulate(lib, sc, "backstepping", progress=False)
    steps = [e for e in transients.reference_steps(lib, res) if e["signal"] == "K_pneu1"]
    centres = [e["t_step"] + e["move_s"] / 2 for e in steps]
    assert np.allclose(centres, [4.5, 8.5], atol=0.3), centres
    assert all(e["unit"] == "N/m" for e in steps)


def test_run_writes_transients(tmp_path, capsys):
    short = ["duration=1.5", "settle=0.1", "force.y_on=0.2", "force.x_on=0.6", "force.y_off=1.0",
             "force.x_off=1.4", "force.ramp=0.05", "force.measure=0.2"]
    argv = ["--generated", "--scenario", "disturbance", "--quiet", "--no-figures", "--out", str(tmp_path)]
    assert run_cli.main(argv + sum((["--set", s] for s in short), [])) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    tr = summary["scenarios"]["disturbance"]["backstepping"]["transients"]
    assert len(tr["plateaus"]) == 3 and tr["steps"] == []
    assert set(tr["plateaus"][0]) >= {"overshoot_pct", "rise_time_s", "settling_time_s", "ss_error_mm"}
    text = (tmp_path / "tables.txt").read_text()
    assert "Transients per disturbance plateau, scenario 'disturbance'" in text


def test_flatten_names_and_maxima():
    tr = {"plateaus": [{"index": 0, "direction": "y", "axis": "y", "overshoot_pct": 2.0, "rise_time_s": 0.1,
                        "settling_time_s": 0.5, "ss_error_mm": 0.01},
                       {"index": 1, "direction": "xy", "axis": "x", "overshoot_pct": 5.0, "rise_time_s": 0.2,
                        "settling_time_s": None, "ss_error_mm": 0.02}],
          "steps": [{"index": 0, "signal": "K_pneu1", "unit": "N/m", "overshoot_pct": 1.0, "rise_time_s": 0.6,
                     "settling_time_s": 1.6, "ss_error": -0.7}]}
    cols = transients.flatten(tr)
    assert cols["p00_y_y_overshoot_pct"] == 2.0 and cols["p01_xy_x_settling_s"] is None
    assert cols["s00_K_pneu1_ss_err_N_per_m"] == -0.7
    assert cols["max_plateau_overshoot_pct"] == 5.0 and cols["max_plateau_settling_s"] == 0.5
    assert cols["max_step_settling_s"] == 1.6
