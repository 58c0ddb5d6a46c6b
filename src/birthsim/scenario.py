"""Scenarios: a typed description of one simulation, read from TOML, with ``--set`` overrides.

A scenario file has these tables (every key is checked; an unknown key is an error):

- ``[scenario]``: name, section (of the paper), description, duration (s), dt_plant (s),
  dt_control (s), seed, settle (s: tracking errors are measured after it);
- ``[initial]``: x_c, y_c (m), P (Pa, all four chambers), T (K);
- ``[reference]``: the Cartesian reference, ``type`` = ``tracking`` | ``constant`` | ``circle``;
- ``[kpneu]``: the pneumatic stiffness references, ``type`` = ``constant`` | ``random_steps``;
- ``[schedule]``: K_clx, K_cly, B_cl1, B_cl2, ``type`` = ``constant`` | ``periods``;
- ``[force]``: the end-effector force, ``type`` = ``none`` | ``plateaus``;
- ``[params]`` and ``[ctl_params]``: overrides of the plant's and the controller's
  parameter vectors (names of :mod:`birthsim_models.params`).

``--set table.key=value`` overrides one entry (``--set duration=20`` is short for
``scenario.duration``); values are parsed as TOML.
"""
from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from birthsim_models import params as _params

from .errors import ScenarioError

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"

_NUM = (int, float)
_COMMON = {
    "scenario": {"name": str, "section": str, "description": str, "duration": _NUM, "dt_plant": _NUM,
                 "dt_control": _NUM, "seed": int, "settle": _NUM},
    "initial": {"x_c": _NUM, "y_c": _NUM, "P": _NUM, "T": _NUM},
}
_TYPED = {
    "reference": {
        "constant": {"x": _NUM, "y": _NUM},
        "tracking": {"x0": _NUM, "vx": _NUM, "y0": _NUM, "amp": _NUM, "wx": _NUM},
        "circle": {"xc": _NUM, "yc": _NUM, "radius": _NUM, "omega": _NUM},
    },
    "kpneu": {
        "constant": {"K1": _NUM, "K2": _NUM},
        "random_steps": {"K1_0": _NUM, "K2_0": _NUM, "K1_range": list, "K2_range": list,
                         "t_first": _NUM, "hold": _NUM, "tau": _NUM},
    },
    "schedule": {
        "constant": {"K_clx": _NUM, "K_cly": _NUM, "B_cl1": _NUM, "B_cl2": _NUM},
        "periods": {"period": _NUM, "K_cl": list, "B_cl1": list, "B_cl2": list},
    },
    "force": {
        "none": {},
        "plateaus": {"period": _NUM, "n_periods": int, "F_x": _NUM, "F_y": _NUM, "y_on": _NUM, "y_off": _NUM,
                     "x_on": _NUM, "x_off": _NUM, "ramp": _NUM, "measure": _NUM},
    },
}
_PARAM_TABLES = ("params", "ctl_params")
INITIAL_P = (0.0, 2e6)      # Pa, absolute: the initial chamber pressure (above the 7 bar supply is allowed)
INITIAL_T = (200.0, 400.0)  # K: the bounds of T_env and T_s in the parameter table


@dataclass
class Scenario:
    """A validated scenario; ``data`` holds the tables as read (after overrides)."""

    data: dict
    source: str = "<dict>"
    raw: dict = field(default_factory=dict)

    def __getattr__(self, name):
        d = self.__dict__.get("data", {})
        if name in d.get("scenario", {}):
            return d["scenario"][name]
        raise AttributeError(name)

    @property
    def n_sub(self) -> int:
        return plant_substeps(self.dt_control, self.dt_plant)

    @property
    def n_periods(self) -> int:
        return int(round(self.duration / self.dt_control))

    def p_plant(self) -> np.ndarray:
        return _params.pack(self.data.get("params", {}))

    def p_ctl(self) -> np.ndarray:
        return _params.pack(self.data.get("ctl_params", {}))


def plant_substeps(dt_control: float, dt_plant: float) -> int:
    """The number of plant steps per control period; refuses a non-integer ratio."""
    if not (dt_plant > 0 and dt_control > 0):
        raise ScenarioError(f"dt_plant = {dt_plant} s and dt_control = {dt_control} s must be positive")
    ratio = dt_control / dt_plant
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-9 * max(ratio, 1):
        raise ScenarioError(f"dt_control / dt_plant = {dt_control:g} / {dt_plant:g} = {ratio:g} "
                            f"must be a whole number of plant steps")
    return n


def _check_table(where, table, allowed):
    for key, val in table.items():
        if key not in allowed:
            raise ScenarioError(f"{where}: unknown key {key!r}; allowed: {', '.join(sorted(allowed))}")
        want = allowed[key]
        if isinstance(val, bool) or not isinstance(val, want):
            raise ScenarioError(f"{where}.{key} = {val!r}: expected {getattr(want, '__name__', 'a number')}")
        if want is _NUM and not math.isfinite(val):
            raise ScenarioError(f"{where}.{key} = {val!r} is not finite")
    missing = set(allowed) - set(table)
    if missing:
        raise ScenarioError(f"{where}: missing key(s) {', '.join(sorted(missing))}")


def validate(data: dict, source: str = "<dict>") -> Scenario:
    """Check every table and key; return the Scenario."""
    known = set(_COMMON) | set(_TYPED) | set(_PARAM_TABLES)
    for t in data:
        if t not in known:
            raise ScenarioError(f"{source}: unknown table [{t}]; known: {', '.join(sorted(known))}")
    for t, allowed in _COMMON.items():
        if t not in data:
            raise ScenarioError(f"{source}: missing table [{t}]")
        _check_table(f"{source}: {t}", data[t], allowed)
    for t, types in _TYPED.items():
        if t not in data:
            raise ScenarioError(f"{source}: missing table [{t}]")
        table = dict(data[t])
        kind = table.pop("type", None)
        if kind not in types:
            raise ScenarioError(f"{source}: {t}.type = {kind!r}; expected one of {', '.join(types)}")
        _check_table(f"{source}: {t} ({kind})", table, types[kind])
    for t in _PARAM_TABLES:
        for k, v in data.get(t, {}).items():
            try:
                _params.lookup(k).check(v)
            except _params.ParameterError as exc:
                raise ScenarioError(f"{source}: [{t}] {exc}") from None
    s = data["scenario"]
    for k in ("duration", "dt_plant", "dt_control"):
        if not s[k] > 0:
            raise ScenarioError(f"{source}: scenario.{k} = {s[k]} must be positive")
    plant_substeps(s["dt_control"], s["dt_plant"])
    if not 0 <= s["settle"] < s["duration"]:
        raise ScenarioError(f"{source}: scenario.settle = {s['settle']} must be in [0, duration)")
    ini = data["initial"]
    if not INITIAL_P[0] < ini["P"] <= INITIAL_P[1]:
        raise ScenarioError(f"{source}: initial.P = {ini['P']} Pa outside ({INITIAL_P[0]:g}, {INITIAL_P[1]:g}] Pa")
    if not INITIAL_T[0] < ini["T"] < INITIAL_T[1]:
        raise ScenarioError(f"{source}: initial.T = {ini['T']} K outside ({INITIAL_T[0]:g}, {INITIAL_T[1]:g}) K")
    return Scenario(copy.deepcopy(data), source)


def _parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, sets: list[str], source="--set") -> dict:
    """``table.key=value`` overrides (``key=value`` means ``scenario.key``); unknown keys fail."""
    data = copy.deepcopy(data)
    for item in sets:
        if "=" not in item:
            raise ScenarioError(f"{source} {item!r}: expected key=value")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        if len(parts) == 1:
            parts = ["scenario"] + parts
        if len(parts) != 2:
            raise ScenarioError(f"{source} {item!r}: key must be table.key")
        table, k = parts
        if table in _PARAM_TABLES:
            _params.lookup(k)
        elif table in _COMMON:
            if k not in _COMMON[table]:
                raise ScenarioError(f"{source}: unknown key {key.strip()!r}")
        elif table in _TYPED:
            kind = data.get(table, {}).get("type")
            allowed = set(_TYPED[table].get(kind, {})) | {"type"}
            if k not in allowed:
                raise ScenarioError(f"{source}: unknown key {key.strip()!r} for {table}.type = {kind!r}")
        else:
            raise ScenarioError(f"{source}: unknown table {table!r} in {key.strip()!r}")
        data.setdefault(table, {})[k] = _parse_value(text.strip())
    return data


def load(name_or_path: str | Path, sets: list[str] | None = None) -> Scenario:
    """A scenario by name (``scenarios/NAME.toml``) or path, with overrides."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    if not path.exists():
        known = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
        raise ScenarioError(f"scenario {str(name_or_path)!r} not found; known: {', '.join(known)}")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    data = apply_overrides(raw, sets or [])
    sc = validate(data, str(path))
    sc.raw = raw
    return sc
