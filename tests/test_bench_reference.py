"""Benchmark path 3 does the same work as path 1: the hand-written NumPy/SciPy reference
(``benchmarks/numpy_reference.py``) against the generated library.

Not a timing test (speed is only measured by ``make bench``).  Three levels:

1. the pieces at random admissible points: plant right-hand side, valve map and its inverse,
   gains of eq. (63), the backstepping controller's voltages, errors and integrator rates,
   to round-off;
2. the closed loop with the reference's fixed-step RK4 variant (0.1 ms, valve flows held over
   each step, as the generated ``plant_step``): the generated run, to round-off;
3. the closed loop as benchmarked, ``solve_ivp`` RK45 (rtol 1e-6) between the 1 ms control
   instants, on the first 2 s of the disturbance scenario: within the tolerance below.

Tolerance of level 3, from the two integrators' differences (measured on this 2 s run,
max over all periods):

- the generated plant holds the valve flows over each 0.1 ms step; RK45 reads them at every
  evaluation.  Alone (NumPy RK4 with and without the hold): 4.5e-6 m, 2.4e-4 in P;
- RK45's error control at rtol 1e-6, restarted 2000 times, against a tight solve (rtol 1e-9):
  8.3e-6 m, 1.1e-3 in P (the differences grow slowly over the run: 4.8e-6 m and 2.4e-4
  after 0.1 s, when the chambers have filled from P_atm; the largest are in the y-force
  plateau after 1.5 s);
- RK4's own truncation error at 0.1 ms (against RK45 at rtol 1e-9): 5e-8 m, 1e-5 in P.

Observed in all: 8.3e-6 m and 1.1e-3; the test allows 1e-4 m and 1 % (about ten times the
observed), and 1 K on the temperatures (observed 0.09 K).  What that catches (measured by
editing the reference): the printed sign of (52) gives 3.5e-4 m and 1.6 % in P; leaving
F_v2 v2 out of dF*_pneu2/dt gives 1.3e-4 m and 1.2 %.  The Coriolis factor of the print of
(44) (3.8e-5 m here) and the y1-dependence of cos theta5 in Appendix A (invisible here) are
barely excited by this run, with both pistons nearly at rest; level 1 pins them.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import birthsim
from birthsim import scenario, sim
from birthsim_models import layout as L
from birthsim_models import params
from conftest import perturbed_params

REPO = Path(__file__).resolve().parents[1]


def _reference():
    path = REPO / "benchmarks" / "numpy_reference.py"
    spec = importlib.util.spec_from_file_location("birthsim_bench_numpy_reference", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def nr():
    return _reference()


@pytest.fixture(scope="module")
def lib():
    return birthsim.load()


@pytest.fixture(scope="module")
def valves(nr):
    return nr.ValveMap()


# The NumPy reference is the paper's backstepping as benchmarked: without the anti-windup stage every
# controller has since (models/antiwindup.py), which the comparisons therefore turn off.
NO_ANTIWINDUP = "ctl_params.ctl_antiwindup=0"


@pytest.fixture(scope="module")
def short_run(lib, nr):
    """The first 2 s of the disturbance scenario (section 7.2) through the generated simulator."""
    sc = scenario.load("disturbance", ["duration=2", "settle=0.5", NO_ANTIWINDUP])
    inp = sim.prepare(lib, sc, sc.p_ctl())
    gen = sim.simulate(lib, sc, "backstepping", progress=False, inputs=inp)
    ini = sc.initial
    x0 = nr.initial_state(ini.x_c, ini.y_c, ini.P, ini.T, sc.p_plant())
    return sc, inp, gen, x0


def _random_point(rng):
    y = rng.uniform([-0.08, -0.15], [0.08, 0.15])
    v = rng.uniform(-0.3, 0.3, 2)
    Pc = rng.uniform(1.1e5, 6.8e5, 4)
    Tc = rng.uniform(280.0, 320.0, 4)
    return np.r_[y, v, Pc, Tc]


def test_pieces_match_generated(lib, nr, valves, rng):
    """Half the points at the default parameters, half with every parameter perturbed by up to
    5 % (the defaults give both cylinders the same friction and areas: a swap would not show)."""
    for k in range(100):
        p = params.defaults() if k % 2 == 0 else perturbed_params(rng, 0.05)
        p[params.INDEX["ctl_antiwindup"]] = 0.0          # the reference's law: the paper's, no anti-windup stage
        P = nr.param_view(p)
        ctl = nr.Backstepping(p, valves)
        x = _random_point(rng)
        qm = rng.uniform(-3e-3, 3e-3, 4)
        F = rng.uniform(-60, 60, 2)
        # the reference has eq. (9)'s 12 states; the generated plant adds the LuGre bristles (0 under eq. 9)
        a = lib.plant_rhs_flows(x=np.r_[x, 0.0, 0.0], q_m=qm, F_cart=F, p=p)
        assert np.all(a[12:] == 0.0)
        np.testing.assert_allclose(nr.plant_rhs(x, qm, F, P), a[:12], rtol=1e-11, atol=1e-9 * np.max(np.abs(a)))
        U = rng.uniform(0.0, 10.0, 4)
        np.testing.assert_allclose(nr.plant_flows(valves, U, x[4:8], P), lib.valve_flow(U=U, P=x[4:8], p=p),
                                   rtol=1e-12, atol=1e-15)
        q = rng.uniform(-4e-3, 4e-3, 4)                  # beyond what the valves give: saturation too
        g = lib.valve_voltage(q_m=q, P=x[4:8], p=p)
        Ur, qs = valves.voltage(q, x[4:8])
        np.testing.assert_allclose(Ur, g.U, rtol=0, atol=1e-11)            # V
        np.testing.assert_allclose(qs, g.q_sat, rtol=1e-12, atol=1e-15)   # kg/s
        # controller: reference near the state, nonzero derivatives, a feasible schedule
        yd = x[:2] + rng.uniform(-0.01, 0.01, 2)
        ref = np.r_[yd[0], rng.normal(0, 0.05, 3), yd[1], rng.normal(0, 0.05, 3),
                    rng.uniform(4000, 8000), rng.normal(0, 500), rng.uniform(2000, 4000), rng.normal(0, 500)]
        sched = np.r_[rng.uniform(1500, 3000, 2), 300.0, 600.0, 0.0]       # layout sched, K_clxy = 0
        xi = rng.normal(0, 1e-2, 2)
        xi_all = np.r_[xi, np.zeros(L.XI.size - xi.size)]       # the observer's states (not in the reference)
        out = lib.backstepping(meas=x[:8], ref=ref, sched=sched, xi=xi_all, p=p)
        U, xi_dot, z = ctl(x[:8], ref, sched, xi)
        np.testing.assert_allclose(nr.gains(yd[0], yd[1], sched, P), out.gains[:4], rtol=1e-12)
        np.testing.assert_allclose(z, out.z, rtol=1e-10, atol=1e-10 * np.max(np.abs(out.z)))
        xi_dot_force = out.xi_dot[L.XI["force"]]
        np.testing.assert_allclose(xi_dot, xi_dot_force, rtol=1e-10, atol=1e-10 * np.max(np.abs(xi_dot_force)))
        np.testing.assert_allclose(U, out.U, rtol=0, atol=1e-9)                # V


def test_initial_state_matches(lib, nr, short_run):
    sc, _, gen, x0 = short_run
    np.testing.assert_allclose(x0, gen.log[0, :12], rtol=1e-14, atol=1e-15)


def test_rk4_variant_reproduces_generated_run(nr, valves, short_run):
    """Same arithmetic up to evaluation order: agreement to round-off (observed 1e-15 relative)."""
    sc, inp, gen, x0 = short_run
    m = 1000                                                                 # the first second
    a = nr.simulate(x0, inp.ref[:m], inp.sched[:m], inp.fext[:m], sc.p_plant(), sc.p_ctl(),
                    sc.dt_control, sc.dt_plant, method="RK4", valves=valves)
    scale = np.r_[0.1, 0.1, 1.0, 1.0, [1e5] * 4, [300.0] * 4]
    assert np.max(np.abs(a.x - gen.log[:m, :12]) / scale) < 1e-9
    np.testing.assert_allclose(a.U, gen.cols("U")[:m], rtol=0, atol=1e-8)   # V


def test_rk45_reference_agrees_with_generated_run(nr, valves, short_run):
    """Path 3 as benchmarked, 2 s: positions within 1e-4 m, pressures within 1 %, temperatures within 1 K."""
    sc, inp, gen, x0 = short_run
    a = nr.simulate(x0, inp.ref, inp.sched, inp.fext, sc.p_plant(), sc.p_ctl(), sc.dt_control, sc.dt_plant,
                    method="RK45", rtol=1e-6, valves=valves)
    g = gen.log[:, :12]
    assert a.x.shape == g.shape == (2000, 12)
    assert np.max(np.abs(a.x[:, :2] - g[:, :2])) < 1e-4                     # m
    assert np.max(np.abs(a.x[:, 4:8] - g[:, 4:8]) / g[:, 4:8]) < 1e-2       # relative
    assert np.max(np.abs(a.x[:, 8:12] - g[:, 8:12])) < 1.0                  # K
    # the run is not trivial: the y-force plateau has started and the pistons have moved
    assert np.ptp(g[:, 0]) > 1e-2 and np.ptp(g[:, 1]) > 1e-2
