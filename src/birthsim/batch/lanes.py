"""Several runs per foreign call: the lane driver ``birthsim_simulate_lanes`` (``generated/birthsim_lanes.h``).

Up to :func:`n_lanes` runs of one scenario shape (the same controller, number of periods,
plant steps per period and step) advance together, one run per lane of the generated
lane kernels (``codegen/lanes.py``), each with its own parameters, valve maps, initial
state, references, schedule and forces.  :func:`simulate` returns what
:func:`birthsim.sim.simulate` returns for each run: its :class:`birthsim.sim.Result`, or the
:class:`birthsim.errors.DivergenceError` it would raise (same status, time, state, message
and log).

Two modes:

- ``exact``: the transcendental functions through the scalar libm, lane by lane: every
  run bit for bit its :func:`birthsim.sim.simulate` run;
- ``fast`` (the sweeps' default): through glibc's vector math library (libmvec, within
  4 ulp of libm per call), so a run differs from the scalar one by rounding only
  (``tests/test_lanes.py`` bounds it).

The instruction set (AVX-512F, AVX2 or the SSE2 baseline) is the widest the CPU runs
unless asked; in ``exact`` mode it does not change a bit, in ``fast`` mode libmvec's
versions for the sets may differ in the last bits, so :func:`backend` names both, and
a recorded row says which one computed it.
"""
from __future__ import annotations

import ctypes
import time

import numpy as np

from birthsim_models import controller_table, params
from birthsim_models import layout as L

from .. import sim
from ..errors import DivergenceError
from ..scenario import Scenario

MODES = ("fast", "exact")
_FRICTION_LUGRE = params.INDEX["friction_lugre"]
ISAS = {"sse2": 0, "avx2": 1, "avx512": 2}
_ISA_NAMES = {v: k for k, v in ISAS.items()}
_D = ctypes.POINTER(ctypes.c_double)


def available(lib) -> bool:
    """True if ``lib`` is a compiled library whose lane driver runs here (GCC on x86-64)."""
    return (lib.generated and lib.driver is not None and hasattr(lib.driver.cdll, "birthsim_simulate_lanes")
            and n_lanes(lib) > 0)


def n_lanes(lib) -> int:
    """Runs per call."""
    return int(lib.driver.cdll.birthsim_lanes_n())


def best_isa(lib) -> str:
    """The widest instruction set of the lane kernels this CPU runs."""
    return _ISA_NAMES[int(lib.driver.cdll.birthsim_lanes_isa())]


def backend(lib, mode: str, isa: str | None = None) -> str:
    """The ``backend`` a row computed in lanes records, e.g. ``compiled/lanes8-avx512-fast``."""
    return f"compiled/lanes{n_lanes(lib)}-{isa or best_isa(lib)}-{mode}"


def parse_backend(text: str) -> tuple[str, str] | None:
    """(mode, isa) of a :func:`backend` string, None for another backend."""
    if not isinstance(text, str) or not text.startswith("compiled/lanes"):
        return None
    _, isa, mode = text.split("/", 1)[1].split("-")
    return mode, isa


def _ptrs(arrays) -> ctypes.Array:
    return (_D * len(arrays))(*(a.ctypes.data_as(_D) for a in arrays))


def simulate_raw(lib, controller: str, n_sub: int, h: float, p_plant, p_ctl, map_plant, map_ctl, x, xi,
                 ref, sched, fext, log, mode: str = "fast", isa: str | None = None) -> list[tuple[int, int]]:
    """One call of ``birthsim_simulate_lanes``: lists (one entry per run) of the arrays
    :meth:`birthsim.loader.Driver.simulate` takes, checked the same way; returns
    ``[(status, periods done)]`` per run.  ``x``, ``xi``, ``log`` are written."""
    drv = lib.driver
    k = len(x)
    if not 1 <= k <= n_lanes(lib):
        raise ValueError(f"{k} runs in one lane call; expected 1 .. {n_lanes(lib)}")
    if mode not in MODES:
        raise ValueError(f"lane mode {mode!r}; expected one of {', '.join(MODES)}")
    if isa is not None and isa not in ISAS:
        raise ValueError(f"instruction set {isa!r}; expected one of {', '.join(ISAS)}")
    s = drv.size
    n = ref[0].shape[0]

    def chk(what, a, shape, writeable=False):
        drv._check(what, a, shape, writeable)
        return a
    lists = {
        "p_plant": [chk("p_plant", a, (drv.n_params,)) for a in p_plant],
        "p_ctl": [chk("p_ctl", a, (drv.n_params,)) for a in p_ctl],
        "map_plant": [drv.valve_map("map_plant", m) for m in map_plant],
        "map_ctl": [drv.valve_map("map_ctl", m) for m in map_ctl],
        "x": [chk("x", a, (s["state"],), True) for a in x],
        "xi": [chk("xi", a, (s["xi"],), True) for a in xi],
        "ref": [chk("ref", a, (n, s["ref"])) for a in ref],
        "sched": [chk("sched", a, (n, s["sched"])) for a in sched],
        "fext": [chk("fext", a, (n, s["force"])) for a in fext],
        "log": [chk("log", a, (n, s["log"]), True) for a in log],
    }
    for name, v in lists.items():
        if len(v) != k:
            raise ValueError(f"{name}: {len(v)} arrays for {k} runs")
    laws = [_law(p) for p in lists["p_plant"]]
    if len(set(laws)) > 1:
        raise ValueError(f"one lane call runs one friction law; friction_lugre = {laws} in its runs "
                         f"(simulate groups the runs by law)")
    n_done = (ctypes.c_long * k)()
    status = (ctypes.c_int * k)()
    rc = drv.cdll.birthsim_simulate_lanes(drv.controller_id(controller), k, n, int(n_sub), float(h),
                                          *(_ptrs(v) for v in lists.values()), n_done, status,
                                          -1 if isa is None else ISAS[isa], int(mode == "exact"))
    if rc:
        raise ValueError(f"birthsim_simulate_lanes refused its arguments (status {rc}: {drv.STATUS.get(rc, rc)}); "
                         f"instruction set {isa or best_isa(lib)} (this CPU: up to {best_isa(lib)})")
    return [(int(status[i]), int(n_done[i])) for i in range(k)]


class LogBuffers:
    """Log buffers reused from one :func:`simulate` call to the next (a sweep worker's, one per thread).

    A 60 s run logs 60,000 rows of 54 doubles (layout log), 26 MB: allocated anew for every run, the
    kernel's clearing of the fresh pages was a tenth of a Monte Carlo sweep's time (measured by
    perf).  :meth:`take` hands out the same memory again, not cleared: the driver writes every
    column of every row it reports done, and a Result holds only those rows.  The Results of one
    call therefore live until the next call that uses the same buffers: use it where each call's
    results are consumed before the next (:func:`birthsim.batch.worker.run_batch`).
    """

    def __init__(self):
        self._block = np.empty((0, 0, 0))

    def take(self, k: int, n_rows: int, n_cols: int) -> list[np.ndarray]:
        """``k`` C-contiguous (n_rows, n_cols) float64 arrays, distinct, valid until the next take."""
        b = self._block
        same = b.shape[1:] == (n_rows, n_cols)
        if not same or b.shape[0] < k:
            self._block = b = np.empty((max(k, b.shape[0] if same else 0), n_rows, n_cols))
        return [b[i] for i in range(k)]


def simulate(lib, sc: Scenario, controller: str, inputs: sim.Inputs, p_plants: list, p_ctl, *,
             mode: str = "fast", isa: str | None = None, logs: LogBuffers | None = None) -> list:
    """Runs of ``sc`` with ``controller``, one per plant parameter vector of ``p_plants``, in lanes.

    Each entry of the returned list is what :func:`birthsim.sim.simulate` (``inputs``, its
    ``p_plant`` and ``p_ctl``, the scenario's valve maps, ideal sensing) returns for that
    run -- its Result -- or the DivergenceError it raises.  Runs beyond :func:`n_lanes`
    take further calls.  ``logs``: the buffers the runs log into (:class:`LogBuffers`: the
    Results are valid until its next use); None: new arrays.
    """
    if sc.sensors.mode != "ideal":
        raise ValueError(f"{sc.source}: sensors.mode = {sc.sensors.mode!r}: the lane driver runs ideal sensing "
                         f"only (birthsim.sim.simulate runs the others)")
    controller = controller_table.lookup(controller).name
    maps = (sc.valve_map("plant"), sc.valve_map("controller"))
    p_ctl = np.ascontiguousarray(p_ctl, dtype=float)
    ref, sched, fext = (np.ascontiguousarray(a) for a in (inputs.ref, inputs.sched, inputs.fext))
    columns = list(lib.manifest["log_columns"])
    p_plants = [np.ascontiguousarray(p, dtype=float) for p in p_plants]
    out: list = [None] * len(p_plants)
    per = n_lanes(lib)
    by_law: dict = {}
    for i, p in enumerate(p_plants):             # one friction law per call (each law has its kernel)
        by_law.setdefault(_law(p), []).append(i)
    bufs = (logs.take(len(p_plants), inputs.t.size, len(columns)) if logs is not None
            else [np.zeros((inputs.t.size, len(columns))) for _ in p_plants])
    for idx in by_law.values():
        for start in range(0, len(idx), per):
            group = idx[start:start + per]
            pp = [p_plants[i] for i in group]
            xs = [np.ascontiguousarray(sim.initial_state(lib, sc, p)) for p in pp]
            xis = [np.zeros(L.XI.size) for _ in group]
            logs_g = [bufs[i] for i in group]
            t0 = time.perf_counter()
            st = simulate_raw(lib, controller, sc.n_sub, float(sc.dt_plant), pp, [p_ctl] * len(group),
                              [maps[0].vector] * len(group), [maps[1].vector] * len(group), xs, xis,
                              [ref] * len(group), [sched] * len(group), [fext] * len(group), logs_g, mode, isa)
            wall = (time.perf_counter() - t0) / len(group)
            for i, p, x, logbuf, (status, n_done) in zip(group, pp, xs, logs_g, st, strict=True):
                out[i] = _result(lib, sc, controller, inputs, maps, p, x, logbuf[:n_done], columns, wall,
                                 status, n_done)
    return out


def _law(p_plant) -> int:
    """The plant friction law of a parameter vector: 1 for LuGre (friction_lugre > 0.5), 0 for eq. (9)."""
    return int(float(p_plant[_FRICTION_LUGRE]) > 0.5)


def _result(lib, sc, controller, inp, maps, p_plant, x, logbuf, columns, wall, status, n_done):
    """birthsim.sim.simulate's ending for one lane: its Result, or the DivergenceError it raises."""
    status = "ok" if status == 0 else lib.driver.STATUS.get(status, f"status {status}")
    pos = lib.fkm.batch(q=L.STATE.take(L.LOG.take(logbuf, "x"), "q"), p=p_plant) if n_done else np.zeros((0, 2))
    res = sim.Result(controller, sc, inp, logbuf, columns, pos, x.copy(), wall, status,
                     {"plant": maps[0].describe(), "controller": maps[1].describe()},
                     list(inp.load_warnings.get(controller, [])))
    if status == "ok":
        return res
    t_stop = n_done * sc.dt_control
    state = ", ".join(f"{nm}={v:.6g}" for nm, v in zip(lib.manifest["state"], x, strict=True))
    why = sim.model_violation(x, maps[0]) if status == "out of the model" else None
    return DivergenceError(f"{sc.name} / {controller}: simulation {status} at t = {t_stop:.4f} s"
                           + (f" ({why})" if why else "") + f"; state: {state}", t=t_stop, state=x.copy(), log=res)




def laneable(task: dict) -> bool:
    """True if the task's scenario runs in the lane driver (ideal sensing); an invalid scenario is
    left to :func:`birthsim.batch.worker.run_task`, which reports it."""
    from .. import scenario as scenario_mod
    try:
        sc = scenario_mod.validate(task["scenario"], task.get("source", "<sweep>"))
    except Exception:           # noqa: BLE001 -- any refusal is run_task's to report
        return False
    return sc.sensors.mode == "ideal"


def plan(tasks: list[dict], n: int) -> list:
    """The units of work of ``tasks``: lists of up to ``n`` tasks of one scenario variant and controller
    (a lane batch), in the order their ``n``-th (or, for the last of a group, final) task comes,
    and single tasks (dicts) for those that do not run in lanes."""
    from .spec import variant_key
    units, open_, ok = [], {}, {}
    for t in tasks:
        v = variant_key(t)
        if v not in ok:
            ok[v] = laneable(t)
        if not ok[v]:
            units.append(t)
            continue
        group = open_.setdefault((v, t["controller"]), [])
        group.append(t)
        if len(group) == n:
            units.append(open_.pop((v, t["controller"])))
    return units + list(open_.values())
