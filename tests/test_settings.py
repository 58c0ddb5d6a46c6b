"""The one configuration mechanism (birthsim.settings): schemas, parser, overrides, one error format.

A toy schema exercises the mechanism on its own; the real schemas (scenario, loop, rig,
sweep files) are checked for completeness: every key has a unit, a doc and a source, every
number has bounds, and every default lies inside them.
"""
from __future__ import annotations

import math
import pickle
import re
import tomllib
from dataclasses import dataclass
from typing import ClassVar, Mapping

import pytest

from birthsim import scenario, settings
from birthsim.rt import config
from birthsim.settings import REQUIRED, Invalid, SettingError, param_table, setting, table, variant
from birthsim.batch import spec as spec_mod
from birthsim_models import params


@dataclass(frozen=True)
class Inner(settings.Table):
    gain: float = setting(2.0, "N/m", (0.0, 10.0), "a gain", "test", open="lo")


@dataclass(frozen=True)
class Step(settings.Table):
    type: ClassVar[str] = "step"
    at: float = setting(1.0, "s", (0.0, 5.0), "step time", "test")


@dataclass(frozen=True)
class Ramp(settings.Table):
    type: ClassVar[str] = "ramp"
    rate: float = setting(1.0, "1/s", (0.0, None), "slope", "test")
    levels: tuple[float, ...] = setting([1.0, 2.0], "V", (0.0, 10.0), "levels", "test", min_length=1)

    def validate(self):
        if sorted(self.levels) != list(self.levels):
            raise Invalid("{0} must be increasing", "levels")


@dataclass(frozen=True)
class Toy(settings.Table):
    NAME: ClassVar[str] = "toy"
    n: int = setting(3, "-", (1, 10), "a count", "test")
    lo: float = setting(0.1, "s", (0.0, 1.0), "low", "test")
    hi: float = setting(0.5, "s", (0.0, 1.0), "high", "test")
    mode: str = setting("a", "-", None, "a choice", "test", choices=("a", "b"))
    tag: str = setting(REQUIRED, "-", None, "required", "test")
    inner: Inner = table(Inner, "nested")
    shape: Step | Ramp = variant({"step": Step, "ramp": Ramp}, "step", "variant")
    p: Mapping[str, float] = param_table(params.PARAMS, "parameters", "birthsim_models.params")

    def validate(self):
        if not self.lo < self.hi:
            raise Invalid(f"{{0}} = {self.lo:g} s must be below {{1}} = {self.hi:g} s", "lo", "hi")


def parse(data, source="toy.toml", sets=()):
    data, origins = settings.merge(Toy, {"tag": "x", **data}, list(sets))
    return settings.parse(Toy, data, source, origins)


def test_defaults_types_and_normalisation():
    t = parse({"lo": 0, "inner": {"gain": 3}, "shape": {"type": "ramp", "levels": [1, 4]}, "p": {"M": 2}})
    assert t.lo == 0.0 and isinstance(t.lo, float) and t.hi == 0.5 and t.n == 3
    assert t.inner.gain == 3.0 and t.shape.type == "ramp" and t.shape.levels == (1.0, 4.0)
    assert dict(t.p) == {"M": 2.0}
    assert parse({}).shape == Step()                    # an absent variant table: the default variant
    with pytest.raises(AttributeError):                  # frozen
        t.lo = 0.2
    assert pickle.loads(pickle.dumps(t)) == t


@pytest.mark.parametrize("data, message", [
    ({"n": 11}, "toy.toml: n = 11 is outside [1, 10]"),
    ({"lo": -0.5}, "toy.toml: lo = -0.5 s is outside [0, 1] s"),
    ({"inner": {"gain": 0}}, "toy.toml: inner.gain = 0 N/m is outside (0, 10] N/m"),
    ({"shape": {"type": "ramp", "rate": -1}}, "toy.toml: shape.rate = -1 1/s is outside [0, inf) 1/s"),
    ({"shape": {"type": "ramp", "levels": [1, 20]}}, "toy.toml: shape.levels[1] = 20 V is outside [0, 10] V"),
    ({"shape": {"type": "ramp", "levels": []}}, "toy.toml: shape.levels = [] has 0 entries; expected at least 1"),
    ({"p": {"M": 1e3}}, "toy.toml: p.M = 1000 kg is outside [0.05, 50] kg"),
    ({"n": 2.0}, "toy.toml: n = 2.0 is not an integer"),
    ({"n": True}, "toy.toml: n = True is not an integer"),
    ({"lo": "0.1"}, "toy.toml: lo = '0.1' is not a number (s)"),
    ({"lo": True}, "toy.toml: lo = True is not a number (s)"),
    ({"lo": math.inf}, "toy.toml: lo = inf is not finite"),
    ({"lo": math.nan}, "toy.toml: lo = nan is not finite"),
    ({"mode": "c"}, "toy.toml: mode = 'c' is not one of: a, b"),
    ({"inner": 3}, "toy.toml: inner = 3 is not a table"),
    ({"nn": 3}, "toy.toml: unknown key 'nn' in [toy]; known: hi, inner, lo, mode, n, p, shape, tag"),
    ({"inner": {"gian": 1}}, "toy.toml: unknown key 'gian' in [inner]; known: gain"),
    ({"shape": {"rate": 1}}, "toy.toml: unknown key 'rate' in [shape] (type = 'step', the default); known: at, type"),
    ({"shape": {"type": "sine"}}, "toy.toml: shape.type = 'sine' is not one of: step, ramp"),
    ({"p": {"Mass": 1}}, "toy.toml: unknown key 'Mass' in [p]; known: " + ", ".join(params.NAMES)),
    ({"lo": 0.6}, "toy.toml: lo = 0.6 s must be below hi = 0.5 s"),
    ({"shape": {"type": "ramp", "levels": [2, 1]}}, "toy.toml: shape.levels must be increasing"),
], ids=lambda x: x if isinstance(x, str) else None)
def test_one_error_format(data, message):
    with pytest.raises(SettingError) as exc:
        parse(data)
    assert str(exc.value) == message


def test_required_key():
    with pytest.raises(SettingError, match=r"^toy.toml: missing key 'tag' in \[toy\]$"):
        settings.parse(Toy, {}, "toy.toml")


@pytest.mark.parametrize("data", [{"lo": 2.0}, {"inner": {"gain": -1}}, {"mode": "z"}, {"hi": 0.05},
                                  {"shape": {"type": "ramp", "levels": [3, 2]}}])
def test_same_message_from_a_file_and_from_set(data):
    """A TOML file and a ``--set`` of the same value give the same message, only the origin differs."""
    def flat(d, pre=""):
        for k, v in d.items():
            yield from (flat(v, f"{pre}{k}.") if isinstance(v, dict) and k != "shape" else [(f"{pre}{k}", v)])
    text = "tag = 'x'\n" + "".join(f"{k} = {settings.toml_value(v) if not isinstance(v, dict) else _inline(v)}\n"
                                   for k, v in flat(data))
    with pytest.raises(SettingError) as from_file:
        settings.parse(Toy, tomllib.loads(text), "toy.toml")
    sets = [f"{k}={settings.toml_value(v)}" for k, v in flat(data) if not isinstance(v, dict)]
    sets += [f"shape.{k}={settings.toml_value(v)}" for k, v in data.get("shape", {}).items()]
    with pytest.raises(SettingError) as from_set:
        parse({}, sets=sets)
    f, s = str(from_file.value), str(from_set.value)
    assert f.startswith("toy.toml: ") and s.startswith("--set: ")
    assert f.removeprefix("toy.toml: ") == s.removeprefix("--set: ")


def _inline(d):
    return "{ " + ", ".join(f"{k} = {settings.toml_value(v)}" for k, v in d.items()) + " }"


@pytest.mark.parametrize("item, message", [
    ("n", "--set 'n': expected key=value"),
    ("=3", "--set '=3': expected key=value"),
    ("inner..gain=1", "--set 'inner..gain=1': 'inner..gain' is not a key (table.key)"),
    ("lo.x=1", "--set 'lo.x=1': lo = 0.1 is not a table"),
])
def test_malformed_assignment(item, message):
    with pytest.raises(SettingError) as exc:
        settings.merge(Toy, {"lo": 0.1}, [item])
    assert str(exc.value) == message


def test_values_are_toml():
    assert settings.parse_value("2e-3") == 2e-3 and settings.parse_value("[1, 2]") == [1, 2]
    assert settings.parse_value("true") is True and settings.parse_value('"x y"') == "x y"
    assert settings.parse_value("impedance") == "impedance"          # a bare word is a string
    assert settings.parse_value("1\nw = 2") == "1\nw = 2"            # never more than one value


def test_override_an_object_and_cross_field_origin():
    t = parse({"lo": 0.2})
    u = settings.override(t, ["hi=0.9", "inner.gain=4", "shape.type=ramp", "shape.levels=[0, 5]"])
    assert (u.hi, u.inner.gain, u.shape.levels, u.lo) == (0.9, 4.0, (0.0, 5.0), 0.2) and t.hi == 0.5
    with pytest.raises(SettingError, match=r"^--set: lo = 0.2 s must be below hi = 0.1 s$"):
        settings.override(t, ["hi=0.1"])
    # a variant switched by --set names where the switch came from
    with pytest.raises(SettingError, match=r"unknown key 'at' in \[shape\] \(type = 'ramp', set by --set\)"):
        parse({"shape": {"at": 2.0}}, sets=["shape.type=ramp"])
    # an object's variant switched by an override starts from the new variant's defaults
    assert settings.override(t, ["shape.type=ramp"]).shape == Ramp()


def test_direct_construction_is_checked_too():
    with pytest.raises(SettingError, match=r"^Inner: gain = 20 N/m is outside \(0, 10\] N/m$"):
        Inner(gain=20)
    assert Inner(gain=3).gain == 3.0 and isinstance(Inner(gain=3).gain, float)


def test_check_key():
    settings.check_key(Toy, {}, "inner.gain")
    settings.check_key(Toy, {"shape": {"type": "ramp"}}, "shape.levels")
    settings.check_key(Toy, {}, "p.M")
    for key, message in (("inner.gian", "unknown key 'gian' in [inner]"),
                         ("shape.levels", "unknown key 'levels' in [shape] (type = 'step')"),
                         ("p.Mass", "unknown key 'Mass' in [p]"), ("inner", "inner is a table"),
                         ("lo.x", "lo is a value, not a table")):
        with pytest.raises(SettingError, match=re.escape(message)):
            settings.check_key(Toy, {}, key)


def test_describe_lists_every_key():
    keys = [e.key for e in settings.describe(Toy)]
    assert keys[:6] == ["n", "lo", "hi", "mode", "tag", "inner.gain"]
    assert {"shape.type", "shape.at", "shape.rate", "shape.levels", "p.M", "p.Ki7"} <= set(keys)
    e = {e.key: e for e in settings.describe(Toy)}
    assert (e["inner.gain"].unit, e["inner.gain"].default, e["inner.gain"].bounds) == ("N/m", 2.0, "(0, 10]")
    assert e["shape.rate"].variant == "type = ramp" and e["tag"].default is REQUIRED
    assert e["shape.type"].choices == ("step", "ramp")


# --------------------------------------------------------------------------- the real schemas

SCHEMAS = {"scenario": scenario.Scenario, "loop": config.LoopConfig, "rig": config.RigConfig,
           "sweep": spec_mod.SweepFile, "sweep plant grid": spec_mod.PlantGrid, "grid axis": spec_mod.GridAxis,
           **{f"dist {k}": v for k, v in spec_mod.DISTS.items()}}
ENTRIES = [(name, e) for name, schema in SCHEMAS.items() for e in settings.describe(schema)]


@pytest.mark.parametrize("name, entry", ENTRIES, ids=[f"{n}:{e.key}:{e.variant}" for n, e in ENTRIES])
def test_every_key_has_unit_doc_source_and_bounds(name, entry):
    assert entry.unit and entry.doc and entry.source, entry
    # a sweep's distribution keys are bounded by the varied parameter's own bounds (spec._dist)
    if entry.type in ("float", "int", "list of float", "list of int") and entry.unit != "(the parameter's)":
        assert entry.bounds, f"{name}: {entry.key} has no bounds"
        if entry.default is not REQUIRED:
            b = _bounds(entry.bounds)
            for v in (entry.default if isinstance(entry.default, tuple) else [entry.default]):
                assert v in b, f"{name}: default {entry.key} = {v} outside {entry.bounds}"


def _bounds(text):
    m = re.fullmatch(r"([\[(])(\S+), (\S+)([\])])", text)
    lo, hi = (None if x in ("-inf", "inf") else float(x) for x in m.group(2, 3))
    return settings.Bounds(lo, hi, m.group(1) == "(", m.group(4) == ")")


@pytest.mark.parametrize("name", ["sensor_timeout", "packet_age_max", "tracker_timeout", "packet_fault_hold",
                                  "arm_after", "auto_recover", "p_max", "p_min", "stroke_margin"])
def test_every_watchdog_setting_has_a_finite_upper_bound(name):
    e = {x.key: x for x in config.describe(config.LoopConfig)}[name]
    assert math.isfinite(_bounds(e.bounds).hi) and "bound" in e.source, e


@pytest.mark.parametrize("name", ["command_timeout", "max_catch_up", "interlock_hold", "p_interlock",
                                  "stroke_switch_margin"])
def test_every_rig_limit_has_a_finite_upper_bound(name):
    e = {x.key: x for x in config.describe(config.RigConfig)}[name]
    assert math.isfinite(_bounds(e.bounds).hi), e


def test_scenario_reference_lists_the_paper_defaults():
    e = {(x.key, x.variant): x for x in scenario.describe()}
    assert e[("force.F_x", "type = plateaus")].bounds == "[-500, 500]"
    assert e[("scenario.dt_plant", "")].default == 1e-4 and e[("scenario.name", "")].default is REQUIRED
    assert e[("params.M", "")].unit == "kg"
