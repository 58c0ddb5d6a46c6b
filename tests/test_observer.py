"""The external-force observer (models/observer.py) and the rendered impedance (birthsim.transients).

(a) the observer's model: the Cartesian momentum pi = J^-T M(q) qdot changes along the
    plant's mechanics, with an end-effector force F_e, at the rate n + F_e that the observer
    assumes (pi's partial derivatives by central differences, qddot from the plant);
(b) in closed loop the estimate is the push through a first-order low-pass of bandwidth
    ctl_obs_bw (the plant and the controller share the mechanics and the friction law);
(c) with F_hat in the model it differentiates along, the full-model controller renders the
    requested mass-spring-damper (the targets of issue 23): at most 1 mm from the ideal
    response over a 33 mm push, 1.5 mm with the dampings doubled, where without it the
    deviation is several mm; Table 4 stays within 1 %;
(d) it still yields: the static deflection is K_cart^-1 F within 1 % at three more poses with
    a full K_cart;
(e) the metric itself: the ideal response scores zero deviation and fits the requested K, B, M.
"""
from __future__ import annotations

import re

import numpy as np
import pytest

from birthsim import metrics, scenario, sim, transients
from birthsim_models import layout as L
from birthsim_models import params

from conftest import FD_STEP, assert_close, central_difference

MEAS_FROM_STATE = [L.STATE.index(n) for n in L.MEAS.names]


def test_momentum_rate_along_the_plant_is_the_observers_model(lib, sampler):
    """d pi/dt = d pi/dq qdot + d pi/dqdot qddot(plant, F_e) equals n + F_e at random states and forces.

    The plant's friction is eq. (9) with v_sgn = ctl_v_sgn (defaults): the observer's model
    is then the plant's mechanics exactly, and the agreement is that of central differences
    (step eps^(1/3) times 1 m, 1 m/s): 1e-6 of |n| + |F_e| + 1 N.
    """
    p = sampler.p
    for _ in range(50):
        x = sampler.x()
        x[L.STATE["zb"]] = 0.0
        meas = x[MEAS_FROM_STATE]
        F_e = sampler.u(-50.0, 50.0, 2)
        xi = np.zeros(L.XI.size)
        qddot = lib.plant_rhs_flows(x=x, q_m=np.zeros(4), F_cart=F_e, p=p)[L.STATE["qdot"]]
        pi = lambda m: lib.force_observer(meas=m, xi=xi, p=p).pi          # noqa: E731
        D = central_difference(pi, meas, FD_STEP * np.r_[1.0, 1.0, 1.0, 1.0, np.zeros(4)] + 1e-30)
        rate = D[:, :2] @ meas[2:4] + D[:, 2:4] @ qddot
        n = lib.force_observer(meas=meas, xi=xi, p=p).n
        assert_close(rate, n + F_e, rtol=1e-6, scale=np.abs(n) + np.abs(F_e) + 1.0,
                     what=f"d pi/dt along the plant at x={x}, F_e={F_e}")


def test_the_estimate_is_the_push_low_passed(lib):
    """F_hat of a disturbance run follows dF_hat/dt = K_O (F - F_hat) of the true force.

    The run's F (the scenario's push, raised-cosine ramps) filtered by the same first-order
    low-pass (exact per control period) against the logged F_hat: within 0.2 N where the
    push is 50 N (the RK4 plant between control instants and the held voltages; measured
    0.05 N).
    """
    sc = scenario.load("disturbance", ["duration=10"])
    res = sim.simulate(lib, sc, "backstepping_full", progress=False)
    p = sc.p_ctl()
    F_hat = res.cols("F_hat")                                   # logged by the controller (layout log)
    again = lib.force_observer.batch(meas=res.cols("meas"), xi=res.cols("xi"), p=p).F_hat
    assert_close(F_hat, again, rtol=1e-12, scale=1.0, what="logged F_hat vs force_observer on the logged inputs")
    K_O, dt = p[params.INDEX["ctl_obs_bw"]], sc.dt_control
    F = res.inputs.fext[: res.n]
    want = np.zeros_like(F)
    a = np.exp(-K_O * dt)
    for k in range(1, res.n):
        want[k] = a * want[k - 1] + (1 - a) * F[k - 1]
    keep = res.t >= sc.settle
    assert np.max(np.abs(F_hat[keep] - want[keep])) <= 0.2, np.max(np.abs(F_hat[keep] - want[keep]))


def _disturbance(lib, obs: float):
    sc = scenario.load("disturbance", [f"ctl_params.ctl_full_obs={obs}"])
    res = sim.simulate(lib, sc, "backstepping_full", progress=False)
    tr = transients.impedance(lib, res, transients.plateaus(lib, res))
    return res, [e for e in tr if not e["startup"] and abs(e["step_mm"]) > 30.0]


def test_the_observer_renders_the_requested_impedance(lib):
    """Over every 33 mm push after the settle time: deviation from the ideal MSD <= 1 mm (Table 4's
    dampings) and <= 1.5 mm (doubled); Table 4 within 1 % on the settled plateaus.

    Without F_hat (ctl_full_obs = 0) the same metric reads more than 3 mm (issue 23: 4.6 and
    5.96 mm): the metric can fail."""
    res, pushes = _disturbance(lib, 1.0)
    assert len(pushes) == 5                   # 1500 N/m: periods 1 (after settle: x on, y off) and 4 (all three)
    for e in pushes:
        bound = 1.0 if e["index"] < 9 else 1.5
        assert e["imp_dev_mm"] <= bound, e
        assert abs(e["K_app"] - e["K_req"]) <= 0.02 * e["K_req"], e
        assert abs(e["B_app"] - e["B_req"]) <= 0.05 * e["B_req"], e
    for e in metrics.stiffness(res):
        for ax in "xy":
            if e[f"err_{ax}_pct"] is not None and e["settled"]:
                assert abs(e[f"err_{ax}_pct"]) <= 1.0, e
    _, before = _disturbance(lib, 0.0)
    assert max(e["imp_dev_mm"] for e in before) > 3.0


# A full K_cart (eigenvalues 1219 and 3281 N/m) at the poses of issue 23, pushed by 20 N per axis:
# every loaded pose stays inside the strokes (at (0.30, 0.03) y1 comes within 2 mm of its stop at 30 N).
K_FULL = {"K_clx": 2000.0, "K_cly": 2500.0, "K_clxy": 1000.0}
POSES = ((0.30, 0.03), (0.40, -0.04), (0.42, 0.02))


@pytest.mark.parametrize("pose", POSES)
def test_it_still_yields_with_a_full_stiffness_matrix(lib, tmp_path, pose):
    """The static deflection is K_cart^-1 F within 1 % of |K_cart^-1 F| on every plateau (observer on)."""
    text = (scenario.SCENARIO_DIR / "disturbance.toml").read_text()
    block = ('[schedule]\ntype = "constant"\n' + "".join(f"{k} = {v}\n" for k, v in K_FULL.items())
             + "B_cl1 = 250.0\nB_cl2 = 500.0\n\n")
    path = tmp_path / "full_stiffness.toml"
    path.write_text(re.sub(r"\[schedule\].*?(?=\n\[force\])", block, text, flags=re.S))
    x, y = pose
    sc = scenario.load(path, ["duration=10", f"reference.x={x}", f"reference.y={y}", f"initial.x_c={x}",
                              f"initial.y_c={y}", "force.F_x=-20.0", "force.F_y=20.0"])
    assert sc.p_ctl()[params.INDEX["ctl_full_obs"]] == 1.0
    res = sim.simulate(lib, sc, "backstepping_full", progress=False)
    assert res.status == "ok"
    K = np.array([[K_FULL["K_clx"], K_FULL["K_clxy"]], [K_FULL["K_clxy"], K_FULL["K_cly"]]])
    for e in metrics.stiffness(res):
        want = np.linalg.solve(K, [e["F_x"], e["F_y"]])
        got = 1e-3 * np.array([e["dx_mm"], e["dy_mm"]])
        assert np.linalg.norm(got - want) <= 0.01 * np.linalg.norm(want), (pose, e)


def test_the_metric_on_the_ideal_response(lib):
    """The ideal MSD's own response scores 0 deviation and fits K, B, M to 1 % (a 50 N raised-cosine push)."""
    dt, M = 1e-3, 2.0
    K = np.array([[1500.0, 300.0], [300.0, 2250.0]])
    B = np.array([[250.0, 40.0], [40.0, 120.0]])
    t = np.arange(0, 3.0, dt)
    ramp = np.clip((t - 0.3) / 0.2, 0, 1)
    F = np.column_stack([np.zeros_like(t), 50.0 * 0.5 * (1 - np.cos(np.pi * ramp))])
    e = transients.ideal_response([0.0, 0.0], [0.0, 0.0], F, dt, M, K, B)
    assert abs(e[-1, 1] - np.linalg.solve(K, F[-1])[1]) <= 1e-6          # at rest: K^-1 F
    de = np.gradient(e, dt, axis=0)
    fit = transients.apparent_impedance(F, e, de, dt, 1, K, B)
    assert_close([fit["K_app"], fit["B_app"], fit["M_app"]], [K[1, 1], B[1, 1], M], rtol=0.01, what="fit")
    again = transients.ideal_response([0.0, 0.0], [0.0, 0.0], F, dt, M, K, B)
    assert np.max(np.abs(again - e)) == 0.0


@pytest.mark.parametrize("controller", ["backstepping", "impedance"])
def test_the_paper_designs_ignore_the_observer_unless_asked(lib, sampler, controller):
    """With ctl_bs_obs = 0 (default) the paper's laws do not read the observer's states: U and the force
    integrators' rates are bit-identical for any obs_x, obs_y (the observer is a readout there)."""
    for _ in range(20):
        meas, ref = sampler.meas(), sampler.ref()
        sched = sampler.sched(L.REF.take(ref, ("y_d1", "y_d2")))
        xi = sampler.u(-0.5, 0.5, L.XI.size)
        other = xi.copy()
        other[L.XI["obs"]] = sampler.u(-5.0, 5.0, 2)
        a, b = (getattr(lib, controller)(meas=meas, ref=ref, sched=sched, xi=x) for x in (xi, other))
        assert np.array_equal(a.U, b.U) and np.array_equal(a.xi_dot[L.XI["force"]], b.xi_dot[L.XI["force"]])


def test_the_paper_backstepping_with_the_observer_as_an_option(lib):
    """ctl_bs_obs = 1: the paper's backstepping differentiates F* along its model with J^T F_hat; over the
    33 mm pushes after the settle time its deviation from the ideal MSD falls from 5.6-11 mm to 0.3-2.7 mm
    (measured; bounds 4 mm against more than 5 mm), and at rest under 50 N its integrator no longer cancels
    a spurious feedforward on cylinder 1 (|K_i7 z7i| from 6.9e3 to 8 N/s; bound 100 N/s)."""
    out = {}
    for opt in (0, 1):
        sc = scenario.load("disturbance", ["duration=40", f"ctl_params.ctl_bs_obs={opt}"])
        res = sim.simulate(lib, sc, "backstepping", progress=False)
        pushes = [e for e in transients.impedance(lib, res, transients.plateaus(lib, res))
                  if not e["startup"] and abs(e["step_mm"]) > 30.0]
        k = np.searchsorted(res.t, 3.4)                       # at rest under F_y = 50 N (period 1)
        out[opt] = (max(e["imp_dev_mm"] for e in pushes), abs(1500.0 * res.cols("xi")[k, L.XI["xi2"]]))
    assert out[0][0] > 5.0 and out[1][0] <= 4.0, out
    assert out[0][1] > 5e3 and out[1][1] <= 100.0, out


def test_the_sweep_row_carries_the_impedance_metrics(lib):
    """transients.flatten: per plateau pNN_<dir>_<axis>_{imp_dev_mm, imp_dev_pct, K_app, B_app, M_app}, and
    max_plateau_imp_dev_mm the largest deviation over the plateaus after the settle time (start-up left out)."""
    sc = scenario.load("disturbance", ["duration=10"])
    res = sim.simulate(lib, sc, "backstepping_full", progress=False)
    tr = transients.of(lib, res)
    cols = transients.flatten(tr)
    for e in tr["plateaus"]:
        tag = f"p{e['index']:02d}_{e['direction']}_{e['axis']}"
        for k in transients.IMPEDANCE:
            assert cols[f"{tag}_{k}"] == e[k]
    assert tr["plateaus"][0]["startup"] and not tr["plateaus"][1]["startup"]
    assert cols["max_plateau_imp_dev_mm"] == max(e["imp_dev_mm"] for e in tr["plateaus"][1:])
    assert cols["max_plateau_imp_dev_mm"] < tr["plateaus"][0]["imp_dev_mm"]      # the start-up is the larger


def test_the_virtual_force_does_not_depend_on_the_observed_force(sampler):
    """F* solved on the model *with* F_e for M (pddot - pddot_d) = -K e - B de + F_e equals the law's F*
    (solved without F_e): J M(q)^-1 J^T = I / M for the point mass, so the force is on both sides and the
    law yields instead of rejecting (backstepping_full.derive).  At random states and forces up to 50 N:
    1e-9 of |F*| + 1 N."""
    import casadi as ca
    from birthsim_models import backstepping as bs
    from birthsim_models import backstepping_full as bsf
    from birthsim_models import control_model_full as cmf
    from birthsim_models._sym import ParamView, p_sym

    p = p_sym()
    P = ParamView(p)
    X, U, ref, sched = (ca.SX.sym(n, lay.size) for n, lay in (("X", L.CMF_STATE), ("U", L.CM_INPUT),
                                                               ("ref", L.REF), ("sched", L.SCHED)))
    sgn, F_e = ca.SX.sym("sgn", 2), ca.SX.sym("F_e", 2)
    law = bsf.derive(X, U, ref, sched, ca.SX.sym("xi", L.XI.size), sgn, P, F_e)["F_star"]
    Xdot = cmf.rhs(X, U, P, sgn, F_e)
    q, qdot, F = X[L.CMF_STATE["q"]], X[L.CMF_STATE["qdot"]], X[L.CMF_STATE["F"]]
    from birthsim_models import kinematics as kin
    J = kin.jacobian(q, P)
    refdot = bs.ref_rate(ref)
    pddot = ca.jtimes(J @ qdot, X, Xdot) + ca.jtimes(J @ qdot, ref, refdot)
    p_d, pdot_d = bsf.cartesian_reference(ref, P)
    pddot_d = ca.jtimes(pdot_d, ref, refdot)
    e, de = kin.fkm(q, P) - p_d, J @ qdot - pdot_d
    target = pddot_d + (-bsf.stiffness_matrix(sched) @ e - bsf.damping_matrix(ref, sched, P) @ de + F_e) / P.M
    G_F = ca.jacobian(pddot, F)
    general = ca.solve(G_F, target - ca.substitute(pddot, F, ca.SX.zeros(2)))
    f = ca.Function("f", [X, ref, sched, sgn, F_e, p], [law, general])
    for _ in range(50):
        X_, ref_ = sampler.X_full(), sampler.ref()
        sched_ = sampler.sched(L.REF.take(ref_, ("y_d1", "y_d2")))
        a, b = (np.asarray(v).ravel() for v in f(X_, ref_, sched_, sampler.u(-1, 1, 2), sampler.u(-50, 50, 2),
                                                sampler.p))
        assert_close(a, b, rtol=1e-9, scale=np.abs(b) + 1.0, what="F* with the force in the model")
