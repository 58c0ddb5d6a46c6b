"""The fixed-step closed-loop simulator.

Plant integrated at a fixed step (RK4, ``dt_plant``; or, with ``[sim] integrator = "imex"``,
the linearly implicit ``plant_step_imex`` at ``sim.imex_step``, docs/integrators.md), controller
evaluated once per control period ``dt_control`` with zero-order hold of its voltages; the
ratio is a whole number (:func:`birthsim.scenario.plant_substeps`).  The controller sees what a rig gives
it (positions, velocities, four pressures); the temperatures stay inside the plant.

Two paths, same arithmetic:

- compiled (``lib.generated``): the whole run executes inside the generated library
  (``birthsim_simulate``), in chunks of CHUNK_PLANT_STEPS plant steps (a few hundredths
  of a second of wall time) so that a progress bar can move; a divergence stops the run
  at its control period with what was logged (so does, with the imex step, a plant pose that puts
  the friction mode beyond the step's cap: :func:`friction_violation`);
- CasADi: the same registry functions through CasADi, one call per control period.

References, schedule and forces are computed before the run (vectorised, one foreign
call per signal) and checked: a reference outside the workspace or beyond the valves' and
cylinders' capacity (:func:`birthsim.trajectory.check_capacity`), a stiffness/damping
request violating eq. (64), or a push of the scenario that needs a chamber beyond [P_atm, P_s]
less the margins or a piston beyond its stroke (:func:`check_loads`, ``[load]``; with
``check = "warn"`` the prediction goes to the result's ``warnings`` instead) is refused before
anything is simulated.

The plant and the controller each have a valve map (the scenario's ``[valves]``, or the
``valve_plant``/``valve_ctl`` arguments of :func:`simulate`): run-time data handed to the
C driver (or to the CasADi functions), recorded in the result (file and content hash).
"""
from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models import params as _params
from birthsim_models.layout import STROKE_FACTOR, WORKSPACE_MARGIN_NAMES

from . import feasibility, sensing, signals, trajectory, valve_maps as valve_mod
from .errors import DivergenceError, InfeasibleGainsError, InfeasibleScenarioError, ScenarioError
from .loader import Library
from .scenario import Scenario

log = logging.getLogger(__name__)

CONTROLLERS = controller_table.NAMES
# the plant step of each integrator of a scenario's [sim] table (registry functions)
STEP_FUNCTIONS = {"rk4": "plant_step", "imex": "plant_step_imex"}
# plant steps per foreign call: the progress bar's granularity (about 25 ms of wall time at 0.5 us per
# step); 5 s of simulated time at RK4's 10 steps per period, 50 s at imex's one (own choice: the
# per-call cost, about 70 us of argument checks, stays below 1 % of a call)
CHUNK_PLANT_STEPS = 50_000


def chunk_periods(n_sub: int) -> int:
    """Control periods per foreign call of the compiled path for ``n_sub`` plant steps per period."""
    return max(1, CHUNK_PLANT_STEPS // max(1, int(n_sub)))
PROGRESS_AFTER_S = 2.0       # wall seconds before a progress bar appears (runs longer than a few seconds)


@dataclass
class Inputs:
    """Everything a run needs, one row per control period."""
    t: np.ndarray            # (n,) s
    jet: np.ndarray          # (n, 2, 4) Cartesian reference and derivatives
    ref: np.ndarray          # (n, layout ref) joint references
    sched: np.ndarray        # (n, layout sched) K_clx, K_cly, B_cl1, B_cl2
    fext: np.ndarray         # (n, layout force) F_ex, F_ey (N)
    plateaus: list = field(default_factory=list)
    load_warnings: dict = field(default_factory=dict)   # controller -> lines of [load] check = "warn"


@dataclass
class Result:
    """A run's log and its context.  ``log`` columns: ``columns`` (manifest log_columns)."""
    controller: str
    scenario: Scenario
    inputs: Inputs
    log: np.ndarray
    columns: list
    pos: np.ndarray          # (n, 2) end-effector position x_c, y_c at the start of each period
    x_final: np.ndarray
    wall_time_s: float
    status: str = "ok"
    valve_maps: dict = field(default_factory=dict)   # {"plant": ValveMap.describe(), "controller": ...}
    warnings: list = field(default_factory=list)     # what the run was warned of before it started ([load])

    def col(self, name: str) -> np.ndarray:
        """One log column by name (layout log)."""
        return self.log[:, self.columns.index(name)]

    def cols(self, key) -> np.ndarray:
        """Log columns by layout name: an element, a block (``"x"``, ``"U"``, ``"gains"``, ...) or a tuple of names."""
        return L.LOG.take(self.log, key)

    def state(self, key) -> np.ndarray:
        """Plant state columns by name (``"q"``, ``"P"``, ``"y1"``, ...), one row per period."""
        return L.STATE.take(self.cols("x"), key)

    @property
    def n(self) -> int:
        return self.log.shape[0]

    @property
    def t(self) -> np.ndarray:
        return self.inputs.t[: self.n]


def check_schedule(lib: Library, sc: Scenario, t, q_d, sched, controller: str, p_ctl) -> list[str]:
    """Refuse a stiffness/damping schedule that ``controller``'s tuning cannot realise, then check its loads.

    Each controller of the table names its tuning function and its margins (eq. 64 for
    the paper's designs); the error names the first refused period (or instant), the request
    there, every bound it violates, and the other refused periods.  A feasible schedule's
    static loads follow (:func:`check_loads`); returns their warnings (``[load] check = "warn"``).
    """
    _check_tuning(lib, sc, t, q_d, sched, controller, p_ctl)
    return check_loads(lib, sc, t, q_d, sched, controller, p_ctl)


def load_points(sc: Scenario, t, q_d, sched, K_pneud, F, plateaus) -> list[tuple[int, np.ndarray]]:
    """(control period, force) pairs the load check holds: each push of the scenario by its own vector, and
    with ``[load] force_max`` > 0 that push size in every direction at the reference of each schedule entry.

    A push is the mean force over its plateau's measurement window (the held level, with the hand's cross
    component), at the window's last period (its reference, schedule and K_pneud).
    """
    out = []
    for pl in plateaus:
        win = np.flatnonzero((t >= pl.t_start - 1e-12) & (t <= pl.t_end + 1e-12))
        if win.size:
            out.append((int(win[-1]), F[win].mean(axis=0)))
    if sc.load.force_max > 0:
        rows = np.concatenate([q_d, sched, K_pneud], axis=1)
        change = np.flatnonzero(np.any(np.diff(rows, axis=0) != 0, axis=1)) + 1
        from .rt.config import PATH_POINTS
        ks = sorted({0, *change.tolist(), *np.linspace(0, t.size - 1, PATH_POINTS).round().astype(int).tolist()})
        ks = [k for i, k in enumerate(ks) if i == 0 or np.any(rows[k] != rows[ks[i - 1]])]
        out += [(k, Fd) for k in ks for Fd in feasibility.directions(sc.load.force_max)]
    return out


def check_loads(lib: Library, sc: Scenario, t, q_d, sched, controller: str, p_ctl) -> list[str]:
    """The static loads of ``sc`` (:func:`load_points`) held by ``controller``: refused with ``[load] check =
    "refuse"`` (InfeasibleLoadError, one line: the time, the force, the loaded pose, the chamber and pressure
    or the stroke end, the bound), else returned as warning lines (each also logged)."""
    F, plateaus = signals.force(sc, t)
    K_pneud, _ = signals.kpneu_reference(sc, t)
    pts = load_points(sc, t, q_d, sched, K_pneud, F, plateaus)
    if not pts:
        return []
    vmap = sc.valve_map("controller")
    warnings = []
    for k, Fk in pts:
        what = f"{sc.source}: at t = {t[k]:.3f} s"
        _, w = feasibility.check_load(lib, q_d[k], sched[k], K_pneud[k], Fk, p_ctl, controller, sc.load.margin,
                                      vmap, what, sc.load.check, sc.load.margin_atm)
        warnings += w
    for w in warnings:
        log.warning("%s", w)
    return warnings


def _check_tuning(lib: Library, sc: Scenario, t, q_d, sched, controller: str, p_ctl) -> None:
    """:func:`check_schedule`'s tuning part."""
    entry = controller_table.lookup(controller)
    lay = getattr(L, entry.margins.upper())
    s = sc.schedule
    period = lambda k: f"period {int(t[k] // s.period) + 1} of the schedule, " if s.type == "periods" else ""  # noqa
    K_xy = L.SCHED.take(sched, "K_clxy")
    if not entry.full_stiffness and np.any(K_xy != 0):
        k = int(np.flatnonzero(K_xy != 0)[0])
        raise InfeasibleGainsError(
            f"{sc.source}: {period(k)}schedule at t = {t[k]:.3f} s: K_clxy = {K_xy[k]:g} N/m, but the {controller} "
            f"controller renders diag(K_clx, K_cly) through eq. (67) (bound: K_clxy = 0); a full Cartesian "
            f"stiffness needs " + ", ".join(c.name for c in controller_table.CONTROLLERS if c.full_stiffness))
    fn = getattr(lib, entry.tuning)
    kw = {"K_clxy": K_xy} if "K_clxy" in dict(fn.inputs) else {}
    g = fn.batch(q=q_d, K_cart=L.SCHED.take(sched, "K_cart"), B_cl=L.SCHED.take(sched, "B_cl"), p=p_ctl, **kw)
    bad = ~(g.margins >= 0).all(axis=1)
    if not bad.any():
        return
    k = int(np.flatnonzero(bad)[0])
    if entry.tuning == "gain_tuning":
        why = feasibility.eq64_violations(g.margins[k], g.K_cl1[k], g.K_cl2[k], L.SCHED.take(sched[k], "B_cl"))
    else:
        why = feasibility.margin_violations(g.margins[k], lay)
    others = ""
    if s.type == "periods":
        periods = sorted({int(t[j] // s.period) + 1 for j in np.flatnonzero(bad)} - {int(t[k] // s.period) + 1})
        others = (f"; period{'s' * (len(periods) > 1)} {', '.join(map(str, periods))} "
                  f"{'are' if len(periods) > 1 else 'is'} refused as well") if periods else ""
    elif int(bad.sum()) > 1:
        others = f"; {int(bad.sum()) - 1} later control instant(s) refused as well"
    raise InfeasibleGainsError(
        f"{sc.source}: {period(k)}schedule at t = {t[k]:.3f} s ("
        + ", ".join(f"{nm} = {v:g} {L.SCHED.unit(nm)}" for nm, v in zip(L.SCHED.names, sched[k], strict=True))
        + f") is refused by the {controller} controller's {lay.doc.split(' of ')[0]}: {why}{others}")


def friction_rate(lib: Library, q, p_plant) -> np.ndarray:
    """The stiff friction mode's rate at rest (1/s) at joint positions ``q`` (n, 2).

    The largest eigenvalue of M(q)^-1 diag(d1, d2), d_i = F_ci / v_sgn + F_vi: eq. (9)'s slope at
    v = 0 over the mass matrix of eq. (5).  In closed form (the 2x2 characteristic polynomial; M
    symmetric positive definite and d_i > 0, so both eigenvalues are real and positive):
    lambda = tr / 2 + sqrt((tr / 2)^2 - det), tr = (M22 d1 + M11 d2) / |M|, det = d1 d2 / |M|.
    """
    P = _params.as_dict(p_plant)
    d1, d2 = P["F_c1"] / P["v_sgn"] + P["F_v1"], P["F_c2"] / P["v_sgn"] + P["F_v2"]
    M = lib.mass_matrix.batch(q=np.atleast_2d(q), p=p_plant)
    m11, m12, m22 = M[:, 0, 0], 0.5 * (M[:, 0, 1] + M[:, 1, 0]), M[:, 1, 1]
    det_M = m11 * m22 - m12 * m12
    half_tr = 0.5 * (m22 * d1 + m11 * d2) / det_M
    return half_tr + np.sqrt(np.maximum(half_tr * half_tr - d1 * d2 / det_M, 0.0))


def check_integrator(lib: Library, sc: Scenario, t, q_d, p_plant) -> None:
    """Refuse ``[sim] integrator = "imex"`` for a LuGre plant ``p_plant`` and where the friction mode is too fast
    for its step along the reference ``q_d`` (n, 2).

    The linearly implicit step is L-stable for any step, but its friction force is linearised at the
    step's start: beyond h lambda = scenario.IMEX_FRICTION_H_LAMBDA_MAX (small M11, y2 -> -l2/2) its runs
    leave the accepted bounds (docs/integrators.md).  This reads the reference; the run itself holds the
    plant's pose to the same cap after every control period (:func:`friction_violation`, the C driver's
    status BIRTHSIM_STIFF_FRICTION), where a push carries it away from the reference.
    """
    from .scenario import IMEX_FRICTION_H_LAMBDA_MAX
    integrator, h, _ = sc.plant_grid
    if integrator != "imex":
        return
    if p_plant[_params.INDEX["friction_lugre"]] > 0.5:
        raise InfeasibleScenarioError(f"{sc.source}: sim.integrator = 'imex' is refused for a LuGre plant "
                                      f"(friction_lugre = 1, docs/integrators.md): set sim.integrator = 'rk4'")
    hl = h * friction_rate(lib, q_d, p_plant)
    k = int(np.argmax(hl))
    if hl[k] > IMEX_FRICTION_H_LAMBDA_MAX:
        lim = IMEX_FRICTION_H_LAMBDA_MAX / (hl[k] / h)
        raise InfeasibleScenarioError(
            f"{sc.source}: sim.integrator = 'imex' at sim.imex_step = {h:g} s: at t = {t[k]:.3f} s the reference "
            f"(y_d1, y_d2) = ({q_d[k, 0]:.4f}, {q_d[k, 1]:.4f}) m puts the friction mode at h lambda = {hl[k]:.3g}, "
            f"above the {IMEX_FRICTION_H_LAMBDA_MAX:g} the integrator is accepted for (lambda = {hl[k] / h:.4g} 1/s, "
            f"M(q) small there); set sim.imex_step <= {lim:.2g} s (a divisor of dt_control) or sim.integrator = 'rk4'")


def prepare(lib: Library, sc: Scenario, p_ctl: np.ndarray, controllers=CONTROLLERS) -> Inputs:
    """Sample the scenario's signals and refuse infeasible ones (workspace, capacity; each controller's tuning)."""
    n = sc.n_periods
    t = np.arange(n) * sc.dt_control
    jet = signals.cartesian_jet(sc, t)
    q_d = lib.ikm.batch(pos=jet[:, :, 0], p=p_ctl)
    m = lib.workspace_margins.batch(q=q_d, p=p_ctl)
    bad = ~(m >= 0).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        i = int(np.flatnonzero(~(m[k] >= 0))[0])
        raise InfeasibleScenarioError(f"{sc.source}: the reference leaves the workspace at t = {t[k]:.3f} s, "
                            f"(x_cd, y_cd) = ({jet[k, 0, 0]:.4f}, {jet[k, 1, 0]:.4f}) m: "
                            f"{WORKSPACE_MARGIN_NAMES[i]} violated by {-m[k, i]:.4g}"
                            + (" m" if i < 2 else "") + " (scenarios/circle.toml is a feasible circle)"
                            * (sc.reference.type == "circle"))
    jr = lib.joint_reference.batch(pos_jet=jet, p=p_ctl)
    check_integrator(lib, sc, t, q_d, sc.p_plant())
    trajectory.check_capacity(lib, sc, t, jr, p_ctl, sc.valve_map("controller"))   # the map the controller knows
    ref = L.ref_from_jets(jr.q_d, jr.v_d, jr.a_d, jr.j_d, *signals.kpneu_reference(sc, t))
    sched = signals.schedule(sc, t)
    warnings = {c: check_schedule(lib, sc, t, q_d, sched, c, p_ctl) for c in controllers}
    F, plateaus = signals.force(sc, t)
    return Inputs(t, jet, ref, sched, F, plateaus, warnings)


def initial_state(lib: Library, sc: Scenario, p_plant: np.ndarray) -> np.ndarray:
    ini = sc.initial
    q0 = lib.ikm(pos=[ini.x_c, ini.y_c], p=p_plant)
    m = lib.workspace_margins(q=q0, p=p_plant)
    if not (m >= 0).all():
        i = int(np.flatnonzero(~(m >= 0))[0])
        raise InfeasibleScenarioError(f"{sc.source}: initial position ({ini.x_c}, {ini.y_c}) m is outside the "
                            f"workspace: {WORKSPACE_MARGIN_NAMES[i]}")
    x = np.zeros(L.STATE.size)
    x[L.STATE["q"]], x[L.STATE["P"]], x[L.STATE["T"]] = q0, ini.P, ini.T
    return x


class _Progress:
    """A plain progress bar on stderr for runs longer than a few seconds."""

    def __init__(self, label: str, total: int, enabled: bool):
        self.label, self.total, self.enabled = label, total, enabled and sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def update(self, done: int):
        if not self.enabled or time.perf_counter() - self.t0 < PROGRESS_AFTER_S:
            return
        frac = done / max(self.total, 1)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{self.label:28s} [{bar:30s}] {100 * frac:5.1f} %")
        sys.stderr.flush()

    def close(self):
        if self.enabled and time.perf_counter() - self.t0 >= PROGRESS_AFTER_S:
            sys.stderr.write("\n")


def _sensing(lib, sc: Scenario, p_plant, p_ctl, x, map_plant):
    """None (ideal sensing), or the C sensing of ``sc.sensors`` started at the plant state ``x``."""
    if sc.sensors.mode == "ideal":
        return None
    s = sc.sensors
    cfg = sensing.pack_sensors(s)
    rig = sensing.RigSensors(lib, cfg, sc.seed, p_plant, x.copy(), valve_map=map_plant)
    est = sensing.CEstimator(lib, cfg, p_ctl)
    if s.tare_samples:
        P_atm = float(p_plant[_params.INDEX["P_atm"]])
        if sc.initial.P != P_atm:
            raise ScenarioError(f"{sc.source}: sensors.tare_samples = {s.tare_samples} zeroes the pressure sensors "
                                f"with the chambers vented, but initial.P = {sc.initial.P:g} Pa is not P_atm = "
                                f"{P_atm:g} Pa (set sensors.tare_samples = 0)")
        sensing.tare(rig, est, s.tare_samples)
    return cfg, rig.state, est.state


def _run_compiled(lib, controller, inp, x, xi, n_sub, h, p_plant, p_ctl, logbuf, progress, sense, maps,
                  integrator="rk4"):
    """The run inside the C driver, one foreign call per chunk of CHUNK_PLANT_STEPS plant steps."""
    drv = lib.driver
    n = inp.t.size
    chunk = chunk_periods(n_sub)
    ref, sched, fext = (np.ascontiguousarray(a) for a in (inp.ref, inp.sched, inp.fext))
    k = 0
    while k < n:
        m = min(chunk, n - k)
        status, done = drv.simulate(controller, n_sub, h, p_plant, p_ctl, x, xi,
                                    ref[k:k + m], sched[k:k + m], fext[k:k + m], logbuf[k:k + m], sense,
                                    map_plant=maps[0].vector, map_ctl=maps[1].vector, integrator=integrator)
        k += done
        progress.update(k)
        if status:
            return k, drv.STATUS.get(status, f"status {status}")
    return k, "ok"


def model_violation(x, plant_map: "valve_mod.ValveMap") -> str | None:
    """Which bound of what the plant model covers ``x`` violates (layout MODEL_*, the plant's valve map's
    pressures), or None.

    The C driver's test (birthsim_sim.c model_ok), here to name the element, its value and the bound.
    """
    lo, hi = float(plant_map.table.P[0]), float(plant_map.table.P[-1])
    lo, hi = lo * (1 - L.MODEL_P_TOL), hi * (1 + L.MODEL_P_TOL)
    for nm in L.STATE.group_names("P"):
        v = float(L.STATE.take(x, nm))
        if not lo <= v <= hi:
            return f"{nm} = {v:.6g} Pa is outside the valve map's pressures [{lo:.6g}, {hi:.6g}] Pa"
    t_lo, t_hi = L.MODEL_T_RANGE
    for nm in L.STATE.group_names("T"):
        v = float(L.STATE.take(x, nm))
        if not t_lo <= v <= t_hi:
            return f"{nm} = {v:.6g} K is outside [{t_lo:g}, {t_hi:g}] K (constant heat capacities)"
    for nm in L.STATE.group_names("qdot"):
        v = float(L.STATE.take(x, nm))
        if abs(v) > L.MODEL_V_MAX:
            return f"|{nm}| = {abs(v):.6g} m/s is above {L.MODEL_V_MAX:g} m/s (four times what the valves can feed)"
    return None


STIFF_FRICTION = "stopped, friction mode too fast for the imex step"   # BIRTHSIM_STIFF_FRICTION (loader STATUS)


def friction_violation(lib: Library, x, h: float, p_plant, dt_control: float) -> str | None:
    """Where the plant state ``x`` puts the friction mode beyond the imex step's cap: the pose, the value, the bound
    and the largest step (a divisor of ``dt_control``) that the pose allows; else None.  The C driver's test after
    every control period of an imex run (birthsim_sim.c friction_too_fast)."""
    from .scenario import IMEX_FRICTION_H_LAMBDA_MAX
    q = L.STATE.take(x, "q")
    lam = float(friction_rate(lib, q, p_plant)[0])
    if h * lam <= IMEX_FRICTION_H_LAMBDA_MAX:
        return None
    step = dt_control / np.ceil(dt_control * lam / IMEX_FRICTION_H_LAMBDA_MAX * (1 + 1e-12))
    return (f"at (y1, y2) = ({q[0]:.4f}, {q[1]:.4f}) m the friction mode is at h lambda = {h * lam:.4g}, above the "
            f"{IMEX_FRICTION_H_LAMBDA_MAX:g} the imex step is accepted for (lambda = {lam:.5g} 1/s, sim.imex_step = "
            f"{h:g} s; the check before the run reads the reference only): this pose needs sim.imex_step <= "
            f"{step:.3g} s, or sim.integrator = 'rk4'")


def _plant_ok(x, p_plant) -> bool:
    """The C driver's divergence test (birthsim_sim.c plant_ok), for the CasADi path."""
    q, PT = L.STATE.take(x, "q"), np.r_[L.STATE.take(x, "P"), L.STATE.take(x, "T")]
    strokes = p_plant[[_params.INDEX["l1"], _params.INDEX["l2"]]]
    return bool(np.all(np.isfinite(x)) and np.all(PT > 0) and np.all(np.abs(q) <= STROKE_FACTOR * strokes))


def _run_casadi(lib, controller, inp, x, xi, n_sub, h, p_plant, p_ctl, logbuf, progress, maps, integrator="rk4"):
    import casadi as ca
    from . import symbolic

    # each function with its map built in (symbolic.for_map: no valve_map input)
    step = symbolic.for_map(STEP_FUNCTIONS[integrator], maps[0].vector)
    ctl = symbolic.for_map(controller, maps[1].vector)
    xs, ps = ca.MX.sym("x", x.size), ca.MX.sym("p", p_plant.size)
    Us, Fs = ca.MX.sym("U", L.VOLTAGES.size), ca.MX.sym("F", L.FORCE.size)
    xx = xs
    for _ in range(n_sub):
        xx = step(xx, Us, Fs, h, ps)
    period = ca.Function("plant_period", [xs, Us, Fs, ps], [xx])
    n = inp.t.size
    tc = h * n_sub
    for k in range(n):
        meas = x[L.STATE[L.MEAS.names]]
        res = ctl(meas, inp.ref[k], inp.sched[k], xi, p_ctl)
        out = {ctl.name_out(i): np.asarray(r, float).ravel() for i, r in enumerate(res)}
        for block, value in (("x", x), ("xi", xi), ("meas", meas), *((b, out[b]) for b in L.LOG.groups if b in out)):
            logbuf[k, L.LOG[block]] = value
        xi = xi + tc * out["xi_dot"]
        x = np.asarray(period(x, out["U"], inp.fext[k], p_plant), float).ravel()
        if k % 1000 == 0:
            progress.update(k)
        if not _plant_ok(x, p_plant):
            return k + 1, "diverged", x
        if model_violation(x, maps[0]):
            return k + 1, "out of the model", x
        if integrator == "imex" and friction_violation(lib, x, h, p_plant, tc):
            return k + 1, STIFF_FRICTION, x
    return n, "ok", x


def simulate(lib: Library, sc: Scenario, controller: str = "backstepping", *, progress: bool = True,
             inputs: Inputs | None = None, p_plant=None, p_ctl=None, valve_plant=None, valve_ctl=None) -> Result:
    """Run one scenario with one controller; raise DivergenceError (with the log so far) on divergence.

    ``valve_plant``, ``valve_ctl``: valve maps (:class:`birthsim.valve_maps.ValveMap` or a path)
    replacing the scenario's ``[valves]`` for the plant and the controller.
    """
    controller = controller_table.lookup(controller).name
    maps = tuple(m if isinstance(m, valve_mod.ValveMap) else (sc.valve_map(key) if m is None else valve_mod.load(m))
                 for key, m in (("plant", valve_plant), ("controller", valve_ctl)))
    p_plant = np.ascontiguousarray(sc.p_plant() if p_plant is None else p_plant, dtype=float)
    p_ctl = np.ascontiguousarray(sc.p_ctl() if p_ctl is None else p_ctl, dtype=float)
    inp = inputs if inputs is not None else prepare(lib, sc, p_ctl, [controller])
    check_integrator(lib, sc, inp.t, L.REF.take(inp.ref, ("y_d1", "y_d2")), p_plant)   # this plant, these inputs
    x = np.ascontiguousarray(initial_state(lib, sc, p_plant))
    xi = np.zeros(L.XI.size)
    integrator, h, n_sub = sc.plant_grid
    columns = list(lib.manifest["log_columns"])
    logbuf = np.zeros((inp.t.size, len(columns)))
    bar = _Progress(f"{sc.name} / {controller}", inp.t.size, progress)
    t0 = time.perf_counter()
    if lib.generated:
        sense = _sensing(lib, sc, p_plant, p_ctl, x, maps[0].vector)
        n_done, status = _run_compiled(lib, controller, inp, x, xi, n_sub, h,
                                       p_plant, p_ctl, logbuf, bar, sense, maps, integrator)
    else:
        if sc.sensors.mode != "ideal":
            raise ScenarioError(f"{sc.source}: sensors.mode = {sc.sensors.mode!r} runs in the compiled library "
                                f"only (python -m birthsim.run --generated)")
        n_done, status, x = _run_casadi(lib, controller, inp, x, xi, n_sub, h, p_plant, p_ctl, logbuf, bar, maps,
                                        integrator)
    wall = time.perf_counter() - t0
    bar.close()
    logbuf = logbuf[:n_done]
    pos = lib.fkm.batch(q=L.STATE.take(L.LOG.take(logbuf, "x"), "q"), p=p_plant) if n_done else np.zeros((0, 2))
    res = Result(controller, sc, inp, logbuf, columns, pos, x.copy(), wall, status,
                 {"plant": maps[0].describe(), "controller": maps[1].describe()},
                 list(inp.load_warnings.get(controller, [])))
    if status != "ok":
        t_stop = n_done * sc.dt_control
        state = ", ".join(f"{nm}={v:.6g}" for nm, v in zip(lib.manifest["state"], x, strict=True))
        why = (model_violation(x, maps[0]) if status == "out of the model"
               else friction_violation(lib, x, h, p_plant, sc.dt_control) if status == STIFF_FRICTION else None)
        raise DivergenceError(f"{sc.name} / {controller}: simulation {status} at t = {t_stop:.4f} s"
                              + (f" ({why})" if why else "") + f"; state: {state}", t=t_stop, state=x.copy(), log=res)
    return res
