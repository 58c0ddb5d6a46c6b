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
    return "\n".join(lines).rstrip() + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv != ["--doc"]:
        print("usage: python -m birthsim.scenario --doc  (prints docs/scenarios.md)", file=sys.stderr)
        return 2
    sys.stdout.write(render())
    return 0
