"""``python -m birthsim.sweep``: batch runs of a scenario over plant-parameter variations and controller grids.

A sweep file (TOML, format in :mod:`birthsim.batch.spec`; examples in ``sweeps/``) names
the scenario, the plant parameters to vary (grids, or distributions with a seed: they go
into the plant only, the controller keeps its nominal model) and the controller settings
to grid (schedule entries K_cl, B_cl1, B_cl2, ...).  Every run is simulated with the
compiled library and summarised by the closed-loop stiffness errors of Table 4 (eq. B.1,
per plateau and axis) and the tracking errors.

Outputs in ``--out`` (default ``runs/sweeps/<sweep name>``):

- ``results.jsonl``: the record, one JSON line per finished run (its task: scenario
  tables, controller, plant values, seed; its status and metrics; the library hash),
  appended and fsynced as each run finishes;
- ``results.csv``: one row per run, in sweep order: run, id, seed, sample, controller,
  the varied values, status (``ok``, ``diverged``, ``error``, or ``infeasible``: a grid point
  the robot or the controller cannot realise, outside the workspace, beyond the valves'
  capacity or eq. (64), not simulated, every violated bound in its message), the summary
  (max/mean |error| over single-axis and two-axis plateaus), ``tracking_*``,
  ``pNN_<direction>_err_<axis>_pct`` per plateau, the transients
  (``pNN_<direction>_<axis>_{overshoot_pct, rise_s, settling_s, ss_err_mm}`` per plateau,
  ``sNN_<signal>_...`` per reference step, ``max_plateau_overshoot_pct``, ...:
  :mod:`birthsim.transients`), message;
- ``stiffness_errors.png``, ``summary_hist.png``, ``sensitivity.png`` (``tracking_hist.png``
  for a scenario without disturbance plateaus), ``by_level.png`` (each grid axis),
  ``grid_map.png`` (two grid axes), ``--format svg|pdf`` for other formats (see
  :mod:`birthsim.batch.plots`); ``summary.txt``;
  ``sweep.toml`` (the sweep file as run).

Runs in lanes (``--lanes fast``, the default): the runs of one scenario variant and
controller with ideal sensing go 8 per foreign call through the lane driver
(:mod:`birthsim.batch.lanes`, AVX-512/AVX2/SSE2 chosen by the CPU); ``--lanes exact`` gives
every run bit for bit as one by one, ``fast`` (vector math library) to rounding; each row's
``backend`` says which computed it, and ``--rerun`` reproduces it the same way.

Progress: a bar on stderr on a terminal; elsewhere (a log file, CI) a line every
``batch.progress.EVERY_RUNS`` (50) runs; ``--quiet`` for none.  ``--list`` prints each run
as it is made.  A sweep of more than ``batch.spec.RUNS_MAX`` (100,000) runs is refused before
any is made.

Resuming: run the same command again; recorded runs (by id, a hash of the run's
settings) are skipped.  Ctrl-C (or SIGTERM) stops after the runs in flight; a second
Ctrl-C aborts (the record stays valid).  ``--rerun ID`` simulates one recorded row again
and checks that its metrics are reproduced bit for bit.

Exit status: 0 done (or ``--limit`` reached), 1 a rerun differs or the engine failed,
2 bad input (a malformed sweep file, scenario or parameters; an infeasible grid point is a
row, not an error), 130 stopped by a signal before the end (run again to resume).
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

from . import logio
from .paper_report import FigureFormatError, check_format
from .errors import InfeasibleGainsError, OutputError, ParameterError, ScenarioError, WorkspaceError, output_dir
from .loader import StaleLibraryError
from .scenario import INTEGRATORS
from .batch import engines, progress, runner, spec as spec_mod, store
from .batch.spec import SweepError

JOBS_MAX = 256   # worker processes: each loads the library and holds a run's log; beyond is a typo  [own]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m birthsim.sweep", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sweep", metavar="SWEEP", help="sweep file (TOML) or a name in sweeps/")
    ap.add_argument("--out", type=Path, help="output folder (default: runs/sweeps/<sweep name>)")
    ap.add_argument("--engine", choices=engines.ENGINES, default="process",
                    help="serial: this process; process (default): the local cores; dask: a Dask cluster")
    ap.add_argument("--jobs", type=int, metavar="N",
                    help=f"worker processes (process engine, dask LocalCluster; default: the usable cores, "
                         f"{engines.default_jobs()} here)")
    ap.add_argument("--scheduler", metavar="ADDRESS",
                    help="dask scheduler address, e.g. tcp://10.0.0.5:8786 (default: a LocalCluster)")
    ap.add_argument("--limit", type=int, metavar="N", help="run at most N of the pending runs, then stop")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override added to sweep.set (changes the run ids)")
    ap.add_argument("--integrator", choices=INTEGRATORS, default=None,
                    help="the plant's integrator, rk4 (default) or imex (docs/integrators.md); short for "
                         "--set sim.integrator=... (changes the run ids)")
    ap.add_argument("--progress", action="store_true",
                    help=f"progress on stderr (the default: a bar on a terminal, elsewhere a line every "
                         f"{progress.EVERY_RUNS} runs; the flag is kept for older scripts)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar, no summary on stdout")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("--format", default="png", metavar="png|svg|pdf", help="file format of the figures (default png)")
    ap.add_argument("--lanes", choices=("fast", "exact", "off"), default="fast",
                    help="runs of one scenario variant and controller several per call in the lane driver "
                         "(ideal sensing): fast (default) with the vector math library, exact bit for bit "
                         "the one-by-one runs, off: one by one")
    ap.add_argument("--casadi", action="store_true",
                    help="evaluate through CasADi instead of the compiled library (slow)")
    ap.add_argument("--list", action="store_true", help="list the runs (id, controller, values, recorded?) and exit")
    ap.add_argument("--rerun", metavar="ID",
                    help="simulate one run again (id or unique prefix) and compare with its row")
    ap.add_argument("--save-log", type=Path, metavar="PATH.npz", help="with --rerun: write the run's full log")
    return ap


def _list(sp, out: Path) -> int:
    """Print the runs as they are made (streamed: a large sweep's list is never held in memory)."""
    done = store.read(out / store.RESULTS)
    cols = sp.columns
    print("\t".join(["run", "id", "seed", "controller"] + cols + ["recorded"]), flush=True)
    n = recorded = 0
    try:
        for i, t in enumerate(spec_mod.iter_tasks(sp)):
            vals = {**t["plant"], **t["levels"]}
            print("\t".join(str(x) for x in [i, t["id"], t["seed"], t["controller"]] + [vals[c] for c in cols]
                            + [done[t["id"]]["status"] if t["id"] in done else "-"]))
            n, recorded = n + 1, recorded + (t["id"] in done)
    except BrokenPipeError:             # the reader has what it wanted (| head): not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    print(f"{n} runs, {recorded} recorded in {out}", file=sys.stderr)
    return 0


def _rerun(sp, out: Path, args) -> int:
    row = runner.find_row(out, args.rerun, sp)
    new, diffs = runner.rerun(row, generated=not args.casadi)
    t = row["task"]
    vals = ", ".join(f"{k} = {v!r}" for k, v in {**t["plant"], **t["levels"]}.items())
    print(f"run {t['id']}: {t['controller']}, seed {t['seed']}, {vals or 'nominal'}: status {new['status']}")
    if new.get("summary"):
        print("  " + ", ".join(f"{k} = {v:.4f}" for k, v in new["summary"].items() if v is not None))
    if new.get("result") is not None and args.save_log:
        from .loader import load
        logio.save(args.save_log, load(generated=not args.casadi), new["result"], every=1, dtype="float64")
        print(f"  log written to {args.save_log}")
    if row.get("status") is None:
        print("  (not recorded yet: nothing to compare)")
        return 0
    if row.get("library") != new["library"]:
        print(f"  note: recorded with library {row.get('library')}, now {new['library']}")
    if diffs:
        print("  DIFFERS from its row:\n    " + "\n    ".join(diffs))
        return 1
    print("  reproduced: every metric is identical to the recorded row")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.save_log and not args.rerun:
        print("error: --save-log goes with --rerun", file=sys.stderr)
        return 2
    if args.scheduler and args.engine != "dask":
        print("error: --scheduler goes with --engine dask", file=sys.stderr)
        return 2
    if args.jobs is not None and not 1 <= args.jobs <= JOBS_MAX:
        print(f"error: --jobs {args.jobs} is outside [1, {JOBS_MAX}]", file=sys.stderr)
        return 2
    if args.limit is not None and args.limit < 0:
        print(f"error: --limit {args.limit} is outside [0, inf)", file=sys.stderr)
        return 2
    try:
        check_format(args.format)
        sets = [*args.set, *([f'sim.integrator="{args.integrator}"'] if args.integrator else [])]
        sp = spec_mod.load(args.sweep, sets)
        out = args.out or runner.default_out(sp)
        if not args.list:
            output_dir(out)
        if args.list:
            return _list(sp, out)
        if args.rerun:
            return _rerun(sp, out, args)
        rep = runner.run_sweep(sp, out, engine=args.engine, jobs=args.jobs, scheduler=args.scheduler,
                               generated=not args.casadi, limit=args.limit,
                               progress=not args.quiet,
                               figures=not args.no_figures, fmt=args.format, lanes=args.lanes)
    except (SweepError, ScenarioError, ParameterError, InfeasibleGainsError, WorkspaceError,
            StaleLibraryError, OutputError, FigureFormatError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (store.StoreBusyError, engines.WorkerDied) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("aborted: the recorded runs are kept; run again to resume (and to rebuild the table)",
              file=sys.stderr)
        return 130
    if not args.quiet:
        print(rep.summary)
        left = rep.total - rep.done
        print(f"\n{rep.ran} run(s) in {rep.wall_s:.1f} s ({args.engine}); {rep.done} of {rep.total} recorded"
              + (f", {left} left: run again to continue" if left else "") + f"\nwrote {rep.out}")
    if rep.stopped and not rep.complete:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
