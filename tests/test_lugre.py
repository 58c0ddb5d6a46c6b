"""The plant's LuGre friction option (parameter ``friction_lugre``; models/dynamics.py, models/plant.py).

LuGre: C. Canudas de Wit, H. Olsson, K. J. Astrom, P. Lischinsky, "A new model for control
of systems with friction", IEEE Trans. Automatic Control 40(3) (1995) 419-425; parameters
of NOTES 6.  Per piston, with the bristle deflection z (state zb_i):

    dz/dt = v - sigma0 |v| z / g(v),  g(v) = F_c + (F_s - F_c) exp(-(v / v_s)^2),
    F_f = sigma0 z + sigma1 dz/dt + sigma2 v,   sigma2 = F_v of eq. (9).

(a) Off (the default, eq. 9): the plant step is the previous one bit for bit (rebuilt here
    from the model's eq. 9 pieces and compared in CasADi's evaluator; the compiled step
    to round-off), the bristles stay exactly 0 and are not read.
(b) Stiction: a slowly ramped joint force on a piston at rest (chambers sealed at
    atmospheric pressure, gravity balanced) leaves it in pre-sliding (the bristles' own
    deflection, some 100 um) until the force reaches F_s, then it breaks away; under eq. (9)
    it creeps at v_sgn atanh(F / F_c) at any force.
(c) Stick-slip: a compliant drive (a constant mass flow into one chamber, the other
    sealed: a gas spring wound up at constant rate) gives alternating stick and slip phases
    under LuGre, a steady creep under eq. (9).
(d) Steady sliding: the bristles settle at z_ss = g(v) sgn(v) / sigma0, where the force is
    g(v) sgn(v) + sigma2 v; the bristle update is the exact solution (composition over
    steps, the v -> 0 limit), and the plant's acceleration carries this force.
(e) The closed loop with LuGre through the scenario override: compiled and CasADi paths
    agree, the bristles stay within their steady range (the compiled-vs-symbolic
    comparison of every plant function under LuGre is in test_compiled_vs_symbolic.py,
    the Jacobians in test_derivatives.py).
(s) Stability of the split step (models/plant.py split_step): at the scenarios' smallest
    effective mass M11 the step decays wherever the exact flow does; at the workspace's
    corner (M11 = 0.022 kg) it is unstable, as documented.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from birthsim import scenario, sim
from birthsim_models import dynamics, params, thermo
from birthsim_models import layout as L
from birthsim_models._sym import ParamView, p_sym
from birthsim_models.plant import rk4_step

from conftest import Sampler, assert_close, lugre_params, perturbed_params

H = 1e-4                      # s, the plant step (NOTES 1)


def stribeck(v, P, i):
    """g_i(v) of LuGre, numpy."""
    return P[f"F_c{i}"] + (P[f"F_s{i}"] - P[f"F_c{i}"]) * np.exp(-(v / P["v_s"]) ** 2)


def transitions(v, stick=1e-3, slip=1e-2):
    """Phases of |v| with hysteresis: stick below ``stick``, slip above ``slip`` (m/s); (count of changes, phases)."""
    phase, seq = None, []
    for a in np.abs(v):
        new = "stick" if a < stick else "slip" if a > slip else phase
        if new != phase:
            phase = new
            seq.append(new)
    return len(seq) - 1, seq


def at_rest(p, P_p=(1e5, 1e5), preload2=0.0):
    """Both pistons mid-stroke at rest, 298 K, chamber pressures with no net pneumatic force
    (P_n from P_p: P_p S_p - P_n S_n = P_atm (S_p - S_n)), plus ``preload2`` N on piston 2."""
    P = params.as_dict(p)
    x = np.zeros(L.STATE.size)
    x[L.STATE["T"]] = 298.0
    for c, Pp in zip("12", P_p, strict=True):
        x[L.STATE[f"P_p{c}"]] = Pp
        x[L.STATE[f"P_n{c}"]] = (Pp * P["S_p" + c] - P["P_atm"] * (P["S_p" + c] - P["S_n" + c])) / P["S_n" + c]
    x[L.STATE["P_p2"]] += preload2 / P["S_p2"]
    return x


def joint_force(lib, x, p, f_joint):
    """F_cart giving the joint forces G(q) + f_joint at the state's position (gravity balanced)."""
    q = x[L.STATE["q"]]
    return np.linalg.solve(lib.jacobian(q=q, p=p).T, lib.gravity(q=q, p=p) + f_joint)


# ----------------------------------------------------------------------------- parameters

def test_parameter_table():
    """friction_lugre is a switch (0 or 1), off by default; the LuGre entries are NOTES 6's estimates;
    F_s >= F_c and F_c > 0 are required only when LuGre is on (eq. 9 sweeps draw F_c beyond F_s)."""
    P = params.as_dict(params.defaults())
    assert P["friction_lugre"] == 0.0
    assert (P["F_s1"], P["F_s2"], P["v_s"], P["sigma0"], P["sigma1"]) == (20.0, 20.0, 0.01, 2e5, 1000.0)
    for n in ("F_s1", "F_s2", "v_s", "sigma0", "sigma1"):
        assert params.lookup(n).source == "NOTES 6 [est]", n
    assert params.lookup("sigma1").lo <= 600.0 and params.lookup("sigma1").hi >= 1300.0
    for bad in (0.5, 2.0, -1.0):
        with pytest.raises(params.ParameterError, match="friction_lugre"):
            params.pack({"friction_lugre": bad})
    params.pack({"friction_lugre": 0.0, "F_c2": 22.5})              # eq. (9): F_s not read
    params.pack({"friction_lugre": 0.0, "F_c1": 0.0})
    with pytest.raises(params.ParameterError, match="F_s2 = 20 N must be at least F_c2 = 22.5 N"):
        params.pack({"friction_lugre": 1.0, "F_c2": 22.5})
    with pytest.raises(params.ParameterError, match="F_c1 = 0 N must be positive"):
        params.pack({"friction_lugre": 1.0, "F_c1": 0.0})
    params.pack({"friction_lugre": 1.0, "F_c2": 20.0})              # F_s = F_c: no Stribeck peak, allowed


def test_switch_through_scenario_override():
    """``--set params.friction_lugre=1`` (or a scenario's [params]) selects LuGre for the plant only."""
    sc = scenario.load("tracking", ["params.friction_lugre=1"])
    assert params.as_dict(sc.p_plant())["friction_lugre"] == 1.0
    assert params.as_dict(sc.p_ctl())["friction_lugre"] == 0.0
    with pytest.raises(scenario.ScenarioError, match="friction_lugre.*switch: one of 0, 1"):
        scenario.load("tracking", ["params.friction_lugre=0.5"])


# ----------------------------------------------------------------------------- (a)

def _previous_plant_step_flows():
    """The plant step before the LuGre option: 12 states, eq. (9) friction, one RK4 step,
    built as the registry built it (an MX RK4 graph calling the SX right-hand side), with
    eq. (5) solved as the plant solves it now (dynamics.forward_dynamics; the option is what
    is compared here, tests/test_physics.py holds that solve to the Lagrangian's terms)."""
    p = p_sym()
    P = ParamView(p)
    x, qm, F = ca.SX.sym("x", 12), ca.SX.sym("q_m", 4), ca.SX.sym("F_cart", 2)
    q, qdot, Pch, Tch = x[0:2], x[2:4], x[4:8], x[8:12]
    f_joint = dynamics.f_pneu(Pch, P) + dynamics.end_stop_forces(q, qdot, P) - dynamics.friction(qdot, P)
    qddot = dynamics.forward_dynamics(q, qdot, f_joint, P, F)
    V, dV, S = thermo.chamber_geometry(q, qdot, P)
    rates = [thermo.chamber_rates(Pch[i], Tch[i], V[i], dV[i], S[i], qm[i], P) for i in range(4)]
    f = ca.Function("old_rhs", [x, qm, F, p], [ca.vertcat(qdot, qddot, *[r[0] for r in rates],
                                                          *[r[1] for r in rates])], {"cse": True})
    X, W, FF, h, pp = (ca.MX.sym(n, k) for n, k in (("x", 12), ("q_m", 4), ("F_cart", 2), ("h", 1),
                                                    ("p", params.N_PARAMS)))
    return ca.Function("old_step", [X, W, FF, h, pp], [rk4_step(lambda xx: f(xx, W, FF, pp), X, h)])


def test_off_is_the_previous_plant_bit_for_bit(lib, sym, rng):
    """friction_lugre = 0: 200 steps of plant_step_flows from random states (random bristle
    values too) equal the previous plant's bit for bit in CasADi's evaluator, the compiled
    step to 1e-12; the bristles come out as they went in (0 stays 0) and are not read."""
    old = _previous_plant_step_flows()
    for k in range(4):
        p = params.defaults() if k % 2 == 0 else perturbed_params(rng)
        s = Sampler(lib, rng, p)
        x0 = s.x()
        x0[L.STATE["qdot"]] *= 0.1
        qm, F = s.chamber_flows() * 0.1, s.u(-20, 20, 2)
        zb0 = x0[L.STATE["zb"]].copy()
        x_old, x_sym, x_lib, x_lib0 = x0[:12], x0.copy(), x0.copy(), x0.copy()
        x_lib0[L.STATE["zb"]] = 0.0
        for _ in range(200):
            x_old = np.asarray(old(x_old, qm, F, H, p), float).ravel()
            x_sym = np.asarray(sym.plant_step_flows(x=x_sym, q_m=qm, F_cart=F, h=H, p=p), float)
            x_lib = lib.plant_step_flows(x=x_lib, q_m=qm, F_cart=F, h=H, p=p)
            x_lib0 = lib.plant_step_flows(x=x_lib0, q_m=qm, F_cart=F, h=H, p=p)
        assert x_sym[:12].tobytes() == x_old.tobytes(), np.max(np.abs(x_sym[:12] - x_old))
        assert np.array_equal(x_sym[L.STATE["zb"]], zb0) and np.array_equal(x_lib[L.STATE["zb"]], zb0)
        assert np.all(x_lib0[L.STATE["zb"]] == 0.0)
        assert x_lib[:12].tobytes() == x_lib0[:12].tobytes()          # the bristles are not read
        assert_close(x_lib[:12], x_old, rtol=1e-12, scale=np.abs(x_old), what="compiled step vs previous plant")


def test_off_closed_loop_keeps_the_bristles_at_zero(lib):
    """The C driver's closed loop under eq. (9): zb1 = zb2 = 0 in every logged row."""
    r = sim.simulate(lib, scenario.load("disturbance", ["duration=1.0", "settle=0.1"]), "backstepping",
                     progress=False)
    assert np.all(r.state("zb") == 0.0) and np.all(r.x_final[L.STATE["zb"]] == 0.0)
    assert np.ptp(r.state("y2")) > 1e-3                                 # the pistons did move


# ----------------------------------------------------------------------------- (b)

def ramp(lib, lugre, rate, duration, **overrides):
    """Joint force on piston 2 ramped at ``rate`` N/s from rest, gravity balanced, chambers sealed
    at atmospheric pressure (no net pneumatic force); (force at each step end, states)."""
    p = params.pack({"friction_lugre": float(lugre), **overrides})
    x = at_rest(p)
    forces, xs = [], []
    for k in range(int(round(duration / H))):
        F = joint_force(lib, x, p, np.array([0.0, rate * (k + 0.5) * H]))
        x = lib.plant_step_flows(x=x, q_m=np.zeros(4), F_cart=F, h=H, p=p)
        forces.append(rate * (k + 1) * H)
        xs.append(x)
    return np.array(forces), np.array(xs), params.as_dict(p)


@pytest.mark.parametrize("F_s", [20.0, 25.0])
def test_stiction_and_breakaway(lib, F_s):
    """LuGre, ramp 10 N/s: below 0.75 F_s the piston is in pre-sliding, within 5 % of the
    quasi-static law y = -(F_s / sigma0) ln(1 - F / F_s) (the bristles near rest, g = F_s),
    at most 2 F_s / sigma0 (0.2-0.25 mm); it breaks away (|v| > 5 mm/s) at 0.97-1.05 F_s
    (measured 1.012 and 0.999).  Piston 1, balanced, does not move."""
    F, X, P = ramp(lib, 1, 10.0, 1.2 * F_s / 10.0, F_s2=F_s)
    y, v = X[:, L.STATE["y2"]], X[:, L.STATE["v2"]]
    pre = F <= 0.75 * F_s
    assert np.max(np.abs(y[pre])) <= 2 * F_s / P["sigma0"], np.max(np.abs(y[pre]))
    mid = (F >= 0.25 * F_s) & pre
    quasi_static = -(F_s / P["sigma0"]) * np.log(1 - F[mid] / F_s)
    assert_close(y[mid], quasi_static, rtol=0.05, what="pre-sliding displacement")
    broke = np.flatnonzero(np.abs(v) > 5e-3)
    assert broke.size, "no breakaway"
    assert 0.97 * F_s <= F[broke[0]] <= 1.05 * F_s, F[broke[0]]
    assert np.ptp(y) > 5e-3                                             # then it slides (mm)
    assert np.max(np.abs(X[:, L.STATE["y1"]])) < 1e-9


def test_eq9_creeps_at_any_force(lib):
    """Eq. (9), same ramp: the piston creeps at about v_sgn atanh(F / F_c) (quasi-static creep,
    within 8 %) from the smallest force on, and is past 5 mm/s before F_s."""
    F, X, P = ramp(lib, 0, 10.0, 2.0)
    y, v = X[:, L.STATE["y2"]], X[:, L.STATE["v2"]]
    for f in (0.1, 0.25, 0.5):
        i = np.searchsorted(F, f * P["F_c2"])
        assert_close(v[i], P["v_sgn"] * np.arctanh(f), rtol=0.08, what=f"creep speed at {f} F_c")
    i = np.searchsorted(F, 0.75 * P["F_s2"])
    assert y[i] > 5 * 2 * P["F_s2"] / P["sigma0"], y[i]                 # > 1 mm where LuGre holds < 0.2 mm
    assert np.max(np.abs(v[F < P["F_s2"]])) > 5e-3


# ----------------------------------------------------------------------------- (c)

def pneumatic_drive(lib, lugre, q_in=2e-5, duration=3.0):
    """Piston 2 from rest, 15 N of net pneumatic force at start (2 bar chambers), a constant
    mass flow q_in (kg/s) into chamber P2, the other chambers sealed, gravity balanced."""
    p = params.pack({"friction_lugre": float(lugre)})
    x = at_rest(p, (2e5, 2e5), preload2=15.0)
    F = joint_force(lib, x, p, np.zeros(2))
    qm = np.array([0.0, 0.0, q_in, 0.0])
    xs = []
    for _ in range(int(round(duration / H))):
        x = lib.plant_step_flows(x=x, q_m=qm, F_cart=F, h=H, p=p)
        xs.append(x)
    return np.array(xs)


def test_stick_slip_under_a_compliant_drive(lib):
    """The gas spring wound up by a constant inflow: under LuGre at least 3 stick -> slip -> stick
    cycles in 3 s (stick |v| < 1 mm/s, slip |v| > 10 mm/s; measured 5), the piston standing
    still for most of the time and advancing by jumps; under eq. (9) one steady creep (no
    transition after it starts), at the same mean speed within 15 %."""
    lug, c9 = pneumatic_drive(lib, 1), pneumatic_drive(lib, 0)
    v_l, v_c = lug[:, L.STATE["v2"]], c9[:, L.STATE["v2"]]
    n, seq = transitions(v_l)
    assert seq[0] == "stick" and n >= 6, (n, seq)
    assert np.mean(np.abs(v_l) < 1e-3) > 0.5                            # mostly stuck
    assert np.max(v_l) > 0.03                                           # slips of several cm/s
    n9, seq9 = transitions(v_c)
    assert n9 <= 1 and np.max(v_c) < 0.0125, (n9, seq9, np.max(v_c))
    d_l, d_c = lug[-1, L.STATE["y2"]], c9[-1, L.STATE["y2"]]
    assert d_c > 0.01 and abs(d_l - d_c) < 0.15 * d_c, (d_l, d_c)


# ----------------------------------------------------------------------------- (d)

SPEEDS = np.array([1e-3, 1e-2, 0.05, 0.5])        # m/s: below, at, above v_s = 10 mm/s


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_steady_sliding_force(lib, sign):
    """After a long time at constant v the bristles are at z_ss = g(v) sgn(v) / sigma0 (the exact
    update over 100 s), their rate is 0 and the force is g(v) sgn(v) + sigma2 v (sigma2 = F_v);
    well above v_s this is eq. (9)'s force (the tanh at v >> v_sgn)."""
    p = lugre_params(F_s1=22.0, F_c2=12.0, F_v2=80.0)      # distinct per cylinder: no swap goes unseen
    P = params.as_dict(p)
    for v in sign * SPEEDS:
        qdot = np.array([v, v])
        z = lib.lugre_bristle_update(qdot=qdot, zb=np.zeros(2), h=100.0, p=p)
        g = np.array([stribeck(v, P, 1), stribeck(v, P, 2)])
        assert_close(z, g * np.sign(v) / P["sigma0"], rtol=1e-13, what=f"z_ss at v = {v}")
        out = lib.lugre_friction(qdot=qdot, zb=z, p=p)
        assert_close(out.zb_dot, np.zeros(2), rtol=1e-12, scale=abs(v), what="bristle rate at z_ss")
        want = g * np.sign(v) + np.array([P["F_v1"], P["F_v2"]]) * v
        assert_close(out.F_f, want, rtol=1e-12, what=f"steady LuGre force at v = {v}")
    eq9 = lib.friction(qdot=np.array([0.5, 0.5]) * sign, p=p)
    assert_close(lib.lugre_friction(qdot=np.array([0.5, 0.5]) * sign,
                                    zb=lib.lugre_bristle_update(qdot=np.array([0.5, 0.5]) * sign,
                                                                zb=np.zeros(2), h=100.0, p=p), p=p).F_f,
                 eq9, rtol=1e-12, what="LuGre = eq. (9) at 0.5 m/s")


def test_bristle_update_is_the_exact_solution(lib, rng):
    """n updates of h equal one of n h and z_ss + (z0 - z_ss) exp(-sigma0 |v| n h / g(v)) (NOTES 6),
    for speeds from 0 (z unchanged) through 1e-12 m/s (the series branch, z0 + v h) to 1 m/s."""
    p = lugre_params()
    P = params.as_dict(p)
    for v in (0.0, 1e-12, -1e-9, 3e-6, -2e-4, 1e-2, -0.3, 1.0):
        qdot = np.array([v, -v])
        z0 = rng.uniform(-1, 1, 2) * P["F_s1"] / P["sigma0"]
        z = z0.copy()
        for _ in range(50):
            z = lib.lugre_bristle_update(qdot=qdot, zb=z, h=H, p=p)
        g = np.array([stribeck(v, P, 1), stribeck(v, P, 2)])
        a = P["sigma0"] * np.abs(qdot) / g
        s = a * 50 * H
        # z_ss (1 - e^-s) written as v t (1 - e^-s) / s, finite at v = 0
        phi = np.where(s > 0, -np.expm1(-s) / np.where(s > 0, s, 1.0), 1.0)
        want = z0 * np.exp(-s) + qdot * 50 * H * phi
        scale = P["F_s1"] / P["sigma0"]
        assert_close(z, want, rtol=1e-12, scale=scale, what=f"50 updates at v = {v}")
        one = lib.lugre_bristle_update(qdot=qdot, zb=z0, h=50 * H, p=p)
        assert_close(one, want, rtol=1e-13, scale=scale, what=f"one update of 50 h at v = {v}")
    # the two branches of (1 - e^-s)/s meet: s just below and above 1e-4
    v_edge = 1e-4 * P["F_s1"] / (P["sigma0"] * H)                       # s = 1e-4 for cylinder 1 at rest
    zs = [lib.lugre_bristle_update(qdot=np.array([v_edge * f, 0.0]), zb=np.zeros(2), h=H, p=p)[0]
          for f in (1 - 1e-9, 1 + 1e-9)]
    assert_close(zs[1], zs[0], rtol=1e-8, what="phi1 branches at s = 1e-4")


def test_plant_acceleration_carries_the_lugre_force(lib, sampler):
    """plant_rhs_flows under LuGre at (v, z): the friction force read back from eq. (5)
    (f_pneu + J^T F - C - G - M qddot) is sigma0 z + sigma1 dz/dt + sigma2 v, and the bristle
    rates are LuGre's; at z_ss it is g(v) sgn(v) + sigma2 v."""
    p = lugre_params()
    P = params.as_dict(p)
    for k in range(20):
        x = Sampler(lib, sampler.rng, p).x()
        q, qdot = x[L.STATE["q"]], x[L.STATE["qdot"]]
        if k % 2:
            x[L.STATE["zb"]] = lib.lugre_bristle_update(qdot=qdot, zb=np.zeros(2), h=10.0, p=p)
        F = sampler.u(-30, 30, 2)
        xdot = lib.plant_rhs_flows(x=x, q_m=np.zeros(4), F_cart=F, p=p)
        pn = lib.f_pneu(P=x[L.STATE["P"]], p=p)
        terms = [pn.F_pneu, -pn.F_pext, lib.jacobian(q=q, p=p).T @ F, -lib.coriolis(q=q, qdot=qdot, p=p),
                 -lib.gravity(q=q, p=p), -lib.mass_matrix(q=q, p=p) @ xdot[L.STATE["qdot"]]]
        F_f = sum(terms)
        lug = lib.lugre_friction(qdot=qdot, zb=x[L.STATE["zb"]], p=p)
        scale = sum(np.abs(t) for t in terms)
        assert_close(F_f, lug.F_f, rtol=1e-10, scale=scale, what=f"friction in eq. (5) at x={x}")
        assert_close(xdot[L.STATE["zb"]], lug.zb_dot, rtol=1e-14, what="bristle rates in plant_rhs_flows")
        if k % 2:
            g = np.array([stribeck(qdot[0], P, 1), stribeck(qdot[1], P, 2)])
            assert_close(F_f, g * np.sign(qdot) + np.array([P["F_v1"], P["F_v2"]]) * qdot, rtol=1e-10,
                         scale=scale, what="steady sliding force in eq. (5)")


# ----------------------------------------------------------------------------- (e)

LUGRE_SET = ["params.friction_lugre=1", "duration=0.5", "settle=0.1"]


@pytest.mark.parametrize("controller", sim.CONTROLLERS)
def test_closed_loop_with_lugre(lib, sym, controller):
    """The tracking scenario with the plant on LuGre (``--set params.friction_lugre=1``): the C
    driver and the CasADi path agree (1e-9 relative, as for eq. 9), the bristles move and stay
    within their steady range |zb| <= F_s / sigma0, the plant differs from eq. (9)'s."""
    sc = scenario.load("tracking", LUGRE_SET)
    a = sim.simulate(lib, sc, controller, progress=False)
    b = sim.simulate(sym, sc, controller, progress=False)
    xa, xb = a.cols("x"), b.cols("x")
    scale = np.maximum(np.abs(xa), np.r_[[1e-3] * 12, [1e-6] * 2])
    assert np.max(np.abs(xa - xb) / scale) < 1e-9
    P = params.as_dict(sc.p_plant())
    zb = a.state("zb")
    assert np.max(np.abs(zb)) > 0.5 * P["F_s2"] / P["sigma0"]
    assert np.max(np.abs(zb)) <= P["F_s2"] / P["sigma0"] * (1 + 1e-12)
    c9 = sim.simulate(lib, scenario.load("tracking", LUGRE_SET[1:]), controller, progress=False)
    assert not np.array_equal(c9.state("q"), a.state("q"))


# ----------------------------------------------------------------------------- stability of the split step

# The smallest M11(q) along the scenarios (tracking, disturbance, circle; every controller, LuGre on):
# 0.695 kg at this q (m); M22 = M = 2 kg everywhere.  At the workspace's edge y2 -> -l2/2 M11 falls to 0.022 kg.
Q_SCENARIO_MIN_M11 = np.array([-0.00572582, 0.03117788])
Q_WORKSPACE_CORNER = np.array([-0.025, -0.2])


@pytest.fixture(scope="module")
def step_jacobians(lib):
    """d x_next / d x of plant_step_flows (RK4 step h) and d xdot / d x of plant_rhs_flows (CasADi)."""
    from birthsim import symbolic

    fns = symbolic.functions(lib.manifest)
    x, qm, F, p = (ca.MX.sym(n, k) for n, k in (("x", L.STATE.size), ("q_m", 4), ("F", 2), ("p", params.N_PARAMS)))
    step = ca.Function("Jd", [x, qm, F, p], [ca.jacobian(fns["plant_step_flows"](x, qm, F, H, p), x)])
    rhs = ca.Function("Jc", [x, qm, F, p], [ca.jacobian(fns["plant_rhs_flows"](x, qm, F, p), x)])
    return step, rhs


def _radii(step_jacobians, q, v, z_of_ss):
    """Per cylinder: spectral radius of the (v_i, zb_i) block of the step's Jacobian, and exp(h max Re lambda)
    of the same block of the vector field's (the radius the exact flow over h has)."""
    p = lugre_params()
    P = params.as_dict(p)
    x = np.zeros(L.STATE.size)
    x[L.STATE["q"]], x[L.STATE["qdot"]], x[L.STATE["P"]], x[L.STATE["T"]] = q, v, 3e5, 298.0
    x[L.STATE["zb"]] = [z_of_ss * stribeck(v, P, i) * (np.sign(v) if v else 1.0) / P["sigma0"] for i in (1, 2)]
    Jd, Jc = (np.array(f(x, np.zeros(4), np.zeros(2), p)) for f in step_jacobians)
    out = []
    for i in range(2):
        ix = np.ix_([L.STATE["qdot"].start + i, L.STATE["zb"].start + i], [L.STATE["qdot"].start + i,
                                                                          L.STATE["zb"].start + i])
        out.append((np.max(np.abs(np.linalg.eigvals(Jd[ix]))), np.exp(H * np.max(np.linalg.eigvals(Jc[ix]).real))))
    return out


@pytest.mark.parametrize("v", [0.0, 1e-3, 0.01, 0.1, 0.47])
@pytest.mark.parametrize("z_of_ss", [0.0, 0.9, 1.0, -1.0])
def test_split_step_is_stable_along_the_scenarios(lib, step_jacobians, v, z_of_ss):
    """At the scenarios' smallest M11 (0.695 kg) and M22 = 2 kg, at rest, in the Stribeck range,
    sliding and in a reversal (z = -z_ss) up to the scenarios' top speed 0.47 m/s: wherever the
    exact flow over h decays (exp(h lambda) < 1) the step does, and its per-step exponent
    ln(radius) is the flow's to 5e-3 (3e-2 at v = 0 exactly, where |v| has no derivative;
    measured 3.4e-3 and 2.3e-2).  The flow itself grows where steady sliding is unstable
    (negative Stribeck slope, v ~ v_s, z near z_ss)."""
    for rho_step, rho_flow in _radii(step_jacobians, Q_SCENARIO_MIN_M11, v, z_of_ss):
        if rho_flow < 1.0:
            assert rho_step < 1.0, (rho_step, rho_flow)
        assert abs(np.log(rho_step / rho_flow)) < (5e-3 if v else 3e-2), (rho_step, rho_flow)


def test_split_step_limit_at_the_workspace_corner(lib, step_jacobians):
    """Where M11 = 0.022 kg (y2 -> -l2/2) the explicit sigma1 damping, h (sigma1 + F_v) / M11 = 4.8,
    is beyond RK4's 2.8: the step is unstable at rest there (plant.split_step says so); piston 2 is not."""
    (rho1, flow1), (rho2, flow2) = _radii(step_jacobians, Q_WORKSPACE_CORNER, 0.0, 0.0)
    assert rho1 > 2.0 and flow1 < 1.0 and rho2 < 1.0, (rho1, flow1, rho2)
    assert np.asarray(lib.mass_matrix(q=Q_WORKSPACE_CORNER))[0, 0] < 0.025
