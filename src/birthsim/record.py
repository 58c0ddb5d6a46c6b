"""What a run was, recorded with its outputs: the resolved settings, so that it can be rerun bit for bit.

:func:`run_record` is written into ``summary.json`` (per scenario), the npz/mat logs' meta and
the sweep rows: the scenario's tables after every override, its source and seed, the plant's
and the controller's parameter vectors with names and units, the valve map(s) with their
content hashes, the library's hash, the package versions and the command line.
:func:`is_paper` says whether a scenario's settings are the paper's (a committed scenario of
``scenarios/`` that names the paper's section, read without any override, exact sensing): only
then do the tables print the paper's values beside ours.
"""
from __future__ import annotations

import platform
import sys
from importlib import metadata
from pathlib import Path

from birthsim_models import params as _params

from . import scenario as scenario_mod

PACKAGES = ("numpy", "scipy", "casadi", "matplotlib", "birthsim")   # the versions a record lists (when installed)


def versions() -> dict:
    """Python and the package versions that shape a run's numbers (None: not installed)."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def params_table(vec) -> list[dict]:
    """A parameter vector as ``[{name, unit, value}]`` (the order of :mod:`birthsim_models.params`)."""
    return [{"name": q.name, "unit": q.unit, "value": float(v)} for q, v in zip(_params.PARAMS, vec, strict=True)]


def valve_maps(sc=None) -> dict:
    """The valve maps of the plant and of the controller (a scenario's ``[valves]``; None: the synthesized
    map for both): file, SHA-256 of its content, grid sizes and ranges."""
    from . import valve_maps as valve_mod
    if sc is None:
        d = valve_mod.default().describe()
        return {"plant": d, "controller": dict(d)}
    return {"plant": sc.valve_map("plant").describe(), "controller": sc.valve_map("controller").describe()}


# how the plant is integrated, not what is simulated: a run of the paper's scenario with another accepted
# integrator (docs/integrators.md) is still compared with the paper's numbers
NUMERICAL_KEYS = {"sim": ("integrator", "imex_step")}


def _settings(tables: dict) -> dict:
    """``tables`` without :data:`NUMERICAL_KEYS` (a table left empty is dropped)."""
    out = dict(tables)
    for table, keys in NUMERICAL_KEYS.items():
        if isinstance(out.get(table), dict):
            out[table] = {k: v for k, v in out[table].items() if k not in keys}
            if not out[table]:
                del out[table]
    return out


def is_paper(sc) -> bool:
    """The scenario is one of the paper's as committed: a file of scenarios/ naming a section of the
    paper, no override of it (the integrator aside, :data:`NUMERICAL_KEYS`), exact sensing."""
    try:
        src = Path(sc.source).resolve()
        if src.parent != scenario_mod.SCENARIO_DIR.resolve() or not sc.scenario.section:
            return False
        raw, _ = scenario_mod.read(src)
        committed = scenario_mod.validate(raw, str(src)).tables
        return _settings(committed) == _settings(sc.tables) and sc.sensors.mode == "ideal"
    except (OSError, scenario_mod.ScenarioError):
        return False


def run_record(lib, sc, argv=None) -> dict:
    """The record of one scenario's run(s): everything :func:`rerun` needs, and what a reader asks."""
    return {"scenario": sc.name, "source": sc.source, "seed": sc.seed, "tables": sc.tables,
            "sensors": sc.sensors.mode, "paper_settings": is_paper(sc),
            "p_plant": params_table(sc.p_plant()), "p_ctl": params_table(sc.p_ctl()),
            "valve_maps": valve_maps(sc),
            "library": {"content_hash": lib.manifest["content_hash"], "backend":
                        "compiled" if lib.generated else "casadi"},
            "versions": versions(), "argv": list(sys.argv if argv is None else argv)}


def scenario_of(record: dict):
    """The Scenario a record describes (its tables after the overrides, validated again)."""
    return scenario_mod.validate(record["tables"], record["source"])
