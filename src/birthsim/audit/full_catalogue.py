"""The full-model design's checks (not in the paper): each stated claim against the audit's derivation.

:class:`FullCatalogue` binds the stated forms of a :class:`~.full_claims.DesignClaims` (the
canonical one, or a caller's mutated copy) to the derivations of :mod:`.full_derivations` and
returns one :class:`~.engine.Check` per claim (ids :data:`FULL_ORDER`), judged by the same
engine as the paper's equations: *symbolic* (exact zero test; a disagreement shown by a
counterexample at seeded points) or *numeric* (seeded points, against the product's function
where the claim has a twin there).  The Lyapunov claim closes the loop with the laws of the
claims object, as the paper's Lyapunov checks close it with the printed laws.

:func:`full_product_checks` compares the audit's derivation with the product's registry functions
of the full design (numeric, per output entry), at points of the product's schedule.
"""
from __future__ import annotations

import functools

import numpy as np
import sympy as sp

from . import derivations as D
from . import full_claims as fc
from . import full_derivations as FD
from . import full_notation as f
from . import notation as n
from . import product
from .engine import Check, Comparison, Variant
from .full_claims import CLAIMS, DesignClaims
from .full_space import full_point, product_point

FULL_ORDER = ("full.pneumatics", "full.affine", "full.virtual_force", "full.deflection", "full.lyapunov")

SOURCE = "models/backstepping_full.py"
SOURCE_MODEL = "models/control_model_full.py"

# Absolute floor (N) of the relative difference for the joint force balances, which vanish: their terms
# (J^T K_cart e, G, F_pext) are 10-1000 N at the sample points, so a rounding residual of 1e-12 N counts as
# 1e-12 and a missing term of 1e-5 N would already show (RTOL_DISAGREE).
BALANCE_FLOOR = 1.0


def _ref(fn, out, i):
    return dict(reference=product.output(fn, out, i), reference_name=f"the product's {fn}.{out}[{i}]")


class FullCatalogue:
    """The checks for the stated forms ``claims``."""

    def __init__(self, claims: DesignClaims = CLAIMS):
        self.c = claims
        self._memo: dict = {}

    def base(self, expr):
        """A stated form (design symbols) in base symbols, F* of the claims' own (a)."""
        return FD.bind(expr, self.c)

    def checks(self, ids=None) -> list[Check]:
        return [getattr(self, i.split(".", 1)[1])() for i in (ids or FULL_ORDER)]

    # --- models/control_model_full.py ------------------------------------------------------------
    def pneumatics(self):
        comps = []
        for i in (1, 2):
            comps.append(Comparison(f"K_pneu{i}", self.c.k_pneu(i)["K_pneu"], FD.free_response_stiffness(i),
                                    **_ref("k_pneu_full", "K", i - 1)))
            comps.append(Comparison(f"dF_pneu{i}", self.c.force_rate(i)["dF_pneu"], FD.pneumatic_rates(i)[0],
                                    **_ref("full_control_model_rhs", "Xdot", 3 + i)))     # rows F_pneu1, F_pneu2
        return Check("full.pneumatics", f"chambers with dead volumes: K_pneu and dF_pneu/dt ({SOURCE_MODEL})", comps,
                     explain={"agree": "K_pneui = -dF_pneui/dy_i of the closed chambers of (13) on the effective "
                                       "lengths L_p = l/2 + y + V0_p/S_p, L_n = l/2 - y + V0_n/S_n is (15) on those "
                                       "lengths; with the A-T transform (14) on the same lengths, the chain rule of "
                                       "(8) along (13) gives dF_pneu/dt = 2 k r T q_mA / l - K_pneu v exactly, as "
                                       "(16) (free of q_mT: strict-feedback form).",
                              "disagree": "the stated pneumatic forms do not follow from (13)-(15) with dead volumes."})

    # --- step 2: the Cartesian acceleration ---------------------------------------------------------
    def affine(self):
        m, ms = FD.mechanism(), FD.mechanism_symbols()
        Mpm = FD.point_mass_inertia().xreplace(ms)
        comps = [Comparison(f"premise M(q)[{a + 1}{b + 1}] = M J^T J", Mpm[a, b], m["M"][a, b])
                 for a, b in ((0, 0), (0, 1), (1, 1))]
        bb = FD.base_bindings()
        G_F, a0 = FD.cartesian_gain()
        G_F, a0 = FD._bind_matrix(G_F, bb), FD._bind_matrix(a0, bb)
        claim = FD._bind_matrix(self.c.cartesian_gain()["G_F"], bb)
        comps += [Comparison(f"d pddot/dF_pneu[{a + 1}{b + 1}]", claim[a, b], G_F[a, b])
                  for a in (0, 1) for b in (0, 1)]
        pddot = FD._bind_matrix(FD.cartesian_acceleration(fc.F_pneu), bb)
        comps += [Comparison(f"pddot[{j + 1}] = a0 + G_F F_pneu", pddot[j], (a0 + G_F * fc.F_pneu)[j])
                  for j in (0, 1)]
        JiT = fc.J.inv().T
        variants = [Variant(f"M G_F = J^-T [{a + 1}{b + 1}] (the cross term of step 3 is J^-1 de)",
                            Comparison("M G_F", n.M * G_F[a, b], JiT[a, b])) for a in (0, 1) for b in (0, 1)]
        return Check("full.affine", f"Cartesian acceleration affine in F_pneu, d pddot/dF_pneu = J M(q)^-1 ({SOURCE}, "
                                    "step 2)", comps, resample=full_point, variants=variants,
                     explain={"agree": "pddot = d/dt(J qdot) = J qddot + dJ/dt qdot with qddot of (5) (point-mass "
                                       "M(q), C, G, friction (9), rod forces (8)) is affine in F_pneu with gain J "
                                       "M(q)^-1, exactly; the premise M(q) = M J^T J (the Lagrangian's inertia of the "
                                       "point mass at O2) is proven on the kinematics of (2), and with it M G_F = J^-T "
                                       "(variants).",
                              "disagree": "the stated gain is not d pddot/dF_pneu of the full mechanics."})

    def virtual_force(self):
        Fs = self.base(FD.virtual_force(self.c))
        claim = self.base(self.c.virtual_force()["F*"])
        at_rest = self.base(self.c.virtual_force_at_rest()["F*"])
        rest = lambda x: x.xreplace(FD.AT_REST)
        diag = {f.K_clxy: 0}
        comps = [Comparison(f"F*_{j + 1}", claim[j], Fs[j]) for j in (0, 1)]
        comps += [Comparison(f"F*_{j + 1} at rest", rest(at_rest[j]), rest(Fs[j])) for j in (0, 1)]
        comps += [Comparison(f"F*_{j + 1}, K_cart diagonal (the product's schedule)", claim[j].xreplace(diag),
                             Fs[j].xreplace(diag), **_ref("full_virtual_controls", "F_star", j)) for j in (0, 1)]
        C_pm = n.M * fc.J.T * fc.dJ * fc.qdot
        variants = [Variant(f"point mass: C_{j + 1} = (M J^T dJ/dt qdot)_{j + 1}, the last term of F* vanishes",
                            Comparison("C", fc.C[j], C_pm[j]), method="numeric") for j in (0, 1)]
        return Check("full.virtual_force", f"virtual force F* of step 2 ({SOURCE})", comps, resample=full_point,
                     variants=variants,
                     explain={"agree": "F* solving the model's Cartesian acceleration for the closed loop (a), G_F F* "
                                       "+ a0 = pddot_d - (K_cart e + B_cart de)/M, is the stated closed form F_pext + "
                                       "D + G + J^T (M pddot_d - K_cart e - B_cart de) - (M J^T Jdot qdot - C) for "
                                       "every symmetric K_cart, B_cart (with M(q) = M J^T J), and at rest under a "
                                       "constant reference F_pext + G - J^T K_cart e: the Cartesian spring carried "
                                       "through J^T, the gravity and the rod forces. For the point mass the last term "
                                       "vanishes (C = M J^T Jdot qdot, variant, numeric).",
                              "disagree": "the stated F* is not the solution of (a) along the full mechanics."})

    def deflection(self):
        rest = lambda x: x.xreplace(FD.AT_REST)
        bal = self.base(FD.static_balance(FD.virtual_force(self.c))).applyfunc(rest)
        claim = self.base(self.c.deflection()["balance"]).applyfunc(rest)
        e_stated = self.base(self.c.deflection()["e"])
        at_law = {f.x_d: n.x_c - e_stated[0], f.y_d: n.y_c - e_stated[1]}       # p_d = fkm(q) - K_cart^-1 F_c
        C = FD.mechanism()["C"]
        comps = [Comparison(f"premise C_{j + 1}(q, 0) = 0", sp.Integer(0), C[j].xreplace({n.v1: 0, n.v2: 0}),
                            scale=BALANCE_FLOOR) for j in (0, 1)]
        comps += [Comparison(f"joint force balance {j + 1} at rest, F_pneu = F*", claim[j], bal[j]) for j in (0, 1)]
        comps += [Comparison(f"balance {j + 1} at e = K_cart^-1 F_c", sp.Integer(0), bal[j].xreplace(at_law),
                             scale=BALANCE_FLOOR) for j in (0, 1)]
        return Check("full.deflection", f"static deflection law e = K_cart^-1 F_c ({SOURCE}, step 2)", comps,
                     resample=full_point,
                     explain={"agree": "at rest (qdot = 0, so C = 0 and dJ/dt = 0; the controller's Coulomb direction "
                                       "tanh(0) = 0; constant reference) under an external force F_c (f_e = J^T F_c of "
                                       "(66)) with F_pneu = F* (derived from (a)), the plant's joint force balance (5) "
                                       "is J^T (F_c - K_cart e) exactly: with J invertible it vanishes iff K_cart e = "
                                       "F_c, so the deflection is K_cart^-1 F_c at any pose, for the full nonlinear "
                                       "kinematics (no linearisation at the reference; the balance vanishes at e = "
                                       "K_cart^-1 F_c, checked).",
                              "disagree": "at rest with F_pneu = F* the plant's balance is not the stated one: the "
                                          "deflection is not K_cart^-1 F_c."})

    # --- steps 3, 4 and the Lyapunov claim (b) -------------------------------------------------------
    def _rates(self):
        if "rates" not in self._memo:
            self._memo["rates"] = FD.closed_loop_rates(self.c)
        return self._memo["rates"]

    def lyapunov(self):
        rates = self._rates()
        mech = FD.mechanics_bindings()
        coupled = FD._bind_matrix(self.c.closed_loop_with_force_error()["M (pddot - pddot_d)"], mech)
        comps = [Comparison(f"d e_{x}/dt = de_{x}", s_de, rates[s_e])
                 for x, s_e, s_de in (("x", f.e_x, f.de_x), ("y", f.e_y, f.de_y))]
        comps += [Comparison(f"M d(de_{x})/dt = (-K_cart e - B_cart de + M G_F z_F)_{x}", coupled[j], n.M * rates[s])
                  for j, (x, s) in enumerate((("x", f.de_x), ("y", f.de_y)))]
        V = FD._bind_matrix(sp.Matrix([self.c.lyapunov()["V"]]), mech)[0]
        claim = FD._bind_matrix(sp.Matrix([self.c.lyapunov_rate()["dV"]]), mech)[0]
        # d/dt is linear: dV/dt = (the part of e, de, z_F, xi) + (the part of z_K), each proven on its own
        # (the claim splits the same way: its terms with z_K and without)
        no_K = {f.zK1: 0, f.zK2: 0}
        for label, group, printed in (
                ("dV/dt (b), terms of e, de, z_F, xi", (f.e_x, f.e_y, f.de_x, f.de_y, f.zF1, f.zF2, n.z7i, n.z3i),
                 claim.xreplace(no_K)),
                ("dV/dt (b), terms of z_K", (f.zK1, f.zK2), claim - claim.xreplace(no_K))):
            comps.append(Comparison(label, printed, D.lyapunov_rate(V, {s: rates[s] for s in group})))
        return Check("full.lyapunov", f"Lyapunov rate (b) along the nominal closed loop ({SOURCE}, steps 2-4)", comps,
                     resample=full_point,
                     explain={"agree": "along the full control model closed by F* of (a) (so that, with F_pneu = F* + "
                                       "z_F, M (pddot - pddot_d) = -K_cart e - B_cart de + M G_F z_F), the force loop "
                                       "dz_F/dt = -C_F z_F - K_iF xi - (M G_F)^T de (q_mA solved from the chambers, "
                                       "dF*/dt its exact rate), dxi/dt = z_F and the stiffness loop dz_K/dt = -C_K z_K "
                                       "(q_mT), V = 1/2 M de^T de + 1/2 e^T K_cart e + 1/2 z_F^T z_F + 1/2 xi^T K_iF "
                                       "xi + 1/2 z_K^T z_K has dV/dt = -de^T B_cart de - z_F^T C_F z_F - z_K^T C_K z_K "
                                       "exactly, for symbolic symmetric K_cart and B_cart: the cross term of step 3 "
                                       "cancels M de^T G_F z_F. Negative semi-definite (e and xi do not appear): "
                                       "for a constant reference convergence needs LaSalle, as the docstring says; a "
                                       "moving reference makes the loop time-varying, which LaSalle does not cover. "
                                       "Proven for the nominal control model only, with sgn held and the controls "
                                       "continuous: along the implemented loop (the plant, sgn re-evaluated, the 1 ms "
                                       "zero-order hold) V increases over 34-44 % of the control periods of the "
                                       "paper's runs (python -m birthsim.audit.lyapunov_run).",
                              "disagree": "dV/dt along the stated closed loop is not (b)."})


# ============================================================================ product cross-checks
def _tuning_straddle(values, rng):
    """Cartesian requests on both sides of the full tuning's bounds (for its margins' check).

    K_clx, K_cly in -1000..6000 N/m, B_cl in -200..800 N s/m (some not positive definite), and with
    C3, C7 in 50-300 1/s the bandwidth bound sqrt(max K / M) <= min(C3, C7)/ctl_full_bw_ratio is crossed
    (sqrt(6000/2) = 55 1/s against 25-150 1/s)."""
    size = len(values[n.y1])
    out = dict(values)
    for sym, real, (lo, hi) in ((n.K_clx, _Kx, (-1000.0, 6000.0)), (n.K_cly, _Ky, (-1000.0, 6000.0)),
                                (n.B_cl1, _B1, (-200.0, 800.0)), (n.B_cl2, _B2, (-200.0, 800.0))):
        out[sym] = out[real] = rng.uniform(lo, hi, size)
    return out


# real twins of the (positive) schedule symbols, for requests outside the feasible set
_Kx, _Ky, _B1, _B2 = sp.symbols("K_clx_req K_cly_req B_cl1_req B_cl2_req", real=True)


def _tuning_feasible():
    """K_cart and B_cart = J^-T diag(B_cl) J^-1 positive definite, and the bandwidth bound, at q."""
    B = fc.J.inv().T * sp.diag(_B1, _B2) * fc.J.inv()
    omega = sp.sqrt(sp.Max(_Kx, _Ky) / n.M)
    return sp.And(_Kx > 0, _Ky > 0, B.det() > 0, B.trace() > 0, omega < sp.Min(n.C3, n.C7) / f.bw_ratio)


def _all_positive(fn, out):
    def ref(values):
        return np.all(product.call(fn, values)[out] > 0, axis=1).astype(float)
    ref.__name__ = f"{fn}.{out} > 0"
    return ref


@functools.lru_cache(maxsize=1)
def full_product_checks() -> tuple[Check, ...]:
    """The audit's derivation of the full design against the product's CasADi functions (numeric)."""
    b = FD.bindings(CLAIMS)
    bind = lambda x: D.bind(x, b)
    Fs = [bind(x) for x in FD.virtual_force(CLAIMS)]
    err = CLAIMS.errors()
    qdd = FD._bind_matrix(FD.joint_accelerations(fc.F_pneu), FD.base_bindings())
    rates = [FD.pneumatic_rates(i) for i in (1, 2)]
    Kj, _ = D.joint_stiffness_matrix()
    dV = bind(CLAIMS.lyapunov_rate()["dV"])
    dFs = FD.virtual_force_rate(CLAIMS)
    u = FD.laws(CLAIMS)                  # with the named dF*/dt, which product_point sets to the derived dFs
    spec = [
        ("k_pneu_full", "K", [CLAIMS.k_pneu(i)["K_pneu"] for i in (1, 2)]),
        ("full_control_model_rhs", "Xdot", [n.v1, n.v2, qdd[0], qdd[1], rates[0][0], rates[1][0], rates[0][1],
                                            rates[1][1]]),
        ("full_virtual_controls", "F_star", Fs),
        ("full_virtual_controls", "dF_star", list(dFs)),
        ("full_virtual_controls", "e", [bind(x) for x in err["e"]]),
        ("full_virtual_controls", "de", [bind(x) for x in err["de"]]),
        ("full_laws", "u", [u[s] for s in (n.q_mA2, n.q_mT2, n.q_mA1, n.q_mT1)]),       # layout cm_input
        ("full_laws", "z_F", [bind(f.zF1), bind(f.zF2)]),
        ("full_laws", "z_K", [bind(f.zK1), bind(f.zK2)]),
        ("full_laws", "V", [bind(CLAIMS.lyapunov()["V"])]),
        ("full_laws", "V_dot", [dV]),
        ("full_laws", "V_dot_claimed", [dV]),
        ("cartesian_tuning", "K_cl1", [Kj[0, 0]]),
        ("cartesian_tuning", "K_cl2", [Kj[1, 1]]),
    ]
    out = []
    for fn, name, exprs in spec:
        comps = [Comparison(f"{name}[{j}]", e, e, reference=product.output(fn, name, j), reference_name=f"{fn}.{name}")
                 for j, e in enumerate(exprs)]
        out.append(Check(f"{fn}.{name}", f"product {fn} -> {name}", comps, method="numeric", resample=product_point,
                         explain={"agree": "the product's function equals the audit's derivation.",
                                  "disagree": "the product's function differs from the audit's derivation."}))
    feasible = _tuning_feasible()
    out.append(Check("cartesian_tuning.margins", "product cartesian_tuning -> margins > 0", [
        Comparison("margins > 0", feasible, feasible, kind="predicate", reference=_all_positive("cartesian_tuning",
                                                                                                  "margins"),
                   reference_name="cartesian_tuning.margins > 0")], method="numeric", resample=_tuning_straddle,
        explain={"agree": "the product's margins are all positive exactly where K_cart and B_cart = J^-T diag(B_cl) "
                          "J^-1 are positive definite and sqrt(lambda_max(K_cart)/M) < min(C3, C7)/ctl_full_bw_ratio "
                          "(requests on both sides of the bounds).",
                 "disagree": "the product's margins differ from the stated feasibility conditions."}))
    return tuple(out)
