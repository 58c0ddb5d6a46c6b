"""What the paper's stated models imply, re-derived in SymPy (independently of ``models/``).

The premises are the models the paper *states*, taken from :mod:`.paper_forms` (the
canonical :data:`~.paper_forms.FORMS`, never a caller's mutated copy):

- the closed chain of Table 2 (Khalil-Kleinfinger parameters) and its solution (2), which
  check ``eq2`` proves to satisfy the chain's closure;
- the point mass M at O2 (section 3.2) and Lagrange's equations;
- friction (9), pneumatic forces (8), the polytropic chambers (13), the A-T transform (14)
  and the stiffness state (15);
- the control model of section 4: (16) as derived here from (13)-(15), the mechanics (18)
  as stated, no external force;
- the design rule of each backstepping step (section 5), quasi-statics and the Cartesian
  spring of section 6.

Everything else (the laws (28)-(52), Appendix A, the closed-loop relations of section 6)
is derived here and compared with the printed forms by the checks.

Exact zero test.  The cylinder-1 kinematics brings square roots; all of them are one
radical: with R4 = y1 + k1 and Heron's polynomial
``H^2 = 4 d3^2 d6^2 - (R4^2 - d3^2 - d6^2)^2`` (16 times the squared area of the triangle
(d3, d6, r4)), ``cos(theta1 - gamma3) = H/(2 d3 d6)``, ``cos theta3 = H/(2 R4 d3)``,
``cos theta5 = H/(2 R4 d6)``.  :func:`is_zero` rewrites an expression into the field
Q(symbols)(H, sin gamma3, cos gamma3), reduces its numerator modulo ``H^2 = Heron`` and
``sin^2 + cos^2 = 1`` and tests the remainder: a zero remainder is a proof.  The identity
``r4 cos theta5 = d3 cos(theta1 - gamma3)`` of the triangle is a consequence, not an input.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import sympy as sp

from . import notation as n
from .paper_forms import FORMS as STATED, UNDEFINED_SYMBOL_READINGS

# ====================================================================== exact zero test
_R4 = sp.Symbol("R4", positive=True)        # r4 = y1 + k1 > 0
_H = sp.Symbol("H", positive=True)          # sqrt(Heron(R4)) > 0 inside the workspace
_SG, _CG = sp.symbols("S_gamma C_gamma", real=True)
_HERON = 4 * n.d3**2 * n.d6**2 - (_R4**2 - n.d3**2 - n.d6**2) ** 2


def _radical(p: sp.Pow):
    """b^(m/2) with b = c^2 Heron(R4) for a rational c -> (c H)^m; other powers unchanged."""
    if not p.base.has(_R4):
        return p
    c = sp.sqrt(sp.factor(sp.cancel(p.base / _HERON)))
    if any(a.is_Pow and a.exp.is_Rational and a.exp.q != 1 for a in sp.preorder_traversal(c)):
        return p
    return (c * _H) ** (2 * p.exp)


def canonical(expr: sp.Expr) -> sp.Expr:
    """expr in the field of the module docstring (y1 -> R4 - k1, radicals -> H, gamma3 trig -> symbols)."""
    e = sp.sympify(expr).xreplace({n.y1: _R4 - n.k1})
    e = sp.expand_trig(e)
    e = e.xreplace({sp.sin(n.gamma3): _SG, sp.cos(n.gamma3): _CG})
    e = e.replace(lambda x: x.is_Pow and x.exp.is_Rational and x.exp.q == 2, _radical)
    return e


def reduced_numerator(expr: sp.Expr) -> sp.Poly | sp.Expr:
    """The numerator of canonical(expr), reduced modulo H^2 = Heron and S^2 + C^2 = 1 (a Poly, or 0)."""
    num, _ = sp.fraction(sp.together(canonical(expr)))
    if not num.free_symbols:
        return num
    others = sorted(num.free_symbols - {_H, _SG, _CG}, key=lambda s_: s_.name)
    gens = [_H, _SG, _CG] + others
    P = sp.Poly(num, *gens)
    heron, one_minus_c2 = sp.Poly(_HERON, *gens), sp.Poly(1 - _CG**2, *gens)
    groups: dict = {}
    for monom, coeff in P.terms():
        groups.setdefault(monom[:2], {})[(0, 0) + monom[2:]] = coeff
    out = sp.Poly(0, *gens)
    for (a, b), rest in groups.items():
        term = sp.Poly.from_dict(rest, *gens, domain=P.domain)
        term *= heron ** (a // 2) * one_minus_c2 ** (b // 2)
        out += term * sp.Poly(_H ** (a % 2) * _SG ** (b % 2), *gens)
    return out


def is_zero(expr: sp.Expr) -> bool:
    """True if expr vanishes identically on the workspace (a proof); False if it does not."""
    red = reduced_numerator(expr)
    if red == 0 or (isinstance(red, sp.Poly) and red.is_zero):
        return True
    # radicals outside the field (e.g. sqrt(d3^2 - d6^2) at a fixed point): small expressions only
    return sp.count_ops(expr) < 300 and sp.simplify(expr) == 0


# ====================================================================== kinematics: Table 2
def kk_transform(gamma, b, alpha, d, theta, rr):
    """Khalil-Kleinfinger transform a(j) -> j.

    Rot(z, gamma) Trans(z, b) Rot(x, alpha) Trans(x, d) Rot(z, theta) Trans(z, r).
    """
    def rot(axis, a):
        c, s = sp.cos(a), sp.sin(a)
        m = sp.eye(4)
        i, j = (1, 2) if axis == "x" else (0, 1)
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        return m

    def trans(axis, a):
        m = sp.eye(4)
        m[0 if axis == "x" else 2, 3] = a
        return m
    return rot("z", gamma) * trans("z", b) * rot("x", alpha) * trans("x", d) * rot("z", theta) * trans("z", rr)


def chain(theta1, theta3, theta5, rr2, rr4):
    """Frames of Table 2 in R0: {j: 4x4 transform 0 -> j} for j = 1..6 (6 is the cut frame on link 1)."""
    half = sp.pi / 2
    T = {1: kk_transform(0, 0, 0, 0, theta1, 0), 3: kk_transform(n.gamma3, 0, 0, -n.d3, theta3, 0)}
    T[2] = T[1] * kk_transform(0, 0, half, 0, 0, rr2)
    T[4] = T[3] * kk_transform(0, 0, -half, 0, 0, rr4)
    T[5] = T[4] * kk_transform(0, 0, -half, 0, theta5, 0)
    T[6] = T[1] * kk_transform(-half, 0, 0, -n.d6, 0, 0)
    return T


def closure_residuals(theta1, theta3, theta5, rr4):
    """Loop closure of the chain: O5 = O6 and x5 = x6 (the cut joint 5 is revolute about z), planar components."""
    T = chain(theta1, theta3, theta5, n.r2, rr4)
    return {"O5-O6 (x)": T[5][0, 3] - T[6][0, 3], "O5-O6 (y)": T[5][1, 3] - T[6][1, 3],
            "x5-x6 (x)": T[5][0, 0] - T[6][0, 0], "x5-x6 (y)": T[5][1, 0] - T[6][1, 0]}


def end_effector(theta1, rr2):
    """O2 in R0 from the chain (x_c, y_c)."""
    T = chain(theta1, 0, 0, rr2, 0)
    return T[2][0, 3], T[2][1, 3]


@functools.lru_cache(maxsize=1)
def angles():
    """theta1, theta3, theta5 of y1: the closure's solution (2) (proved by check eq2)."""
    th = STATED.eq2()
    return {s: th[name].xreplace({n.r4: n.y1 + n.k1}) for s, name in
            ((n.th1, "theta1"), (n.th3, "theta3"), (n.th5, "theta5"))}


# ====================================================================== bindings
def geometry_bindings() -> dict:
    """Paper symbols of the kinematics and forces -> base-symbol expressions (eqs. 1, 2, 8, 9, 10)."""
    ang = angles()
    b = {n.r4: n.y1 + n.k1, n.r2: n.y2 + n.k2, n.dr4: n.v1, n.dr2: n.v2, **ang,
         n.dth1: sp.diff(ang[n.th1], n.y1) * n.v1, n.dth5: sp.diff(ang[n.th5], n.y1) * n.v1}
    for i, (Ff, Fext) in ((1, (n.F_f1, n.F_pext1)), (2, (n.F_f2, n.F_pext2))):
        c = n.CYL[i]
        b[Ff] = c["F_c"] * c["sgn"] + c["F_v"] * c["v"]
        b[Fext] = STATED.eq8(i)["F_pext"]
    b.update({s: reading for s, (reading, _) in UNDEFINED_SYMBOL_READINGS.items()})
    return b


def bind(expr, bindings: dict):
    """Replace paper symbols by their bindings until none is left (bindings may refer to each other)."""
    e = sp.sympify(expr)
    for _ in range(8):
        new = e.xreplace(bindings)
        if new == e:
            return e
        e = new
    raise RuntimeError("bindings do not terminate")


# ====================================================================== mechanics
def lagrange(T_kin, V_pot, q, qdot):
    """M(q), C(q, qdot), G(q) of  M qddot + C + G = Q  from kinetic energy T and potential V."""
    Mq = sp.Matrix([[sp.diff(T_kin, a, b) for b in qdot] for a in qdot])
    Mdot_qdot = [sum(sp.diff(Mq[i, j], q[m]) * qdot[m] * qdot[j] for j in range(len(q)) for m in range(len(q)))
                 for i in range(len(q))]
    C = [Mdot_qdot[i] - sp.diff(T_kin, q[i]) for i in range(len(q))]
    G = [sp.diff(V_pot, a) for a in q]
    return Mq, C, G


@functools.lru_cache(maxsize=1)
def point_mass_dynamics():
    """(5) for the point mass M at O2 (section 3.2) in q = (y1, y2): M, C, G by Lagrange."""
    th1 = angles()[n.th1]
    xc, yc = end_effector(th1, n.y2 + n.k2)
    q, qd = (n.y1, n.y2), (n.v1, n.v2)
    vel = [sum(sp.diff(c, a) * b for a, b in zip(q, qd, strict=True)) for c in (xc, yc)]
    T_kin = n.M / 2 * (vel[0] ** 2 + vel[1] ** 2)
    return lagrange(T_kin, n.M * n.g * yc, q, qd)


@functools.lru_cache(maxsize=1)
def reduced_dynamics_theta():
    """(18) derived: Lagrange's equations of the point mass in (theta1, r2) with the section-4 assumptions.

    theta1-equation: M r2^2 theta1'' + 2 M r2 r2' theta1' + M g r2 sin theta1 = tau, where the
    piston force does the virtual work F1 dr4 = tau dtheta1, so F1 = (dtheta1/dr4) tau, with the
    exact dtheta1/dr4 of (2); then theta1' and theta1'' are replaced by (17).
    r2-equation: M r2'' - M r2 theta1'^2 - M g cos theta1 = F2 with the centrifugal term and
    the weight dropped (section 4: 'weight projection and centrifugal and Coriolis
    accelerations on the second cylinder are neglected').
    Returns (M11, C1, G1, M22, C2, G2) so that M11 v1' + C1 + G1 = F1, M22 v2' + C2 + G2 = F2.
    """
    th, dth, ddth, rr, drr, ddrr = sp.symbols("th dth ddth rr drr ddrr", real=True)
    T_kin = n.M / 2 * (drr**2 + rr**2 * dth**2)
    V_pot = -n.M * n.g * rr * sp.cos(th)
    Mq, C, G = lagrange(T_kin, V_pot, (th, rr), (dth, drr))
    lhs_th = Mq[0, 0] * ddth + C[0] + G[0]
    lhs_r = Mq[1, 1] * ddrr + C[1] + G[1]
    lin = STATED.eq17()
    ang = angles()
    dth1_dr4 = sp.diff(ang[n.th1], n.y1)
    sub = {th: ang[n.th1], rr: n.y2 + n.k2, drr: n.v2, dth: lin["dtheta1"], ddth: lin["ddtheta1"]}
    F1 = sp.expand(dth1_dr4 * lhs_th.xreplace(sub))
    lhs_r = lhs_r.xreplace({rr: n.y2 + n.k2, drr: n.v2, ddrr: n.dv2})
    F2 = lhs_r.xreplace({n.g: 0}).subs(dth, 0)
    M11 = F1.coeff(n.dv1)
    rest = sp.expand(F1 - M11 * n.dv1)
    G1 = rest.xreplace({n.v1: 0, n.v2: 0})
    return M11, sp.expand(rest - G1), G1, F2.coeff(n.dv2), sp.expand(F2 - F2.coeff(n.dv2) * n.dv2), sp.Integer(0)


# ====================================================================== pneumatics
def piston_force(i):
    """Net force of the two chambers and the atmosphere on the rod side of cylinder i (force balance)."""
    c = n.CYL[i]
    return (c["P_p"] - n.P_atm) * c["S_p"] - (c["P_n"] - n.P_atm) * c["S_n"]


def free_response_stiffness(i):
    """K_pneui = -dF_pneui/dy_i of the closed chambers (q = 0) of (13): the claim of (15)."""
    c = n.CYL[i]
    rates = STATED.eq13(i)
    closed = {c["q_p"]: 0, c["q_n"]: 0}
    dF_dt = c["S_p"] * rates["dP_p"].xreplace(closed) - c["S_n"] * rates["dP_n"].xreplace(closed)
    return sp.cancel(-dF_dt / c["v"])


def chain_rule_FK(i, at, K_of_P, chambers, K_motion):
    """dF_pneui/dt, dK_pneui/dt by the chain rule of (8) and a K_pneu(P) along chamber rates ``chambers``.

    ``at`` is an A-T transform (flows -> q_mA, q_mT) solved for the chamber flows, ``K_motion`` the part of
    dK/dt due to the motion at fixed pressures.  Returns (dF, dK, press, sub): the rates with the
    flows eliminated, still in the pressures; ``press`` eliminates the pressures for (F, K) and ``sub``
    names the symbols back (F, K, q_mA, q_mT of the cylinder).
    """
    c = n.CYL[i]
    qA, qT = sp.symbols("qA qT", real=True)
    flows = sp.solve([at["q_mA"] - qA, at["q_mT"] - qT], [c["q_p"], c["q_n"]], dict=True)[0]
    F_of_P = STATED.eq8(i)["F_pneu"]
    Fs, Ks = sp.symbols("Fs Ks", real=True)
    press = sp.solve([F_of_P - Fs, K_of_P - Ks], [c["P_p"], c["P_n"]], dict=True)[0]
    rates = {k_: v_.xreplace(flows) for k_, v_ in chambers.items()}
    dF = c["S_p"] * rates["dP_p"] - c["S_n"] * rates["dP_n"]
    dK = K_motion + sp.diff(K_of_P, c["P_p"]) * rates["dP_p"] + sp.diff(K_of_P, c["P_n"]) * rates["dP_n"]
    return dF, dK, press, {Fs: c["F"], Ks: c["K"], qA: c["q_A"], qT: c["q_T"]}


@functools.lru_cache(maxsize=None)
def pneumatic_rates(i):
    """dF_pneui/dt, dK_pneui/dt in (y, v, F, K, q_mA, q_mT): chain rule of (8), (15) along (13), flows from (14)."""
    c = n.CYL[i]
    K_of_P = STATED.eq15(i)["K_pneu"]
    dF, dK, press, sub = chain_rule_FK(i, STATED.eq14(i), K_of_P, STATED.eq13(i), sp.diff(K_of_P, c["y"]) * c["v"])
    dF = sp.factor(sp.cancel(dF.xreplace(press))).xreplace(sub)
    dK = sp.factor(sp.cancel(dK.xreplace(press))).xreplace(sub)
    return dF, dK


# ====================================================================== control model (21)
@functools.lru_cache(maxsize=1)
def model_accelerations():
    """v1 dot and v2 dot of the control model: (5) with the M, C, G of (18), D of (9), f_pneu of (9), F_e = 0."""
    b = geometry_bindings()
    m18, m9 = STATED.eq18(), STATED.eq9()
    dv1 = (m9["f_pneu1"] - m9["D1"] - m18["C1"] - m18["G1"]) / m18["M11"]
    dv2 = (m9["f_pneu2"] - m9["D2"] - m18["C2"] - m18["G2"]) / m18["M22"]
    return bind(dv1, b), bind(dv2, b)


@functools.lru_cache(maxsize=1)
def model_rates() -> dict:
    """The rates of the base symbols along the control model (21) and the references (22).

    The Coulomb directions sgn1, sgn2 and all gains are constant; the integral errors have
    z3i dot = z3 and z7i dot = z7 (added by :func:`backstepping`, which defines z3, z7).
    """
    dv1, dv2 = model_accelerations()
    rates = {n.y1: n.v1, n.y2: n.v2, n.v1: dv1, n.v2: dv2,
             n.y_d1: n.v_d1, n.v_d1: n.a_d1, n.a_d1: n.j_d1,
             n.y_d2: n.v_d2, n.v_d2: n.a_d2, n.a_d2: n.j_d2,
             n.K_pneud1: n.dK_pneud1, n.K_pneud2: n.dK_pneud2}
    for i in (1, 2):
        c = n.CYL[i]
        rates[c["F"]], rates[c["K"]] = pneumatic_rates(i)
    return rates


_TIME_VARYING_WITHOUT_RATE = (n.j_d1, n.j_d2, n.dK_pneud1, n.dK_pneud2, n.q_mA1, n.q_mT1, n.q_mA2, n.q_mT2,
                              n.dF_pneu1_star)


def ddt(expr, rates: dict | None = None):
    """Total time derivative of expr along ``rates`` (default: the control model)."""
    rates = model_rates() if rates is None else rates
    e = sp.sympify(expr)
    bad = [s for s in _TIME_VARYING_WITHOUT_RATE if e.has(s) and s not in rates]
    if bad:
        raise ValueError(f"the derivative needs the rates of {bad}")
    return sum((sp.diff(e, s) * rate for s, rate in rates.items() if e.has(s)), sp.Integer(0))


def _solve_linear(equation, var):
    """The unique solution of an equation affine in var."""
    a = sp.diff(equation, var)
    if a.has(var):
        raise ValueError(f"not affine in {var}")
    return sp.together(-(equation.xreplace({var: 0})) / a)


# ====================================================================== section 5
@dataclass(frozen=True)
class Backstepping:
    """The laws of section 5 derived from the control model (base-symbol expressions).

    ``qA1`` uses the named rate ``dF_pneu1_star`` (as (47) does); ``qA1_explicit`` has it
    replaced by ``dF1s``.  ``qT2`` and ``qT1`` use the applied q_mA2, q_mA1 (as (36), (52) do).
    """
    z: dict            # z-symbol -> expression (z1..z8)
    v2s: sp.Expr
    F2s: sp.Expr
    dF2s: sp.Expr
    qA2: sp.Expr
    qT2: sp.Expr
    v1s: sp.Expr
    F1s: sp.Expr
    dF1s: sp.Expr
    g6: sp.Expr
    qA1: sp.Expr
    qA1_explicit: sp.Expr
    qT1: sp.Expr


@functools.lru_cache(maxsize=1)
def backstepping() -> Backstepping:
    """Each step of section 5 solved for its (virtual) control.

    Step rule (as (25)-(54) state them): with V the sum of the squared errors over 2 (unit
    weights, as V1 of (32)) plus K_i z_int^2 / 2,
    v* makes z_(k) dot = -C z_(k) + z_(k+1); F* makes z_(k+1) dot = -z_(k) - C z_(k+1) at
    F = F*; q_mA makes z_F dot = -C z_F - K_i z_int - g z_(k+1), g = d(v dot)/dF;
    q_mT makes z_K dot = -C z_K.
    """
    rates = model_rates()
    y2, v2, F2, K2 = n.y2, n.v2, n.F_pneu2, n.K_pneu2
    y1, v1, F1, K1 = n.y1, n.v1, n.F_pneu1, n.K_pneu1
    # cylinder 2
    z1 = y2 - n.y_d2
    v2s = n.v_d2 - n.C1 * z1
    z2 = v2 - v2s
    F2s = _solve_linear(ddt(z2) + z1 + n.C2 * z2, F2)
    g2 = sp.diff(rates[v2], F2)
    z3 = F2 - F2s
    dF2s = ddt(F2s)
    qA2 = _solve_linear(rates[F2] - dF2s + n.C3 * z3 + n.K_i3 * n.z3i + g2 * z2, n.q_mA2)
    z4 = K2 - n.K_pneud2
    qT2 = _solve_linear(rates[K2] - n.dK_pneud2 + n.C4 * z4, n.q_mT2)
    # cylinder 1
    z5 = y1 - n.y_d1
    v1s = n.v_d1 - n.C5 * z5
    z6 = v1 - v1s
    F1s = _solve_linear(ddt(z6) + z5 + n.C6 * z6, F1)
    g6 = sp.diff(rates[v1], F1)
    z7 = F1 - F1s
    dF1s = ddt(F1s)
    qA1 = _solve_linear(rates[F1] - n.dF_pneu1_star + n.C7 * z7 + n.K_i7 * n.z7i + g6 * z6, n.q_mA1)
    z8 = K1 - n.K_pneud1
    qT1 = _solve_linear(rates[K1] - n.dK_pneud1 + n.C8 * z8, n.q_mT1)
    z = {n.z1: z1, n.z2: z2, n.z3: z3, n.z4: z4, n.z5: z5, n.z6: z6, n.z7: z7, n.z8: z8}
    return Backstepping(z, v2s, F2s, dF2s, qA2, qT2, v1s, F1s, dF1s, g6, qA1,
                        qA1.xreplace({n.dF_pneu1_star: dF1s}), qT1)


def bindings() -> dict:
    """All bindings a check needs: geometry, forces, and the error variables of section 5."""
    bs = backstepping()
    b = geometry_bindings()
    b.update(bs.z)
    b.update({n.dz1: n.v2 - n.v_d2, n.dz5: n.v1 - n.v_d1})
    return b


def closed_loop_rates(controls: dict, F_star: dict) -> dict:
    """Rates of the error variables of section 5 along the control model closed by ``controls``.

    ``controls``: q_mA2, q_mT2, q_mA1, q_mT1 -> expressions (a later control may use an
    earlier one's symbol, as (36) and (52) do); ``F_star``: F_pneu2, F_pneu1 -> the virtual
    controls defining z3 = F_pneu2 - F*_pneu2, z7 = F_pneu1 - F*_pneu1.  q_mA1 may use the
    named rate dF_pneu1_star: it then stands for the exact rate of F*_pneu1, so that
    z7 dot = F_pneu1 dot - dF_pneu1_star.  Returns {z-symbol or z-integral: rate}.
    """
    rates = dict(model_rates())
    ctl = {s: e.xreplace(controls) for s, e in controls.items()}      # resolve earlier controls
    for s in (n.F_pneu1, n.F_pneu2, n.K_pneu1, n.K_pneu2):
        rates[s] = rates[s].xreplace(ctl)
    z = {n.z1: n.y2 - n.y_d2, n.z2: n.v2 - n.v_d2 + n.C1 * (n.y2 - n.y_d2),
         n.z4: n.K_pneu2 - n.K_pneud2, n.z5: n.y1 - n.y_d1,
         n.z6: n.v1 - n.v_d1 + n.C5 * (n.y1 - n.y_d1), n.z8: n.K_pneu1 - n.K_pneud1}
    out = {s: ddt(e, rates) for s, e in z.items()}
    out[n.z3] = rates[n.F_pneu2] - ddt(F_star[n.F_pneu2], rates)
    out[n.z7] = rates[n.F_pneu1] - n.dF_pneu1_star
    out[n.z3i] = n.z3
    out[n.z7i] = n.z7
    return out


def error_bindings(F_star: dict) -> dict:
    """z-symbols -> base expressions for the virtual controls F_star used (see closed_loop_rates)."""
    return {n.z1: n.y2 - n.y_d2, n.z2: n.v2 - n.v_d2 + n.C1 * (n.y2 - n.y_d2),
            n.z3: n.F_pneu2 - F_star[n.F_pneu2], n.z4: n.K_pneu2 - n.K_pneud2,
            n.z5: n.y1 - n.y_d1, n.z6: n.v1 - n.v_d1 + n.C5 * (n.y1 - n.y_d1),
            n.z7: n.F_pneu1 - F_star[n.F_pneu1], n.z8: n.K_pneu1 - n.K_pneud1}


def design_lyapunov() -> tuple:
    """The Lyapunov functions the step rule of :func:`backstepping` is made for (unit weights, as (32)):
    (V1, V2, V3, V4) in the z symbols."""
    return (n.z1**2 / 2 + n.z2**2 / 2 + n.z3**2 / 2 + n.K_i3 * n.z3i**2 / 2, n.z4**2 / 2,
            n.z5**2 / 2 + n.z6**2 / 2 + n.z7**2 / 2 + n.K_i7 * n.z7i**2 / 2, n.z8**2 / 2)


def lyapunov_rate(V, zrates: dict):
    """dV/dt of V(z-symbols, z3i, z7i) given the error rates."""
    return sum((sp.diff(V, s) * rate for s, rate in zrates.items() if V.has(s)), sp.Integer(0))


# ====================================================================== references (22)
@functools.lru_cache(maxsize=1)
def joint_jet() -> dict:
    """y_d = IKM(pos) of (4) (minus the offsets of (10)) and three time derivatives along a Cartesian jet."""
    ikm = STATED.eq4()
    q = [ikm["r4"] - n.k1, ikm["r2"] - n.k2]
    rates = {n.x_c: n.vx_c, n.y_c: n.vy_c, n.vx_c: n.ax_c, n.vy_c: n.ay_c, n.ax_c: n.jx_c, n.ay_c: n.jy_c}
    out = {}
    for name in ("q_d", "v_d", "a_d", "j_d"):
        out[name] = tuple(q)
        q = [ddt(e, rates) for e in q]
    return out


# ====================================================================== section 6
@functools.lru_cache(maxsize=1)
def quasi_static_forces():
    """F_e of (5) with (18), (9) when the accelerations vanish: F_e = M(q) qddot + C + D + G - f_pneu at qddot = 0."""
    b = geometry_bindings()
    m18, m9 = STATED.eq18(), STATED.eq9()
    Fe1 = m18["C1"] + m9["D1"] + m18["G1"] - m9["f_pneu1"]
    Fe2 = m18["C2"] + m9["D2"] + m18["G2"] - m9["f_pneu2"]
    return bind(Fe1, b), bind(Fe2, b)


@functools.lru_cache(maxsize=1)
def joint_stiffness_matrix():
    """-d f_e/dq at the unloaded equilibrium for a Cartesian spring F = -diag(K_clx, K_cly)(pos - pos_d) (65), (66)."""
    th1 = angles()[n.th1]
    pos = sp.Matrix(end_effector(th1, n.y2 + n.k2))
    q = sp.Matrix([n.y1, n.y2])
    J = pos.jacobian(q)
    xd, yd = sp.symbols("x_d y_d", real=True)
    F = -sp.diag(n.K_clx, n.K_cly) * (pos - sp.Matrix([xd, yd]))
    fe = J.T * F
    Kj = -fe.jacobian(q)
    # unloaded equilibrium: pos_d = pos (F = 0)
    return Kj.xreplace({xd: pos[0], yd: pos[1]}), J
