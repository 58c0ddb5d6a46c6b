"""The plant and the control model built from robot files (``models/robot_plant.py``; issue 24, sections 2, 4).

- BirthSIM (``robots/birthsim.toml``): the plant's state derivative (with the valve map and for given flows),
  its energy, the split RK4 step, the IMEX matrices and step, and the full control model's functions equal
  today's ``models/plant.py``, ``models/control_model_full.py`` at 300 seeded states inside the model's domain,
  both friction laws (fixed and by the switch), to 1e-12; the paper's control model (``control_model.py``):
  its chambers (F, K rows) equal the file's without dead volume, its mechanics (17)-(18) differ (measured);
- the 1-DOF bench (``robots/cylinder_1dof.toml``), chambers closed: the eigenvalues of the linearized plant
  and a free oscillation's period against K = k (P_p S_p^2 / V_p + P_n S_n^2 / V_n), omega^2 = K / M
  (k = gamma: closed adiabatic chambers) within 0.5 % at five piston positions;
- the plant's and the control model's Jacobians against central differences (three robots);
- the arm (``robots/arm_3link.toml``): the rhs with its maps is finite; valves shut, no friction, no heat
  exchange: over 10 s the energy drifts by less than 1e-8 of itself, and the drift shrinks with RK4's step as
  h^4 to h^5 (so it is the integrator's, not a term of the field);
- the power balance: dE/dt along the plant = enthalpy of the flows + heat (eq. 11) - friction + the task
  force's power, and each chamber's mass changes by its flow, three robots, both friction laws, to 1e-12;
- the control model is the plant under its assumptions (one temperature, k = gamma, no heat exchange), three
  robots, to 1e-12;
- the named functions (robot_plant.functions): BirthSIM's plant_step and plant_step_imex (flows held from the
  step's start) equal today's composition to 1e-12; spools follow a held set-point exactly;
- spool lag (exact update, spool states), a 5/3 valve; the parameter names.

``python tests/test_robot_plant.py`` prints the measured differences.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from birthsim_codegen import robot_file
from birthsim_models import robot_plant as RP
from conftest import casadi_rows

N_STATES = 300
SEED = 2025
TOL_TODAY = 1e-12        # issue 24 section 4: BirthSIM's generated functions equal today's to 1e-12
TOL_FREQ = 5e-3          # issue 24 section 4: stiffness and natural frequency within 0.5 %
FD_STEP = np.finfo(float).eps ** (1 / 3)
TOL_FD = 1e-7            # central differences at eps^(1/3) x each state's scale: truncation + rounding ~ 1e-9
#                          of the row's largest scaled entry (measured: at most 2.1e-9, the arm)


def compare(new, ref, tol, matrix=False):
    """(max abs, max rel) of new - ref; asserts |new - ref| <= tol (|ref| + scale), scale each element's own
    range (its largest |ref| over the points): a state vector mixes units (m/s^2 beside Pa/s), so no element is
    judged on another's size.  ``matrix``: the scale is also the matrix's largest entry at that point
    (tests/test_robot_mechanics.py's rule): BirthSIM's M_y is diagonal, so the coupling entries of the IMEX
    matrices are rounding (1e-18 beside 1) in today's model as in this one."""
    new, ref = np.asarray(new, float), np.asarray(ref, float)
    assert new.shape == ref.shape, (new.shape, ref.shape)
    assert np.all(np.isfinite(new)) and np.all(np.isfinite(ref))
    scale = np.abs(ref).max(axis=0, keepdims=True)
    if matrix:
        a = np.abs(ref).reshape(ref.shape[0], -1)
        scale = np.maximum(scale, a.max(axis=1).reshape((-1,) + (1,) * (ref.ndim - 1)))
    err = np.abs(new - ref)
    rel = err / np.maximum(np.abs(ref) + scale, 1e-300)
    assert np.all(err <= tol * (np.abs(ref) + scale)), f"max abs {err.max():.3g}, max rel {rel.max():.3g} > {tol:g}"
    return float(err.max()), float(rel.max())


_batch = casadi_rows


_maps = robot_file.valve_tables


def _plant(name, **kw):
    r = robot_file.load(name)
    return RP.build(r, maps=_maps(r, name), **kw), r


def _states(pl, rng, N):
    """Seeded states inside the model's domain: pistons within 0.95 of the half stroke, |v| <= 0.5 m/s,
    pressures between the atmosphere and the supply, 270-330 K, bristles within the steady deflection."""
    n = pl.n
    half = 0.95 * np.array([c["stroke"] / 2 for c in pl.robot.cylinders.values()])
    cols = [rng.uniform(-half, half, (N, n)), rng.uniform(-0.5, 0.5, (N, n)), rng.uniform(1.2e5, 6.8e5, (N, 2 * n)),
            rng.uniform(270.0, 330.0, (N, 2 * n)), rng.uniform(-1e-4, 1e-4, (N, n))]
    ns = pl.state.size - sum(c.shape[1] for c in cols)
    if ns:
        cols.append(rng.uniform(0.0, 10.0, (N, ns)))
    return np.hstack(cols)


# ----------------------------------------------------------------------------- BirthSIM against today
def _today():
    from birthsim_models import dynamics, params, plant, valve
    from birthsim_models._sym import ParamView
    return dynamics, params, plant, valve, ParamView


def birthsim_measure(N=N_STATES):
    dynamics, params, plant, valve, ParamView = _today()
    from birthsim_models import control_model as cm0
    from birthsim_models import control_model_full as cmf
    from birthsim_models import layout
    pl, r = _plant("birthsim")
    vec = next(iter(_maps(r, "birthsim").values()))
    lk = valve.Lookup.baked(vec)
    x, u, F, qm = ca.SX.sym("x", 14), ca.SX.sym("u", 4), ca.SX.sym("F", 2), ca.SX.sym("qm", 4)
    sw = ca.SX.sym("sw")                                   # the friction switch, both models
    p0 = ca.DM(params.defaults())
    P0 = ParamView(ca.vertcat(p0[:params.INDEX["friction_lugre"]], sw, p0[params.INDEX["friction_lugre"] + 1:]))
    idx = pl.params().index
    p1 = [ca.SX(v) for v in pl.params().defaults()]
    for c in pl.cylinders:
        p1[idx[f"friction_lugre_{c}"]] = sw
    P1 = pl.params(ca.vertcat(*p1))
    qdot, zb = layout.STATE["qdot"], layout.STATE["zb"]
    h_rk, h_imex = 1e-4, 1e-3
    outs_new, outs_ref = [], []
    for law in ("eq9", "lugre", None):
        # the plant's derivative with the map, and for given flows
        outs_ref += [plant.rhs_flows(x, plant.valve_flows(lk, u, x[4:8], [], P0), F, P0, law=law),
                     plant.rhs_flows(x, qm, F, P0, law=law)]
        outs_new += [pl.rhs(x, u, F, P1, law=law), pl.rhs_flows(x, qm, F, P1, law=law)]
        # the split RK4 step and the IMEX step, flows held
        fr_fn = ca.Function("fr", [x, qm, F, sw], [plant.rhs_flows(x, qm, F, P0, bristles=False, law=law)])
        mr_fn = ca.Function("mr", [x, sw], list(plant.imex_matrices(x, h_imex, P0, law=law)))
        f_ref = lambda x_, fr_fn=fr_fn: fr_fn(x_, qm, F, sw)  # noqa: E731
        f_new = lambda x_, law=law: pl.rhs_flows(x_, qm, F, P1, bristles=False, law=law)  # noqa: E731
        bu = lambda x_, tau, law=law: dynamics.lugre_bristle_update(x_[qdot], x_[zb], tau, P0, law)  # noqa: E731
        outs_ref.append(plant.split_step(f_ref, bu, x, h_rk))
        outs_new.append(pl.split_step(f_new, x, h_rk, P1, law=law))
        J1, W1 = pl.imex_matrices(x, h_imex, P1, law=law)
        outs_ref += [*mr_fn(x, sw), plant.imex_step(f_ref, lambda x_, mr_fn=mr_fn: tuple(mr_fn(x_, sw)), bu, x, h_imex)]
        outs_new += [J1, W1, pl.imex_step(f_new, x, h_imex, P1, law=law)]
    outs_ref.append(plant.energy(x, P0))
    outs_new.append(pl.energy(x, P1))
    names = [f"{what} {law or 'switch'}" for law in ("eq9", "lugre", None)
             for what in ("rhs", "rhs_flows", "split_step", "imex J", "imex W^-1", "imex_step")] + ["energy"]
    rng = np.random.default_rng(SEED)
    X = _states(pl, rng, N)
    Uv = rng.uniform(0.0, 10.0, (N, 4))
    Fv = rng.uniform(-20.0, 20.0, (N, 2))
    Qv = rng.uniform(-3e-3, 3e-3, (N, 4))
    res = {}
    for s in (0.0, 1.0):
        S = np.full((N, 1), s)
        fn = ca.Function("new", [x, u, F, qm, sw], outs_new)
        fr = ca.Function("ref", [x, u, F, qm, sw], outs_ref)
        new, ref = _batch(fn, X, Uv, Fv, Qv, S), _batch(fr, X, Uv, Fv, Qv, S)
        for nm, a, b in zip(names, new, ref, strict=True):
            if "imex_step" in nm:
                # ROS34PW2 at 1 ms leaves its domain where the friction mode is fast (small M11, y2 -> -l2/2:
                # plant.imex_step's "Limit", refused before a run by birthsim.sim.check_integrator): there
                # today's step is not finite, and this one must fail at the same states
                ok = np.isfinite(b).all(axis=1)
                assert np.array_equal(np.isfinite(a).all(axis=1), ok) and ok.mean() > 0.9, (nm, ok.mean())
                a, b = a[ok], b[ok]
            if nm.endswith("switch") or s == 0.0:
                res[nm + (f" ({s:g})" if nm.endswith("switch") else "")] = compare(a, b, TOL_TODAY, "imex J" in nm
                                                                                    or "W^-1" in nm)
    # the full control model (control_model_full), and the paper's chambers (control_model)
    c_full, c_paper = RP.ControlModel(pl, dead=True), RP.ControlModel(pl, dead=False)
    P0n = ParamView(p0)
    P1n = pl.params()
    Xc, Uc, sg, meas = ca.SX.sym("X", 8), ca.SX.sym("U", 4), ca.SX.sym("sg", 2), ca.SX.sym("m", 8)
    # today's input order (q_mA2, q_mT2, q_mA1, q_mT1) from the file's (q_mA_1, q_mT_1, q_mA_2, q_mT_2)
    U_today = ca.vertcat(Uc[2], Uc[3], Uc[0], Uc[1])
    new = [c_full.rhs(Xc, Uc, P1n, sg), c_full.rhs(Xc, Uc, P1n, sg, F), c_full.state_from_measurements(meas, P1n),
           c_full.chamber_flows(meas[0:2], Uc, P1n), c_full.coulomb_direction(Xc, P1n)]
    ref = [cmf.rhs(Xc, U_today, P0n, sg), cmf.rhs(Xc, U_today, P0n, sg, F), cmf.state_from_measurements(meas, P0n),
           cmf.chamber_flows(meas, U_today, P0n), cmf.coulomb_direction(Xc, P0n)]
    # the paper's control model: X = (y2, v2, F2, K2, y1, v1, F1, K1); its F, K rows against the file's chambers
    # without dead volume; its mechanics rows (eq. 18) measured, not asserted
    perm = [layout.CM_STATE.names.index(n) for n in ("y1", "y2", "v1", "v2", "F_pneu1", "F_pneu2", "K_pneu1",
                                                      "K_pneu2")]
    X_paper = ca.vertcat(*[Xc[i] for i in [perm.index(k) for k in range(8)]])   # the file's order -> the paper's
    d_paper = cm0.rhs(X_paper, U_today, P0n, sg)
    d_paper = ca.vertcat(*[d_paper[i] for i in perm])                             # back in the file's order
    d_new = c_paper.rhs(Xc, Uc, P1n, sg)
    new.append(d_new[4:8])
    ref.append(d_paper[4:8])
    cnames = ["control rhs", "control rhs F_task", "control state_from_meas", "control chamber_flows",
              "control coulomb_direction", "paper chambers (13)-(16)"]
    rng = np.random.default_rng(SEED + 1)
    half = 0.95 * np.array([0.1, 0.2])
    Y, V = rng.uniform(-half, half, (N, 2)), rng.uniform(-0.5, 0.5, (N, 2))
    Pc = rng.uniform(1.2e5, 6.8e5, (N, 4))
    M = np.hstack([Y, V, Pc])
    fX = ca.Function("X", [meas], [c_full.state_from_measurements(meas, P1n)])
    XX = _batch(fX, M)[0]                                  # consistent (F, K) from pressures
    UU = rng.uniform(-3e-3, 3e-3, (N, 4))
    SG = rng.uniform(-1.0, 1.0, (N, 2))
    fn = ca.Function("cn", [Xc, Uc, sg, meas, F], new)
    fr = ca.Function("cr", [Xc, Uc, sg, meas, F], ref)
    for nm, a, b in zip(cnames, _batch(fn, XX, UU, SG, M, Fv), _batch(fr, XX, UU, SG, M, Fv), strict=True):
        res[nm] = compare(a, b, TOL_TODAY)
    mech = ca.Function("m", [Xc, Uc, sg], [d_new[2:4], d_paper[2:4]])
    a, b = _batch(mech, XX, UU, SG)
    err = np.abs(a - b)
    return res, {"paper mechanics (17)-(18) vs full": (float(err.max()), float((err / (np.abs(b) + 1e-300)).max()))}


def test_birthsim_equals_today():
    res, info = birthsim_measure()
    assert len(res) == 6 * 4 + 1 + 6
    assert info["paper mechanics (17)-(18) vs full"][0] > 1e-3      # the paper's simplifications are not the file's


def test_birthsim_layout_is_todays():
    from birthsim_models import layout
    pl, _ = _plant("birthsim")
    today = ["y1", "y2", "v1", "v2", "P_p1", "P_n1", "P_p2", "P_n2", "T_p1", "T_n1", "T_p2", "T_n2", "zb1", "zb2"]
    assert list(layout.STATE.names) == today
    assert pl.state.names == ["y_1", "y_2", "v_1", "v_2", "P_p_1", "P_n_1", "P_p_2", "P_n_2", "T_p_1", "T_n_1",
                              "T_p_2", "T_n_2", "zb_1", "zb_2"]
    assert pl.inputs.names == ["U_p1", "U_n1", "U_p2", "U_n2"] and pl.force.names == ["F_x", "F_y"]


def plant_vs_control_measure(name, N=100):
    """The control model is the plant under its assumptions (any robot): with chambers at one temperature
    T = ctl_T = T_s (filling and exhausting alike), ctl_k = gamma (adiabatic), no heat exchange, the Coulomb
    direction tanh(v / v_sgn) and the inputs of the A-T transform (14) of the plant's flows, the control model's
    dX/dt equals d/dt of X(y, v, P_p, P_n) along the plant's derivative (chain rule of eqs. 8, 15)."""
    pl, r = _plant(name)
    Pv = pl.params()
    p = Pv.defaults()
    for c in pl.cylinders:
        p[Pv.index[f"h_{c}"]] = 0.0
    p[Pv.index["ctl_k"]] = p[Pv.index["gamma"]]
    p[Pv.index["ctl_T"]] = p[Pv.index["T_env"]]
    p[Pv.index["ctl_v_sgn"]] = p[Pv.index[f"v_sgn_{pl.cylinders[0]}"]]
    assert all(p[Pv.index[f"T_s_{s}"]] == p[Pv.index["T_env"]] for s in r.supplies)
    assert all(p[Pv.index[f"v_sgn_{c}"]] == p[Pv.index["ctl_v_sgn"]] for c in pl.cylinders)
    P = pl.params(ca.DM(p))
    n = pl.n
    cmod = RP.ControlModel(pl)
    m, qm, F = ca.SX.sym("m", 4 * n), ca.SX.sym("qm", 2 * n), ca.SX.sym("F", pl.force.size)
    y, v, Pch = m[:n], m[n:2 * n], m[2 * n:]
    x = ca.vertcat(y, v, Pch, p[Pv.index["T_env"]] * ca.DM.ones(2 * n), ca.DM.zeros(n))
    xd = pl.rhs_flows(x, qm, F, P, law="eq9")
    md = ca.vertcat(xd[pl.state["y"]], xd[pl.state["v"]], xd[pl.state["P"]])
    X = cmod.state_from_measurements(m, P)
    along = ca.jtimes(X, m, md)                                          # d/dt X(meas) along the plant
    Xd = cmod.rhs(X, cmod.at_transform(y, qm, P), P, cmod.coulomb_direction(X, P), F)
    f = ca.Function("f", [m, qm, F], [Xd, along])
    rng = np.random.default_rng(SEED + 4)
    half = 0.9 * np.array([c["stroke"] / 2 for c in r.cylinders.values()])
    M = np.hstack([rng.uniform(-half, half, (N, n)), rng.uniform(-0.5, 0.5, (N, n)),
                   rng.uniform(1.2e5, 6.8e5, (N, 2 * n))])
    a, b = _batch(f, M, rng.uniform(-3e-3, 3e-3, (N, 2 * n)), rng.uniform(-10, 10, (N, pl.force.size)))
    return compare(a, b, TOL_TODAY)


@pytest.mark.parametrize("name", ["birthsim", "cylinder_1dof", "arm_3link"])
def test_control_model_is_the_plant_under_its_assumptions(name):
    plant_vs_control_measure(name)


def power_measure(name, law, N=100):
    """Max |dE/dt - power| / (sum of |power terms|) over seeded states (pistons inside the stroke): the energy of
    :meth:`RobotPlant.energy` changes along the plant's derivative by exactly the power that enters, the
    enthalpy of the flows gamma/(gamma-1) r T_m q_m (T_m the supply's when filling, the chamber's otherwise),
    the heat h S (T_env - T) of eq. (11), minus the friction's F_f v, plus the task force's F . (J_task ydot):
    the chambers' pressure rates and the mechanics' M, C, G together; and each chamber's mass P V / (r T) changes
    by its flow q_m (the temperature rates of eq. 11): (max rel power error, max rel mass error); the project's
    check, any robot."""
    pl, r = _plant(name)
    P = pl.params()
    n = pl.n
    x, qm, F = ca.SX.sym("x", pl.state.size), ca.SX.sym("qm", 2 * n), ca.SX.sym("F", pl.force.size)
    xd = pl.rhs_flows(x, qm, F, P, law=law)
    dE = ca.jtimes(pl.energy(x, P), x, xd)
    y, v, Pch, Tch, zb = pl.split(x)
    _, _, S = pl.chamber_geometry(y, v, P)
    g, rr = P["gamma"], P["r"]
    terms = []
    for k, (c, _) in enumerate(pl.chambers()):
        Tm = ca.if_else(qm[k] > 0, P[f"T_s_{r.cylinders[c]['supply']}"], Tch[k])
        terms += [g / (g - 1) * rr * Tm * qm[k], P[f"h_{c}"] * S[k] * (P["T_env"] - Tch[k])]
    terms += list(ca.vertsplit(-pl.friction(v, zb, P, law) * v))
    terms.append(ca.dot(F, pl.mech(y, v)[3] @ v))
    power = sum(terms)
    V, _, _ = pl.chamber_geometry(y, v, P)
    mass = ca.vertcat(*[Pch[k] * V[k] / (rr * Tch[k]) for k in range(2 * n)])     # perfect gas, kg
    dm = ca.jtimes(mass, x, xd)
    f = ca.Function("f", [x, qm, F], [dE - power, sum(ca.fabs(t) for t in terms), dm - qm])
    rng = np.random.default_rng(SEED + 5)
    X = _states(pl, rng, N)
    Q = rng.uniform(-3e-3, 3e-3, (N, 2 * n))
    a, b, c = _batch(f, X, Q, rng.uniform(-10, 10, (N, pl.force.size)))
    return float((np.abs(a) / b).max()), float((np.abs(c) / np.abs(Q)).max())


@pytest.mark.parametrize("name", ["birthsim", "cylinder_1dof", "arm_3link"])
@pytest.mark.parametrize("law", ["eq9", "lugre"])
def test_power_balance(name, law):
    power, mass = power_measure(name, law)
    assert power < TOL_TODAY and mass < TOL_TODAY, (power, mass)


# ----------------------------------------------------------------------------- the 1-DOF bench, chambers closed
POSITIONS = (-0.18, -0.1, 0.0, 0.1, 0.18)      # m, piston positions across the 0.4 m stroke


def bench_measure(positions=POSITIONS, period=True):
    """Per position: (rel. error of omega from the eigenvalues, rel. error of K, rel. error of the period of a
    free oscillation of 1e-5 m, started by a velocity: with the chambers closed every position is a rest state
    for its pressures) against the closed forms; valves shut (flows 0), no friction, no heat exchange."""
    pl, r = _plant("cylinder_1dof")
    Pv = pl.params()
    p = Pv.defaults()
    for k in ("h_1", "F_c_1", "F_v_1"):
        p[Pv.index[k]] = 0.0
    P = pl.params(ca.DM(p))
    x = ca.SX.sym("x", pl.state.size)
    f = ca.Function("f", [x], [pl.rhs_flows(x, ca.DM.zeros(2), None, P)])
    J = ca.Function("J", [x], [ca.jacobian(pl.rhs_flows(x, ca.DM.zeros(2), None, P), x)])
    M = r.bodies["carriage"]["mass"]
    g = r.environment["gamma"]
    S_p, S_n = p[Pv.index["S_p_1"]], p[Pv.index["S_n_1"]]
    l, V0p, V0n, P_atm = (p[Pv.index[k]] for k in ("l_1", "V0_p_1", "V0_n_1", "P_atm"))
    h = 1e-4
    step = ca.Function("s", [x], [RP.rk4_step(lambda z: pl.rhs_flows(z, ca.DM.zeros(2), None, P), x, h)])
    out = []
    for y in positions:
        Pp = 4e5
        Pn = (Pp * S_p - P_atm * (S_p - S_n)) / S_n                        # at rest: F of eq. (8) = 0
        Vp, Vn = V0p + S_p * (l / 2 + y), V0n + S_n * (l / 2 - y)
        K = g * (Pp * S_p**2 / Vp + Pn * S_n**2 / Vn)
        w = math.sqrt(K / M)
        x0 = np.array([y, 0.0, Pp, Pn, 298.0, 298.0, 0.0])
        assert np.abs(np.array(f(x0))).max() < 1e-9                        # an equilibrium
        A = np.array(J(x0))
        lam = np.linalg.eigvals(A)
        w_num = np.abs(lam.imag).max()
        # K of the linearization, without M: the rate of the pneumatic force per unit velocity, -d(dF/dt)/dv
        iv, ip, i_n = (pl.state.index[k] for k in ("v_1", "P_p_1", "P_n_1"))
        K_num = -(S_p * A[ip, iv] - S_n * A[i_n, iv])
        row = [abs(w_num - w) / w, abs(K_num - K) / K]
        assert np.abs(lam.real).max() < 1e-9 * w                           # no damping: a centre
        if period:
            T = 2 * math.pi / w
            n = int(2.5 * T / h)
            xs = np.array(step.mapaccum(n)(x0 + np.array([0, w * 1e-5, 0, 0, 0, 0, 0])))   # 1e-5 m amplitude
            v = np.concatenate([[w * 1e-5], xs[1]])
            t = np.arange(n + 1) * h
            up = np.nonzero((v[:-1] < 0) & (v[1:] >= 0))[0]
            tc = t[up] - v[up] * h / (v[up + 1] - v[up])                    # upward zero crossings of v
            T_num = float(np.diff(tc).mean())
            row.append(abs(T_num - T) / T)
        out.append(row)
    return np.array(out)


def test_bench_closed_chambers_stiffness_and_frequency():
    res = bench_measure()
    assert res.shape == (len(POSITIONS), 3)
    assert res.max() < TOL_FREQ, res


# ----------------------------------------------------------------------------- central differences
SCALES = {"y": None, "v": 0.5, "P": 1e5, "T": 300.0, "zb": 1e-4, "s": 5.0}


def fd_measure(N=8):
    """max over states and rows of |analytic - central| / (largest |entry| of the row) for d rhs_flows / d(x, q_m)
    (both friction laws; |v| >= 0.05 m/s off LuGre's |v| kink) and the control model's d rhs / d(X, U)."""
    out = {}
    for name in ("birthsim", "cylinder_1dof", "arm_3link"):
        pl, r = _plant(name, spool=True)
        n = pl.n
        P = pl.params()
        x, qm, F = ca.SX.sym("x", pl.state.size), ca.SX.sym("qm", 2 * n), ca.SX.sym("F", pl.force.size)
        half = np.array([c["stroke"] / 2 for c in r.cylinders.values()])
        scale = np.concatenate([SCALES[g] * np.ones(pl.state[g].stop - pl.state[g].start) if SCALES[g] else 0.5 * half
                                for g in pl.state.groups])
        rng = np.random.default_rng(SEED + 2)
        for law in ("eq9", "lugre"):
            z = ca.vertcat(x, qm)
            e = pl.rhs_flows(x, qm, F, P, law=law)
            f = ca.Function("f", [z, F], [e])
            fJ = ca.Function("J", [z, F], [ca.jacobian(e, z)])
            sc = np.concatenate([scale, 1e-3 * np.ones(2 * n)])
            worst = 0.0
            for _ in range(N):
                X = _states(pl, rng, 1)[0]
                X[pl.state["v"]] = np.sign(X[pl.state["v"]]) * np.maximum(np.abs(X[pl.state["v"]]), 0.05)
                Z = np.concatenate([X, rng.choice([-1, 1], 2 * n) * rng.uniform(5e-4, 3e-3, 2 * n)])
                Fv = rng.uniform(-10, 10, pl.force.size)
                A = np.array(fJ(Z, Fv))
                Nm = np.zeros_like(A)
                for i in range(Z.size):
                    d = np.zeros(Z.size)
                    d[i] = FD_STEP * sc[i]
                    Nm[:, i] = (np.array(f(Z + d, Fv)) - np.array(f(Z - d, Fv))).ravel() / (2 * d[i])
                rowmax = np.maximum(np.abs(A * sc).max(axis=1, keepdims=True), 1e-300)
                worst = max(worst, float((np.abs(A - Nm) * sc / rowmax).max()))
            out[f"{name} plant {law}"] = worst
        c = RP.ControlModel(pl)
        X, U, sg = ca.SX.sym("X", 4 * n), ca.SX.sym("U", 2 * n), ca.SX.sym("sg", n)
        z = ca.vertcat(X, U)
        e = c.rhs(X, U, P, sg, F)
        f, fJ = ca.Function("f", [z, sg, F], [e]), ca.Function("J", [z, sg, F], [ca.jacobian(e, z)])
        meas = ca.SX.sym("m", 4 * n)
        fX = ca.Function("X", [meas], [c.state_from_measurements(meas, P)])
        sc = np.concatenate([0.5 * half, 0.5 * np.ones(n), 100 * np.ones(n), 1e4 * np.ones(n), 1e-3 * np.ones(2 * n)])
        worst = 0.0
        for _ in range(N):
            m = np.concatenate([rng.uniform(-0.9 * half, 0.9 * half), rng.uniform(-0.5, 0.5, n),
                                rng.uniform(1.2e5, 6.8e5, 2 * n)])
            Z = np.concatenate([np.array(fX(m)).ravel(), rng.uniform(-3e-3, 3e-3, 2 * n)])
            S, Fv = rng.uniform(-1, 1, n), rng.uniform(-10, 10, pl.force.size)
            A = np.array(fJ(Z, S, Fv))
            Nm = np.zeros_like(A)
            for i in range(Z.size):
                d = np.zeros(Z.size)
                d[i] = FD_STEP * sc[i]
                Nm[:, i] = (np.array(f(Z + d, S, Fv)) - np.array(f(Z - d, S, Fv))).ravel() / (2 * d[i])
            rowmax = np.maximum(np.abs(A * sc).max(axis=1, keepdims=True), 1e-300)
            worst = max(worst, float((np.abs(A - Nm) * sc / rowmax).max()))
        out[f"{name} control model"] = worst
    return out


def test_jacobians_against_central_differences():
    res = fd_measure()
    assert len(res) == 9
    for k, v in res.items():
        assert v < TOL_FD, (k, v)


# ----------------------------------------------------------------------------- the arm
def test_arm_rhs_is_finite():
    pl, r = _plant("arm_3link")
    assert pl.state.names[:6] == ["y_1", "y_2", "y_3", "v_1", "v_2", "v_3"] and pl.state.size == 3 * 7
    x, u, F = ca.SX.sym("x", pl.state.size), ca.SX.sym("u", 6), ca.SX.sym("F", 3)
    f = ca.Function("f", [x, u, F], [pl.rhs(x, u, F, pl.params())])
    rng = np.random.default_rng(SEED + 3)
    X = _states(pl, rng, 100)
    out = _batch(f, X, rng.uniform(0, 10, (100, 6)), rng.uniform(-10, 10, (100, 3)))[0]
    assert out.shape == (100, pl.state.size) and np.all(np.isfinite(out))
    assert np.abs(out[:, 3:6]).max() > 0


T_ENERGY = 10.0          # s: issue 24 section 4, the arm's energy over 10 s
TOL_ENERGY = 1e-8        # issue 24 section 4: relative drift under 1e-8
H_ENERGY = (4e-4, 2e-4)  # s: RK4 steps; 0.2 ms is 1/160 of the fastest closed-chamber period (about 30 ms)


def arm_energy_measure(T=T_ENERGY, hs=H_ENERGY):
    """([max |E(t) - E(0)| / E(0) over T of RK4 at each step in ``hs``], E(0), max kinetic energy): valves shut,
    no friction, no heat exchange, from rest at mid-stroke with the pressures that hold the weight plus 0.2 bar on
    each piston side (so the arm swings)."""
    pl, r = _plant("arm_3link")
    Pv = pl.params()
    p = Pv.defaults()
    for c in pl.cylinders:
        for k in ("h", "F_c", "F_v"):
            p[Pv.index[f"{k}_{c}"]] = 0.0
    P = pl.params(ca.DM(p))
    x = ca.SX.sym("x", pl.state.size)
    n = pl.n
    _, _, G, _, _ = (np.array(a) for a in pl.mech(np.zeros(n), np.zeros(n)))
    x0 = np.zeros(pl.state.size)
    for i, c in enumerate(pl.cylinders):
        S_p, S_n = p[Pv.index[f"S_p_{c}"]], p[Pv.index[f"S_n_{c}"]]
        Pn = 3e5
        x0[pl.state[f"P_p_{c}"]] = (G[i, 0] + p[Pv.index["P_atm"]] * (S_p - S_n) + Pn * S_n) / S_p + 2e4
        x0[pl.state[f"P_n_{c}"]] = Pn
        x0[pl.state[f"T_p_{c}"]] = x0[pl.state[f"T_n_{c}"]] = 298.0
    y_, v_ = x[pl.state["y"]], x[pl.state["v"]]
    fE = ca.Function("E", [x], [pl.energy(x, P), 0.5 * v_.T @ pl.mech(y_, v_)[0] @ v_])
    E0 = float(fE(x0)[0])
    out, kin = [], 0.0
    for h in hs:
        step = ca.Function("s", [x], [RP.rk4_step(lambda z: pl.rhs_flows(z, ca.DM.zeros(2 * n), None, P), x, h)])
        xs = np.array(step.mapaccum(int(round(T / h)))(x0))
        y = xs[pl.state["y"], :]
        assert np.abs(y).max() < 0.5 * 0.08 and np.abs(y).max() > 1e-3    # it moves, inside the stroke
        E, Ek = (np.array(e).ravel() for e in fE.map(xs.shape[1])(xs))
        out.append(float(np.abs(E - E0).max() / abs(E0)))
        kin = max(kin, float(Ek.max()))
    return out, E0, kin


def test_arm_energy_is_conserved_closed_valves():
    """Below 1e-8 of E over 10 s (the issue's target), and the drift is the integrator's: RK4's energy error is an
    O(h^4) oscillation plus an O(h^5) secular drift, so halving h divides it by 16 to 32 (measured 32.0); a term of
    the vector field that does not conserve energy would not shrink with h (ratio about 1)."""
    (d1, d2), _, kin = arm_energy_measure()
    assert kin > 1e-4                                                    # J: the arm swings
    assert d2 < TOL_ENERGY, d2
    assert 12 < d1 / d2 < 70, (d1, d2)


def functions_measure(N=50):
    """BirthSIM's named plant_step and plant_step_imex (robot_plant.functions: flows read from the map at the
    step's start and held) against today's composition (plant.split_step / imex_step with valve_flows of
    valve.Lookup.baked at the start), the default parameters (eq. 9 by the switch)."""
    dynamics, params, plant, valve, ParamView = _today()
    from birthsim_models import layout
    pl, r = _plant("birthsim")
    fs = RP.functions(pl)
    lk = valve.Lookup.baked(next(iter(_maps(r, "birthsim").values())))
    x, u, F = ca.SX.sym("x", 14), ca.SX.sym("u", 4), ca.SX.sym("F", 2)
    P0 = ParamView(ca.DM(params.defaults()))
    q0 = plant.valve_flows(lk, u, x[4:8], [], P0)                    # at the step's start, held
    q = ca.SX.sym("q", 4)
    fr = ca.Function("fr", [x, q, F], [plant.rhs_flows(x, q, F, P0, bristles=False)])
    mr = ca.Function("mr", [x], list(plant.imex_matrices(x, 1e-3, P0)))
    bu = lambda x_, tau: dynamics.lugre_bristle_update(x_[layout.STATE["qdot"]], x_[layout.STATE["zb"]], tau, P0)  # noqa
    f = lambda x_: fr(x_, q0, F)  # noqa: E731
    ref = ca.Function("ref", [x, u, F], [plant.split_step(f, bu, x, 1e-4),
                                         plant.imex_step(f, lambda x_: tuple(mr(x_)), bu, x, 1e-3)])
    p = pl.params().defaults()
    new = ca.Function("new", [x, u, F], [fs["plant_step"](x, u, F, 1e-4, p), fs["plant_step_imex"](x, u, F, 1e-3, p)])
    rng = np.random.default_rng(SEED + 6)
    X, U, Fv = _states(pl, rng, N), rng.uniform(0, 10, (N, 4)), rng.uniform(-20, 20, (N, 2))
    out = {}
    for nm, a, b in zip(("plant_step", "plant_step_imex"), _batch(new, X, U, Fv), _batch(ref, X, U, Fv), strict=True):
        ok = np.isfinite(b).all(axis=1)                    # the IMEX step's domain (birthsim_measure says why)
        assert np.array_equal(np.isfinite(a).all(axis=1), ok) and ok.mean() > 0.9
        out[nm] = compare(a[ok], b[ok], TOL_TODAY)
    return out


def test_named_functions():
    assert set(functions_measure()) == {"plant_step", "plant_step_imex"}
    pl, r = _plant("cylinder_1dof", spool=True)
    fs = RP.functions(pl)
    assert fs["plant_step"].name_in() == ["x", "U", "F_task", "h", "p"] and fs["plant_step"].name_out() == ["x_next"]
    assert fs["control_rhs"].name_in() == ["X", "u", "sgn", "F_task", "p"]
    # the spools follow a held set-point exactly; the flows read the map at the spools
    p = pl.params().defaults()
    x0 = np.array([0.0, 0.0, 3e5, 3e5, 298.0, 298.0, 0.0, 5.0, 5.0])
    h, n = 1e-4, 30
    xs = np.array(fs["plant_step"].mapaccum(n)(x0, [9.0, 1.0], 0.0, h, p))
    tau = r.valves["p"]["tau"]
    want = np.array([9.0, 1.0])[:, None] + (np.array([5.0, 5.0])[:, None] - np.array([9.0, 1.0])[:, None]) * \
        np.exp(-h * np.arange(1, n + 1) / tau)
    assert np.abs(xs[pl.state["s"], :] - want).max() < 1e-12
    assert xs[pl.state["P_p_1"], -1] > 3e5 > xs[pl.state["P_n_1"], -1]    # p fills, n exhausts
    assert np.all(np.isfinite(xs))


# ----------------------------------------------------------------------------- valves
def test_spool_update_exact_and_states():
    s, U, dt, tau = 2.0, 8.0, 1e-3, 1.4e-3
    nxt, mean = (float(v) for v in RP.spool_update(s, U, dt, tau))
    assert nxt == pytest.approx(U + (s - U) * math.exp(-dt / tau), rel=1e-15)
    t = np.linspace(0, dt, 20001)
    traj = U + (s - U) * np.exp(-t / tau)
    assert mean == pytest.approx(float(np.trapezoid(traj, t) / dt), rel=1e-8)
    assert [float(v) for v in RP.spool_update(s, U, dt, 0.0)] == [U, U]
    pl, r = _plant("cylinder_1dof", spool=True)
    assert pl.state.names[-2:] == ["s_p", "s_n"]
    x, u = ca.SX.sym("x", pl.state.size), ca.SX.sym("u", 2)
    P = pl.params()
    f = ca.Function("f", [x, u], [pl.rhs(x, u, None, P)])
    x0 = np.array([0.0, 0.0, 3e5, 3e5, 298.0, 298.0, 0.0, 6.0, 4.0])
    d = np.array(f(x0, [9.0, 1.0])).ravel()
    assert d[-2:] == pytest.approx([(9.0 - 6.0) / 1.4e-3, (1.0 - 4.0) / 1.4e-3], rel=1e-14)
    # the flows read the map at the spools, not at the set-points
    plain, _ = _plant("cylinder_1dof")
    x7 = ca.SX.sym("x7", plain.state.size)
    g = ca.Function("g", [x7, u], [plain.rhs(x7, u, None, P)])
    assert np.array(g(x0[:7], [6.0, 4.0])).ravel()[:7] == pytest.approx(d[:7], rel=1e-15)


def test_five_three_valve_feeds_both_chambers():
    """A 5/3 valve (one voltage, map_p into p, map_n into n) gives the chamber valves' flows at that voltage."""
    data = robot_file.read(robot_file.resolve("cylinder_1dof"))
    m = data["valves"]["p"]["map"]
    data["valves"] = {"v": {"type": "5/3", "cylinder": "1", "map_p": m, "map_n": m, "tau": 1.4e-3}}
    from birthsim_models import robot as R
    r53 = R.validate(data, "robots/cylinder_1dof_53.toml")
    p53 = RP.build(r53, maps=_maps(robot_file.load("cylinder_1dof"), "cylinder_1dof"))
    pl, _ = _plant("cylinder_1dof")
    assert p53.inputs.names == ["U_v"]
    Pc, u = ca.SX.sym("P", 2), ca.SX.sym("u")
    f = ca.Function("f", [Pc, u], [p53.valve_flows(u, Pc, p53.params()), pl.valve_flows(ca.vertcat(u, u), Pc,
                                                                                        pl.params())])
    for U in (0.0, 3.0, 5.0, 7.5, 10.0):
        a, b = f([2e5, 5e5], U)
        assert np.array(a).ravel().tolist() == np.array(b).ravel().tolist()


def test_parameter_names_from_the_file():
    pl, r = _plant("arm_3link")
    names = [q.name for q in pl.table]
    for c in ("1", "2", "3"):
        for k in ("S_p", "S_n", "l", "V0_p", "V0_n", "F_c", "F_v", "h", "friction_lugre"):
            assert f"{k}_{c}" in names
    assert "P_s_main" in names and "tau_p1" in names and len(set(names)) == len(names)
    for q in pl.table:
        assert q.check(q.default) == q.default
    with pytest.raises(KeyError, match="unknown parameter 'F_c1'"):
        pl.params()["F_c1"]


if __name__ == "__main__":
    res, info = birthsim_measure()
    for k, (a, rel) in {**res, **info}.items():
        print(f"birthsim vs today  {k:28s} max abs {a:.3g}  max rel {rel:.3g}")
    for name in ("birthsim", "cylinder_1dof", "arm_3link"):
        a, rel = plant_vs_control_measure(name)
        print(f"control model vs plant under its assumptions, {name:14s} max abs {a:.3g}  max rel {rel:.3g}")
    for name in ("birthsim", "cylinder_1dof", "arm_3link"):
        for law in ("eq9", "lugre"):
            pw, ms = power_measure(name, law)
            print(f"{name:14s} {law:5s} power balance (dE/dt = enthalpy + heat - friction + task force) max rel "
                  f"{pw:.3g}, chamber mass balance (dm/dt = q_m) max rel {ms:.3g}")
    for k, (a, rel) in functions_measure().items():
        print(f"birthsim named {k:16s} vs today's composition  max abs {a:.3g}  max rel {rel:.3g}")
    b = bench_measure()
    for y, row in zip(POSITIONS, b, strict=True):
        print(f"bench y = {y:+.2f} m: omega rel err {row[0]:.3g}, K rel err {row[1]:.3g}, period rel err {row[2]:.3g}")
    for k, v in fd_measure().items():
        print(f"jacobian vs central differences {k:28s} max rel {v:.3g}")
    (d1, d2), E0, kin = arm_energy_measure()
    print(f"arm energy E0 = {E0:.6g} J (kinetic up to {kin:.3g} J), max rel drift over {T_ENERGY:g} s: RK4 "
          f"h = {H_ENERGY[0] * 1e3:g} ms {d1:.3g}, h = {H_ENERGY[1] * 1e3:g} ms {d2:.3g}, ratio {d1 / d2:.3g}")
