"""Feasibility under load: the chamber pressures and the loaded pose predicted before a run, against the runs.

The prediction (birthsim.feasibility.check_load, birthsim_models.load) is checked against the simulation it
stands for: the plateau pressures of a push, a request that today drives a chamber to the supply, a loaded pose
beyond a stroke end (the piston then sits on its end stop), and the loop's retune.
"""
import logging
import re

import numpy as np
import pytest

import birthsim
from birthsim import feasibility, run as run_mod, scenario, sim, statics
from birthsim.errors import DivergenceError, InfeasibleLoadError
from birthsim.rt.config import LoopConfig, RigConfig, override
from birthsim.rt.control_loop import ControlLoop
from birthsim.rt.rig_io import SimRig
from birthsim.rt.rigsim import ForceSchedule
from birthsim.rt.timing import VirtualClock
from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models import params as _params

logging.getLogger("birthsim").setLevel(logging.ERROR)

CONTROLLERS = controller_table.NAMES
ONE_PERIOD = ["duration=10", "force.n_periods=1"]
# The issue's request: (0.28, -0.03) m at 1200 N/m, section 7.2's pushes, K_pneud1 = 6700 N/m (the x-only
# push then needs N1 within 3 % of the 700 kPa supply)
ISSUE = ["reference.x=0.28", "reference.y=-0.03", "initial.x_c=0.28", "initial.y_c=-0.03", "schedule.K_cl=1200",
         "kpneu.K1=6700"]
# Predicted and simulated plateau pressures agree within 3 kPa (0.5 % of P_s - P_atm): what is left of the
# plateau's motion at its end (the impedance controller's x plateau is still 0.08 mm from its static pose,
# times K_pneu / S = 6000 / 4.1e-4 N/m^3 = 1.1 kPa) and the rest of the chambers' heat exchange.
P_TOL = 3e3           # Pa


@pytest.fixture(scope="module")
def lib():
    return birthsim.load()


def _supply(lib, sc):
    return feasibility.pressure_bounds(lib, sc.p_ctl(), 0.0, sc.valve_map("controller"))[3]


def _one_line(msg: str):
    assert "\n" not in msg and "Traceback" not in msg


def test_load_pressures_satisfy_eqs_8_and_15_at_the_loaded_pose(lib):
    """The compiled pressures give back the force of eq. (5) at rest and K_pneud (eq. 15, each law's own)."""
    p = _params.defaults()
    rng = np.random.default_rng(7)
    for c in controller_table.CONTROLLERS:
        fn = getattr(lib, c.load_pressures)
        for _ in range(20):
            q = rng.uniform([-0.08, -0.15], [0.08, 0.15])
            F, K = rng.uniform(-60, 60, 2), rng.uniform(1000, 8000, 2)
            out = fn(q=q, F_cart=F, K_pneud=K, p=p)
            P = np.asarray(out.P, float).ravel()
            f = lib.f_pneu(P=P, p=p)
            J = np.asarray(lib.jacobian(q=q, p=p), float)
            G = np.asarray(lib.gravity(q=q, p=p), float)
            np.testing.assert_allclose(np.asarray(f.F_pneu) - np.asarray(f.F_pext), G - J.T @ F, atol=1e-8)
            np.testing.assert_allclose(np.asarray(getattr(lib, c.k_pneu)(q=q, P=P, p=p), float).ravel(), K,
                                       rtol=1e-10)


def test_loaded_poses_are_the_statics_equilibria(lib):
    """The batched Newton solve of each law's static balance lands on birthsim.statics' equilibria."""
    for pos, K in (((0.35, -0.005), 1500.0), ((0.28, -0.03), 1200.0)):
        q_d = np.asarray(lib.ikm(pos=np.array(pos)), float)
        sched = L.SCHED.pack({"K_clx": K, "K_cly": K, "B_cl1": 250.0, "B_cl2": 500.0, "K_clxy": 0.0})
        F = feasibility.directions(40.0, 8)
        for c in CONTROLLERS:
            Q = feasibility.loaded_poses(lib, c, q_d, sched, F)
            for j in range(len(F)):
                eq = statics.equilibrium(lib, c, pos, F[j], (K, K), (250.0, 500.0))
                np.testing.assert_allclose(Q[j], eq.q, atol=1e-9, err_msg=f"{c} {F[j]}")


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_predicted_pressures_are_the_simulated_plateaus(lib, controller):
    """Section 7.2's three pushes: each plateau's chamber pressures at rest against the prediction."""
    sc = scenario.load("disturbance", ONE_PERIOD)
    r = sim.simulate(lib, sc, controller, progress=False)
    assert r.warnings == []
    P, t = r.state("P"), r.t
    for pl in r.inputs.plateaus:
        w = np.flatnonzero((t >= pl.t_end - 0.1) & (t <= pl.t_end))
        k = w[-1]
        q_d = L.REF.take(r.inputs.ref[k], ("y_d1", "y_d2"))
        K_pneud = L.REF.take(r.inputs.ref[k], ("K_pneud1", "K_pneud2"))
        (pr,) = feasibility.predict_load(lib, q_d, r.inputs.sched[k], K_pneud, r.inputs.fext[w].mean(0), sc.p_ctl(),
                                         controller)
        assert pr.ok, pr.problems
        np.testing.assert_allclose(P[w].mean(0), pr.P, atol=P_TOL, err_msg=f"{controller} {pl.direction}")


def test_the_issues_request_is_refused_before_the_run_and_does_reach_the_supply(lib):
    sc = scenario.load("disturbance", [*ONE_PERIOD, *ISSUE])
    P_s = _supply(lib, sc)
    hi = P_s - sc.load.margin * (P_s - sc.p_ctl()[_params.INDEX["P_atm"]])
    with pytest.raises(InfeasibleLoadError) as exc:
        sim.prepare(lib, sc, sc.p_ctl(), ["backstepping_full"])
    msg = str(exc.value)
    _one_line(msg)
    m = re.search(r"chamber (P_[pn][12]) = ([\d.]+) kPa above the bound ([\d.]+) kPa", msg)
    assert m, msg
    assert float(m.group(3)) == pytest.approx(hi / 1e3, abs=0.05)
    assert hi < float(m.group(2)) * 1e3 < P_s                      # refused inside the margin, below P_s itself
    assert re.search(r"F = \(-?[\d.]+, -?[\d.]+\) N", msg)
    # today (the check only warned): the run drives that chamber to the supply
    warn = scenario.load("disturbance", [*ONE_PERIOD, *ISSUE, "load.check=warn"])
    try:
        r = sim.simulate(lib, warn, "backstepping_full", progress=False)
    except DivergenceError as e:
        r = e.log
    assert r.warnings and m.group(1) in r.warnings[0]
    chamber = feasibility.CHAMBERS.index(m.group(1))
    assert r.state("P")[:, chamber].max() > 0.97 * P_s


def test_the_hand_push_that_saturates_the_full_model_is_warned_and_its_plateau_sits_at_the_supply(lib):
    """scenarios/hand.toml warns (the replay runs every controller): the warning is right, N1 holds near P_s."""
    sc = scenario.load("hand")
    assert sc.load.check == "warn"
    with pytest.raises(InfeasibleLoadError, match=r"backstepping_full controller cannot hold .* chamber P_n1"):
        sim.prepare(lib, scenario.load("hand", ["load.check=refuse"]), sc.p_ctl(), ["backstepping_full"])
    r = sim.simulate(lib, sc, "backstepping_full", progress=False)
    assert len(r.warnings) == 1 and "P_n1" in r.warnings[0]
    P_s = _supply(lib, sc)
    pl = r.inputs.plateaus[1]
    w = (r.t >= pl.t_start) & (r.t <= pl.t_end)
    assert r.state("P")[w, feasibility.CHAMBERS.index("P_n1")].mean() > 0.97 * P_s
    entry = run_mod.summarize(lib, {"hand": {"backstepping_full": r}})["scenarios"]["hand"]["backstepping_full"]
    assert entry["warnings"] == r.warnings


def test_a_request_well_inside_is_accepted(lib):
    sc = scenario.load("disturbance")
    inp = sim.prepare(lib, sc, sc.p_ctl())
    assert inp.load_warnings == {c: [] for c in CONTROLLERS}
    q_d = np.asarray(lib.ikm(pos=np.array([0.35, -0.005])), float)
    sched = L.SCHED.pack({"K_clx": 1500.0, "K_cly": 1500.0, "B_cl1": 250.0, "B_cl2": 500.0, "K_clxy": 0.0})
    for c in ("backstepping", "impedance"):
        preds, warnings = feasibility.check_load(lib, q_d, sched, [6000.0, 3000.0], feasibility.directions(50.0),
                                                 controller=c)
        assert warnings == [] and all(pr.ok for pr in preds)


@pytest.mark.parametrize("controller", ["backstepping", "impedance"])
def test_a_loaded_pose_beyond_the_stroke_is_refused_and_warn_drives_it_onto_the_stop(lib, controller):
    sets = [*ONE_PERIOD, "schedule.K_cl=1000"]
    sc = scenario.load("disturbance", sets)
    with pytest.raises(InfeasibleLoadError) as exc:
        sim.prepare(lib, sc, sc.p_ctl(), [controller])
    msg = str(exc.value)
    _one_line(msg)
    m = re.search(r"the loaded pose leaves the stroke: y1 = (-?[\d.]+) m beyond (-?[\d.]+) m \(l1/2\)", msg)
    assert m, msg
    half = 0.5 * sc.p_ctl()[_params.INDEX["l1"]]
    assert abs(float(m.group(1))) > half and float(m.group(2)) == pytest.approx(-half)
    r = sim.simulate(lib, scenario.load("disturbance", [*sets, "load.check=warn"]), controller, progress=False)
    assert r.warnings and "leaves the stroke" in r.warnings[0]
    assert r.state("y1").min() <= -half + 1e-4                 # the piston does reach its end stop


def test_scenario_force_max_checks_every_direction(lib):
    sc = scenario.load("disturbance", [*ONE_PERIOD, "load.force_max=50", "load.check=warn"])
    w = sim.prepare(lib, sc, sc.p_ctl(), ["backstepping_full"]).load_warnings["backstepping_full"]
    assert w and all("backstepping_full controller cannot hold" in line for line in w)
    assert sim.prepare(lib, sc, sc.p_ctl(), ["backstepping"]).load_warnings["backstepping"] == []


def test_bad_load_settings_are_refused_by_name():
    with pytest.raises(scenario.ScenarioError, match="load.check"):
        scenario.load("disturbance", ["load.check=maybe"])
    with pytest.raises(scenario.ScenarioError, match="load.margin"):
        scenario.load("disturbance", ["load.margin=0.6"])
    with pytest.raises(scenario.ScenarioError, match="load.force_max"):
        scenario.load("disturbance", ["load.force_max=-1"])


def _loop(lib, sets):
    cfg = override(LoopConfig(), list(sets))
    return ControlLoop(lib, cfg, SimRig(cfg, lib, RigConfig(), ForceSchedule.parse("none")), VirtualClock())


def test_the_loops_start_and_retune_are_refused_under_its_load_setting(lib):
    with pytest.raises(InfeasibleLoadError, match=r"start request under load_force_max = 50 N: the "
                                                  r"backstepping_full controller cannot hold .* chamber P_n1"):
        _loop(lib, ["controller=backstepping_full", "load_force_max=50"])
    loop = _loop(lib, ["load_force_max=50"])                       # backstepping at 7.2's reference: feasible
    rep = loop._handle({"cmd": "set", "K_clx": 1000, "K_cly": 1000}, 0.0, 0)
    assert rep["ok"] is False
    _one_line(rep["error"])
    assert re.search(r"set under load_force_max = 50 N: .*(leaves the stroke|chamber P_)", rep["error"])
    assert L.SCHED.take(loop.sched, "K_clx") == LoopConfig().K_clx     # nothing changed
    rep = loop._handle({"cmd": "set", "K_clx": 2000, "K_cly": 2000}, 0.0, 0)
    assert rep["ok"] is True, rep
    rep = loop._handle({"cmd": "ref", "K_pneud1": 8000}, 0.0, 0)                 # N1 far above the supply
    assert rep["ok"] is False and re.search(r"ref under load_force_max = 50 N: .* chamber P_n1 = [\d.]+ kPa above "
                                            r"the bound", rep["error"]), rep
    assert loop._handle({"cmd": "ref", "K_pneud1": 5000}, 0.0, 0)["ok"] is True
    free = _loop(lib, [])                                          # load_force_max = 0: not checked
    assert free._handle({"cmd": "set", "K_clx": 1000, "K_cly": 1000}, 0.0, 0)["ok"] is True


def test_tune_load_names_the_infeasible_pushes_and_refuses_bad_input(capsys):
    from birthsim import tune
    assert tune.main(["--K", "1500", "--controller", "backstepping_full", "--load", "50"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"static load \(24 force\(s\), .*\): INFEASIBLE for \d+", out)
    assert re.search(r"F = \(-?[\d.]+, -?[\d.]+\) N, loaded pose y = .*: chamber P_n1 = [\d.]+ kPa above the bound",
                     out)
    assert tune.main(["--K", "1500", "--controller", "backstepping", "--load=-50,0"]) == 0
    assert "static load (1 force(s)" in capsys.readouterr().out
    assert tune.main(["--K", "1500", "--load", "900"]) == 2
    err = capsys.readouterr().err
    _one_line(err.strip())
    assert "--load '900': 900 N is outside [0, 500] N" in err


def test_the_c_engines_supervisor_checks_a_retune_before_any_tick(lib):
    """The C engine's supervisor has no tick yet (its tick view is NaN): the start request is the base."""
    from types import SimpleNamespace

    from birthsim import valve_maps
    from birthsim.rt.control_loop import load_refusal
    from birthsim.rt.engine_c import _TickView
    cfg = override(LoopConfig(), ["load_force_max=50"])
    sup = SimpleNamespace(cfg=cfg, lib=lib, p=_params.defaults(), ctl_map=valve_maps.default(), ctick=_TickView())
    why = load_refusal(sup, "set", {"K_clx": 1000.0, "K_cly": 1000.0})
    assert why and why.startswith("set under load_force_max = 50 N: the backstepping controller cannot hold")
    assert load_refusal(sup, "set", {"K_clx": 2000.0}) is None
    assert load_refusal(sup, "set", {"B_cl2": 1.0}) is None          # eq. (64): the tick's own refusal


def test_a_negative_absolute_pressure_is_named_as_such(lib):
    """The end-stop scenario's -90 N x push at 1500 N/m (scenarios/end_stop.toml, its warning at t = 9.5 s):
    the backstepping's loaded pose needs P_p1 < 0 absolute; the message says the force cannot be held at that
    stiffness at all, in one line, and keeps the ordinary wording for a pressure between 0 and the bound."""
    sc = scenario.load("end_stop", ["load.check=warn"])
    r = sim.simulate(lib, sc, "backstepping", progress=False)
    neg = [w for w in r.warnings if "negative absolute pressure" in w]
    assert neg, r.warnings
    for w in neg:
        _one_line(w)
        m = re.search(r"needs a negative absolute pressure in (P_\w+) \((-[\d.]+) kPa\): the force cannot be held "
                      r"at this stiffness at all", w)
        assert m and float(m.group(2)) < 0, w
        assert f"chamber {m.group(1)} = -" not in w
    # a positive pressure below P_atm keeps "below the bound"
    assert any(re.search(r"chamber P_\w+ = [\d.]+ kPa below the bound", w) for w in r.warnings), r.warnings
