"""The full-model design's stated forms, typed once, as stated (not in the paper).

Source: the module docstrings of ``models/backstepping_full.py`` (the design: steps 1-4, the
Lyapunov function V and its rate (b), the deflection law) and ``models/control_model_full.py``
(the control model: chambers with dead volumes, A-T transform and pneumatic stiffness on the
effective lengths, the force rate "exactly as in eq. (16)").  The product's models never
import this module; the audit compares these forms with its own SymPy derivations
(:mod:`.full_derivations`) and the product's functions with both.

As :mod:`.paper_forms` does for the paper: each method returns a dict ``label -> SymPy
expression or Matrix`` in the symbols of :mod:`.notation` and :mod:`.full_notation`
(design symbols such as e, de, z_F, G_F, M(q) stay symbols; a check binds them), and a test
can subclass :class:`DesignClaims` and mutate one form.

Notation: q = (y1, y2), qdot = (v1, v2), F = (F_pneu1, F_pneu2), K_pneu = (K_pneu1, K_pneu2)
in joint order; pos = (x_c, y_c) = fkm(q); J = d pos/dq (65); dJ = dJ/dt along qdot;
p_d, pdot_d, pddot_d the Cartesian reference and its rates; C, G, D, F_pext the Coriolis,
gravity, friction and rod-atmosphere vectors of (5), (8), (9); M the point mass.
K_cart is typed as a general symmetric matrix (the docstring: "the law takes the matrix"),
B_cart likewise (the claim (b) holds "for any positive definite B_cart").
"""
from __future__ import annotations

import sympy as sp

from . import full_notation as f
from . import notation as n

# the 2-vectors of the design (joint order (1, 2), Cartesian (x, y)); xi_F = (int z_F1 dt, int z_F2 dt)
(q, qdot, F_pneu, K_pneu, K_pneud, pos, C, G, D, F_pext, F_c, p_d, pdot_d, pddot_d, e, de, z_F, z_K,
 xi_F) = (f.vector(*pair) for pair in (
    (n.y1, n.y2), (n.v1, n.v2), (n.F_pneu1, n.F_pneu2), (n.K_pneu1, n.K_pneu2), (n.K_pneud1, n.K_pneud2),
    (n.x_c, n.y_c), (f.Cq1, f.Cq2), (f.Gq1, f.Gq2), (n.F_f1, n.F_f2), (n.F_pext1, n.F_pext2), (f.F_cx, f.F_cy),
    (f.x_d, f.y_d), (f.vx_d, f.vy_d), (f.ax_d, f.ay_d), (f.e_x, f.e_y), (f.de_x, f.de_y), (f.zF1, f.zF2),
    (f.zK1, f.zK2), (n.z7i, n.z3i)))
# the 2x2 matrices, row by row (M(q), K_cart and B_cart symmetric)
J, dJ, Mq, G_F, K_cart, B_cart = (f.matrix(*entries) for entries in (
    (n.J11, n.J12, n.J21, n.J22), (f.dJ11, f.dJ12, f.dJ21, f.dJ22), (f.Mq11, f.Mq12, f.Mq12, f.Mq22),
    (f.GF11, f.GF12, f.GF21, f.GF22), (n.K_clx, f.K_clxy, f.K_clxy, n.K_cly), (f.B_xx, f.B_xy, f.B_xy, f.B_yy)))
C_F = sp.diag(n.C7, n.C3)                        # the paper's gains of the same loops (section 7)
C_K = sp.diag(n.C8, n.C4)
K_iF = f.K_iF * sp.eye(2)

DEAD_VOLUMES = {1: (f.V0_p1, f.V0_n1), 2: (f.V0_p2, f.V0_n2)}


def _quad(a, W, b) -> sp.Expr:
    """a^T W b as a scalar."""
    return (a.T * W * b)[0, 0]


class DesignClaims:
    """The design's stated forms, one method per claim (see the module docstring)."""

    # --- models/backstepping_full.py, step 1 ---------------------------------------------------
    def errors(self):
        """Step 1: e = fkm(q) - p_d, de = J(q) qdot - pdot_d."""
        return {"e": pos - p_d, "de": J * qdot - pdot_d}

    # --- step 2 -----------------------------------------------------------------------------------
    def closed_loop(self):
        """(a) M (pddot - pddot_d) = -K_cart e - B_cart de, solved for the wanted Cartesian acceleration."""
        return {"pddot": pddot_d - (K_cart * e + B_cart * de) / n.M}

    def closed_loop_with_force_error(self):
        """(a) with F_pneu = F* + z_F: M (pddot - pddot_d) = -K_cart e - B_cart de + M G_F z_F.

        G_F z_F is the coupling into the mechanics that the cross term of step 3 cancels in dV/dt.
        """
        return {"M (pddot - pddot_d)": -K_cart * e - B_cart * de + n.M * G_F * z_F}

    def cartesian_gain(self):
        """'pddot = d/dt (J qdot) along the full mechanics, affine in F_pneu': d pddot/dF_pneu = J M(q)^-1."""
        return {"G_F": J * Mq.inv()}

    def virtual_force(self):
        """'Equivalently F* = F_pext + D + G + J^T (M pddot_d - K_cart e - B_cart de) - (M J^T Jdot qdot - C)'."""
        return {"F*": F_pext + D + G + J.T * (n.M * pddot_d - K_cart * e - B_cart * de)
                - (n.M * J.T * dJ * qdot - C)}

    def virtual_force_at_rest(self):
        """F* at rest under a constant reference: the Cartesian spring through J^T, gravity and the rod forces."""
        return {"F*": F_pext + G - J.T * K_cart * e}

    def deflection(self):
        """'At rest under F_c ... (a) gives K_cart e = F_c': the joint force balance and the deflection."""
        return {"balance": J.T * (F_c - K_cart * e), "e": K_cart.inv() * F_c}

    # --- steps 3, 4 -----------------------------------------------------------------------------
    def force_loop(self):
        """Step 3: dz_F/dt = -C_F z_F - K_iF xi - (M G_F)^T de, dxi/dt = z_F."""
        return {"dz_F": -C_F * z_F - K_iF * xi_F - (n.M * G_F).T * de, "dxi": z_F}

    def stiffness_loop(self):
        """Step 4: dz_K/dt = -C_K z_K with z_K = K_pneu - K_pneud."""
        return {"dz_K": -C_K * z_K, "z_K": K_pneu - K_pneud}

    # --- Lyapunov function and (b) -------------------------------------------------------------
    def lyapunov(self):
        """V = 1/2 M de^T de + 1/2 e^T K_cart e + 1/2 z_F^T z_F + 1/2 xi^T K_iF xi + 1/2 z_K^T z_K."""
        return {"V": (n.M * _quad(de, sp.eye(2), de) + _quad(e, K_cart, e) + _quad(z_F, sp.eye(2), z_F)
                      + _quad(xi_F, K_iF, xi_F) + _quad(z_K, sp.eye(2), z_K)) / 2}

    def lyapunov_rate(self):
        """(b) dV/dt = -de^T B_cart de - z_F^T C_F z_F - z_K^T C_K z_K."""
        return {"dV": -_quad(de, B_cart, de) - _quad(z_F, C_F, z_F) - _quad(z_K, C_K, z_K)}

    # --- models/control_model_full.py: chambers with dead volumes ----------------------------------
    def chamber_lengths(self, i):
        """L_p = l/2 + y + V0_p/S_p, L_n = l/2 - y + V0_n/S_n: eq. (13)'s lengths with the dead volumes."""
        c = n.CYL[i]
        V0_p, V0_n = DEAD_VOLUMES[i]
        return {"L_p": c["l"] / 2 + c["y"] + V0_p / c["S_p"], "L_n": c["l"] / 2 - c["y"] + V0_n / c["S_n"]}

    def chambers(self, i):
        """The polytropic law (13) of constant temperature T on the effective lengths."""
        c = n.CYL[i]
        L = self.chamber_lengths(i)
        return {"dP_p": n.k / (c["S_p"] * L["L_p"]) * (n.r * n.T * c["q_p"] - c["P_p"] * c["S_p"] * c["v"]),
                "dP_n": n.k / (c["S_n"] * L["L_n"]) * (n.r * n.T * c["q_n"] + c["P_n"] * c["S_n"] * c["v"])}

    def at_transform(self, i):
        """The A-T transform (14) on the effective lengths."""
        c = n.CYL[i]
        L = self.chamber_lengths(i)
        return {"q_mA": c["l"] / 2 * (c["q_p"] / L["L_p"] - c["q_n"] / L["L_n"]),
                "q_mT": c["l"] / 2 * (c["q_p"] / L["L_p"] + c["q_n"] / L["L_n"])}

    def k_pneu(self, i):
        """K_pneu = k (P_p S_p / L_p + P_n S_n / L_n): eq. (15) on the effective lengths."""
        c = n.CYL[i]
        L = self.chamber_lengths(i)
        return {"K_pneu": n.k * (c["P_p"] * c["S_p"] / L["L_p"] + c["P_n"] * c["S_n"] / L["L_n"])}

    def force_rate(self, i):
        """'exactly as in eq. (16), dF_pneu/dt = 2 k r T q_mA / l - K_pneu v'."""
        c = n.CYL[i]
        return {"dF_pneu": 2 * n.k * n.r * n.T * c["q_A"] / c["l"] - c["K"] * c["v"]}


CLAIMS = DesignClaims()
"""The canonical claims (the derivations read these, never a caller's mutated copy)."""
