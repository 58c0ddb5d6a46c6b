"""Acceptance 4 (a), (b), (d): energy, adiabatic chambers, Lyapunov decrease.

(a) Without friction, heat exchange and mass flow the plant is conservative: the
    plant_energy (kinetic + gravity + gas internal energy + atmosphere on the rods) is
    constant along plant_step_flows; with friction it decreases by the work of D (eq. 9).
(b) A sealed adiabatic chamber (h = 0, q_m = 0 in eq. 11) follows P V^gamma = const and
    T V^(gamma - 1) = const, V = V0 + S (l/2 +/- y).
(d) Along the control model (21) in closed loop with ``backstepping_laws``, each part of
    the Lyapunov function of section 5 decreases as eqs. (33), (38), (49), (54) state,
    and their sum V as eq. (56).
"""
from __future__ import annotations

import numpy as np
import pytest

from birthsim_models import params

from conftest import FD_STEP, advance_reference, assert_close, gain_vector, paper_geometry, rk4

H = 1e-4          # s, the plant step (NOTES 1: 0.1 ms fixed step)
T_END = 0.5       # s
# Unequal chamber pressures (Pa absolute), pistons mid-stroke and at rest: the gas springs
# set both pistons oscillating over a good part of their strokes without reaching the stops.
# The bristle states (layout state, zb1, zb2) are 0: eq. (9) is the plant's friction law here.
X0 = np.array([0.0, 0.0, 0.0, 0.0, 3.0e5, 1.5e5, 2.0e5, 4.0e5, 298.0, 298.0, 298.0, 298.0, 0.0, 0.0])

SEALED = {"h": 0.0}
FRICTIONLESS = {"h": 0.0, "F_c1": 0.0, "F_c2": 0.0, "F_v1": 0.0, "F_v2": 0.0}


def sealed_run(lib, overrides):
    """States at t = 0, H, ..., T_END under plant_step_flows with q_m = 0 and F_cart = 0."""
    p = params.pack(overrides)
    xs = [X0]
    for _ in range(round(T_END / H)):
        xs.append(lib.plant_step_flows(x=xs[-1], q_m=np.zeros(4), F_cart=np.zeros(2), h=H, p=p))
    return p, np.array(xs)


@pytest.fixture(scope="module")
def runs(lib):
    return {name: sealed_run(lib, ov) for name, ov in (("frictionless", FRICTIONLESS), ("friction", SEALED))}


def kinetic(lib, x, p):
    return 0.5 * x[2:4] @ lib.mass_matrix(q=x[:2], p=p) @ x[2:4]


def test_trajectories_stay_inside_the_strokes(lib, runs):
    """Premise of (a): no end-stop contact (its penalty spring is not part of plant_energy)."""
    for name, (p, xs) in runs.items():
        margins = np.array([lib.workspace_margins(q=x[:2], p=p) for x in xs[::50]])
        assert np.all(margins > 0), f"{name}: a piston reached its end stop"
        assert np.max(np.abs(xs[:, 2:4])) > 0.3, f"{name}: hardly any motion ({np.max(np.abs(xs[:, 2:4]))} m/s)"


def test_energy_is_conserved_without_friction_heat_and_flow(lib, runs):
    """|E(t) - E(0)| <= 1e-6 x max kinetic energy over 0.5 s (RK4, h = 0.1 ms; measured ~1e-8 J)."""
    p, xs = runs["frictionless"]
    E = np.array([lib.plant_energy(x=x, p=p) for x in xs])
    KE = max(kinetic(lib, x, p) for x in xs[::10])
    assert KE > 0.1, KE
    drift = np.max(np.abs(E - E[0]))
    assert drift <= 1e-6 * KE, f"energy drift {drift:.3e} J, max kinetic energy {KE:.3f} J"


def test_energy_decreases_by_the_friction_work(lib, runs):
    """With friction (eq. 9, smoothed sgn) E is non-increasing and E(0) - E(t) = int v . D(v) dt.

    The work is integrated with the trapezoidal rule on the 0.1 ms grid: 1 % tolerance.
    """
    p, xs = runs["friction"]
    E = np.array([lib.plant_energy(x=x, p=p) for x in xs])
    assert np.all(np.diff(E) <= 1e-9), f"energy rose by {np.max(np.diff(E)):.3e} J in one step"
    power = np.array([x[2:4] @ lib.friction(qdot=x[2:4], p=p) for x in xs])
    work = np.concatenate([[0.0], np.cumsum(H / 2 * (power[1:] + power[:-1]))])
    assert E[0] - E[-1] > 0.5, f"only {E[0] - E[-1]:.3f} J dissipated"
    assert_close(E[0] - E, work, rtol=0.01, scale=0.01 * work[-1], what="E(0) - E(t) vs friction work")


@pytest.mark.parametrize("run", ["frictionless", "friction"])
def test_sealed_adiabatic_chambers(lib, runs, run):
    """P V^gamma and T V^(gamma-1) constant per chamber (eq. 11 with q_m = 0, h = 0), to 1e-8
    relative (RK4 with h = 0.1 ms over 0.5 s; measured 3e-10).

    V_p = V0_p + S_p (l/2 + y), V_n = V0_n + S_n (l/2 - y) (thermo.py, NOTES 1 dead volumes).
    """
    p, xs = runs[run]
    P = params.as_dict(p)
    g = P["gamma"]
    y = xs[:, 0:2]
    V = np.column_stack([P[f"V0_{s}{c}"] + P[f"S_{s}{c}"] * (P[f"l{c}"] / 2 + sgn * y[:, c - 1])
                         for c in (1, 2) for s, sgn in (("p", 1), ("n", -1))])
    Pch, Tch = xs[:, 4:8], xs[:, 8:12]
    assert np.ptp(V, axis=0).min() > 0.1 * V.min(), "the volumes hardly change"
    for what, inv in (("P V^gamma", Pch * V**g), ("T V^(gamma-1)", Tch * V ** (g - 1))):
        assert_close(inv, np.broadcast_to(inv[0], inv.shape), rtol=1e-8, what=f"{run}: {what}")


# ----------------------------------------------------------------------------- (d)

def lyapunov_parts(z, xi, P):
    """V1..V4 of eqs. (32), (37), (48 with unit weights), (53).

    The paper's eq. (48) weights z5^2, z6^2, z7^2 by C5, C6, C7; with those weights (49)
    does not follow from (42), (46), (47).  With unit weights (as V1 of eq. 32) it does,
    and that is what ``backstepping_laws`` returns as V.
    """
    return np.array([(z[0] ** 2 + z[1] ** 2 + z[2] ** 2 + P["Ki3"] * xi[0] ** 2) / 2,
                     z[3] ** 2 / 2,
                     (z[4] ** 2 + z[5] ** 2 + z[6] ** 2 + P["Ki7"] * xi[1] ** 2) / 2,
                     z[7] ** 2 / 2])


def test_lyapunov_function_decreases_along_the_closed_loop(lib, sampler):
    """dV/dt by central differences along the closed loop = -sum C_i z_i^2 (eqs. 33, 38, 49, 54, 56).

    Closed loop: X' = control_model_rhs(X, u), u = backstepping_laws(X, ref(t), C, xi).u,
    xi' = (z3, z7) (controllers.py), references moving with their rates (eq. 22).  The
    Coulomb direction sgn is held at a random value in both (backstepping.py: it is not
    differentiated), so the statement is exact for the control model.  Time step
    eps^(1/3) x 10 ms.
    """
    P = params.as_dict(params.defaults())
    dt = FD_STEP * 1e-2
    for _ in range(20):
        X, ref, xi, sgn = sampler.X(), sampler.ref(), sampler.u(-0.5, 0.5, 2), sampler.u(-1, 1, 2)
        C = sampler.gains(np.array([ref[0], ref[4]]))

        def laws(Z):
            return lib.backstepping_laws(X=Z[:8], ref=advance_reference(ref, Z[10]), C=C, xi=Z[8:10], sgn=sgn)

        def closed_loop(Z):
            out = laws(Z)
            return np.concatenate([lib.control_model_rhs(X=Z[:8], u=out.u, sgn=sgn), out.z[[2, 6]], [1.0]])

        Z0 = np.concatenate([X, xi, [0.0]])
        now = laws(Z0)
        parts = lambda Z: lyapunov_parts(laws(Z).z, Z[8:10], P)
        assert_close(now.V, parts(Z0).sum(), rtol=1e-13, what="V = V1 + V2 + V3 + V4 (eq. 55)")
        dparts = (parts(rk4(closed_loop, Z0, dt)) - parts(rk4(closed_loop, Z0, -dt))) / (2 * dt)
        Cz2 = gain_vector(C) * now.z**2
        want = -np.array([Cz2[0:3].sum(), Cz2[3], Cz2[4:7].sum(), Cz2[7]])
        # floor: each part's own size per 10 ms, times the relative tolerance
        assert_close(dparts, want, rtol=1e-6, scale=parts(Z0) / 1e-2,
                     what=f"dV1..dV4/dt at X={X}, ref={ref}, C={C}, xi={xi}, sgn={sgn}")
        dV = (laws(rk4(closed_loop, Z0, dt)).V - laws(rk4(closed_loop, Z0, -dt)).V) / (2 * dt)
        assert dV < 0, f"dV/dt = {dV} >= 0"
        assert_close(dV, -Cz2.sum(), rtol=1e-6, scale=now.V / 1e-2, what="dV/dt (eq. 56)")


def test_plant_energy_is_the_stated_sum(lib, sampler):
    """plant_energy = 1/2 qdot^T M qdot (M of eq. 6) + M g y_c (eq. 3) + sum P V / (gamma - 1)
    + P_atm ((S_p1 - S_n1) y1 + (S_p2 - S_n2) y2) (the atmosphere on the rods, eq. 8)."""
    P = params.as_dict(params.defaults())
    for _ in range(50):
        x = sampler.x()
        q, qdot, Pch = x[:2], x[2:4], x[4:8]
        r4, r2, th1, _, _, c13, c5 = paper_geometry(q)
        M11 = P["M"] * r2**2 * r4 / (P["d3"] * P["d6"] ** 2 * c13 * c5)
        kinetic = 0.5 * (M11 * qdot[0] ** 2 + P["M"] * qdot[1] ** 2)
        gravity = P["M"] * P["g"] * (-r2 * np.cos(th1))
        V = [P[f"V0_{s}{c}"] + P[f"S_{s}{c}"] * (P[f"l{c}"] / 2 + sgn * q[c - 1])
             for c in (1, 2) for s, sgn in (("p", 1), ("n", -1))]
        gas = np.dot(Pch, V) / (P["gamma"] - 1)
        atm = P["P_atm"] * ((P["S_p1"] - P["S_n1"]) * q[0] + (P["S_p2"] - P["S_n2"]) * q[1])
        assert_close(lib.plant_energy(x=x), kinetic + gravity + gas + atm, rtol=1e-12,
                     scale=abs(kinetic) + abs(gravity) + gas + abs(atm), what=f"plant_energy at x={x}")


def test_forward_dynamics_solves_the_lagrangian_eq5(lib, sampler):
    """The plant's qddot (dynamics.forward_dynamics, point-mass form) satisfies eq. (5) written with
    the Lagrangian's own terms: M(q) qddot + C(q, qdot) + D(qdot) + G(q) = f_pneu + J^T F_cart
    (mass_matrix, coriolis, gravity, friction, f_pneu and jacobian as generated), to rounding
    relative to the largest force in the balance, over the workspace (end stops not touched)."""
    p = params.defaults()
    worst = 0.0
    for _ in range(300):
        x = sampler.x()
        x[:2] = sampler.q(inset=0.01)
        F_cart = sampler.u(-50.0, 50.0, 2)
        xdot = lib.plant_rhs_flows(x=x, q_m=sampler.u(-1e-3, 1e-3, 4), F_cart=F_cart, p=p)
        q, v, qdd = x[:2], x[2:4], xdot[2:4]
        fp = lib.f_pneu(P=x[4:8], p=p)
        F, F_ext = np.ravel(fp.F_pneu), np.ravel(fp.F_pext)
        terms = [lib.mass_matrix(q=q, p=p) @ qdd, lib.coriolis(q=q, qdot=v, p=p), lib.friction(qdot=v, p=p),
                 lib.gravity(q=q, p=p), -(F - F_ext), -lib.jacobian(q=q, p=p).T @ F_cart]
        residual = np.sum(terms, axis=0)
        scale = max(np.max(np.abs(t)) for t in terms)
        worst = max(worst, np.max(np.abs(residual)) / scale)
    assert worst <= 1e-12, worst
