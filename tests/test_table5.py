"""Section 8.2 replayed (birthsim.table5): the hand's pushes, Table 5's statistics, the paper's findings."""
from __future__ import annotations

import numpy as np
import pytest

from birthsim import metrics, scenario, signals, sim, table5

# Table B.6, backstepping, K_clx = 1000 N/m: the five trials' K_clxm (N/m); Table 5 gives
# their mean 851 N/m and sigma 255.7 N/m, so the paper's sigma is the sample deviation (ddof 1).
B6_KX_1000 = (1074.0, 707.8, 811.3, 1138.5, 523.9)


def test_statistics_are_the_papers():
    trials = {"backstepping": {"x": {K: [] for K in table5.STIFFNESSES}, "y": {K: [] for K in table5.STIFFNESSES}}}
    for K in table5.STIFFNESSES:
        for a in "xy":
            trials["backstepping"][a][K] = [{"K_rest": k * K / 1000, "err_rest_pct": 100 * (k - 1000) / 1000}
                                            for k in B6_KX_1000]
    t = table5.summarize(trials, "rest")["backstepping"]["x"]
    assert t["K"][0] == pytest.approx(851.0, abs=0.5) and t["sigma"][0] == pytest.approx(255.7, abs=0.05)
    assert t["err"][0] == pytest.approx(-14.9, abs=0.05)                # Table 5's E_Kclx at 1000 N/m


def test_the_papers_table5_states_its_two_findings():
    paper = {c: {a: {"err": list(d["err"]), "sigma": list(d["sigma"])} for a, d in ax.items()}
             for c, ax in table5.PAPER_TABLE5.items()}
    v = table5.verdict(paper)
    assert v["impedance_more_accurate"] and v["backstepping_more_repeatable"]


def test_hand_push_level_noise_cross_component_and_windows(lib):
    sc = scenario.load("hand", ["schedule.K_clx=2000", "schedule.K_cly=2000"])
    t = np.arange(sc.n_periods) * sc.dt_control
    F, plateaus = signals.force(sc, t)
    f = sc.force
    assert [p.direction for p in plateaus] == ["x", "y"]
    px = plateaus[0]
    hold = (t >= px.t_start) & (t < px.t_end)
    assert F[hold, 0].mean() == pytest.approx(f.F_x, rel=3 * f.noise)           # the level, with the hand's noise
    assert 0.3 * f.noise < (F[hold, 0] / f.F_x).std() < 2 * f.noise
    np.testing.assert_allclose(F[hold, 1], f.cross * F[hold, 0])               # grabbing the sensor
    assert np.all(F[(t >= px.rest_x[0]) & (t < px.rest_x[1])] == 0)            # at rest before the push
    F2, _ = signals.force(scenario.load("hand", ["scenario.seed=2"]), t)
    assert not np.array_equal(F, F2)                                          # the seed reaches the hand


def test_one_trial_measures_the_set_stiffness_within_the_noise(lib):
    sc = scenario.load("hand", table5.trial_sets("backstepping", 1, 2000.0))
    r = sim.simulate(lib, sc, "backstepping", progress=False)
    st = metrics.stiffness(r)
    assert len(st) == 2
    for e in st:
        a = e["direction"]
        assert abs(e[f"err_rest_{a}_pct"]) < 10.0 and abs(e[f"err_{a}_pct"]) < 10.0   # LuGre, rig sensing


def test_trials_are_feasible_and_inside_the_workspace(lib):
    for c in ("backstepping", "impedance"):
        for j in range(len(table5.POSITIONS)):
            for K in table5.STIFFNESSES:
                sc = scenario.load("hand", table5.trial_sets(c, j, K))
                sim.prepare(lib, sc, sc.p_ctl(), [c])                # raises if infeasible
                x, y = table5.POSITIONS[j]
                # the expected displacement stays inside the workspace (margins of the IKM)
                end = np.array([x + sc.force.F_x / K, y + sc.force.F_y / K])
                m = lib.workspace_margins(q=lib.ikm(pos=end, p=sc.p_ctl()), p=sc.p_ctl())
                assert np.all(np.asarray(m) > 0), (c, j, K, end)


def test_bad_hand_settings_are_refused_by_name():
    with pytest.raises(scenario.ScenarioError, match="force.measure = 5 s must fit in force.hold"):
        scenario.load("hand", ["force.measure=5"])
    with pytest.raises(scenario.ScenarioError, match="before force.y_on"):
        scenario.load("hand", ["force.y_on=5"])
