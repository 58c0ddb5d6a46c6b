"""Anti-windup of the force integrators (models/antiwindup.py), end stops in the metrics and the outputs.

(a) the rule, on the generated ``anti_windup`` stage: a force integrator is held only while it drives a
    clipped valve further past its limit, or pushes a piston on its end stop further in; the observer's
    rates always pass; ``ctl_antiwindup = 0`` turns it off;
(b) compiled against symbolic (CasADi) for every controller at the periods of a run where it held;
(c) along the push onto an end stop (scenarios/end_stop.toml): a saturating valve holds xi constant while
    the observer's states still move; the contact plateau is marked (E) and left out of the sweep's
    summary; the plateaus after it read the requested stiffness within 1 %;
(d) the fast figure eight (scenarios/figure8_fast.toml): the time at the stop is reported beside "ok";
(e) valve saturation in a plateau's window (the impedance controller under the 80 Hz tracker with the
    alpha-beta estimator, a level of sweeps/sensing_causes.toml): marked (S) and left out of the sweep's
    summary; the paper's disturbance run with the full-model controller marks nothing; the setting's bound.
"""
import dataclasses
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

import birthsim
from birthsim import metrics, paper_report, run as run_mod, scenario, sim, valve_maps
from birthsim.batch import worker
from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models import params

from conftest import assert_close

_P = params.defaults()
HALF = {1: _P[params.INDEX["l1"]] / 2, 2: _P[params.INDEX["l2"]] / 2}
MARGIN = _P[params.INDEX["ctl_aw_stop_margin"]]
XI_OF = {1: "xi2", 2: "xi1"}                 # cylinder -> its force integrator (layout xi)
COL_OF = {"xi1": 0, "xi2": 1}                # column of dq_dxi


@pytest.fixture(scope="module")
def lib():
    return birthsim.load()


@pytest.fixture(scope="module")
def sym():
    return birthsim.load(generated=False)


@pytest.fixture(scope="module")
def push(lib):
    """The push onto an end stop, backstepping_full: its result."""
    return sim.simulate(lib, scenario.load("end_stop"), "backstepping_full", progress=False)


def _stage(lib, *, rate, y=(0.0, 0.0), q_req=None, q_sat=None, dq=None, p=None):
    meas = np.array([y[0], y[1], 0.0, 0.0, 3e5, 3e5, 3e5, 3e5])
    q_req = np.full(4, 1e-3) if q_req is None else np.asarray(q_req, float)
    q_sat = q_req.copy() if q_sat is None else np.asarray(q_sat, float)
    dq = np.zeros((4, 2)) if dq is None else dq
    return lib.anti_windup(xi_rate=np.asarray(rate, float), dq_dxi=dq, q_req=q_req, q_sat=q_sat, meas=meas,
                           p=_P if p is None else p)


def test_nothing_held_inside_the_limits(lib):
    rate = np.array([3.0, -2.0, 7.0, -5.0])
    out = _stage(lib, rate=rate, dq=np.ones((4, 2)) * 1e-5)
    assert np.array_equal(out.xi_dot, rate) and np.array_equal(out.aw, [0.0, 0.0])


@pytest.mark.parametrize("cyl", [1, 2])
def test_saturated_valve_holds_its_integrator_only_when_integrating_winds_further(lib, cyl):
    name = XI_OF[cyl]
    j = L.QREQ["qreq_p1" if cyl == 1 else "qreq_p2"]
    q_req, q_sat = np.full(4, 1e-3), np.full(4, 1e-3)
    q_req[j], q_sat[j] = 5e-3, 2e-3                    # requested beyond what the valve delivers
    dq = np.zeros((4, 2))
    dq[j, COL_OF[name]] = -2e-5                        # a larger xi lowers that request (the sign of eq. 31)
    rate = np.array([4.0, 4.0, 9.0, -9.0])
    # xi decreasing raises the clipped request further: held, flag 1 (valve saturation)
    rate[L.XI[name]] = -4.0
    out = _stage(lib, rate=rate, q_req=q_req, q_sat=q_sat, dq=dq)
    want = rate.copy()
    want[L.XI[name]] = 0.0
    assert np.array_equal(out.xi_dot, want)             # the other cylinder's integrator and the observer pass
    assert out.aw[cyl - 1] == 1.0 and out.aw[2 - cyl] == 0.0
    # xi increasing brings the request back towards what the valve delivers: integrates
    rate[L.XI[name]] = 4.0
    out = _stage(lib, rate=rate, q_req=q_req, q_sat=q_sat, dq=dq)
    assert np.array_equal(out.xi_dot, rate) and np.array_equal(out.aw, [0.0, 0.0])
    # off: the paper's integrators
    rate[L.XI[name]] = -4.0
    off = params.pack({"ctl_antiwindup": 0.0})
    out = _stage(lib, rate=rate, q_req=q_req, q_sat=q_sat, dq=dq, p=off)
    assert np.array_equal(out.xi_dot, rate) and np.array_equal(out.aw, [0.0, 0.0])


@pytest.mark.parametrize("cyl", [1, 2])
@pytest.mark.parametrize("side", [1, -1])
def test_end_stop_holds_the_integrator_that_pushes_further_in(lib, cyl, side):
    name = XI_OF[cyl]
    y = [0.0, 0.0]
    y[cyl - 1] = side * (HALF[cyl] - MARGIN / 2)       # within the margin of the stop
    into = -side * 3.0                                 # dxi/dt < 0 raises the force (the -K_iF xi of eqs. 31, 47)
    rate = np.array([1.0, 1.0, 2.0, 2.0])
    rate[L.XI[name]] = into
    out = _stage(lib, rate=rate, y=y)
    assert out.xi_dot[L.XI[name]] == 0.0 and out.aw[cyl - 1] == 2.0
    assert np.array_equal(out.xi_dot[L.XI["obs"]], rate[L.XI["obs"]])
    rate[L.XI[name]] = -into                           # pulls away from the stop: integrates
    out = _stage(lib, rate=rate, y=y)
    assert out.xi_dot[L.XI[name]] == -into and out.aw[cyl - 1] == 0.0
    y[cyl - 1] = side * (HALF[cyl] - 2 * MARGIN)       # outside the margin: integrates either way
    rate[L.XI[name]] = into
    out = _stage(lib, rate=rate, y=y)
    assert out.xi_dot[L.XI[name]] == into and out.aw[cyl - 1] == 0.0


def test_a_saturating_valve_holds_xi_while_the_observer_moves(push):
    """Along the push onto the stop: at every period the stage held an integrator, that integrator is constant
    over the period and the observer's states are not; the stage held for saturation at least once."""
    xi, aw = push.cols("xi"), push.cols("aw")
    held = {cyl: np.nonzero(aw[:-1, cyl - 1] != 0)[0] for cyl in (1, 2)}
    assert held[1].size > 100, "the push onto y1's stop should saturate a valve of cylinder 1"
    assert np.any(aw[:, 0] == 1.0) or np.any(aw[:, 0] == 3.0)
    for cyl, k in held.items():
        i = L.XI[XI_OF[cyl]]
        assert np.array_equal(xi[k + 1, i], xi[k, i])
    k = held[1]
    moved = np.any(xi[k + 1][:, L.XI["obs"]] != xi[k][:, L.XI["obs"]], axis=1)
    assert moved.mean() > 0.99, moved.mean()
    # and where nothing was held, the force integrators move
    free = np.nonzero((aw[:-1] == 0).all(axis=1))[0]
    assert np.any(xi[free + 1, L.XI["xi2"]] != xi[free, L.XI["xi2"]])


@pytest.mark.parametrize("name", controller_table.NAMES)
def test_compiled_equals_symbolic_where_the_stage_holds(lib, sym, push, name):
    """Each controller, compiled and through CasADi, at periods of the push where the stage held an integrator
    (the logged inputs): the same flags, the same held rates."""
    aw = push.cols("aw")
    ks = np.nonzero(aw.any(axis=1))[0][::40][:12]
    assert ks.size >= 6
    vmap = valve_maps.default().vector
    for k in ks:
        args = dict(meas=push.cols("meas")[k], ref=push.inputs.ref[k], sched=push.inputs.sched[k],
                    xi=push.cols("xi")[k], valve_map=vmap, p=push.scenario.p_ctl())
        a, b = getattr(lib, name)(**args), getattr(sym, name)(**args)
        assert np.array_equal(a.aw, b.aw), (name, k, a.aw, b.aw)
        assert np.array_equal(np.asarray(a.xi_dot) == 0, np.asarray(b.xi_dot) == 0)
        assert_close(a.xi_dot, b.xi_dot, rtol=1e-9, scale=1.0, what=f"{name} xi_dot at period {k}")


def test_push_onto_the_stop_is_marked_and_the_next_plateau_reads_the_request(push):
    st = metrics.stiffness(push)
    contact = [e for e in st if e["end_stop"]]
    assert contact and all(e["stop_s"] > 0 for e in contact)
    assert any(e["direction"] == "x" and e["index"] == 2 for e in contact)   # the x push of the first period
    after = [e for e in st if not e["end_stop"] and e["index"] > contact[0]["index"]]
    assert after
    for e in after:
        for ax in e["direction"]:
            assert abs(e[f"err_{ax}_pct"]) < 1.0, (e["index"], ax, e[f"err_{ax}_pct"])
    # Table 4 marks it, and a sweep's summary leaves it out
    text = paper_report.table4({"backstepping_full": {"stiffness": st}}, with_paper=False)
    marked = [line for line in text.splitlines() if "  (E)" in line]
    assert len(marked) == len(contact) and "(E) end stop" in text
    _, summary, _ = worker.flatten(st, {})
    assert summary["n_end_stop_plateaus"] == len(contact)
    valid = [abs(e[f"err_{ax}_pct"]) for e in st if not e["end_stop"] and len(e["direction"]) == 1
             for ax in e["direction"]]
    assert summary["max_abs_err_single_axis"] == pytest.approx(max(valid))
    lim = metrics.limits(push)
    assert lim["t_y1_top_s"] > 0 and lim["t_sat_p1_s"] > 0 and lim["t_aw1_s"] > 0


def test_fast_figure_eight_reports_its_time_at_the_stop(tmp_path, capsys):
    """The new user's case of issue 23: the run finishes (rc 0, status ok) and is reported at its end stop."""
    rc = run_mod.main(["--generated", "--scenario", "figure8_fast", "--controller", "impedance", "--no-figures",
                       "--out", str(tmp_path)])
    printed = capsys.readouterr().out
    assert rc == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    e = s["scenarios"]["figure8_fast"]["impedance"]
    share = e["limits"]["stop_share"]
    cap = scenario.load("figure8_fast").limits.stop_share_max
    assert e["status"] == "ok" and share > cap and e["stop_report"]
    assert sum(e["limits"][f"t_{k}_s"] for k in metrics.END_STOPS) >= share * e["sim_time_s"] - 1e-9
    assert s["impedance"]["stop_report"].startswith("figure8_fast: ")
    tables = (tmp_path / "tables.txt").read_text()
    assert "ok, AT END STOP" in printed and "ok, AT END STOP" in tables       # the same words in both
    assert "s in total)" in e["stop_report"] and "longest" not in e["stop_report"]   # the total, not one contact
    assert s["units"]["limits"]["t_y2_top_s"] == "s"
    # a share cap above it: reported no longer
    rc = run_mod.main(["--generated", "--scenario", "figure8_fast", "--controller", "impedance", "--no-figures",
                       "--quiet", "--out", str(tmp_path / "cap"),
                       "--set", f"limits.stop_share_max={min(1, share + 0.01)}"])
    assert rc == 0
    e = json.loads((tmp_path / "cap" / "summary.json").read_text())["scenarios"]["figure8_fast"]["impedance"]
    assert e["stop_report"] is None and e["limits"]["stop_share"] == share


# --------------------------------------------------------------------------- (e) valve saturation in a plateau

SWEEP = Path(__file__).resolve().parents[1] / "sweeps" / "sensing_causes.toml"


def _level_sets(label: str) -> list[str]:
    """The ``--set`` strings of one level of sweeps/sensing_causes.toml, read from the file."""
    grid = tomllib.loads(SWEEP.read_text())["grid"]["cause"]
    values = grid["values"][grid["labels"].index(label)]
    fmt = lambda v: f'"{v}"' if isinstance(v, str) else str(v).lower() if isinstance(v, bool) else repr(v)  # noqa: E731
    return [f"{k}={fmt(v)}" for k, v in zip(grid["set"], values, strict=True)] + ["scenario.seed=1"]


def _table_rows(st: list[dict], flag: str) -> int:
    """How many Table 4 lines the entries with ``flag`` give (one per loaded axis)."""
    return sum(len(e["direction"]) for e in st if e[flag])


@pytest.fixture(scope="module")
def oscillating(lib):
    """The impedance controller, 80 Hz tracker with 5 ms latency, alpha-beta estimator (the sweep's level)."""
    sets = _level_sets("tracker rate+latency alone")
    return sets, sim.simulate(lib, scenario.load("disturbance", sets), "impedance", progress=False)


def test_a_plateau_with_a_saturating_valve_is_marked_and_left_out(oscillating):
    sets, res = oscillating
    st = metrics.stiffness(res)
    dt, share = res.scenario.dt_control, res.scenario.limits.sat_share_max
    sat = [e for e in st if e["saturated"]]
    assert sat, [round(e["sat_s"], 3) for e in st]
    for e in st:                                  # the mark is the setting's test on sat_s (to a period)
        cap = share * (e["t_end"] - e["t_start"])
        assert (e["sat_s"] > cap - dt) if e["saturated"] else (e["sat_s"] <= cap + dt), (e["index"], e["sat_s"])
        assert not e["end_stop"]                  # nothing else marks these plateaus
    lim = metrics.limits(res)
    assert sum(e["sat_s"] for e in st) <= lim["t_sat_any_s"] + 1e-9    # the run's test, on its windows
    # Table 4 marks each of their rows and explains the mark
    text = paper_report.table4({"impedance": {"stiffness": st}}, with_paper=False)
    assert sum("  (S)" in line for line in text.splitlines()) == _table_rows(st, "saturated")
    assert "(S) valve saturation" in text
    # the sweep's summary counts them and leaves them out
    _, summary, _ = worker.flatten(st, {})
    assert summary["n_saturated_plateaus"] == len(sat) and summary["n_end_stop_plateaus"] == 0
    valid = [abs(e[f"err_{ax}_pct"]) for e in st if not e["saturated"] and len(e["direction"]) == 1
             for ax in e["direction"]]
    assert summary["max_abs_err_single_axis"] == pytest.approx(max(valid))
    # a cap of the whole window marks nothing
    whole = dataclasses.replace(res, scenario=scenario.load("disturbance", sets + ["limits.sat_share_max=1.0"]))
    st1 = metrics.stiffness(whole)
    assert not any(e["saturated"] for e in st1) and [e["sat_s"] for e in st1] == [e["sat_s"] for e in st]
    assert worker.flatten(st1, {})[1]["n_saturated_plateaus"] == 0


def test_the_paper_disturbance_run_marks_no_plateau(lib):
    """The full-model controller with the exact state (scenario 7.2 as published): no plateau saturated or on a stop."""
    res = sim.simulate(lib, scenario.load("disturbance"), "backstepping_full", progress=False)
    st = metrics.stiffness(res)
    assert len(st) == len(res.inputs.plateaus) > 0
    assert not any(e["saturated"] or e["end_stop"] for e in st), [(e["index"], e["sat_s"]) for e in st]
    text = paper_report.table4({"backstepping_full": {"stiffness": st}}, with_paper=False)
    assert "(S)" not in text and "(E)" not in text
    assert worker.flatten(st, {})[1]["n_saturated_plateaus"] == 0


@pytest.mark.parametrize("value", ["-0.1", "1.5"])
def test_saturation_share_out_of_bounds_is_refused_in_one_line(tmp_path, capsys, value):
    rc = run_mod.main(["--generated", "--scenario", "disturbance", "--quiet", "--no-figures", "--out", str(tmp_path),
                       "--set", f"limits.sat_share_max={value}"])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert "limits.sat_share_max" in lines[0] and value in lines[0] and "[0, 1]" in lines[0], lines[0]
    assert not (tmp_path / "summary.json").exists()

def test_the_rendered_impedance_marks_the_windows_at_the_stop(lib, push):
    """transients.impedance: a plateau whose impedance window has a piston within limits.stop_margin of a
    stroke end (metrics.at_end_stops) carries end_stop, is marked (E) in the rendered-impedance table and is
    left out of max_plateau_imp_dev_mm (counted in n_plateau_imp_end_stop)."""
    from birthsim import transients
    tr = transients.of(lib, push)
    contact = np.zeros(push.n, bool)
    for v in metrics.at_end_stops(push).values():
        contact |= v
    by_index = {pl.index: pl for pl in push.inputs.plateaus}
    marked = []
    for e in tr["plateaus"]:
        w = transients.window(push.t, max(e["t_step"] - push.scenario.force.rest, 0.0), by_index[e["index"]].t_end)
        assert e["end_stop"] == bool(contact[w].any()), e["index"]
        assert (e["stop_s"] > 0) == e["end_stop"]
        if e["end_stop"]:
            marked.append(e)
    valid = [e for e in tr["plateaus"] if e["imp_dev_mm"] is not None and not e["startup"] and not e["end_stop"]]
    assert marked and valid
    text = transients.table({"backstepping_full": {"transients": tr}}, "end_stop")
    imp = text.split("Rendered impedance")[1]
    assert transients.MASS_NOTE in imp.splitlines()                   # the legend of a negative fitted M_app
    assert sum(line.endswith("(E)") for line in imp.splitlines()) == sum(e["imp_dev_mm"] is not None
                                                                          for e in marked)
    cols = transients.flatten(tr)
    assert cols["max_plateau_imp_dev_mm"] == max(e["imp_dev_mm"] for e in valid)
    assert cols["n_plateau_imp_end_stop"] == sum(not e["startup"] and e["imp_dev_mm"] is not None for e in marked)
    # the contact windows read worse than every valid one: left in, they would set the maximum
    assert max(e["imp_dev_mm"] for e in marked if e["imp_dev_mm"] is not None) > cols["max_plateau_imp_dev_mm"]


def test_a_run_that_does_not_track_is_reported_and_the_papers_tracking_is_not(tmp_path, capsys):
    """metrics.track_report: the fast figure eight under the paper's backstepping finishes (rc 0, status ok)
    with an rms error above limits.track_rms_max: reported beside ok in the printed line, summary.json and
    the sweep row; the paper's tracking scenario (section 7.1) is not reported for any controller."""
    rc = run_mod.main(["--generated", "--scenario", "figure8_fast", "--controller", "backstepping", "--no-figures",
                       "--out", str(tmp_path / "f8")])
    printed = capsys.readouterr().out
    assert rc == 0
    s = json.loads((tmp_path / "f8" / "summary.json").read_text())
    e = s["scenarios"]["figure8_fast"]["backstepping"]
    cap = scenario.load("figure8_fast").limits.track_rms_max
    assert e["status"] == "ok" and max(e["tracking"]["rms_x_mm"], e["tracking"]["rms_y_mm"]) > 1e3 * cap
    assert e["track_report"] and "limits.track_rms_max" in e["track_report"]
    assert s["backstepping"]["track_report"] == f"figure8_fast: {e['track_report']}"
    assert f"ok, NOT TRACKING: {e['track_report']}" in printed
    assert s["units"]["track_report"] == "-"
    res = sim.simulate(birthsim.load(), scenario.load("figure8_fast"), "backstepping", progress=False)
    row = {}
    worker._summarise(row, birthsim.load(), res.scenario, res)
    assert row["track_report"] == e["track_report"] and "track_report" not in row["limits"]
    # the paper's tracking: within the bound for every controller, no report
    rc = run_mod.main(["--generated", "--scenario", "tracking", "--no-figures", "--quiet",
                       "--out", str(tmp_path / "tr")])
    assert rc == 0
    s = json.loads((tmp_path / "tr" / "summary.json").read_text())
    cap = scenario.load("tracking").limits.track_rms_max
    for ctl, e in s["scenarios"]["tracking"].items():
        assert e["status"] == "ok" and e["track_report"] is None, ctl
        assert max(e["tracking"]["rms_x_mm"], e["tracking"]["rms_y_mm"]) <= 1e3 * cap, ctl
    # a bound above the figure eight's error: reported no longer
    rc = run_mod.main(["--generated", "--scenario", "figure8_fast", "--controller", "backstepping", "--no-figures",
                       "--quiet", "--out", str(tmp_path / "cap"), "--set", "limits.track_rms_max=0.5"])
    assert rc == 0
    e = json.loads((tmp_path / "cap" / "summary.json").read_text())["scenarios"]["figure8_fast"]["backstepping"]
    assert e["track_report"] is None
