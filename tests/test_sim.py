"""The closed-loop simulator and the paper's scenarios (Table 4, Fig. 8, bad input, determinism)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from birthsim import errors, metrics, run, scenario, sim

# A 1.5 s disturbance-like scenario: one y-only, one both and one x-only plateau.
SHORT = ["duration=1.5", "settle=0.1", "force.y_on=0.2", "force.x_on=0.6", "force.y_off=1.0",
         "force.x_off=1.4", "force.ramp=0.05", "force.measure=0.2"]


@pytest.fixture(scope="module")
def disturbance_period(lib):
    """The first 10 s period of the disturbance scenario (section 7.2), both controllers."""
    sc = scenario.load("disturbance", ["duration=10"])
    return {c: sim.simulate(lib, sc, c, progress=False) for c in sim.CONTROLLERS}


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


@pytest.mark.parametrize("controller", sim.CONTROLLERS)
def test_single_axis_stiffness_close_to_setpoint(disturbance_period, controller):
    """Table 4: single-axis plateaus within a few percent of K_set (paper: |E| <= 1.1 %)."""
    st = metrics.stiffness(disturbance_period[controller])
    assert [e["direction"] for e in st] == ["y", "xy", "x"]
    y, xy, x = st
    assert y["K_set_y"] == 1500 and x["K_set_x"] == 1500
    assert abs(y["err_y_pct"]) < 3.0
    assert abs(x["err_x_pct"]) < 3.0
    assert y["err_x_pct"] is None and x["err_y_pct"] is None          # axis not loaded
    # displacement about F/K: 50 N / 1500 N/m = 33 mm (Table 4: 33.08 mm, -33 mm)
    assert y["dy_mm"] == pytest.approx(33.3, abs=1.5)
    assert x["dx_mm"] == pytest.approx(-33.3, abs=1.5)


def test_diagonal_plateau_shows_larger_error(disturbance_period):
    """Section 7.2: the non-diagonal joint stiffness (eq. 67) makes the diagonal plateau worse.

    Table 4 (backstepping, K = 1500 N/m): E_y = -9.30 % on the diagonal versus 0.77 % alone.
    """
    y, xy, x = metrics.stiffness(disturbance_period["backstepping"])
    assert abs(xy["err_y_pct"]) > 3 * abs(y["err_y_pct"])
    assert xy["err_y_pct"] == pytest.approx(-9.3, abs=2.0)


def test_pneumatic_stiffness_follows_reference(lib):
    sc = scenario.load("tracking", ["duration=8", "settle=2"])
    for c in sim.CONTROLLERS:
        tr = metrics.tracking(lib, sim.simulate(lib, sc, c, progress=False))
        # K_pneud is 2000-6000 N/m (cylinder 1) and 1000-3000 N/m (cylinder 2)
        assert tr["rms_kpneu1"] < 50.0 and tr["rms_kpneu2"] < 50.0
        assert tr["rms_x_mm"] < 3.0 and tr["rms_y_mm"] < 3.0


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
    with pytest.raises(errors.InfeasibleGainsError, match=r"period 3 of the schedule, schedule at t = 20\.000 s.*eq\. \(64\).*B_cl1"):
        sim.prepare(lib, sc, sc.p_ctl())


def test_reference_outside_workspace_names_time_and_point(lib):
    sc = scenario.load("circle_paper")
    with pytest.raises(errors.ScenarioError, match=r"leaves the workspace at t = 0\.000 s, \(x_cd, y_cd\) = \(0\.4900"):
        sim.prepare(lib, sc, sc.p_ctl())
    sim.prepare(lib, scenario.load("circle"), scenario.load("circle").p_ctl())   # the feasible variant


def test_divergence_stops_with_time_state_and_log(lib):
    # 500 N (the bound of force.F_x, above the cylinders' 295 N of paper T1) pulls the end effector
    # through the stroke end, without end stop: the divergence guard stops the run
    sc = scenario.load("disturbance", SHORT + ["force.F_x=-500.0", "params.k_stop=0.0"])
    with pytest.raises(errors.DivergenceError) as exc:
        sim.simulate(lib, sc, "backstepping", progress=False)
    e = exc.value
    assert e.t is not None and 0 < e.t < 1.5
    assert "t = " in str(e) and "y1=" in str(e)
    assert e.log.n == int(round(e.t / sc.dt_control)) and e.log.n > 0
    assert np.all(np.isfinite(e.log.log[:-1, :12]))


def test_run_cli_writes_summary_and_logs(tmp_path):
    status = run.main(["--generated", "--scenario", "disturbance", "--controller", "both", "--quiet",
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
        assert z["t"].shape == (1500,)


def test_run_cli_refuses_bad_input(tmp_path, capsys):
    assert run.main(["--generated", "--scenario", "circle_paper", "--quiet", "--out", str(tmp_path)]) == 2
    assert "leaves the workspace" in capsys.readouterr().err
    assert run.main(["--generated", "--scenario", "tracking", "--set", "params.M=-1", "--quiet",
                     "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err == "error: --set: params.M = -1 kg is outside [0.05, 50] kg\n"
