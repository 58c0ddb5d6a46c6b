"""The scenario format reference (``docs/scenarios.md``), generated from the schema.

Every key of a scenario file comes from :func:`birthsim.scenario.describe` (the schemas of
:mod:`birthsim.scenario`, :mod:`birthsim.sensing` and the parameter table
``birthsim_models.params``): its type, unit, default, bounds, choices, doc and source.
Nothing here is typed by hand but the headings; a test checks that the committed file is
what :func:`render` gives.  Regenerate with::

    python -m birthsim.scenario --doc > docs/scenarios.md
"""
from __future__ import annotations

import dataclasses
import inspect
import re
import sys

from . import scenario, settings, trajectory

HEADER = """# Scenario files: the format reference

Generated from the schema by `python -m birthsim.scenario --doc > docs/scenarios.md` (do not edit:
`tests/test_trajectory.py` checks that this file is what the code generates).  A scenario is a TOML
file in `scenarios/` (or any path given to `--scenario`); every key below has a default (only
`scenario.name` is required), an unknown key or a value outside its bounds is refused with a
one-line message naming the key, the value and the bound, and `--set table.key=value` overrides
one key on the command line (`--set duration=20` is short for `scenario.duration`).

A table with a `type` key has one set of keys per type (a key of another type is refused); the
column *variant* of the tables below names the type a key belongs to (*all*: every type).  Bounds: `[a, b]` closed,
`(a, b)` open, `inf` unbounded.  Sources: `paper Tn`/`paper sN` (Herzig et al. 2018, Table n /
section N), `NOTES n` (docs/NOTES.md), `[est]` estimated, `[pub]` published data, `[own]` a choice
of this project with its reason.
"""


def _cell(v) -> str:
    if v is settings.REQUIRED:
        return "**required**"
    if isinstance(v, str):
        return f'`"{v}"`' if v else '`""`'
    if isinstance(v, (tuple, list)):
        return "`" + settings.toml_value(list(v)) + "`"
    if isinstance(v, bool):
        return "`true`" if v else "`false`"
    if isinstance(v, float):
        return f"`{settings._num(v)}`"
    return f"`{v}`"


def _md(text: str) -> str:
    text = re.sub(r":(?:mod|func|class|meth|data):`~?([^`]+)`", r"`\1`", str(text))
    return text.replace("|", "\\|").replace("\n", " ")


def _tables():
    """(name, kind, doc, source, schema or options) of the top-level tables, in declaration order."""
    out = []
    for f in dataclasses.fields(scenario.Scenario):
        spec = f.metadata["setting"]
        if spec.kind == "meta":
            continue
        out.append((f.name, spec))
    return out


def _first_line(cls) -> str:
    return (inspect.getdoc(cls) or "").split("\n\n")[0].replace("\n", " ")


def file_reference_section() -> str:
    """The columns, smoothing and capacity of ``reference.type = "file"`` (constants of birthsim.trajectory)."""
    cols = ", ".join(f"`{c}` ({u})" for c, u in trajectory.COLUMNS.items())
    lo, hi = trajectory.CUTOFF_RANGE
    return f"""
## Your own trajectory: `[reference] type = "file"`

`path` names a CSV file (a header row with the column names, comma-separated, `#` comments) or
an NPZ file (one 1-D array per name), relative to the scenario file.  Columns: {cols};
`K_pneud1` and `K_pneud2` are optional, both or neither; any other name is refused.  The samples
must cover the run (`t[0] <= 0`, `t[-1] >=` the last control instant) and be at most
1/({2 * trajectory.FILE_NYQUIST_FACTOR:g} `cutoff`) apart.  From Python arrays:
`birthsim.trajectory.FileReference.from_arrays(t, x_c, y_c[, K_pneud1, K_pneud2]).attach(scenario)`
(or `.save("path.npz")` for a sweep).

- **Resampling** onto the control grid: x_c, y_c by a cubic interpolating spline
  (`scipy.interpolate.make_interp_spline`, k = 3), K_pneud by a monotone cubic
  (`scipy.interpolate.PchipInterpolator`, never below the file's levels).
- **Smoothing and derivatives** (x_cd, y_cd to the third derivative, K_pneud to the first):
  a Savitzky-Golay filter of degree {trajectory.SG_ORDER} (zero phase, the derivatives of one local
  fit, polynomial fits of the first and last window at the ends), its window the shortest whose
  -3 dB frequency is at most `reference.cutoff` (default {trajectory.CUTOFF_DEFAULT:g} Hz, bounds
  [{lo:g}, {hi:g}] Hz); side lobes below {trajectory.SG_SIDELOBE_DB:g} dB.
- **K_pneud**: `reference.kpneu = "auto"` takes the file's columns when it has them (a `[kpneu]`
  table is then refused: one source for one signal), else `[kpneu]`; `"file"` requires them;
  `"table"` ignores them.
- **Checks** before a run, for every reference type: the workspace (`sim.prepare`), and the
  capacity of valves and cylinders (`birthsim.trajectory.check_capacity`): each joint speed
  |v_di| at most the speed the valves can feed (full flow in and out at the best common chamber
  pressure, from the valve map), each joint force of eq. (5) along the reference
  (inertia, friction, gravity) within (P_s - P_atm) S_n <= -f and f <= (P_s - P_atm) S_p.
- `sha256` pins the file's contents (a sweep's run ids hash the tables, not the file).

Details and the reasons for each choice: the docstring of `src/birthsim/trajectory.py`.
"""


def load_check_section() -> str:
    """The static-load check of ``[load]`` (birthsim.feasibility.check_load) with its measurements."""
    m, ma, n = scenario.LOAD_MARGIN, scenario.LOAD_MARGIN_ATM, scenario.LOAD_DIRECTIONS
    return f"""
## Static loads: `[load]`

Before a run, every push of the scenario's `[force]` (each plateau or held hand push, by its
own vector: the mean force over its measurement window, with the hand's cross component) is
held at the request in force at the end of that window (reference, schedule, K_pneud), by each
controller with its own rendered stiffness: the loaded pose of its static law
(`birthsim.statics`: eq. 60 at q with the gains of q_d for the backstepping, eq. 67 at q for the
impedance controller, fkm(q) = p_d + K_cart^-1 F for the full-model one), then the chamber
pressures that hold the push there at K_pneu = K_pneud (`birthsim_models/load.py`: eq. 5 at
rest with eq. 66 gives F_pneu = F_pext + G(q) - J(q)^T F, and eqs. 8 and 15 -- on the effective
chamber lengths for the full-model controller -- give the two pressures of each cylinder).
`force_max` > 0 adds a push of that size in {n} directions at the reference of every schedule
entry.  Refused (`check = "refuse"`, the default), in one line naming the time, the force, the
loaded pose and each violated bound:

- a chamber pressure above P_s - `margin` (P_s - P_atm) or below P_atm + `margin_atm` (P_s - P_atm),
  P_s the top of the controller's valve map (default margins {m:g} and {ma:g}: 670 and 100 kPa at 7 bar);
- a loaded pose beyond a stroke end (|y_i| > l_i/2), or no equilibrium inside the model's workspace.

With `check = "warn"` the run goes on and each line goes to the run's `warnings` (summary.json),
e.g. to drive a piston onto its end stop on purpose.  `python -m birthsim.loads --scenario NAME
[--set ...] [--simulate]` prints every load point's prediction, and with `--simulate` the
simulated chamber pressures over the last 0.1 s of each plateau beside it.

Measured (`python -m birthsim.loads --set duration=10 --set force.n_periods=1 --simulate`, section
7.2's three pushes at its reference): the simulated plateau pressures are within 1.92 kPa of the
prediction for every chamber, push and controller (the largest: the impedance controller's x-only
push, P_n1, its position still 0.08 mm from the static pose); the full-model controller's x-only
push holds P_n1 at 667.8 kPa (predicted 668.1 kPa, 1.9 kPa inside the bound) and renders
E_x = 0.0003 %.  Why the supply margin is 5 %:

- the hand scenario's y push (-4.6, -30.5) N is predicted at P_n1 = 702.9 kPa for the full-model
  controller; the run holds N1 at 691.4 kPa over the plateau's last 0.1 s
  (`python -m birthsim.loads --scenario hand --controller backstepping_full --simulate`) and renders
  E_y = +7.74 % (`python -m birthsim.run --generated --scenario hand --controller backstepping_full`;
  693.2 kPa and +10.4 % before the datasheet sensor models and the anti-windup).
  `scenarios/hand.toml` sets `check = "warn"` so that the replay of section 8.2's measured pushes
  still runs the paper's two designs; `python -m birthsim.table5` inherits it: 10 of the 15 trials of
  the full-model controller are predicted at 679.5-709.7 kPa in N1, none of the paper's designs';
- at (0.28, -0.03) m with 1200 N/m and section 7.2's pushes, K_pneud = (6700, 3000) N/m, the x-only
  push is predicted at P_n1 = 678.6 kPa (within 3.1 % of the supply) and refused; with the check at
  `warn` the run leaves the model at 0.096 s (P_n1 = 701 kPa).  With K_pneud1 = 6000 N/m the same
  request is predicted at 624.3 kPa at most and accepted (its 60 s run peaks at 666.1 kPa during a
  ramp, and its plateaus with the paper's first dampings settle): the check is static, a ramp's
  transient is not predicted (with K_pneud1 = 6600 N/m, predicted 668.6 kPa and accepted, the run
  leaves the model at 6.87 s, as F_ey ramps down).

The prediction assumes no friction at rest (eq. 9's smoothed sign is 0 at v = 0).  A plant with
stiction holds its pistons short of the static pose: in the hand scenario (LuGre plant, F_s = 20 N,
rig sensing, a noisy push) the simulated pressures differ from the prediction by up to 17.5 kPa at
its defaults (every controller) and by up to 49.4 kPa at (0.28, -0.03) m with 1200 N/m (the impedance controller's y
push, P_n1: F_s / S_n1 = 20 N / 4.12e-4 m^2 = 49 kPa), more than the margin; there the full-model
controller's x push, predicted at 662.4 kPa and accepted, reaches 670.2 kPa and its plateau does not
settle (`python -m birthsim.loads --scenario hand --set reference.x=0.28 --set reference.y=-0.03 --set
initial.x_c=0.28 --set initial.y_c=-0.03 --set schedule.K_clx=1200 --set schedule.K_cly=1200 --simulate`).

The atmosphere side is a hard floor (a chamber at rest cannot go below P_atm) and runs settle
close to it: `sweeps/gain_grid.toml`'s K_cl = 1000 N/m, the full-model controller's two-axis push
is predicted at P_n1 = 115.1 kPa, held at 116.9 kPa, E within 1 % (`margin_atm` = 0).  Its paper's
designs are refused there by the stroke: the loaded pose y1 = -0.1063 m (backstepping) and
-0.1035 m (impedance) is beyond -l1/2 = -0.1 m; with `warn` the piston sits on its end stop
(y1 = -0.1000 m) and the x-only plateau reads E_x = -10.8 % (backstepping); those grid points are now
`infeasible` rows.
"""


def render() -> str:
    """The whole of ``docs/scenarios.md``."""
    entries = scenario.describe()
    lines = [HEADER]
    for name, spec in _tables():
        if spec.kind == "variant":
            opts = ", ".join(f"`{k}` ({_md(_first_line(cls))})" for k, cls in spec.options.items())
            note = f" `type` = {opts}; default `{spec.default_variant}`."
        elif spec.kind == "params":
            note = " Names, units, defaults and bounds of the parameter table `birthsim_models/params.py`."
        else:
            note = ""
        lines.append(f"\n## `[{name}]`: {_md(spec.doc)}\n")
        lines.append(f"Source: {_md(spec.source) or '-'}.{note}\n")
        lines.append("| key | type | variant | unit | default | bounds | doc | source |")
        lines.append("|---|---|---|---|---|---|---|---|")
        for e in (e for e in entries if e.key.split(".")[0] == name):
            key = e.key[len(name) + 1:]
            doc = e.doc + (f" (one of: {', '.join(map(str, e.choices))})" if e.choices else "")
            lines.append(f"| `{key}` | {e.type} | {_md(e.variant.replace('type = ', '')) or 'all'} | {_md(e.unit)} | "
                         f"{_cell(e.default)} | {_md(e.bounds) or '-'} | {_md(doc)} | {_md(e.source) or '-'} |")
    lines.append(file_reference_section())
    lines.append(load_check_section())
    return "\n".join(lines).rstrip() + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv != ["--doc"]:
        print("usage: python -m birthsim.scenario --doc  (prints docs/scenarios.md)", file=sys.stderr)
        return 2
    sys.stdout.write(render())
    return 0
