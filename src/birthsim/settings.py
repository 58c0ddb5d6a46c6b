"""One mechanism for every configuration: typed, frozen schemas, one parser, one error format.

A *schema* is a frozen dataclass deriving from :class:`Table` whose fields are declared with

- :func:`setting`: a value (``float``, ``int``, ``str``, ``bool``, a ``tuple[...]`` list of
  them, or ``X | None``) with its unit, default, bounds, a one-line doc and a source tag;
- :func:`table`: a nested table (``[pressure]`` of the loop settings);
- :func:`variant`: a table with one schema per variant, chosen by a key (``type`` by
  default), e.g. ``[reference] type = "constant" | "tracking" | "circle"``;
- :func:`param_table`: names and values of :mod:`birthsim_models.params` (the parameter
  table already holds their units, defaults and bounds);
- :func:`entries`: a table whose entries the consumer reads itself (a sweep's ``[plant]``);
- :func:`meta`: data carried by the object that is not a setting (where it was read from).

Cross-field rules are a schema's :meth:`Table.validate`, which raises :class:`Invalid` naming
the keys involved.  Every instance is checked when it is made (``__post_init__``), so a
schema object is valid whichever way it was built.

The parser (:func:`parse`) reads a TOML table (or a dict); :func:`merge` applies
``--set key=value`` overrides to one (values parsed as TOML, ``table.key=value``, nested
as ``pressure.noise_v_rms=2e-3``), remembering where each overridden key came from;
:func:`override` applies overrides to an existing object.  Every refusal is a
:class:`SettingError` whose message names where the value came from, the key, the value and
the violated bound with its unit::

    disturbance.toml: force.F_x = -2000 N is outside [-500, 500] N
    --set: unknown key 'durtion' in [scenario]; known: description, dt_control, ...

:func:`describe` lists every key of a schema (unit, default, bounds, doc, source), for
generated documentation.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import numbers
import tomllib
import types
import typing
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

__all__ = ["REQUIRED", "Bounds", "Entry", "FrozenDict", "Invalid", "SettingError", "Table", "as_dict", "check",
           "check_key", "describe", "entries", "get", "merge", "meta", "number", "override", "param_table", "parse",
           "parse_assignments", "parse_param_assignments", "parse_value", "parse_variant", "schema_base",
           "setting", "table", "toml_value", "variant"]


class _Required:
    """The default of a key that has none: the file (or the caller) must give it."""

    def __repr__(self):
        return "REQUIRED"

    def __deepcopy__(self, memo):
        return self


REQUIRED: Any = _Required()


class SettingError(ValueError):
    """A key or a value that a schema refuses; the message names the key, the value and the bound."""


class Invalid(Exception):
    """Raised by :meth:`Table.validate`: ``text`` with ``{0}``, ``{1}``, ... for the ``keys``.

    The keys are relative to the table; the parser qualifies them (``settle`` becomes
    ``scenario.settle``) and prefixes where the first overridden one came from.
    """

    def __init__(self, text: str, *keys: str):
        super().__init__(text)
        self.text, self.keys = text, keys


# --------------------------------------------------------------------------- declarations

@dataclass(frozen=True)
class Bounds:
    """An interval; ``None`` is unbounded on that side; ``lo_open``/``hi_open`` exclude the end."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, v) -> bool:
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        if self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi):
            return False
        return True

    def __str__(self) -> str:
        lo = "-inf" if self.lo is None else _num(self.lo)
        hi = "inf" if self.hi is None else _num(self.hi)
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi_open or self.hi is None else "]"
        return f"{left}{lo}, {hi}{right}"


def _bounds(bounds, open_) -> Bounds | None:
    if bounds is None or isinstance(bounds, Bounds):
        return bounds
    lo, hi = bounds
    if open_ not in (None, "lo", "hi", "both"):
        raise ValueError(f"open = {open_!r}: expected 'lo', 'hi' or 'both'")
    return Bounds(lo, hi, open_ in ("lo", "both"), open_ in ("hi", "both"))


@dataclass(frozen=True)
class _Spec:
    """What :func:`setting` and friends attach to a dataclass field (``metadata['setting']``)."""

    kind: str                          # value | table | variant | params | entries | meta
    unit: str = "-"
    bounds: Bounds | None = None
    doc: str = ""
    source: str = ""
    choices: tuple | None = None       # allowed strings (value and list-of-string settings)
    length: int | None = None          # exact list length
    min_length: int = 0                # shortest list
    options: Mapping | None = None     # variant: name -> schema
    key: str = "type"                  # variant: the selecting key
    default_variant: str | None = None
    params: tuple | None = None        # params: birthsim_models.params.Param entries by name


def setting(default, unit: str = "-", bounds=None, doc: str = "", source: str = "", *, open: str | None = None,
            choices: Sequence[str] | None = None, length: int | None = None, min_length: int = 0):
    """Declare one setting of a schema (a dataclass field).

    Parameters
    ----------
    default
        The value when the key is absent; :data:`REQUIRED` if it must be given.  A list is
        stored as a tuple (schema objects are frozen).
    unit : str
        Physical unit (``"-"``: dimensionless; in parentheses: a description, not printed).
    bounds : tuple of (float or None, float or None) or Bounds, optional
        Closed ``(lo, hi)`` unless ``open`` is ``"lo"``, ``"hi"`` or ``"both"``; ``None``
        is unbounded on that side.  For a list, the bounds of each entry.
    doc, source : str
        One line of documentation; where the default comes from (``paper T3``, ``[own]``...).
    choices : sequence of str, optional
        The allowed strings (of a string setting or of each entry of a list of strings).
    length, min_length : int, optional
        The exact, or the smallest, number of entries of a list.

    Returns
    -------
    dataclasses.Field
        To be assigned in the class body: ``gain: float = setting(2.0, "N/m", (0, 10), ...)``.
    """
    if isinstance(default, list):
        default = tuple(default)
    spec = _Spec("value", unit, _bounds(bounds, open), doc, source, tuple(choices) if choices else None,
                 length, min_length)
    return dataclasses.field(default=default, metadata={"setting": spec})


def table(schema: type, doc: str = "", source: str = ""):
    """A nested table of schema ``schema`` (all its defaults when absent)."""
    return dataclasses.field(default_factory=schema, metadata={"setting": _Spec("table", doc=doc, source=source)})


def variant(options: Mapping[str, type], default: str, doc: str = "", source: str = "", key: str = "type"):
    """A table with one schema per variant, selected by ``key``; ``default`` when the key is absent."""
    if default not in options:
        raise ValueError(f"default variant {default!r} is not one of {', '.join(options)}")
    spec = _Spec("variant", doc=doc, source=source, options=dict(options), key=key, default_variant=default)
    return dataclasses.field(default_factory=options[default], metadata={"setting": spec})


def param_table(params: Sequence, doc: str = "", source: str = ""):
    """Overrides of a parameter vector: names, units and bounds from ``params`` (the model's table)."""
    spec = _Spec("params", doc=doc, source=source, params=tuple(params))
    return dataclasses.field(default_factory=FrozenDict, metadata={"setting": spec})


def entries(doc: str = "", source: str = ""):
    """A table whose entries the consumer checks itself (only its being a table is checked here)."""
    return dataclasses.field(default_factory=FrozenDict, metadata={"setting": _Spec("entries", doc=doc, source=source)})


def meta(default=None):
    """A field that is not a setting (e.g. where the object was read from): never parsed, not compared."""
    return dataclasses.field(default=default, compare=False, metadata={"setting": _Spec("meta")})


class FrozenDict(Mapping):
    """A read-only dict (for the parameter tables of a frozen schema object); picklable."""

    def __init__(self, *args, **kw):
        self._d = dict(*args, **kw)

    def __getitem__(self, k):
        return self._d[k]

    def __iter__(self) -> Iterator:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __hash__(self):
        return hash(tuple(sorted(self._d.items(), key=lambda kv: kv[0])))

    def __eq__(self, other):
        return isinstance(other, Mapping) and dict(self) == dict(other)

    def __repr__(self):
        return f"FrozenDict({self._d!r})"


class Table:
    """Base of every schema (subclasses are ``@dataclass(frozen=True)``).

    Class attributes a schema may set: ``NAME`` (how its root is named in messages, e.g.
    ``"loop"``), ``SHORTHAND`` (the table a key without a table goes to: ``--set
    duration=20`` is ``scenario.duration``), ``ERROR`` (the :class:`SettingError` subclass
    raised for it; :func:`schema_base` gives the schemas of one module theirs), ``BROADCAST``
    (list keys that share one length, e.g. one entry per period: a single number given for
    one of them fills it to the length of the others given as lists, else of its
    default; see :func:`_broadcast`).  A variant schema sets ``type`` (its name).
    """

    NAME: ClassVar[str | None] = None
    SHORTHAND: ClassVar[str | None] = None
    ERROR: ClassVar[type] = SettingError
    BROADCAST: ClassVar[tuple[str, ...]] = ()

    def validate(self) -> None:
        """Cross-field rules; raise :class:`Invalid` naming the keys.  None by default."""

    def __post_init__(self):
        # Built directly (not by the parser): check and normalise every field in place.
        ctx = _Ctx(type(self).__name__, {}, type(self).ERROR)
        values = {}
        for f, spec, hint in _fields(type(self)):
            v = getattr(self, f.name)
            if spec.kind == "meta":
                continue
            if spec.kind == "value" and v is REQUIRED:
                raise ctx.error(f.name, f"missing key {f.name!r} in {type(self).__name__}")
            values[f.name] = _convert_field(spec, hint, v, ctx, f.name, type(self))
        for name, v in values.items():
            object.__setattr__(self, name, v)
        _run_validate(self, ctx, "")


def schema_base(error: type) -> type:
    """The base class of one module's schemas: a :class:`Table` whose ``ERROR`` is ``error``.

    Parameters
    ----------
    error : type
        The :class:`SettingError` subclass the module's schemas raise.

    Returns
    -------
    type
        A subclass of :class:`Table` to derive the ``@dataclass(frozen=True)`` schemas from.
    """
    if not (isinstance(error, type) and issubclass(error, SettingError)):
        raise TypeError(f"{error!r} is not a subclass of settings.SettingError")
    return type("_Table", (Table,), {"ERROR": error, "__module__": error.__module__,
                                     "__doc__": f"Base of the schemas that raise {error.__name__}."})


# --------------------------------------------------------------------------- introspection

@dataclass(frozen=True)
class Entry:
    """One key of a schema, for documentation: see :func:`describe`."""

    key: str                 # dotted, e.g. "force.F_x"
    type: str                # "float", "int", "str", "bool", "list of float", ...
    unit: str
    default: Any             # REQUIRED when the key must be given
    bounds: str              # "[-500, 500]", "" when none
    doc: str
    source: str
    variant: str = ""        # for a key of a variant table: "type = plateaus"
    choices: tuple = ()


def describe(schema: type, prefix: str = "") -> list[Entry]:
    """Every key of ``schema``, for generated documentation.

    Parameters
    ----------
    schema : type
        A :class:`Table` dataclass.
    prefix : str
        Prepended to every key (``"plant.NAME."``).

    Returns
    -------
    list of Entry
        In declaration order: type, unit, default, bounds, doc and source of each key;
        nested tables and each variant's keys under their dotted names (with the variant
        in ``Entry.variant``); a parameter table lists every parameter of the model's table.
    """
    out: list[Entry] = []
    for f, spec, hint in _fields(schema):
        key = f"{prefix}{f.name}"
        if spec.kind == "value":
            out.append(Entry(key, _type_name(hint), spec.unit, f.default, str(spec.bounds or ""), spec.doc,
                             spec.source, choices=spec.choices or ()))
        elif spec.kind == "table":
            out += describe(hint, key + ".")
        elif spec.kind == "variant":
            out.append(Entry(f"{key}.{spec.key}", "str", "-", spec.default_variant, "", spec.doc, spec.source,
                             choices=tuple(spec.options)))
            for name, cls in spec.options.items():
                out += [dataclasses.replace(e, variant=f"{spec.key} = {name}") for e in describe(cls, key + ".")]
        elif spec.kind == "params":
            out += [Entry(f"{key}.{p.name}", "float", p.unit, p.default, str(Bounds(p.lo, p.hi)), p.doc, p.source)
                    for p in spec.params]
        elif spec.kind == "entries":
            out.append(Entry(key, "table", "-", {}, "", spec.doc, spec.source))
    return out


# --------------------------------------------------------------------------- parsing

class _Ctx:
    """Where values came from: ``source`` (a file, "--set", ...) and the override origin of each key."""

    def __init__(self, source: str, origins: Mapping[str, str], error: type):
        self.source, self.origins, self.error_cls = source, origins, error

    def origin(self, key: str) -> str:
        """The origin of ``key``, of the list it is an element of, or of an override inside it."""
        key = key.split("[", 1)[0]
        if key in self.origins:
            return self.origins[key]
        return next((o for k, o in self.origins.items() if k.startswith(key + ".")), self.source)

    def error(self, key: str, text: str) -> SettingError:
        """The error about ``key``, prefixed with where its value came from."""
        return self.at(self.origin(key), text)

    def at(self, where: str, text: str) -> SettingError:
        return self.error_cls(f"{where}: {text}" if where else text)


def parse(schema: type, data: Mapping, source: str = "<dict>", origins: Mapping[str, str] | None = None,
          meta_values: Mapping | None = None, path: str = ""):
    """A ``schema`` object from ``data``, checked key by key, then by the schemas' validators.

    Parameters
    ----------
    schema : type
        A :class:`Table` dataclass.
    data : Mapping
        A parsed TOML document (or a dict of the same shape).
    source : str
        Where ``data`` came from (a file path), the prefix of the messages.
    origins : Mapping of str to str, optional
        Dotted keys set by overrides -> where the override came from (from :func:`merge`):
        the message about such a key names that origin instead of ``source``.
    meta_values : Mapping, optional
        Values of the schema's :func:`meta` fields.
    path : str
        Where ``data`` sits in a larger document (``plant.M``: its keys are named
        ``plant.M.low``, ...).

    Returns
    -------
    Table
        The frozen, checked object; absent keys and tables take their defaults.

    Raises
    ------
    SettingError
        (``schema.ERROR``) naming the origin, the key, the value and the violated bound:
        an unknown key (with the known ones), a missing required key, a wrong type, a
        non-finite number, a value out of bounds, a broken cross-field rule.
    """
    ctx = _Ctx(source, origins or {}, schema.ERROR)
    return _build(schema, data, ctx, path, meta_values or {})


def parse_variant(options: Mapping[str, type], data, source: str = "<dict>", path: str = "", key: str = "type",
                  default: str | None = None, error: type = SettingError):
    """One variant table on its own (a sweep's ``M = { dist = "normal", ... }``): the schema chosen by ``key``."""
    spec = _Spec("variant", options=dict(options), key=key, default_variant=default)
    return _convert_field(spec, None, data, _Ctx(source, {}, error), path, type(None))


def number(v, key: str, unit: str = "-", bounds=None, source: str = "", error: type = SettingError) -> float:
    """``v`` as a finite float inside ``bounds`` (a :class:`Bounds` or ``(lo, hi)``), refused in the one format."""
    return _scalar(_Spec("value", unit, _bounds(bounds, None)), float, v, _Ctx(source, {}, error), key)


def _build(schema: type, data, ctx: _Ctx, path: str, meta_values: Mapping | None = None, variant_note: str = ""):
    meta_values = meta_values or {}
    if not isinstance(data, Mapping):
        raise ctx.error(path, f"{path} = {_show(data)} is not a table")
    fields = _fields(schema)
    names = [f.name for f, spec, _ in fields if spec.kind != "meta"]
    if schema.BROADCAST:
        data = _broadcast(schema, data)
    for key in data:
        if key not in names:
            raise ctx.error(_join(path, key), _unknown(schema, path, key, names, variant_note))
    values = {}
    for f, spec, hint in fields:
        key = _join(path, f.name)
        if spec.kind == "meta":
            values[f.name] = meta_values.get(f.name, f.default)
        elif f.name in data:
            values[f.name] = _convert_field(spec, hint, data[f.name], ctx, key, schema)
        elif spec.kind == "value":
            if f.default is REQUIRED:          # the document lacks it: an override cannot be the cause
                raise ctx.at(ctx.source, f"missing key {f.name!r} in {_where(schema, path, variant_note)}")
            values[f.name] = f.default
        else:                                   # an absent table: its defaults (and its required keys)
            values[f.name] = _convert_field(spec, hint, {}, ctx, key, schema)
    obj = object.__new__(schema)                # every field is checked: no second pass in __post_init__
    for name, v in values.items():
        object.__setattr__(obj, name, v)
    _run_validate(obj, ctx, path)
    return obj


def _broadcast(schema: type, data: Mapping) -> dict:
    """``data`` with a single number given for a list key of ``schema.BROADCAST`` repeated to the common length.

    The length is that of the first key of ``BROADCAST`` given as a non-empty list, else that
    of the first key's default: ``--set schedule.K_cl=2500`` on a six-period schedule gives
    six entries of 2500, as a sweep's grid level does (:func:`birthsim.batch.spec.axis_overrides`).
    Lists of other lengths are left for the schema's :meth:`Table.validate` to refuse.
    """
    keys = [k for k in schema.BROADCAST if k in data]
    lists = [len(data[k]) for k in schema.BROADCAST if isinstance(data.get(k), (list, tuple)) and data[k]]
    if not any(_is_number(data[k]) for k in keys):
        return data
    first = {f.name: f.default for f, _, _ in _fields(schema)}[schema.BROADCAST[0]]
    n = lists[0] if lists else len(first)
    return {k: ([v] * n if k in keys and _is_number(v) else v) for k, v in data.items()}


def _run_validate(obj, ctx: _Ctx, path: str) -> None:
    try:
        obj.validate()
    except Invalid as exc:
        keys = [_join(path, k) for k in exc.keys]
        # where the first overridden key (or a key inside an overridden table) came from
        where = next((ctx.origin(k) for k in keys if ctx.origin(k) != ctx.source), ctx.source)
        raise ctx.at(where, exc.text.format(*keys)) from None


def _convert_field(spec: _Spec, hint, v, ctx: _Ctx, key: str, schema: type):
    if spec.kind == "value":
        return _value(spec, hint, v, ctx, key)
    if spec.kind == "table":
        return v if isinstance(v, hint) else _build(hint, v, ctx, key)
    if spec.kind == "variant":
        if isinstance(v, tuple(spec.options.values())):
            return v
        if not isinstance(v, Mapping):
            raise ctx.error(key, f"{key} = {_show(v)} is not a table")
        name = v.get(spec.key, spec.default_variant)
        if name not in spec.options:
            raise ctx.error(_join(key, spec.key), f"{_join(key, spec.key)} = {_show(name)} is not one of: "
                                                  f"{', '.join(spec.options)}")
        type_key = _join(key, spec.key)
        note = f"{spec.key} = {name!r}" + ("" if spec.key in v else ", the default") + (
            f", set by {ctx.origins[type_key]}" if type_key in ctx.origins else "")
        return _build(spec.options[name], {k: x for k, x in v.items() if k != spec.key}, ctx, key,
                      variant_note=note)
    if spec.kind == "params":
        return _param_values(spec.params, v, ctx, key)
    if spec.kind == "entries":
        if not isinstance(v, Mapping):
            raise ctx.error(key, f"{key} = {_show(v)} is not a table")
        return FrozenDict(copy.deepcopy(dict(v)))
    raise TypeError(f"{schema.__name__}.{key}: unknown field kind {spec.kind!r}")


def _param_values(params: Sequence, table, ctx: _Ctx, key: str) -> FrozenDict:
    """A parameter table: each name known to the model's table, each value a finite number in its bounds."""
    if not isinstance(table, Mapping):
        raise ctx.error(key, f"{key} = {_show(table)} is not a table")
    by_name = {p.name: p for p in params}
    out = {}
    for name, v in table.items():
        sub = _join(key, name)
        p = by_name.get(name)
        if p is None:
            where = f"[{key}]" if key else "the parameter table"
            raise ctx.error(sub, f"unknown key {name!r} in {where}; known: {', '.join(by_name)}")
        spec = _Spec("value", p.unit, Bounds(p.lo, p.hi))
        value = _value(spec, float, v, ctx, sub)
        try:
            out[name] = p.check(value)    # the model's table has the last word
        except ValueError as exc:        # what it refuses inside the bounds (a switch's other values)
            raise ctx.error(sub, str(exc)) from None
    return FrozenDict(out)


def _value(spec: _Spec, hint, v, ctx: _Ctx, key: str):
    """``v`` checked against the setting's type, bounds, choices and length.

    Normalised: an int becomes a float for a float setting, a list a tuple.
    """
    base, optional = _unoptional(hint)
    if v is None:
        if optional:
            return None
        raise ctx.error(key, f"{key} has no value; expected {_type_phrase(base)}")
    if _origin(base) is tuple:
        args = typing.get_args(base)
        elem = args[0] if args else None
        if not isinstance(v, (list, tuple)):
            raise ctx.error(key, f"{key} = {_show(v)} is not {_type_phrase(base)}")
        n = len(v)
        if spec.length is not None and n != spec.length:
            raise ctx.error(key, f"{key} = {_show(v)} has {n} entries; expected {spec.length}")
        if n < spec.min_length:
            raise ctx.error(key, f"{key} = {_show(v)} has {n} entries; expected at least {spec.min_length}")
        if elem is None:                   # untyped list: the consumer checks the entries
            return tuple(copy.deepcopy(list(v)))
        return tuple(_scalar(spec, elem, x, ctx, f"{key}[{i}]") for i, x in enumerate(v))
    return _scalar(spec, base, v, ctx, key)


def _scalar(spec: _Spec, typ, v, ctx: _Ctx, key: str):
    unit = _unit(spec.unit)
    if typ is float:
        if not _is_number(v):
            raise ctx.error(key, f"{key} = {_show(v)} is not a number" + (f" ({unit.strip()})" if unit else ""))
        v = float(v)
        if not math.isfinite(v):
            raise ctx.error(key, f"{key} = {_num(v)} is not finite")
    elif typ is int:
        if not (isinstance(v, numbers.Integral) and not isinstance(v, bool)):
            raise ctx.error(key, f"{key} = {v!r} is not an integer")
        v = int(v)
    elif typ is str:
        if not isinstance(v, str):
            raise ctx.error(key, f"{key} = {_show(v)} is not a string")
        if spec.choices is not None and v not in spec.choices:
            raise ctx.error(key, f"{key} = {v!r} is not one of: {', '.join(spec.choices)}")
        return v
    elif typ is bool:
        if not isinstance(v, bool):
            raise ctx.error(key, f"{key} = {_show(v)} is not a boolean (true or false)")
        return v
    else:
        raise TypeError(f"{key}: unsupported setting type {typ!r}")
    if spec.bounds is not None and v not in spec.bounds:
        raise ctx.error(key, f"{key} = {_num(v)}{unit} is outside {spec.bounds}{unit}")
    return v


# --------------------------------------------------------------------------- overrides

def parse_value(text: str):
    """A ``--set`` value: TOML (``2e-3``, ``[1, 2]``, ``"x"``, ``true``), else the bare text as a string."""
    try:
        doc = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    return doc["v"] if list(doc) == ["v"] else text


def parse_assignments(items: Iterable[str], flag: str = "--set", error: type = SettingError) -> list:
    """``[(key, value, item)]`` from ``key=value`` strings (values by :func:`parse_value`)."""
    out = []
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise error(f"{flag} {item!r}: expected key=value")
        if any(not part for part in key.split(".")):
            raise error(f"{flag} {item!r}: {key!r} is not a key (table.key)")
        out.append((key, parse_value(text.strip()), item))
    return out


def parse_param_assignments(params: Sequence, items: Iterable[str], flag: str = "--param",
                            error: type = SettingError) -> dict:
    """``NAME=VALUE`` overrides of a parameter vector (``--param``), each checked against ``params``."""
    table = {}
    for key, value, _ in parse_assignments(items, flag, error):
        table[key] = value
    return dict(_param_values(params, table, _Ctx(flag, {}, error), ""))


def merge(schema: type, data: Mapping, items: Iterable[str], origin: str = "--set",
          origins: Mapping[str, str] | None = None) -> tuple[dict, dict]:
    """Set ``key=value`` overrides into a copy of ``data``; the keys are checked by :func:`parse` afterwards.

    Checking after all overrides lets a variant's ``type`` be switched together with its keys.

    Parameters
    ----------
    schema : type
        The schema of ``data`` (for its ``SHORTHAND`` table: ``duration=20`` is
        ``scenario.duration``).
    data : Mapping
        The tables (not modified).
    items : iterable of str
        ``key=value`` strings; values parsed as TOML (:func:`parse_value`).
    origin : str
        Where the items came from (``--set``, ``sweep.toml: sweep.set``), for the messages.
    origins : Mapping of str to str, optional
        Origins of earlier overrides, extended and returned.

    Returns
    -------
    data : dict
        The merged tables.
    origins : dict
        Dotted key -> origin, for :func:`parse`.
    """
    data = copy.deepcopy(dict(data))
    origins = dict(origins or {})
    for key, value, item in parse_assignments(items, origin, schema.ERROR):
        parts = _key_parts(schema, key)
        node = data
        for i, part in enumerate(parts[:-1]):
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise schema.ERROR(f"{origin} {item!r}: {'.'.join(parts[:i + 1])} = {_show(nxt)} is not a table")
            node = nxt
        node[parts[-1]] = value
        origins[".".join(parts)] = origin
    return data, origins


def override(obj: Table, items: Iterable[str], origin: str = "--set") -> Table:
    """``obj`` with ``key=value`` overrides, checked as a whole (cross-field rules included).

    Parameters
    ----------
    obj : Table
        A schema object (not modified).
    items : iterable of str
        ``key=value`` strings, as for :func:`merge`; a variant whose ``type`` is overridden
        starts from the new variant's defaults.
    origin : str
        Where the items came from, for the messages.

    Returns
    -------
    Table
        A new object of the same schema.
    """
    items = list(items)
    if not items:
        return obj
    schema = type(obj)
    data = as_dict(obj)
    for key, _, _ in parse_assignments(items, origin, schema.ERROR):
        # a variant switched by an override starts from the new variant's defaults, not the old keys
        parts = _key_parts(schema, key)
        if _is_variant_key(schema, parts):
            node = data
            for part in parts[:-2]:
                node = node[part]
            node[parts[-2]] = {}
    data, origins = merge(schema, data, items, origin)
    metas = {f.name: getattr(obj, f.name) for f, spec, _ in _fields(schema) if spec.kind == "meta"}
    return parse(schema, data, origin, origins, metas)


def check(obj: Table, source: str | None = None) -> Table:
    """Check an object again as the parser would (e.g. one changed with ``object.__setattr__``); return it."""
    return parse(type(obj), as_dict(obj), source if source is not None else type(obj).__name__,
                 meta_values={f.name: getattr(obj, f.name) for f, s, _ in _fields(type(obj)) if s.kind == "meta"})


def check_key(schema: type, data: Mapping, key: str, source: str = "") -> None:
    """Refuse ``key`` (as ``--set`` takes it) if ``schema`` has no such setting, given the variants of ``data``."""
    parts = _key_parts(schema, key)
    ctx = _Ctx(source, {}, schema.ERROR)
    cls, node, path, note = schema, data, "", ""
    for i, part in enumerate(parts):
        found = {f.name: (spec, hint) for f, spec, hint in _fields(cls) if spec.kind != "meta"}
        sub, rest = _join(path, part), parts[i + 1:]
        if part not in found:
            raise ctx.error(sub, _unknown(cls, path, part, list(found), note))
        spec, hint = found[part]
        if spec.kind == "value":
            if rest:
                raise ctx.error(sub, f"{sub} is a value, not a table (in {key!r})")
            return
        if not rest:
            raise ctx.error(sub, f"{sub} is a table; name one of its keys")
        if spec.kind == "entries":
            return
        if spec.kind == "params":
            names = [p.name for p in spec.params]
            if rest[0] not in names:
                raise ctx.error(_join(sub, rest[0]), f"unknown key {rest[0]!r} in [{sub}]; known: {', '.join(names)}")
            if len(rest) > 1:
                raise ctx.error(sub, f"{_join(sub, rest[0])} is a value, not a table (in {key!r})")
            return
        node = node.get(part, {}) if isinstance(node, Mapping) else {}
        node = node if isinstance(node, Mapping) else {}
        if spec.kind == "variant":
            if rest == [spec.key]:
                return
            name = node.get(spec.key, spec.default_variant)
            if name not in spec.options:
                raise ctx.error(_join(sub, spec.key), f"{_join(sub, spec.key)} = {_show(name)} is not one of: "
                                                      f"{', '.join(spec.options)}")
            cls, note = spec.options[name], f"{spec.key} = {name!r}"
        else:
            cls, note = hint, ""
        path = sub


def _is_variant_key(schema: type, parts: list[str]) -> bool:
    """Whether ``parts`` names the selecting key of a variant table (``force.type``)."""
    cls = schema
    for i, part in enumerate(parts[:-1]):
        found = {f.name: (spec, hint) for f, spec, hint in _fields(cls)}
        if part not in found:
            return False
        spec, hint = found[part]
        if spec.kind == "variant":
            return i == len(parts) - 2 and parts[-1] == spec.key
        if spec.kind != "table":
            return False
        cls = hint
    return False


def _key_parts(schema: type, key: str) -> list[str]:
    """The dotted ``key`` as a path from the schema's top; a key without a table goes to ``SHORTHAND``."""
    parts = key.split(".")
    top = {f.name for f, spec, _ in _fields(schema) if spec.kind != "meta"}
    if schema.SHORTHAND and parts[0] not in top:
        parts = [schema.SHORTHAND] + parts
    return parts


def get(obj, key: str):
    """The value at dotted ``key`` of a schema object (``get(sc, "schedule.K_cl")``); ``type`` of a variant too."""
    for part in key.split("."):
        obj = obj[part] if isinstance(obj, Mapping) else getattr(obj, part)
    return obj


def as_dict(obj) -> dict:
    """A schema object as plain tables (lists for tuples, ``type`` in variant tables): what :func:`parse` reads."""
    out = {}
    for f, spec, _ in _fields(type(obj)):
        v = getattr(obj, f.name)
        if spec.kind == "meta":
            continue
        if spec.kind == "table":
            out[f.name] = as_dict(v)
        elif spec.kind == "variant":
            out[f.name] = {spec.key: v.type, **as_dict(v)}
        elif spec.kind in ("params", "entries"):
            out[f.name] = copy.deepcopy(dict(v))
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = v
    return out


def toml_value(v) -> str:
    """A value as TOML text (for ``key=value`` overrides written by a program)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        v = float(v)
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"{v!r} is not a TOML value (number, string, boolean or list)")


# --------------------------------------------------------------------------- helpers

_FIELDS: dict[type, list] = {}


def _fields(schema: type) -> list:
    """``[(field, spec, resolved type hint)]`` of a schema, cached."""
    got = _FIELDS.get(schema)
    if got is None:
        if not (isinstance(schema, type) and dataclasses.is_dataclass(schema)):
            raise TypeError(f"{schema!r} is not a schema (a dataclass deriving from settings.Table)")
        hints = typing.get_type_hints(schema)
        got = []
        for f in dataclasses.fields(schema):
            spec = f.metadata.get("setting")
            if spec is None:
                raise TypeError(f"{schema.__name__}.{f.name} is declared without settings.setting() "
                                f"(every key needs a unit, a default, bounds, a doc and a source)")
            got.append((f, spec, hints[f.name]))
        _FIELDS[schema] = got
    return got


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _where(schema: type, path: str, note: str = "") -> str:
    name = f"[{path}]" if path else (f"[{schema.NAME}]" if schema.NAME else "the top level")
    return f"{name} ({note})" if note else name


def _unknown(schema: type, path: str, key: str, names: list, note: str = "") -> str:
    kinds = {spec.kind for f, spec, _ in _fields(schema) if spec.kind != "meta"}
    if not path and not schema.NAME and kinds and kinds <= {"table", "variant", "params", "entries"}:
        return f"unknown table [{key}]; known: {', '.join(sorted(names))}"
    known = sorted(names) + ([note.split(" = ")[0]] if note else [])
    return f"unknown key {key!r} in {_where(schema, path, note)}; known: {', '.join(known) or '(none)'}"


def _origin(hint):
    return typing.get_origin(hint) or (hint if hint is tuple else None)


def _unoptional(hint):
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return hint, False


def _type_name(hint) -> str:
    base, optional = _unoptional(hint)
    if _origin(base) is tuple:
        args = typing.get_args(base)
        name = f"list of {args[0].__name__}" if args else "list"
    else:
        name = getattr(base, "__name__", str(base))
    return name + (" (optional)" if optional else "")


def _type_phrase(hint) -> str:
    if _origin(hint) is tuple:
        args = typing.get_args(hint)
        return {float: "a list of numbers", int: "a list of integers", str: "a list of strings"}.get(
            args[0] if args else None, "a list")
    return {float: "a number", int: "an integer", str: "a string", bool: "a boolean"}.get(hint, str(hint))


def _is_number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and type(v).__name__ != "bool_"


def _unit(unit: str) -> str:
    """The unit as printed after a value: none for dimensionless ("-") and for a unit that is a
    description in parentheses (``"(the parameter's)"``: the value's unit depends on the context)."""
    return "" if unit in ("", "-") or unit.startswith("(") else f" {unit}"


def _num(v) -> str:
    """A number as short as it reads unambiguously (``-2000``, ``1e+09``, ``0.333333`` only when exact)."""
    if isinstance(v, numbers.Integral) and not isinstance(v, bool):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return repr(v)
    s = f"{v:g}"
    return s if float(s) == v else repr(v)


def _show(v) -> str:
    if _is_number(v):
        return _num(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    return repr(v)
