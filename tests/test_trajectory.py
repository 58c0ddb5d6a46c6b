"""Your own trajectories (issue 12, item 3): samples from a file or arrays, smoothed and differentiated,
checked against the workspace and the valves' and cylinders' capacity; the generated format reference."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import savgol_filter

from birthsim import run as run_cli, scenario, scenario_doc, signals, sim, trajectory
from birthsim.errors import InfeasibleScenarioError, ScenarioError
from birthsim.trajectory import FileReference, TrajectoryError
from birthsim_models import params

REPO = Path(__file__).resolve().parents[1]

# Agreement of a file reference made of the built-in tracking reference's samples with the built-in
# (analytic) jet, over the whole run, relative to each derivative's amplitude: position, velocity,
# acceleration, jerk.  Measured at 10 ms samples: 4.5e-8, 6.3e-6, 1.8e-4, 3.2e-3 (the jerk's
# largest error is at the ends, the polynomial fit of the first and last window; inside: 1e-5).
JET_TOL = (1e-6, 1e-4, 1e-3, 1e-2)
K_TOL = 0.5                 # N/m: K_pneud from the samples against the analytic tanh steps (measured 0.07)
DK_TOL = 0.01               # dK_pneud, relative to its largest value (measured 0.12 %)


def _tracking_samples(dt: float, duration: float | None = None):
    sc = scenario.load("tracking")
    ts = np.arange(0.0, (duration or sc.duration) + dt / 2, dt)
    jet = signals.cartesian_jet(sc, ts)
    K, _ = signals.kpneu_reference(sc, ts)
    return sc, ts, jet, K


def _write_scenario(folder: Path, ref_path: str, kpneu: str | None = "tracking", reference: str = "") -> Path:
    """A tracking-like scenario file whose [reference] is a file (path relative to the scenario);
    its [kpneu] the tracking scenario's (``"tracking"``), none (None: the default constant), or ``kpneu``."""
    text = (REPO / "scenarios" / "tracking.toml").read_text()
    head, _, rest = text.partition("[reference]")
    _, _, tail = rest.partition("[kpneu]")
    k_table, _, after = tail.partition("[schedule]")
    k_text = {"tracking": "[kpneu]" + k_table, None: ""}.get(kpneu, kpneu)
    f = folder / "mine.toml"
    f.write_text(head + f'[reference]\ntype = "file"\npath = "{ref_path}"\n{reference}\n' + k_text + "\n[schedule]"
                 + after)
    return f


def _grid(sc):
    return np.arange(sc.n_periods) * sc.dt_control


def test_file_reference_reproduces_the_tracking_reference(tmp_path):
    """The built-in tracking reference's samples (10 ms) in a CSV file next to the scenario give back
    its jet (x_cd, y_cd and three derivatives) and its K_pneud within the stated tolerances."""
    sc0, ts, jet, K = _tracking_samples(0.01)
    (tmp_path / "refs").mkdir()
    np.savetxt(tmp_path / "refs" / "track.csv", np.c_[ts, jet[:, 0, 0], jet[:, 1, 0], K],
               delimiter=",", header="t,x_c,y_c,K_pneud1,K_pneud2", comments="")
    sc = scenario.load(_write_scenario(tmp_path, "refs/track.csv", kpneu=None))   # K_pneud from the file
    t = _grid(sc)
    J, J0 = signals.cartesian_jet(sc, t), signals.cartesian_jet(sc0, t)
    for d, tol in enumerate(JET_TOL):
        err = np.abs(J[:, :, d] - J0[:, :, d]).max() / np.abs(J0[:, 1, d]).max()
        print(f"derivative {d}: max error {err:.3g} of its amplitude (tolerance {tol:g})")
        assert err <= tol, (d, err)
    (Kf, dKf), (K0, dK0) = signals.kpneu_reference(sc, t), signals.kpneu_reference(sc0, t)
    assert np.abs(Kf - K0).max() <= K_TOL
    assert np.abs(dKf - dK0).max() <= DK_TOL * np.abs(dK0).max()


def test_file_reference_runs_like_the_built_in(lib):
    """The closed loop on the samples (as arrays, 1 ms) tracks as on the analytic reference."""
    sc0, ts, jet, K = _tracking_samples(1e-3, 8.0)
    sc0 = scenario.load("tracking", ["duration=8.0"])
    sc = FileReference.from_arrays(ts, jet[:, 0, 0], jet[:, 1, 0], K[:, 0], K[:, 1]).attach(sc0)
    assert sc.reference.type == "file" and "kpneu" not in sc.tables
    from birthsim import metrics
    a = metrics.tracking(lib, sim.simulate(lib, sc, "backstepping", progress=False))
    b = metrics.tracking(lib, sim.simulate(lib, sc0, "backstepping", progress=False))
    for k in a:         # mm: 1 % + 1 um; N/m: the K_pneud references themselves differ by up to K_TOL
        tol = K_TOL if "kpneu" in k else 1e-2 * abs(b[k]) + 1e-3
        assert abs(a[k] - b[k]) <= tol, (k, a[k], b[k])


def test_differentiation_is_exact_for_quintic_motion():
    """A degree-5 polynomial and its derivatives come back exactly, at the ends as inside."""
    dt, T = 1e-3, 3.0
    t = np.arange(0.0, T + dt / 2, dt)
    c = np.array([0.35, 0.02, -0.03, 0.01, -0.002, 0.0003])      # m, m/s, ...: x(t) = sum c_k t^k
    P = np.polynomial.Polynomial(c)
    x = P(t)
    ref = FileReference.from_arrays(t, x, np.full_like(t, -0.005))
    J = ref.jet(t, 5.0)
    for d in range(4):
        exact = P.deriv(d)(t) if d else x
        assert np.abs(J[:, 0, d] - exact).max() <= 1e-7 * max(np.abs(exact).max(), 1e-3), d


# Gains of the smoothing and of its derivative estimates on a sine, as the docstring of
# birthsim.trajectory states them: (frequency / cutoff, [position, velocity, acceleration, jerk], tolerance).
GAINS = ((0.1, (1.0, 1.0, 1.0, 1.0), 1e-3),
         (0.5, (1.0, 1.0, 1.0, 1.0), 0.06),
         (1.0, (1 / math.sqrt(2), 0.82, 0.51, 0.63), 0.01))


@pytest.mark.parametrize("cutoff", [2.0, 5.0, 20.0])
def test_bandwidth_is_the_stated_corner(cutoff):
    """A sine at the cutoff comes out at 1/sqrt(2) (-3 dB); the derivatives at their stated gains; a
    sine at a tenth of the cutoff passes with all four derivatives within 0.1 % (phase included)."""
    dt, T = 1e-3, 6.0
    t = np.arange(0.0, T + dt / 2, dt)
    inside = slice(int(1.5 / dt), int((T - 1.5) / dt))
    for ratio, gains, tol in GAINS:
        w = 2 * math.pi * ratio * cutoff
        x = 0.35 + 1e-3 * np.sin(w * t)
        J = FileReference.from_arrays(t, x, np.full_like(t, -0.005)).jet(t, cutoff)
        for d, gain in enumerate(gains):
            got = J[inside, 0, d] - (0.35 if d == 0 else 0.0)
            amp = np.abs(got).max() / (1e-3 * w**d)
            assert abs(amp - gain) <= tol, (ratio, d, amp, gain)
            if ratio == 0.1:
                exact = 1e-3 * w**d * np.sin(w * t[inside] + d * math.pi / 2)
                assert np.abs(got - exact).max() <= tol * 1e-3 * w**d, (d, np.abs(got - exact).max())


@pytest.mark.parametrize("deriv", [0, 1, 2, 3])
def test_savgol_equals_scipy_where_scipy_is_exact(deriv):
    """On a window where scipy's unscaled fit is still accurate (41 samples), the scaled basis gives
    scipy.signal.savgol_filter(mode="interp") to 1e-9; the DC gain stays 1 for any window."""
    rng = np.random.default_rng(3)
    y = rng.standard_normal(600)
    a = savgol_filter(y, 41, trajectory.SG_ORDER, deriv=deriv, delta=1e-3, mode="interp")
    b = trajectory.savgol(y, 41, deriv, 1e-3)
    assert np.abs(a - b).max() <= 1e-9 * np.abs(a).max()
    for w in (41, 1001, 20001):
        assert abs(trajectory.sg_coeffs(w, 0, 1.0).sum() - 1.0) <= 1e-9


def test_window_is_the_shortest_with_its_corner():
    for cutoff in (0.5, 5.0, 50.0):
        w = trajectory.window_for(cutoff, 1e-3)
        assert trajectory.corner(w, 1e3) <= cutoff < trajectory.corner(w - 2, 1e3)


def _csv(path: Path, head: str, rows) -> Path:
    path.write_text(head + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


def _long(n=400, dt=0.01, x=0.35, y=-0.005):
    return [(i * dt, x, y) for i in range(n)]


BAD = [
    ("t,x_c,yc\n", "unknown column(s) yc"),
    ("t,x_c\n", "missing column(s) y_c"),
    ("t,x_c,y_c,K_pneud1\n", "K_pneud1 and K_pneud2 go together"),
    ("t,x_c,y_c\n0,0.35,-0.005\n0,0.35,-0.005\n", "t must be strictly increasing: sample 1 has t = 0.0 s"),
    ("t,x_c,y_c\n0,0.35,-0.005\n1,nan,-0.005\n", "column x_c, sample 1: nan is not finite"),
    ("t,x_c,y_c\n0,0.35,-0.005\n1,abc,-0.005\n", "data row 3, column x_c: 'abc' is not a number"),
    ("t,x_c,y_c\n0,0.35,-0.005\n1,3.5,-0.005\n", "column x_c, sample 1: 3.5 m is outside [-1, 1] m"),
    ("t,x_c,y_c\n0,0.35\n", "data row 2 has 2 fields; the header has 3"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m for _, m in BAD])
def test_bad_samples_are_refused_naming_the_value(tmp_path, text, message):
    p = tmp_path / "ref.csv"
    p.write_text(text)
    with pytest.raises(TrajectoryError) as exc:
        FileReference.read(p)
    assert message in str(exc.value) and "\n" not in str(exc.value), str(exc.value)


def test_samples_that_do_not_fit_the_run_are_refused(tmp_path, lib):
    short = _csv(tmp_path / "short.csv", "t,x_c,y_c", _long(100))                # 0.99 s of samples
    sparse = _csv(tmp_path / "sparse.csv", "t,x_c,y_c", [(i * 0.2, 0.35, -0.005) for i in range(200)])
    low_k = _csv(tmp_path / "k.csv", "t,x_c,y_c,K_pneud1,K_pneud2",
                 [(i * 0.01, 0.35, -0.005, 6000.0 if i < 150 else 1.0, 3000.0) for i in range(400)])
    cases = [(short, [], "the samples cover t = 0 to 0.99 s; the run needs 0 to 2.999 s"),
             (sparse, [], "at cutoff = 5 Hz they may be at most 1/(4 cutoff) = 0.05 s apart"),
             (low_k, [], "the smoothed K_pneud is"),
             (tmp_path / "none.csv", [], "cannot read it"),
             (_csv(tmp_path / "ok.csv", "t,x_c,y_c", _long()), ["reference.sha256=\"" + "0" * 64 + "\""],
              "the file's SHA-256 is")]
    for path, sets, message in cases:
        sc = scenario.load(_write_scenario(tmp_path, path.name, kpneu=None), ["duration=3.0", "settle=0.5"] + sets)
        with pytest.raises(ScenarioError) as exc:
            sim.prepare(lib, sc, sc.p_ctl())
        assert message in str(exc.value), str(exc.value)


def test_run_cli_refuses_a_bad_file_in_one_line(tmp_path, capsys):
    _csv(tmp_path / "ref.csv", "t,x_c,y_c,speed", [r + (0.0,) for r in _long()])
    f = _write_scenario(tmp_path, "ref.csv")
    assert run_cli.main(["--generated", "--scenario", str(f), "--quiet", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown column(s) speed" in err, err


def test_kpneu_from_the_file_or_the_table(tmp_path, lib):
    """With K_pneud columns and a [kpneu] table both: refused ('auto' and 'file'); 'table' uses the
    table; 'file' without columns is refused; 'auto' without columns uses the table."""
    rows = [(i * 0.01, 0.35, -0.005, 4000.0, 2000.0) for i in range(400)]
    _csv(tmp_path / "k.csv", "t,x_c,y_c,K_pneud1,K_pneud2", rows)
    _csv(tmp_path / "nok.csv", "t,x_c,y_c", _long())
    base = ["duration=3.0", "settle=0.5"]
    table = '[kpneu]\ntype = "constant"\nK1 = 5000.0\nK2 = 2500.0\n'
    t = np.arange(3000) * 1e-3

    def K_of(path, mode, kpneu=table):
        sc = scenario.load(_write_scenario(tmp_path, path, kpneu=kpneu), base + [f'reference.kpneu="{mode}"'])
        return signals.kpneu_reference(sc, t)[0]

    with pytest.raises(ScenarioError, match="a \\[kpneu\\] table gives them too"):
        K_of("k.csv", "auto")
    with pytest.raises(ScenarioError, match="takes K_pneud from the reference file"):
        K_of("k.csv", "file")
    assert np.allclose(K_of("k.csv", "table"), [5000.0, 2500.0])
    assert np.allclose(K_of("nok.csv", "auto"), [5000.0, 2500.0])
    with pytest.raises(ScenarioError, match="has no K_pneud1, K_pneud2 columns"):
        K_of("nok.csv", "file", None)
    assert np.allclose(K_of("k.csv", "file", None), [4000.0, 2000.0])
    sc = FileReference.read(tmp_path / "k.csv").attach(scenario.load("tracking", base))    # its [kpneu] dropped
    assert np.allclose(signals.kpneu_reference(sc, t)[0], [4000.0, 2000.0])


def test_npz_and_arrays_give_the_same_reference(tmp_path):
    sc0, ts, jet, K = _tracking_samples(0.01, 5.0)
    ref = FileReference.from_arrays(ts, jet[:, 0, 0], jet[:, 1, 0], K[:, 0], K[:, 1])
    ref.save(tmp_path / "r.npz")
    sc_file = scenario.load(_write_scenario(tmp_path, "r.npz", kpneu=None), ["duration=5.0"])
    sc_arr = ref.attach(scenario.load("tracking", ["duration=5.0"]))
    t = _grid(sc_file)
    assert np.array_equal(signals.cartesian_jet(sc_file, t), signals.cartesian_jet(sc_arr, t))
    assert np.array_equal(signals.kpneu_reference(sc_file, t)[0], signals.kpneu_reference(sc_arr, t)[0])


# ----------------------------------------------------------------------------- capacity

def test_valve_capacity_is_the_stated_bound(lib):
    """v_max = max_P min(q_fill, |q_exhaust|) r T_s / (P S_p), evaluated here independently at the
    pressure it reports; forces (P_s - P_atm) S_p and S_n."""
    p = params.defaults()
    P0 = params.as_dict(p)
    cap = trajectory.valve_capacity(lib, p)
    P = cap.P_best
    q_fill = lib.valve_flow(U=[10.0] * 4, P=[P] * 4, p=p)[0]
    q_vent = -lib.valve_flow(U=[0.0] * 4, P=[P] * 4, p=p)[0]
    v = min(q_fill, q_vent) * P0["r"] * P0["T_s"] / (P * P0["S_p1"])
    assert abs(cap.v_max[0] - v) <= 1e-12 * v
    for dP in (-2.5e3, 2.5e3):                  # the neighbouring pressures of the grid give less
        qf = lib.valve_flow(U=[10.0] * 4, P=[P + dP] * 4, p=p)[0]
        qv = -lib.valve_flow(U=[0.0] * 4, P=[P + dP] * 4, p=p)[0]
        assert min(qf, qv) * P0["r"] * P0["T_s"] / ((P + dP) * P0["S_p1"]) <= cap.v_max[0]
    assert 0.5 < cap.v_max[0] < 2.0                     # the nominal 100 l/min at 7 bar feeds 0.49 m/s
    assert np.allclose(cap.f_push, 6e5 * np.array([P0["S_p1"], P0["S_p2"]]))
    assert np.allclose(cap.f_pull, 6e5 * np.array([P0["S_n1"], P0["S_n2"]]))


@pytest.mark.parametrize("name", ["tracking", "disturbance", "circle", "hand"])
def test_shipped_scenarios_are_within_capacity(lib, name):
    sc = scenario.load(name)
    sim.prepare(lib, sc, sc.p_ctl())


def test_too_fast_and_too_forceful_references_are_refused(lib):
    sc = scenario.load("circle", ["reference.omega=20.0"])           # R omega = 0.8 m/s along the circle
    with pytest.raises(InfeasibleScenarioError, match=r"faster than the valves can feed .* > 0\.92"):
        sim.prepare(lib, sc, sc.p_ctl())
    dt = 1e-3                                  # 3 mm at 40 Hz along x: 0.75 m/s, but 190 m/s^2 on 2 kg
    t = np.arange(0.0, 2.0 + dt / 2, dt)
    x = 0.35 + 3e-3 * np.sin(2 * math.pi * 40.0 * t)
    sc = FileReference.from_arrays(t, x, np.full_like(t, -0.005)).attach(
        scenario.load("tracking", ["duration=2.0", "settle=0.5"]), cutoff=100.0)
    with pytest.raises(InfeasibleScenarioError, match="needs more force than cylinder 2 has"):
        sim.prepare(lib, sc, sc.p_ctl())


# ----------------------------------------------------------------------------- the format reference

def test_scenarios_doc_is_the_generated_one():
    """docs/scenarios.md is what `python -m birthsim.scenario --doc` prints (regenerate it if this fails)."""
    committed = (REPO / "docs" / "scenarios.md").read_text()
    assert committed == scenario_doc.render(), "run: python -m birthsim.scenario --doc > docs/scenarios.md"
    for e in scenario.describe():
        table, _, key = e.key.partition(".")
        assert f"`{key}`" in committed, e.key
