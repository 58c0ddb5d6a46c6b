"""The fixed-step closed-loop simulator.

Plant integrated at a fixed step (RK4, ``dt_plant``), controller evaluated once per
control period ``dt_control`` with zero-order hold of its voltages; the ratio is a whole
number (:func:`birthsim.scenario.plant_substeps`).  The controller sees what a rig gives
it (positions, velocities, four pressures); the temperatures stay inside the plant.

Two paths, same arithmetic:

- compiled (``lib.generated``): the whole run executes inside the generated library
  (``birthsim_simulate``), in chunks of about a second of simulated time so that a
  progress bar can move and a divergence stops the run with what was logged;
- CasADi: the same registry functions through CasADi, one call per control period.

References, schedule and forces are computed before the run (vectorised, one foreign
call per signal) and checked: a reference outside the workspace, or a stiffness/damping
request violating eq. (64), is refused before anything is simulated.
"""
from __future__ import annotations

import ctypes
import logging
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from birthsim_models import params as _params
from birthsim_models.labels import STROKE_FACTOR, TUNING_MARGIN_NAMES as MARGIN_NAMES, WORKSPACE_MARGIN_NAMES

from . import signals
from .errors import DivergenceError, InfeasibleGainsError, ScenarioError
from .loader import Library
from .scenario import Scenario

log = logging.getLogger(__name__)

CONTROLLERS = ("backstepping", "impedance")
CHUNK_SECONDS = 1.0          # simulated seconds per foreign call (progress and divergence granularity)
PROGRESS_AFTER_S = 2.0       # wall seconds before a progress bar appears (runs longer than a few seconds)
_STATUS = {0: "ok", 1: "diverged", 2: "evaluation failed", 3: "bad arguments"}


@dataclass
class Inputs:
    """Everything a run needs, one row per control period."""
    t: np.ndarray            # (n,) s
    jet: np.ndarray          # (n, 2, 4) Cartesian reference and derivatives
    ref: np.ndarray          # (n, 12) joint references (birthsim_models.backstepping.REF_NAMES)
    sched: np.ndarray        # (n, 4) K_clx, K_cly, B_cl1, B_cl2
    fext: np.ndarray         # (n, 2) F_ex, F_ey (N)
    plateaus: list = field(default_factory=list)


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

    def col(self, name: str) -> np.ndarray:
        return self.log[:, self.columns.index(name)]

    @property
    def n(self) -> int:
        return self.log.shape[0]

    @property
    def t(self) -> np.ndarray:
        return self.inputs.t[: self.n]


def prepare(lib: Library, sc: Scenario, p_ctl: np.ndarray) -> Inputs:
    """Sample the scenario's signals and refuse infeasible ones (workspace, eq. 64)."""
    n = sc.n_periods
    t = np.arange(n) * sc.dt_control
    jet = signals.cartesian_jet(sc, t)
    q_d = lib.ikm.batch(pos=jet[:, :, 0], p=p_ctl)
    m = lib.workspace_margins.batch(q=q_d, p=p_ctl)
    bad = ~(m >= 0).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        i = int(np.flatnonzero(~(m[k] >= 0))[0])
        raise ScenarioError(f"{sc.source}: the reference leaves the workspace at t = {t[k]:.3f} s, "
                            f"(x_cd, y_cd) = ({jet[k, 0, 0]:.4f}, {jet[k, 1, 0]:.4f}) m: "
                            f"{WORKSPACE_MARGIN_NAMES[i]} violated by {-m[k, i]:.4g}"
                            + (" m" if i < 2 else "") + " (scenarios/circle.toml is a feasible circle)"
                            * (sc.reference.type == "circle"))
    jr = lib.joint_reference.batch(pos_jet=jet, p=p_ctl)
    K, dK = signals.kpneu_reference(sc, t)
    ref = np.column_stack([jr.q_d[:, 0], jr.v_d[:, 0], jr.a_d[:, 0], jr.j_d[:, 0],
                           jr.q_d[:, 1], jr.v_d[:, 1], jr.a_d[:, 1], jr.j_d[:, 1],
                           K[:, 0], dK[:, 0], K[:, 1], dK[:, 1]])
    sched = signals.schedule(sc, t)
    g = lib.gain_tuning.batch(q=q_d, K_cart=sched[:, :2], B_cl=sched[:, 2:], p=p_ctl)
    bad = ~(g.margins >= 0).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        i = int(np.flatnonzero(~(g.margins[k] >= 0))[0])
        s = sc.schedule
        where = f"period {int(t[k] // s.period) + 1} of the schedule, " if s.type == "periods" else ""
        raise InfeasibleGainsError(
            f"{sc.source}: {where}schedule at t = {t[k]:.3f} s (K_clx = {sched[k, 0]:g}, K_cly = {sched[k, 1]:g} N/m, "
            f"B_cl1 = {sched[k, 2]:g}, B_cl2 = {sched[k, 3]:g} N s/m) violates eq. (64): {MARGIN_NAMES[i]} "
            f"by {-g.margins[k, i]:.4g}")
    F, plateaus = signals.force(sc, t)
    return Inputs(t, jet, ref, sched, F, plateaus)


def initial_state(lib: Library, sc: Scenario, p_plant: np.ndarray) -> np.ndarray:
    ini = sc.initial
    q0 = lib.ikm(pos=[ini.x_c, ini.y_c], p=p_plant)
    m = lib.workspace_margins(q=q0, p=p_plant)
    if not (m >= 0).all():
        i = int(np.flatnonzero(~(m >= 0))[0])
        raise ScenarioError(f"{sc.source}: initial position ({ini.x_c}, {ini.y_c}) m is outside the "
                            f"workspace: {WORKSPACE_MARGIN_NAMES[i]}")
    return np.r_[q0, 0.0, 0.0, [ini.P] * 4, [ini.T] * 4]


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


def _bind_simulate(lib: Library):
    """``birthsim_simulate``, bound by the loader (``loader.DRIVER``)."""
    return lib.cdll.birthsim_simulate


def _run_compiled(lib, ctl_id, inp, x, xi, n_sub, h, p_plant, p_ctl, logbuf, progress):
    f = _bind_simulate(lib)
    D = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    n = inp.t.size
    chunk = max(1, int(round(CHUNK_SECONDS / (h * n_sub))))
    ref, sched, fext = (np.ascontiguousarray(a) for a in (inp.ref, inp.sched, inp.fext))
    done = ctypes.c_long(0)
    k = 0
    while k < n:
        m = min(chunk, n - k)
        status = f(ctl_id, m, n_sub, h, D(p_plant), D(p_ctl), D(x), D(xi),
                   D(ref[k:]), D(sched[k:]), D(fext[k:]), D(logbuf[k:]), ctypes.byref(done))
        k += done.value
        progress.update(k)
        if status:
            return k, _STATUS.get(status, f"status {status}")
    return k, "ok"


def _plant_ok(x, p_plant, l_idx) -> bool:
    return bool(np.all(np.isfinite(x)) and np.all(x[4:] > 0)
                and abs(x[0]) <= STROKE_FACTOR * p_plant[l_idx[0]] and abs(x[1]) <= STROKE_FACTOR * p_plant[l_idx[1]])


def _run_casadi(lib, controller, inp, x, xi, n_sub, h, p_plant, p_ctl, logbuf, progress):
    import casadi as ca
    from . import symbolic

    fns = symbolic.functions(lib.manifest)
    ctl = fns[controller]
    step = fns["plant_step"]
    xs, Us, Fs, ps = ca.MX.sym("x", x.size), ca.MX.sym("U", 4), ca.MX.sym("F", 2), ca.MX.sym("p", p_plant.size)
    xx = xs
    for _ in range(n_sub):
        xx = step(xx, Us, Fs, h, ps)
    period = ca.Function("plant_period", [xs, Us, Fs, ps], [xx])
    l_idx = (_params.INDEX["l1"], _params.INDEX["l2"])
    n = inp.t.size
    tc = h * n_sub
    for k in range(n):
        res = ctl(x[:8], inp.ref[k], inp.sched[k], xi, p_ctl)
        U, xi_dot, z, u_AT, q_req, q_sat, gains = (np.asarray(r, float).ravel() for r in res)
        logbuf[k] = np.concatenate([x, U, xi, z, u_AT, q_req, q_sat, gains])
        xi = xi + tc * xi_dot
        x = np.asarray(period(x, U, inp.fext[k], p_plant), float).ravel()
        if k % 1000 == 0:
            progress.update(k)
        if not _plant_ok(x, p_plant, l_idx):
            return k + 1, "diverged", x
    return n, "ok", x


def simulate(lib: Library, sc: Scenario, controller: str = "backstepping", *, progress: bool = True,
             inputs: Inputs | None = None, p_plant=None, p_ctl=None) -> Result:
    """Run one scenario with one controller; raise DivergenceError (with the log so far) on divergence."""
    if controller not in CONTROLLERS:
        raise ValueError(f"controller {controller!r}; expected one of {CONTROLLERS}")
    p_plant = np.ascontiguousarray(sc.p_plant() if p_plant is None else p_plant, dtype=float)
    p_ctl = np.ascontiguousarray(sc.p_ctl() if p_ctl is None else p_ctl, dtype=float)
    inp = inputs if inputs is not None else prepare(lib, sc, p_ctl)
    x = np.ascontiguousarray(initial_state(lib, sc, p_plant))
    xi = np.zeros(2)
    n_sub, h = sc.n_sub, float(sc.dt_plant)
    columns = list(lib.manifest["log_columns"])
    logbuf = np.zeros((inp.t.size, len(columns)))
    bar = _Progress(f"{sc.name} / {controller}", inp.t.size, progress)
    t0 = time.perf_counter()
    if lib.generated:
        n_done, status = _run_compiled(lib, CONTROLLERS.index(controller), inp, x, xi, n_sub, h,
                                       p_plant, p_ctl, logbuf, bar)
    else:
        n_done, status, x = _run_casadi(lib, controller, inp, x, xi, n_sub, h, p_plant, p_ctl, logbuf, bar)
    wall = time.perf_counter() - t0
    bar.close()
    logbuf = logbuf[:n_done]
    pos = lib.fkm.batch(q=logbuf[:, 0:2], p=p_plant) if n_done else np.zeros((0, 2))
    res = Result(controller, sc, inp, logbuf, columns, pos, x.copy(), wall, status)
    if status != "ok":
        t_stop = n_done * sc.dt_control
        state = ", ".join(f"{nm}={v:.6g}" for nm, v in zip(lib.manifest["state"], x))
        raise DivergenceError(f"{sc.name} / {controller}: simulation {status} at t = {t_stop:.4f} s; "
                              f"state: {state}", t=t_stop, state=x.copy(), log=res)
    return res
