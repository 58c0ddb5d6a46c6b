"""Sweep files: what a batch study varies, read from TOML, checked key by key, expanded into runs.

A sweep file has three tables (an unknown table or key is an error that names it):

``[sweep]``
    ``name`` (str, required), ``description`` (str), ``scenario`` (required: a name in
    ``scenarios/`` or a ``.toml`` path, relative to the sweep file), ``set`` (list of
    ``table.key=value`` scenario overrides, as ``--set`` of ``birthsim.run``),
    ``controllers`` (default both), ``samples`` and ``seed`` (ints; required when, and
    only when, a parameter has a distribution).

``[plant]``: one entry per varied plant parameter (names and bounds of
    ``birthsim_models.params``; not the controller's ``ctl_*`` and gains).  The variation goes into the plant's parameter vector
    only (``p_plant``); the controller keeps its nominal model (``p_ctl``), so the sweep
    measures the closed loop under model error.  An entry is one of::

        M = 2.2                                              # fixed
        M = [1.8, 2.0, 2.2]                                  # grid
        M = { linspace = [1.5, 2.5, 5] }                     # grid: start, stop, number
        M = { dist = "uniform", low = 1.6, high = 2.4 }
        F_c1 = { dist = "normal", mean = 15.0, std = 3.0, low = 5.0, high = 25.0 }
        h = { dist = "lognormal", median = 30.0, sigma = 0.5, low = 5.0, high = 150.0 }

    ``low``/``high`` of ``normal`` and ``lognormal`` truncate the distribution (default:
    the parameter's bounds); they must lie inside the parameter's bounds and hold the
    mean/median.  Draws are by inverse CDF, one uniform number per parameter and sample
    from ``numpy.random.default_rng([sample_seed, crc32(name)])``: a sample's values
    follow from its seed alone (:meth:`Spec.draw`), and adding a parameter leaves the
    other parameters' draws unchanged.

``[grid.AXIS]``: one grid axis over scenario entries (the controller settings: the
    schedule's ``K_cl``, ``B_cl1``, ``B_cl2``, or ``K_clx``... of a constant schedule;
    also ``ctl_params.*``, force levels, ...)::

        [grid.K_cl]
        set = ["schedule.K_cl"]
        values = [1500.0, 2250.0, 3000.0]        # a scalar fills every period of a list entry

        [grid.B_cl]
        set = ["schedule.B_cl1", "schedule.B_cl2"]
        values = [[250.0, 500.0], [500.0, 1000.0]]   # one value per key (or one for all)

    ``linspace = [start, stop, number]`` may replace ``values``.

The runs are the Cartesian product of every grid (plant grids, then grid axes, in file
order), times the samples (the same draws at every grid point and for every controller:
common random numbers), times the controllers.  Each run's id is a hash of what defines
it (the resolved scenario tables, the controller, the plant values, the seed), so a
restarted sweep knows what is done.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import tomllib
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from birthsim_models import params as _params

from .. import scenario as scenario_mod
from ..errors import ParameterError, ScenarioError
from ..sim import CONTROLLERS

SWEEP_DIR = Path(__file__).resolve().parents[3] / "sweeps"


class SweepError(ValueError):
    """A malformed sweep file, or a sweep that cannot run; the message names the key."""


_SWEEP_KEYS = {"name": str, "description": str, "scenario": str, "set": list, "controllers": list,
               "samples": int, "seed": int}
_TABLES = ("sweep", "plant", "grid")
_DISTS = {                                   # required, optional keys
    "uniform": (("low", "high"), ()),
    "normal": (("mean", "std"), ("low", "high")),
    "lognormal": (("median", "sigma"), ("low", "high")),
}
_GRID_KEYS = ("values", "linspace")
# Parameters only the controllers read (besides the ctl_ ones), refused in [plant].
CONTROLLER_GAINS = ("C3", "C4", "Ki3", "C7", "C8", "Ki7")
_AXIS_KEYS = ("set", "values", "linspace")


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass(frozen=True)
class Dist:
    """A distribution of one plant parameter, truncated to [low, high]."""
    name: str
    kind: str
    low: float
    high: float
    loc: float = 0.0       # normal: mean; lognormal: log(median)
    scale: float = 1.0     # normal: std; lognormal: sigma

    def ppf(self, u: float) -> float:
        """The value at cumulative probability u of the truncated distribution."""
        if self.kind == "uniform":
            return self.low + u * (self.high - self.low)
        from scipy.stats import norm
        lo, hi = (self.low, self.high) if self.kind == "normal" else \
                 (math.log(self.low) if self.low > 0 else -math.inf, math.log(self.high))
        a, b = norm.cdf((lo - self.loc) / self.scale), norm.cdf((hi - self.loc) / self.scale)
        z = self.loc + self.scale * float(norm.ppf(a + u * (b - a)))
        v = z if self.kind == "normal" else math.exp(z)
        return float(min(max(v, self.low), self.high))

    def draw(self, sample_seed: int) -> float:
        rng = np.random.default_rng([sample_seed, zlib.crc32(self.name.encode())])
        return self.ppf(float(rng.random()))


@dataclass(frozen=True)
class Axis:
    """One grid axis: a plant parameter (``keys`` = its name) or scenario entries."""
    name: str
    plant: bool
    keys: tuple
    values: tuple


@dataclass
class Spec:
    """A checked sweep file."""
    name: str
    source: str
    scenario: str                          # scenario name or absolute path
    sets: list
    controllers: list
    fixed: dict                            # plant parameters held at one value
    axes: list                             # Axis, in expansion order
    dists: list                            # Dist
    samples: int | None = None
    seed: int | None = None
    description: str = ""
    text: str = ""
    _base: object = field(default=None, repr=False)
    _order: list = field(default_factory=list, repr=False)

    @property
    def columns(self) -> list[str]:
        """The varied (and fixed) quantities, one CSV column each, in file order."""
        return self.plant_names + [a.name for a in self.axes if not a.plant]

    @property
    def plant_names(self) -> list[str]:
        return list(self._order)

    def sample_seed(self, j: int) -> int:
        """The seed of sample j (0-based), from the sweep's seed."""
        return int(np.random.SeedSequence([self.seed, j]).generate_state(1)[0])

    def draw(self, sample_seed: int) -> dict:
        """The plant values drawn for one sample seed (the distributions only)."""
        return {d.name: d.draw(sample_seed) for d in self.dists}

    @property
    def n_runs(self) -> int:
        n = len(self.controllers) * (self.samples or 1)
        for a in self.axes:
            n *= len(a.values)
        return n


# --------------------------------------------------------------------------- parsing

def _linspace(where, v):
    if not (isinstance(v, list) and len(v) == 3 and _is_num(v[0]) and _is_num(v[1])
            and isinstance(v[2], int) and not isinstance(v[2], bool) and v[2] >= 1):
        raise SweepError(f"{where}.linspace = {v!r}: expected [start, stop, number >= 1]")
    return [float(x) for x in np.linspace(v[0], v[1], v[2])]


def _num(where, key, v):
    if not _is_num(v) or not math.isfinite(v):
        raise SweepError(f"{where}.{key} = {v!r}: expected a finite number")
    return float(v)


def _check_param(where, name, v):
    try:
        return _params.lookup(name).check(v)
    except ParameterError as exc:
        raise SweepError(f"{where}: {exc}") from None


def _plant_entry(src, name, v):
    """('fixed', value) | ('grid', values) | ('dist', Dist)."""
    where = f"{src}: plant.{name}"
    try:
        par = _params.lookup(name)
    except ParameterError as exc:
        raise SweepError(f"{src}: [plant] {exc}") from None
    if name.startswith("ctl_") or name in CONTROLLER_GAINS:
        raise SweepError(f"{where}: {name!r} is read by the controller only (it would not change the plant); "
                         f"grid it with [grid.{name}] set = [\"ctl_params.{name}\"]")
    if _is_num(v):
        return "fixed", _check_param(where, name, v)
    if isinstance(v, list):
        if not v:
            raise SweepError(f"{where} = []: a grid needs at least one value")
        return "grid", [_check_param(where, name, x) for x in v]
    if not isinstance(v, dict):
        raise SweepError(f"{where} = {v!r}: expected a number, a list, or a table (values, linspace or dist)")
    if "dist" not in v:
        unknown = [k for k in v if k not in _GRID_KEYS]
        if unknown:
            raise SweepError(f"{where}: unknown key {unknown[0]!r}; allowed: dist, values, linspace")
        if len(v) != 1:
            raise SweepError(f"{where}: give one of values, linspace")
        if "values" in v:
            if not isinstance(v["values"], list):
                raise SweepError(f"{where}.values = {v['values']!r}: expected a list")
            return _plant_entry(src, name, v["values"])
        return "grid", [_check_param(where, name, x) for x in _linspace(where, v["linspace"])]
    kind = v["dist"]
    if kind not in _DISTS:
        raise SweepError(f"{where}.dist = {kind!r}: unknown distribution; expected one of {', '.join(_DISTS)}")
    required, optional = _DISTS[kind]
    for k in v:
        if k != "dist" and k not in required + optional:
            raise SweepError(f"{where}: unknown key {k!r} for dist = {kind!r}; "
                             f"allowed: {', '.join(required + optional)}")
    for k in required:
        if k not in v:
            raise SweepError(f"{where}: missing key {k!r} for dist = {kind!r}")
    low = _num(where, "low", v["low"]) if "low" in v else par.lo
    high = _num(where, "high", v["high"]) if "high" in v else par.hi
    for k, b in (("low", low), ("high", high)):
        if not par.lo <= b <= par.hi:
            raise SweepError(f"{where}.{k} = {b:g} {par.unit} is outside the bounds of {name!r} "
                             f"[{par.lo:g}, {par.hi:g}] {par.unit}")
    if not low < high:
        raise SweepError(f"{where}: bad bounds, low = {low:g} must be below high = {high:g}")
    if kind == "uniform":
        return "dist", Dist(name, kind, low, high)
    if kind == "normal":
        mean, std = _num(where, "mean", v["mean"]), _num(where, "std", v["std"])
        if not std > 0:
            raise SweepError(f"{where}.std = {std:g} must be positive")
        if not low <= mean <= high:
            raise SweepError(f"{where}.mean = {mean:g} is outside its bounds [low, high] = [{low:g}, {high:g}]")
        return "dist", Dist(name, kind, low, high, mean, std)
    median, sigma = _num(where, "median", v["median"]), _num(where, "sigma", v["sigma"])
    if not sigma > 0:
        raise SweepError(f"{where}.sigma = {sigma:g} must be positive")
    if not median > 0:
        raise SweepError(f"{where}.median = {median:g} must be positive (lognormal)")
    if not low <= median <= high:
        raise SweepError(f"{where}.median = {median:g} is outside its bounds [low, high] = [{low:g}, {high:g}]")
    return "dist", Dist(name, kind, low, high, math.log(median), sigma)


def _toml_value(v) -> str:
    """A Python value as TOML text (for ``table.key=value`` overrides)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise SweepError(f"cannot write {v!r} as a scenario value")


def _axis(src, name, t, base_data):
    where = f"{src}: grid.{name}"
    if not isinstance(t, dict):
        raise SweepError(f"{where}: expected a table with set and values (or linspace)")
    for k in t:
        if k not in _AXIS_KEYS:
            raise SweepError(f"{where}: unknown key {k!r}; allowed: {', '.join(_AXIS_KEYS)}")
    keys = t.get("set")
    if not (isinstance(keys, list) and keys and all(isinstance(k, str) for k in keys)):
        raise SweepError(f"{where}.set = {keys!r}: expected a non-empty list of scenario keys (table.key)")
    if ("values" in t) == ("linspace" in t):
        raise SweepError(f"{where}: give one of values, linspace")
    values = _linspace(where, t["linspace"]) if "linspace" in t else t["values"]
    if not (isinstance(values, list) and values):
        raise SweepError(f"{where}.values = {values!r}: expected a non-empty list")
    for k in keys:                      # names the unknown scenario key
        try:
            scenario_mod.apply_overrides(base_data, [f"{k}=0"], source=f"{where}.set")
        except (ScenarioError, ParameterError) as exc:
            raise SweepError(str(exc)) from None
    for v in values:
        if len(keys) > 1 and isinstance(v, list) and len(v) != len(keys):
            raise SweepError(f"{where}.values: {v!r} has {len(v)} entries for {len(keys)} keys {keys}")
        try:
            _toml_value(v)
        except SweepError:
            raise SweepError(f"{where}.values: {v!r} is not a scenario value (number, string, boolean or list)") from None
    return Axis(name, False, tuple(keys), tuple(values))


def axis_overrides(axis: Axis, value, base_data: dict) -> list[str]:
    """The ``table.key=value`` overrides of one grid level; a scalar fills a list entry."""
    per_key = value if (len(axis.keys) > 1 and isinstance(value, list)) else [value] * len(axis.keys)
    out = []
    for key, v in zip(axis.keys, per_key):
        table, k = key.split(".", 1) if "." in key else ("scenario", key)
        current = base_data.get(table, {}).get(k)
        if isinstance(current, list) and not isinstance(v, list):
            v = [v] * len(current)
        out.append(f"{key}={_toml_value(v)}")
    return out


def resolve_scenario(name: str, sweep_path: Path | None) -> str:
    p = Path(name)
    if not p.suffix:
        return name
    if not p.is_absolute() and sweep_path is not None:
        p = sweep_path.parent / p
    return str(p.resolve())


def find(name_or_path: str | Path) -> Path:
    """A sweep file by path, or by name in ``sweeps/``."""
    p = Path(name_or_path)
    if p.suffix or p.exists():
        if not p.exists():
            raise SweepError(f"sweep file {str(p)!r} not found")
        return p
    q = SWEEP_DIR / f"{p}.toml"
    if not q.exists():
        known = sorted(x.stem for x in SWEEP_DIR.glob("*.toml"))
        raise SweepError(f"sweep {str(p)!r} not found; known: {', '.join(known)}")
    return q


def load(path: str | Path, extra_sets: list[str] | None = None) -> Spec:
    """Read and check a sweep file (``extra_sets`` are appended to ``sweep.set``)."""
    path = find(path)
    text = path.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: {exc}") from None
    return parse(data, str(path), extra_sets, text=text, path=path)


def parse(data: dict, source: str = "<dict>", extra_sets: list[str] | None = None, text: str = "",
          path: Path | None = None) -> Spec:
    src = source
    for t in data:
        if t not in _TABLES:
            raise SweepError(f"{src}: unknown table [{t}]; known: {', '.join(_TABLES)}")
        if not isinstance(data[t], dict):
            raise SweepError(f"{src}: {t} must be a table")
    sw = data.get("sweep")
    if sw is None:
        raise SweepError(f"{src}: missing table [sweep]")
    for k, v in sw.items():
        if k not in _SWEEP_KEYS:
            raise SweepError(f"{src}: sweep: unknown key {k!r}; allowed: {', '.join(_SWEEP_KEYS)}")
        if isinstance(v, bool) or not isinstance(v, _SWEEP_KEYS[k]):
            raise SweepError(f"{src}: sweep.{k} = {v!r}: expected {_SWEEP_KEYS[k].__name__}")
    for k in ("name", "scenario"):
        if k not in sw:
            raise SweepError(f"{src}: sweep: missing key {k!r}")
    controllers = sw.get("controllers", list(CONTROLLERS))
    if not controllers or len(set(controllers)) != len(controllers):
        raise SweepError(f"{src}: sweep.controllers = {controllers!r}: expected distinct controllers")
    for c in controllers:
        if c not in CONTROLLERS:
            raise SweepError(f"{src}: sweep.controllers: unknown controller {c!r}; expected {', '.join(CONTROLLERS)}")
    sets = list(sw.get("set", [])) + list(extra_sets or [])
    if not all(isinstance(s, str) for s in sets):
        raise SweepError(f"{src}: sweep.set: expected strings table.key=value")
    scen = resolve_scenario(sw["scenario"], path)
    try:
        base = scenario_mod.load(scen, sets)
    except ScenarioError as exc:
        raise SweepError(f"{src}: sweep.scenario / sweep.set: {exc}") from None

    fixed, axes, dists, order = {}, [], [], []
    for name, v in data.get("plant", {}).items():
        kind, val = _plant_entry(src, name, v)
        order.append(name)
        if kind == "fixed":
            fixed[name] = val
        elif kind == "grid":
            axes.append(Axis(name, True, (name,), tuple(val)))
        else:
            dists.append(val)
    for name, t in data.get("grid", {}).items():
        if name in order:
            raise SweepError(f"{src}: grid.{name}: the name is already a [plant] parameter")
        axes.append(_axis(src, name, t, base.data))
    try:                                   # fixed values together with the scenario's [params]
        _params.pack({**base.data.get("params", {}), **fixed})
    except ParameterError as exc:
        raise SweepError(f"{src}: [plant]: {exc}") from None

    samples, seed = sw.get("samples"), sw.get("seed")
    if dists:
        for k, v in (("samples", samples), ("seed", seed)):
            if v is None:
                raise SweepError(f"{src}: sweep: missing key {k!r} (needed by the distributions of "
                                 f"{', '.join(d.name for d in dists)})")
        if samples < 1:
            raise SweepError(f"{src}: sweep.samples = {samples}: expected at least 1")
        if seed < 0:
            raise SweepError(f"{src}: sweep.seed = {seed}: expected a non-negative integer")
    elif samples is not None:
        raise SweepError(f"{src}: sweep.samples = {samples}: no [plant] parameter has a distribution "
                         f"(runs are deterministic: a grid needs no samples)")
    spec = Spec(sw["name"], src, scen, sets, list(controllers), fixed, axes, dists,
                samples if dists else None, seed, sw.get("description", ""), text, base, order)
    return spec


# --------------------------------------------------------------------------- expansion

def run_id(scenario_data: dict, controller: str, plant: dict, seed) -> str:
    """A run's id: the first 16 hex digits of SHA-256 over what defines the run."""
    blob = json.dumps({"scenario": scenario_data, "controller": controller,
                       "plant": {k: float(v) for k, v in sorted(plant.items())}, "seed": seed},
                      sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def expand(spec: Spec) -> list[dict]:
    """Every run of the sweep, as a task (a plain dict a worker runs; see :mod:`.worker`).

    Each scenario variant (one per level of the grid axes) is validated here, so a bad
    grid value is refused before anything runs.  A task holds the resolved scenario
    tables, so a worker needs no files, and a row is reproducible from its task alone.
    """
    base = spec._base
    plant_axes = [a for a in spec.axes if a.plant]
    scen_axes = [a for a in spec.axes if not a.plant]
    variants = {}
    for combo in itertools.product(*(range(len(a.values)) for a in scen_axes)):
        sets = list(spec.sets)
        for a, i in zip(scen_axes, combo):
            sets += axis_overrides(a, a.values[i], base.data)
        try:
            sc = scenario_mod.validate(scenario_mod.apply_overrides(base.raw, sets, source="grid"),
                                       base.source)
        except (ScenarioError, ParameterError) as exc:
            lv = ", ".join(f"{a.name} = {a.values[i]!r}" for a, i in zip(scen_axes, combo))
            raise SweepError(f"{spec.source}: grid point ({lv}): {exc}") from None
        variants[combo] = (sets, sc.data)
    samples = range(spec.samples) if spec.dists else [None]
    seeds = {j: (spec.sample_seed(j) if j is not None else None) for j in samples}
    draws = {j: (spec.draw(seeds[j]) if j is not None else {}) for j in samples}
    tasks, seen = [], set()
    for pcombo in itertools.product(*(range(len(a.values)) for a in plant_axes)):
        grid_plant = {a.name: a.values[i] for a, i in zip(plant_axes, pcombo)}
        for combo, (sets, data) in variants.items():
            levels = {a.name: a.values[i] for a, i in zip(scen_axes, combo)}
            for j in samples:
                plant = {**spec.fixed, **grid_plant, **draws[j]}
                plant = {n: plant[n] for n in spec.plant_names}
                try:
                    _params.pack({**data.get("params", {}), **plant})
                except ParameterError as exc:
                    raise SweepError(f"{spec.source}: run with plant {plant}: {exc}") from None
                for ctl in spec.controllers:
                    rid = run_id(data, ctl, plant, seeds[j])
                    if rid in seen:
                        raise SweepError(f"{spec.source}: two runs with identical settings (id {rid}): "
                                         f"a grid lists a value twice?")
                    seen.add(rid)
                    tasks.append({"id": rid, "seed": seeds[j], "sample": j, "controller": ctl,
                                  "plant": plant, "levels": copy.deepcopy(levels), "sets": sets,
                                  "scenario": copy.deepcopy(data), "source": base.source,
                                  "sweep": spec.name})
    return tasks


def variant_key(task: dict) -> str:
    """The scenario variant of a task (what ``sim.prepare`` depends on)."""
    return hashlib.sha256(json.dumps(task["scenario"], sort_keys=True).encode()).hexdigest()[:16]
