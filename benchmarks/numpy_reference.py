"""The BirthSIM closed loop written by hand in NumPy/SciPy: what a user without the toolchain writes.

Benchmark path 3 of ``make bench`` (and the reference checked by
``tests/test_bench_reference.py``).  Nothing here is generated or symbolic: the plant and
the backstepping controller are typed from the paper's equations (Herzig et al., CEP 2018),
corrected where the toolchain's derivation differs from the print, and integrated with
``scipy.integrate.solve_ivp``.  Only data is shared with the project: the parameter table
(``birthsim_models.params``, pure Python: values and packing order) and the valve map
file (read by ``birthsim_codegen.valve_map.read``).

Plant (12 states, SI, pressures absolute)::

    x = (y1, y2, v1, v2, P_p1, P_n1, P_p2, P_n2, T_p1, T_n1, T_p2, T_n2)

- mechanics, eq. (5) with the point-mass M, C of eq. (6) and the G of eq. (9) in closed form
  (M is diagonal: J's columns are orthogonal), friction D of eq. (9) with sgn(v) replaced by
  tanh(v / v_sgn), f_e = J^T F_cart (eq. 66), penalty end stops beyond +/- l/2;
- chambers, eq. (11) with dead volumes V0, T_m = T_s when filling, convective exchange over
  the wetted wall (as in ``models/thermo.py``);
- valves: the map file, bilinear in (U, P) with the inputs clamped to the grid, times the
  plant's ``valve_gain`` (1 by default: the controllers' map is the plant's valves).

Controller: the backstepping laws of section 5 on the control model (13)-(21), written out:
F*_pneu2 (28), F*_pneu1 (44) with the Coriolis term 2 M r2 v1 v2 / (d6^2 cos th5) of the
control model (18) (the print has M r2 v1 v2), their time derivatives by the chain rule
along the control model with the Coulomb sign held constant (b_2 = F_v2, NOTES 1; Appendix A
written out here for the exact theta1(y1), cos theta5(y1) of eqs. (2), (7), not the
linearisation (17)), q_mA from (31), (47) in the form dz_F/dt = -C_F z_F - K_iF z_Fi - g z_v,
q_mT from (36), (52) with the sign + 2 y q_mA / l in both (the print of (52) has -), gains
C1, C2, C5, C6 from eq. (63) with (67) at the reference position; then the inverse A-T
transform (14) and the inverse valve map (row-wise inverse on a grid uniform in
sigma = sgn(s) sqrt|s|, s the flow normalised by what the valve can deliver at that pressure).

Loop: controller every ``dt_control`` (1 ms) on (y, v, P), zero-order hold of the voltages and
the external force; integrator states advanced by forward Euler; the plant integrated between
control instants either by

- ``method="RK45"``: ``solve_ivp`` (Dormand-Prince, adaptive) restarted at every control
  instant, valve flows re-read from the map at every right-hand-side evaluation (the
  straightforward way), or
- ``method="RK4"``: a fixed-step classical RK4 of ``dt_plant`` (0.1 ms) with the four valve
  flows read at the start of each step and held over it, which is exactly what the
  generated ``plant_step`` does (so this variant checks the hand-written model against the
  generated one to round-off).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from scipy.integrate import solve_ivp

from birthsim_codegen import valve_map as _valve_map
from birthsim_models import params as _params

REPO = Path(__file__).resolve().parents[1]
N_STATE = 12


def param_view(p) -> SimpleNamespace:
    """Attribute access to a parameter vector in the table's packing order."""
    return SimpleNamespace(**_params.as_dict(np.asarray(p, float)))


# ----------------------------------------------------------------------------- valve map

class _Bilinear:
    """Bilinear interpolation on a rectangular grid, inputs clamped to the grid: v[i, j] at (a[i], b[j])."""

    def __init__(self, a, b, v):
        self.a, self.b, self.v = np.asarray(a, float), np.asarray(b, float), np.asarray(v, float)

    def __call__(self, a, b):
        a = np.clip(a, self.a[0], self.a[-1])
        b = np.clip(b, self.b[0], self.b[-1])
        i = np.clip(np.searchsorted(self.a, a, side="right") - 1, 0, self.a.size - 2)
        j = np.clip(np.searchsorted(self.b, b, side="right") - 1, 0, self.b.size - 2)
        ta = (a - self.a[i]) / (self.a[i + 1] - self.a[i])
        tb = (b - self.b[j]) / (self.b[j + 1] - self.b[j])
        v = self.v
        return ((1 - ta) * (1 - tb) * v[i, j] + ta * (1 - tb) * v[i + 1, j]
                + (1 - ta) * tb * v[i, j + 1] + ta * tb * v[i + 1, j + 1])


class ValveMap:
    """The characterization map (flow versus pressure and voltage) and its row-wise inverse."""

    def __init__(self, path=REPO / "data" / "valve" / "mpye5_m5_010b_synthetic.csv", n_sigma: int = 401):
        U, P, Q = _valve_map.read(path)
        self.forward = _Bilinear(P, U, Q)                  # q_m(P, U)
        # Inverse, row by row, on the rows where the valve can both fill and exhaust.
        ok = (Q[:, 0] < 0) & (Q[:, -1] > 0)
        rows = np.flatnonzero(ok)
        self.inv_P = P[rows]
        self.q_max, self.q_min = Q[rows, -1], Q[rows, 0]
        sigma = np.linspace(-1.0, 1.0, n_sigma)
        s = np.sign(sigma) * sigma**2
        inv = np.empty((rows.size, n_sigma))
        for k, r in enumerate(rows):
            q = np.where(s >= 0, s * Q[r, -1], -s * Q[r, 0])
            inv[k] = np.interp(q, Q[r], U)
        self.inverse = _Bilinear(self.inv_P, sigma, inv)   # U(P, sigma)

    def flow(self, U, Pch):
        """Chamber mass flows (kg/s) for voltages U (V) at chamber pressures Pch (Pa)."""
        return self.forward(Pch, U)

    def voltage(self, q_req, Pch):
        """Voltages for the requested flows, saturated to what each valve delivers: (U, q_sat)."""
        pc = np.clip(Pch, self.inv_P[0], self.inv_P[-1])
        qmax = np.interp(pc, self.inv_P, self.q_max)
        qmin = np.interp(pc, self.inv_P, self.q_min)
        s = np.clip(np.where(q_req >= 0, q_req / qmax, q_req / -qmin), -1.0, 1.0)
        q_sat = np.where(s >= 0, s * qmax, -s * qmin)
        sigma = np.sign(s) * np.sqrt(np.abs(s))
        return self.inverse(pc, sigma), q_sat


def plant_flows(valves: ValveMap, U, Pch, P):
    """The plant's chamber mass flows (kg/s): the map scaled by the plant parameter valve_gain."""
    return P.valve_gain * valves.flow(U, Pch)


# ----------------------------------------------------------------------------- kinematics

def _triangle(y1, P):
    """theta1, cos(theta1 - gamma3), cos(theta5), d theta1/d y1 (eqs. 2, 7, 10)."""
    r4 = y1 + P.k1
    s1 = (r4 * r4 - P.d3**2 - P.d6**2) / (2 * P.d3 * P.d6)
    s5 = (r4 * r4 + P.d6**2 - P.d3**2) / (2 * r4 * P.d6)
    c1 = math.sqrt(1 - s1 * s1)
    c5 = math.sqrt(1 - s5 * s5)
    th1 = P.gamma3 - math.asin(s1)
    dth1 = -r4 / (P.d3 * P.d6 * c1)
    return th1, c1, c5, dth1


def ikm(x_c, y_c, P):
    """(y1, y2) from the end-effector position, eqs. (4), (10)."""
    th1 = math.atan2(x_c, -y_c)
    r2 = -y_c * math.cos(th1) + x_c * math.sin(th1)
    r4 = math.sqrt(P.d3**2 + P.d6**2 - 2 * P.d3 * P.d6 * math.sin(th1 - P.gamma3))
    return r4 - P.k1, r2 - P.k2


def fkm(y1, y2, P):
    th1 = _triangle(y1, P)[0]
    r2 = y2 + P.k2
    return r2 * math.sin(th1), -r2 * math.cos(th1)


# ----------------------------------------------------------------------------- plant

def plant_rhs(x, qm, F_cart, P):
    """dx/dt for chamber mass flows qm (kg/s, P1, N1, P2, N2) and end-effector force F_cart (N)."""
    y1, y2, v1, v2 = x[0], x[1], x[2], x[3]
    r4, r2 = y1 + P.k1, y2 + P.k2
    th1, c1, c5, dth1 = _triangle(y1, P)
    sth, cth = math.sin(th1), math.cos(th1)
    d3, d6, M = P.d3, P.d6, P.M
    # eq. (6): M (diagonal) and C; eq. (9): G
    M11 = M * r2**2 * r4 / (d3 * d6**2 * c1 * c5)
    C1 = M * r2 * v1 / (d3 * d6**2 * c1 * c5) * (
        2 * v2 * r4 + r2 * v1 * (r4**2 * (r4**2 - d3**2 - d6**2) / (2 * d3**2 * d6**2 * c1**2) + 1))
    C2 = -M * v1**2 * r4**2 * r2 / (d3**2 * d6**2 * c1**2)
    G1 = -M * P.g * r2 * sth / (d6 * c5)
    G2 = -M * P.g * cth
    # eq. (9): friction (smoothed sign), pneumatic forces (8); eq. (66): f_e = J^T F
    D1 = P.F_c1 * math.tanh(v1 / P.v_sgn) + P.F_v1 * v1
    D2 = P.F_c2 * math.tanh(v2 / P.v_sgn) + P.F_v2 * v2
    Pp1, Pn1, Pp2, Pn2 = x[4], x[5], x[6], x[7]
    f1 = Pp1 * P.S_p1 - Pn1 * P.S_n1 - P.P_atm * (P.S_p1 - P.S_n1)
    f2 = Pp2 * P.S_p2 - Pn2 * P.S_n2 - P.P_atm * (P.S_p2 - P.S_n2)
    Fx, Fy = F_cart[0], F_cart[1]
    fe1 = r2 * dth1 * (cth * Fx + sth * Fy)
    fe2 = sth * Fx - cth * Fy
    # end stops: penalty spring-damper beyond +/- l/2
    stops = []
    for y, v, l in ((y1, v1, P.l1), (y2, v2, P.l2)):
        pen = max(y - l / 2, 0.0) + min(y + l / 2, 0.0)
        stops.append(-P.k_stop * pen - (P.b_stop * v if pen != 0 else 0.0))
    a1 = (f1 + fe1 + stops[0] - C1 - D1 - G1) / M11
    a2 = (f2 + fe2 + stops[1] - C2 - D2 - G2) / M
    # eq. (11), four chambers
    dx = np.empty(N_STATE)
    dx[0], dx[1], dx[2], dx[3] = v1, v2, a1, a2
    g = P.gamma
    for i, (y, v, l, S, V0, sg, rod) in enumerate((
            (y1, v1, P.l1, P.S_p1, P.V0_p1, 1, 0.0), (y1, v1, P.l1, P.S_n1, P.V0_n1, -1, P.rod_perim1),
            (y2, v2, P.l2, P.S_p2, P.V0_p2, 1, 0.0), (y2, v2, P.l2, P.S_n2, P.V0_n2, -1, P.rod_perim2))):
        L = l / 2 + sg * y
        Lc = max(L, 0.0)
        V = V0 + S * Lc
        dV = sg * S * v if L > 0 else 0.0
        wall = math.pi * P.D_bore * (Lc + V0 / S) + 2 * S + rod * Lc
        Pc, Tc, q = x[4 + i], x[8 + i], qm[i]
        Tm = P.T_s if q > 0 else Tc
        heat = P.h * wall * (P.T_env - Tc)
        dx[4 + i] = g / V * (P.r * Tm * q - Pc * dV) + (g - 1) / V * heat
        dx[8 + i] = Tc / (Pc * V) * ((1 - g) * dV * Pc + P.r * (g * Tm - Tc) * q + heat * (g - 1))
    return dx


# ----------------------------------------------------------------------------- controller

def gains(y_d1, y_d2, sched, P):
    """C1, C2, C5, C6 of eq. (63), with K_cl1, K_cl2 from eq. (67), at the reference position."""
    K_x, K_y, B1, B2 = sched[0], sched[1], sched[2], sched[3]      # the paper's schedule; a 5th K_clxy unused
    th1, _, c5, dth1 = _triangle(y_d1, P)
    r2 = y_d2 + P.k2
    J00, J10 = r2 * math.cos(th1) * dth1, r2 * math.sin(th1) * dth1      # d(x_c, y_c)/dy1
    J01, J11 = math.sin(th1), -math.cos(th1)                              # d(x_c, y_c)/dy2
    K1 = K_x * J00**2 + K_y * J10**2
    K2 = K_x * J01**2 + K_y * J11**2
    m1 = P.M * r2**2 / (P.d6**2 * c5)

    def pair(m, K, B):
        sq = math.sqrt(max(B * B - 4 * m * (K - m), 0.0))
        return (B + sq) / (2 * m), (B - sq) / (2 * m)

    C1, C2 = pair(P.M, K2, B2)
    C5, C6 = pair(m1, K1, B1)
    return C1, C2, C5, C6


class Backstepping:
    """The backstepping position and stiffness controller of section 5, hand-written."""

    def __init__(self, p_ctl, valves: ValveMap):
        self.P = param_view(p_ctl)
        self.valves = valves

    def __call__(self, meas, ref, sched, xi):
        """(U (4), xi_dot (2), z (8)) for meas = (y1, y2, v1, v2, P_p1, P_n1, P_p2, P_n2)."""
        P = self.P
        y1, y2, v1, v2, Pp1, Pn1, Pp2, Pn2 = (float(m) for m in meas)
        yd1, vd1, ad1, jd1, yd2, vd2, ad2, jd2, Kd1, dKd1, Kd2, dKd2 = (float(r) for r in ref)
        C1, C2, C5, C6 = gains(yd1, yd2, sched, P)
        k, rT, M, d6 = P.ctl_k, P.r * P.ctl_T, P.M, P.d6
        A1, A2, B2 = 2 * (k + 1), k * (k + 1), k * k * rT                  # eq. (16)
        # state of the control model, eqs. (8), (15), (20)
        Lp1, Ln1, Lp2, Ln2 = P.l1 / 2 + y1, P.l1 / 2 - y1, P.l2 / 2 + y2, P.l2 / 2 - y2
        F1, F2 = Pp1 * P.S_p1 - Pn1 * P.S_n1, Pp2 * P.S_p2 - Pn2 * P.S_n2
        K1 = k * (Pp1 * P.S_p1 / Lp1 + Pn1 * P.S_n1 / Ln1)
        K2 = k * (Pp2 * P.S_p2 / Lp2 + Pn2 * P.S_n2 / Ln2)
        Fext1, Fext2 = P.P_atm * (P.S_p1 - P.S_n1), P.P_atm * (P.S_p2 - P.S_n2)
        sgn1, sgn2 = math.tanh(v1 / P.ctl_v_sgn), math.tanh(v2 / P.ctl_v_sgn)   # held constant below
        Ff1, Ff2 = P.F_c1 * sgn1 + P.F_v1 * v1, P.F_c2 * sgn2 + P.F_v2 * v2
        # control-model mechanics (18): exact theta1(y1), cos theta5(y1)
        th1, _, c5, dth1 = _triangle(y1, P)
        sth, cth = math.sin(th1), math.cos(th1)
        r4, r2 = y1 + P.k1, y2 + P.k2
        u5 = 1 / c5
        s5 = (r4 * r4 + d6**2 - P.d3**2) / (2 * r4 * d6)
        du5 = s5 * (r4 * r4 - d6**2 + P.d3**2) / (2 * r4 * r4 * d6) * u5**3   # d(1/cos th5)/dy1
        m1 = M * r2**2 * u5 / d6**2
        dv2 = (F2 - Fext2 - Ff2) / M
        dv1 = (F1 - Fext1 - Ff1 - 2 * M * r2 * v2 * v1 * u5 / d6**2 + M * P.g * r2 * sth * u5 / d6) / m1

        # --- cylinder 2: steps 1-3 (23)-(31), step 4 (34)-(36)
        z1 = y2 - yd2
        z2 = v2 - vd2 + C1 * z1
        W2 = ad2 - C1 * (v2 - vd2) - z1 - C2 * z2
        dW2 = jd2 - C1 * (dv2 - ad2) - (v2 - vd2) - C2 * (dv2 - ad2 + C1 * (v2 - vd2))
        F2s = Fext2 + Ff2 + M * W2                                           # (28)
        dF2s = P.F_v2 * dv2 + M * dW2
        z3 = F2 - F2s
        qA2 = P.l2 / (2 * k * rT) * (dF2s - P.C3 * z3 - P.Ki3 * xi[0] - z2 / M + K2 * v2)
        z4 = K2 - Kd2
        qT2 = ((dKd2 - P.C4 * z4) * Lp2 * Ln2 - A1 * v2 * y2 * K2 + A2 * v2 * F2) / B2 + 2 * y2 * qA2 / P.l2

        # --- cylinder 1: steps 5-7 (39)-(47), step 8 (50)-(52)
        z5 = y1 - yd1
        z6 = v1 - vd1 + C5 * z5
        W1 = ad1 - C5 * (v1 - vd1) - z5 - C6 * z6
        dW1 = jd1 - C5 * (dv1 - ad1) - (v1 - vd1) - C6 * (dv1 - ad1 + C5 * (v1 - vd1))
        a_m, a_c, a_g = M / d6**2, 2 * M / d6**2, M * P.g / d6
        F1s = Fext1 + Ff1 + a_m * r2**2 * u5 * W1 + a_c * r2 * u5 * v1 * v2 - a_g * r2 * u5 * sth   # (44)
        # Appendix A, written out: d/dt along the control model, y1-dependence through 1/cos th5, theta1
        dF1s = (P.F_v1 * dv1
                + a_m * (2 * r2 * v2 * u5 * W1 + r2**2 * du5 * v1 * W1 + r2**2 * u5 * dW1)
                + a_c * (v2 * u5 * v1 * v2 + r2 * du5 * v1 * v1 * v2 + r2 * u5 * (dv1 * v2 + v1 * dv2))
                - a_g * (v2 * u5 * sth + r2 * du5 * v1 * sth + r2 * u5 * cth * dth1 * v1))
        z7 = F1 - F1s
        qA1 = P.l1 / (2 * k * rT) * (dF1s - P.C7 * z7 - P.Ki7 * xi[1] - z6 / m1 + K1 * v1)
        z8 = K1 - Kd1
        qT1 = ((dKd1 - P.C8 * z8) * Lp1 * Ln1 - A1 * v1 * y1 * K1 + A2 * v1 * F1) / B2 + 2 * y1 * qA1 / P.l1

        # inverse A-T transform (14), then the inverse valve map
        q_req = np.array([Lp1 * (qA1 + qT1) / P.l1, Ln1 * (qT1 - qA1) / P.l1,
                          Lp2 * (qA2 + qT2) / P.l2, Ln2 * (qT2 - qA2) / P.l2])
        U, _ = self.valves.voltage(q_req, np.array([Pp1, Pn1, Pp2, Pn2]))
        return U, np.array([z3, z7]), np.array([z1, z2, z3, z4, z5, z6, z7, z8])


# ----------------------------------------------------------------------------- loop

@dataclass
class Run:
    x: np.ndarray        # (n, 12) plant state at the start of each control period
    U: np.ndarray        # (n, 4) voltages held over each period
    xi: np.ndarray       # (n, 2) controller integrators at the start of each period
    z: np.ndarray        # (n, 8) backstepping errors
    x_final: np.ndarray
    n_rhs: int           # right-hand-side evaluations (RK45) or 4 x steps (RK4)


def simulate(x0, ref, sched, fext, p_plant, p_ctl, dt_control=1e-3, dt_plant=1e-4, method="RK45",
             rtol=1e-6, atol=None, valves: ValveMap | None = None, xi0=None) -> Run:
    """Closed loop over len(ref) control periods from plant state x0 and integrators xi0 (default 0).

    ref (n, 12), sched (n, 5), fext (n, 2): one row per control period, as the generated
    simulator takes them (``birthsim.sim.prepare``).  ``rtol``, ``atol`` are solve_ivp's
    (RK45 only); the default atol is 1e-6 of each state's scale.
    """
    valves = valves or ValveMap()
    P = param_view(p_plant)
    ctl = Backstepping(p_ctl, valves)
    n = len(ref)
    x = np.array(x0, float)
    xi = np.zeros(2) if xi0 is None else np.array(xi0, float)
    out = Run(np.empty((n, N_STATE)), np.empty((n, 4)), np.empty((n, 2)), np.empty((n, 8)), x, 0)
    if atol is None:
        # 1e-6 of each state's scale: 0.1 m, 1 m/s, 1e5 Pa, 300 K
        atol = 1e-6 * np.r_[0.1, 0.1, 1.0, 1.0, [1e5] * 4, [300.0] * 4]
    n_sub = int(round(dt_control / dt_plant))
    n_rhs = 0
    for k in range(n):
        U, xi_dot, z = ctl(x[:8], ref[k], sched[k], xi)
        out.x[k], out.U[k], out.xi[k], out.z[k] = x, U, xi, z
        xi = xi + dt_control * xi_dot
        F = fext[k]
        if method == "RK45":
            sol = solve_ivp(lambda t, s, U=U, F=F: plant_rhs(s, plant_flows(valves, U, s[4:8], P), F, P),
                            (0.0, dt_control), x, method="RK45", rtol=rtol, atol=atol)
            if not sol.success:
                raise RuntimeError(f"solve_ivp failed at period {k}: {sol.message}")
            x = sol.y[:, -1].copy()
            n_rhs += sol.nfev
        elif method == "RK4":
            h = dt_plant
            for _ in range(n_sub):
                q = plant_flows(valves, U, x[4:8], P)
                f = lambda s, q=q, F=F: plant_rhs(s, q, F, P)  # noqa: E731
                k1 = f(x)
                k2 = f(x + h / 2 * k1)
                k3 = f(x + h / 2 * k2)
                k4 = f(x + h * k3)
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            n_rhs += 4 * n_sub
        else:
            raise ValueError(f"method {method!r}: RK45 or RK4")
        if not (np.all(np.isfinite(x)) and np.all(x[4:] > 0)):
            raise RuntimeError(f"reference simulation diverged in period {k}: x = {x}")
    out.x_final, out.n_rhs = x, n_rhs
    return out


def initial_state(x_c, y_c, P0, T0, p_plant):
    """At rest at (x_c, y_c), all chambers at P0, T0."""
    y1, y2 = ikm(x_c, y_c, param_view(p_plant))
    return np.r_[y1, y2, 0.0, 0.0, [P0] * 4, [T0] * 4]
