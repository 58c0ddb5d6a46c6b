"""``python -m birthsim.table5``: the paper's experiment of section 8.2 replayed, Table 5 beside the paper's.

The experiment (s8.2, Tables 5, B.6, B.7): a constant reference, disturbance forces applied
*by hand* through a force sensor, one axis at a time, five trials per controller at
different reference positions, K_clx = K_cly in {1000, 2000, 3000} N/m.  Stiffness by
eq. (B.1); Table 5 gives, over the five trials, the mean measured stiffness, the mean error
and the standard deviation of the stiffness.

The replay (``scenarios/hand.toml``): the plant with LuGre friction (stick-slip, NOTES 6),
the controllers seeing the rig's sensors through the loop's estimator (NOTES 3), pushes
ramped, held and released, noisy and with a component on the other axis from grabbing
the sensor (scenario.HandForce).  What the paper does not give is chosen here and said:

- **forces**: each trial's push is the paper's mean force of that trial, controller and
  stiffness (Tables B.6, B.7) times :data:`FORCE_SCALE`: the paper's pushes (up to 227 N,
  129 mm) do not fit the workspace of Table 3's geometry (about 0.20-0.44 m in x and
  -0.06-0.06 m in y at the heights used, computed with the IKM), so they are scaled to keep
  the largest displacement, at 1000 N/m, near 55 mm on x and 42 mm on y;
- **positions**: :data:`POSITIONS`, five references spread over the middle of that
  workspace (the paper says only "different position references");
- **noise**: every trial has its own seed (sensors and hand).

Displacements are measured from the rest before each push (eq. B.1 as its text reads:
"the displacement of the end-effector due to the disturbance"); the tables give those
measured from the reference as well.  Output: ``runs/table5/`` (table5.txt, table5.json).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from birthsim_models import controller_table

from . import metrics, scenario as scenario_mod, sim
from .errors import DivergenceError, InfeasibleGainsError, ScenarioError, WorkspaceError
from .loader import StaleLibraryError, load

STIFFNESSES = (1000.0, 2000.0, 3000.0)            # N/m, paper Table 5
# [own] scale of the paper's pushes to Table 3's workspace (module docstring)
FORCE_SCALE = {"x": 0.35, "y": 0.5}
# [own] five reference positions (x_c, y_c) in m, inside the workspace with room for the pushes
POSITIONS = ((0.28, 0.02), (0.30, 0.0), (0.32, 0.01), (0.29, -0.01), (0.31, 0.015))

# The paper's mean forces per trial (rows) and stiffness (columns 1000, 2000, 3000 N/m), N:
# Table B.6 (backstepping) and Table B.7 (impedance).
PAPER_FORCES = {
    "backstepping": {
        "x": ((128.1, 108.0, 136.0), (66.5, 114.3, 92.4), (97.0, 95.7, 126.6), (134.0, 125.2, 129.3),
              (45.7, 91.0, 105.8)),
        "y": ((-56.8, -68.2, -74.4), (-63.5, -79.3, -77.2), (-71.4, -73.1, -76.8), (-63.1, -60.8, -74.3),
              (-62.2, -63.0, -67.6))},
    "impedance": {
        "x": ((151.4, 181.3, 185.3), (154.2, 169.5, 227.3), (100.0, 108.9, 119.9), (98.4, 102.8, 160.2),
              (116.1, 147.2, 142.9)),
        "y": ((-75.1, -64.4, -84.4), (-65.0, -79.6, -83.6), (-65.1, -68.3, -64.1), (-41.8, -58.0, -64.4),
              (-56.8, -51.9, -55.3))},
}
# The paper's Table 5: per controller and axis, per stiffness (1000, 2000, 3000 N/m):
# mean measured K (N/m), mean error (%), standard deviation of K over the trials (N/m).
PAPER_TABLE5 = {
    "backstepping": {"x": {"K": (851, 1748, 2444), "err": (-14.9, -12.6, -18.5), "sigma": (255.7, 245.2, 347.7)},
                     "y": {"K": (911, 1764, 2568), "err": (-8.9, -11.8, -14.4), "sigma": (75.1, 160.8, 378.5)}},
    "impedance": {"x": {"K": (1002, 1835, 2921), "err": (0.2, -8.2, -2.6), "sigma": (234.7, 494.3, 847.8)},
                  "y": {"K": (997, 1787, 2885), "err": (-0.3, -10.6, -3.8), "sigma": (182.0, 307.9, 1173.8)}},
}


def trial_sets(controller: str, trial: int, K: float) -> list[str]:
    """The scenario overrides of one trial (0-based) of one controller at stiffness K."""
    x, y = POSITIONS[trial]
    k = STIFFNESSES.index(K)
    forces = PAPER_FORCES.get(controller, PAPER_FORCES["backstepping"])   # a new controller: backstepping's pushes
    return [f"reference.x={x}", f"reference.y={y}", f"initial.x_c={x}", f"initial.y_c={y}",
            f"schedule.K_clx={K}", f"schedule.K_cly={K}",
            f"force.F_x={forces['x'][trial][k] * FORCE_SCALE['x']:.4f}",
            f"force.F_y={forces['y'][trial][k] * FORCE_SCALE['y']:.4f}", f"scenario.seed={trial + 1}"]


def run(lib, controllers, sets=(), progress=False, prepared=None) -> dict:
    """{controller: {axis: {K: [per-trial entries]}}}: every trial of the replay.

    ``prepared``: {(controller, position index, K): the trial's :func:`birthsim.sim.prepare`}, the
    checks already made before the replay (their warnings are logged once, there)."""
    prepared = prepared or {}
    out = {}
    for c in controllers:
        out[c] = {"x": {K: [] for K in STIFFNESSES}, "y": {K: [] for K in STIFFNESSES}}
        for K in STIFFNESSES:
            for j in range(len(POSITIONS)):
                sc = scenario_mod.load("hand", [*trial_sets(c, j, K), *sets])
                try:
                    r = sim.simulate(lib, sc, c, progress=progress, inputs=prepared.get((c, j, K)))
                    status = "ok"
                except DivergenceError as exc:
                    r, status = exc.log, "diverged"
                for e in metrics.stiffness(r) if status == "ok" else []:
                    a = e["direction"]
                    out[c][a][K].append({"trial": j + 1, "position": POSITIONS[j], "F": e[f"F_{a}"],
                                         "K_rest": e[f"K_rest_{a}"], "err_rest_pct": e[f"err_rest_{a}_pct"],
                                         "K_ref": e[f"K_meas_{a}"], "err_ref_pct": e[f"err_{a}_pct"]})
                if status != "ok":
                    for a in "xy":
                        out[c][a][K].append({"trial": j + 1, "position": POSITIONS[j], "status": status})
    return out


def summarize(trials: dict, key: str = "rest") -> dict:
    """Table 5 of the replay: per controller, axis and stiffness, the mean K, mean error and sigma of K."""
    out = {}
    for c, axes in trials.items():
        out[c] = {}
        for a, byK in axes.items():
            rows = {"K": [], "err": [], "sigma": [], "n": []}
            for K in STIFFNESSES:
                ok = [t for t in byK[K] if t.get(f"K_{key}") is not None]
                Ks = np.array([t[f"K_{key}"] for t in ok])
                errs = np.array([t[f"err_{key}_pct"] for t in ok])
                rows["K"].append(float(Ks.mean()) if Ks.size else None)
                rows["err"].append(float(errs.mean()) if errs.size else None)
                rows["sigma"].append(float(Ks.std(ddof=1)) if Ks.size > 1 else None)   # as the paper's (T. B.6)
                rows["n"].append(int(Ks.size))
            out[c][a] = rows
    return out


def verdict(table: dict) -> dict:
    """The paper's two findings on a Table 5: impedance more accurate on average, backstepping more repeatable.

    Accuracy: the mean over axes and stiffnesses of |mean error| (%); repeatability: the mean of
    sigma / K_set (%).  Returns both per controller and whether each finding holds.
    """
    acc, rep = {}, {}
    for c, axes in table.items():
        errs = [abs(e) for a in axes.values() for e in a["err"] if e is not None]
        sig = [s / K for a in axes.values() for s, K in zip(a["sigma"], STIFFNESSES, strict=True) if s is not None]
        acc[c], rep[c] = float(np.mean(errs)), 100.0 * float(np.mean(sig))
    out = {"mean_abs_error_pct": acc, "mean_sigma_over_K_pct": rep}
    if "backstepping" in acc and "impedance" in acc:
        out["impedance_more_accurate"] = acc["impedance"] < acc["backstepping"]
        out["backstepping_more_repeatable"] = rep["backstepping"] < rep["impedance"]
    return out


def _fmt(v, spec):
    return format(v, spec) if v is not None else "-"


def render(table: dict, ref_table: dict) -> str:
    lines = ["Table 5 replayed (section 8.2): pushes by hand, LuGre plant, rig sensing; five trials each",
             "displacement from the rest before each push (eq. B.1); [the paper's Table 5 in brackets]", ""]
    for c in table:
        paper = PAPER_TABLE5.get(c)
        lines.append(f"{controller_table.lookup(c).display}")
        lines.append(f"{'':10s} " + " ".join(f"{'K = ' + format(K, '.0f'):>22s}" for K in STIFFNESSES))
        for a in ("x", "y"):
            for key, label, spec in (("K", f"K_cl{a}m N/m", ".0f"), ("err", f"E_K{a} %", "+.1f"),
                                     ("sigma", f"sigma_K{a} N/m", ".1f")):
                cells = []
                for i in range(len(STIFFNESSES)):
                    ours = _fmt(table[c][a][key][i], spec)
                    theirs = f" [{format(paper[a][key][i], spec)}]" if paper else ""
                    cells.append(f"{ours + theirs:>22s}")
                lines.append(f"{label:14s}" + " ".join(cells))
        ref = ref_table[c]
        lines.append(f"{'(from the reference: E_Kx %':28s} " + " ".join(_fmt(e, "+.1f") for e in ref["x"]["err"])
                     + ", E_Ky % " + " ".join(_fmt(e, "+.1f") for e in ref["y"]["err"]) + ")")
        lines.append("")
    v = verdict(table)
    p = verdict({c: {a: {"err": list(d["err"]), "sigma": list(d["sigma"])} for a, d in ax.items()}
                 for c, ax in PAPER_TABLE5.items()})
    lines.append("mean |E_K| % (accuracy):      " + ", ".join(
        f"{c} {v['mean_abs_error_pct'][c]:.1f}" + (f" [{p['mean_abs_error_pct'][c]:.1f}]" if c in p[
            'mean_abs_error_pct'] else "") for c in v["mean_abs_error_pct"]))
    lines.append("mean sigma_K / K % (repeat.):  " + ", ".join(
        f"{c} {v['mean_sigma_over_K_pct'][c]:.1f}" + (f" [{p['mean_sigma_over_K_pct'][c]:.1f}]" if c in p[
            'mean_sigma_over_K_pct'] else "") for c in v["mean_sigma_over_K_pct"]))
    if "impedance_more_accurate" in v:
        lines.append(f"the paper's findings: impedance more accurate on average: "
                     f"{'yes' if v['impedance_more_accurate'] else 'no'} [paper: yes]; backstepping more "
                     f"repeatable: {'yes' if v['backstepping_more_repeatable'] else 'no'} [paper: yes]")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m birthsim.table5", description=__doc__.split("\n\n")[0],
                                 epilog=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", choices=(*controller_table.NAMES, "all"), default="all")
    ap.add_argument("--out", type=Path, default=Path("runs/table5"), help="output folder (default runs/table5)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override an entry of scenarios/hand.toml in every trial, e.g. --set params.friction_lugre=0")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        lib = load()
        controllers = controller_table.select(args.controller)
        prepared = {}
        for c in controllers:                   # refuse bad input before anything runs
            for j in range(len(POSITIONS)):
                for K in STIFFNESSES:
                    sc = scenario_mod.load("hand", [*trial_sets(c, j, K), *args.set])
                    prepared[c, j, K] = sim.prepare(lib, sc, sc.p_ctl(), [c])
                    sim.initial_state(lib, sc, sc.p_plant())
        trials = run(lib, controllers, args.set, prepared=prepared)
    except (ScenarioError, InfeasibleGainsError, WorkspaceError, StaleLibraryError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    table, ref = summarize(trials, "rest"), summarize(trials, "ref")
    text = render(table, ref)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table5.txt").write_text(text + "\n")
    (args.out / "table5.json").write_text(json.dumps(
        {"table5_rest": table, "table5_reference": ref, "verdict": verdict(table), "trials": {
            c: {a: {str(K): v for K, v in byK.items()} for a, byK in ax.items()} for c, ax in trials.items()},
         "positions": POSITIONS, "force_scale": FORCE_SCALE, "sets": args.set}, indent=1) + "\n")
    print(text)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
