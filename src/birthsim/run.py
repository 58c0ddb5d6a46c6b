"""``python -m birthsim.run``: simulate the paper's scenarios, write tables, figures and logs.

With no ``--scenario``, runs ``tracking`` (section 7.1) and ``disturbance`` (section 7.2)
for every controller of the table and prints the tracking table and Table 4 next to the paper's
values (the paper's two designs; the full-model controller has none).

Outputs in ``--out`` (default ``runs/paper`` for the default job, else
``runs/<scenario>[+<scenario>...][_<controller>]``):

- ``summary.json``: per controller ``tracking`` (rms/max Cartesian errors in mm after the
  settling window, rms pneumatic stiffness errors in N/m), ``stiffness`` (one entry per
  disturbance plateau, eq. B.1), ``sim_time_s`` and ``wall_time_s``; per scenario and
  controller also ``valve_maps`` (the plant's and the controller's map: file, sha256, grid);
  controller (``scenarios``) also ``transients``: overshoot, 2 % settling time, rise time and
  steady-state error per plateau and per reference step (defined in :mod:`birthsim.transients`);
  ``units``: every key's unit (:mod:`birthsim.outputs`, ``docs/outputs.md``);
- ``tables.txt``: the printed tables (tracking errors per scenario without forces; Table 4
  per controller and damping set, entries marked when their plateau had not settled; the
  transients per plateau and per reference step);
- ``fig8_<scenario>.png`` (tracking-like scenarios) and ``fig9_<scenario>.png``
  (scenarios with forces), ``pneumatics_<scenario>.png`` (pressures, voltages, flows);
  ``--format svg|pdf`` for other formats;
- ``<scenario>_<controller>.npz``: the log, every ``--log-every`` period in ``--log-dtype``
  (see :func:`birthsim.logio.save`); ``.mat`` as well with ``--mat``.

Valve maps: ``--plant-valve-map FILE`` and ``--ctl-valve-map FILE`` (paths relative to the
current folder) set the scenario's ``[valves]`` ``plant`` and ``controller``: the plant's
valves and the map the controllers invert, apart; the default is the synthesized map.
A map is run-time data: no regeneration (``docs/valve_maps.md``).

Exit status: 0 ok, 2 bad input (scenario, parameters, infeasible schedule, workspace,
valve map), 3 a run diverged (its log up to the divergence is still written).  A run that
spent more than ``limits.stop_share_max`` of its time with a piston on an end stop finished:
its status stays ``ok`` and the exit status 0, and it is reported beside ``ok`` -- its
``stop_report`` in ``summary.json``, the limits table of ``tables.txt`` and the printed line
("ok, AT END STOP: ...") -- with the time at each stop and the time each valve saturated
(``limits``); its disturbance plateaus with contact are marked (E) in Table 4, and those during which
a valve saturated for more than ``limits.sat_share_max`` of the window (S).  Scripts that
must not accept such a run read ``stop_report``.  Likewise a run without external force whose rms
error after the settling window is above ``limits.track_rms_max`` on x or y (10 mm by default) finished:
status ``ok``, exit status 0, reported beside ``ok`` ("ok, NOT TRACKING: rms x ... mm > ...") in the printed
line and ``summary.json``'s ``track_report`` (and the sweep rows'); scripts that must not accept it read
``track_report``.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

from birthsim_models import controller_table

from . import (inputs, logio, metrics, outputs, paper_report, record, scenario as scenario_mod, sensing, settings, sim,
               transients)
from .errors import (DivergenceError, InfeasibleGainsError, OutputError, ParameterError, ScenarioError, WorkspaceError,
                     output_dir)
from .loader import StaleLibraryError, load
from birthsim_codegen.provenance import REPO

DEFAULT_SCENARIOS = ("tracking", "disturbance")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m birthsim.run", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--generated", action="store_true",
                    help="run through the compiled library (fast); without it, through CasADi")
    ap.add_argument("--scenario", action="append", metavar="NAME|PATH",
                    help="scenario name in scenarios/ or a TOML path (repeatable; default: tracking and disturbance)")
    ap.add_argument("--controller", choices=(*controller_table.NAMES, "all"), default="all",
                    help="one controller of the table, or all of them side by side (default)")
    ap.add_argument("--out", type=Path, help="output folder (default: runs/paper or runs/<scenario>)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scenario entry, e.g. --set duration=20 --set force.F_x=-40 "
                         "--set params.M=2.5 (plant) --set ctl_params.C3=200 (controller)")
    ap.add_argument("--sensors", choices=sensing.MODES, default=None,
                    help="what the controllers see: ideal (the exact state, the paper's simulations; the scenarios' "
                         "default) or rig (the rig's sensors and the loop's estimator, scenario table [sensors]); "
                         "short for --set sensors.mode=...")
    ap.add_argument("--integrator", choices=scenario_mod.INTEGRATORS, default=None,
                    help="the plant's integrator: rk4 (classical RK4 at scenario.dt_plant, 0.1 ms; the scenarios' "
                         "default, every published number) or imex (linearly implicit, one step per 1 ms control "
                         "period, docs/integrators.md; refused where it is not accepted); short for "
                         "--set sim.integrator=...")
    ap.add_argument("--plant-valve-map", type=Path, metavar="FILE",
                    help="valve map of the plant's valves (default: the scenario's [valves] plant, else the "
                         "synthesized map); short for --set valves.plant=ABSOLUTE_PATH")
    ap.add_argument("--ctl-valve-map", type=Path, metavar="FILE",
                    help="valve map the controllers invert (default: the scenario's [valves] controller, else the "
                         "synthesized map); short for --set valves.controller=ABSOLUTE_PATH")
    ap.add_argument("--mat", action="store_true", help="also write the logs as MATLAB .mat files")
    ap.add_argument("--log-every", default=str(logio.LOG_EVERY), metavar="N",
                    help=f"log every N-th control period (default {logio.LOG_EVERY}; 1: all; tables and figures "
                         f"always use every period)")
    ap.add_argument("--log-dtype", default=logio.LOG_DTYPE, metavar="|".join(logio.LOG_DTYPES),
                    help=f"floating type of the logged signals (default {logio.LOG_DTYPE}; t is always float64)")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("--format", default="png", metavar="|".join(paper_report.FORMATS),
                    help="file format of the figures (default png)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar, no tables on stdout")
    ap.add_argument("--rerun", type=Path, metavar="SUMMARY",
                    help="rerun what a summary.json recorded (its scenarios after their overrides, its controllers) "
                         "and compare: exit 0 if every metric and log is identical, 1 if not")
    return ap


def default_out(names, args) -> Path:
    """runs/paper for the default job; otherwise a folder named by the scenarios and the
    controller, so that a partial run never overwrites the default job's outputs."""
    tag = f"_{args.sensors}_sensors" if args.sensors == "rig" else ""
    tag += f"_{args.integrator}" if args.integrator == "imex" else ""
    tag += "".join(f"_{who}-{path.stem}" for who, path in (("plant", args.plant_valve_map),
                                                            ("ctl", args.ctl_valve_map)) if path)
    if not args.scenario and args.controller == "all":
        return REPO / "runs" / f"paper{tag}"
    stem = "+".join(Path(n).stem for n in names)
    return REPO / "runs" / ((stem if args.controller == "all" else f"{stem}_{args.controller}") + tag)


def summarize(lib, results_by_scenario: dict) -> dict:
    """summary.json content: per controller, tracking from the first scenario without forces,
    stiffness from the first scenario with disturbance plateaus."""
    summary = {c: None for c in sim.CONTROLLERS}
    details = {}
    for name, results in results_by_scenario.items():
        details[name] = {}
        for ctl, r in results.items():
            lim = metrics.limits(r)
            entry = {"sensors": r.scenario.sensors.mode, "valve_maps": r.valve_maps,
                     "tracking": metrics.tracking(lib, r), "stiffness": metrics.stiffness(r),
                     "transients": transients.of(lib, r),
                     "sim_time_s": r.n * r.scenario.dt_control, "wall_time_s": r.wall_time_s,
                     "status": r.status, "stop_report": lim.pop("stop_report"),
                     "track_report": lim.pop("track_report"), "limits": lim,
                     "warnings": list(r.warnings)}
            details[name][ctl] = entry
            s = summary[ctl] or {"tracking": None, "stiffness": None, "stop_report": None, "sim_time_s": 0.0,
                                 "wall_time_s": 0.0, "track_report": None}
            if entry["stop_report"] and not s["stop_report"]:
                s["stop_report"] = f"{name}: {entry['stop_report']}"
            if entry["track_report"] and not s["track_report"]:
                s["track_report"] = f"{name}: {entry['track_report']}"
            if s["tracking"] is None and not r.inputs.plateaus:
                s["tracking"] = entry["tracking"]
            if s["stiffness"] is None and r.inputs.plateaus:
                s["stiffness"] = entry["stiffness"]
            s["sim_time_s"] += entry["sim_time_s"]
            s["wall_time_s"] += entry["wall_time_s"]
            summary[ctl] = s
    summary["scenarios"] = details
    return summary


def rerun(path: Path, generated: bool = True) -> int:
    """Rerun the scenarios and controllers a ``summary.json`` recorded; compare metrics and logs bit for bit."""
    try:
        summary = json.loads(inputs.read_text(path, inputs.SUMMARY_MAX))      # a regular file, capped, text
        records = summary["provenance"]
    except inputs.InputFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"error: {path}: not a summary.json with a provenance record ({type(exc).__name__}: {exc})",
              file=sys.stderr)
        return 2
    lib = load(generated=generated)
    diffs, n = [], 0
    for name, rec in records.items():
        try:
            sc = record.scenario_of(rec)
        except ScenarioError as exc:
            print(f"error: {path}: scenario {name!r}: {exc}", file=sys.stderr)
            return 2
        if rec["library"]["content_hash"] != lib.manifest["content_hash"]:
            print(f"note: recorded with library {rec['library']['content_hash'][:16]}, now "
                  f"{lib.manifest['content_hash'][:16]}: numbers may differ")
        for ctl, entry in summary["scenarios"][name].items():
            n += 1
            try:
                r = sim.simulate(lib, sc, ctl, progress=False)
            except DivergenceError as exc:             # a recorded failure must fail again, the same way
                if entry.get("status", "ok") == "ok" or entry.get("message") != str(exc):
                    diffs.append(f"{name} / {ctl}: now {exc}")
                continue
            if entry.get("status", "ok") != "ok":
                diffs.append(f"{name} / {ctl}: recorded {entry['status']}, now ok")
                continue
            new = {"tracking": metrics.tracking(lib, r), "stiffness": metrics.stiffness(r)}
            for k in new:
                if json.loads(json.dumps(new[k])) != entry[k]:
                    diffs.append(f"{name} / {ctl}: {k} differs")
            log = Path(path).parent / f"{name}_{ctl}.npz"
            if log.exists():
                try:
                    old, meta = logio.load(log)
                except inputs.InputFileError as exc:
                    print(f"error: {exc}", file=sys.stderr)
                    return 2
                cur = logio.sample(logio.columns_of(lib, r), meta.get("log_every", 1),
                                   meta.get("dtype", {}).get("other", "float64"))
                bad = [c for c in old if c in cur and not np.array_equal(old[c], cur[c])]
                if bad:
                    diffs.append(f"{name} / {ctl}: log columns differ: {', '.join(bad[:5])}")
    if diffs:
        print("rerun DIFFERS:\n  " + "\n  ".join(diffs))
        return 1
    print(f"rerun of {path}: {n} run(s) reproduced bit for bit (metrics and logs)")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.rerun:
        return rerun(args.rerun, args.generated)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    names = args.scenario or list(DEFAULT_SCENARIOS)
    controllers = controller_table.select(args.controller)
    out = args.out or default_out(names, args)
    try:
        log_opts = {"every": logio.check_log_every(args.log_every), "dtype": logio.check_log_dtype(args.log_dtype)}
        paper_report.check_format(args.format)
        lib = load(generated=args.generated)
        sets = [*args.set, *([f'sensors.mode="{args.sensors}"'] if args.sensors else []),
                *([f'sim.integrator="{args.integrator}"'] if args.integrator else []),
                *(f"valves.{key}={settings.toml_value(str(path.resolve()))}"
                  for key, path in (("plant", args.plant_valve_map), ("controller", args.ctl_valve_map)) if path)]
        scenarios = [scenario_mod.load(n, sets) for n in names]
        prepared = {}
        for sc in scenarios:                      # refuse bad input before simulating anything
            prepared[sc.name] = sim.prepare(lib, sc, sc.p_ctl(), controllers)
            sim.initial_state(lib, sc, sc.p_plant())
        output_dir(out)
    except (ScenarioError, ParameterError, InfeasibleGainsError, WorkspaceError, StaleLibraryError, OutputError,
            logio.LogSettingError, paper_report.FigureFormatError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    results: dict = {}
    failed: dict = {}                               # scenario -> controller -> status, message, sim_time_s
    status = 0
    records = {sc.name: record.run_record(lib, sc, argv) for sc in scenarios}
    for sc in scenarios:
        results[sc.name] = {}
        for ctl in controllers:
            try:
                r = sim.simulate(lib, sc, ctl, progress=not args.quiet, inputs=prepared[sc.name])
            except DivergenceError as exc:
                print(f"error: {exc}", file=sys.stderr)
                r = exc.log
                status = 3
                failed.setdefault(sc.name, {})[ctl] = {"status": r.status, "message": str(exc), "sim_time_s": exc.t}
                logio.save(out / f"{sc.name}_{ctl}.npz", lib, r, mat=args.mat, record=records[sc.name], **log_opts)
                continue
            results[sc.name][ctl] = r
            logio.save(out / f"{sc.name}_{ctl}.npz", lib, r, mat=args.mat, record=records[sc.name], **log_opts)
    summary = summarize(lib, {k: v for k, v in results.items() if v})
    for name, runs in failed.items():           # a run that did not finish: its status and why, not a silent gap
        summary["scenarios"].setdefault(name, {}).update(runs)
    summary["provenance"] = {sc.name: records[sc.name] for sc in scenarios if results.get(sc.name) or sc.name in failed}
    summary["units"] = outputs.units()          # nested as a controller's entry (docs/outputs.md)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    text = "".join(paper_report.tracking_table(summary["scenarios"][name], name, sc.settle) + "\n"
                   for name, sc in ((sc.name, sc) for sc in scenarios)
                   if name in summary["scenarios"] and not prepared[name].plateaus)
    dist = [sc for sc in scenarios if prepared[sc.name].plateaus]
    text += paper_report.table4(summary, with_paper=bool(dist) and record.is_paper(dist[0])) + "\n"
    text += "".join(transients.table(summary["scenarios"][sc.name], sc.name) + "\n"
                    for sc in scenarios if sc.name in summary["scenarios"])
    text += "".join(paper_report.limits_table(summary["scenarios"][sc.name], sc.name) + "\n"
                    for sc in scenarios if sc.name in summary["scenarios"])
    for name, runs in failed.items():
        text += "".join(f"\n{name} / {ctl}: did not finish ({e['status']} at t = {e['sim_time_s']:.4f} s): its rows "
                        f"are missing above; summary.json has the message\n" for ctl, e in runs.items())
    rig = sorted(sc.name for sc in scenarios if sc.sensors.mode != "ideal")
    if rig:      # the paper's simulations gave their controllers the exact state
        text = (f"Sensing: rig ({', '.join(rig)}): the controllers saw the rig's sensors through the "
                f"{scenarios[0].sensors.estimator.kind} estimator, not the exact state the paper's simulations "
                f"used.\n\n") + text
    (out / "tables.txt").write_text(text)
    if not args.no_figures:
        for name, res in results.items():
            if not res:
                continue
            first = next(iter(res.values()))
            (paper_report.figure9 if first.inputs.plateaus else paper_report.figure8)(
                lib, res, out / f"fig{'9' if first.inputs.plateaus else '8'}_{name}.{args.format}")
            paper_report.pneumatics(lib, res, out / f"pneumatics_{name}.{args.format}")
    if not args.quiet:
        print(text)
        for name, res in summary["scenarios"].items():
            for ctl, e in res.items():
                if "wall_time_s" not in e:          # did not finish: its status and message are above
                    print(f"{name:12s} {ctl:12s} {e.get('status')} at t = {e.get('sim_time_s', 0.0):.4f} s")
                    continue
                print(f"{name:12s} {ctl:12s} simulated {e['sim_time_s']:.1f} s in {e['wall_time_s']:.2f} s "
                      f"({e['sim_time_s'] / max(e['wall_time_s'], 1e-9):.0f}x real time, "
                      f"{'compiled' if lib.generated else 'CasADi'}): {e.get('status', 'ok')}"
                      + (f", AT END STOP: {e['stop_report']}" if e.get("stop_report") else "")
                      + (f", NOT TRACKING: {e['track_report']}" if e.get("track_report") else ""))
        print(f"\nwrote {out}")
    return status


if __name__ == "__main__":
    sys.exit(main())
