"""The closed-loop simulator and the paper's scenarios (Table 4, Fig. 8, bad input, determinism)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from birthsim import errors, logio, metrics, run, scenario, sim

# A 1.5 s disturbance-like scenario: one y-only, one both and one x-only plateau.
SHORT = ["duration=1.5", "settle=0.1", "force.y_on=0.2", "force.x_on=0.6", "force.y_off=1.0",
         "force.x_off=1.4", "force.ramp=0.05", "force.measure=0.2"]


@pytest.fixture(scope="module")
def disturbance_periods(lib):
    """Periods 1-3 of the disturbance scenario (section 7.2: K_cl 1500, 2250, 3000 N/m with
    B_cl1 = 250, B_cl2 = 500 N s/m, the periods of the paper's Table 4), both controllers."""
    sc = scenario.load("disturbance", ["duration=30"])
    return {c: sim.simulate(lib, sc, c, progress=False) for c in sim.CONTROLLERS}


@pytest.fixture(scope="module")
def tracking_runs(lib):
    """The tracking scenario of section 7.1 as docs/findings.md runs it (30 s, errors after 2 s)."""
    sc = scenario.load("tracking")
    return {c: metrics.tracking(lib, sim.simulate(lib, sc, c, progress=False)) for c in sim.CONTROLLERS}


@pytest.mark.parametrize("controller", sim.CONTROLLERS)
def test_compiled_and_casadi_paths_agree(lib, sym, controller):
    sc = scenario.load("disturbance", SHORT)
    a = sim.simulate(lib, sc, controller, progress=False)
    b = sim.simulate(sym, sc, controller, progress=False)
    assert a.log.shape == b.log.shape == (1500, len(a.columns))
    # same arithmetic in the same order: states agree to 1e-9 relative (observed: 0)
    scale = np.maximum(np.abs(a.log[:, :12]), 1e-3)
    assert np.max(np.abs(a.log[:, :12] - b.log[:, :12]) / scale) < 1e-9
    assert np.allclose(a.x_final, b.x_final, rtol=1e-9, atol=1e-12)


def test_same_scenario_gives_bit_identical_run(lib):
    sc = scenario.load("tracking", ["duration=1.0", "settle=0.1"])
    a = sim.simulate(lib, sc, "backstepping", progress=False)
    b = sim.simulate(lib, sc, "backstepping", progress=False)
    assert a.log.tobytes() == b.log.tobytes()


def test_controller_sees_only_measurements(lib):
    """Changing the plant's temperatures (not measured) must not change the first command."""
    sc = scenario.load("disturbance", SHORT)
    inp = sim.prepare(lib, sc, sc.p_ctl())
    r1 = sim.simulate(lib, sc, "backstepping", progress=False, inputs=inp)
    hot = scenario.load("disturbance", SHORT + ["initial.T=330"])
    r2 = sim.simulate(lib, hot, "backstepping", progress=False, inputs=inp)
    i = r1.columns.index("U_p1")
    assert np.array_equal(r1.log[0, i:i + 4], r2.log[0, i:i + 4])
    assert not np.array_equal(r1.log[-1, :12], r2.log[-1, :12])      # ... while the plant differs


# Table 4's single-axis plateaus, periods 1-3, largest |E| over K_cl = 1500, 2250, 3000 N/m
# as measured by `python -m birthsim.run --generated --scenario disturbance --quiet
# --no-figures --out /tmp/d` (tables.txt): backstepping y 0.46/0.17/0.09, x 0.62/0.60/0.59 %;
# impedance y 0.82/0.31/0.17, x 0.02/0.00/0.00 %; backstepping_full y 0.06/0.00/0.01,
# x 0.00/0.00/0.00 %.  The paper: |E| <= 1.09 %.
SINGLE_AXIS_MEASURED_PCT = {("backstepping", "y"): 0.46, ("backstepping", "x"): 0.62,
                            ("impedance", "y"): 0.82, ("impedance", "x"): 0.02,
                            ("backstepping_full", "y"): 0.06, ("backstepping_full", "x"): 0.00}
# Margin: the 0.3 point by which a settled simulated plateau may differ from its static
# equilibrium (tests/test_statics.py); a drift beyond it is a change of the controller.
TABLE4_MARGIN_PCT = 0.3


@pytest.mark.parametrize("controller", sim.CONTROLLERS)
def test_single_axis_stiffness_close_to_setpoint(disturbance_periods, controller):
    """Table 4: single-axis plateaus within the measured errors plus TABLE4_MARGIN_PCT."""
    st = metrics.stiffness(disturbance_periods[controller])
    assert [e["direction"] for e in st] == ["y", "xy", "x"] * 3
    for y, x, K in zip(st[0::3], st[2::3], (1500.0, 2250.0, 3000.0), strict=True):
        assert y["K_set_y"] == K and x["K_set_x"] == K
        assert y["settled"] and x["settled"]
        assert abs(y["err_y_pct"]) <= SINGLE_AXIS_MEASURED_PCT[controller, "y"] + TABLE4_MARGIN_PCT, y
        assert abs(x["err_x_pct"]) <= SINGLE_AXIS_MEASURED_PCT[controller, "x"] + TABLE4_MARGIN_PCT, x
        assert y["err_x_pct"] is None and x["err_y_pct"] is None          # axis not loaded
        # the errors above fix the size; this checks sign and unit (mm): d = F / K (F_y > 0, F_x < 0)
        assert y["F_y"] > 0 > x["F_x"]
        assert y["dy_mm"] == pytest.approx(1e3 * y["F_y"] / K, rel=0.02)
        assert x["dx_mm"] == pytest.approx(1e3 * x["F_x"] / K, rel=0.02)


# The paper's diagonal E_y (Table 4, K_cl = 1500, 2250, 3000 N/m).
PAPER_DIAGONAL_EY_PCT = {"backstepping": (-9.30, -6.00, -4.76), "impedance": (-10.06, -6.83, -4.76)}
# Measured (the command above): backstepping -9.70/-6.44/-4.80, impedance -9.07/-6.27/-4.75 %,
# 0.04-0.99 point from the paper (largest: impedance at 1500 N/m); the bound is the largest
# difference plus TABLE4_MARGIN_PCT.
DIAGONAL_VS_PAPER_PCT = 0.99 + TABLE4_MARGIN_PCT


@pytest.mark.parametrize("controller", sorted(PAPER_DIAGONAL_EY_PCT))
def test_diagonal_plateau_shows_larger_error(disturbance_periods, controller):
    """Section 7.2: the diagonal plateau's E_y is negative and larger than the single-axis one.

    The paper names the non-diagonal joint stiffness of eq. (67); for K_clx = K_cly those
    terms vanish (tests/test_statics.py).  The mechanism is static and geometric: at the
    loaded pose the arm has turned into F_ex, whose tangential part adds to F_ey
    (birthsim.statics predicts every plateau, docs/findings.md explains it).
    """
    st = metrics.stiffness(disturbance_periods[controller])
    for y, xy, paper in zip(st[0::3], st[1::3], PAPER_DIAGONAL_EY_PCT[controller], strict=True):
        assert xy["err_y_pct"] < 0
        assert abs(xy["err_y_pct"]) > 3 * abs(y["err_y_pct"])
        assert xy["err_y_pct"] == pytest.approx(paper, abs=DIAGONAL_VS_PAPER_PCT)


# Tracking errors of `python -m birthsim.run --generated --scenario tracking --quiet
# --no-figures --out /tmp/t` (summary.json, 30 s, after 2 s): position rms (mm) and
# pneumatic stiffness rms (N/m).  The run is deterministic (bit-identical on one build);
# +/- 10 % admits other compilers and small model refinements, while the earlier bound
# (3 mm, 3 times the backstepping's x error) let a 3x regression pass.  Measured with the force integrators'
# anti-windup (models/antiwindup.py; with --set ctl_params.ctl_antiwindup=0 the former 0.955, 0.156, 2.75,
# 12.43 / 0.0453, 0.107, 2.79, 5.58 / 0.0156, 0.0444, 1.46, 0.433).
TRACKING_MEASURED = {
    "backstepping": {"rms_x_mm": 0.939, "rms_y_mm": 0.163, "rms_kpneu1": 2.69, "rms_kpneu2": 10.3},
    "impedance": {"rms_x_mm": 0.0436, "rms_y_mm": 0.114, "rms_kpneu1": 2.71, "rms_kpneu2": 5.58},
    "backstepping_full": {"rms_x_mm": 0.0156, "rms_y_mm": 0.045, "rms_kpneu1": 1.45, "rms_kpneu2": 0.433},
}
TRACKING_REL_TOL = 0.10


@pytest.mark.parametrize("controller", sim.CONTROLLERS)
def test_tracking_errors_near_measured(tracking_runs, controller):
    """Fig. 8: position and K_pneu tracking errors within 10 % of the values measured."""
    tr = tracking_runs[controller]
    for key, value in TRACKING_MEASURED[controller].items():
        assert tr[key] == pytest.approx(value, rel=TRACKING_REL_TOL), (key, tr[key])


def test_backstepping_tracking_loss_is_mainly_on_x(tracking_runs):
    """docs/findings.md: the backstepping's rms error is 21 times the impedance's on x and
    1.5 times on y (measured above); the claim checked is the ordering, x's ratio more than
    5 times y's (measured: 14 times)."""
    bs, imp = tracking_runs["backstepping"], tracking_runs["impedance"]
    ratio_x, ratio_y = bs["rms_x_mm"] / imp["rms_x_mm"], bs["rms_y_mm"] / imp["rms_y_mm"]
    assert ratio_x > 5 * ratio_y, (ratio_x, ratio_y)


def test_unknown_scenario_key_is_named():
    with pytest.raises(errors.ScenarioError, match=r"unknown key 'F_z' in \[force\] \(type = 'plateaus'\)"):
        scenario.load("disturbance", ["force.F_z=3"])
    with pytest.raises(errors.ScenarioError, match="unknown key 'bogus' in \\[scenario\\]"):
        scenario.validate({**scenario.load("tracking").tables, "scenario": {
            **scenario.load("tracking").tables["scenario"], "bogus": 1}})


def test_non_integer_step_ratio_is_refused():
    with pytest.raises(errors.ScenarioError, match="whole number"):
        scenario.load("tracking", ["dt_plant=3e-4"])


def test_infeasible_schedule_names_time_and_bound(lib):
    sc = scenario.load("disturbance", ["schedule.B_cl1=[250.0, 250.0, 30.0, 500.0, 500.0, 500.0]"])
    with pytest.raises(errors.InfeasibleGainsError,
                       match=r"period 3 of the schedule, schedule at t = 20\.000 s.*eq\. \(64\).*B_cl1"):
        sim.prepare(lib, sc, sc.p_ctl())


def test_reference_outside_workspace_names_time_and_point(lib):
    sc = scenario.load("circle_paper")
    with pytest.raises(errors.ScenarioError, match=r"leaves the workspace at t = 0\.000 s, \(x_cd, y_cd\) = \(0\.4900"):
        sim.prepare(lib, sc, sc.p_ctl())
    sim.prepare(lib, scenario.load("circle"), scenario.load("circle").p_ctl())   # the feasible variant


def test_divergence_stops_with_time_state_and_log(lib):
    # 500 N (the bound of force.F_x, above the cylinders' 295 N of paper T1) pulls the end effector
    # through the stroke end, without end stop: the divergence guard stops the run (the load check, which
    # refuses that push before the run, only warns here)
    sc = scenario.load("disturbance", SHORT + ["force.F_x=-500.0", "params.k_stop=0.0", "load.check=warn"])
    with pytest.raises(errors.DivergenceError) as exc:
        sim.simulate(lib, sc, "backstepping", progress=False)
    e = exc.value
    assert e.t is not None and 0 < e.t < 1.5
    assert "t = " in str(e) and "y1=" in str(e)
    assert e.log.n == int(round(e.t / sc.dt_control)) and e.log.n > 0
    assert np.all(np.isfinite(e.log.log[:-1, :12]))


def test_run_cli_writes_summary_and_logs(tmp_path):
    status = run.main(["--generated", "--scenario", "disturbance", "--controller", "all", "--quiet",
                       "--no-figures", "--out", str(tmp_path), *sum((["--set", s] for s in SHORT), [])])
    assert status == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    for c in sim.CONTROLLERS:
        entry = summary[c]
        assert set(entry) >= {"tracking", "stiffness", "sim_time_s", "wall_time_s"}
        assert entry["sim_time_s"] == pytest.approx(1.5)
        keys = {"direction", "K_set_x", "K_set_y", "B_cl1", "B_cl2", "dx_mm", "dy_mm", "K_meas_x",
                "K_meas_y", "err_x_pct", "err_y_pct"}
        assert all(keys <= set(e) for e in entry["stiffness"])
        assert {e["direction"] for e in entry["stiffness"]} == {"x", "y", "xy"}
    with np.load(tmp_path / "disturbance_backstepping.npz") as z:
        cols = [str(c) for c in z["columns"]]
        assert {"t", "y1", "x_c", "U_p1", "z1", "F_ex", "K_clx"} <= set(cols)
        assert z["t"].shape == (1500 // logio.LOG_EVERY,)           # every LOG_EVERY-th of the 1500 periods


def test_run_cli_refuses_bad_input(tmp_path, capsys):
    assert run.main(["--generated", "--scenario", "circle_paper", "--quiet", "--out", str(tmp_path)]) == 2
    assert "leaves the workspace" in capsys.readouterr().err
    assert run.main(["--generated", "--scenario", "tracking", "--set", "params.M=-1", "--quiet",
                     "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err == "error: --set: params.M = -1 kg is outside [0.05, 50] kg\n"


def test_a_run_that_leaves_the_model_stops_naming_the_bound(lib):
    # 450 N on both axes drives a chamber beyond the 7 bar of the valve map (the plant's map ends there)
    sc = scenario.load("disturbance", ["duration=2", "force.F_x=-450", "force.F_y=-450"])
    with pytest.raises(errors.DivergenceError) as exc:
        sim.simulate(lib, sc, "backstepping", progress=False)
    msg = str(exc.value)
    assert "out of the model at t = " in msg and "outside the valve map's pressures [99900, 700700] Pa" in msg
    res = exc.value.log
    assert res.status == "out of the model" and res.n > 0                   # what was logged is kept


def test_model_bounds_name_the_element_value_and_bound(lib):
    from birthsim_models import layout as L
    x = sim.initial_state(lib, scenario.load("disturbance"), scenario.load("disturbance").p_plant())
    from birthsim import valve_maps
    plant_map = valve_maps.default()
    assert sim.model_violation(x, plant_map) is None
    for name, value, needle in (("T_n2", 460.0, "T_n2 = 460 K is outside [200, 450] K"),
                                ("v1", -2.5, "|v1| = 2.5 m/s is above 2 m/s"),
                                ("P_p2", 0.5e5, "P_p2 = 50000 Pa is outside")):
        y = x.copy()
        y[L.STATE[name]] = value
        assert needle in sim.model_violation(y, plant_map)


def test_a_run_records_its_settings_and_reruns_bit_for_bit(tmp_path, capsys):
    out = tmp_path / "r"
    argv = ["--generated", "--scenario", "disturbance", "--controller", "impedance", "--set", "duration=12",
            "--set", "params.M=2.5", "--quiet", "--no-figures", "--out", str(out)]
    assert run.main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    rec = summary["provenance"]["disturbance"]
    assert rec["tables"]["params"] == {"M": 2.5} and rec["tables"]["scenario"]["duration"] == 12
    assert {"name": "M", "unit": "kg", "value": 2.5} in rec["p_plant"]
    assert {"name": "M", "unit": "kg", "value": 2.0} in rec["p_ctl"]                # the controller's model
    assert len(rec["valve_maps"]["plant"]["sha256"]) == 64 and rec["versions"]["numpy"]
    assert rec["argv"] == argv and rec["paper_settings"] is False and rec["seed"] == 1
    assert summary["units"]["stiffness"]["K_meas_x"] == "N/m"
    assert "[paper" not in (out / "tables.txt").read_text()                 # not the paper's settings
    _, meta = logio.load(out / "disturbance_impedance.npz")
    assert meta["record"]["tables"]["params"] == {"M": 2.5} and meta["units"]["P_p1"] == "Pa"
    assert run.main(["--generated", "--rerun", str(out / "summary.json")]) == 0
    assert "reproduced bit for bit" in capsys.readouterr().out
    e = summary["scenarios"]["disturbance"]["impedance"]["stiffness"][0]
    e["K_meas_y"] = e["K_meas_y"] + 1e-9                                   # one number off
    (out / "summary.json").write_text(json.dumps(summary))
    assert run.main(["--generated", "--rerun", str(out / "summary.json")]) == 1


def test_only_the_papers_settings_are_the_papers():
    from birthsim import record
    assert record.is_paper(scenario.load("disturbance"))
    assert not record.is_paper(scenario.load("disturbance", ["params.M=2.5"]))
    assert not record.is_paper(scenario.load("disturbance", ['sensors.mode="rig"']))
    assert not record.is_paper(scenario.load("hand"))                      # section 8.2, but rig sensing
    # another accepted integrator is how the paper's scenario is integrated, not another scenario
    assert record.is_paper(scenario.load("disturbance", ['sim.integrator="imex"', "sim.imex_step=5e-4"]))
    assert not record.is_paper(scenario.load("disturbance", ['sim.integrator="imex"', "duration=20"]))


def test_a_run_that_did_not_finish_is_in_the_summary_and_the_tables(tmp_path):
    out = tmp_path / "r"
    argv = ["--generated", "--scenario", "disturbance", "--controller", "backstepping", "--set", "duration=2",
            "--set", "force.F_x=-450", "--set", "force.F_y=-450", "--quiet", "--no-figures", "--out", str(out)]
    assert run.main(argv) == 3
    e = json.loads((out / "summary.json").read_text())["scenarios"]["disturbance"]["backstepping"]
    assert e["status"] == "out of the model" and "outside the valve map's pressures" in e["message"]
    assert "disturbance / backstepping: did not finish (out of the model at t = " in (out / "tables.txt").read_text()
    assert run.main(["--generated", "--rerun", str(out / "summary.json")]) == 0      # fails again, the same way
