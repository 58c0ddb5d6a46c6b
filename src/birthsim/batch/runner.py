"""A whole sweep: expand the file into runs, skip those already recorded, execute the rest,
record each as it finishes, rebuild the table and the figures.  Also: reproduce one row.
"""
from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import scenario as scenario_mod, sim
from ..errors import InfeasibleGainsError, InfeasibleScenarioError, ParameterError, ScenarioError, WorkspaceError
from birthsim_codegen.provenance import REPO
from . import engines, lanes as lanes_mod, plots, store, worker
from .progress import Progress
from .spec import Spec, SweepError, expand, iter_tasks, load, run_id, variant_key

log = logging.getLogger(__name__)


@dataclass
class Report:
    """What a call of :func:`run_sweep` did."""
    out: Path
    total: int                  # runs in the sweep
    before: int                 # already recorded when it started
    ran: int = 0                # recorded by this call
    done: int = 0               # recorded now, of the sweep's runs
    status: dict = field(default_factory=dict)      # ok / diverged / error / infeasible -> count (recorded runs)
    stopped: bool = False       # a stop was requested (signal)
    wall_s: float = 0.0
    csv: Path | None = None
    figures: list = field(default_factory=list)
    summary: str = ""

    @property
    def complete(self) -> bool:
        return self.done == self.total


def default_out(spec: Spec) -> Path:
    return REPO / "runs" / "sweeps" / spec.name


INFEASIBLE = (InfeasibleGainsError, InfeasibleScenarioError, WorkspaceError)   # a grid point the robot cannot do


def check_variants(lib, tasks: list[dict]) -> dict:
    """{variant key: why} of the scenario variants the robot or a controller cannot realise (workspace,
    capacity, eq. 64): their runs are recorded ``infeasible`` and the sweep goes on.  A variant that
    is malformed otherwise (an unreadable reference file, ...) refuses the sweep, naming them all.

    The schedule is checked for the controllers each variant runs with: a grid point infeasible
    for one controller only is infeasible for that controller's runs only.
    """
    bad, infeasible, seen = [], {}, {}
    for t in tasks:
        k = variant_key(t)
        seen.setdefault(k, (t, set()))[1].add(t["controller"])
    for k, (t, controllers) in seen.items():
        sc = scenario_mod.validate(t["scenario"], t["source"])
        lv = ", ".join(f"{a} = {v!r}" for a, v in t["levels"].items()) or "the scenario"
        try:
            sim.prepare(lib, sc, sc.p_ctl(), [])
            sim.initial_state(lib, sc, sc.p_plant())
        except INFEASIBLE as exc:
            infeasible.update({(k, c): f"{lv}: {exc}" for c in controllers})
            continue
        except (ScenarioError, ParameterError) as exc:
            bad.append(f"  {lv}: {exc}")
            continue
        for c in sorted(controllers):
            try:
                sim.prepare(lib, sc, sc.p_ctl(), [c])
            except INFEASIBLE as exc:
                infeasible[(k, c)] = f"{lv}: {exc}"
    if bad:
        raise SweepError(f"{len(bad)} scenario variant(s) of the sweep cannot run:\n" + "\n".join(bad))
    return infeasible


def summary_text(spec: Spec, tasks: list[dict], rows: dict) -> str:
    """Per controller: counts by status and quantiles of the run summaries."""
    lines = [f"sweep {spec.name}: {sum(t['id'] in rows for t in tasks)} of {len(tasks)} runs recorded"]
    keys = ("max_abs_err_single_axis", "max_abs_err_xy", "tracking_rms_x_mm", "tracking_rms_y_mm")
    lines.append(f"{'controller':18s} {'ok':>5s} {'stop':>5s} {'div':>5s} {'err':>5s} {'inf':>5s}   "
                 + "  ".join(f"{k + ' (median/p95/max)':>38s}" for k in keys))
    for c in spec.controllers:
        rs = [rows[t["id"]] for t in tasks if t["controller"] == c and t["id"] in rows]
        n = {s: sum(r["status"] == s for r in rs) for s in ("ok", "diverged", "error", "infeasible")}
        cells = []
        for k in keys:
            src = "tracking" if k.startswith("tracking_") else "summary"
            v = [r[src][k] for r in rs if r["status"] == "ok" and r[src].get(k) is not None]
            cells.append(f"{np.median(v):12.3f} {np.percentile(v, 95):12.3f} {max(v):12.3f}" if v else f"{'-':>38s}")
        stop = sum(r["status"] == "ok" and bool(r.get("stop_report")) for r in rs)
        lines.append(f"{c:18s} {n['ok']:5d} {stop:5d} {n['diverged']:5d} {n['error']:5d} {n['infeasible']:5d}   "
                     + "  ".join(cells))
    lines.append("(stiffness errors in %, eq. B.1; tracking rms in mm after the settling window; stop: ok runs at an "
                 "end stop longer than limits.stop_share_max, stop_report in their row; inf: grid points "
                 "the robot or the controller cannot realise, recorded as status 'infeasible' with the reason)")
    return "\n".join(lines)


LEVEL_KEYS = (("summary", "mean_err_single_axis", "bias %"), ("summary", "max_abs_err_single_axis", "worst |e| %"),
              ("summary", "mean_err_rest_single_axis", "bias rest %"),
              ("summary", "max_abs_err_rest_single_axis", "worst rest %"),
              ("tracking", "tracking_rms_x_mm", "rms x mm"), ("tracking", "tracking_rms_y_mm", "rms y mm"))


def level_axes(spec: Spec) -> list[tuple[str, list]]:
    """(name, levels in file order) of every axis a study is read against: the scenarios, then the grids."""
    out = [("scenario", [b[0] for b in spec._bases])] if spec.multi else []
    return out + [(a.name, [a.level(i) for i in range(len(a.values))]) for a in spec.axes]


def level_stats(spec: Spec, tasks: list[dict], rows: dict) -> list[dict]:
    """One record per (axis, level, controller): runs ok/diverged and, over its ok runs, the mean of each
    run's signed single-axis error (the bias), the worst single-axis |error|, both from the rest as well,
    and the mean rms tracking errors (runs without plateaus)."""
    out = []
    for axis, levels in level_axes(spec):
        for lv in levels:
            for c in spec.controllers:
                rs = [rows[t["id"]] for t in tasks if t["controller"] == c and t["id"] in rows
                      and {**t["plant"], **t["levels"]}.get(axis) == lv]
                ok = [r for r in rs if r["status"] == "ok"]
                rec = {"axis": axis, "level": lv, "controller": c, "runs": len(rs), "ok": len(ok),
                       "diverged": sum(r["status"] == "diverged" for r in rs),
                       "infeasible": sum(r["status"] == "infeasible" for r in rs)}
                for src, k, _ in LEVEL_KEYS:
                    v = [r[src][k] for r in ok if r[src].get(k) is not None]
                    agg = max if k.startswith("max") else np.mean
                    rec[k] = float(agg(v)) if v else None
                out.append(rec)
    return out


def level_text(spec: Spec, stats: list[dict]) -> str:
    """The study read against each axis: one block per axis, one line per level and controller."""
    lines = []
    for axis, _ in level_axes(spec):
        lines += ["", f"against {axis}  (over the runs at each level; stiffness eq. B.1 from the reference "
                      f"and from the rest, single-axis plateaus)",
                  f"{'level':28s} {'controller':18s} {'ok':>4s} {'div':>4s} {'inf':>4s} "
                  + " ".join(f"{lab:>12s}" for _, _, lab in LEVEL_KEYS)]
        for rec in (r for r in stats if r["axis"] == axis):
            cells = " ".join(f"{rec[k]:12.3f}" if rec[k] is not None else f"{'-':>12s}" for _, k, _ in LEVEL_KEYS)
            lines.append(f"{str(rec['level'])[:28]:28s} {rec['controller']:18s} {rec['ok']:4d} {rec['diverged']:4d} "
                         f"{rec['infeasible']:4d} " + cells)
    return "\n".join(lines)


class _StopFlag:
    """SIGINT/SIGTERM ask the sweep to stop after the runs in flight; a second one aborts."""

    def __init__(self):
        self.requested = False
        self._old = {}

    def __call__(self) -> bool:
        return self.requested

    def _handle(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        sys.stderr.write(f"\n{signal.Signals(signum).name}: finishing the runs in flight, then stopping "
                         f"(again to abort)\n")

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False


def run_sweep(sweep, out: Path | None = None, *, engine: str = "process", jobs: int | None = None,
              scheduler=None, generated: bool = True, limit: int | None = None, progress: bool = False,
              figures: bool = True, sets: list[str] | None = None, fmt: str = "png",
              lanes: str = "fast") -> Report:
    """Run a sweep (a :class:`Spec` or a sweep file) into ``out`` (default ``runs/sweeps/<name>``).

    Runs already in ``out/results.jsonl`` are skipped; ``limit`` caps the number of runs
    this call executes (the rest are left for the next call).  ``lanes``: ``fast`` or
    ``exact`` runs the runs that share a scenario variant and controller several per call
    (:mod:`.lanes`; ideal sensing only, the others one by one), ``off`` one by one
    (:func:`birthsim.sim.simulate`).  Returns a :class:`Report`.
    """
    if lanes not in (*lanes_mod.MODES, "off"):
        raise SweepError(f"lanes = {lanes!r}; expected one of {', '.join((*lanes_mod.MODES, 'off'))}")
    spec = sweep if isinstance(sweep, Spec) else load(sweep, sets)
    tasks = expand(spec)
    out = Path(out) if out else default_out(spec)
    t0 = time.perf_counter()
    from ..loader import load as load_lib
    lib = load_lib(generated=generated)
    infeasible = check_variants(lib, tasks)
    lib_hash = lib.manifest["content_hash"][:16]
    lane_cfg = (lanes, lanes_mod.n_lanes(lib)) if lanes != "off" and lanes_mod.available(lib) else None
    with store.Store(out) as st:
        done = st.done()
        other = sorted({done[t["id"]].get("library") for t in tasks
                        if t["id"] in done and done[t["id"]].get("library") != lib_hash}, key=str)
        if other:
            # one table, one build: a resumed sweep never mixes rows of two libraries
            raise SweepError(f"{out}: recorded runs were computed with library build(s) {', '.join(map(str, other))}, "
                             f"this one is {lib_hash}; write to another --out folder, or delete "
                             f"{out / store.RESULTS} to recompute")
        pending = [t for t in tasks if t["id"] not in done]
        if limit is not None:
            pending = pending[:max(0, limit)]
        rep = Report(out, len(tasks), len(tasks) - len([t for t in tasks if t["id"] not in done]))
        if spec.text:
            (out / "sweep.toml").write_text(spec.text)
        bar = Progress(f"sweep {spec.name}", len(pending), rep.before, enabled=progress)

        def on_row(row):
            row.pop("result", None)
            st.append(row)
            rep.ran += 1
            bar.update(row)

        runnable = []
        for t in pending:               # infeasible grid points: recorded with the reason, not simulated
            why = infeasible.get((variant_key(t), t["controller"]))
            if why is None:
                runnable.append(t)
            else:
                on_row(worker.infeasible_row(t, why, lib))

        with _StopFlag() as stop:
            try:
                engines.execute(runnable, on_row, engine, jobs=jobs, scheduler=scheduler, generated=generated,
                                stop=stop, lanes=lane_cfg)
            finally:
                bar.close()
                rep.stopped = stop.requested
        rows = st.done()
    ids = {t["id"] for t in tasks}
    rep.done = sum(1 for i in rows if i in ids)
    for t in tasks:
        if t["id"] in rows:
            s = rows[t["id"]]["status"]
            rep.status[s] = rep.status.get(s, 0) + 1
    rep.csv = out / store.TABLE
    store.write_csv(rep.csv, tasks, rows, spec.columns)
    mine = [rows[t["id"]] for t in tasks if t["id"] in rows]
    stats = level_stats(spec, tasks, rows)
    if figures:
        varied = [n for n in spec.plant_names if n not in spec.fixed]
        units = plots.axis_units(spec)
        rep.figures = plots.write_all(mine, varied, out, spec.name, fmt, level_axes(spec), units)
        if level_axes(spec):
            rep.figures.append(plots.by_level(stats, level_axes(spec), spec.controllers, out / f"by_level.{fmt}",
                                              spec.name, units))
    rep.summary = summary_text(spec, tasks, rows) + (level_text(spec, stats) if level_axes(spec) else "")
    store.write_records(out / "by_level.csv", stats)
    (out / "summary.txt").write_text(rep.summary + "\n")
    rep.wall_s = time.perf_counter() - t0
    return rep


# --------------------------------------------------------------------------- one row again

def find_row(out: Path, run: str, spec: Spec | None = None) -> dict:
    """The recorded row of a run id (a unique prefix will do), or, if not recorded yet, its
    task from the sweep (as a row without results)."""
    rows = store.read(Path(out) / store.RESULTS)
    hits = [i for i in rows if i.startswith(run)]
    if len(hits) == 1:
        return rows[hits[0]]
    if len(hits) > 1:
        raise SweepError(f"run id {run!r} is ambiguous: {', '.join(sorted(hits)[:5])} ...")
    if spec is not None:
        tasks = [t for t in iter_tasks(spec) if t["id"].startswith(run)]
        if len(tasks) == 1:
            return {"id": tasks[0]["id"], "task": tasks[0], "status": None}
    raise SweepError(f"run id {run!r} is not in {Path(out) / store.RESULTS}" + (" nor in the sweep" if spec else ""))


COMPARED = ("status", "summary", "tracking", "errors", "stiffness", "transients", "limits", "stop_report",
            "track_report")


def rerun(row: dict, generated: bool = True) -> tuple[dict, list[str]]:
    """Simulate a recorded row's task again; return (new row with its ``result``, differences).

    The task holds the resolved scenario tables, the controller, the plant values and the
    seed, so the row alone reproduces the run; ``differences`` is empty when every metric
    is bit-identical to the record.  A row computed in lanes (its ``backend``,
    :func:`.lanes.backend`) is simulated again in lanes, with its mode and instruction set.
    """
    task = row["task"]
    rid = run_id(task["scenario"], task["controller"], task["plant"], task["seed"])
    if rid != task["id"]:
        raise SweepError(f"run {task['id']}: its task hashes to {rid}: the record was edited")
    new = worker.run_task(task, generated, keep_result=True, lanes=lanes_mod.parse_backend(row.get("backend")))
    diffs = []
    if row.get("status") is not None:
        for k in COMPARED:
            if row.get(k) != worker._clean(new.get(k)):
                diffs.append(f"{k}: recorded {row.get(k)!r}, now {new.get(k)!r}")
    return new, diffs
