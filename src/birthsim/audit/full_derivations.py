"""What the full-model design's stated models imply, re-derived in SymPy (independently of ``models/``).

Premises (never a caller's mutated copy of the claims):

- the mechanics (5) of the point mass at O2 by Lagrange (:func:`.derivations.point_mass_dynamics`:
  M(q), C(q, qdot), G(q)), the friction (9) with the Coulomb direction held, the rod forces (8),
  f_e = J^T F_c (66) on the plant, none in the control model;
- the chambers of :mod:`.full_claims` (13 with the dead volumes), the A-T transform (14) and the
  stiffness state (15) on the effective lengths, F_pneu of (8);
- the design rules the checks take from the claims object they are given (as the paper's
  Lyapunov checks take the printed laws): the wanted closed loop (a) of step 2, the force-loop
  and stiffness-loop laws of steps 3, 4, and the candidate V.

Two levels (:mod:`.full_notation`).  **The mechanism** (:func:`mechanism`): J = d fkm/dq, dJ/dt,
M(q), C, G as expressions in (y1, y2, v1, v2) with the radicals of (2).  **The design algebra**:
the mechanics written through the named J, dJ/dt, C, G, with the one property of the point mass
the design uses, M(q) = M J^T J (from T = M/2 |d pos/dt|^2; proven exactly on the mechanism by
check ``full.affine``).  The design's steps combine these linearly, so their claims are proven at
this level for every invertible J, and evaluated at sample points where J, dJ/dt, C, G are the
mechanism's (:mod:`.full_space`).  Kinematic rules used: d pos/dt = J qdot (J is the Jacobian of
the FKM) and d(J qdot)/dt = J qddot + dJ/dt qdot.
"""
from __future__ import annotations

import functools

import sympy as sp

from . import derivations as D
from . import full_claims as fc
from . import full_notation as f
from . import notation as n
from .full_claims import CLAIMS, DesignClaims


def _solve2(A: sp.Matrix, b: sp.Matrix) -> sp.Matrix:
    """A^-1 b for a 2x2 A (adjugate over determinant)."""
    return A.adjugate() * b / A.det()


def _bind_matrix(m: sp.Matrix, bindings: dict) -> sp.Matrix:
    return m.applyfunc(lambda x: D.bind(x, bindings))


# ====================================================================== the mechanism (concrete)
@functools.lru_cache(maxsize=1)
def mechanism() -> dict:
    """J, dJ/dt, M(q), C, G and pos of the point mass in (y1, y2, v1, v2) (section 3.2, eq. 5, 65)."""
    Mq, C, G = D.point_mass_dynamics()
    _, J = D.joint_stiffness_matrix()
    pos = sp.Matrix(D.end_effector(D.angles()[n.th1], n.y2 + n.k2))
    dJ = J.diff(n.y1) * n.v1 + J.diff(n.y2) * n.v2
    return {"J": J, "dJ": dJ, "M": Mq, "C": sp.Matrix(C), "G": sp.Matrix(G), "pos": pos}


def mechanism_symbols() -> dict:
    """The design-algebra symbols -> their expressions on the mechanism."""
    m = mechanism()
    out = {n.x_c: m["pos"][0], n.y_c: m["pos"][1]}
    for sym, M_, (a, b) in ((n.J11, "J", (0, 0)), (n.J12, "J", (0, 1)), (n.J21, "J", (1, 0)), (n.J22, "J", (1, 1)),
                            (f.dJ11, "dJ", (0, 0)), (f.dJ12, "dJ", (0, 1)), (f.dJ21, "dJ", (1, 0)),
                            (f.dJ22, "dJ", (1, 1)), (f.Cq1, "C", (0, 0)), (f.Cq2, "C", (1, 0)),
                            (f.Gq1, "G", (0, 0)), (f.Gq2, "G", (1, 0))):
        out[sym] = m[M_][a, b]
    return out


def mechanism_rate_symbols() -> dict:
    """The rate symbols of :mod:`.full_notation` (dJ/dq, ddJ, dC/dq qdot, dC/dv, dG/dq qdot) -> expressions."""
    m = mechanism()
    q, qd = (n.y1, n.y2), (n.v1, n.v2)
    out = {}
    for (i, j, k_), sym in f.JQ.items():
        out[sym] = sp.diff(m["J"][i - 1, j - 1], q[k_ - 1])
    for sym, (a, b) in ((f.ddJ11, (0, 0)), (f.ddJ12, (0, 1)), (f.ddJ21, (1, 0)), (f.ddJ22, (1, 1))):
        out[sym] = sum((sp.diff(m["dJ"][a, b], qk) * vk for qk, vk in zip(q, qd, strict=True)), sp.Integer(0))
    for i, (Cdq, Gd) in ((1, (f.Cdq1, f.Gd1)), (2, (f.Cdq2, f.Gd2))):
        out[Cdq] = sum((sp.diff(m["C"][i - 1], qk) * vk for qk, vk in zip(q, qd, strict=True)), sp.Integer(0))
        out[Gd] = sum((sp.diff(m["G"][i - 1], qk) * vk for qk, vk in zip(q, qd, strict=True)), sp.Integer(0))
    for (i, k_), sym in f.CV.items():
        out[sym] = sp.diff(m["C"][i - 1], qd[k_ - 1])
    return out


# ====================================================================== the design algebra
def point_mass_inertia() -> sp.Matrix:
    """M J^T J: the inertia matrix of the point mass (T = M/2 |J qdot|^2)."""
    return n.M * fc.J.T * fc.J


def base_bindings() -> dict:
    """Design symbols of the mechanics -> base expressions: M(q) = M J^T J, D of (9), F_pext of (8)."""
    Mpm = point_mass_inertia()
    geo = D.geometry_bindings()
    b = {f.Mq11: Mpm[0, 0], f.Mq12: Mpm[0, 1], f.Mq22: Mpm[1, 1]}
    b.update({s: geo[s] for s in (n.F_f1, n.F_f2, n.F_pext1, n.F_pext2)})
    return b


def joint_accelerations(F: sp.Matrix, F_cart: sp.Matrix | None = None) -> sp.Matrix:
    """qddot of (5): M(q) qddot + C + D + G = F_pneu - F_pext + f_e, f_e = J^T F_c (plant) or 0 (control model)."""
    f_e = fc.J.T * F_cart if F_cart is not None else sp.zeros(2, 1)
    return _solve2(fc.Mq, F - fc.F_pext - fc.C - fc.D - fc.G + f_e)


def cartesian_acceleration(F: sp.Matrix) -> sp.Matrix:
    """pddot = d/dt (J qdot) = J qddot + dJ/dt qdot along the control model's mechanics (design symbols)."""
    return fc.J * joint_accelerations(F) + fc.dJ * fc.qdot


@functools.lru_cache(maxsize=1)
def cartesian_gain() -> tuple[sp.Matrix, sp.Matrix]:
    """(G_F, a0): pddot = a0 + G_F F_pneu, G_F = d pddot/dF_pneu (checked free of F_pneu), a0 = pddot at F_pneu = 0."""
    pddot = cartesian_acceleration(fc.F_pneu)
    G_F = pddot.jacobian(fc.F_pneu)
    if any(G_F.has(s) for s in fc.F_pneu):
        raise ValueError("pddot is not affine in F_pneu")
    return G_F, pddot.xreplace({n.F_pneu1: 0, n.F_pneu2: 0})


def virtual_force(claims: DesignClaims) -> sp.Matrix:
    """F* of step 2: the F_pneu that gives the wanted closed loop (a) of ``claims``, G_F F* + a0 = pddot_wanted."""
    G_F, a0 = cartesian_gain()
    return _solve2(G_F, claims.closed_loop()["pddot"] - a0)


def bindings(claims: DesignClaims) -> dict:
    """Every design symbol -> base expression: the mechanics, the errors of step 1, z_F = F_pneu - F*
    (F* derived from ``claims``), z_K, and G_F = d pddot/dF_pneu (derived)."""
    G_F, _ = cartesian_gain()
    err = CLAIMS.errors()
    Fs = virtual_force(claims)
    z_K = CLAIMS.stiffness_loop()["z_K"]
    b = base_bindings()
    b.update({f.e_x: err["e"][0], f.e_y: err["e"][1], f.de_x: err["de"][0], f.de_y: err["de"][1],
              f.Fs1: Fs[0], f.Fs2: Fs[1], f.zF1: n.F_pneu1 - f.Fs1, f.zF2: n.F_pneu2 - f.Fs2,
              f.zK1: z_K[0], f.zK2: z_K[1],
              f.GF11: G_F[0, 0], f.GF12: G_F[0, 1], f.GF21: G_F[1, 0], f.GF22: G_F[1, 1]})
    return b


def bind(expr, claims: DesignClaims):
    """expr (design symbols, scalar or Matrix) in base symbols."""
    b = bindings(claims)
    if isinstance(expr, sp.MatrixBase):
        return _bind_matrix(expr, b)
    return D.bind(expr, b)


AT_REST = {n.v1: 0, n.v2: 0, n.sgn1: 0, n.sgn2: 0, f.dJ11: 0, f.dJ12: 0, f.dJ21: 0, f.dJ22: 0, f.Cq1: 0, f.Cq2: 0,
           f.vx_d: 0, f.vy_d: 0, f.ax_d: 0, f.ay_d: 0}
"""At rest under a constant reference: qdot = 0 (so dJ/dt = 0 and C = 0, which is quadratic in qdot), the
controller's Coulomb direction tanh(0) = 0 (friction zero at rest), pdot_d = pddot_d = 0."""


def static_balance(F: sp.Matrix) -> sp.Matrix:
    """The plant's joint force balance at rest: F_pneu - F_pext - C - D - G + J^T F_c (eq. 5 with qddot = 0)."""
    return F - fc.F_pext - fc.C - fc.D - fc.G + fc.J.T * fc.F_c


# ====================================================================== pneumatics with dead volumes
class _GenericLengths(DesignClaims):
    """The canonical chambers with the chamber lengths as symbols (their rates are dL/dy v)."""

    def __init__(self, Lp, Ln):
        self.L = {"L_p": Lp, "L_n": Ln}

    def chamber_lengths(self, i):
        return self.L


@functools.lru_cache(maxsize=None)
def pneumatic_rates(i: int) -> tuple[sp.Expr, sp.Expr]:
    """dF_pneui/dt, dK_pneui/dt in (y, v, F, K, q_mA, q_mT): chain rule of (8), (15) along (13), all on
    the effective lengths (the stated chambers of :mod:`.full_claims`), flows from the inverse A-T (14).

    Derived with the two chamber lengths as symbols L_p, L_n (rates dL/dy v), which are replaced by the
    stated effective lengths at the end: the same result, without expanding the dead volumes.
    """
    c = n.CYL[i]
    Lp, Ln = sp.symbols("L_p L_n", positive=True)
    gen = _GenericLengths(Lp, Ln)
    lengths = CLAIMS.chamber_lengths(i)
    dL = {Lp: sp.diff(lengths["L_p"], c["y"]) * c["v"], Ln: sp.diff(lengths["L_n"], c["y"]) * c["v"]}
    K_of_P = gen.k_pneu(i)["K_pneu"]
    motion = sum(sp.diff(K_of_P, L_) * rate for L_, rate in dL.items())
    dF, dK, press, sub = D.chain_rule_FK(i, gen.at_transform(i), K_of_P, gen.chambers(i), motion)
    sub = {**sub, Lp: lengths["L_p"], Ln: lengths["L_n"]}
    dF = sp.cancel(dF.xreplace(press)).xreplace(sub)
    dK = sp.cancel(dK.xreplace(press)).xreplace(sub)
    return dF, dK


def free_response_stiffness(i: int) -> sp.Expr:
    """K_pneui = -dF_pneui/dy_i of the closed chambers (q = 0) of the stated (13) with dead volumes."""
    c = n.CYL[i]
    rates = CLAIMS.chambers(i)
    closed = {c["q_p"]: 0, c["q_n"]: 0}
    dF_dt = c["S_p"] * rates["dP_p"].xreplace(closed) - c["S_n"] * rates["dP_n"].xreplace(closed)
    return sp.cancel(-dF_dt / c["v"])


# ====================================================================== the closed loop
def mechanics_bindings() -> dict:
    """The design symbols of the mechanics only (M(q), D, F_pext, G_F): the errors stay symbols."""
    G_F, _ = cartesian_gain()
    b = base_bindings()
    b.update({f.GF11: G_F[0, 0], f.GF12: G_F[0, 1], f.GF21: G_F[1, 0], f.GF22: G_F[1, 1]})
    return b


def error_coordinates(claims: DesignClaims) -> dict:
    """The change of variables to the design's error coordinates: x_c = x_d + e_x, pdot_d = J qdot - de,
    F_pneu = F* + z_F (F* of ``claims``, a function of e, de and the mechanism, not of F_pneu), K_pneu =
    K_pneud + z_K.  It is invertible, so an identity in the error coordinates is one in the state."""
    Fs = _bind_matrix(virtual_force(claims), mechanics_bindings())
    if any(Fs.has(s) for s in (n.F_pneu1, n.F_pneu2, n.x_c, n.y_c, f.vx_d, f.vy_d)):
        raise ValueError("F* depends on a variable the change of coordinates replaces")
    Jq = fc.J * fc.qdot
    return {n.x_c: f.x_d + f.e_x, n.y_c: f.y_d + f.e_y, f.vx_d: Jq[0] - f.de_x, f.vy_d: Jq[1] - f.de_y,
            n.F_pneu1: Fs[0] + f.zF1, n.F_pneu2: Fs[1] + f.zF2,
            n.K_pneu1: n.K_pneud1 + f.zK1, n.K_pneu2: n.K_pneud2 + f.zK2}


def laws(claims: DesignClaims, coords: dict | None = None, applied_q_mA: bool = False) -> dict:
    """q_mA1, q_mA2 solving the force loop of ``claims`` (dF_pneu/dt - dF*/dt = the wanted dz_F/dt, dF*/dt
    the named exact rate dFs) and q_mT1, q_mT2 the stiffness loop (dK_pneu/dt - dK_pneud/dt = the wanted
    dz_K/dt), q_mT after q_mA: in terms of the applied q_mA if ``applied_q_mA`` (as (36), (52) write it),
    else with the force law substituted.  In the error coordinates ``coords`` (default: base symbols)."""
    if coords is None:
        mech, coords = bindings(claims), {}
    else:
        mech = mechanics_bindings()
    want_F = _bind_matrix(claims.force_loop()["dz_F"], mech)
    want_K = _bind_matrix(claims.stiffness_loop()["dz_K"], mech)
    out = {}
    for i, dFs in ((1, f.dFs1), (2, f.dFs2)):
        c = n.CYL[i]
        dF, dK = (x.xreplace(coords) for x in pneumatic_rates(i))
        out[c["q_A"]] = D._solve_linear(dF - dFs - want_F[i - 1], c["q_A"])
        if not applied_q_mA:
            dK = dK.xreplace({c["q_A"]: out[c["q_A"]]})
        out[c["q_T"]] = D._solve_linear(dK - c["dK_d"] - want_K[i - 1], c["q_T"])
    return out


def kinematic_rates(F: sp.Matrix) -> dict:
    """Rates of the design-algebra symbols along the control model: d pos/dt = J qdot, dJ/dt, qddot of (5)
    (control model: f_e = 0) at F_pneu = F, and the Cartesian reference jet."""
    Jq = fc.J * fc.qdot
    qdd = _bind_matrix(joint_accelerations(F), base_bindings())
    return {n.x_c: Jq[0], n.y_c: Jq[1], n.J11: f.dJ11, n.J12: f.dJ12, n.J21: f.dJ21, n.J22: f.dJ22,
            n.v1: qdd[0], n.v2: qdd[1], f.x_d: f.vx_d, f.y_d: f.vy_d, f.vx_d: f.ax_d, f.vy_d: f.ay_d}


def closed_loop_rates(claims: DesignClaims) -> dict:
    """Rates of the design's error variables along the full control model closed by the laws of ``claims``,
    in the error coordinates (:func:`error_coordinates`).

    e, de: the kinematic rates (:func:`kinematic_rates`); z_F: dF_pneu/dt of the chambers under q_mA minus
    the named exact rate dFs of F*; xi: z_F; z_K: dK_pneu/dt under (q_mA, q_mT) minus dK_pneud/dt, with
    q_mT in terms of the applied q_mA (the stiffness loop holds whatever q_mA is) and F_pneu left in the
    state coordinates there (K_pneu = K_pneud + z_K only): the same function, without carrying F*
    through the chamber model.  Returns {error symbol: rate}.
    """
    coords = error_coordinates(claims)
    rates = kinematic_rates(fc.F_pneu)
    err = CLAIMS.errors()
    e_rate = [D.ddt(x, rates).xreplace(coords) for x in err["e"]]
    de_rate = [D.ddt(x, rates).xreplace(coords) for x in err["de"]]
    u = laws(claims, coords)
    coords_K = {s: coords[s] for s in (n.K_pneu1, n.K_pneu2)}
    u_K = laws(claims, coords_K, applied_q_mA=True)
    out = {f.e_x: e_rate[0], f.e_y: e_rate[1], f.de_x: de_rate[0], f.de_y: de_rate[1], n.z7i: f.zF1, n.z3i: f.zF2}
    for i, (zF, zK, dFs) in ((1, (f.zF1, f.zK1, f.dFs1)), (2, (f.zF2, f.zK2, f.dFs2))):
        c = n.CYL[i]
        dF, _ = (x.xreplace(coords) for x in pneumatic_rates(i))
        _, dK = (x.xreplace(coords_K) for x in pneumatic_rates(i))
        out[zF] = dF.xreplace(u) - dFs
        out[zK] = dK.xreplace({c["q_T"]: u_K[c["q_T"]]}) - c["dK_d"]
    return out


def motion_rates() -> dict:
    """Rates of every base symbol F* depends on, along the control model (f_e = 0) and the reference, in the
    design algebra: the kinematic rates, d(dJ)/dt, dC/dt, dG/dt through the rate symbols of
    :mod:`.full_notation`, the Cartesian jet up to its jerk and dB_cart/dt.  K_cart, the schedule and the
    Coulomb direction are constant (held, as the product holds sgn)."""
    rates = kinematic_rates(fc.F_pneu)
    qdd = (rates[n.v1], rates[n.v2])
    for (i, j), (sym, dd) in {(1, 1): (f.dJ11, f.ddJ11), (1, 2): (f.dJ12, f.ddJ12), (2, 1): (f.dJ21, f.ddJ21),
                              (2, 2): (f.dJ22, f.ddJ22)}.items():
        rates[sym] = dd + sum(f.JQ[(i, j, k_)] * qdd[k_ - 1] for k_ in (1, 2))
    for i, (C, Cdq, G, Gd) in ((1, (f.Cq1, f.Cdq1, f.Gq1, f.Gd1)), (2, (f.Cq2, f.Cdq2, f.Gq2, f.Gd2))):
        rates[C] = Cdq + sum(f.CV[(i, k_)] * qdd[k_ - 1] for k_ in (1, 2))
        rates[G] = Gd
    rates.update({f.ax_d: f.jx_d, f.ay_d: f.jy_d, f.B_xx: f.dB_xx, f.B_xy: f.dB_xy, f.B_yy: f.dB_yy})
    return rates


def virtual_force_rate(claims: DesignClaims) -> sp.Matrix:
    """dF*/dt of the F* of ``claims`` (base symbols) along :func:`motion_rates`."""
    Fs = bind(virtual_force(claims), claims)
    rates = motion_rates()
    return Fs.applyfunc(lambda x: D.ddt(x, rates))


def lyapunov_rate(claims: DesignClaims) -> sp.Expr:
    """dV/dt of the V of ``claims`` along the loop closed by its laws (sum of dV/d(error) times the error
    rates), in the error coordinates."""
    return D.lyapunov_rate(_bind_matrix(sp.Matrix([claims.lyapunov()["V"]]), mechanics_bindings())[0],
                           closed_loop_rates(claims))
