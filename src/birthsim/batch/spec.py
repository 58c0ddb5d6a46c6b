"""Sweep files: what a batch study varies, read from TOML, checked key by key, expanded into runs.

A sweep file has three tables, read through the schemas of :mod:`birthsim.settings`
(:class:`SweepTable`, :class:`PlantGrid`, the distributions of :data:`DISTS`,
:class:`GridAxis`; :func:`describe` lists their keys): an unknown table or key, a wrong
type or a value out of its bounds is an error that names the key, the value and the bound.

``[sweep]``
    ``name`` (str, required), ``description`` (str), ``scenario`` (required: a name in
    ``scenarios/`` or a ``.toml`` path, relative to the sweep file), ``set`` (list of
    ``table.key=value`` scenario overrides, as ``--set`` of ``birthsim.run``),
    ``controllers`` (default both), ``samples`` and ``seed`` (ints; required when, and
    only when, a parameter has a distribution).

``[plant]``: one entry per varied plant parameter (names and bounds of
    ``birthsim_models.params``; not the controller's ``ctl_*`` and gains).  The variation
    goes into the plant's parameter vector only (``p_plant``); the controller keeps its
    nominal model (``p_ctl``), so the sweep measures the closed loop under model error.  An entry is one of::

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
restarted sweep knows what is done.  A sweep of more than :data:`RUNS_MAX` runs (the product of
its sizes: each axis may be within its bound and the product not) is refused when it is read,
before any run is made; :func:`iter_tasks` makes the runs one at a time (``--list`` streams).
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Mapping

import numpy as np

from birthsim_models import params as _params

from .. import inputs, scenario as scenario_mod, settings
from ..errors import ParameterError, ScenarioError
from ..scenario import SEED_MAX, Scenario
from ..settings import REQUIRED, Invalid, entries, setting, table
from birthsim_models.controller_table import NAMES as CONTROLLERS

SWEEP_DIR = Path(__file__).resolve().parents[3] / "sweeps"

# Parameters only the controllers read (besides the ctl_ ones), refused in [plant].
CONTROLLER_GAINS = ("C3", "C4", "Ki3", "C7", "C8", "Ki7")
SAMPLES_MAX = 1_000_000      # a million runs per grid point and controller is days of computing: a typo   [own]
# runs of one sweep (grid product x samples x controllers x scenarios), refused before expansion: each
# bounded axis may be fine and their product not (three axes of 1,000 levels are 10^9 runs).  100,000
# runs of make sweep's kind (300 runs in 15 s on 2 cores) are 1.4 h; the runner holds every task in
# memory, about 35 KB each with its scenario tables (measured on sweeps/monte_carlo.toml): 3.5 GB  [own]
RUNS_MAX = 100_000
LINSPACE_MAX = 10_000        # points of one linspace grid axis, likewise   [own]


class SweepError(settings.SettingError):
    """A malformed sweep file, or a sweep that cannot run; the message names the key."""


# --------------------------------------------------------------------------- schemas

_Table = settings.schema_base(SweepError)


@dataclass(frozen=True)
class SweepTable(_Table):
    """``[sweep]``: what is run."""

    name: str = setting(REQUIRED, "-", None, "the sweep's name (output folder runs/sweeps/NAME)", "-")
    description: str = setting("", "-", None, "one line for the summary", "-")
    scenario: str = setting("", "-", None, "a name in scenarios/ or a .toml path (relative to the sweep file)",
                            "-")
    scenarios: tuple[str, ...] = setting((), "-", None, "several scenarios instead of one: every run of the sweep "
                                         "for each (a column 'scenario' tells them apart)", "-")
    set: tuple[str, ...] = setting((), "-", None, "scenario overrides table.key=value, as --set of birthsim.run", "-")
    controllers: tuple[str, ...] = setting(CONTROLLERS, "-", None, "the controllers to run, distinct",
                                           "sim.CONTROLLERS", choices=CONTROLLERS, min_length=1)
    samples: int | None = setting(None, "-", (1, SAMPLES_MAX), "plant samples; with, and only with, a distribution",
                                  "-")
    seed: int | None = setting(None, "-", (0, SEED_MAX), "seed of the samples; with, and only with, a distribution",
                               "[own] explicit, so that a sweep is reproducible from its file")

    def validate(self):
        if len(set(self.controllers)) != len(self.controllers):
            raise Invalid(f"{{0}} = {list(self.controllers)!r}: expected distinct controllers", "controllers")
        if bool(self.scenario) == bool(self.scenarios):
            raise Invalid("give one of {0} (a name) or {1} (a list of names)", "scenario", "scenarios")
        if len(set(self.scenarios)) != len(self.scenarios):
            raise Invalid(f"{{0}} = {list(self.scenarios)!r}: expected distinct scenarios", "scenarios")

    @property
    def names(self) -> tuple[str, ...]:
        """The scenarios of the sweep, in file order."""
        return self.scenarios or (self.scenario,)


class _Grid(_Table):
    """A grid of levels: ``values``, or ``linspace = [start, stop, number]`` (declared by each grid)."""

    def validate(self):
        if (self.values is None) == (self.linspace is None):
            raise Invalid("give one of {0}, {1}", "values", "linspace")
        g = self.linspace
        if g is not None and not (g[2].is_integer() and 1 <= g[2] <= LINSPACE_MAX):
            raise Invalid(f"{{0}} = {settings.toml_value(list(g))}: expected [start, stop, number], number a "
                          f"whole number in [1, {LINSPACE_MAX}]", "linspace")


@dataclass(frozen=True)
class PlantGrid(_Grid):
    """A ``[plant]`` grid as a table: ``{ values = [...] }`` or ``{ linspace = [start, stop, number] }``."""

    values: tuple[float, ...] | None = setting(None, "(the parameter's)", None, "the grid's values", "-",
                                               min_length=1)
    linspace: tuple[float, ...] | None = setting(None, "(the parameter's)", None, "[start, stop, number]", "-",
                                                 length=3)


@dataclass(frozen=True)
class UniformDist(_Table):
    """``dist = "uniform"`` on [low, high] (inside the parameter's bounds)."""

    type: ClassVar[str] = "uniform"
    low: float = setting(REQUIRED, "(the parameter's)", None, "lower end", "-")
    high: float = setting(REQUIRED, "(the parameter's)", None, "upper end", "-")


@dataclass(frozen=True)
class NormalDist(_Table):
    """``dist = "normal"``, truncated to [low, high] (default: the parameter's bounds)."""

    type: ClassVar[str] = "normal"
    mean: float = setting(REQUIRED, "(the parameter's)", None, "mean, inside [low, high]", "-")
    std: float = setting(REQUIRED, "(the parameter's)", (0.0, None), "standard deviation", "-", open="lo")
    low: float | None = setting(None, "(the parameter's)", None, "truncation; default the parameter's lower bound", "-")
    high: float | None = setting(None, "(the parameter's)", None, "truncation; default its upper bound", "-")


@dataclass(frozen=True)
class LognormalDist(_Table):
    """``dist = "lognormal"``: log(value) normal around log(median), truncated to [low, high]."""

    type: ClassVar[str] = "lognormal"
    median: float = setting(REQUIRED, "(the parameter's)", (0.0, None), "median, inside [low, high]", "-", open="lo")
    sigma: float = setting(REQUIRED, "-", (0.0, None), "standard deviation of log(value)", "-", open="lo")
    low: float | None = setting(None, "(the parameter's)", None, "truncation; default the parameter's lower bound", "-")
    high: float | None = setting(None, "(the parameter's)", None, "truncation; default its upper bound", "-")


DISTS = {"uniform": UniformDist, "normal": NormalDist, "lognormal": LognormalDist}


@dataclass(frozen=True)
class GridAxis(_Grid):
    """``[grid.AXIS]``: scenario entries set together to each level."""

    set: tuple[str, ...] = setting(REQUIRED, "-", None, "scenario keys table.key (as --set)", "-", min_length=1)
    values: tuple | None = setting(None, "-", None, "the levels: a scalar (fills a list entry), or a list with one "
                                   "value per key", "-", min_length=1)
    linspace: tuple[float, ...] | None = setting(None, "-", None, "[start, stop, number] instead of values", "-",
                                                 length=3)
    labels: tuple[str, ...] = setting((), "-", None, "a name per level, for the tables, the CSV and the figures "
                                      "(default: the values)", "-")


@dataclass(frozen=True)
class SweepFile(_Table):
    """A sweep file: ``[sweep]``, ``[plant]``, ``[grid.AXIS]``."""

    sweep: SweepTable = table(SweepTable, "what is run")
    plant: Mapping = entries("one entry per varied plant parameter: a number, a list, or a table (PlantGrid or a dist)",
                             "birthsim_models.params")
    grid: Mapping = entries("one table per grid axis (GridAxis)", "-")


def describe() -> list[settings.Entry]:
    """Every key of a sweep file's own tables (``[sweep]``; ``[plant]`` and ``[grid]`` entries are listed apart)."""
    return (settings.describe(SweepFile) + settings.describe(PlantGrid, "plant.NAME.")
            + [e for name, cls in DISTS.items() for e in settings.describe(cls, f"plant.NAME.[dist = {name}].")]
            + settings.describe(GridAxis, "grid.AXIS."))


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
        # the standard normal's cdf and ppf: what scipy.stats.norm calls, bit for bit, without the 0.7 s import
        from scipy.special import ndtr, ndtri
        lo, hi = (self.low, self.high) if self.kind == "normal" else \
                 (math.log(self.low) if self.low > 0 else -math.inf, math.log(self.high))
        a, b = ndtr((lo - self.loc) / self.scale), ndtr((hi - self.loc) / self.scale)
        z = self.loc + self.scale * float(ndtri(a + u * (b - a)))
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
    labels: tuple = ()

    def level(self, i: int):
        """How level ``i`` is shown: its label, else its value."""
        return self.labels[i] if self.labels else self.values[i]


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
    _base: object = field(default=None, repr=False)         # the (first) Scenario with the sweep's overrides
    _order: list = field(default_factory=list, repr=False)
    _raw: dict = field(default_factory=dict, repr=False)    # the (first) scenario file's tables, before any override
    _bases: list = field(default_factory=list, repr=False)  # (name, raw tables, Scenario) of every scenario

    @property
    def multi(self) -> bool:
        """The sweep runs several scenarios (a ``scenario`` level tells them apart)."""
        return len(self._bases) > 1

    @property
    def columns(self) -> list[str]:
        """The varied (and fixed) quantities, one CSV column each, in file order."""
        return (["scenario"] if self.multi else []) + self.plant_names + [a.name for a in self.axes if not a.plant]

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
        n = len(self.controllers) * (self.samples or 1) * max(1, len(self._bases))
        for a in self.axes:
            n *= len(a.values)
        return n


# --------------------------------------------------------------------------- parsing

def _linspace(v) -> list[float]:
    return [float(x) for x in np.linspace(v[0], v[1], int(v[2]))]


def _plant_param(src: str, name: str):
    """The parameter a ``[plant]`` entry varies: known to the model's table and read by the plant."""
    if name not in _params.BY_NAME:
        raise SweepError(f"{src}: unknown key {name!r} in [plant]; known: {', '.join(_params.NAMES)}")
    if name.startswith("ctl_") or name in CONTROLLER_GAINS:
        raise SweepError(f"{src}: plant.{name}: {name!r} is read by the controller only (it would not change the "
                         f"plant); grid it with [grid.{name}] set = [\"ctl_params.{name}\"]")
    return _params.BY_NAME[name]


def _in_param(src: str, key: str, par, v) -> float:
    """``v`` inside the bounds of the parameter ``par`` (the model's table), in the one error format."""
    return par.check(settings.number(v, key, par.unit, (par.lo, par.hi), src, SweepError))


def _plant_entry(src: str, name: str, v):
    """('fixed', value) | ('grid', values) | ('dist', Dist) of one ``[plant]`` entry."""
    where = f"plant.{name}"
    par = _plant_param(src, name)
    if _is_num(v):
        return "fixed", _in_param(src, where, par, v)
    if isinstance(v, list):
        if not v:
            raise SweepError(f"{src}: {where} = []: a grid needs at least one value")
        return "grid", [_in_param(src, f"{where}[{i}]", par, x) for i, x in enumerate(v)]
    if not isinstance(v, dict):
        raise SweepError(f"{src}: {where} = {v!r}: expected a number, a list, or a table (values, linspace or dist)")
    if "dist" in v:
        return "dist", _dist(src, where, par, settings.parse_variant(DISTS, v, src, where, "dist", error=SweepError))
    g = settings.parse(PlantGrid, v, src, path=where)
    values = list(g.values) if g.values is not None else _linspace(g.linspace)
    return "grid", [_in_param(src, f"{where}.values[{i}]", par, x) for i, x in enumerate(values)]


def _dist(src: str, where: str, par, d) -> Dist:
    """The truncated distribution of ``d`` (a DISTS schema), its bounds inside the parameter's."""
    low = par.lo if d.low is None else _in_param(src, f"{where}.low", par, d.low)
    high = par.hi if d.high is None else _in_param(src, f"{where}.high", par, d.high)
    if not low < high:
        raise SweepError(f"{src}: {where}.low = {low:g} {par.unit} must be below {where}.high = {high:g} {par.unit}")
    centre = {"uniform": None, "normal": "mean", "lognormal": "median"}[d.type]
    if centre and not low <= getattr(d, centre) <= high:
        raise SweepError(f"{src}: {where}.{centre} = {getattr(d, centre):g} {par.unit} is outside its bounds "
                         f"[low, high] = [{low:g}, {high:g}] {par.unit}")
    if d.type == "uniform":
        return Dist(par.name, "uniform", low, high)
    if d.type == "normal":
        return Dist(par.name, "normal", low, high, d.mean, d.std)
    return Dist(par.name, "lognormal", low, high, math.log(d.median), d.sigma)


def _plant(src: str, plant: Mapping):
    """(fixed, plant grid axes, distributions, names in file order) of ``[plant]``."""
    fixed, axes, dists, order = {}, [], [], []
    for name, v in plant.items():
        kind, val = _plant_entry(src, name, v)
        order.append(name)
        if kind == "fixed":
            fixed[name] = val
        elif kind == "grid":
            axes.append(Axis(name, True, (name,), tuple(val)))
        else:
            dists.append(val)
    return fixed, axes, dists, order


def _axis(src: str, name: str, t, base: Scenario) -> Axis:
    """One ``[grid.NAME]`` axis; its keys must be scenario settings (checked against the base scenario's variants)."""
    where = f"grid.{name}"
    g = settings.parse(GridAxis, t, src, path=where)
    keys = list(g.set)
    values = list(g.values) if g.values is not None else _linspace(g.linspace)
    for k in keys:                      # names the unknown scenario key
        try:
            settings.check_key(Scenario, base.tables, k, source=f"{src}: {where}.set")
        except ScenarioError as exc:
            raise SweepError(str(exc)) from None
    for v in values:
        if len(keys) > 1 and isinstance(v, list) and len(v) != len(keys):
            raise SweepError(f"{src}: {where}.values: {v!r} has {len(v)} entries for {len(keys)} keys {keys}")
        try:
            settings.toml_value(v)
        except TypeError:
            raise SweepError(f"{src}: {where}.values: {v!r} is not a scenario value "
                             f"(number, string, boolean or list)") from None
    if g.labels and len(g.labels) != len(values):
        raise SweepError(f"{src}: {where}.labels: {len(g.labels)} labels for {len(values)} levels")
    if len(set(g.labels)) != len(g.labels):
        raise SweepError(f"{src}: {where}.labels: {list(g.labels)!r}: expected distinct labels")
    return Axis(name, False, tuple(keys), tuple(values), tuple(g.labels))


def _grid(src: str, grid: Mapping, plant_names: list, base: Scenario) -> list[Axis]:
    axes = []
    for name, t in grid.items():
        if name in plant_names:
            raise SweepError(f"{src}: grid.{name}: the name is already a [plant] parameter")
        if name == "scenario":
            raise SweepError(f"{src}: grid.{name}: the name is reserved (the column of sweep.scenarios)")
        axes.append(_axis(src, name, t, base))
    return axes


def _base_scenario(src: str, scen: str, sweep_sets, extra_sets) -> tuple[dict, Scenario]:
    """(the scenario file's tables, the Scenario with ``sweep.set`` and then the command line's ``--set``)."""
    try:
        raw, scen_source = scenario_mod.read(scen)
    except ScenarioError as exc:
        raise SweepError(f"{src}: sweep.scenario: {exc}") from None
    try:
        tables, origins = settings.merge(Scenario, raw, sweep_sets, f"{src}: sweep.set")
        return raw, scenario_mod.validate(tables, scen_source, extra_sets, "--set", origins)
    except ScenarioError as exc:
        raise SweepError(str(exc)) from None


def _check_fixed(src: str, base: Scenario, fixed: dict) -> None:
    """The fixed plant values together with the scenario's ``[params]`` (relations such as S_n < S_p)."""
    try:
        _params.pack({**base.params, **fixed})
    except ParameterError as exc:
        raise SweepError(f"{src}: [plant]: {exc}") from None


def _samples(src: str, sw: SweepTable, dists: list) -> tuple[int | None, int | None]:
    """``sweep.samples`` and ``sweep.seed``: required with a distribution, refused without."""
    if dists:
        for k in ("samples", "seed"):
            if getattr(sw, k) is None:
                raise SweepError(f"{src}: missing key {k!r} in [sweep] (needed by the distributions of "
                                 f"{', '.join(d.name for d in dists)})")
        return sw.samples, sw.seed
    if sw.samples is not None:
        raise SweepError(f"{src}: sweep.samples = {sw.samples}: no [plant] parameter has a distribution "
                         f"(runs are deterministic: a grid needs no samples)")
    return None, sw.seed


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
    data, text = inputs.read_toml(path, inputs.SWEEP_MAX, SweepError)      # a regular file, capped, text
    return parse(data, str(path), extra_sets, text=text, path=path)


def parse(data: dict, source: str = "<dict>", extra_sets: list[str] | None = None, text: str = "",
          path: Path | None = None) -> Spec:
    """A checked :class:`Spec` from a sweep file's tables (``extra_sets``: the command line's ``--set``)."""
    f = settings.parse(SweepFile, data, source)
    sw = f.sweep
    bases = []
    for name in sw.names:
        scen = resolve_scenario(name, path)
        raw, base = _base_scenario(source, scen, list(sw.set), list(extra_sets or []))
        bases.append((Path(name).stem, raw, base))
    if len({b[0] for b in bases}) != len(bases):
        raise SweepError(f"{source}: sweep.scenarios = {list(sw.names)!r}: two scenarios of one name")
    fixed, axes, dists, order = _plant(source, f.plant)
    grid = [_grid(source, f.grid, order, base) for _, _, base in bases]     # every key valid in every scenario
    axes += grid[0]
    for _, _, base in bases:
        _check_fixed(source, base, fixed)
    samples, seed = _samples(source, sw, dists)
    first = resolve_scenario(sw.names[0], path)
    spec = Spec(sw.name, source, first, list(sw.set) + list(extra_sets or []), list(sw.controllers), fixed, axes,
                dists, samples, seed, sw.description, text, bases[0][2], order, bases[0][1], bases)
    check_size(spec)
    return spec


def check_size(spec: Spec) -> None:
    """Refuse a sweep of more than :data:`RUNS_MAX` runs, from its sizes alone (nothing is expanded)."""
    n = spec.n_runs
    if n > RUNS_MAX:
        grid = " x ".join(f"{len(a.values)} ({a.name})" for a in spec.axes) or "1"
        raise SweepError(f"{spec.source}: the sweep is {n} runs (grid {grid} x samples {spec.samples or 1} x "
                         f"controllers {len(spec.controllers)} x scenarios {max(1, len(spec._bases))}), above "
                         f"the cap of {RUNS_MAX} runs (birthsim.batch.spec.RUNS_MAX)")


# --------------------------------------------------------------------------- expansion

def run_id(scenario_data: dict, controller: str, plant: dict, seed) -> str:
    """A run's id: the first 16 hex digits of SHA-256 over what defines the run."""
    blob = json.dumps({"scenario": scenario_data, "controller": controller,
                       "plant": {k: float(v) for k, v in sorted(plant.items())}, "seed": seed},
                      sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def axis_overrides(axis: Axis, value, base: Scenario) -> list[str]:
    """The ``table.key=value`` overrides of one grid level; a scalar fills a list setting (one per period)."""
    per_key = value if (len(axis.keys) > 1 and isinstance(value, list)) else [value] * len(axis.keys)
    out = []
    for key, v in zip(axis.keys, per_key, strict=True):
        try:
            current = settings.get(base, key if "." in key else f"{Scenario.SHORTHAND}.{key}")
        except (AttributeError, KeyError):
            current = None
        if isinstance(current, tuple) and not isinstance(v, list):
            v = [v] * len(current)
        out.append(f"{key}={settings.toml_value(v)}")
    return out


def _variant_keys(spec: Spec):
    """(name, raw tables, base Scenario, grid-axis levels) of every scenario variant, in sweep order."""
    scen_axes = [a for a in spec.axes if not a.plant]
    for name, raw, base in spec._bases or [(Path(spec.scenario).stem, spec._raw, spec._base)]:
        for combo in itertools.product(*(range(len(a.values)) for a in scen_axes)):
            yield name, raw, base, combo


def _variant(spec: Spec, raw: dict, base: Scenario, combo: tuple) -> tuple[list, Scenario]:
    """(overrides, Scenario) of one scenario variant, checked; SweepError naming the grid point."""
    scen_axes = [a for a in spec.axes if not a.plant]
    sets = list(spec.sets)
    for a, i in zip(scen_axes, combo, strict=True):
        sets += axis_overrides(a, a.values[i], base)
    lv = ", ".join(f"{a.name} = {a.level(i)!r}" for a, i in zip(scen_axes, combo, strict=True))
    try:
        return sets, scenario_mod.validate(raw, base.source, sets, f"{spec.source}: grid point ({lv})")
    except ScenarioError as exc:
        raise SweepError(str(exc)) from None


def _variants(spec: Spec) -> dict:
    """{(scenario, grid-axis levels): (overrides, Scenario)}: every scenario variant, checked before anything runs."""
    check_size(spec)
    return {(name, combo): _variant(spec, raw, base, combo) for name, raw, base, combo in _variant_keys(spec)}


def expand(spec: Spec) -> list[dict]:
    """Every run of the sweep, as a task (a plain dict a worker runs; see :mod:`.worker`).

    Each scenario variant (one per level of the grid axes) is validated here, so a bad
    grid value is refused before anything runs.  A task holds the resolved scenario
    tables, so a worker needs no files, and a row is reproducible from its task alone.
    A sweep of more than :data:`RUNS_MAX` runs is refused before any is made.
    """
    return list(iter_tasks(spec, _variants(spec)))     # every grid point checked before the first task


def iter_tasks(spec: Spec, variants: dict | None = None):
    """The tasks of :func:`expand`, one at a time, in the same order (``--list`` prints them as they come).

    Each scenario variant is checked when its first task is made (and remembered), so a bad
    grid point stops the iteration there.  A sweep of more than :data:`RUNS_MAX` runs is
    refused before the first task.  ``variants``: those already checked (:func:`_variants`).
    """
    check_size(spec)
    plant_axes = [a for a in spec.axes if a.plant]
    scen_axes = [a for a in spec.axes if not a.plant]
    variants = {} if variants is None else variants
    samples = range(spec.samples) if spec.dists else [None]
    seeds = {j: (spec.sample_seed(j) if j is not None else None) for j in samples}
    draws = {j: (spec.draw(seeds[j]) if j is not None else {}) for j in samples}
    seen = set()
    for pcombo in itertools.product(*(range(len(a.values)) for a in plant_axes)):
        grid_plant = {a.name: a.values[i] for a, i in zip(plant_axes, pcombo, strict=True)}
        for name, raw, base, combo in _variant_keys(spec):
            if (name, combo) not in variants:
                variants[(name, combo)] = _variant(spec, raw, base, combo)
            sets, sc = variants[(name, combo)]
            levels = {a.name: a.level(i) for a, i in zip(scen_axes, combo, strict=True)}
            if spec.multi:
                levels = {"scenario": name, **levels}
            for j in samples:
                plant = {**spec.fixed, **grid_plant, **draws[j]}
                plant = {n: plant[n] for n in spec.plant_names}
                try:
                    _params.pack({**sc.params, **plant})
                except ParameterError as exc:
                    raise SweepError(f"{spec.source}: run with plant {plant}: {exc}") from None
                for ctl in spec.controllers:
                    rid = run_id(sc.tables, ctl, plant, seeds[j])
                    if rid in seen:
                        raise SweepError(f"{spec.source}: two runs with identical settings (id {rid}): "
                                         f"a grid lists a value twice?")
                    seen.add(rid)
                    yield {"id": rid, "seed": seeds[j], "sample": j, "controller": ctl,
                           "plant": plant, "levels": copy.deepcopy(levels), "sets": sets,
                           "scenario": copy.deepcopy(sc.tables), "source": sc.source,
                           "sweep": spec.name}


def variant_key(task: dict) -> str:
    """The scenario variant of a task (what ``sim.prepare`` depends on)."""
    return hashlib.sha256(json.dumps(task["scenario"], sort_keys=True).encode()).hexdigest()[:16]
