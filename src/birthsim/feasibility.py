"""Closed-loop stiffness/damping requests checked before use: eq. (64), or each controller's own tuning.

A refusal names every violated bound (not only the first), each with the request's value and
the bound (eq. 64) or the shortfall (a controller's own margins).

**Static loads** (:func:`check_load`, also through :func:`check` with ``forces``): a request
must also hold the largest expected end-effector force.  Per force, the loaded pose of the
controller's own static law (:mod:`birthsim.statics`) and the chamber pressures that hold it
at the pneumatic stiffness references K_pneud (:mod:`birthsim_models.load`, eqs. 5, 8, 15, 66
at rest, through the compiled ``load_pressures``) are predicted; a pressure outside [P_atm, P_s]
less a margin (``birthsim.scenario.LOAD_MARGIN`` of P_s - P_atm below the supply, ``LOAD_MARGIN_ATM``
above the atmosphere) or a loaded pose
beyond a stroke end is refused in one line naming the chamber, the pressure and the bound (the
cylinder, the position and the stroke end).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models import params as _params
from birthsim_models.layout import TUNING_MARGIN_NAMES as MARGIN_NAMES

from .errors import InfeasibleGainsError, InfeasibleLoadError


def violated(margins) -> list[int]:
    """The indices of the violated margins (negative or not finite), in layout order."""
    m = np.asarray(margins, float).reshape(-1)
    return [int(i) for i in np.flatnonzero(~(m >= 0))]


def eq64_violations(margins, K_cl1, K_cl2, B_cl) -> str:
    """Every violated condition of eq. (64), each as ``LABEL = value violates eq. (64): condition; bound b``.

    ``margins`` are the four of ``tuning.gains`` (layout ``tuning_margins``): each is the
    request's quantity minus its bound, so the bound is value - margin.
    """
    m = np.asarray(margins, float).reshape(-1)
    B_cl = np.asarray(B_cl, float).reshape(2)
    values = {"K_cl1": float(K_cl1), "K_cl2": float(K_cl2), "B_cl1": float(B_cl[0]), "B_cl2": float(B_cl[1])}
    parts = []
    for i in violated(m):
        label = L.TUNING_MARGINS.names[i]               # the margin's own quantity (layout tuning_margins)
        value = values[label]
        parts.append(f"{label} = {value:.6g} violates eq. (64): {MARGIN_NAMES[i]}; bound {value - m[i]:.6g} "
                     f"{L.TUNING_MARGINS.elements[i].unit.replace('*', ' ')}")
    return "; and ".join(parts)


def margin_violations(margins, lay) -> str:
    """Every violated margin of the layout ``lay`` (a controller's own tuning), each named with its shortfall."""
    m = np.asarray(margins, float).reshape(-1)
    return "; and ".join(f"{lay.elements[i].doc} violated by {-m[i]:.4g} {lay.elements[i].unit.replace('*', ' ')}"
                         for i in violated(m))


def outside_bounds(name: str, value) -> str:
    """``K_clx = -5 N/m is outside [0, 1e+06] N/m``: a schedule entry's value (layout ``sched``) and its bounds,
    worded as the settings' own refusal (``--set``; the bounds of ``[schedule]``, scenario.ConstantSchedule)."""
    from . import settings
    from .scenario import ConstantSchedule
    e = {x.key: x for x in settings.describe(ConstantSchedule)}[name]
    unit = settings._unit(e.unit)
    return f"{name} = {settings._num(float(value))}{unit} is outside {e.bounds}{unit}"


def gains(lib, q, K_cart, B_cl, p=None, what="request"):
    """C1, C2, C5, C6, K_cl1, K_cl2 for a feasible request; InfeasibleGainsError otherwise.

    ``q`` is the joint position at which the gains are evaluated (eq. 63 depends on it
    through r2 and theta5); the error names every violated condition of eq. (64), each
    with the requested value and the bound.
    """
    K_cart = np.asarray(K_cart, float).reshape(2)
    B_cl = np.asarray(B_cl, float).reshape(2)
    for name, v in (("K_clx", K_cart[0]), ("K_cly", K_cart[1]), ("B_cl1", B_cl[0]), ("B_cl2", B_cl[1])):
        if not np.isfinite(v) or v < 0:
            raise InfeasibleGainsError(f"{what}: {outside_bounds(name, v)}")
    kw = {} if p is None else {"p": p}
    out = lib.gain_tuning(q=np.asarray(q, float).reshape(2), K_cart=K_cart, B_cl=B_cl, **kw)
    m = np.asarray(out.margins)
    if np.any(m < 0) or not np.all(np.isfinite(m)):
        raise InfeasibleGainsError(
            f"{what}: " + eq64_violations(m, out.K_cl1, out.K_cl2, B_cl)
            + f" (K_clx = {K_cart[0]:g}, K_cly = {K_cart[1]:g} N/m, "
            f"B_cl1 = {B_cl[0]:g}, B_cl2 = {B_cl[1]:g} N s/m at y = ({q[0]:.4f}, {q[1]:.4f}) m)")
    return out


def check(lib, q, sched, p=None, what="request", controller="backstepping", forces=None, K_pneud=None,
          margin=None, valve_map=None, margin_atm=None):
    """Refuse a schedule vector (layout ``sched``) that ``controller``'s tuning cannot realise at q.

    The paper's designs: eq. (64) through :func:`gains`, and K_clxy must be 0 (eq. 67 takes
    a diagonal K_cart).  A controller with its own tuning (its table entry's ``tuning``
    and ``margins``): those margins, the violated one named.  Returns the tuning's outputs.

    With ``forces`` ((n, 2) N, e.g. :func:`directions` of a norm bound) and ``K_pneud`` (N/m), a
    feasible tuning must also hold each force at rest (:func:`check_load`, refused in one line;
    ``margin`` and ``valve_map`` as there).
    """
    out = _check_tuning(lib, q, sched, p, what, controller)
    if forces is not None and np.size(forces):
        check_load(lib, q, sched, K_pneud, forces, p, controller, margin, valve_map, what, "refuse", margin_atm)
    return out


def _check_tuning(lib, q, sched, p, what, controller):
    """:func:`check` without the loads."""
    entry = controller_table.lookup(controller)
    sched = np.asarray(sched, float).reshape(L.SCHED.size)
    if not np.all(np.isfinite(sched)):
        raise InfeasibleGainsError(f"{what}: schedule {dict(zip(L.SCHED.names, sched.tolist(), strict=True))} "
                                   f"is not finite")
    K_xy = float(sched[L.SCHED["K_clxy"]])
    if not entry.full_stiffness and K_xy != 0.0:
        raise InfeasibleGainsError(f"{what}: K_clxy = {K_xy:g} N/m, but the {controller} controller renders "
                                   f"diag(K_clx, K_cly) through eq. (67) (bound: K_clxy = 0)")
    if entry.tuning == "gain_tuning":                  # eq. (64), with the bound named by gains()
        return gains(lib, q, sched[L.SCHED["K_cart"]], sched[L.SCHED["B_cl"]], p, what)
    kw = {} if p is None else {"p": p}
    fn = getattr(lib, entry.tuning)
    if "K_clxy" in dict(fn.inputs):
        kw["K_clxy"] = K_xy
    out = fn(q=np.asarray(q, float).reshape(2), K_cart=sched[L.SCHED["K_cart"]], B_cl=sched[L.SCHED["B_cl"]], **kw)
    m = np.asarray(out.margins)
    if np.any(m < 0) or not np.all(np.isfinite(m)):
        lay = getattr(L, entry.margins.upper())
        raise InfeasibleGainsError(
            f"{what}: the {controller} controller refuses "
            + ", ".join(f"{n} = {v:g} {L.SCHED.unit(n)}" for n, v in zip(L.SCHED.names, sched, strict=True))
            + f" at y = ({q[0]:.4f}, {q[1]:.4f}) m: {margin_violations(m, lay)}")
    return out


# --------------------------------------------------------------------------- static loads

CHAMBERS = tuple(np.asarray(L.MEAS.names)[L.MEAS["P"]].tolist())     # P_p1, P_n1, P_p2, P_n2 (layout meas)


@dataclass
class LoadPrediction:
    """What holding one static force F at a request takes (SI units; pressures absolute, Pa).

    ``q`` is the loaded pose (None: no static equilibrium found), ``P`` the chamber pressures
    (P_p1, P_n1, P_p2, P_n2) that hold it at K_pneud (:mod:`birthsim_models.load`), ``bounds``
    the accepted [low, high] pressures, ``problems`` each violated bound in words (empty: feasible).
    """
    controller: str
    F: np.ndarray
    q_d: np.ndarray
    K_pneud: np.ndarray
    q: np.ndarray | None
    pos: np.ndarray | None
    P: np.ndarray | None
    bounds: tuple
    problems: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def pressure_bounds(lib, p, margin: float, valve_map=None, margin_atm: float = 0.0) -> tuple[float, float, float,
                                                                                             float]:
    """(low, high, P_atm, P_s) (Pa): [P_atm + margin_atm (P_s - P_atm), P_s - margin (P_s - P_atm)].

    P_s is the top of the controller's valve map (the supply it was made for), P_atm the parameter.
    """
    from .trajectory import _map_pressures
    p = _params.defaults() if p is None else np.asarray(p, float)
    P_atm = float(p[_params.INDEX["P_atm"]])
    _, P_s = _map_pressures(lib, valve_map)
    return P_atm + margin_atm * (P_s - P_atm), P_s - margin * (P_s - P_atm), P_atm, P_s


def directions(F_max: float, n: int | None = None) -> np.ndarray:
    """(n, 2) forces of size F_max in n directions evenly spaced on the circle (a norm bound's worst cases)."""
    from .scenario import LOAD_DIRECTIONS
    n = LOAD_DIRECTIONS if n is None else int(n)
    a = 2 * np.pi * np.arange(n) / n
    return F_max * np.round(np.stack([np.cos(a), np.sin(a)], 1), 12) + 0.0     # exact (positive) zeros on the axes


# Newton's method on the static balance of the controller's law (:func:`loaded_poses`): stop at a residual of
# LOAD_RESIDUAL_N (as birthsim.statics.RESIDUAL_TOL_N: 1e-9 N on springs of 1e3 N/m is 1e-12 m), after at
# most LOAD_NEWTON_ITER steps (from the first guess of eq. 68 it converges in 3-5; 30 is a pose that has
# none), with forward differences of LOAD_FD_STEP (1e-7 m: the springs' 1e3 N/m times it is 1e-4 N, far above
# the rounding of 1e-12 N and the curvature's 1e-7 relative error)   [own]
LOAD_RESIDUAL_N = 1e-9
LOAD_NEWTON_ITER = 30
LOAD_FD_STEP = 1e-7


def _with(X, F_pneu):
    """Control-model states X (n, layout cm_state) with F_pneu1, F_pneu2 = ``F_pneu`` (2,)."""
    X = X.copy()
    X[:, L.CM_STATE["F_pneu1"]], X[:, L.CM_STATE["F_pneu2"]] = F_pneu[0], F_pneu[1]
    return X


def _static_law(lib, controller, q_d, sched, p):
    """The residual r(Q, F) (n, 2) of the static balance of ``controller`` (as :class:`birthsim.statics.StaticLaw`,
    batched over n poses Q and forces F), or None for the full-model controller (closed form)."""
    from . import statics
    kind, grav = statics.MODELS[controller]
    K_cart, B_cl = sched[L.SCHED["K_cart"]], sched[L.SCHED["B_cl"]]
    if kind == "cartesian":
        return None
    if kind == "eq60_q":      # backstepping: eq. (60) at q with the gains (63) of q_d
        g = gains(lib, q_d, K_cart, B_cl, p, what=f"the load check of {controller}")
        C = np.array([g.C1, g.C2, g.C5, g.C6], float)
    F_ext = np.asarray(lib.f_pneu(P=np.full(4, p[_params.INDEX["P_atm"]]), p=p).F_pext, float)

    def model_gravity(Q):
        """The control model's gravity of eq. (18), batched as :meth:`birthsim.statics.StaticLaw.model_gravity`."""
        n = Q.shape[0]
        X = np.zeros((n, L.CM_STATE.size))
        X[:, L.CM_STATE["y1"]], X[:, L.CM_STATE["y2"]] = Q[:, 0], Q[:, 1]
        rhs = lambda dF: lib.control_model_rhs.batch(   # noqa: E731  dv/dt at rest, F_pneu = F_pext + dF
            X=_with(X, F_ext + dF), u=np.zeros((n, L.CM_INPUT.size)), sgn=np.zeros((n, 2)), p=p)
        a, b = (L.CM_STATE.take(np.asarray(rhs(d), float), ("v1", "v2")) for d in (0.0, 1.0))
        return -a / (b - a)                                 # -dv/dt over its slope 1/M_ii in F_pneu

    def residual(Q, F):
        n = Q.shape[0]
        if kind == "eq60_q":
            K = np.asarray(lib.closed_loop_from_gains.batch(q=Q, C=np.repeat(C[None], n, 0), p=p).K_cl, float)
        else:                 # impedance: eq. (67) at the measured q
            t = lib.gain_tuning.batch(q=Q, K_cart=np.repeat(K_cart[None], n, 0), B_cl=np.repeat(B_cl[None], n, 0),
                                      p=p)
            K = np.stack([np.asarray(t.K_cl1, float), np.asarray(t.K_cl2, float)], 1)
        G = np.asarray(lib.gravity.batch(q=Q, p=p), float)
        G_ctl = model_gravity(Q) if grav == "G18" else G
        J = np.asarray(lib.jacobian.batch(q=Q, p=p), float)
        return G_ctl - K * (Q - q_d) + np.einsum("nji,nj->ni", J, F) - G     # f_pneu + J^T F - G, eq. (5)
    return residual


def loaded_poses(lib, controller, q_d, sched, forces, p=None) -> np.ndarray:
    """(n, 2) loaded poses of ``controller`` under the forces (n, 2) at the request (q_d, sched); NaN rows: none.

    The static equilibrium of the controller's own law (:class:`birthsim.statics.StaticLaw`): for the
    full-model controller the deflection law, fkm(q) = fkm(q_d) + K_cart^-1 F (the IKM of that point); for the
    paper's designs f_pneu(q) + J(q)^T F - G(q) = 0 (eq. 5 at rest with eq. 66), solved by Newton's method
    from the joint springs at the reference under J^T F (eq. 68), all forces at once (batched library calls).
    """
    from . import statics
    p = _params.defaults() if p is None else np.asarray(p, float)
    q_d = np.asarray(q_d, float).reshape(2)
    sched = np.asarray(sched, float).reshape(L.SCHED.size)
    F = np.atleast_2d(np.asarray(forces, float))
    n = F.shape[0]
    if statics.MODELS[controller][0] == "cartesian":
        K_xy = float(sched[L.SCHED["K_clxy"]])
        K = np.array([[sched[L.SCHED["K_clx"]], K_xy], [K_xy, sched[L.SCHED["K_cly"]]]], float)
        pos = np.asarray(lib.fkm(q=q_d, p=p), float).reshape(2) + np.linalg.solve(K, F.T).T
        Q = np.asarray(lib.ikm.batch(pos=pos, p=p), float).reshape(n, 2)
        return np.where(np.isfinite(Q).all(axis=1, keepdims=True), Q, np.nan)
    residual = _static_law(lib, controller, q_d, sched, p)
    J_d = np.asarray(lib.jacobian(q=q_d, p=p), float)
    K_d = residual(np.repeat(q_d[None], 1, 0) + LOAD_FD_STEP * np.eye(2), np.zeros((2, 2)))
    k_d = -(K_d - residual(q_d[None], np.zeros((1, 2))))[[0, 1], [0, 1]] / LOAD_FD_STEP   # springs at q_d
    Q = q_d + (F @ J_d) / k_d                                     # eq. (68): J^T F over the springs
    done = np.zeros(n, bool)
    for _ in range(LOAD_NEWTON_ITER):
        r = residual(Q, F)
        done = np.all(np.abs(r) <= LOAD_RESIDUAL_N, axis=1)
        if done.all():
            break
        D = np.stack([(residual(Q + LOAD_FD_STEP * e, F) - r) / LOAD_FD_STEP for e in np.eye(2)], 2)   # dr/dq
        step = np.linalg.solve(D, r[..., None])[..., 0]
        Q = Q - np.where(done[:, None], 0.0, step)
        Q = np.where(np.isfinite(Q), Q, q_d)
    return np.where(done[:, None], Q, np.nan)


def predict_load(lib, q_d, sched, K_pneud, forces, p=None, controller="backstepping", bounds=None
                 ) -> list[LoadPrediction]:
    """The loaded poses and the chamber pressures that hold each force of ``forces`` (n, 2) at the request.

    Loaded poses of :func:`loaded_poses` (each controller with its own rendered stiffness), the pressures of
    :mod:`birthsim_models.load` through the controller's generated ``load_pressures`` (eqs. 5, 8, 15, 66 at
    rest, K_pneu = K_pneud).  ``bounds`` = (low, high) Pa of :func:`pressure_bounds` (default the bare
    [P_atm, P_s]); problems: a pressure outside them, a pose beyond a stroke end (|y_i| > l_i / 2), no
    equilibrium inside the model's workspace.  ``p`` serves as the plant's and the controller's parameters
    (what is known before a run).
    """
    entry = controller_table.lookup(controller)
    p = _params.defaults() if p is None else np.asarray(p, float)
    sched = np.asarray(sched, float).reshape(L.SCHED.size)
    if not entry.full_stiffness:
        sched = sched.copy()
        sched[L.SCHED["K_clxy"]] = 0.0
    q_d = np.asarray(q_d, float).reshape(2)
    F = np.atleast_2d(np.asarray(forces, float))
    K_pneud = np.asarray(K_pneud, float).reshape(2)
    lo, hi = bounds if bounds is not None else pressure_bounds(lib, p, 0.0)[:2]
    Q = loaded_poses(lib, controller, q_d, sched, F, p)
    ok = np.isfinite(Q).all(axis=1)
    if ok.any():
        inside = np.all(np.asarray(lib.workspace_margins.batch(q=Q[ok], p=p), float)[:, 2:] >= 0, axis=1)
        ok[np.flatnonzero(ok)[~inside]] = False
    Qs = np.where(ok[:, None], Q, q_d)
    pos = np.asarray(lib.fkm.batch(q=Qs, p=p), float).reshape(-1, 2)
    P = np.asarray(getattr(lib, entry.load_pressures).batch(q=Qs, F_cart=F, K_pneud=np.repeat(K_pneud[None], len(F), 0),
                                                             p=p).P, float).reshape(-1, 4)
    half = 0.5 * np.array([p[_params.INDEX["l1"]], p[_params.INDEX["l2"]]], float)
    out = []
    for j in range(len(F)):
        pred = LoadPrediction(controller, F[j], q_d, K_pneud, None, None, None, (lo, hi))
        out.append(pred)
        if not ok[j]:
            pred.problems.append(f"no static equilibrium inside the model's workspace under F = ({F[j, 0]:g}, "
                                 f"{F[j, 1]:g}) N")
            continue
        pred.q, pred.pos, pred.P = Q[j], pos[j], P[j]
        for i in range(2):
            if abs(Q[j, i]) > half[i]:
                pred.problems.append(f"the loaded pose leaves the stroke: y{i + 1} = {Q[j, i]:.4f} m beyond "
                                     f"{np.sign(Q[j, i]) * half[i]:+.4f} m (l{i + 1}/2)")
        for name, v in zip(CHAMBERS, P[j], strict=True):
            if not np.isfinite(v) or v > hi:
                pred.problems.append(f"chamber {name} = {v / 1e3:.1f} kPa above the bound {hi / 1e3:.1f} kPa")
            elif v < 0:                   # an absolute pressure: no chamber can hold the force at this stiffness
                pred.problems.append(f"needs a negative absolute pressure in {name} ({v / 1e3:.1f} kPa): the force "
                                     f"cannot be held at this stiffness at all")
            elif v < lo:
                pred.problems.append(f"chamber {name} = {v / 1e3:.1f} kPa below the bound {lo / 1e3:.1f} kPa")
    return out


def check_load(lib, q_d, sched, K_pneud, forces, p=None, controller="backstepping", margin=None, valve_map=None,
               what="request", mode="refuse", margin_atm=None) -> tuple[list[LoadPrediction], list[str]]:
    """Predict every force of ``forces`` (n, 2) at the request; refuse (InfeasibleLoadError) or warn.

    Returns (predictions, warnings): one line per infeasible force with ``mode = "warn"``, none
    otherwise.  With ``"refuse"`` the first infeasible force is refused in one line naming the
    request, the force, the loaded pose and every violated bound (chamber, pressure and bound;
    cylinder, position and stroke end), and how many other forces fail.
    """
    from .scenario import LOAD_CHECKS, LOAD_MARGIN, LOAD_MARGIN_ATM
    if mode not in LOAD_CHECKS:
        raise ValueError(f"load check {mode!r}: one of {', '.join(LOAD_CHECKS)}")
    margin = LOAD_MARGIN if margin is None else float(margin)
    margin_atm = LOAD_MARGIN_ATM if margin_atm is None else float(margin_atm)
    lo, hi, P_atm, P_s = pressure_bounds(lib, p, margin, valve_map, margin_atm)
    forces = np.atleast_2d(np.asarray(forces, float))
    forces = forces[np.any(forces != 0, axis=1)]
    preds = predict_load(lib, q_d, sched, K_pneud, forces, p, controller, (lo, hi)) if len(forces) else []
    bad = [pr for pr in preds if not pr.ok]
    if not bad:
        return preds, []
    sched = np.asarray(sched, float).reshape(L.SCHED.size)
    req = (", ".join(f"{n} = {v:g}" for n, v in zip(L.SCHED.names, sched, strict=True) if n.startswith("K"))
           + f" N/m, K_pneud = ({K_pneud[0]:g}, {K_pneud[1]:g}) N/m at y_d = ({q_d[0]:.4f}, {q_d[1]:.4f}) m")
    bound = (f"[P_atm + {100 * margin_atm:g} %, P_s - {100 * margin:g} %] of P_s - P_atm = [{lo / 1e3:.1f}, "
             f"{hi / 1e3:.1f}] kPa, P_atm {P_atm / 1e3:g} kPa, P_s {P_s / 1e3:g} kPa")

    def line(pr):
        pose = ("" if pr.q is None else f", loaded pose y = ({pr.q[0]:.4f}, {pr.q[1]:.4f}) m, "
                f"(x_c, y_c) = ({pr.pos[0]:.4f}, {pr.pos[1]:.4f}) m")
        return (f"{what}: the {pr.controller} controller cannot hold F = ({pr.F[0]:g}, {pr.F[1]:g}) N at {req}"
                f"{pose}: " + "; ".join(pr.problems) + f" (pressure bounds {bound})")
    if mode == "warn":
        return preds, [line(pr) for pr in bad]
    more = f"; {len(bad) - 1} other force(s) of the request fail too" if len(bad) > 1 else ""
    raise InfeasibleLoadError(line(bad[0]) + more)
