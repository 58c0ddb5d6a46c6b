"""The linearly implicit plant step ``plant_step_imex`` (models/plant.py imex_step) and its acceptance.

- the tableau: ROS34PW2's order conditions (Hairer & Wanner, Solving ODEs II, IV.7: to order 3
  with the exact J and, a W-method, with any J), stiff accuracy and L-stability;
- the implicit block: ``plant_mechanics_jacobian`` against central differences of
  ``plant_rhs_flows``, and ``plant_imex_matrices``' W^-1 against W;
- the step: second order (at least) against a fine RK4 solution with the flows held;
- acceptance (the rule of scenario.IMEX_STEP_MAX): the paper's scenarios, Table 4 (section 7.2)
  and the tracking run (section 7.1), for every controller of the table, at one step per 1 ms
  control period, within 0.5 % (Table 4 stiffness entries) and 0.01 mm (tracking rms and max)
  of RK4 at 0.1 ms;
- small M11 (y2 = -0.10 m): the friction mode is outside RK4's stability interval at 0.1 ms;
  the linearly implicit step is refused at 1 ms there (h lambda above
  scenario.IMEX_FRICTION_H_LAMBDA_MAX) and at 0.5 ms, stopped along the run at 0.25 ms (the push
  carries the pose beyond the cap), and at 0.2 ms stays within the same bounds of a 10 us RK4 run
  without chatter;
- along the run: a run accepted at its reference whose push carries the plant's pose beyond the cap
  stops there (DivergenceError naming the time, the pose and h lambda; the log kept);
- refusals (LuGre, rig sensing, a step above 1 ms or not dividing the period, an unknown
  integrator) and the CLI option.
"""
from __future__ import annotations

import numpy as np
import pytest

from birthsim import run as run_mod, scenario, sim, metrics
from birthsim.errors import DivergenceError, ScenarioError
from birthsim.loader import DriverError
from birthsim_models import controller_table, layout as L, params, plant
from conftest import FD_STEP, assert_close, central_difference, lugre_params

MECH = plant.mechanics_indices()
IMEX = ['sim.integrator="imex"']
K_TOL_PCT = 0.5              # Table 4 entries: |K_imex - K_rk4| / K_rk4 (issue acceptance rule)
TRACK_TOL_MM = 0.01          # tracking rms and max errors: |e_imex - e_rk4|
RK4_REAL_BOUND = 2.785       # RK4's stability interval on the negative real axis (|R(z)| <= 1 for z >= -2.785)


def _tableau(m: plant.Rosenbrock):
    s = m.stages
    A, G = np.zeros((s, s)), np.zeros((s, s))
    for i in range(s):
        A[i, :i], G[i, :i] = m.alpha[i], m.gamma_[i]
    return A, G, np.array(m.b)


def _stability(m: plant.Rosenbrock, z):
    """R(z) of the method applied to x' = lambda x with J = lambda (z = h lambda)."""
    A, G, b = _tableau(m)
    B = A + G + m.gamma * np.eye(m.stages)
    return 1 + z * b @ np.linalg.solve(np.eye(m.stages) - z * B, np.ones(m.stages))


@pytest.mark.parametrize("method", [plant.ROS2, plant.ROS34PW2], ids=lambda m: m.name)
def test_tableau_order_conditions(method):
    A, G, b = _tableau(method)
    g = method.gamma
    B = A + G
    a, bp = A.sum(1), B.sum(1)
    assert abs(b.sum() - 1) < 1e-14
    assert abs(b @ bp - (0.5 - g)) < 1e-14                       # order 2, exact J
    assert abs(b @ a - 0.5) < 1e-14                              # order 2 for any J (W-method) ...
    assert abs(b @ (G.sum(1) + g)) < 1e-14                       # ... with this one
    if method is plant.ROS34PW2:
        assert abs(b @ a**2 - 1 / 3) < 1e-14                     # order 3, exact J
        assert abs(b @ (B @ bp) - (1 / 6 - g + g * g)) < 1e-14
        Gd = G + g * np.eye(4)                                   # order 3 for any J (W-method) ...
        assert abs(b @ (A @ a) - 1 / 6) < 1e-14
        for v in (b @ (A @ Gd.sum(1)), b @ (Gd @ a), b @ (Gd @ Gd.sum(1))):
            assert abs(v) < 1e-14                                # ... Hairer & Wanner IV.7, Table 7.3
        assert np.abs(b - (B[-1] + g * np.eye(4)[-1])).max() < 1e-14   # stiffly accurate


@pytest.mark.parametrize("method", [plant.ROS2, plant.ROS34PW2], ids=lambda m: m.name)
def test_l_stable(method):
    z = -np.logspace(-3, 8, 400)
    R = np.array([_stability(method, zi) for zi in z])
    assert np.all(np.abs(R) <= 1 + 1e-12)
    assert abs(_stability(method, -1e12)) < 1e-5                # R(-inf) = 0


def _rest_state(q, P=3e5, T=298.0, v=(0.0, 0.0)):
    x = np.zeros(L.STATE.size)
    x[L.STATE["q"]], x[L.STATE["qdot"]], x[L.STATE["P"]], x[L.STATE["T"]] = q, v, P, T
    return x


@pytest.mark.parametrize("law", ["eq9", "lugre"])
def test_mechanics_jacobian_central_differences(lib, sampler, law):
    """d(qdot, qddot)/d(q, qdot): random states, states inside the tanh zone and in an end stop."""
    p = lugre_params() if law == "lugre" else params.defaults()
    sampler.p = p
    P_ = params.as_dict(p)
    states = [sampler.x() for _ in range(6)]
    for _ in range(4):                               # |v| < v_sgn: the stiffest friction
        x = sampler.x()
        x[L.STATE["qdot"]] = sampler.u(-1, 1, 2) * P_["v_sgn"]
        states.append(x)
    x = sampler.x()                                  # 2 mm into the stops of both cylinders
    x[L.STATE["q"]] = [P_["l1"] / 2 + 2e-3, -(P_["l2"] / 2 + 2e-3)]
    states.append(x)
    F = sampler.u(-50, 50, 2)
    qm = sampler.chamber_flows()
    steps = FD_STEP * np.array([0.1, 0.1, P_["v_sgn"], P_["v_sgn"]])
    for x in states:
        J = lib.plant_mechanics_jacobian(x=x, F_cart=F, p=p)

        def mech(m, x=x):
            xx = x.copy()
            xx[MECH] = m
            return np.asarray(lib.plant_rhs_flows(x=xx, q_m=qm, F_cart=F, p=p)).ravel()[MECH]
        fd = central_difference(mech, x[MECH], steps)
        assert_close(J, fd, 1e-6, scale=np.abs(fd).max(), what=f"plant_mechanics_jacobian at {x[:4]}")


@pytest.mark.parametrize("law", ["eq9", "lugre"])
def test_step_jacobian_is_the_stiff_part_of_the_exact_one(lib, sampler, law):
    """The W-method's J (plant_imex_matrices, plant.stiff_jacobian): d qdot / d(q, qdot) = (0, I)
    exactly; at rest (v = 0, where the Coriolis terms' slopes vanish: C is quadratic in v) its
    d qddot / d qdot is the exact Jacobian's (plant_mechanics_jacobian, held to central differences
    above), inside the tanh zone and in the stops; its d qddot / dq is the stops' slope only (0
    inside the stroke, -M^-1 k_stop in a stop)."""
    p = lugre_params() if law == "lugre" else params.defaults()
    sampler.p = p
    P_ = params.as_dict(p)
    for k in range(8):
        x = sampler.x()
        x[L.STATE["qdot"]] = 0.0
        if k == 7:
            x[L.STATE["q"]] = [P_["l1"] / 2 + 2e-3, -(P_["l2"] / 2 + 2e-3)]
        F = sampler.u(-50, 50, 2)
        J = lib.plant_imex_matrices(x=x, h=1e-3, p=p).J
        exact = lib.plant_mechanics_jacobian(x=x, F_cart=F, p=p)
        assert np.array_equal(J[:2], np.hstack([np.zeros((2, 2)), np.eye(2)]))
        assert_close(J[2:, 2:], exact[2:, 2:], 1e-12, scale=np.abs(exact[2:, 2:]).max(), what=f"A_v at {x[:4]}")
        M = lib.mass_matrix(q=x[L.STATE["q"]], p=p)
        want_q = -np.linalg.solve(M, np.diag([P_["k_stop"], P_["k_stop"]])) if k == 7 else np.zeros((2, 2))
        assert_close(J[2:, :2], want_q, 1e-12, scale=max(np.abs(want_q).max(), 1.0), what=f"A_q at {x[:4]}")


def test_friction_rate_is_the_largest_eigenvalue(lib, sampler):
    """sim.friction_rate's closed form == numpy's largest eigenvalue of M(q)^-1 diag(F_ci / v_sgn + F_vi)
    over the workspace, default and perturbed friction parameters."""
    for k in range(3):
        p = params.pack({"F_c1": 5.0 + 10 * k, "F_v2": 20.0 + 30 * k, "v_sgn": 10.0 ** -(2 + k)})
        q = np.array([sampler.q() for _ in range(400)])
        P_ = params.as_dict(p)
        D = np.diag([P_["F_c1"] / P_["v_sgn"] + P_["F_v1"], P_["F_c2"] / P_["v_sgn"] + P_["F_v2"]])
        want = np.linalg.eigvals(np.linalg.solve(lib.mass_matrix.batch(q=q, p=p), D)).real.max(axis=1)
        assert_close(sim.friction_rate(lib, q, p), want, 1e-12, scale=want, what="friction rate")


def test_imex_matrices_invert_W(lib, sampler):
    for _ in range(5):
        x, h = sampler.x(), sampler.u(1e-4, 1e-3)
        m = lib.plant_imex_matrices(x=x, h=h, p=sampler.p)
        W = np.eye(4) - plant.ROS34PW2.gamma * h * m.J
        assert_close(m.W_inv @ W, np.eye(4), 1e-10, scale=1.0, what="W^-1 W")


def test_step_is_second_order_or_better():
    """The Rosenbrock step on the plant's held vector field (flows given), against RK4 at 1 us.

    A sliding state (|v| >> v_sgn: the friction mode is not stiff there, so the classical
    order shows): halving h must divide the error by at least 2^1.8.
    """
    import casadi as ca
    from birthsim_models._sym import ParamView

    Pv = ParamView(ca.DM(params.defaults()))
    qm = ca.DM([4e-4, -3e-4, 2e-4, -1e-4])
    F = ca.DM([-20.0, 30.0])
    x = ca.SX.sym("x", L.STATE.size)
    f = ca.Function("f", [x], [plant.rhs_flows(x, qm, F, Pv, bristles=False)])     # eq. (5)-(11) need a symbolic q
    h = ca.SX.sym("h")
    J, W_inv = plant.imex_matrices(x, h, Pv)
    step = ca.Function("s", [x, h], [plant.rosenbrock_step(plant.ROS34PW2, f, J, W_inv, x, h)])
    rk = ca.Function("r", [x, h], [plant.rk4_step(f, x, h)])
    x0 = _rest_state([0.01, 0.05], P=4e5, v=(0.2, -0.15))
    T = 4e-3
    ref = x0
    for _ in range(4000):
        ref = np.asarray(rk(ref, T / 4000)).ravel()
    errs = []
    for n in (4, 8, 16):
        xx = x0
        for _ in range(n):
            xx = np.asarray(step(xx, T / n)).ravel()
        errs.append(np.abs((xx - ref)[MECH]) / np.array([1e-3, 1e-3, 1e-2, 1e-2]))
    e = [float(np.max(v)) for v in errs]
    assert e[0] / e[1] > 2**1.8 and e[1] / e[2] > 2**1.8, e


def _distances(r0, r1, lib):
    """(max Table 4 distance in %, max tracking distance in mm) of run r1 from run r0."""
    dK = [100 * abs(b[f"K_meas_{ax}"] - a[f"K_meas_{ax}"]) / abs(a[f"K_meas_{ax}"])
          for a, b in zip(metrics.stiffness(r0), metrics.stiffness(r1), strict=True) for ax in "xy"
          if a[f"K_meas_{ax}"] is not None]
    t0, t1 = metrics.tracking(lib, r0), metrics.tracking(lib, r1)
    dT = [abs(t1[k] - t0[k]) for k in t0 if k.endswith("_mm")]
    return (max(dK) if dK else 0.0), max(dT)


@pytest.mark.parametrize("name", ["disturbance", "tracking"])
@pytest.mark.parametrize("controller", controller_table.NAMES)
def test_paper_scenarios_accepted_at_one_step_per_period(lib, name, controller):
    rk4 = scenario.load(name)
    imex = scenario.load(name, IMEX)
    assert imex.plant_grid == ("imex", scenario.IMEX_STEP_MAX, 1) and rk4.plant_grid == ("rk4", 1e-4, 10)
    r0 = sim.simulate(lib, rk4, controller, progress=False)
    r1 = sim.simulate(lib, imex, controller, progress=False)
    dK, dT = _distances(r0, r1, lib)
    assert dK <= K_TOL_PCT and dT <= TRACK_TOL_MM, (name, controller, dK, dT)
    if name == "disturbance":
        assert len(metrics.stiffness(r0)) == 18          # every plateau of Table 4 (3 per period, 6 periods)


def test_small_m11_rk4_unstable_imex_refused_at_1ms_accurate_at_a_fifth(lib):
    """At y2 = -0.10 m (M11 = 0.20 kg) the friction mode at rest is outside RK4's interval at 0.1 ms.

    The disturbance run moved there (one 10 s period): the linearly implicit step is refused at
    1 ms (h lambda = 38 > scenario.IMEX_FRICTION_H_LAMBDA_MAX) and at 0.5 ms (19) with a message
    naming the step to use; at 0.25 ms (9.6 at the reference) the push carries y2 to -0.128 m, where
    h lambda passes the cap, and the run stops there; at 0.2 ms (at most 12.6 along the run) it stays
    within the acceptance bounds of RK4 at 10 us, and its velocity is as smooth (no chatter: the rms
    second difference of v1 within 1.5x the 10 us run's).
    """
    base = scenario.load("disturbance")
    q = np.array([lib.ikm(pos=[0.35, -0.005], p=base.p_plant())[0], -0.10])
    xc, yc = lib.fkm(q=q, p=base.p_plant())
    sets = [f"reference.x={xc}", f"reference.y={yc}", f"initial.x_c={xc}", f"initial.y_c={yc}", "duration=10",
            "load.check=warn"]      # the pushes carry the pose out of the stroke on purpose (refused by default)
    lam = sim.friction_rate(lib, q, base.p_plant())[0]
    J = lib.plant_mechanics_jacobian(x=_rest_state(q), F_cart=np.zeros(2), p=base.p_plant())
    assert_close(lam, -np.linalg.eigvals(J[2:, 2:]).real.min(), 1e-9, what="friction mode at rest")
    assert 1e-4 * lam > RK4_REAL_BOUND                          # the premise: RK4 at 0.1 ms is unstable there
    with pytest.raises(ScenarioError, match=r"h lambda = 38.*sim.imex_step <= 0.00037"):
        sim.simulate(lib, scenario.load("disturbance", sets + IMEX), "backstepping", progress=False)
    with pytest.raises(ScenarioError, match=r"h lambda = 19.1.*sim.imex_step <= 0.00037"):
        sim.simulate(lib, scenario.load("disturbance", sets + IMEX + ["sim.imex_step=5e-4"]), "backstepping",
                     progress=False)
    with pytest.raises(DivergenceError, match=r"friction mode too fast.*y2\) = \(-0.0\d+, -0.12.*h lambda = 14.*"
                                              r"sim.imex_step <= 0.0002 s"):
        sim.simulate(lib, scenario.load("disturbance", sets + IMEX + ["sim.imex_step=2.5e-4"]), "backstepping",
                     progress=False)
    fine = sim.simulate(lib, scenario.load("disturbance", sets + ["scenario.dt_plant=1e-5"]), "backstepping",
                        progress=False)
    r = sim.simulate(lib, scenario.load("disturbance", sets + IMEX + ["sim.imex_step=2e-4"]), "backstepping",
                     progress=False)
    dK, dT = _distances(fine, r, lib)
    assert dK <= K_TOL_PCT and dT <= TRACK_TOL_MM, (dK, dT)
    keep = fine.t > 1.0
    chatter = lambda res: np.sqrt(np.mean(np.diff(res.state("v1")[keep], 2) ** 2))     # noqa: E731
    assert chatter(r) <= 1.5 * chatter(fine), (chatter(r), chatter(fine))


def test_accepted_at_the_reference_stopped_where_the_push_exceeds_the_cap(lib):
    """The check before the run reads the reference; the driver holds the plant's pose to the cap along the run.

    The disturbance run moved to (0.26, 0.00) m (h lambda = 12.7 at the reference, accepted), its
    x push only (-50 N at 1500 N/m): the loaded pose reaches h lambda = 16.8 under RK4, so the imex
    run stops where the pose first passes 14, with the time, the pose, the value and the step to use;
    what was logged up to there is kept (the last logged period started inside the cap).
    """
    sets = ["reference.x=0.26", "reference.y=0.0", "initial.x_c=0.26", "initial.y_c=0.0", "duration=10",
            "force.F_y=0"]
    sc = scenario.load("disturbance", sets + IMEX)
    h, p = sc.plant_grid[1], sc.p_plant()
    q_ref = np.array([lib.ikm(pos=[0.26, 0.0], p=p)]).reshape(1, 2)
    assert h * sim.friction_rate(lib, q_ref, p)[0] < scenario.IMEX_FRICTION_H_LAMBDA_MAX    # accepted before
    with pytest.raises(DivergenceError) as exc:
        sim.simulate(lib, sc, "impedance", progress=False)
    e, msg = exc.value, str(exc.value)
    assert "friction mode too fast for the imex step" in msg and "the check before the run reads the reference" in msg
    assert f"t = {e.t:.4f} s" in msg and "(y1, y2) = (" in msg and "h lambda = 14" in msg, msg
    assert f"above the {scenario.IMEX_FRICTION_H_LAMBDA_MAX:g}" in msg and "sim.integrator = 'rk4'" in msg, msg
    assert "this pose needs sim.imex_step <= 0.000" in msg, msg
    assert 1.0 < e.t < 9.5 and e.log.n == round(e.t / sc.dt_control)              # stopped mid-run, log kept
    hl = lambda x: h * sim.friction_rate(lib, L.STATE.take(x, "q")[None, :], p)[0]   # noqa: E731
    assert hl(e.state) > scenario.IMEX_FRICTION_H_LAMBDA_MAX >= hl(e.log.cols("x")[-1])
    assert e.log.status == sim.STIFF_FRICTION
    sim.simulate(lib, scenario.load("disturbance", sets), "impedance", progress=False)        # RK4: no such cap


def test_casadi_path_stops_where_the_compiled_one_does(lib, sym):
    """The CasADi path holds the same cap along the run (sim.friction_violation) and stops at the same period."""
    sc = scenario.load("disturbance", ["reference.x=0.26", "reference.y=0.0", "initial.x_c=0.26", "initial.y_c=0.0",
                                       "duration=10", "force.F_y=0"] + IMEX)
    stops = []
    for library in (lib, sym):
        with pytest.raises(DivergenceError, match="friction mode too fast for the imex step") as exc:
            sim.simulate(library, sc, "impedance", progress=False)
        stops.append((exc.value.t, exc.value.log.n))
    assert stops[0] == stops[1], stops


def test_compiled_equals_casadi_path(lib, sym):
    sc = scenario.load("disturbance", IMEX + ["duration=0.3", "settle=0.1"])
    a = sim.simulate(lib, sc, "impedance", progress=False)
    b = sim.simulate(sym, sc, "impedance", progress=False)
    assert_close(a.cols("x"), b.cols("x"), 1e-9, scale=np.abs(a.cols("x")).max(0), what="imex run, C vs CasADi")


@pytest.mark.parametrize("sets, words", [
    (["params.friction_lugre=1"], ["friction_lugre", "LuGre", "rk4"]),
    (['sensors.mode="rig"'], ["sensors.mode", "rig", "RK4"]),
    (["sim.imex_step=2e-3"], ["sim.imex_step", "0.002", "0.001"]),
    (["sim.imex_step=3e-4"], ["sim.imex_step", "0.0003", "whole number"]),
])
def test_refused_where_not_accepted(sets, words):
    with pytest.raises(ScenarioError) as exc:
        scenario.load("disturbance", IMEX + sets)
    assert all(w in str(exc.value) for w in words), str(exc.value)


def test_driver_refuses_unknown_integrator_and_sensing(lib):
    sc = scenario.load("disturbance", ["duration=0.01", "settle=0.005", 'sensors.mode="rig"', "sensors.tare_samples=0"])
    p, pc = sc.p_plant(), sc.p_ctl()
    inp = sim.prepare(lib, sc, pc, ["impedance"])
    x = np.ascontiguousarray(sim.initial_state(lib, sc, p))
    xi = np.zeros(L.XI.size)
    logbuf = np.zeros((inp.t.size, len(lib.manifest["log_columns"])))
    args = ("impedance", 1, 1e-3, p, pc, x, xi, inp.ref, inp.sched, inp.fext, logbuf)
    with pytest.raises(DriverError, match="integrator 'euler'"):
        lib.driver.simulate(*args, integrator="euler")
    sense = sim._sensing(lib, sc, p, pc, x, sc.valve_map("plant").vector)
    status, done = lib.driver.simulate(*args, sense, integrator="imex")
    assert lib.driver.STATUS[status] == "bad arguments" and done == 0


def test_cli_integrator_option(tmp_path, capsys):
    out = tmp_path / "run"
    assert run_mod.main(["--generated", "--integrator", "imex", "--scenario", "disturbance", "--controller",
                         "impedance", "--set", "duration=1.5", "--no-figures", "--quiet", "--out", str(out)]) == 0
    assert (out / "summary.json").exists()
    assert run_mod.main(["--generated", "--integrator", "imex", "--scenario", "disturbance", "--set",
                         "params.friction_lugre=1", "--quiet", "--out", str(tmp_path / "no")]) == 2
    assert "friction_lugre" in capsys.readouterr().err


def test_refused_for_a_lugre_plant_given_to_simulate(lib):
    sc = scenario.load("disturbance", IMEX + ["duration=1.5"])
    with pytest.raises(ScenarioError, match="LuGre"):
        sim.simulate(lib, sc, "impedance", progress=False, p_plant=lugre_params())
