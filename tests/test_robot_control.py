"""The full-model controller built from a robot file (``models/robot_control.py``; issue 24, section 2).

- BirthSIM (``robots/birthsim.toml``): the controls u and z_F, z_K, F*, dF*/dt, e, de equal today's
  ``backstepping_full.derive`` to 1e-12 at 300 seeded states and references (today's layouts mapped to the
  file's names; the parameters by the rule of :func:`today_params`, the gains by ``BIRTHSIM_GAINS``);
- the Lyapunov rate along the nominal closed loop equals (b), -de^T B de - z_F^T C_F z_F - z_K^T C_K z_K
  + de^T F_hat, to 1e-9 of the size of the terms that cancel in it, at 200 states with random symmetric
  positive-definite K and B, for BirthSIM, the 1-DOF bench and the three-link arm;
- at rest the deflection is K^-1 F: the control model as the plant (the plant under its assumptions,
  tests/test_robot_plant.py), closed by the law, a constant task force, integrated to rest (CVODES): K e = F
  within 1 % at 3 poses x 3 forces for the arm (a full K), and the static stiffness F / e within 1 % of the
  request across the 1-DOF bench's stroke; with and without the force in the model (F_hat);
  the chamber pressures at rest between the atmosphere and the supply (2.2-5.9 bar); measured, not asserted: the
  same loop with the Coulomb direction re-evaluated along the run does not come to rest (:func:`coulomb_measure`);
- the chain-rule derivatives (dF*/dt, pddot = d(J v)/dt, dV/dt) against central differences along the model;
- refusals in one line: cylinders not as many as task coordinates, K or B not symmetric positive definite, a
  task Jacobian singular at the reference.

``python tests/test_robot_control.py`` prints the measured numbers.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from birthsim_codegen import robot_file
from birthsim_models import robot as R
from birthsim_models import robot_control as RC
from birthsim_models import robot_kinematics as RK

SEED = 2026
N_TODAY = 300
TOL_TODAY = 1e-12        # issue 24 section 4: BirthSIM's generated functions equal today's to 1e-12
N_LYAP = 200
TOL_LYAP = 1e-9          # the brief: the rate equals (b) to 1e-9 relative (here: of the terms that cancel in it)
TOL_DEFLECTION = 1e-2    # issue 24 sections 2, 4: the deflection law within 1 %
TOL_FD = 1e-6            # central differences in time at h = eps^(1/3) x 1 ms: truncation ~ 1e-10, rounding ~ 1e-10
#                          of each element's range (measured: at most 1.5e-7, the arm's dF*/dt)
ROBOTS = ("birthsim", "cylinder_1dof", "arm_3link")


def compare(new, ref, tol):
    """(max abs, max rel) of new - ref, each element judged on |ref| + its own range over the points."""
    new, ref = np.asarray(new, float), np.asarray(ref, float)
    assert new.shape == ref.shape and np.all(np.isfinite(new)) and np.all(np.isfinite(ref))
    scale = np.abs(ref).max(axis=0, keepdims=True)
    err = np.abs(new - ref)
    rel = err / np.maximum(np.abs(ref) + scale, 1e-300)
    assert np.all(err <= tol * (np.abs(ref) + scale)), f"max abs {err.max():.3g}, max rel {rel.max():.3g} > {tol:g}"
    return float(err.max()), float(rel.max())


def _batch(f, *args):
    """``f`` at each row of ``args`` (arrays (N, k), or (N, n, n) for a matrix input); vector outputs only: one
    (N, rows) array per output."""
    N = args[0].shape[0]
    out = f.map(N)(*[np.hstack(list(a)) if np.ndim(a) == 3 else np.asarray(a).T for a in args])
    out = out if isinstance(out, (list, tuple)) else [out]
    return [np.array(o).T for o in out]


_LAWS: dict = {}


def _law(name):
    if name not in _LAWS:
        law = RC.build(robot_file.load(name))
        _LAWS[name] = (law, RC.functions(law))
    return _LAWS[name]


def _spd(rng, n, lo, hi):
    """A random symmetric positive-definite n x n matrix, eigenvalues in [lo, hi], random axes."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    return Q @ np.diag(rng.uniform(lo, hi, n)) @ Q.T


def _cond(law, Y):
    f = ca.Function("J", [law.plant.kin.s], [law.plant.mech(law.plant.kin.s, ca.DM.zeros(law.n))[3]])
    return np.array([np.linalg.cond(np.array(f(y))) for y in Y])


def _samples(law, rng, N):
    """Seeded control-model states and references inside the model's domain: pistons within 0.9 of the half
    stroke (and a task Jacobian within COND_MAX at both), |v| <= 0.5 m/s, (F, K) of pressures between 1.2 and
    6.8 bar, the reference jet, K_pneud from the same pressures, xi, sgn in [-1, 1], F_hat within 20 N."""
    n, pl, cm = law.n, law.plant, law.model
    half = 0.9 * np.array([c["stroke"] / 2 for c in law.robot.cylinders.values()])
    rows = []
    while len(rows) < N:
        Y, Yd = rng.uniform(-half, half, (2 * N, n)), rng.uniform(-half, half, (2 * N, n))
        ok = (_cond(law, Y) <= RC.COND_MAX) & (_cond(law, Yd) <= RC.COND_MAX)
        rows += [np.hstack([a, b]) for a, b in zip(Y[ok], Yd[ok], strict=True)]
    rows = np.array(rows[:N])
    Y, Yd = rows[:, :n], rows[:, n:]
    meas = ca.SX.sym("m", cm.meas.size)
    P = pl.params()
    fX = ca.Function("X", [meas], [cm.state_from_measurements(meas, P)])
    V = rng.uniform(-0.5, 0.5, (N, n))
    X = _batch(fX, np.hstack([Y, V, rng.uniform(1.2e5, 6.8e5, (N, 2 * n))]))[0]
    Xd = _batch(fX, np.hstack([Yd, V, rng.uniform(1.2e5, 6.8e5, (N, 2 * n))]))[0]
    K_d = Xd[:, cm.state["K"]]
    ref = np.hstack([Yd, rng.uniform(-0.3, 0.3, (N, n)), rng.uniform(-2.0, 2.0, (N, n)),
                     rng.uniform(-20.0, 20.0, (N, n)), K_d, rng.uniform(-1e4, 1e4, (N, n))])
    return dict(X=X, ref=ref, xi=rng.uniform(-0.5, 0.5, (N, n)), sgn=rng.uniform(-1.0, 1.0, (N, n)),
                F_hat=rng.uniform(-20.0, 20.0, (N, n)), U=rng.uniform(-3e-3, 3e-3, (N, 2 * n)))


# ----------------------------------------------------------------------------- BirthSIM against today
def today_params(law):
    """The law's parameter vector from today's models/params.py, by name: the gains by BIRTHSIM_GAINS, the
    plant's by the file's names (``S_p_1`` -> ``S_p1``, ``v_sgn_1`` -> ``v_sgn``, ``tau_<valve>`` -> ``tau_valve``,
    ``P_s_main`` -> ``P_s``: today the supply pressure is the valve map's, params.VALVE_SYNTH...).  Every entry
    must find its today's name."""
    from birthsim_models import params
    today = {**{q.name: q for q in params.VALVE_SYNTH}, **params.BY_NAME}
    out = []
    for q in law.table:
        name = q.name
        if name in RC.BIRTHSIM_GAINS:
            cands = [RC.BIRTHSIM_GAINS[name]]
        elif name.startswith("tau_"):
            cands = ["tau_valve"]
        elif name.endswith("_main"):
            cands = [name[:-len("_main")]]
        else:
            base, _, c = name.rpartition("_")
            cands = [name, base + c, base] if c in law.cylinders else [name]
        hit = next((k for k in cands if k in today), None)
        assert hit is not None, f"{name}: no today's parameter among {cands}"
        out.append(today[hit].default)
    return np.array(out)


def birthsim_measure(N=N_TODAY):
    from birthsim_models import backstepping_full as bsf
    from birthsim_models import layout
    from birthsim_models import params as today
    from birthsim_models._sym import ParamView
    law, _ = _law("birthsim")
    p_new = today_params(law)
    assert np.allclose(p_new, law.params().defaults(), rtol=0, atol=0), "the file's defaults differ from today's"
    P0, P1 = ParamView(ca.DM(today.defaults())), law.params(ca.DM(p_new))
    X, U, sgn, F_hat = ca.SX.sym("X", 8), ca.SX.sym("U", 4), ca.SX.sym("sgn", 2), ca.SX.sym("F_hat", 2)
    ref_t, sched, xi_t = ca.SX.sym("ref", layout.REF.size), ca.SX.sym("sched", layout.SCHED.size), ca.SX.sym("xi", 4)
    # today's layouts -> the file's: U (q_mA2, q_mT2, q_mA1, q_mT1); xi (int z_F2, int z_F1, obs); ref by cylinder
    U_t = ca.vertcat(U[2], U[3], U[0], U[1])
    ref = ca.vertcat(*[ref_t[layout.REF[n.replace("_1", "1").replace("_2", "2")]] for n in law.ref.names])
    xi = ca.vertcat(xi_t[layout.XI["xi2"]], xi_t[layout.XI["xi1"]])
    K, B = bsf.stiffness_matrix(sched), bsf.damping_matrix(ref_t, sched, P0)
    d0 = bsf.derive(X, U_t, ref_t, sched, xi_t, sgn, P0, F_hat)
    d1 = RC.derive(law, X, U, ref, K, B, xi, sgn, P1, F_hat)
    names = ("u", "z_F", "z_K", "F_star", "dF_star", "e", "de")
    u0 = d0["u"]
    outs0 = [ca.vertcat(u0[2], u0[3], u0[0], u0[1])] + [d0[k] for k in names[1:]]
    ins = [X, ref_t, sched, xi_t, sgn, F_hat]
    f0, f1 = ca.Function("today", ins, outs0), ca.Function("file", ins, [d1[k] for k in names])
    rng = np.random.default_rng(SEED)
    s = _samples(law, rng, N)
    ref_v = np.zeros((N, layout.REF.size))
    for j, n in enumerate(law.ref.names):
        ref_v[:, layout.REF[n.replace("_1", "1").replace("_2", "2")]] = s["ref"][:, j]
    Kx, Ky = rng.uniform(200.0, 3000.0, N), rng.uniform(200.0, 3000.0, N)
    sch = layout.SCHED.pack({"K_clx": Kx, "K_cly": Ky, "B_cl1": rng.uniform(5.0, 150.0, N),
                             "B_cl2": rng.uniform(5.0, 150.0, N),
                             "K_clxy": rng.uniform(-0.9, 0.9, N) * np.sqrt(Kx * Ky)})
    xi_v = np.hstack([s["xi"][:, 1:2], s["xi"][:, 0:1], np.zeros((N, 2))])
    args = (s["X"], ref_v, sch, xi_v, s["sgn"], s["F_hat"])
    return {k: compare(a, b, TOL_TODAY) for k, a, b in zip(names, _batch(f1, *args), _batch(f0, *args), strict=True)}


def test_birthsim_equals_backstepping_full():
    res = birthsim_measure()
    assert set(res) == {"u", "z_F", "z_K", "F_star", "dF_star", "e", "de"}


# ----------------------------------------------------------------------------- Lyapunov
def lyapunov_measure(name, N=N_LYAP):
    """max |dV/dt - (b)| / (the sum of |rates of V's terms|), and / |(b)|, at N states, random SPD K and B."""
    law, fs = _law(name)
    n = law.n
    rng = np.random.default_rng(SEED + 1)
    s = _samples(law, rng, N)
    Ks = np.array([_spd(rng, n, 50.0, 3000.0) for _ in range(N)])
    Bs = np.array([_spd(rng, n, 1.0, 150.0) for _ in range(N)])
    p = np.tile(law.params().defaults(), (N, 1))
    f = fs["lyapunov"]
    V, dV, claim, scale = _batch(f, s["X"], s["ref"], Ks, Bs, s["xi"], s["sgn"], s["F_hat"], p)
    err = np.abs(dV - claim)
    assert np.all(np.isfinite(dV)) and np.all(V > 0)
    return float((err / scale).max()), float((err / np.abs(claim)).max())


@pytest.mark.parametrize("name", ROBOTS)
def test_lyapunov_rate_is_b(name):
    rel_scale, rel_claim = lyapunov_measure(name)
    assert rel_scale <= TOL_LYAP, (name, rel_scale, rel_claim)


# ----------------------------------------------------------------------------- deflection at rest
T_REST = 10.0            # s: integrated to (the slowest mode, the arm without F_hat, is still at 1.7e-6 m/s there)
REST_V = 1e-5            # m/s: |v| below this at T_REST counts as rest (measured: at most 1.7e-6; deflections are mm)
# rad, the arm's joint angles (theta1, theta2, theta3) of the three poses, the pistons theirs (tree kinematics);
# |theta2| >= 0.5 rad keeps them away from the singular theta2 = 0 (cond(J) 22-30).  Not mid-stroke: there theta2
# is -0.14 rad (cond 99) and a 5 N pull along x carries the arm through theta2 = 0 before it comes to rest
ARM_POSES = ((0.2, 0.5, 0.3), (-0.3, 0.6, -0.2), (0.1, -0.5, 0.4))
ARM_FORCES = ((5.0, 0.0, 0.0), (0.0, -5.0, 0.0), (2.0, 3.0, 0.5))             # N, N, N m along (x, y, yaw)
ARM_K = ((800.0, 100.0, 10.0), (100.0, 600.0, -5.0), (10.0, -5.0, 20.0))     # N/m, N (= N m/m), N m/rad
ARM_B = ((40.0, 5.0, 0.5), (5.0, 40.0, 0.0), (0.5, 0.0, 1.0))                # N s/m, N s, N m s/rad
BENCH_POSITIONS = (-0.15, -0.075, 0.0, 0.075, 0.15)   # m, across the 0.4 m stroke
BENCH_FORCES = (-10.0, 10.0)                          # N
BENCH_K, BENCH_B = 2000.0, 100.0                      # N/m, N s/m: zeta 0.79 with the 2 kg load
# The Coulomb direction held in the plant and the law, as in the nominal loop of (b), at its value at rest (0: the
# smoothed sgn of both at v = 0).  Re-evaluated every instant, tanh(v / 2 mm/s) makes the held-sgn dF*/dt miss
# F_c / v_sgn (5e3 N s/m) times the acceleration near v = 0: the force loop then cancels the spring there and the
# approach to rest creeps (a stiff CVODES run that did not reach rest in 6 s); the rest itself is the same.
SGN_REST = 0.0
P_MEAN = 4.0e5           # Pa: both chambers at the reference, for K_pneud (between the atmosphere and the supply)


def _rest(name, y_d, F, K, B, with_F_hat, coulomb="held"):
    """Integrate the closed loop from the reference at rest (F = F*, K_pneu = K_pneud, xi = 0) under the constant
    task force F; return (K e, F, max |v| at the end, the chamber pressures implied at rest).  ``coulomb``:
    "held" (SGN_REST, the nominal loop) or "tanh" (tanh(v_c / v_sgn_c) re-evaluated along the run, in the plant and
    in the law alike: a measurement, not the loop of (b))."""
    law, fs = _law(name)
    n, cm = law.n, law.model
    P = law.params()
    p = law.params().defaults()
    meas = ca.SX.sym("m", cm.meas.size)
    fX = ca.Function("X", [meas], [cm.state_from_measurements(meas, P)])
    y_d = np.asarray(y_d, float)
    X0 = np.array(fX(np.concatenate([y_d, np.zeros(n), np.full(2 * n, P_MEAN)]))).ravel()
    ref = np.concatenate([y_d, np.zeros(3 * n), X0[cm.state["K"]], np.zeros(n)])
    K, B, F = np.asarray(K, float), np.asarray(B, float), np.asarray(F, float)
    RC.check_request(law, y_d, K, B)
    law_f = fs["law"]
    F_hat = F if with_F_hat else np.zeros(n)
    X0[cm.state["F"]] = np.array(law_f(X0, ref, K, B, np.zeros(n), np.zeros(n), F_hat, p)[3]).ravel()
    z, prm = ca.SX.sym("z", cm.state.size + n), ca.SX.sym("prm", n)
    v = z[cm.state["qdot"]]
    sgn = (ca.vertcat(*[ca.tanh(v[i] / P[f"v_sgn_{c}"]) for i, c in enumerate(law.cylinders)]) if coulomb == "tanh"
           else SGN_REST * np.ones(n))
    Xdot, xidot = fs["closed_loop"](z[:cm.state.size], z[cm.state.size:], ref, K, B, prm, F_hat, sgn, p)
    intg = ca.integrator("rest", "cvodes", {"x": z, "p": prm, "ode": ca.vertcat(Xdot, xidot)}, 0.0, T_REST,
                         {"abstol": 1e-12, "reltol": 1e-10, "max_num_steps": 200000})
    zf = np.array(intg(x0=np.concatenate([X0, np.zeros(n)]), p=F)["xf"]).ravel()
    Xf = zf[:cm.state.size]
    e = np.array(law_f(Xf, ref, K, B, zf[cm.state.size:], np.zeros(n), F_hat, p)[5]).ravel()
    # the chamber pressures of (F_pneu, K_pneu) at rest (eqs. 8, 15 solved for P_p, P_n): physical or not
    Pch = []
    for i, c in enumerate(law.cylinders):
        S_p, S_n, l, dead = cm.cylinder(c, P)
        S_p, S_n, l = float(S_p), float(S_n), float(l)
        L_p, L_n = l / 2 + Xf[i] + float(dead[0]), l / 2 - Xf[i] + float(dead[1])
        k, Patm = float(P["ctl_k"]), float(P["P_atm"])
        A = np.array([[S_p, -S_n], [k * S_p / L_p, k * S_n / L_n]])
        Pch += list(np.linalg.solve(A, [Xf[cm.state["F"]][i] + Patm * (S_p - S_n), Xf[cm.state["K"]][i]]))
    return K @ e, F, float(np.abs(Xf[cm.state["qdot"]]).max()), (min(Pch), max(Pch))


def deflection_measure(with_F_hat=True):
    """Worst |K e - F| / |F| (the arm) and |F/e - K| / K (the bench), and the pressures met at rest."""
    out, pres = {}, []
    worst = 0.0
    k = RK.tree(_law("arm_3link")[0].robot)
    pist = ca.Function("pistons", [k.s], [k.pistons()])
    for q in ARM_POSES:
        y_d = np.array(pist(q)).ravel()
        for F in ARM_FORCES:
            Ke, F_, vmax, pr = _rest("arm_3link", y_d, F, ARM_K, ARM_B, with_F_hat)
            assert vmax < REST_V, ("not at rest", y_d, F, vmax)
            worst = max(worst, float(np.linalg.norm(Ke - F_) / np.linalg.norm(F_)))
            pres.append(pr)
    out["arm |K e - F| / |F|"] = worst
    worst = 0.0
    for y in BENCH_POSITIONS:
        for F in BENCH_FORCES:
            Ke, F_, vmax, pr = _rest("cylinder_1dof", [y], [F], [[BENCH_K]], [[BENCH_B]], with_F_hat)
            assert vmax < REST_V, ("not at rest", y, F, vmax)
            e = Ke[0] / BENCH_K
            worst = max(worst, abs(F / e - BENCH_K) / BENCH_K)
            pres.append(pr)
    out["bench |F/e - K| / K"] = worst
    out["pressures at rest (Pa)"] = (min(p[0] for p in pres), max(p[1] for p in pres))
    return out


@pytest.mark.parametrize("with_F_hat", (True, False))
def test_deflection_at_rest_is_K_inverse_F(with_F_hat):
    res = deflection_measure(with_F_hat)
    assert res["arm |K e - F| / |F|"] <= TOL_DEFLECTION, res
    assert res["bench |F/e - K| / K"] <= TOL_DEFLECTION, res
    # the rests are physical: the chamber pressures of (F_pneu, K_pneu) between the atmosphere and the supply (both
    # robots: 1 bar, 7 bar), where the control model is the plant under its assumptions
    lo, hi = res["pressures at rest (Pa)"]
    assert 1.0e5 < lo and hi < 7.0e5, res


def coulomb_measure():
    """Not a test (printed by ``python tests/test_robot_control.py``): the same rests with the Coulomb direction
    re-evaluated along the run (tanh(v / v_sgn), 2 mm/s) instead of held: (max |v|, |K e - F| / |F|) at T_REST,
    the bench at its five positions (+10 N) and BirthSIM at mid-stroke (10 N along x and y, K = 1000 I N/m,
    B = 50 I N s/m; this law is today's backstepping_full there)."""
    out = {}
    for y in BENCH_POSITIONS:
        Ke, F, vmax, _ = _rest("cylinder_1dof", [y], [10.0], [[BENCH_K]], [[BENCH_B]], True, "tanh")
        out[f"bench y_d = {y:g} m"] = (vmax, float(np.linalg.norm(Ke - F) / np.linalg.norm(F)))
    Ke, F, vmax, _ = _rest("birthsim", [0.0, 0.0], [10.0, 10.0], 1000.0 * np.eye(2), 50.0 * np.eye(2), True, "tanh")
    out["birthsim mid-stroke"] = (vmax, float(np.linalg.norm(Ke - F) / np.linalg.norm(F)))
    return out


# ----------------------------------------------------------------------------- central differences
FD_H = np.finfo(float).eps ** (1 / 3) * 1e-3     # s: a time step of eps^(1/3) x 1 ms


def fd_measure(name, N=10):
    """dF*/dt, pddot = d(J v)/dt and dV/dt (closed loop) against central differences in time along the model."""
    law, _ = _law(name)
    n, cm = law.n, law.model
    X, U, ref = ca.SX.sym("X", cm.state.size), ca.SX.sym("U", cm.input.size), ca.SX.sym("ref", law.ref.size)
    K, B, xi = ca.SX.sym("K", n, n), ca.SX.sym("B", n, n), ca.SX.sym("xi", n)
    sgn, F_hat = ca.SX.sym("sgn", n), ca.SX.sym("F_hat", n)
    P = law.params()
    d = RC.derive(law, X, U, ref, K, B, xi, sgn, P, F_hat)
    Xdot_cl = ca.substitute(d["Xdot"], U, d["u"])
    Xdot0 = law.model.rhs(X, U, P, sgn)
    ins = [X, U, ref, K, B, xi, sgn, F_hat]
    f = ca.Function("f", ins, [d["F_star"], d["J"] @ X[cm.state["qdot"]], RC.lyapunov(d), d["dF_star"], d["pddot"],
                               RC.lyapunov_rate(law, d, X, ref, xi, U), d["Xdot"], Xdot0, Xdot_cl,
                               RC.ref_rate(law, ref), d["z_F"]])
    rng = np.random.default_rng(SEED + 2)
    s = _samples(law, rng, N)
    rows = {"dF*/dt": ([], []), "pddot": ([], []), "dV/dt": ([], [])}
    h = FD_H
    for k in range(N):
        Kv, Bv = _spd(rng, n, 50.0, 3000.0), _spd(rng, n, 1.0, 150.0)
        a = [s["X"][k], s["U"][k], s["ref"][k], Kv, Bv, s["xi"][k], s["sgn"][k], s["F_hat"][k]]
        o = [np.array(v).ravel() for v in f(*a)]
        Xd, Xd0, Xcl, rd, zF = o[6], o[7], o[8], o[9], o[10]

        def at(dx, dr, dxi, a=a):
            b = list(a)
            b[0], b[2], b[5] = a[0] + dx, a[2] + dr, a[5] + dxi
            return [np.array(v).ravel() for v in f(*b)]

        for key, i, dx, dxi, exact in (("dF*/dt", 0, Xd, 0 * zF, o[3]), ("pddot", 1, Xd0, 0 * zF, o[4]),
                                       ("dV/dt", 2, Xcl, zF, o[5])):
            fd = (at(h * dx, h * rd, h * dxi)[i] - at(-h * dx, -h * rd, -h * dxi)[i]) / (2 * h)
            rows[key][0].append(exact)
            rows[key][1].append(fd)
    return {k: compare(np.array(a), np.array(b), TOL_FD) for k, (a, b) in rows.items()}


@pytest.mark.parametrize("name", ROBOTS)
def test_derivatives_against_central_differences(name):
    assert set(fd_measure(name)) == {"dF*/dt", "pddot", "dV/dt"}


# ----------------------------------------------------------------------------- refusals
def _variant(name, **task):
    path = robot_file.resolve(name)
    data = robot_file.read(path)
    data["task"].update(task)
    return R.validate(data, str(path), None)


def _one_line(exc_info, *words):
    msg = str(exc_info.value)
    assert "\n" not in msg and all(w in msg for w in words), msg
    return msg


def test_refuses_cylinders_not_task_dimension():
    with pytest.raises(RC.ControlRequestError) as ei:
        RC.build(_variant("cylinder_1dof", coordinates=["x", "y"]))
    _one_line(ei, "cylinder_1dof.toml", "1 cylinders for 2 task coordinates")
    with pytest.raises(RC.ControlRequestError) as ei:
        RC.build(_variant("birthsim", coordinates=["x"]))
    _one_line(ei, "birthsim.toml", "2 cylinders for 1 task coordinates")


def test_refuses_K_B_not_spd():
    law, _ = _law("arm_3link")
    y, good = np.zeros(3), np.diag([100.0, 100.0, 5.0])
    assert 1 <= RC.check_request(law, y, good, good) <= RC.COND_MAX
    cases = [(np.array([[100.0, 1.0, 0], [0, 100.0, 0], [0, 0, 5.0]]), good, ("K is not symmetric",)),
             (good, np.diag([10.0, -1.0, 1.0]), ("B is not positive definite", "-1")),
             (np.diag([10.0, 0.0, 1.0]), good, ("K is not positive definite", "0 <= 0")),
             (np.eye(2), good, ("K must be 3x3",)), (good, np.diag([1.0, np.nan, 1.0]), ("B has a non-finite",))]
    for K, B, words in cases:
        with pytest.raises(RC.ControlRequestError) as ei:
            RC.check_request(law, y, K, B)
        _one_line(ei, "arm_3link.toml", *words)


def test_refuses_singular_task_jacobian():
    """The arm's task Jacobian (x, y, yaw) is singular at theta2 = 0 (link 2 along link 1): the pistons of the
    tree pose q = (0.1, 0, -0.1) are refused, naming the condition number and the bound; nearby poses pass."""
    law, _ = _law("arm_3link")
    k = RK.tree(law.robot)
    pist = ca.Function("pistons", [k.s], [k.pistons()])
    eye = np.diag([100.0, 100.0, 5.0])
    y_sing = np.array(pist([0.1, 0.0, -0.1])).ravel()
    with pytest.raises(RC.ControlRequestError) as ei:
        RC.check_request(law, y_sing, eye, eye)
    _one_line(ei, "arm_3link.toml", "singular at the reference", f"> {RC.COND_MAX:g}", "y_2 =")
    assert RC.check_request(law, np.array(pist([0.1, 0.3, -0.1])).ravel(), eye, eye) <= RC.COND_MAX
    # a path of references from theta2 = 0.3 to -0.3 rad crosses it: refused, naming the point
    path = np.array([np.array(pist([0.1, t, -0.1])).ravel() for t in np.linspace(0.3, -0.3, 61)])
    with pytest.raises(RC.ControlRequestError) as ei:
        RC.check_request(law, path, eye, eye)
    msg = _one_line(ei, "singular at the reference (point ", "of 61 of the path)")
    k = int(msg.split("(point ")[1].split()[0])
    assert 0 < k <= 30 and RC.check_request(law, path[:k], eye, eye) <= RC.COND_MAX
    with pytest.raises(RC.ControlRequestError) as ei:
        RC.check_request(law, np.zeros((4, 2)), eye, eye)
    _one_line(ei, "rows of 3 finite numbers")
    conds = _cond(law, np.random.default_rng(SEED).uniform(-0.072, 0.072, (200, 3)))
    assert conds.max() > RC.COND_MAX > conds.min()                # the bound cuts the arm's workspace
    b = _law("birthsim")[0]
    assert _cond(b, np.random.default_rng(SEED).uniform([-0.095, -0.19], [0.095, 0.19], (200, 2))).max() < 10


if __name__ == "__main__":
    print("BirthSIM vs backstepping_full.derive (max abs, max rel):", birthsim_measure())
    for nm in ROBOTS:
        print(f"{nm}: Lyapunov |dV - (b)| / scale, / |(b)|:", lyapunov_measure(nm))
        print(f"{nm}: central differences:", fd_measure(nm))
    for w in (True, False):
        print(f"deflection (F_hat {'= F' if w else '= 0'}):", deflection_measure(w))
    print("Coulomb direction re-evaluated (max |v| m/s, |K e - F| / |F|) at T_REST:", coulomb_measure())
