"""Issue 12 item 7: one behaviour wherever a setting, a log or a target is used.

- a single number for a ``schedule.*`` list fills every period, in ``run --set`` as in a sweep's grid,
  and a list of the wrong length is refused naming the expected length;
- the paper's job writes less than 10 MB of logs, each log with its signals' units and sampling in its meta;
- every ``summary.json`` key has a unit, written in the file and documented (``docs/outputs.md``);
- a second ``make codegen`` rebuilds nothing, and ``make run`` would not regenerate;
- ``docs/NOTES.md`` cites the paper by its reference.

(``rt.analysis`` on in-process rig logs: ``tests/test_rt_analysis.py``.)
"""
import numpy as np
import pytest

from birthsim import run, scenario, sim
from birthsim_models import controller_table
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


# --------------------------------------------------------------------------- logs: size and units
LOG_BOUND = 10e6      # bytes: the paper's job (make run) must write less than this of logs (issue 12 item 7)


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    """The paper's job as ``make run`` runs it (defaults), without figures: its folder."""
    out = tmp_path_factory.mktemp("paper")
    assert run.main(["--generated", "--quiet", "--no-figures", "--out", str(out)]) == 0
    return out


def test_the_paper_run_writes_less_than_10_MB_of_logs(paper_run):
    logs = sorted(paper_run.glob("*.npz"))
    size = sum(f.stat().st_size for f in logs)
    print(f"paper run: {len(logs)} logs, {size / 1e6:.2f} MB")
    assert len(logs) == 6 and size < LOG_BOUND


def test_the_npz_meta_gives_every_signals_unit_and_the_sampling(paper_run):
    from birthsim import logio
    sig, meta = logio.load(paper_run / "disturbance_backstepping.npz")
    assert set(meta["units"]) == set(sig)
    assert (meta["units"]["t"], meta["units"]["P_p1"], meta["units"]["B_cl1"], meta["units"]["F_ex"],
            meta["units"]["qsat_p1"]) == ("s", "Pa", "N*s/m", "N", "kg/s")
    assert meta["log_every"] == logio.LOG_EVERY and meta["n_periods"] == 60000
    assert sig["t"].size == 60000 // logio.LOG_EVERY and sig["t"].dtype == np.float64
    assert sig["P_p1"].dtype == np.float32
    np.testing.assert_allclose(np.diff(sig["t"]), meta["dt_log"], rtol=1e-9)


def test_a_full_rate_log_on_request_and_the_mat_meta(tmp_path):
    from scipy.io import loadmat
    from birthsim import logio
    assert run.main(["--generated", "--scenario", "disturbance", "--controller", "impedance", "--quiet",
                     "--no-figures", "--mat", "--log-every", "1", "--log-dtype", "float64", "--out", str(tmp_path),
                     *sum((["--set", s] for s in SHORT), [])]) == 0
    sig, meta = logio.load(tmp_path / "disturbance_impedance.npz")
    assert sig["t"].size == 1500 and sig["y1"].dtype == np.float64 and meta["log_every"] == 1
    import json
    mat = json.loads(str(loadmat(tmp_path / "disturbance_impedance.mat")["meta"][0]))
    assert mat["units"] == meta["units"]


@pytest.mark.parametrize("flag, value, message", [
    ("--log-every", "0", "error: --log-every 0 is not a whole number of control periods in [1, 1000]"),
    ("--log-every", "2.5", "error: --log-every 2.5 is not a whole number of control periods in [1, 1000]"),
    ("--log-dtype", "float16", "error: --log-dtype float16 is not one of: float32, float64"),
])
def test_bad_log_settings_are_refused_in_one_line(tmp_path, capsys, flag, value, message):
    assert run.main(["--generated", "--scenario", "disturbance", "--quiet", "--out", str(tmp_path), flag, value]) == 2
    assert capsys.readouterr().err == message + "\n"


def test_a_run_that_did_not_end_ok_is_logged_at_every_period(lib, tmp_path):
    from birthsim import errors, logio
    sc = scenario.load("disturbance", SHORT + ["force.F_x=-500.0", "params.k_stop=0.0",      # through the stroke end
                                               "load.check=warn"])   # (refused before the run by default)
    with pytest.raises(errors.DivergenceError) as exc:
        sim.simulate(lib, sc, "backstepping", progress=False)
    sig, meta = logio.load(logio.save(tmp_path / "div.npz", lib, exc.value.log))
    assert meta["status"] != "ok" and meta["log_every"] == 1 and sig["t"].size == exc.value.log.n


# --------------------------------------------------------------------------- summary.json units
def test_every_summary_key_has_a_unit_written_and_documented(paper_run):
    import json
    from birthsim import outputs
    from birthsim_codegen.provenance import REPO
    summary = json.loads((paper_run / "summary.json").read_text())
    assert outputs.unknown_keys(summary) == []
    assert summary["units"] == outputs.units()
    assert summary["units"]["stiffness"]["K_meas_x"] == "N/m" and summary["units"]["stiffness"]["err_x_pct"] == "%"
    for ctl in controller_table.NAMES:                        # every key of a controller's entry, nested as it
        entry, u = summary["scenarios"]["disturbance"][ctl], summary["units"]
        assert set(entry) <= set(u) and set(entry["stiffness"][0]) == set(u["stiffness"])
        assert set(summary["scenarios"]["tracking"][ctl]["tracking"]) == set(u["tracking"])
    assert (REPO / "docs" / "outputs.md").read_text() == outputs.markdown()    # python -m birthsim.outputs
    summary["backstepping"]["overshoot"] = 1.0                                 # a key nobody documented
    assert outputs.unknown_keys(summary) == ["backstepping.overshoot"]


# --------------------------------------------------------------------------- make rebuilds nothing
def _make(*args):
    import shutil
    import subprocess
    from birthsim_codegen.provenance import REPO
    if shutil.which("make") is None:
        pytest.skip("no make")
    return subprocess.run(["make", "--no-print-directory", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=600)


def test_a_second_make_codegen_rebuilds_nothing():
    from birthsim_codegen.provenance import REPO
    first = _make("codegen")                        # brings the tree up to date (nothing to do after make test)
    assert first.returncode == 0, first.stderr
    files = sorted((REPO / "generated").iterdir()) + sorted((REPO / "build" / "lib").glob("libbirthsim_*.so"))
    before = {f: f.stat().st_mtime_ns for f in files}
    second = _make("codegen")
    assert second.returncode == 0 and "birthsim_codegen" not in second.stdout, second.stdout
    assert {f: f.stat().st_mtime_ns for f in files} == before          # nothing regenerated, nothing recompiled
    assert _make("-q", "build/codegen.stamp").returncode == 0           # make -q: up to date
    # make run would only run the simulation, not generate nor compile
    dry = _make("-n", "run")
    assert dry.returncode == 0 and "birthsim_codegen" not in dry.stdout, dry.stdout
    # and an edited model would regenerate (-W: as if models/params.py had just changed; nothing is touched)
    assert _make("-q", "-W", "models/params.py", "build/codegen.stamp").returncode == 1


def test_the_notes_cite_the_paper_by_its_reference():
    import re
    from birthsim_codegen.provenance import REPO
    text = (REPO / "docs" / "NOTES.md").read_text()
    assert "doi:10.1016/j.conengprac.2017.12.007" in text and "Control Engineering Practice 73 (2018) 26-39" in text
    assert not re.search(r"`\.\./|/work/|seeds/", text)            # no path outside the repository
