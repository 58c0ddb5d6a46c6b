"""Issue 12 item 7: one behaviour wherever a setting, a log or a target is used.

- a single number for a ``schedule.*`` list fills every period, in ``run --set`` as in a sweep's grid,
  and a list of the wrong length is refused naming the expected length;
"""
import numpy as np
import pytest

from birthsim import run, scenario, sim
from birthsim.batch import spec as spec_mod
from birthsim.errors import ScenarioError

SHORT = ["duration=1.5", "settle=0.1", "force.y_on=0.2", "force.x_on=0.6", "force.y_off=1.0",
         "force.x_off=1.4", "force.ramp=0.05", "force.measure=0.2"]


# --------------------------------------------------------------------------- schedule scalars
def test_a_scalar_schedule_override_equals_the_explicit_list(lib):
    n = len(scenario.load("disturbance").schedule.K_cl)           # six periods (paper s7.2)
    a = scenario.load("disturbance", ["schedule.K_cl=2500", "schedule.B_cl2=800.0"])
    b = scenario.load("disturbance", [f"schedule.K_cl={[2500.0] * n}", f"schedule.B_cl2={[800.0] * n}"])
    assert a.schedule == b.schedule and a.schedule.K_cl == (2500.0,) * n
    pa, pb = sim.prepare(lib, a, a.p_ctl()), sim.prepare(lib, b, b.p_ctl())
    np.testing.assert_array_equal(pa.sched, pb.sched)


def test_a_scalar_fills_the_length_the_other_lists_give():
    sc = scenario.load("disturbance", ["schedule.K_cl=[1500, 3000]", "schedule.B_cl1=300", "schedule.B_cl2=600",
                                       "schedule.K_clxy=0"])
    assert sc.schedule.B_cl1 == (300.0, 300.0) and sc.schedule.K_clxy == (0.0, 0.0)


def test_a_sweep_level_and_a_run_override_give_one_scenario():
    base = scenario.load("disturbance")
    axis = spec_mod.Axis("K_cl", False, ("schedule.K_cl",), (2500.0,))
    assert scenario.load("disturbance", spec_mod.axis_overrides(axis, 2500.0, base)).schedule == \
        scenario.load("disturbance", ["schedule.K_cl=2500"]).schedule


def test_a_wrong_list_length_names_the_expected_length():
    with pytest.raises(ScenarioError) as exc:
        scenario.load("disturbance", ["schedule.K_cl=[1500, 2250, 3000]"])
    assert str(exc.value) == ("--set: schedule.K_cl has 3 entries; expected 6, one per period as schedule.B_cl1 "
                              "and schedule.B_cl2 (a single number fills every period)")


def test_run_accepts_a_scalar_schedule_override(tmp_path, capsys):
    assert run.main(["--generated", "--scenario", "disturbance", "--controller", "backstepping", "--quiet",
                     "--no-figures", "--out", str(tmp_path), "--set", "schedule.K_cl=2500",
                     *sum((["--set", s] for s in SHORT), [])]) == 0
    assert run.main(["--generated", "--scenario", "disturbance", "--quiet", "--no-figures", "--out", str(tmp_path),
                     "--set", "schedule.B_cl1=[1, 2]"]) == 2
    assert capsys.readouterr().err.strip().endswith("expected 6, one per period as schedule.K_cl and "
                                                    "schedule.B_cl2 (a single number fills every period)")
