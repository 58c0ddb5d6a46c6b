"""The full-model backstepping controller (models/backstepping_full.py): its claims, checked.

(a) every derived time derivative against central differences along closed-loop
    trajectories of the full control model (the laws' own u in the loop, references
    moving consistently with their rates): dF*/dt, and de = d/dt e;
(b) the Lyapunov function: the chain-rule rate equals the claimed
    -de^T B de - z_F^T C_F z_F - z_K^T C_K z_K at random points, and V decreases along
    closed-loop trajectories (central differences of V equal that rate);
(c) the deflection law: at rest under a Cartesian force F the plant, driven by the
    compiled controller, deflects by K_cart^-1 F, at three poses and three forces;
(d) the strict-feedback structure the derivation relies on: a model that breaks it is refused.

Central differences use the step eps^(1/3) times a time scale, as in test_derivatives.py.
"""
from __future__ import annotations

import numpy as np
import pytest

from birthsim import metrics, scenario, sim
from birthsim_models import layout as L

from conftest import FD_STEP, advance_reference, assert_close

N_TRAJ = 30
T_SCALE = 1e-2        # s: the fastest loop is 1/C4 = 5 ms (paper s7); central-difference time step x FD_STEP


def _draw(sampler):
    """A state of the full control model, a moving reference near it, a feasible schedule, integrators, sgn,
    and an external force F_hat (N) of up to 50 N per axis (Table 4's pushes)."""
    q_d = sampler.q(inset=0.05)
    X = sampler.X_full(q=q_d + sampler.u(-0.01, 0.01, 2), qdot=sampler.u(-0.05, 0.05, 2))
    ref = sampler.ref(q_d)
    sched = sampler.sched(q_d)
    return (X, ref, sched, sampler.u(-0.05, 0.05, L.XI.size), sampler.u(-1.0, 1.0, 2),
            sampler.u(-50.0, 50.0, L.F_HAT.size))


def _closed_loop(lib, ref0, sched, sgn, F_hat):
    """d/dt of (X, xi) along the full control model with the laws' own controls and the force F_hat."""
    def f(t, z):
        X, xi = z[:L.CMF_STATE.size], z[L.CMF_STATE.size:]
        ref = advance_reference(ref0, t)
        out = lib.full_laws(X=X, ref=ref, sched=sched, xi=xi, sgn=sgn, F_hat=F_hat)
        Xdot = lib.full_control_model_rhs(X=X, u=out.u, sgn=sgn, F_cart=F_hat)
        xidot = np.zeros(L.XI.size)
        xidot[L.XI["xi1"]], xidot[L.XI["xi2"]] = out.z_F[1], out.z_F[0]   # xi1 = int z_F2, xi2 = int z_F1
        return np.r_[Xdot, xidot]
    return f


def _step(f, t, z, dt):
    """One RK4 step of the non-autonomous z' = f(t, z)."""
    k1 = f(t, z)
    k2 = f(t + dt / 2, z + dt / 2 * k1)
    k3 = f(t + dt / 2, z + dt / 2 * k2)
    k4 = f(t + dt, z + dt * k3)
    return z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_virtual_force_rate_and_cartesian_velocity_along_the_closed_loop(lib, sampler):
    """dF*/dt and de of full_virtual_controls are the time derivatives of F* and e.

    Along the model with an external force F_hat (the observer's, held): dF*/dt carries the
    acceleration M(q)^-1 J^T F_hat that the force gives (backstepping_full.derive)."""
    dt = FD_STEP * T_SCALE
    for _ in range(N_TRAJ):
        X, ref, sched, xi, sgn, F_hat = _draw(sampler)
        f = _closed_loop(lib, ref, sched, sgn, F_hat)
        z0 = np.r_[X, xi]
        at = lambda t, z: lib.full_virtual_controls(X=z[:L.CMF_STATE.size], ref=advance_reference(ref, t),
                                                    sched=sched, sgn=sgn, F_hat=F_hat)
        now, fwd, bwd = at(0.0, z0), at(dt, _step(f, 0.0, z0, dt)), at(-dt, _step(f, 0.0, z0, -dt))
        fd_F = (fwd.F_star - bwd.F_star) / (2 * dt)
        # floor: F* per 10 ms, a rate that moves F* by 1e-6 of itself
        assert_close(fd_F, now.dF_star, rtol=1e-6, scale=np.abs(now.F_star) / T_SCALE + 1.0,
                     what=f"dF*/dt vs central difference at X={X}, ref={ref}")
        fd_e = (fwd.e - bwd.e) / (2 * dt)
        assert_close(fd_e, now.de, rtol=1e-6, scale=1e-3, what="de vs d/dt e")


def test_a_model_outside_strict_feedback_form_is_refused(monkeypatch):
    """The derivation checks the structure it relies on: a mechanics that reads the flows is refused.

    (The laws of step 3 need dF*/dt free of the controls: with an acceleration that depends
    on q_mA, derive() must stop with the strict-feedback message.)
    """
    import casadi as ca
    from birthsim_models import backstepping_full as bsf, control_model_full as cmf
    from birthsim_models._sym import ParamView, p_sym

    p = p_sym()
    syms = [ca.SX.sym(n, lay.size) for n, lay in (("X", L.CMF_STATE), ("U", L.CM_INPUT), ("ref", L.REF),
                                                  ("sched", L.SCHED), ("xi", L.XI))] + [ca.SX.sym("sgn", 2)]
    bsf.derive(*syms, ParamView(p))                                    # the real model: in the form
    rhs = cmf.rhs

    def leaky(X, U, P, sgn):
        Xdot = rhs(X, U, P, sgn)
        return ca.vertcat(Xdot[:2], Xdot[2:4] + 1e-3 * U[:2], Xdot[4:])   # accelerations reading the flows
    monkeypatch.setattr(cmf, "rhs", leaky)
    with pytest.raises(AssertionError, match="strict-feedback"):
        bsf.derive(*syms, ParamView(p))


def test_lyapunov_rate_is_the_claimed_one(lib, sampler):
    """The chain rule of V along the closed loop equals (b) of backstepping_full at random points.

    Both are generated expressions of the same quantities; they agree to rounding
    (1e-9 of the largest term, |de^T B de| + |z_F^T C_F z_F| + |z_K^T C_K z_K|).  With an
    external force F_hat in the model, (b) gains the power de^T F_hat (passivity).
    """
    for _ in range(200):
        X, ref, sched, xi, sgn, F_hat = _draw(sampler)
        out = lib.full_laws(X=X, ref=ref, sched=sched, xi=xi, sgn=sgn, F_hat=F_hat)
        assert_close(out.V_dot, out.V_dot_claimed, rtol=1e-9, scale=abs(out.V_dot_claimed) + 1e-6,
                     what=f"dV/dt at X={X}")


def test_lyapunov_function_decreases_along_closed_loop_trajectories(lib, sampler):
    """V(t) along the closed loop is non-increasing and its central difference is V_dot."""
    h = 1e-4
    for _ in range(5):
        X, ref, sched, xi, sgn, _ = _draw(sampler)
        ref[[L.REF["dK_pneud1"], L.REF["dK_pneud2"]]] = 0.0      # the stiffness references held
        F_hat = np.zeros(L.F_HAT.size)                          # no external force: no power put in
        f = _closed_loop(lib, ref, sched, sgn, F_hat)
        z, t, Vs = np.r_[X, xi], 0.0, []
        for _ in range(200):                                    # 20 ms
            o = lib.full_laws(X=z[:8], ref=advance_reference(ref, t), sched=sched, xi=z[8:], sgn=sgn, F_hat=F_hat)
            Vs.append((float(o.V), float(o.V_dot)))
            z, t = _step(f, t, z, h), t + h
        V, Vd = np.array(Vs).T
        assert np.all(np.diff(V) <= 1e-12 * V[0]), "V increased along the closed loop"
        fd = (V[2:] - V[:-2]) / (2 * h)
        assert_close(fd, Vd[1:-1], rtol=1e-3, scale=np.max(np.abs(Vd)), what="central difference of V")


# Poses of the deflection law: Table 4's reference and two more across the workspace
# (every loaded pose stays 20 mm inside the strokes), forces along x, y and both.
POSES = ((0.350, -0.005), (0.330, -0.060), (0.380, 0.000))
FORCES_N = (10.0, 25.0, 50.0)
# The law is exact at rest; the measured window (the last second of a 3 s plateau) holds
# the tail of the slowest closed-loop mode and the force loops' residual: measured at
# most 0.13 % of |K^-1 F| over the 27 plateaus below.  0.5 % leaves a margin of 4.
DEFLECTION_TOL = 5e-3


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("force", FORCES_N)
def test_deflection_law(lib, pose, force):
    """The plant at rest under F deflects by K_cart^-1 F (simulated, compiled, periods of 1500 N/m)."""
    x, y = pose
    sc = scenario.load("disturbance", ["duration=10", f"reference.x={x}", f"reference.y={y}", f"initial.x_c={x}",
                                       f"initial.y_c={y}", f"force.F_x={-force}", f"force.F_y={force}"])
    res = sim.simulate(lib, sc, "backstepping_full", progress=False)
    for e in metrics.stiffness(res):
        K = np.diag([e["K_set_x"], e["K_set_y"]])
        want = np.linalg.solve(K, [e["F_x"], e["F_y"]])
        got = 1e-3 * np.array([e["dx_mm"], e["dy_mm"]])
        assert np.linalg.norm(got - want) <= DEFLECTION_TOL * np.linalg.norm(want), (pose, force, e)


def test_infeasible_cartesian_request_is_refused_by_name(lib):
    """The full-model tuning refuses a stiffness faster than its force loop, naming the bound."""
    from birthsim.errors import InfeasibleGainsError
    sc = scenario.load("disturbance", ["duration=10", "schedule.K_cl=[40000.0, 2250.0, 3000.0, 1500.0, 2250.0, 3000.0]",
                                       "schedule.B_cl1=[2000.0, 250.0, 250.0, 500.0, 500.0, 500.0]",
                                       "schedule.B_cl2=[2000.0, 500.0, 500.0, 1000.0, 1000.0, 1000.0]"])
    with pytest.raises(InfeasibleGainsError, match="backstepping_full.*sqrt\\(lambda_max\\(K_cart\\)/M\\)"):
        sim.prepare(lib, sc, sc.p_ctl(), ["backstepping_full"])


# A full symmetric positive definite K_cart: anisotropic, coupled (eigenvalues 1219 and 3281 N/m).
K_FULL = {"K_clx": 2000.0, "K_cly": 2500.0, "K_clxy": 1000.0}


def _full_stiffness_scenario(tmp_path, extra=()):
    """The disturbance scenario with a constant schedule of K_FULL (a scenario file, as a user writes one)."""
    import re
    text = (scenario.SCENARIO_DIR / "disturbance.toml").read_text()
    block = ('[schedule]\ntype = "constant"\n' + "".join(f"{k} = {v}\n" for k, v in K_FULL.items())
             + "B_cl1 = 250.0\nB_cl2 = 500.0\n\n")
    text = re.sub(r"\[schedule\].*?(?=\n\[force\])", block, text, flags=re.S)
    path = tmp_path / "full_stiffness.toml"
    path.write_text(text)
    return scenario.load(path, ["duration=10", *extra])


def test_deflection_law_with_a_full_stiffness_matrix(lib, tmp_path):
    """K_cart with off-diagonal terms: the plant deflects by K_cart^-1 F, coupling the axes.

    Under F_x alone the deflection has a y part K_cart^-1[1, 0] F_x (here 40 % of the x part,
    K_clxy / K_cly); the same 0.5 % tolerance as the diagonal law.
    """
    sc = _full_stiffness_scenario(tmp_path, ["force.F_x=-30.0", "force.F_y=30.0"])
    res = sim.simulate(lib, sc, "backstepping_full", progress=False)
    K = np.array([[K_FULL["K_clx"], K_FULL["K_clxy"]], [K_FULL["K_clxy"], K_FULL["K_cly"]]])
    for e in metrics.stiffness(res):
        want = np.linalg.solve(K, [e["F_x"], e["F_y"]])
        got = 1e-3 * np.array([e["dx_mm"], e["dy_mm"]])
        assert np.linalg.norm(got - want) <= DEFLECTION_TOL * np.linalg.norm(want), e
        if e["direction"] == "x":
            assert abs(got[1]) > 0.3 * abs(got[0])          # the coupling shows: y moves under F_x alone


@pytest.mark.parametrize("controller", ["backstepping", "impedance"])
def test_the_paper_designs_refuse_an_off_diagonal_stiffness(lib, controller, tmp_path):
    """Eq. (67) takes diag(K_clx, K_cly): K_clxy != 0 is refused by name for the paper's designs."""
    from birthsim import feasibility
    from birthsim.errors import InfeasibleGainsError
    sc = _full_stiffness_scenario(tmp_path)
    with pytest.raises(InfeasibleGainsError, match=f"K_clxy = 1000 N/m, but the {controller} controller"):
        sim.prepare(lib, sc, sc.p_ctl(), [controller])
    sim.prepare(lib, sc, sc.p_ctl(), ["backstepping_full"])
    sched = L.SCHED.pack({**K_FULL, "B_cl1": 250.0, "B_cl2": 500.0})
    q = lib.ikm(pos=(0.35, -0.005))
    with pytest.raises(InfeasibleGainsError, match="bound: K_clxy = 0"):
        feasibility.check(lib, q, sched, controller=controller)
    feasibility.check(lib, q, sched, controller="backstepping_full")
    sched[L.SCHED["K_clxy"]] = 3000.0                            # det K_cart < 0: not positive definite
    with pytest.raises(InfeasibleGainsError, match=r"lambda_min\(K_cart\) >= M"):
        feasibility.check(lib, q, sched, controller="backstepping_full")


@pytest.mark.parametrize("change, bound", [
    ({"K_clx": 0.0, "K_cly": 0.0}, r"lambda_min\(K_cart\) >= M"),                  # no stiffness at all
    ({"K_clx": 2000.0, "K_cly": 2000.0, "K_clxy": 2000.0}, r"lambda_min\(K_cart\) >= M"),   # singular K_cart
    ({"B_cl1": 0.0}, r"lambda_min\(B_cart\) >= M"),                                   # no damping of joint 1
])
def test_singular_or_undamped_requests_are_refused(lib, change, bound):
    """The boundary cases of positive definiteness are refused, not run (they track by centimetres)."""
    from birthsim import feasibility
    from birthsim.errors import InfeasibleGainsError
    sched = L.SCHED.pack({"K_clx": 1500.0, "K_cly": 1500.0, "B_cl1": 250.0, "B_cl2": 500.0, "K_clxy": 0.0,
                          **change})
    with pytest.raises(InfeasibleGainsError, match=f"backstepping_full controller refuses.*{bound}"):
        feasibility.check(lib, lib.ikm(pos=(0.35, -0.005)), sched, controller="backstepping_full")
