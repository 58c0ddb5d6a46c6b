"""The paper's printed equations, typed once, as printed (Herzig et al., CEP 73 (2018) 26-39).

This module is the only place where the paper's formulas are typed.  The product's models
(``models/``) never import it: they derive their equations; the verifier compares.

Rules followed here:

1. **As printed.**  Signs, factors and symbols are those of the paper, also where they look
   wrong (a wrong-looking form is exactly what the audit must be able to report).
2. **Garbled extraction.**  The source is a text extraction of the PDF; where it is garbled
   (unbalanced or displaced parentheses, a formula split over lines) the reading taken is
   stated in a comment next to the formula, with the reason.
3. **Undefined symbols.**  Two symbols are used but never defined (``b_2`` of (30)-(31),
   ``R`` of f_2 in (31)) and one is a case slip of a defined one (``q_ma1`` in (52)).  They
   are typed as printed (:mod:`.notation` has them) and :data:`UNDEFINED_SYMBOL_READINGS`
   says how they are read.  A symbol that *is* defined but is the wrong one (K_pneu dot in
   (36), (51), (52), where the reference rate K_pneud dot is meant) is kept as printed.

Each ``eqN`` method returns a dict ``label -> SymPy expression`` in the symbols of
:mod:`.notation` (paper symbols such as theta_1, z_5, F_f1 stay symbols; a check binds them).
Cylinder-indexed equations take the cylinder ``i`` (1 or 2).  The methods live on
:class:`PrintedForms` so that a test can subclass it and mutate one equation.
"""
from __future__ import annotations

import sympy as sp

from . import notation as n
from .notation import (B_cl1, B_cl2, C1, C2, C3, C4, C5, C6, C7, C8, CYL, F_f1, F_f2,
                       F_pext1, F_pext2, F_pneu1, F_pneu2, K_cl1, K_cl2, K_clx, K_cly, K_i3, K_i7,
                       K_pneu1, K_pneu2, K_pneud2, M, P_atm, T, a_d1, a_d2, d3, d6, dF_pneu1,
                       dF_pneu1_star, dF_pneu2, dK_pneu1, dK_pneu2, dK_pneud2, dr2, dr4, dth1, dth5,
                       dv1, dz1, dz5, g, gamma3, j_d1, j_d2, k, k1, k2, l1, l2, q_mA2, q_mT1,
                       q_mT2, r, r2, r4, th1, th5, v1, v2, v_d2, x_c, y1, y2, y_c, y_d1, y_d2,
                       z1, z2, z3, z3i, z4, z5, z6, z7, z7i, z8)

UNDEFINED_SYMBOL_READINGS = {
    n.b2: (n.F_v2, "b_2 of (30), (31) is never defined; it comes from differentiating "
                   "F_f2 = F_c2 sgn(v2) + F_v2 v2 with sgn held constant, so b_2 = F_v2 (NOTES 1)"),
    n.R_undefined: (n.r, "f_2 of (31) has 'R' where f_0, f_1, f_3, f_4 have r; no R is defined in the "
                         "paper: read as the gas constant r"),
    n.q_ma1: (n.q_mA1, "(52) writes q_ma1 (lower-case a); read as q_mA1, the only flow of that name"),
}
"""symbol -> (reading, reason) for the symbols the paper uses without defining them."""

REMARKS = (
    "Table 3 lists 'gamma_5 = 0.7401 rad': it is the gamma_3 of (2), (4) (no gamma_5 exists; NOTES 1).",
    "Table 3 gives the strokes l1, l2 in m^2: they are lengths (0.2 m, 0.4 m, Table 1).",
    "Section 7 names the integral gain of step 7 'K_i8'; there is no K_i8: it is K_i7 of (47).",
    "Section 6 says 'neglecting the variation of cos theta5 in K_cl2' before (60); cos theta5 appears only in K_cl1.",
    "Section 7.1 writes y_cd(t) = -0.03 + 0.025 sin(500 x_ct(t)); read as x_cd (no x_ct is defined).",
    "Section 5.5 calls dV/dt = -sum C_i z_i^2 'negative definite'; in the state (z, z3i, z7i) it is only "
    "negative semi-definite (the integral errors do not appear).",
    "Sections 5 and 6 hold the gains C1, C2, C5, C6 constant when differentiating (Appendix A), while (63), (67) "
    "make them functions of the position: the Lyapunov claims (49), (56) hold for constant gains; the neglected "
    "terms (dF*/dC) C dot act only through the errors z (they vanish on the reference).",
)
"""Remarks on the text that are not the content of one equation (reported as such)."""


def L_p(y, l):
    """L_pi(y_i) = l_i/2 + y_i (below eq. 13)."""
    return l / 2 + y


def L_n(y, l):
    """L_ni(y_i) = l_i/2 - y_i (below eq. 13)."""
    return l / 2 - y


def _m1():
    """M (y2 + k2)^2 / (d6^2 cos theta5): the cylinder-1 inertia as printed throughout section 6."""
    return M * (y2 + k2) ** 2 / (d6**2 * sp.cos(th5))


def _A1():
    return 2 * (k + 1)


def _A2():
    return k * (k + 1)


def _B1(i):
    return 2 * k**2 * r * T / CYL[i]["l"]


def _B2():
    return k**2 * r * T


class PrintedForms:
    """The printed equations, one method per equation number (see the module docstring)."""

    # --- section 3.1: kinematics -----------------------------------------------------------
    def eq2(self):
        """(2) passive and cut joint angles as functions of r4."""
        return {"theta1": gamma3 - sp.asin((r4**2 - d3**2 - d6**2) / (2 * d3 * d6)),
                "theta3": -sp.asin((r4**2 + d3**2 - d6**2) / (2 * r4 * d3)),
                "theta5": sp.asin((r4**2 + d6**2 - d3**2) / (2 * r4 * d6))}

    def eq3(self):
        """(3) forward kinematics: O2 in R0."""
        return {"x_c": r2 * sp.sin(th1), "y_c": -r2 * sp.cos(th1)}

    def eq4(self):
        """(4) inverse kinematics (Paul's method); theta_1 of the first line is used in the others."""
        theta1 = sp.atan2(x_c, -y_c)
        return {"theta1": theta1,
                "r2": -y_c * sp.cos(theta1) + x_c * sp.sin(theta1),
                "r4": sp.sqrt(d3**2 + d6**2 - 2 * d3 * d6 * sp.sin(theta1 - gamma3))}

    # --- section 3.2: dynamics -------------------------------------------------------------
    def eq6(self):
        """(6) inertia matrix and centrifugal/Coriolis vector of the point mass at O2.

        Reading of C: the extraction splits the first entry over two lines,
        ``2 r2dot r4 + r2 r4dot (...)`` and ``M r2 r4dot / (d3 d6^2 cos(theta1-gamma3) cos theta5)``;
        it is their product (a fraction bar spanning the entry was lost): the product is
        the only combination with the dimension of a force.
        """
        c13 = sp.cos(th1 - gamma3)
        c5 = sp.cos(th5)
        return {"M11": M * r2**2 * r4 / (d3 * d6**2 * c13 * c5),
                "M12": sp.Integer(0), "M21": sp.Integer(0), "M22": M,
                "C1": (2 * dr2 * r4 + r2 * dr4 * (r4**2 * (r4**2 - d3**2 - d6**2)
                                                  / (2 * d3**2 * d6**2 * c13**2) + 1))
                      * M * r2 * dr4 / (d3 * d6**2 * c13 * c5),
                "C2": -M * dr4**2 * r4**2 * r2 / (d3**2 * d6**2 * c13**2)}

    def eq7(self):
        """(7) cos(theta1 - gamma3) and cos(theta5) 'deduced from (2)'."""
        return {"cos(theta1-gamma3)": sp.sqrt(1 - ((r4**2 - d3**2 - d6**2) / (2 * d3 * d6)) ** 2),
                "cos(theta5)": sp.sqrt(1 - ((r4**2 - d3**2 + d6**2) / (2 * r4 * d6)) ** 2)}

    def eq8(self, i):
        """(8) pneumatic force and atmospheric force on the rod of cylinder i."""
        c = CYL[i]
        return {"F_pneu": c["P_p"] * c["S_p"] - c["P_n"] * c["S_n"],
                "F_pext": P_atm * (c["S_p"] - c["S_n"])}

    def eq9(self):
        """(9) friction D (sgn(r4dot), sgn(r2dot) typed as the Coulomb-direction symbols), gravity G, f_pneu."""
        return {"D1": n.F_c1 * n.sgn1 + n.F_v1 * dr4, "D2": n.F_c2 * n.sgn2 + n.F_v2 * dr2,
                "G1": -M * g * r2 * sp.sin(th1) / (d6 * sp.cos(th5)),
                "G2": -M * g * sp.cos(th1),
                "f_pneu1": F_pneu1 - F_pext1, "f_pneu2": F_pneu2 - F_pext2}

    # --- section 4: control model ----------------------------------------------------------
    def eq13(self, i):
        """(13) polytropic chambers of constant temperature T."""
        c = CYL[i]
        return {"dP_p": k / (c["S_p"] * L_p(c["y"], c["l"])) * (r * T * c["q_p"] - c["P_p"] * c["S_p"] * c["v"]),
                "dP_n": k / (c["S_n"] * L_n(c["y"], c["l"])) * (r * T * c["q_n"] + c["P_n"] * c["S_n"] * c["v"])}

    def eq14(self, i):
        """(14) the A-T transform: active and pressurization flows."""
        c = CYL[i]
        Lp, Ln = L_p(c["y"], c["l"]), L_n(c["y"], c["l"])
        return {"q_mA": c["l"] / 2 * (c["q_p"] / Lp - c["q_n"] / Ln),
                "q_mT": c["l"] / 2 * (c["q_p"] / Lp + c["q_n"] / Ln)}

    def eq15(self, i):
        """(15) pneumatic stiffness K_pneui = -dF_pneui/dy_i = k (P_pi S_pi / L_pi + P_ni S_ni / L_ni)."""
        c = CYL[i]
        return {"K_pneu": k * (c["P_p"] * c["S_p"] / L_p(c["y"], c["l"]) + c["P_n"] * c["S_n"] / L_n(c["y"], c["l"]))}

    def eq16(self, i):
        """(16) the pneumatic model in (F_pneu, K_pneu), with A1, A2, B_1i, B2 as printed below it."""
        c = CYL[i]
        LpLn = L_p(c["y"], c["l"]) * L_n(c["y"], c["l"])
        return {"dF_pneu": 2 * k * r * T / c["l"] * c["q_A"] - c["K"] * c["v"],
                "dK_pneu": (_A1() * c["v"] * c["y"] * c["K"] - _A2() * c["v"] * c["F"]
                            - _B1(i) * c["y"] * c["q_A"]) / LpLn
                           + _B2() * c["q_T"] / LpLn}

    def eq17(self):
        """(17) linearized theta_1 rates, and the equilibrium x_e where they are taken."""
        return {"dtheta1": -v1 / d6, "ddtheta1": -dv1 / d6, "y1_e": sp.sqrt(d3**2 - d6**2) - k1}

    def eq18(self):
        """(18) the reduced M, C, G of the control model."""
        c5 = sp.cos(th5)
        return {"M11": M * r2**2 / (d6**2 * c5), "M12": sp.Integer(0), "M21": sp.Integer(0), "M22": M,
                "C1": 2 * M * r2 * dr2 * dr4 / (d6**2 * c5), "C2": sp.Integer(0),
                "G1": -M * g * r2 * sp.sin(th1) / (d6 * c5), "G2": sp.Integer(0)}

    # --- section 5.1: cylinder 2 position ----------------------------------------------------
    def eq23(self):
        return {"z1": y2 - y_d2}

    def eq24(self):
        return {"dz1": v2 - v_d2}

    def eq25(self):
        return {"v2*": v_d2 - C1 * z1}

    def eq26(self):
        return {"z2": v2 - self.eq25()["v2*"]}

    def eq27(self):
        """(27) closed-loop z1 dynamics and open-loop z2 dynamics (z1 dot kept as printed)."""
        return {"dz1": z2 - C1 * z1, "dz2": (F_pneu2 - F_pext2 - F_f2) / M - a_d2 + C1 * dz1}

    def eq28(self):
        return {"F*_pneu2": F_pext2 + F_f2 + M * (a_d2 + z1 * (C1**2 - 1) - z2 * (C1 + C2))}

    def eq29(self):
        return {"z3": F_pneu2 - self.eq28()["F*_pneu2"]}

    def eq30(self):
        """(30) closed-loop z2 and open-loop z3.

        Reading of the garbled second line.  The extraction gives
        ``- M(j_d2 + (C1^2-1)(z2 - C1 z1) - (z3/M - z1)) - C2 z2 (C1 + C2))``: one closing
        parenthesis too many and the factor (C1 + C2) detached at the end.  Read as
        ``- M(j_d2 + (C1^2-1)(z2 - C1 z1) - (C1 + C2)(z3/M - z1 - C2 z2))``: the same tokens,
        with (C1 + C2) multiplying the bracket it was split from (the bracket is the closed-loop
        z2 dot of the first line).  :meth:`eq30_literal` keeps the extraction's token order.
        """
        return {"dz2": z3 / M - z1 - C2 * z2,
                "dz3": dF_pneu2 - n.b2 * (F_pneu2 - F_pext2 - F_f2) / M
                       - M * (j_d2 + (C1**2 - 1) * (z2 - C1 * z1) - (C1 + C2) * (z3 / M - z1 - C2 * z2))}

    def eq30_literal(self):
        """(30), second line, parenthesised as the extraction's tokens run (an alternative reading)."""
        return {"dz3": dF_pneu2 - n.b2 * (F_pneu2 - F_pext2 - F_f2) / M
                       - M * (j_d2 + (C1**2 - 1) * (z2 - C1 * z1) - (z3 / M - z1)) - C2 * z2 * (C1 + C2)}

    def eq31(self):
        """(31) the first real control q_mA2 = f0 + f1 z1 + f2 z2 + f3 z3 + f4 z3i (f2 with its 'R')."""
        f0 = l2 * (n.b2 * (F_pneu2 - F_pext2 - F_f2) + M * K_pneu2 * v2) / (2 * M * k * r * T) \
            + l2 * M * j_d2 / (2 * k * r * T)
        f1 = M * l2 * (2 * C1 + C2 - C1**3) / (2 * k * r * T)
        f2 = l2 * (M**2 * (C1**2 + C1 * C2 + C2**2 - 1) - 1) / (2 * M * k * n.R_undefined * T)
        f3 = -l2 * (C1 + C2 + C3) / (2 * k * r * T)
        f4 = -K_i3 * l2 / (2 * k * r * T)
        return {"q_mA2": f0 + f1 * z1 + f2 * z2 + f3 * z3 + f4 * z3i}

    def eq32(self):
        return {"V1": z1**2 / 2 + z2**2 / 2 + z3**2 / 2 + K_i3 * z3i**2 / 2}

    def eq33(self):
        return {"dV1": -C1 * z1**2 - C2 * z2**2 - C3 * z3**2}

    # --- section 5.2: cylinder 2 stiffness ---------------------------------------------------
    def eq34(self):
        return {"z4": K_pneu2 - K_pneud2}

    def eq35(self):
        LpLn = L_p(y2, l2) * L_n(y2, l2)
        return {"dz4": (_A1() * v2 * y2 * K_pneu2 - _A2() * v2 * F_pneu2 - _B1(2) * y2 * q_mA2) / LpLn
                       + _B2() * q_mT2 / LpLn - dK_pneud2}

    def eq36(self):
        """(36) q_mT2, with the printed K_pneu2 dot; 'L_pi(y_i) L_ni(y_i)' read with i = 2 (the index of the step)."""
        return {"q_mT2": (dK_pneu2 - C4 * z4) / _B2() * L_p(y2, l2) * L_n(y2, l2)
                         + _A2() * v2 * F_pneu2 / _B2() - _A1() * v2 * y2 * K_pneu2 / _B2() + 2 * y2 * q_mA2 / l2}

    def eq37(self):
        return {"V2": z4**2 / 2}

    def eq38(self):
        return {"dV2": -C4 * z4**2}

    # --- section 5.3: cylinder 1 position ----------------------------------------------------
    def eq39(self):
        return {"z5": y1 - y_d1, "z6": v1 - self.eq41()["v1*"]}

    def eq40(self):
        return {"dz5": v1 - n.v_d1}

    def eq41(self):
        return {"v1*": n.v_d1 - C5 * z5}

    def eq42(self):
        return {"dz5": z6 - C5 * z5}

    def eq43(self):
        """(43) open-loop z6 dynamics (z5 dot kept as printed)."""
        return {"dz6": d6 / (y2 + k2) * (g * sp.sin(th1)
                                         - d6 * sp.cos(th5) / (M * (y2 + k2)) * (F_f1 + F_pext1 - F_pneu1))
                       - v1 * v2 / (y2 + k2) - a_d1 + C5 * dz5}

    def eq44(self):
        """(44) the virtual control F*_pneu1 (the extraction's stray closing parenthesis dropped)."""
        c5 = sp.cos(th5)
        return {"F*_pneu1": F_pext1 + F_f1
                            + M * (y2 + k2) ** 2 / (d6**2 * c5) * (a_d1 + (C5**2 - 1) * z5 - (C5 + C6) * z6)
                            + M * v1 * v2 * (y2 + k2) / (d6**2 * c5) - M * g * sp.sin(th1) * (y2 + k2) / (d6 * c5)}

    def eq45(self):
        return {"z7": F_pneu1 - self.eq44()["F*_pneu1"]}

    def eq46(self):
        return {"dz6": d6**2 * sp.cos(th5) / (M * (y2 + k2) ** 2) * z7 - z5 - C6 * z6,
                "dz7": dF_pneu1 - dF_pneu1_star}

    def eq47(self):
        """(47) q_mA1; F*_pneu1 dot is the named quantity of Appendix A."""
        return {"q_mA1": l1 / (2 * k * r * T) * (dF_pneu1_star + K_pneu1 * v1 - C7 * z7 - K_i7 * z7i
                                                 - d6 * sp.cos(th5) / (M * (y2 + k2) ** 2) * z6)}

    def eq48(self):
        return {"V3": C5 * z5**2 / 2 + C6 * z6**2 / 2 + C7 * z7**2 / 2 + K_i7 * z7i**2 / 2}

    def eq49(self):
        return {"dV3": -C5 * z5**2 - C6 * z6**2 - C7 * z7**2}

    # --- section 5.4: cylinder 1 stiffness ---------------------------------------------------
    def eq50(self):
        return {"z8": K_pneu1 - n.K_pneud1}

    def eq51(self):
        """(51) open-loop z8 dynamics, with the printed K_pneu1 dot as the last term."""
        LpLn = L_p(y1, l1) * L_n(y1, l1)
        return {"dz8": (_A1() * v1 * y1 * K_pneu1 - _A2() * v1 * F_pneu1 - _B1(1) * y1 * n.q_mA1) / LpLn
                       + _B2() * q_mT1 / LpLn - dK_pneu1}

    def eq52(self):
        """(52) q_mT1 as printed (K_pneu1 dot; 'q_ma1', see UNDEFINED_SYMBOL_READINGS)."""
        return {"q_mT1": (dK_pneu1 - C8 * z8) / _B2() * L_p(y1, l1) * L_n(y1, l1)
                         + _A2() * v1 * F_pneu1 / _B2() - _A1() * v1 * y1 * K_pneu1 / _B2() - 2 * y1 * n.q_ma1 / l1}

    def eq53(self):
        return {"V4": z8**2 / 2}

    def eq54(self):
        return {"dV4": -C8 * z8**2}

    def eq55(self):
        return {"V": self.eq32()["V1"] + self.eq37()["V2"] + self.eq48()["V3"] + self.eq53()["V4"]}

    def eq56(self):
        zs = (z1, z2, z3, z4, z5, z6, z7, z8)
        gains = (C1, C2, C3, C4, C5, C6, C7, C8)
        return {"dV": -sum(c * z**2 for c, z in zip(gains, zs, strict=True))}

    # --- section 6: disturbance rejection and closed-loop stiffness ------------------------------
    def eq57(self):
        """(57) the error variables the closed-loop stiffnesses are taken against, as printed:
        K_cl2 = dF_e2/dz1, K_cl1 = dF_e1/dz4 'with z1 = y1 - y_d1 et z4 = y2 - y_d2'."""
        return {"z1 (of K_cl2)": y1 - y_d1, "z4 (of K_cl1)": y2 - y_d2}

    def eq58(self):
        """(58) quasi-static external forces."""
        return {"F_e2": -(F_pneu2 - F_pext2 - F_f2),
                "F_e1": F_f1 - M * (y2 + k2) / (d6 * sp.cos(th5)) * (g * sp.sin(th1) - v1 * v2 / d6)
                        - F_pneu1 + F_pext1}

    def eq59(self):
        """(59) closed-loop stiffnesses as derivatives (unevaluated, as printed)."""
        return {"K_cl2": -M * sp.Derivative(n.a_d2 + z1 * (C1**2 - 1) - z2 * (C1 + C2), z1),
                "K_cl1": -sp.Derivative(_m1() * (a_d1 + (C5**2 - 1) * z5), z5)
                         + sp.Derivative(_m1() * (C5 + C6) * z6, z5)}

    def eq60(self):
        return {"K_cl2": M * (C1 * C2 + 1), "K_cl1": _m1() * (C5 * C6 + 1)}

    def eq62(self):
        return {"B_cl2": M * (C1 + C2), "B_cl1": _m1() * (C5 + C6)}

    def eq63(self):
        """(63) gains from the desired closed-loop stiffness and damping."""
        m1 = _m1()
        delta = B_cl1**2 - 4 * m1 * (K_cl1 - m1)
        sq2 = sp.sqrt(B_cl2**2 - 4 * M * (K_cl2 - M))
        return {"C1": (B_cl2 + sq2) / (2 * M), "C2": (B_cl2 - sq2) / (2 * M),
                "C5": d6**2 * sp.cos(th5) * (B_cl1 + sp.sqrt(delta)) / (2 * M * (y2 + k2) ** 2),
                "C6": d6**2 * sp.cos(th5) * (B_cl1 - sp.sqrt(delta)) / (2 * M * (y2 + k2) ** 2)}

    def eq64(self):
        """(64) feasibility conditions, as a list of relations that must all hold.

        Reading of the third line: the extraction closes the square root before
        ``(K_cl1 - M (y2 + k2)^2 / (d6^2 cos theta5))``; read as 2 sqrt(m1 (K_cl1 - m1)), like
        the fourth line (the other placement is not a damping dimensionally).
        """
        m1 = _m1()
        return {"K_cl1 > m1": sp.StrictGreaterThan(K_cl1, m1),
                "K_cl2 > M": sp.StrictGreaterThan(K_cl2, M),
                "B_cl1 >= 2 sqrt(m1 (K_cl1 - m1))": sp.GreaterThan(B_cl1, 2 * sp.sqrt(m1 * (K_cl1 - m1))),
                "B_cl2 >= 2 sqrt(M (K_cl2 - M))": sp.GreaterThan(B_cl2, 2 * sp.sqrt(M * (K_cl2 - M)))}

    def eq67(self):
        """(67) joint closed-loop stiffnesses from the Cartesian ones, J = [[J11, J12], [J21, J22]] of (65)."""
        J = sp.Matrix([[n.J11, n.J12], [n.J21, n.J22]])
        Kc = sp.diag(K_clx, K_cly)
        e1, e2 = sp.Matrix([1, 0]), sp.Matrix([0, 1])
        return {"K_cl1": (e1.T * J.T * Kc * J * e1)[0, 0], "K_cl2": (e2.T * J.T * Kc * J * e2)[0, 0]}

    # --- Appendix A ----------------------------------------------------------------------------
    def appA(self):
        """Appendix A: the time derivative of F*_pneu1.

        Readings of the garbled extraction (the rest is typed as extracted):

        - the third and fourth lines run ``2(d6/(y2+k2)(g sin theta1)) - v1 v2/(y2+k2)) v2``
          ``+ 2 v1 ((F_pneu2 - F_pneu1)/M) - v1 v2/(y2+k2)) v2``: one term broken in two,
          with pieces duplicated.  Read as ``2 (d6/(y2+k2) (g sin theta1 - d6 cos theta5 /
          (M (y2+k2)) (F_f1 + F_pext1 - F_pneu1)) - v1 v2/(y2+k2)) v2``, i.e. 2 v2 times the v1 dot
          of (43), which the last bracket of the appendix prints whole with exactly these tokens;
        - the fraction ``4 (y2+k2)(y1+k1)^2 v1^2 / (4 d3^2 d6^2 - ((y1+k1)^2 - d3^2 - d6^2)^2)``
          closes the bracket of ``2 v1 ( (F_pneu2 - F_pext2 - F_f2)/M + g cos theta1 + ...)``
          (the extraction's closing parenthesis after it): outside that bracket it would
          not have the dimension of the other terms (m^2/s^3);
        - theta_1 dot, theta_5 dot are the time derivatives of the angles of (2).
        """
        r2e = y2 + k2
        r4e = y1 + k1
        c5 = sp.cos(th5)
        Q = a_d1 + (C5**2 - 1) * z5 - (C5 + C6) * z6
        dv1_43 = d6 / r2e * (g * sp.sin(th1) - d6 * c5 / (M * r2e) * (F_f1 + F_pext1 - F_pneu1)) - v1 * v2 / r2e
        dv2_print = (F_pneu2 - F_pext2 - F_f2) / M + g * sp.cos(th1) \
            + 4 * r2e * r4e**2 * v1**2 / (4 * d3**2 * d6**2 - (r4e**2 - d3**2 - d6**2) ** 2)
        first = (M * v2 * d6**2 * c5 + M * r2e * d6**2 * dth5) / (d6**4 * c5**2) \
            * (-g * d6 * sp.sin(th1) + 2 * v1 * v2 + r2e * Q)
        second = M * r2e / (d6**2 * c5) * (
            -g * d6 * dth1 * sp.cos(th1)
            + 2 * dv1_43 * v2
            + 2 * v1 * dv2_print
            + v2 * Q
            + r2e * (j_d1 + (C5**2 - 1) * (z6 - C5 * z5) - (C5 + C6) * (dv1_43 - a_d1 + C5 * z5)))
        return {"dF*_pneu1": first + second}

    # --- section 7: simulation settings ----------------------------------------------------------
    def tracking_reference(self):
        """Section 7.1: x_cd(t) = 0.3 + 0.004 t, y_cd(t) = -0.03 + 0.025 sin(500 x_cd(t)).

        The extraction writes sin(500 x_ct(t)); read as x_cd (no x_ct is defined).
        """
        xcd = sp.Rational(3, 10) + sp.Rational(4, 1000) * n.t
        return {"x_cd": xcd, "y_cd": -sp.Rational(3, 100) + sp.Rational(25, 1000) * sp.sin(500 * xcd)}

    def tracking_settings(self):
        """Section 7.1: closed-loop settings, initial conditions (numbers as printed)."""
        return {"K_clx": 2000.0, "K_cly": 2000.0, "B_cl1": 300.0, "B_cl2": 400.0,
                "x_c0": 0.281, "y_c0": -0.010, "K_pneu1_0": 1091.0, "K_pneu2_0": 540.0}

    def disturbance_settings(self):
        """Section 7.2: constant references."""
        return {"x_cd": 0.350, "y_cd": -5e-3, "K_pneud1": 6000.0, "K_pneud2": 3000.0}

    def section7_gains(self):
        """Section 7: the constant gains; the paper names the last one 'K_i8' (there is no K_i8:
        the integral gain of step 7 is K_i7)."""
        return {C3: 150.0, C4: 200.0, K_i3: 1500.0, C7: 150.0, C8: 200.0, K_i7: 1500.0}


FORMS = PrintedForms()
"""The printed forms (the instance the verifier uses unless a caller passes another)."""

__all__ = ["PrintedForms", "FORMS", "UNDEFINED_SYMBOL_READINGS", "L_p", "L_n"]
