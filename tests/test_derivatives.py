"""Acceptance 2: derived derivatives against central finite differences.

(a) dF*_pneu2/dt and dF*_pneu1/dt of ``virtual_controls`` (the derivatives the laws of
    steps 3 and 7 need, App. A) along trajectories of the control model (21) and of
    references moving consistently with their rates (eq. 22);
(b) eq. (16): the rates of F_pneu and K_pneu that ``control_model_rhs`` returns, against
    F_pneu (8) and K_pneu (15) differentiated along pressure trajectories of the
    polytropic model (13), typed here in numpy with the A-T transform (14);
(c) the plant's Jacobians: CasADi's symbolic jacobian of ``plant_rhs`` (and
    ``plant_rhs_flows``) against central differences of the compiled function, under
    both friction laws of the plant (eq. 9 and LuGre);
(d) the joint reference jet of ``joint_reference``: each derivative is the time
    derivative of the one before.

Central differences use the step eps^(1/3) times a scale (time scale or input
magnitude), so truncation and rounding errors are both about eps^(2/3) ~ 4e-11 relative
to the scale; the tolerances below leave a margin of a few decades over what was
measured, and are far below the size of any missing or wrong term.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from birthsim import symbolic, valve_maps
from birthsim_models import layout as L
from birthsim_models import params

from conftest import FD_STEP, Sampler, advance_reference, assert_close, central_difference, lugre_params, rk4

N_TRAJ = 50


# ----------------------------------------------------------------------------- (a)

def test_virtual_control_rates_along_control_model(lib, sampler):
    """d/dt F*(X(t), ref(t)) by central differences equals dF2s, dF1s.

    The Coulomb direction ``sgn`` is an input held constant (backstepping.py: the sign is
    not differentiated, as b_2 = F_v2 in eq. 31); the trajectory is integrated with the
    same ``sgn``.  The control u is arbitrary: dF* must not depend on it (strict feedback).
    Time step eps^(1/3) x 10 ms (the fastest loop, 1/C4 = 5 ms, paper s7).
    """
    dt = FD_STEP * 1e-2
    for _ in range(N_TRAJ):
        X, ref = sampler.X(), sampler.ref()
        C = sampler.gains(np.array([ref[0], ref[4]]))
        sgn = sampler.u(-1, 1, 2)
        u = sampler.virtual_flows()
        f = lambda X_: lib.control_model_rhs(X=X_, u=u, sgn=sgn)
        at = lambda t, X_: lib.virtual_controls(X=X_, ref=advance_reference(ref, t), C=C, sgn=sgn)
        now, fwd, bwd = at(0.0, X), at(dt, rk4(f, X, dt)), at(-dt, rk4(f, X, -dt))
        for name in ("F2s", "F1s"):
            fd = (fwd[name] - bwd[name]) / (2 * dt)
            # floor: the force itself per 10 ms, i.e. a rate that moves F* by 1e-6 of itself
            assert_close(fd, now["d" + name], rtol=1e-6, scale=abs(now[name]) / 1e-2,
                         what=f"d{name}/dt vs central difference at X={X}, ref={ref}, C={C}, sgn={sgn}")


def test_virtual_control_rates_do_not_depend_on_the_control(lib, sampler):
    """Strict-feedback form (21): dF* is the same whatever u drives the trajectory."""
    X, ref = sampler.X(), sampler.ref()
    C = sampler.gains(np.array([ref[0], ref[4]]))
    dt = FD_STEP * 1e-2
    rates = []
    for _ in range(3):
        u = sampler.virtual_flows()
        f = lambda X_: lib.control_model_rhs(X=X_, u=u, sgn=np.zeros(2))
        at = lambda t, X_: lib.virtual_controls(X=X_, ref=advance_reference(ref, t), C=C, sgn=np.zeros(2))
        rates.append([(at(dt, rk4(f, X, dt))[n] - at(-dt, rk4(f, X, -dt))[n]) / (2 * dt) for n in ("F2s", "F1s")])
    rates = np.array(rates)
    assert_close(rates[1:], np.broadcast_to(rates[0], rates[1:].shape), rtol=1e-6,
                 scale=np.abs(rates[0]), what="dF*/dt for different controls u")


# ----------------------------------------------------------------------------- (b)

def polytropic_pressure_rates(Pch, q, qdot, u, P):
    """Eq. (13) with the chamber flows from eq. (14), numpy.

    Pch = (P_p1, P_n1, P_p2, P_n2), q = (y1, y2), qdot = (v1, v2),
    u = (q_mA2, q_mT2, q_mA1, q_mT1) (eq. 20).  Eq. (14) is typed as printed,
    [q_mA; q_mT] = l/2 [[1/Lp, -1/Ln], [1/Lp, 1/Ln]] [q_mp; q_mn], and solved for the chamber
    flows; L_p = l/2 + y, L_n = l/2 - y (below eq. 13); T = ctl_T, k = ctl_k.
    """
    k, rT = P["ctl_k"], P["r"] * P["ctl_T"]
    out = np.empty(4)
    for cyl, ip, iu in ((1, 0, 2), (2, 2, 0)):
        Sp, Sn, l = P[f"S_p{cyl}"], P[f"S_n{cyl}"], P[f"l{cyl}"]
        y, v = q[cyl - 1], qdot[cyl - 1]
        Lp, Ln = l / 2 + y, l / 2 - y
        A = l / 2 * np.array([[1 / Lp, -1 / Ln], [1 / Lp, 1 / Ln]])
        q_p, q_n = np.linalg.solve(A, u[iu:iu + 2])
        out[ip] = k / (Sp * Lp) * (rT * q_p - Pch[ip] * Sp * v)
        out[ip + 1] = k / (Sn * Ln) * (rT * q_n + Pch[ip + 1] * Sn * v)
    return out


def printed_eq16(X, u, P):
    """dF_pneu/dt, dK_pneu/dt of eq. (16) as printed, and the sum of the magnitudes of
    their terms (the scale of the cancellation), in the X order (entries 2, 3, 6, 7)."""
    k, rT = P["ctl_k"], P["r"] * P["ctl_T"]
    A1, A2, B2 = 2 * (k + 1), k * (k + 1), k**2 * rT
    val, scale = [], []
    for cyl, iX, iu in ((2, 0, 0), (1, 4, 2)):
        l = P[f"l{cyl}"]
        y, v, F, K = X[iX:iX + 4]
        qA, qT = u[iu:iu + 2]
        LpLn = (l / 2 + y) * (l / 2 - y)
        B1 = 2 * k**2 * rT / l
        dF_terms = [2 * k * rT / l * qA, -K * v]
        dK_terms = [A1 * v * y * K / LpLn, -A2 * v * F / LpLn, -B1 * y * qA / LpLn, B2 * qT / LpLn]
        val += [sum(dF_terms), sum(dK_terms)]
        scale += [sum(map(abs, dF_terms)), sum(map(abs, dK_terms))]
    return np.array(val), np.array(scale)


def test_eq16_against_polytropic_pressure_trajectories(lib, sampler):
    """Rates of (F_pneu, K_pneu) in control_model_rhs = d/dt of (8), (15) along (13), (14).

    The pistons move at constant speed, y(t) = y + v t; the pressures follow eq. (13)
    (numpy, RK4); F(t) = f_pneu(P(t)), K(t) = k_pneu(y(t), P(t)) from the library.
    Time step eps^(1/3) x 0.1 s (P / (dP/dt) is about 0.1 s at these flows).
    """
    P = params.as_dict(params.defaults())
    dt = FD_STEP * 0.1
    for _ in range(N_TRAJ):
        q, qdot, Pch, u = sampler.q(), sampler.qdot(), sampler.pressures(), sampler.virtual_flows()
        X = sampler.X(q, qdot, Pch)
        rhs = lib.control_model_rhs(X=X, u=u, sgn=sampler.u(-1, 1, 2))[[2, 3, 6, 7]]

        def FK(t):
            f = lambda s: np.append(polytropic_pressure_rates(s[:4], q + qdot * s[4], qdot, u, P), 1.0)
            s = rk4(f, np.append(Pch, 0.0), t)
            F = lib.f_pneu(P=s[:4]).F_pneu
            K = lib.k_pneu(q=q + qdot * t, P=s[:4])
            return np.array([F[1], K[1], F[0], K[0]])

        fd = (FK(dt) - FK(-dt)) / (2 * dt)
        _, scale = printed_eq16(X, u, P)
        assert_close(fd, rhs, rtol=1e-7, scale=scale,
                     what=f"(dF2, dK2, dF1, dK1) vs d/dt of (8), (15) along (13) at q={q}, v={qdot}, P={Pch}, u={u}")


def test_eq16_as_printed(lib, sampler):
    """The derived rates equal the paper's printed eq. (16) (A1 = 2(k+1), A2 = k(k+1),
    B1 = 2 k^2 r T / l, B2 = k^2 r T), to rounding of the cancellation between its terms."""
    P = params.as_dict(params.defaults())
    for _ in range(N_TRAJ):
        X, u = sampler.X(), sampler.virtual_flows()
        want, scale = printed_eq16(X, u, P)
        got = lib.control_model_rhs(X=X, u=u, sgn=sampler.u(-1, 1, 2))[[2, 3, 6, 7]]
        assert_close(got, want, rtol=1e-11, scale=scale, what=f"eq. (16) at X={X}, u={u}")


# ----------------------------------------------------------------------------- (c)

# Typical magnitudes of the inputs, for the finite-difference steps and the error scale:
# y (m), v (m/s), P (Pa), T (K), zb (m, the LuGre bristles: F_s / sigma0), U (V) or q_m (kg/s), F_cart (N).
TYPICAL = {"x": [0.1, 0.1, 0.5, 0.5] + [1e5] * 4 + [300.0] * 4 + [1e-4] * 2, "U": [1.0] * 4, "q_m": [1e-3] * 4,
           "F_cart": [10.0, 10.0]}
N_X = L.STATE.size


def _away_from_grid(rng, v, lo, step):
    """Values moved into the middle 60 % of their cell of a grid lo + k step.

    The valve map is bilinear on a 0.05 V x 0.05 bar grid (codegen/valve_map.py): its
    derivative jumps on the grid lines, where a central difference averages two slopes.
    """
    k = np.floor((np.asarray(v) - lo) / step)
    return lo + step * (k + rng.uniform(0.2, 0.8, np.shape(v)))


@pytest.mark.parametrize("law", ["eq9", "lugre"])
@pytest.mark.parametrize("name", ["plant_rhs", "plant_rhs_flows"])
def test_plant_jacobian(name, law, lib, rng):
    """J = d xdot / d (x, U or q_m, F_cart): symbolic (CasADi) vs central differences (C).

    Both friction laws of the plant (eq. 9; LuGre, friction_lugre = 1, where the velocity
    and bristle columns carry the bristle rate and sigma0 z + sigma1 dz/dt).
    Entry-wise tolerance 1e-6 (|J_ij| + s_i / t_j), with t_j the typical size of input j and
    s_i = max_j |J_ij| t_j the size of the change of output i over typical input changes.
    """
    f = symbolic.functions(lib.manifest)[name]
    w_name = f.name_in(1)                                    # "U" or "q_m"
    x, w, F = ca.MX.sym("x", N_X), ca.MX.sym("w", 4), ca.MX.sym("F", 2)
    p = ca.MX.sym("p", params.N_PARAMS)
    z = ca.vertcat(x, w, F)
    vmap = [ca.DM(valve_maps.default().vector)] if "valve_map" in f.name_in() else []   # plant_rhs reads the map
    jac = ca.Function("plant_jacobian", [z, p], [ca.jacobian(f(x, w, F, *vmap, p), z)])
    typical = np.array(TYPICAL["x"] + TYPICAL[w_name] + TYPICAL["F_cart"])
    p0 = params.defaults() if law == "eq9" else lugre_params()
    sampler = Sampler(lib, rng, p0)
    # The friction's tanh(v / v_sgn) bends on the scale v_sgn = 2 mm/s (LuGre's g(v) on
    # v_s = 10 mm/s): near v = 0 the velocity steps are scaled by v_sgn, not by the typical speed.
    step_floor = typical.copy()
    step_floor[2:4] = params.as_dict(p0)["v_sgn"]
    compiled = getattr(lib, name)
    for _ in range(N_TRAJ):
        xx = sampler.x()
        xx[4:8] = _away_from_grid(rng, xx[4:8], 1e5, 5e3)
        if w_name == "U":
            ww = _away_from_grid(rng, sampler.voltages(), 0.0, 0.05)
        else:   # keep clear of q_m = 0, where T_m of eq. (11) switches between T_s and T
            ww = sampler.chamber_flows()
            ww = np.sign(ww) * np.maximum(np.abs(ww), 1e-5)
        z0 = np.concatenate([xx, ww, sampler.u(-50, 50, 2)])
        steps = FD_STEP * np.maximum(np.abs(z0), step_floor)
        fd = central_difference(lambda zz: compiled(x=zz[:N_X], **{w_name: zz[N_X:N_X + 4]}, F_cart=zz[N_X + 4:],
                                                    p=p0), z0, steps)
        J = np.array(jac(z0, p0))
        s_out = np.max(np.abs(J) * typical, axis=1)
        assert_close(fd, J, rtol=1e-6, scale=s_out[:, None] / typical[None, :],
                     what=f"{name} Jacobian at x={xx}, {w_name}={ww}")


# ----------------------------------------------------------------------------- (d)

def test_joint_reference_jet(lib, sampler):
    """joint_reference: v_d = d q_d/dt, a_d = d v_d/dt, j_d = d a_d/dt (eqs. 4, 22), along a
    Cartesian reference with constant third derivative; q_d = IKM(pos)."""
    dt = FD_STEP * 0.1
    for _ in range(N_TRAJ):
        jet = sampler.pos_jet()

        def at(t):
            p0, p1, p2, p3 = jet.T
            shifted = np.column_stack([p0 + p1 * t + p2 * t**2 / 2 + p3 * t**3 / 6,
                                       p1 + p2 * t + p3 * t**2 / 2, p2 + p3 * t, p3])
            return lib.joint_reference(pos_jet=shifted)

        now, fwd, bwd = at(0.0), at(dt), at(-dt)
        assert_close(now.q_d, lib.ikm(pos=jet[:, 0]), rtol=1e-14, scale=0.1, what="q_d vs ikm")
        for lower, upper in (("q_d", "v_d"), ("v_d", "a_d"), ("a_d", "j_d")):
            fd = (fwd[lower] - bwd[lower]) / (2 * dt)
            assert_close(fd, now[upper], rtol=1e-6, scale=np.max(np.abs(now[upper])),
                         what=f"d {lower}/dt vs {upper} for jet {jet.tolist()}")
