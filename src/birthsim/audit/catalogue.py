"""The checks, equation by equation: which printed form is compared with which derivation.

:class:`Catalogue` binds the printed forms of a :class:`~.paper_forms.PrintedForms` (the
canonical one, or a caller's mutated copy) to the derivations of :mod:`.derivations` and
returns one :class:`~.engine.Check` per equation (method names ``eqN`` / ``appA`` are the ids).
Where the paper's form disagrees, the check states the difference derived - printed in the
paper's symbols (the engine verifies it exactly), says how large it is along the tracking
scenario, and lists variants (the agreeing form, alternative readings).

:func:`product_checks` compares the audit's derivations with the product's own CasADi
functions (a cross-check of ``models/``, reported separately).
"""
from __future__ import annotations

import functools

import sympy as sp

from . import derivations as D
from . import notation as n
from . import product
from .engine import Check, Comparison, Difference, Relevance, Variant
from .paper_forms import FORMS, L_n, L_p, PrintedForms
from .space import straddle_feasibility

ORDER = ("eq2", "eq3", "eq4", "eq6", "eq7", "eq9", "eq15", "eq16", "eq17", "eq18",
         "eq24", "eq25", "eq26", "eq27", "eq28", "eq29", "eq30", "eq31", "eq33",
         "eq35", "eq36", "eq37", "eq38", "eq43", "eq44", "eq46", "eq47", "eq48", "eq49",
         "eq51", "eq52", "eq54", "eq56", "eq57", "eq58", "eq59", "eq60", "eq62", "eq63", "eq64",
         "eq67", "appA")

_c5 = sp.cos(n.th5)
_r2 = n.y2 + n.k2
_G6 = n.d6**2 * _c5 / (n.M * _r2**2)          # d(v1 dot)/dF_pneu1 of (18): the z7 gain of (46)
_G6_PRINTED = n.d6 * _c5 / (n.M * _r2**2)     # the z6 gain printed in (47)


def _at_reference(values, rng):
    """The joint position moved to the reference (where the product's gain tuning is evaluated)."""
    return {**values, n.y1: values[n.y_d1], n.y2: values[n.y_d2]}


class Catalogue:
    """The checks for the printed forms ``forms``."""

    def __init__(self, forms: PrintedForms = FORMS):
        self.f = forms
        self.bs = D.backstepping()
        self.rates = D.model_rates()
        self.geo = D.geometry_bindings()
        self.b = D.bindings()
        self.acc = {n.dv1: self.rates[n.v1], n.dv2: self.rates[n.v2]}
        self._memo: dict = {}

    def _memoized(self, key, build):
        if key not in self._memo:
            self._memo[key] = build()
        return self._memo[key]

    # --- helpers ---------------------------------------------------------------------------
    def bound(self, expr, extra: dict | None = None):
        return D.bind(expr, {**self.b, **(extra or {})})

    def cmp(self, label, printed, derived, extra=None, product_ref=None, **kw) -> Comparison:
        """printed (paper symbols) bound, against derived (base symbols).

        ``product_ref = (function, output, index)`` names the product's twin of the derivation:
        the numerical method then compares with it.
        """
        if product_ref:
            fn, out, i = product_ref
            kw.update(reference=product.output(fn, out, i), reference_name=f"the product's {fn}.{out}[{i}]")
        return Comparison(label, self.bound(printed, extra), D.bind(derived, {**self.b, **(extra or {})}), **kw)

    def diff(self, comparison, label, paper, extra=None) -> Difference:
        return Difference(comparison, label, paper, self.bound(paper, extra))

    def rel(self, label, term, against, against_label, unit, extra=None) -> Relevance:
        a = against if against is None or isinstance(against, (int, float)) else self.bound(against, extra)
        return Relevance(label, self.bound(term, extra), a, against_label, unit)

    def checks(self, ids=None) -> list[Check]:
        return [getattr(self, i)() for i in (ids or ORDER)]

    # --- section 3.1 -------------------------------------------------------------------------
    def eq2(self):
        th = self.f.eq2()
        res = D.closure_residuals(th["theta1"], th["theta3"], th["theta5"], n.r4)
        return Check("eq2", "passive/cut joint angles theta1, theta3, theta5", [
            self.cmp(f"closure {k}", v, 0, scale=1e-3) for k, v in res.items()],
            explain={"agree": "theta1, theta3, theta5 of (2) satisfy the loop closure of Table 2's chain "
                              "(Khalil-Kleinfinger transforms: O5 = O6 and x5 = x6) identically in r4; the printed "
                              "branch is the working mode |theta1 - gamma3| < pi/2.",
                     "disagree": "the printed angles do not close the chain of Table 2."})

    def eq3(self):
        p = self.f.eq3()
        xc, yc = D.end_effector(D.angles()[n.th1], _r2)
        return Check("eq3", "forward kinematics (x_c, y_c)", [
            self.cmp("x_c", p["x_c"], xc, product_ref=("fkm", "pos", 0)),
            self.cmp("y_c", p["y_c"], yc, product_ref=("fkm", "pos", 1))],
            explain={"agree": "(3) is the position of O2 given by the transforms of Table 2."})

    def eq4(self):
        p = self.f.eq4()
        th1 = D.angles()[n.th1]
        return Check("eq4", "inverse kinematics", [
            Comparison("theta1", p["theta1"], th1), Comparison("r2", p["r2"], _r2),
            Comparison("r4", p["r4"], n.y1 + n.k1)], method="numeric",
            explain={"agree": "(4) applied to the chain's O2 (x_c, y_c drawn through Table 2) returns the joint "
                              "variables: theta1 of (2), r2, r4 (numeric: atan2 has a branch).",
                     "disagree": "(4) does not invert the forward kinematics."})

    # --- section 3.2 -------------------------------------------------------------------------
    def eq6(self):
        p = self.f.eq6()
        Mq, C, G = D.point_mass_dynamics()
        derived = {"M11": Mq[0, 0], "M12": Mq[0, 1], "M21": Mq[1, 0], "M22": Mq[1, 1], "C1": C[0], "C2": C[1]}
        twin = {"M11": ("mass_matrix", "M", 0), "M21": ("mass_matrix", "M", 1), "M12": ("mass_matrix", "M", 2),
                "M22": ("mass_matrix", "M", 3), "C1": ("coriolis", "C", 0), "C2": ("coriolis", "C", 1)}
        return Check("eq6", "inertia matrix and centrifugal/Coriolis vector", [
            self.cmp(k, p[k], derived[k], product_ref=twin[k], scale=1e-6) for k in derived],
            variants=[Variant("triangle identity r4 cos(theta5) = d3 cos(theta1 - gamma3)",
                              self.cmp("identity", n.r4 * _c5, n.d3 * sp.cos(n.th1 - n.gamma3)))],
            explain={"agree": "(6) equals M, C of the Lagrangian of the point mass at O2 (section 3.2 assumptions). "
                              "Lagrange gives M11 = M r2^2 r4^2/(d3^2 d6^2 cos^2(theta1 - gamma3)); the printed form "
                              "follows through the identity r4 cos(theta5) = d3 cos(theta1 - gamma3) (law of sines in "
                              "the triangle d3, d6, r4; checked below). Reading: the first entry of C is the product "
                              "of its two printed lines.",
                     "disagree": "(6) differs from the Lagrangian of the point mass."})

    def eq7(self):
        p = self.f.eq7()
        th = D.angles()
        return Check("eq7", "cos(theta1 - gamma3), cos(theta5)", [
            self.cmp("cos(theta1-gamma3)", p["cos(theta1-gamma3)"], sp.cos(th[n.th1] - n.gamma3)),
            self.cmp("cos(theta5)", p["cos(theta5)"], sp.cos(th[n.th5]))],
            explain={"agree": "both are the cosines of the angles of (2) (non-negative roots: |theta1 - gamma3|, "
                              "|theta5| < pi/2 over the stroke)."})

    def eq9(self):
        p = self.f.eq9()
        _, _, G = D.point_mass_dynamics()
        comps = [self.cmp("G1", p["G1"], G[0], product_ref=("gravity", "G", 0)),
                 self.cmp("G2", p["G2"], G[1], product_ref=("gravity", "G", 1))]
        for i in (1, 2):
            c = n.CYL[i]
            comps.append(self.cmp(f"f_pneu{i}", p[f"f_pneu{i}"], D.piston_force(i),
                                  extra={c["F"]: self.f.eq8(i)["F_pneu"]}))
        return Check("eq9", "gravity G and pneumatic force vector f_pneu", comps,
                     explain={"agree": "G = dV/dq of V = M g y_c (with the identity of eq6 for G1); "
                                       "f_pneu_i = F_pneu_i - F_pext_i is the piston force of the two chambers and "
                                       "the atmosphere on the rod, (P_p - P_atm) S_p - (P_n - P_atm) S_n. "
                                       "D is the friction model itself (nothing to derive)."})

    # --- section 4 ------------------------------------------------------------------------------
    def eq15(self):
        return Check("eq15", "pneumatic stiffness K_pneu", [
            self.cmp(f"K_pneu{i}", self.f.eq15(i)["K_pneu"], D.free_response_stiffness(i),
                     product_ref=("k_pneu", "K", i - 1)) for i in (1, 2)],
            explain={"agree": "K_pneui = -dF_pneui/dy_i of the closed chambers (q_m = 0) of (13) is the printed "
                              "closed form."})

    def eq16(self):
        comps = []
        for i in (1, 2):
            p = self.f.eq16(i)
            dF, dK = D.pneumatic_rates(i)
            row = 6 if i == 1 else 2            # (F_pneu_i, K_pneu_i) rows of X, eq. (20)
            comps += [self.cmp(f"dF_pneu{i}", p["dF_pneu"], dF, product_ref=("control_model_rhs", "Xdot", row)),
                      self.cmp(f"dK_pneu{i}", p["dK_pneu"], dK, product_ref=("control_model_rhs", "Xdot", row + 1))]
        return Check("eq16", "pneumatic model in (F_pneu, K_pneu)", comps,
                     explain={"agree": "the chain rule of (8), (15) along (13), with the flows of the inverse A-T "
                                       "transform (14) and the pressures recovered from (F, K), gives (16) with the "
                                       "printed A1, A2, B_1i, B2 exactly (dF/dt does not depend on q_mT)."})

    def eq17(self):
        p = self.f.eq17()
        th1 = D.angles()[n.th1]
        ye = p["y1_e"]
        w1 = sp.diff(th1, n.y1)
        dth1 = w1 * n.v1                                      # exact theta1 dot
        ddth1 = w1 * n.dv1 + sp.diff(w1, n.y1) * n.v1**2      # exact theta1 ddot
        at_e = lambda e: e.xreplace({n.y1: ye, n.v1: 0, n.dv1: 0})
        lin1 = at_e(sp.diff(dth1, n.v1)) * n.v1 + at_e(sp.diff(dth1, n.y1)) * n.y1
        lin2 = (at_e(sp.diff(ddth1, n.dv1)) * n.dv1 + at_e(sp.diff(ddth1, n.v1)) * n.v1
                + at_e(sp.diff(ddth1, n.y1)) * n.y1)
        th5_e = D.angles()[n.th5].xreplace({n.y1: ye})
        return Check("eq17", "linearized theta1 dot, theta1 ddot at x_e", [
            Comparison("theta1 dot", p["dtheta1"], lin1), Comparison("theta1 ddot", p["ddtheta1"], lin2)],
            variants=[Variant("theta5 = 0 at x_e (y1 = sqrt(d3^2 - d6^2) - k1)", Comparison("theta5(x_e)", th5_e, 0))],
            relevance=[self.rel("exact theta1 dot - (17)", n.dth1 - p["dtheta1"], n.dth1, "|theta1 dot|", "rad/s")],
            explain={"agree": "(17) is the first-order expansion at x_e of theta1 dot = (dtheta1/dy1) v1 and "
                              "theta1 ddot = (dtheta1/dy1) v1 dot + (d2theta1/dy1^2) v1^2 with theta1 of (2): "
                              "dtheta1/dy1 = -1/d6 at x_e, where theta5 = 0 (cylinder 1 perpendicular to d6; "
                              "theta1 = gamma3 + asin(d6/d3) = 1.577 rad) and the other coefficients vanish. Exactly, "
                              "theta1 dot = -v1/(d6 cos theta5): (17) is off by the factor cos theta5 elsewhere "
                              "(size below).",
                     "disagree": "(17) is not the linearization at the stated point."})

    def eq18(self):
        p = self.f.eq18()
        M11, C1, G1, M22, C2, G2 = D.reduced_dynamics_theta()
        derived = {"M11": M11, "M22": M22, "C1": C1, "C2": C2, "G1": G1, "G2": G2}
        Mq, _, _ = D.point_mass_dynamics()
        return Check("eq18", "reduced M, C, G of the control model", [
            self.cmp(k, p[k], v) for k, v in derived.items()],
            variants=[Variant("M11 of the r4-Lagrangian with (17) substituted (M r2^2/d6^2)",
                              self.cmp("M11 pure", p["M11"], n.M * _r2**2 / n.d6**2)),
                      Variant("M11 of (6) (exact, M r2^2/(d6^2 cos^2 theta5))",
                              self.cmp("M11 exact", p["M11"], Mq[0, 0]))],
            relevance=[self.rel("|cos theta5 - 1| (F_pneu1 gain of v1 dot, (18) against the pure (17) substitution)",
                                _c5 - 1, None, None, "")],
            explain={"agree": "(18) follows from Lagrange's equations of the point mass written in (theta1, r2): M "
                              "r2^2 theta1'' + 2 M r2 r2' theta1' + M g r2 sin theta1 = tau, the piston force mapped "
                              "by the exact virtual work F1 = (dtheta1/dr4) tau = -tau/(d6 cos theta5), then theta1', "
                              "theta1'' replaced by (17); on cylinder 2 the centrifugal term and the weight dropped "
                              "(section 4). That is why cos theta5 stays in M11, C1 and G1. It is neither (6) (exact: "
                              "M11 = M r2^2/(d6^2 cos^2 theta5)) nor (17) substituted into the r4-Lagrangian (M11 = M "
                              "r2^2/d6^2, no cos theta5 anywhere): relative to the latter only the F_pneu1 gain of v1 "
                              "dot differs, by the factor cos theta5 (size below)."})

    # --- section 5.1 ----------------------------------------------------------------------------
    def eq24(self):
        return Check("eq24", "open-loop z1 dot", [self.cmp("z1 dot", self.f.eq24()["dz1"], D.ddt(self.bs.z[n.z1]))],
                     explain={"agree": "time derivative of z1 = y2 - y_d2 (23)."})

    def eq25(self):
        v2s = self.bound(self.f.eq25()["v2*"])
        return Check("eq25", "virtual control v2*", [
            self.cmp("z1 dot at v2 = v2*", D.ddt(self.bs.z[n.z1]).xreplace({n.v2: v2s}), -n.C1 * n.z1)],
            explain={"agree": "with v2 = v2* of (25), z1 dot = -C1 z1 (the step's aim)."})

    def eq26(self):
        return Check("eq26", "velocity error z2", [self.cmp("z2", self.f.eq26()["z2"], self.bs.z[n.z2])],
                     explain={"agree": "(26) with (25) is z2 = v2 - v_d2 + C1 z1, as section 6 uses it."})

    def eq27(self):
        p = self.f.eq27()
        return Check("eq27", "closed-loop z1 dot, open-loop z2 dot", [
            self.cmp("z1 dot", p["dz1"], D.ddt(self.bs.z[n.z1])), self.cmp("z2 dot", p["dz2"], D.ddt(self.bs.z[n.z2]))],
            explain={"agree": "derivatives of z1, z2 along the control model (v2 dot of (18), (9))."})

    def eq28(self):
        return Check("eq28", "virtual control F*_pneu2", [self.cmp("F*_pneu2", self.f.eq28()["F*_pneu2"], self.bs.F2s,
                                                                           product_ref=("virtual_controls", "F2s", 0))],
                     explain={"agree": "F*_pneu2 solves z2 dot = -z1 - C2 z2 at F_pneu2 = F*_pneu2 along (18)."})

    def eq29(self):
        return Check("eq29", "force error z3", [self.cmp("z3", self.f.eq29()["z3"], self.bs.z[n.z3])],
                     explain={"agree": "z3 of (29) with the printed (28) is the derivation's force error."})

    def eq30(self):
        p = self.f.eq30()
        derived_dz3 = n.dF_pneu2 - D.ddt(self.bs.F2s)
        lit = self.f.eq30_literal()["dz3"]
        return Check("eq30", "closed-loop z2 dot, open-loop z3 dot", [
            self.cmp("z2 dot", p["dz2"], D.ddt(self.bs.z[n.z2])), self.cmp("z3 dot", p["dz3"], derived_dz3)],
            variants=[Variant("literal parenthesisation of the extraction",
                              self.cmp("z3 dot literal", lit, derived_dz3))],
            explain={"agree": "z2 dot with F_pneu2 = F*_pneu2 + z3, and z3 dot = F_pneu2 dot - F*_pneu2 dot along "
                              "the control model, with b_2 = F_v2 (undefined in the paper). The extracted second "
                              "line is garbled: read with (C1 + C2) multiplying (z3/M - z1 - C2 z2) (paper_forms); "
                              "the literal token order does not agree (variant)."})

    def eq31(self):
        return Check("eq31", "real control q_mA2", [self.cmp("q_mA2", self.f.eq31()["q_mA2"], self.bs.qA2,
                                                                  product_ref=("backstepping_laws", "u", 0))],
                     explain={"agree": "q_mA2 solves z3 dot = -C3 z3 - K_i3 z3i - z2/M along (16); f0..f4 agree with "
                                       "b_2 = F_v2 and the 'R' of f_2 read as r (neither b_2 nor R is defined in the "
                                       "paper; 'R' is a typo for r)."})

    # --- Lyapunov claims --------------------------------------------------------------------------
    def _printed_controls(self):
        """The printed laws, with K_pneu dot of (36), (52) read as the reference rate (literally they are implicit)."""
        return {n.q_mA2: self.f.eq31()["q_mA2"], n.q_mT2: self.f.eq36()["q_mT2"].xreplace({n.dK_pneu2: n.dK_pneud2}),
                n.q_mA1: self.f.eq47()["q_mA1"], n.q_mT1: self.f.eq52()["q_mT1"].xreplace({n.dK_pneu1: n.dK_pneud1})}

    def _derived_controls(self):
        bs = self.bs
        return {n.q_mA2: bs.qA2, n.q_mT2: bs.qT2, n.q_mA1: bs.qA1, n.q_mT1: bs.qT1}

    def _loop(self, printed: bool):
        """(error bindings, closed-loop error rates, bound controls) of the control model closed by the
        printed or the derived virtual controls (28), (44) and real controls (31), (36), (47), (52)."""
        return self._memoized(("loop", printed), lambda: self._build_loop(printed))

    def _build_loop(self, printed: bool):
        if printed:
            F2s = D.bind(self.f.eq28()["F*_pneu2"], {**self.geo, n.z1: self.bs.z[n.z1], n.z2: self.bs.z[n.z2]})
            F1s = D.bind(self.f.eq44()["F*_pneu1"], {**self.geo, n.z5: self.bs.z[n.z5], n.z6: self.bs.z[n.z6]})
        else:
            F2s, F1s = self.bs.F2s, self.bs.F1s
        Fst = {n.F_pneu2: F2s, n.F_pneu1: F1s}
        eb = {**self.geo, **D.error_bindings(Fst)}
        ctl = {s: D.bind(e, eb) for s, e in (self._printed_controls() if printed else self._derived_controls()).items()}
        return eb, D.closed_loop_rates(ctl, Fst), ctl

    def _lyapunov(self, label, V, claim, printed=True):
        """The claim (printed side) against dV/dt along the loop (derived side)."""
        def build():
            eb, zr, _ = self._loop(printed)
            return Comparison(label, D.bind(claim, eb), D.bind(D.lyapunov_rate(V, zr), eb))
        return self._memoized(("lyapunov", label, V, claim, printed), build)

    def _residual49(self):
        """dV3/dt - (49) along the printed loop, in paper symbols (g6' = the z6 gain of (47))."""
        g6, g6p = _G6, _G6_PRINTED
        z5, z6, z7, C5, C6, C7 = n.z5, n.z6, n.z7, n.C5, n.C6, n.C7
        res = ((C5 - C5**2) * z5**2 + (C6 - C6**2) * z6**2 + (C7 - C7**2) * z7**2 + (C5 - C6) * z5 * z6
               + (C6 * g6 - C7 * g6p) * z6 * z7 + (1 - C7) * n.K_i7 * z7 * n.z7i - C6 * z6 * n.v1 * n.v2 / _r2)
        return res, D.bind(res, self._loop(True)[0])

    def _residual54(self):
        """dV4/dt - (54) along the printed loop, in paper symbols (q_mA1: the applied (47))."""
        eb, _, ctl = self._loop(True)
        res = -4 * n.k**2 * n.r * n.T * n.y1 * n.q_mA1 * n.z8 / (n.l1 * L_p(n.y1, n.l1) * L_n(n.y1, n.l1))
        return res, D.bind(res, {**eb, n.q_mA1: ctl[n.q_mA1]})

    def eq33(self):
        return Check("eq33", "dV1/dt", [self._lyapunov("dV1/dt", self.f.eq32()["V1"], self.f.eq33()["dV1"])],
                     explain={"agree": "V1 of (32) differentiated along the control model closed by (28), (31): "
                                       "exactly (33)."})

    # --- section 5.2 -------------------------------------------------------------------------------
    def eq35(self):
        return Check("eq35", "open-loop z4 dot", [self.cmp("z4 dot", self.f.eq35()["dz4"], D.ddt(self.bs.z[n.z4]))],
                     explain={"agree": "K_pneu2 dot of (16) minus the reference rate."})

    def eq36(self):
        p = self.f.eq36()["q_mT2"]
        slip = (n.dK_pneud2 - n.dK_pneu2) * L_p(n.y2, n.l2) * L_n(n.y2, n.l2) / (n.k**2 * n.r * n.T)
        return Check("eq36", "real control q_mT2", [self.cmp("q_mT2", p, self.bs.qT2)],
                     differences=[self.diff("q_mT2", "K_pneu2 dot printed for K_pneud2 dot", slip)],
                     variants=[Variant("read with K_pneud2 dot",
                                       self.cmp("q_mT2 read", p.xreplace({n.dK_pneu2: n.dK_pneud2}), self.bs.qT2))],
                     explain={"disagree": "(36) prints K_pneu2 dot (the state's own rate, which makes the law "
                                          "implicit) where the reference rate K_pneud2 dot of (35) is meant; read so, "
                                          "it agrees exactly (variant). L_pi(y_i) L_ni(y_i) read with i = 2. No "
                                          "numerical consequence once read correctly.",
                              "agree": "q_mT2 solves z4 dot = -C4 z4."})

    def eq37(self):
        return Check("eq37", "Lyapunov function V2", [self.cmp("V2", self.f.eq37()["V2"], D.design_lyapunov()[1])],
                     explain={"agree": "the design's unit-weight candidate of step 4 (positive definite in z4)."})

    def eq38(self):
        return Check("eq38", "dV2/dt", [self._lyapunov("dV2/dt", self.f.eq37()["V2"], self.f.eq38()["dV2"])],
                     explain={"agree": "V2 along the loop closed by (36) (read with K_pneud2 dot): exactly (38)."})

    # --- section 5.3 -------------------------------------------------------------------------------
    def eq43(self):
        return Check("eq43", "open-loop z6 dot", [self.cmp("z6 dot", self.f.eq43()["dz6"], D.ddt(self.bs.z[n.z6]))],
                     differences=[self.diff("z6 dot", "Coriolis term of (18): -2 v1 v2/(y2+k2), printed -v1 v2/(y2+k2)",
                                            -n.v1 * n.v2 / _r2)],
                     relevance=[self.rel("missing -v1 v2/(y2+k2)", n.v1 * n.v2 / _r2, n.a_d1, "|a_d1|", "m/s^2")],
                     explain={"disagree": "(18) gives C1/M11 = 2 v1 v2/(y2+k2) (C1 = 2 M r2 r2' r4'/(d6^2 cos "
                                          "theta5)); (43) has v1 v2/(y2+k2). Agreeing form: ... - 2 v1 v2/(y2+k2) - "
                                          "a_d1 + C5 z5 dot.",
                              "agree": "z6 dot along the control model."})

    def eq44(self):
        term = n.M * n.v1 * n.v2 * _r2 / (n.d6**2 * _c5)
        return Check("eq44", "virtual control F*_pneu1", [
            self.cmp("F*_pneu1", self.f.eq44()["F*_pneu1"], self.bs.F1s, product_ref=("virtual_controls", "F1s", 0))],
                     differences=[self.diff("F*_pneu1", "second half of the Coriolis compensation", term)],
                     relevance=[self.rel("missing M v1 v2 (y2+k2)/(d6^2 cos theta5)", term,
                                         self.f.eq44()["F*_pneu1"], "|F*_pneu1|", "N")],
                     explain={"disagree": "F*_pneu1 solving z6 dot = -z5 - C6 z6 along (18) has 2 M v1 v2 "
                                          "(y2+k2)/(d6^2 cos theta5); (44) has half of it (consistent with (43), and "
                                          "with Appendix A which has 2 v1 v2). Agreeing form: replace M v1 v2 "
                                          "(y2+k2)/(d6^2 cos theta5) by 2 M v1 v2 (y2+k2)/(d6^2 cos theta5).",
                              "agree": "F*_pneu1 solves z6 dot = -z5 - C6 z6."})

    def eq46(self):
        return Check("eq46", "closed-loop z6 dot", [self.cmp("z6 dot", self.f.eq46()["dz6"], D.ddt(self.bs.z[n.z6]))],
                     explain={"agree": "z6 dot along (18) with F_pneu1 = F*_pneu1 + z7 (F*_pneu1 derived, with 2 v1 "
                                       "v2): exactly (46). (46) also follows from the printed (43), (44), which share "
                                       "the missing factor 2; z7 dot = F_pneu1 dot - F*_pneu1 dot is a definition."})

    def eq47(self):
        term = -n.l1 / (2 * n.k * n.r * n.T) * (_G6 - _G6_PRINTED) * n.z6
        return Check("eq47", "real control q_mA1", [self.cmp("q_mA1", self.f.eq47()["q_mA1"], self.bs.qA1)],
                     differences=[self.diff("q_mA1", "z6 gain: d6^2 cos theta5/(M (y2+k2)^2), printed d6 cos "
                                                     "theta5/(M (y2+k2)^2)", term)],
                     explain={"disagree": "q_mA1 must cancel the cross term g6 z6 z7 of V3 dot, g6 = d(v1 "
                                          "dot)/dF_pneu1 = d6^2 cos theta5/(M (y2+k2)^2) (the z7 coefficient of (46)); "
                                          "(47) prints d6 instead of d6^2 (perhaps an exponent lost in extraction). "
                                          "Agreeing form: ... - d6^2 cos theta5/(M (y2+k2)^2) z6. The term vanishes on "
                                          "the reference (z6 = 0); as a feedback gain the printed one is 1/d6 = 2.09 "
                                          "times too large (d6 in m).",
                              "agree": "q_mA1 solves z7 dot = -C7 z7 - K_i7 z7i - g6 z6."})

    def eq48(self):
        return Check("eq48", "Lyapunov function V3", [self.cmp("V3", self.f.eq48()["V3"], D.design_lyapunov()[2])],
                     differences=[self.diff("V3", "weights C5, C6, C7 where the design has 1",
                                            ((1 - n.C5) * n.z5**2 + (1 - n.C6) * n.z6**2 + (1 - n.C7) * n.z7**2) / 2)],
                     explain={"disagree": "(48) weights z5^2, z6^2, z7^2 by C5, C6, C7; the design of (41)-(47) (cross "
                                          "terms z5 z6 and z6 z7 cancelled between consecutive errors, as in V1 of "
                                          "(32)) needs unit weights: with (48), (49) does not follow (see eq49). (48) "
                                          "is positive definite. Agreeing form: V3 = z5^2/2 + z6^2/2 + z7^2/2 + K_i7 "
                                          "z7i^2/2.",
                              "agree": "the design's unit-weight candidate."})

    def eq49(self):
        V3, claim = self.f.eq48()["V3"], self.f.eq49()["dV3"]
        unit = D.design_lyapunov()[2]
        res, res_bound = self._residual49()
        return Check("eq49", "dV3/dt", [self._lyapunov("dV3/dt", V3, claim)],
                     differences=[Difference("dV3/dt", "dV3/dt - (49)", res, res_bound)],
                     variants=[Variant("unit weights, derived (44), (47)",
                                       self._lyapunov("unit", unit, claim, printed=False)),
                               Variant("(48) weights, derived (44), (47)",
                                       self._lyapunov("weights", V3, claim, printed=False)),
                               Variant("unit weights, printed (44), (47)",
                                       self._lyapunov("unit printed", unit, claim))],
                     explain={"disagree": "V3 of (48) differentiated along the control model closed by the printed "
                                          "(44), (47) is not (49): the residual (difference) has the weight terms, "
                                          "cross terms (C5 - C6) z5 z6, (C6 g6 - C7 g6') z6 z7, (1 - C7) K_i7 z7 z7i "
                                          "(with C7 = 150 this last one makes dV3/dt indefinite) and -C6 z6 v1 "
                                          "v2/(y2+k2) from (44). (49) holds with unit weights and the derived (44), "
                                          "(47) (variants); the weights alone break it, and so do (44), (47) alone.",
                              "agree": "(49) holds along the stated loop."})

    # --- section 5.4 -------------------------------------------------------------------------------
    def eq51(self):
        p = self.f.eq51()["dz8"]
        return Check("eq51", "open-loop z8 dot", [self.cmp("z8 dot", p, D.ddt(self.bs.z[n.z8]))],
                     differences=[self.diff("z8 dot", "K_pneu1 dot printed for K_pneud1 dot",
                                            n.dK_pneu1 - n.dK_pneud1)],
                     variants=[Variant("read with K_pneud1 dot",
                                       self.cmp("z8 dot read", p.xreplace({n.dK_pneu1: n.dK_pneud1}),
                                                D.ddt(self.bs.z[n.z8])))],
                     explain={"disagree": "(51) ends with - K_pneu1 dot where z8 dot = K_pneu1 dot - K_pneud1 dot "
                                          "needs the reference rate K_pneud1 dot (literally the right side would be "
                                          "K_pneu1 dot - K_pneu1 dot); read so, it agrees exactly (variant). No "
                                          "numerical consequence.",
                              "agree": "K_pneu1 dot of (16) minus the reference rate."})

    def eq52(self):
        p = self.f.eq52()["q_mT1"]
        LpLn = L_p(n.y1, n.l1) * L_n(n.y1, n.l1)
        sign = 4 * n.y1 * n.q_mA1 / n.l1
        slip = (n.dK_pneud1 - n.dK_pneu1) * LpLn / (n.k**2 * n.r * n.T)
        read = p.xreplace({n.dK_pneu1: n.dK_pneud1})
        z8_err = -4 * n.k**2 * n.r * n.T * n.y1 * n.q_mA1 / (n.l1 * LpLn * n.C8)
        return Check("eq52", "real control q_mT1", [self.cmp("q_mT1", p, self.bs.qT1)],
                     differences=[self.diff("q_mT1", "sign of 2 y1 q_mA1/l1 (printed -, derived +)", sign),
                                  self.diff("q_mT1", "K_pneu1 dot printed for K_pneud1 dot", slip)],
                     variants=[Variant("read with K_pneud1 dot (sign kept)", self.cmp("q_mT1 read", read, self.bs.qT1)),
                               Variant("read with K_pneud1 dot and + 2 y1 q_mA1/l1",
                                       self.cmp("q_mT1 corrected", read + sign, self.bs.qT1))],
                     relevance=[self.rel("4 y1 q_mA1/l1 (printed - derived)", sign, self.bs.qT1, "|q_mT1|", "kg/s"),
                                self.rel("steady K_pneu1 error -4 k^2 r T y1 q_mA1/(l1 L_p1 L_n1 C8) the sign causes",
                                         z8_err, n.K_pneud1, "K_pneud1", "N/m")],
                     explain={"disagree": "q_mT1 solving z8 dot = -C8 z8 along (16) has + 2 y1 q_mA1/l1 (B_11/B2 = "
                                          "2/l1, as + 2 y2 q_mA2/l2 in (36)); (52) prints - 2 y1 q_ma1/l1 (q_ma1 read "
                                          "as q_mA1), and K_pneu1 dot for K_pneud1 dot as (51). With the printed sign, "
                                          "z8 dot = -C8 z8 - 4 k^2 r T y1 q_mA1/(l1 L_p1 L_n1): a stiffness error "
                                          "driven by the active flow (size below). Agreeing form: (K_pneud1 dot - C8 "
                                          "z8) L_p1 L_n1/B2 + A2 v1 F_pneu1/B2 - A1 v1 y1 K_pneu1/B2 + 2 y1 q_mA1/l1.",
                              "agree": "q_mT1 solves z8 dot = -C8 z8."})

    def eq54(self):
        V4, claim = self.f.eq53()["V4"], self.f.eq54()["dV4"]
        res, res_bound = self._residual54()
        return Check("eq54", "dV4/dt", [self._lyapunov("dV4/dt", V4, claim)],
                     differences=[Difference("dV4/dt", "dV4/dt - (54), from the sign in (52)", res, res_bound)],
                     variants=[Variant("derived (52)", self._lyapunov("derived", V4, claim, printed=False))],
                     explain={"disagree": "V4 along the loop closed by (52) (read with K_pneud1 dot) is not (54): the "
                                          "sign of 2 y1 q_mA1/l1 leaves -4 k^2 r T y1 q_mA1 z8/(l1 L_p1 L_n1), "
                                          "sign-indefinite. With the derived (52), (54) holds (variant).",
                              "agree": "(54) holds."})

    def _sum_of_parts(self, label, pairs, printed):
        """(56) as the sum of the V_k parts along one loop: d/dt is linear, so dV/dt = sum dV_k/dt."""
        parts = [self._lyapunov(f"{label} {i}", V, c, printed) for i, (V, c) in enumerate(pairs)]
        return Comparison(label, sum((p.printed for p in parts), sp.Integer(0)),
                          sum((p.derived for p in parts), sp.Integer(0)),
                          parts=tuple((p.printed, p.derived) for p in parts))

    def eq56(self):
        f = self.f
        # (56) splits its sum by the V_k of (55): -C1 z1^2 - C2 z2^2 - C3 z3^2 for V1, and so on
        claim = f.eq56()["dV"]
        split = [-(n.C1 * n.z1**2 + n.C2 * n.z2**2 + n.C3 * n.z3**2), -n.C4 * n.z4**2,
                 -(n.C5 * n.z5**2 + n.C6 * n.z6**2 + n.C7 * n.z7**2), -n.C8 * n.z8**2]
        if sp.expand(sum(split) - claim) != 0:        # the printed (56) is not this sum: test it whole
            split = [claim, 0, 0, 0]
        Vs = [f.eq32()["V1"], f.eq37()["V2"], f.eq48()["V3"], f.eq53()["V4"]]
        if sp.expand(sum(Vs) - f.eq55()["V"]) != 0:
            Vs = [f.eq55()["V"], 0, 0, 0]
        main = self._sum_of_parts("dV/dt", list(zip(Vs, split, strict=True)), True)
        unit = self._sum_of_parts("unit", list(zip(D.design_lyapunov(), split, strict=True)), False)
        (r49, b49), (r54, b54) = self._residual49(), self._residual54()
        return Check("eq56", "dV/dt of the whole loop", [main],
                     differences=[Difference("dV/dt", "residual of (49)", r49, b49, part=2),
                                  Difference("dV/dt", "residual of (54)", r54, b54, part=3)],
                     variants=[Variant("unit weights, all derived laws", unit)],
                     explain={"disagree": "V = V1 + V2 + V3 + V4 (55) along the loop of all printed laws: the "
                                          "residuals of (49) and (54) remain (differences); with unit weights in V3 "
                                          "and the derived (44), (47), (52), dV/dt = -sum C_i z_i^2 holds (variant). "
                                          "Even then dV/dt is only negative semi-definite in (z, z3i, z7i): "
                                          "convergence of the integral errors needs LaSalle/Barbalat, not 'negative "
                                          "definite'. All of it is along the control model (21) with sgn held and "
                                          "continuous controls, not along the plant.",
                              "agree": "(56) holds along the control model (21) with sgn held; dV/dt is negative "
                                       "semi-definite in (z, z3i, z7i)."})

    # --- section 6 ---------------------------------------------------------------------------------
    def eq57(self):
        p = self.f.eq57()
        return Check("eq57", "error variables of the closed-loop stiffness definitions", [
            Comparison("z1 (of K_cl2)", p["z1 (of K_cl2)"], self.bs.z[n.z1]),
            Comparison("z4 (of K_cl1)", p["z4 (of K_cl1)"], self.bs.z[n.z5])],
            explain={"disagree": "(57) writes K_cl1 = dF_e1/dz4 'with z1 = y1 - y_d1 and z4 = y2 - y_d2': an index "
                                 "slip; the position errors are z1 = y2 - y_d2 (23) and z5 = y1 - y_d1 (39), as (59) "
                                 "uses (K_cl1 = dF_e1/dz5). Agreeing form: K_cl2 = dF_e2/dz1, K_cl1 = dF_e1/dz5. No "
                                 "numerical consequence.",
                     "agree": "consistent with (23), (39)."})

    def eq58(self):
        p = self.f.eq58()
        Fe1, Fe2 = D.quasi_static_forces()
        term = n.M * _r2 * n.v1 * n.v2 / (n.d6**2 * _c5)
        return Check("eq58", "quasi-static external forces",
                     [self.cmp("F_e2", p["F_e2"], Fe2), self.cmp("F_e1", p["F_e1"], Fe1)],
                     differences=[self.diff("F_e1", "Coriolis term of (18): 2 M (y2+k2) v1 v2/(d6^2 cos theta5), "
                                                    "printed once", term)],
                     relevance=[self.rel("missing M (y2+k2) v1 v2/(d6^2 cos theta5)", term, 50.0,
                                         "50 N (the disturbance of section 7.2, NOTES 5)", "N")],
                     explain={"disagree": "F_e from (5) with the M, C, G of (18) at zero accelerations: F_e2 agrees; "
                                          "F_e1 has the Coriolis term C1 = 2 M (y2+k2) v1 v2/(d6^2 cos theta5), (58) "
                                          "has half of it (as (43), (44)). Agreeing form: F_e1 = F_f1 - M (y2+k2)/(d6 "
                                          "cos theta5) (g sin theta1 - 2 v1 v2/d6) - F_pneu1 + F_pext1. It vanishes at "
                                          "rest (the disturbance scenario 7.2 holds constant references).",
                              "agree": "quasi-static (5) with (18)."})

    def eq59(self):
        p = self.f.eq59()
        strip = lambda e: e.replace(lambda x: isinstance(x, sp.Derivative), lambda x: x.expr)
        Fe1, Fe2 = D.quasi_static_forces()
        return Check("eq59", "closed-loop stiffness as derivatives of F_e at F_pneu = F*_pneu", [
            self.cmp("F_e2 differentiated in K_cl2", strip(p["K_cl2"]), Fe2.xreplace({n.F_pneu2: self.bs.F2s})),
            self.cmp("F_e1 differentiated in K_cl1", strip(p["K_cl1"]), Fe1.xreplace({n.F_pneu1: self.bs.F1s}))],
            explain={"agree": "with F_pneu = F*_pneu (derived) in the quasi-static F_e, the gravity, friction and "
                              "Coriolis terms cancel and F_e is exactly the function (59) differentiates. (With the "
                              "printed (44) and (58) they cancel as well: both lack the same factor 2.)"})

    def _stiffness_damping(self, frozen: bool = True):
        """K_cl = dF_e/dz at fixed v tilde, B_cl = dF_e/dv tilde at fixed z, at F_pneu = F*_pneu (section 6).

        For cylinder 1 the inertia m1 = M (y2+k2)^2/(d6^2 cos theta5) is held constant when ``frozen``
        ('neglecting the variation of cos theta5')."""
        Fe1, Fe2 = D.quasi_static_forces()
        zs, vt = sp.symbols("zeta vtilde", real=True)
        m1 = self.bound(n.M * _r2**2 / (n.d6**2 * _c5))
        out = {}
        for i, (Fe, Fs, y, v, yd, vd, m) in (
                (2, (Fe2, self.bs.F2s, n.y2, n.v2, n.y_d2, n.v_d2, sp.Integer(1))),
                (1, (Fe1, self.bs.F1s, n.y1, n.v1, n.y_d1, n.v_d1, m1 if frozen else sp.Integer(1)))):
            F = n.F_pneu2 if i == 2 else n.F_pneu1
            e = (Fe.xreplace({F: Fs}) / m).xreplace({y: yd + zs, v: vd + vt})
            back = {zs: y - yd, vt: v - vd}
            out[f"K_cl{i}"] = (m * sp.diff(e, zs)).xreplace(back)
            out[f"B_cl{i}"] = (m * sp.diff(e, vt)).xreplace(back)
        return out

    def eq60(self):
        p = self.f.eq60()
        d, exact = self._stiffness_damping(), self._stiffness_damping(frozen=False)
        twin = {"K_cl1": ("closed_loop_from_gains", "K_cl", 0), "K_cl2": ("closed_loop_from_gains", "K_cl", 1)}
        return Check("eq60", "closed-loop stiffnesses",
                     [self.cmp(k, p[k], d[k], product_ref=twin[k]) for k in ("K_cl2", "K_cl1")],
                     relevance=[self.rel("K_cl1 exact - (60) (the neglected variation of cos theta5)",
                                         exact["K_cl1"] - self.bound(p["K_cl1"]), p["K_cl1"], "K_cl1", "N/m")],
                     explain={"agree": "dF_e2/dz1 (z2 = v2 tilde + C1 z1) = M (C1 C2 + 1) exactly; dF_e1/dz5 = "
                                       "m1 (C5 C6 + 1) with m1 held constant, as the text says ('neglecting the "
                                       "variation of cos theta5 in K_cl2': read K_cl1, K_cl2 has no cos theta5). The "
                                       "neglected term -dm1/dy1 (a_d1 + (C5^2 - 1) z5 - (C5 + C6) z6) vanishes at the "
                                       "unloaded equilibrium; its size on the tracking reference is below."})

    def eq62(self):
        p = self.f.eq62()
        d = self._stiffness_damping(frozen=False)
        twin = {"B_cl1": ("closed_loop_from_gains", "B_cl", 0), "B_cl2": ("closed_loop_from_gains", "B_cl", 1)}
        return Check("eq62", "closed-loop dampings",
                     [self.cmp(k, p[k], d[k], product_ref=twin[k]) for k in ("B_cl2", "B_cl1")],
                     explain={"agree": "dF_e/d v tilde at fixed z (exact: m1 does not depend on the velocity)."})

    def eq63(self):
        p = self.f.eq63()
        d = self._stiffness_damping()
        gains = {n.C1: p["C1"], n.C2: p["C2"], n.C5: p["C5"], n.C6: p["C6"]}
        comps = []
        for key, target in (("K_cl2", n.K_cl2), ("B_cl2", n.B_cl2), ("K_cl1", n.K_cl1), ("B_cl1", n.B_cl1)):
            # the derived relations (60), (62) (polynomials in the gains) at the printed gains
            at_gains = d[key].xreplace({g_: self.bound(v_) for g_, v_ in gains.items()})
            comps.append(Comparison(f"{key} of (60)/(62) at the gains of (63)", at_gains, target))
        return Check("eq63", "gains from the closed-loop stiffness and damping", comps, resample=_at_reference,
                     explain={"agree": "the printed gains put into the derived (60), (62) return K_cl and B_cl: they "
                                       "are the two roots of x^2 - (B/m) x + K/m - 1 (m = M, m1), interchangeable."})

    def eq64(self):
        p = self.f.eq64()
        m1 = n.M * _r2**2 / (n.d6**2 * _c5)
        comps = []
        printed1 = sp.And(p["K_cl1 > m1"], p["B_cl1 >= 2 sqrt(m1 (K_cl1 - m1))"])
        printed2 = sp.And(p["K_cl2 > M"], p["B_cl2 >= 2 sqrt(M (K_cl2 - M))"])
        for i, (K, B, m, printed) in ((1, (n.K_cl1, n.B_cl1, m1, printed1)), (2, (n.K_cl2, n.B_cl2, n.M, printed2))):
            delta = B**2 - 4 * m * (K - m)
            derived = sp.And(delta >= 0, B - sp.sqrt(delta) > 0)      # both roots of (63) real and > 0
            comps.append(self.cmp(f"cylinder {i}", printed, derived, kind="predicate"))
        return Check("eq64", "feasibility conditions", comps, method="numeric", resample=straddle_feasibility,
                     explain={"agree": "at points on both sides of the bounds, (64) holds exactly where both gains of "
                                       "(63) are real and strictly positive (necessary and sufficient). Reading: the "
                                       "square root of the third line covers m1 (K_cl1 - m1), like the fourth line."})

    def eq67(self):
        p = self.f.eq67()
        Kj, J = D.joint_stiffness_matrix()
        Jb = {n.J11: J[0, 0], n.J12: J[0, 1], n.J21: J[1, 0], n.J22: J[1, 1]}
        return Check("eq67", "joint closed-loop stiffnesses from the Cartesian ones", [
            self.cmp("K_cl1", p["K_cl1"], Kj[0, 0], extra=Jb, product_ref=("gain_tuning", "K_cl1", 0)),
            self.cmp("K_cl2", p["K_cl2"], Kj[1, 1], extra=Jb, product_ref=("gain_tuning", "K_cl2", 0))],
            variants=[Variant("off-diagonal of J^T K J vanishes for K_clx = K_cly",
                              Comparison("K12 at K_clx = K_cly", Kj[0, 1].xreplace({n.K_cly: n.K_clx}), 0, scale=1.0))],
            explain={"agree": "the diagonal of -d(J^T F)/dq for the Cartesian spring F = -diag(K_clx, K_cly)(pos - "
                              "pos_d) of (65), (66) at the unloaded equilibrium (F = 0): the transformation is valid "
                              "only there (the paper says so) and drops the off-diagonal entries, which vanish when "
                              "K_clx = K_cly because J^T J is diagonal (M12 = 0 in (6))."})

    # --- Appendix A --------------------------------------------------------------------------------
    def appA(self):
        r4 = n.y1 + n.k1
        Q = n.a_d1 + (n.C5**2 - 1) * n.z5 - (n.C5 + n.C6) * n.z6
        B = -n.g * n.d6 * sp.sin(n.th1) + 2 * n.v1 * n.v2 + _r2 * Q
        pre = n.M * _r2 / (n.d6**2 * _c5)
        centrifugal = 4 * _r2 * r4**2 * n.v1**2 / (4 * n.d3**2 * n.d6**2 - (r4**2 - n.d3**2 - n.d6**2) ** 2)
        terms = [
            ("friction rate F_v1 v1 dot of F_f1 in (44) missing", n.F_v1 * n.dv1),
            ("d(cos theta5)/dt = -sin theta5 theta5 dot: sin theta5 missing",
             n.M * _r2 * n.d6**2 * (sp.sin(n.th5) - 1) * n.dth5 / (n.d6**4 * _c5**2) * B),
            ("v1 dot of (43) (v1 v2/(y2+k2)) used where (18) gives 2 v1 v2/(y2+k2)",
             pre * (-2 * n.v1 * n.v2**2 / _r2 + (n.C5 + n.C6) * n.v1 * n.v2)),
            ("v2 dot of the full model (6), (9) (g cos theta1 + centrifugal) used where (18) has neither",
             -pre * 2 * n.v1 * (n.g * sp.cos(n.th1) + centrifugal)),
            ("C5 z5 printed where z6 dot has C5 z5 dot", -pre * _r2 * (n.C5 + n.C6) * n.C5 * (n.dz5 - n.z5)),
        ]
        printed = self.f.appA()["dF*_pneu1"]
        ref = product.output("virtual_controls", "dF1s")
        main = self.cmp("dF*_pneu1", printed, self.bs.dF1s, product_ref=("virtual_controls", "dF1s", 0))
        corrected = self.bound(printed, self.acc) + sum(self.bound(e, self.acc) for _, e in terms)
        return Check("appA", "time derivative of F*_pneu1 (Appendix A)", [main],
                     differences=[self.diff("dF*_pneu1", label, e, self.acc) for label, e in terms],
                     variants=[Variant("printed + differences against the product (numeric)",
                                       Comparison("corrected", corrected, self.bs.dF1s, reference=ref,
                                                  reference_name="the product's dF1s"), method="numeric"),
                               Variant("theta1 dot read as (17) (-v1/d6)",
                                       self.cmp("(17) reading", printed.xreplace({n.dth1: -n.v1 / n.d6}),
                                                self.bs.dF1s))],
                     relevance=[self.rel(label, e, self.bs.dF1s, "|dF*_pneu1/dt|", "N/s", self.acc)
                                for label, e in terms],
                     explain={"disagree": "the time derivative of the derived F*_pneu1 along the control model (16), "
                                          "(18) differs from Appendix A by exactly five terms (differences, verified "
                                          "exactly): the friction rate, the sin theta5 of d(cos theta5)/dt, v1 dot "
                                          "taken from (43) (one v1 v2) although the bracket differentiated has 2 v1 "
                                          "v2, v2 dot taken from the full model (6), (9) instead of (18), and C5 z5 "
                                          "for C5 z5 dot. Readings of the garbled lines in paper_forms. Agreeing form: "
                                          "Appendix A plus these terms (also checked against the product, variant).",
                              "agree": "Appendix A is the derivative of (44) along the control model."})


# ============================================================================ product cross-checks
@functools.lru_cache(maxsize=1)
def product_checks() -> tuple[Check, ...]:
    """The audit's derivations against the product's CasADi functions (numeric, per output entry)."""
    bs = D.backstepping()
    rates = D.model_rates()
    Mq, C, G = D.point_mass_dynamics()
    Kj, J = D.joint_stiffness_matrix()
    th1 = D.angles()[n.th1]
    xc, yc = D.end_effector(th1, _r2)
    m1 = D.bind(n.M * _r2**2 / (n.d6**2 * _c5), D.geometry_bindings())
    unit_V = sum(D.design_lyapunov())
    qT2 = bs.qT2.xreplace({n.q_mA2: bs.qA2})
    qT1 = bs.qT1.xreplace({n.q_mA1: bs.qA1_explicit})
    roots = lambda m, K, B: ((B + sp.sqrt(B**2 - 4 * m * (K - m))) / (2 * m),
                             (B - sp.sqrt(B**2 - 4 * m * (K - m))) / (2 * m))
    C1, C2 = roots(n.M, Kj[1, 1], n.B_cl2)
    C5, C6 = roots(m1, Kj[0, 0], n.B_cl1)
    X = (n.y2, n.v2, n.F_pneu2, n.K_pneu2, n.y1, n.v1, n.F_pneu1, n.K_pneu1)
    ang = D.angles()
    jet = D.joint_jet()
    spec = [
        ("passive_joints", "theta", [ang[n.th1], ang[n.th3], ang[n.th5]], None),
        ("fkm", "pos", [xc, yc], None),
        ("ikm", "q", [n.y1, n.y2], None),
        ("jacobian", "J", [J[0, 0], J[1, 0], J[0, 1], J[1, 1]], None),
        ("mass_matrix", "M", [Mq[0, 0], Mq[1, 0], Mq[0, 1], Mq[1, 1]], None),
        ("coriolis", "C", list(C), None),
        ("gravity", "G", list(G), None),
        ("k_pneu", "K", [FORMS.eq15(1)["K_pneu"], FORMS.eq15(2)["K_pneu"]], None),
        ("control_model_rhs", "Xdot", [rates[s] for s in X], None),
        ("virtual_controls", "F2s", [bs.F2s], None), ("virtual_controls", "dF2s", [bs.dF2s], None),
        ("virtual_controls", "F1s", [bs.F1s], None), ("virtual_controls", "dF1s", [bs.dF1s], None),
        ("backstepping_laws", "z", list(bs.z.values()), None),
        ("backstepping_laws", "u", [bs.qA2, qT2, bs.qA1_explicit, qT1], None),
        ("backstepping_laws", "V", [D.bind(unit_V, bs.z)], None),
        ("gain_tuning", "C1", [C1], _at_reference), ("gain_tuning", "C2", [C2], _at_reference),
        ("gain_tuning", "C5", [C5], _at_reference), ("gain_tuning", "C6", [C6], _at_reference),
        ("gain_tuning", "K_cl1", [Kj[0, 0]], _at_reference), ("gain_tuning", "K_cl2", [Kj[1, 1]], _at_reference),
        ("closed_loop_from_gains", "K_cl", [m1 * (n.C5 * n.C6 + 1), n.M * (n.C1 * n.C2 + 1)], None),
        ("closed_loop_from_gains", "B_cl", [m1 * (n.C5 + n.C6), n.M * (n.C1 + n.C2)], None),
    ] + [("joint_reference", out, list(exprs), None) for out, exprs in jet.items()]
    out = []
    for fn, name, exprs, resample in spec:
        comps = [Comparison(f"{name}[{j}]", e, e, reference=product.output(fn, name, j), reference_name=f"{fn}.{name}",
                            scale=1e-6 if e == 0 else 0.0)
                 for j, e in enumerate(exprs)]
        out.append(Check(f"{fn}.{name}", f"product {fn} -> {name}", comps, method="numeric", resample=resample,
                         explain={"agree": "the product's function equals the audit's derivation.",
                                  "disagree": "the product's function differs from the audit's derivation."}))
    return tuple(out)
