"""Static equilibrium of each controller under a constant end-effector force (Table 4).

Once a disturbance plateau has settled, velocities are zero, the force loops' integrators
have driven F_pneu_i to the force each controller asks for, and the plant's friction
(tanh(v / v_sgn), eq. 9) is zero.  Eq. (5) then reduces to the joint force balance

    f_pneu(q) + J(q)^T F - G(q) = 0,        F = (F_ex, F_ey)           (5), (9), (66)

with the controller's static force law f_pneu_i(q) = F_pneu_i - F_pext_i:

- **impedance** (models/controllers.py): f_pneu = G(q) - K_cl(q) (q - q_d), where
  K_cl(q) is eq. (67) at the measured position; gravity and friction are compensated,
  so the springs alone carry J(q)^T F.
- **backstepping** (section 5): at rest F*_pneu2 = F_pext2 - M (1 + C1 C2) z1 and
  F*_pneu1 = F_pext1 + G1_m(q) - m1(q) (1 + C5 C6) z5: the control model's inertia
  m1(q) = 1/M11 of eq. (18) is taken at the measured position while C5, C6 come from
  m1(q_d) (eq. 63 at the reference), so the joint-1 spring is K_cl1 m1(q) / m1(q_d)
  (eq. 60 evaluated at q with the reference's gains); the control model's gravity G_m
  of eq. (18) has G2 = 0, so the weight M g cos(theta1) on cylinder 2 is carried by
  the joint-2 spring (a rest offset).

- **backstepping_full** (models/backstepping_full.py): at rest F* = F_pext + G(q) -
  J(q)^T K_cart (fkm(q) - p_d), a Cartesian spring at the end effector with gravity
  compensated: the equilibrium is J^T (F - K_cart (p - p_d)) = 0, so the deflection
  is K_cart^-1 F exactly (the deflection law), at any pose.

Two variants that no simulated controller implements, kept to explain Table 4
(docs/findings.md):

- **impedance_at_reference**: the impedance controller with eq. (67) evaluated at the
  reference position (a joint spring of fixed stiffness), the design used before the
  paper's K_cl(y1, y2) was followed; it explains the earlier diagonal plateaus' sign.
- **impedance_model_gravity**: the impedance controller compensating the control model's
  gravity (18) (G2 = 0) instead of G(q) of eq. (9); Fig. 7 is not in the text, and this
  is one reading under which the paper's impedance x rows equal its backstepping rows.

Every term is evaluated with the compiled library's functions (jacobian, gravity,
gain_tuning, closed_loop_from_gains, control_model_rhs, fkm, ikm); no CasADi.  The
displacement is measured as :func:`birthsim.metrics.stiffness` measures it: from the
reference position (x_cd, y_cd), not from the rest position, and the error is eq. (B.1),
E = (F / d - K_set) / K_set per loaded axis.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from birthsim_models import layout as L
from birthsim_models import params as _params

from . import feasibility
from .loader import Library

# controller -> (joint springs, gravity in the force reference):
#   springs "eq67_q": eq. (67) at the measured q; "eq67_qd": eq. (67) at the reference q_d;
#           "eq60_q": eq. (60) at q with the gains (63) of q_d (the backstepping's F*_pneu);
#           "cartesian": J(q)^T K_cart (fkm(q) - p_d), a Cartesian spring (backstepping_full);
#   gravity "G": G(q) of eq. (9) compensated; "G18": the control model's G of eq. (18).
MODELS = {"backstepping": ("eq60_q", "G18"), "impedance": ("eq67_q", "G"), "backstepping_full": ("cartesian", "G"),
          "impedance_at_reference": ("eq67_qd", "G"), "impedance_model_gravity": ("eq67_q", "G18")}
CONTROLLERS = tuple(MODELS)
# Equilibrium residual accepted from the root finder (N): 1e-9 N on springs of 1e3 N/m
# is 1e-12 m, far below the 1e-6 m (0.003 % of a 33 mm plateau) that matters here.
RESIDUAL_TOL_N = 1e-9


@dataclass
class Equilibrium:
    """One static equilibrium (SI units; joint order (y1, y2), Cartesian (x, y))."""
    controller: str
    F: np.ndarray                # (F_ex, F_ey) N
    K_set: np.ndarray            # (K_clx, K_cly) N/m
    q_d: np.ndarray              # reference joint position
    q: np.ndarray                # loaded equilibrium
    q_rest: np.ndarray           # equilibrium without force
    pos_ref: np.ndarray          # reference end-effector position
    pos: np.ndarray              # loaded end-effector position (fkm of the plant)
    pos_rest: np.ndarray
    K_joint: np.ndarray          # the controller's joint springs at the loaded q (N/m)
    G_uncomp: np.ndarray         # gravity the controller leaves to its springs at q (N)

    @property
    def d(self) -> np.ndarray:
        """Displacement from the reference (m): what eq. (B.1) divides by in the simulation."""
        return self.pos - self.pos_ref

    @property
    def d_from_rest(self) -> np.ndarray:
        return self.pos - self.pos_rest

    def K_meas(self, axis: int) -> float | None:
        """Eq. (B.1): F / d on a loaded axis (0 = x, 1 = y); None if the axis is not loaded."""
        return None if self.F[axis] == 0 else float(self.F[axis] / self.d[axis])

    def err_pct(self, axis: int) -> float | None:
        """Eq. (B.1): (K_meas - K_set) / K_set in percent; None if the axis is not loaded."""
        K = self.K_meas(axis)
        return None if K is None else 100.0 * (K - self.K_set[axis]) / self.K_set[axis]


class StaticLaw:
    """The static force law of one controller: joint springs about q_d plus the gravity it compensates."""

    def __init__(self, lib: Library, controller: str, q_d, K_cart, B_cl, p_ctl, p_plant, K_xy: float = 0.0):
        if controller not in CONTROLLERS:
            raise ValueError(f"controller {controller!r}; expected one of {CONTROLLERS}")
        self.lib, self.controller, self.q_d = lib, controller, q_d
        self.spring_kind, self.gravity_kind = MODELS[controller]
        self.K_cart, self.B_cl, self.p_ctl, self.p_plant = K_cart, B_cl, p_ctl, p_plant
        if K_xy != 0.0 and MODELS[controller][0] != "cartesian":
            raise ValueError(f"statics of {controller}: eq. (67) takes a diagonal K_cart, K_clxy = {K_xy:g} N/m")
        # eq. (63) at the reference (refused if eq. (64) is violated); only C1 C2 and
        # C5 C6 enter the statics, and they do not depend on B_cl where (64) holds
        if self.spring_kind == "cartesian":
            sched = L.SCHED.pack({"K_clx": K_cart[0], "K_cly": K_cart[1], "B_cl1": B_cl[0], "B_cl2": B_cl[1],
                                  "K_clxy": K_xy})
            feasibility.check(lib, q_d, sched, p_ctl, what=f"statics of {controller}", controller=controller)
            self.pos_d = np.asarray(lib.fkm(q=q_d, p=p_ctl), float)
            self.K_matrix = np.array([[K_cart[0], K_xy], [K_xy, K_cart[1]]], float)
            return
        self.g_ref = feasibility.gains(lib, q_d, K_cart, B_cl, p=p_ctl, what=f"statics of {controller}")
        self.C_ref = np.array([self.g_ref.C1, self.g_ref.C2, self.g_ref.C5, self.g_ref.C6], float)

    def springs(self, q) -> np.ndarray:
        """(K_1(q), K_2(q)): the joint stiffness the controller applies at position q (N/m)."""
        if self.spring_kind == "cartesian":                     # diag(J^T K_cart J) at the measured q
            J = np.asarray(self.lib.jacobian(q=q, p=self.p_ctl), float)
            return np.diag(J.T @ self.K_matrix @ J).copy()
        if self.spring_kind == "eq67_q":                        # eq. (67) at the measured q
            g = self.lib.gain_tuning(q=q, K_cart=self.K_cart, B_cl=self.B_cl, p=self.p_ctl)
            return np.array([g.K_cl1, g.K_cl2], float)
        if self.spring_kind == "eq67_qd":                       # eq. (67) at q_d
            return np.array([self.g_ref.K_cl1, self.g_ref.K_cl2], float)
        # backstepping: eq. (60) at q with the gains of q_d (m1(q) (1 + C5 C6), M (1 + C1 C2))
        return np.asarray(self.lib.closed_loop_from_gains(q=q, C=self.C_ref, p=self.p_ctl).K_cl, float)

    def model_gravity(self, q) -> np.ndarray:
        """The gravity the controller puts into its force reference at q (N)."""
        if self.gravity_kind == "G":
            return np.asarray(self.lib.gravity(q=q, p=self.p_ctl), float)          # G(q) of eq. (9)
        # the control model's gravity (18): dv/dt of the control model at rest with
        # F_pneu = F_pext is -G_m / M_ii; its slope in F_pneu is 1 / M_ii
        # F_pext_i = P_atm (S_pi - S_ni) of eq. (8): the chambers at P_atm give F_pneu = F_pext
        P_atm = self.p_ctl[_params.INDEX["P_atm"]]
        Fext = np.asarray(self.lib.f_pneu(P=np.full(4, P_atm), p=self.p_ctl).F_pext, float)
        X_of = lambda dF: L.CM_STATE.pack({"y1": q[0], "y2": q[1], "v1": 0.0, "v2": 0.0,       # noqa: E731
                                           "F_pneu1": Fext[0] + dF, "F_pneu2": Fext[1] + dF,
                                           "K_pneu1": 0.0, "K_pneu2": 0.0})
        rhs = lambda X: self.lib.control_model_rhs(X=X, u=np.zeros(L.CM_INPUT.size), sgn=np.zeros(2),  # noqa: E731
                                                   p=self.p_ctl)
        a, b = rhs(X_of(0.0)), rhs(X_of(1.0))                  # +1 N on both F_pneu
        acc = lambda r: L.CM_STATE.take(r, ("v1", "v2"))      # noqa: E731  the rows of dv1/dt, dv2/dt
        inv_m = acc(b) - acc(a)                                # 1/M11, 1/M22 of (18)
        return -acc(a) / inv_m

    def f_pneu(self, q) -> np.ndarray:
        """F_pneu_i - F_pext_i that the controller asks for at rest at q (N)."""
        q = np.asarray(q, float)
        if self.spring_kind == "cartesian":
            J = np.asarray(self.lib.jacobian(q=q, p=self.p_ctl), float)
            e = np.asarray(self.lib.fkm(q=q, p=self.p_ctl), float) - self.pos_d
            return self.model_gravity(q) - J.T @ (self.K_matrix @ e)
        return self.model_gravity(q) - self.springs(q) * (q - self.q_d)

    def residual(self, q, F) -> np.ndarray:
        """f_pneu(q) + J(q)^T F - G(q) (N): zero at a static equilibrium of eq. (5)."""
        J = np.asarray(self.lib.jacobian(q=q, p=self.p_plant), float)
        G = np.asarray(self.lib.gravity(q=q, p=self.p_plant), float)
        return self.f_pneu(q) + J.T @ F - G

    def solve(self, F, q0) -> np.ndarray:
        """The q where :meth:`residual` vanishes under F, from the first guess q0 (scipy's hybrid Powell)."""
        sol = optimize.root(lambda q: self.residual(q, F), q0, method="hybr", tol=1e-14)
        r = self.residual(sol.x, F)
        if np.max(np.abs(r)) > RESIDUAL_TOL_N:
            raise RuntimeError(f"statics of {self.controller}: no equilibrium found for F = {F} N "
                               f"({sol.message}; residual {r} N above {RESIDUAL_TOL_N} N)")
        return sol.x


def equilibrium(lib: Library, controller: str, pos_ref, F, K_cart, B_cl=(250.0, 500.0),
                p_ctl=None, p_plant=None, K_xy: float = 0.0) -> Equilibrium:
    """The static equilibrium of ``controller`` at reference ``pos_ref`` = (x_cd, y_cd) (m)
    under the Cartesian force ``F`` = (F_ex, F_ey) (N) with the schedule ``K_cart`` =
    (K_clx, K_cly) (N/m).

    ``B_cl`` = (B_cl1, B_cl2) only has to satisfy eq. (64) (the gains are refused
    otherwise); the equilibrium does not depend on it.  ``p_ctl`` is the controller's
    parameter vector (springs, compensated gravity, reference joints q_d = ikm(pos_ref)),
    ``p_plant`` the plant's (Jacobian, gravity, measured position); both default to the
    library's defaults.
    """
    p_ctl = _params.defaults() if p_ctl is None else np.asarray(p_ctl, float)
    p_plant = p_ctl if p_plant is None else np.asarray(p_plant, float)
    pos_ref = np.asarray(pos_ref, float).reshape(2)
    F = np.asarray(F, float).reshape(2)
    K_cart = np.asarray(K_cart, float).reshape(2)
    B_cl = np.asarray(B_cl, float).reshape(2)
    q_d = np.asarray(lib.ikm(pos=pos_ref, p=p_ctl), float)
    m = StaticLaw(lib, controller, q_d, K_cart, B_cl, p_ctl, p_plant, K_xy)
    q_rest = m.solve(np.zeros(2), q_d)
    # first guess: the joint springs at the reference under J(q_d)^T F (eq. 68)
    J_d = np.asarray(lib.jacobian(q=q_d, p=p_plant), float)
    q = m.solve(F, q_rest + (J_d.T @ F) / m.springs(q_d))
    fk = lambda qq: np.asarray(lib.fkm(q=qq, p=p_plant), float)
    G_uncomp = np.asarray(lib.gravity(q=q, p=p_plant), float) - m.model_gravity(q)
    return Equilibrium(controller, F, K_cart, q_d, q, q_rest, pos_ref, fk(q), fk(q_rest),
                       m.springs(q), G_uncomp)


def scenario_plateaus(lib: Library, sc, controller: str) -> list[dict]:
    """The static prediction of every disturbance plateau of scenario ``sc``, in the order
    and with the keys of :func:`birthsim.metrics.stiffness` (direction, K_set_x, K_set_y,
    F_x, F_y, dx_mm, dy_mm, K_meas_x, K_meas_y, err_x_pct, err_y_pct).

    The reference must be constant (``reference.type = "constant"``), as in section 7.2.
    """
    from . import signals

    ref = sc.reference
    if ref.type != "constant":
        raise ValueError(f"{sc.source}: statics need a constant reference, not {ref.type!r}")
    t = np.arange(sc.n_periods) * sc.dt_control
    _, plateaus = signals.force(sc, t)
    out = []
    for pl in plateaus:
        eq = equilibrium(lib, controller, (ref.x, ref.y), (pl.F_x, pl.F_y), (pl.K_set_x, pl.K_set_y),
                         (pl.B_cl1, pl.B_cl2), p_ctl=sc.p_ctl(), p_plant=sc.p_plant(), K_xy=pl.K_set_xy)
        out.append({"index": pl.index, "direction": pl.direction, "K_set_x": pl.K_set_x, "K_set_y": pl.K_set_y,
                    "F_x": pl.F_x, "F_y": pl.F_y, "dx_mm": 1e3 * eq.d[0], "dy_mm": 1e3 * eq.d[1],
                    "K_meas_x": eq.K_meas(0), "K_meas_y": eq.K_meas(1),
                    "err_x_pct": eq.err_pct(0), "err_y_pct": eq.err_pct(1), "equilibrium": eq})
    return out


def describe(lib: Library, eq: Equilibrium, p=None) -> dict:
    """The quantities that explain an equilibrium, at the reference and at the loaded pose.

    Arm r2 = y2 + k2 (mm), theta1 (deg, eq. 2); the force's radial and tangential parts
    F_r = F . J[:, 1] (J's second column is the unit radial vector) and
    F_t = F . J[:, 0] / |J[:, 0]|; the joint forces J^T F (eq. 66); the joint springs;
    eq. (67) at the loaded pose; the gravity left to the springs.
    """
    p = _params.defaults() if p is None else np.asarray(p, float)
    k2 = p[_params.INDEX["k2"]]
    out = {}
    for name, q in (("ref", eq.q_d), ("loaded", eq.q)):
        J = np.asarray(lib.jacobian(q=q, p=p), float)
        out[name] = {"r2_mm": 1e3 * (q[1] + k2), "theta1_deg": float(np.degrees(lib.passive_joints(q=q, p=p)[0])),
                     "F_r": float(eq.F @ J[:, 1]), "F_t": float(eq.F @ J[:, 0] / np.linalg.norm(J[:, 0])),
                     "JtF": J.T @ eq.F}
    g = lib.gain_tuning(q=eq.q, K_cart=eq.K_set, B_cl=np.zeros(2), p=p)    # K_cl1, K_cl2 (67) need no B_cl
    out["K_joint"] = eq.K_joint
    out["eq67_at_loaded"] = np.array([g.K_cl1, g.K_cl2], float)
    out["G_uncomp"] = eq.G_uncomp
    return out


def _print_table(lib, sc, args) -> float:
    """Print the model's (and with --simulate the simulation's) plateau errors; the largest difference."""
    from . import metrics, sim

    worst = 0.0
    for ctl in args.controller or list(sim.CONTROLLERS):
        pred = scenario_plateaus(lib, sc, ctl)
        simulated = args.simulate and ctl in sim.CONTROLLERS
        meas = metrics.stiffness(sim.simulate(lib, sc, ctl, progress=False)) if simulated else [None] * len(pred)
        print(f"\n{ctl}: eq. (B.1) errors, %" + ("  (model | simulation | difference)" if meas[0] else "  (model)"))
        for p_, m_ in zip(pred, meas, strict=True):
            for ax in "xy":
                e = p_[f"err_{ax}_pct"]
                if e is None:
                    continue
                line = (f"  plateau {p_['index']:2d} {p_['direction']:>2s} {ax}  K_set {p_[f'K_set_{ax}']:6.0f}  "
                        f"F = ({p_['F_x']:g}, {p_['F_y']:g}) N  d {p_[f'd{ax}_mm']:8.3f} mm  E {e:7.3f}")
                if m_ is not None:
                    d = m_[f"err_{ax}_pct"] - e
                    line += f" | {m_[f'err_{ax}_pct']:7.3f} | {d:+.3f}" + ("" if m_["settled"] else "  (not settled)")
                    if m_["settled"]:
                        worst = max(worst, abs(d))
                print(line)
            if args.detail and p_["direction"] == "xy":
                dd = describe(lib, p_["equilibrium"], sc.p_ctl())
                r, ld = dd["ref"], dd["loaded"]
                print(f"      r2 {r['r2_mm']:.2f} -> {ld['r2_mm']:.2f} mm, theta1 {r['theta1_deg']:.2f} -> "
                      f"{ld['theta1_deg']:.2f} deg, F_r {r['F_r']:.2f} -> {ld['F_r']:.2f} N, "
                      f"F_t {r['F_t']:.2f} -> {ld['F_t']:.2f} N")
                print(f"      J^T F {np.round(r['JtF'], 2)} -> {np.round(L['JtF'], 2)} N, joint springs "
                      f"{np.round(dd['K_joint'], 1)} N/m (eq. 67 at the loaded pose "
                      f"{np.round(dd['eq67_at_loaded'], 1)}), "
                      f"gravity left to the springs {np.round(dd['G_uncomp'], 3)} N")
    return worst


def main(argv=None) -> int:
    """``python -m birthsim.statics``: the static model's Table 4, optionally next to the simulation."""
    import argparse

    from . import load, scenario
    from .errors import DivergenceError, ScenarioError
    from .loader import StaleLibraryError

    ap = argparse.ArgumentParser(prog="python -m birthsim.statics", description=main.__doc__)
    ap.add_argument("--scenario", default="disturbance",
                    help="a scenario with a constant reference (default: %(default)s)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override, as in birthsim.run")
    ap.add_argument("--controller", action="append", choices=CONTROLLERS,
                    help="repeatable (default: every controller of the table)")
    ap.add_argument("--simulate", action="store_true",
                    help="also simulate (compiled library) and print the simulated error and the difference")
    ap.add_argument("--detail", action="store_true", help="print the mechanism quantities of each diagonal plateau")
    args = ap.parse_args(argv)
    try:
        sc = scenario.load(args.scenario, args.set)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        worst = _print_table(load(), sc, args)
    except (ValueError, RuntimeError, StaleLibraryError, DivergenceError) as exc:   # refusals, no equilibrium
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.simulate:
        print(f"\nlargest |simulation - model| over settled plateaus: {worst:.3f} point")
    return 0


if __name__ == "__main__":
    sys.exit(main())
