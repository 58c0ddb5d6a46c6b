"""One run of a sweep, where it executes: a task (a plain dict from :func:`.spec.expand`) in, a row out.

The library is loaded once per worker (per thread, since a loaded library's single-call
buffers are not shared between threads), and what a scenario variant gives every run (the
validated scenario, its valve maps' record, the prepared signals of ``sim.prepare``:
references, schedule, forces, which depend on the controller's model only, and the schedule
check per controller) is kept for the next runs of the same variant.

The plant variation goes into ``p_plant`` only: ``p_plant`` = the scenario's ``[params]``
with the run's plant values on top, ``p_ctl`` = the scenario's ``ctl_params`` (nominal).
"""
from __future__ import annotations

import copy
import math
import os
import platform
import threading
import time
from collections import OrderedDict

import numpy as np

from birthsim_models import layout as L
from birthsim_models import params as _params

from .. import metrics, record, scenario as scenario_mod, sim, transients
from ..errors import (DivergenceError, InfeasibleGainsError, InfeasibleScenarioError, ParameterError, ScenarioError,
                      WorkspaceError)
from ..loader import EvaluationError
from . import lanes as lanes_mod
from .spec import variant_key

_local = threading.local()
_CACHE_VARIANTS = 8


_PR_SET_PDEATHSIG = 1
PARENT_POLL = 0.5          # s between a worker's checks that its parent is alive


def die_with_parent(parent: int, deathsig: bool = True) -> None:
    """End this worker process when the process ``parent`` (the sweep) ends, however it ends (``kill -9``).

    Two guards: on Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (immediate; only where the
    parent spawned the workers from its main thread, since the kernel fires it when that
    *thread* ends), and everywhere a daemon thread that exits the process once ``getppid()``
    is no longer ``parent`` (within :data:`PARENT_POLL`; the C calls of a run release the
    GIL).  A parent already gone when this runs is caught by the same comparison.
    """
    import ctypes
    import signal
    import sys
    if deathsig and sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:
        os._exit(1)

    def watch():
        while True:
            time.sleep(PARENT_POLL)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="parent watchdog", daemon=True).start()


def init(generated: bool = True, parent: int | None = None, deathsig: bool = True) -> None:
    """Load the library in this worker (a ProcessPoolExecutor initializer; lazy elsewhere).

    With ``parent`` (the sweep's pid) the worker exits when the sweep dies (:func:`die_with_parent`).
    """
    import signal
    if parent is not None:
        die_with_parent(parent, deathsig)
    if threading.current_thread() is threading.main_thread():
        try:                       # Ctrl-C goes to the parent, which stops the sweep cleanly
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        except ValueError:
            pass
    _state(generated)


def _state(generated: bool):
    st = getattr(_local, "state", None)
    if st is None or st["generated"] != generated:
        from ..loader import load
        st = {"generated": generated, "lib": load(generated=generated), "inputs": OrderedDict()}
        _local.state = st
    return st


def _clean(v):
    """Plain JSON: numpy scalars to float, non-finite to None."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (bool, str)) or v is None:
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    f = float(v)
    return f if math.isfinite(f) else None


def flatten(stiffness: list[dict], tracking: dict) -> tuple[dict, dict, dict]:
    """(per-plateau errors, summary, tracking) columns of a row.

    Per plateau ``pNN_<direction>_err_<axis>_pct`` for the loaded axes (and
    ``..._err_rest_<axis>_pct``, eq. B.1 from the rest before the force); the summary has the
    largest and mean absolute errors of the single-axis plateaus (Table 4's x-only and y-only
    rows) and of the two-axis plateaus, the signed mean of the single-axis ones (the bias),
    and the same two of the single-axis errors measured from the rest.  A plateau with end-stop contact
    (``end_stop``, :func:`birthsim.metrics.stiffness`) keeps its columns but is left out of the summary: it is
    not a valid stiffness (``n_end_stop_plateaus`` counts them); so is one during which a valve saturated for more
    than ``limits.sat_share_max`` of its window (``saturated``; ``n_saturated_plateaus`` counts them, a plateau
    with both counts in both).
    """
    errs, single, both, rest = {}, [], [], []
    n_stop = n_sat = 0
    num = lambda v: None if v is None or not math.isfinite(float(v)) else float(v)     # noqa: E731
    for e in stiffness:
        tag = f"p{e['index']:02d}_{e['direction']}"
        n_stop += bool(e.get("end_stop", False))
        n_sat += bool(e.get("saturated", False))
        valid = not (e.get("end_stop", False) or e.get("saturated", False))
        for ax in ("x", "y"):
            if ax in e["direction"]:
                v = num(e[f"err_{ax}_pct"])
                errs[f"{tag}_err_{ax}_pct"] = v
                if v is not None and valid:
                    (single if len(e["direction"]) == 1 else both).append(v)
                r = num(e.get(f"err_rest_{ax}_pct"))
                errs[f"{tag}_err_rest_{ax}_pct"] = r
                if r is not None and len(e["direction"]) == 1 and valid:
                    rest.append(r)
    stat = lambda f, a: float(f(a)) if a else None          # noqa: E731
    absmax = lambda a: max(abs(x) for x in a)               # noqa: E731
    absmean = lambda a: float(np.mean(np.abs(a)))           # noqa: E731
    summary = {"max_abs_err_single_axis": stat(absmax, single), "mean_abs_err_single_axis": stat(absmean, single),
               "mean_err_single_axis": stat(np.mean, single),
               "max_abs_err_xy": stat(absmax, both), "mean_abs_err_xy": stat(absmean, both),
               "max_abs_err_rest_single_axis": stat(absmax, rest), "mean_err_rest_single_axis": stat(np.mean, rest),
               "n_end_stop_plateaus": n_stop, "n_saturated_plateaus": n_sat}
    return errs, summary, {f"tracking_{k}": _clean(v) for k, v in tracking.items()}


def _versions() -> dict:
    """record.versions() of this worker process, read once (the installed packages do not change under it;
    reading the package metadata costs as much as a run's metrics)."""
    v = getattr(_local, "versions", None)
    if v is None:
        v = _local.versions = record.versions()
    return dict(v)


def _row(task: dict, lib) -> dict:
    row = {k: task[k] for k in ("id", "seed", "sample", "controller", "plant", "levels")}
    row.update(status="ok", message="", library=lib.manifest["content_hash"][:16], versions=_versions(),
               valve_maps=None,
               backend="compiled" if lib.generated else "casadi", host=platform.node(), pid=os.getpid(),
               task=task)
    return row


def infeasible_row(task: dict, why: str, lib) -> dict:
    """The row of a run whose grid point the robot or its controller cannot realise: status
    ``infeasible``, ``why`` (every violated bound) as its message, nothing simulated."""
    row = _row(task, lib)
    row.update(status="infeasible", message=why, wall_time_s=0.0)
    return row


def _setup(task: dict, st: dict, row: dict):
    """The run's scenario, parameters and prepared signals; its schedule checked.

    All but ``p_plant`` depend on the scenario variant (and the controller) only, so they are
    kept per variant: the validated scenario, its valve maps' record (the files are read and
    hashed once), the prepared signals (the controller's nominal model) and the controllers
    whose schedule check passed (a refusal is not kept: it raises again for every run)."""
    lib = st["lib"]
    source = task.get("source", "<sweep>")
    key = (source, variant_key(task))
    cache = st["inputs"]
    if key in cache:
        cache.move_to_end(key)
    else:
        sc = scenario_mod.validate(task["scenario"], source)
        maps = record.valve_maps(sc)
        p_ctl = sc.p_ctl()
        inp = sim.prepare(lib, sc, p_ctl, [])     # the schedule is checked per controller below
        cache[key] = {"sc": sc, "valve_maps": maps, "p_ctl": p_ctl, "inputs": inp, "checked": set()}
        while len(cache) > _CACHE_VARIANTS:
            cache.popitem(last=False)
    v = cache[key]
    sc, p_ctl, inp = v["sc"], v["p_ctl"].copy(), v["inputs"]
    row["valve_maps"] = copy.deepcopy(v["valve_maps"])
    p_plant = _params.pack({**sc.params, **task["plant"]})
    if task["controller"] not in v["checked"]:
        inp.load_warnings[task["controller"]] = sim.check_schedule(
            lib, sc, inp.t, L.REF.take(inp.ref, ("y_d1", "y_d2")), inp.sched, task["controller"], p_ctl)
        v["checked"].add(task["controller"])
    return sc, p_plant, p_ctl, inp


def _summarise(row: dict, lib, sc, res) -> None:
    """The metrics of a finished run into its row."""
    stiff = metrics.stiffness(res)
    # tracking errors only where the scenario tracks: under disturbance plateaus the
    # deviation from the reference is the commanded compliance, not an error
    tr = {} if res.inputs.plateaus else metrics.tracking(lib, res)
    errs, summary, tracking = flatten(stiff, tr)
    lim = metrics.limits(res)
    row.update(stop_report=lim.pop("stop_report"), track_report=lim.pop("track_report"), limits=_clean(lim))
    row.update(summary=summary, tracking=tracking, errors=errs, stiffness=_clean(stiff),
               transients=_clean(transients.flatten(transients.of(lib, res))),
               sim_time_s=res.n * sc.dt_control)


def _guarded(row: dict, step):
    """``step()`` (returns the run's Result or log); a run the models refuse becomes the row's status."""
    try:
        return step()
    except DivergenceError as exc:
        row.update(status="diverged", message=str(exc), sim_time_s=exc.t)
        return exc.log
    except (InfeasibleGainsError, InfeasibleScenarioError, WorkspaceError) as exc:
        row.update(status="infeasible", message=str(exc))
    except (ScenarioError, ParameterError, EvaluationError) as exc:
        row.update(status="error", message=f"{type(exc).__name__}: {exc}")
    return None


def run_task(task: dict, generated: bool = True, keep_result: bool = False, lanes: tuple | None = None) -> dict:
    """Simulate one task; return its row (``status`` ok, diverged, infeasible or error: never raises
    for a run that the models refuse).  ``keep_result`` adds the :class:`sim.Result` (not JSON).

    ``lanes``: ``(mode, isa)`` to run it through the lane driver (:mod:`.lanes`, one lane; isa None:
    the widest this CPU runs), as :func:`run_batch` does; None: :func:`birthsim.sim.simulate`.
    """
    st = _state(generated)
    lib = st["lib"]
    t0 = time.perf_counter()
    row = _row(task, lib)

    def step():
        sc, p_plant, p_ctl, inp = _setup(task, st, row)
        if lanes is None:
            res = sim.simulate(lib, sc, task["controller"], progress=False, inputs=inp, p_plant=p_plant, p_ctl=p_ctl)
        else:
            row["backend"] = lanes_mod.backend(lib, *lanes)
            res = lanes_mod.simulate(lib, sc, task["controller"], inp, [p_plant], p_ctl, mode=lanes[0],
                                     isa=lanes[1])[0]
            if isinstance(res, DivergenceError):
                raise res
        _summarise(row, lib, sc, res)
        return res

    res = _guarded(row, step)
    row["wall_time_s"] = time.perf_counter() - t0
    if keep_result:
        row["result"] = res
    return row


def run_batch(tasks: list[dict], generated: bool = True, mode: str = "fast", isa: str | None = None) -> list[dict]:
    """Simulate tasks of one scenario variant and controller together in lanes (:mod:`.lanes`);
    return their rows, in order, as :func:`run_task` gives them (``backend`` says lanes, mode and
    instruction set; ``wall_time_s`` is the run's share of the lane calls plus its own metrics)."""
    st = _state(generated)
    lib = st["lib"]
    rows, ready = [], []
    for task in tasks:
        t0 = time.perf_counter()
        row = _row(task, lib)
        row["backend"] = lanes_mod.backend(lib, mode, isa)
        got = _guarded(row, lambda: _setup(task, st, row))         # noqa: B023 (called at once)
        row["wall_time_s"] = time.perf_counter() - t0
        rows.append(row)
        if got is not None:
            ready.append((row, task, got))
    groups = OrderedDict()
    for item in ready:
        groups.setdefault((variant_key(item[1]), item[1]["controller"]), []).append(item)
    for items in groups.values():
        sc, _, p_ctl, inp = items[0][2]
        t0 = time.perf_counter()
        results = lanes_mod.simulate(lib, sc, items[0][1]["controller"], inp, [it[2][1] for it in items], p_ctl,
                                     mode=mode, isa=isa, logs=st.setdefault("log_buffers", lanes_mod.LogBuffers()))
        share = (time.perf_counter() - t0) / len(items)
        for (row, _, _), res in zip(items, results, strict=True):
            t1 = time.perf_counter()

            def step(res=res, row=row, sc=sc):
                if isinstance(res, DivergenceError):
                    raise res
                _summarise(row, lib, sc, res)
                return res

            _guarded(row, step)
            row["wall_time_s"] += share + time.perf_counter() - t1
    return rows
