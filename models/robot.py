"""The robot file: its schema and its validation, pure (no file I/O).

A robot is data: ``robots/NAME.toml`` describes one pneumatic robot (issue 24, section 1), and this
module says what a file may hold and refuses what it may not.  Reading the file (TOML, the valve maps
it names) is :mod:`birthsim_codegen.robot_file`'s: the generator needs it before any library exists,
and the runtime may import the generator's pure modules but not the reverse (tests/test_layering.py).
Nothing here generates a model: the kinematics below are a NumPy evaluator for the checks (the reach of
a cylinder, the tests' comparison with today's models).  The symbolic mechanics built from a robot are
:mod:`birthsim_models.robot_kinematics` (frames, task point, cylinder lengths, Jacobians, the actuator
coordinates) and :mod:`birthsim_models.robot_dynamics` (the Lagrangian M, C, G, generalized forces); the
chambers, valves, friction, the plant's state derivative and steps and the control model are
:mod:`birthsim_models.robot_plant`.

The schema (:data:`SECTIONS`) gives every key a unit, bounds, a default where one makes sense and a
source, with the parameter table's machinery (:class:`birthsim_models.params.Param`: its ``check``
refuses a value outside its bounds in one line).  ``docs/robots.md`` is generated from it
(:func:`render_doc`; ``python -m birthsim_codegen.robot_file --doc``).

Sections: ``[robot]`` (name), ``[constants]`` (named numbers the expressions may use), ``[environment]``
(gravity vector, atmosphere, gas constants), ``[supplies.NAME]``, ``[bodies.NAME]`` (point masses,
rigid bodies), ``[joints.NAME]`` (revolute, prismatic: a tree rooted at the body ``ground``),
``[points.NAME]`` (fixed on a body), ``[cylinders.NAME]`` (a prismatic joint itself, or between two
points), ``[valves.NAME]`` (one per chamber, or one 5/3 on both chambers of a cylinder),
``[sensors.NAME]`` (pressure, encoder, tracker), ``[task]`` (the task point and its coordinates).

Frames and conventions (the project's own): every body has a frame; ``ground`` is the fixed frame.  A
joint's frame sits at ``origin`` in its parent's frame, turned by ``rpy`` (roll, pitch, yaw about the
parent's x, y, z, applied in that order: R = Rz(yaw) Ry(pitch) Rx(roll)); the child's frame is the
joint's frame turned about ``axis`` by the coordinate (revolute) or moved along it by ``offset`` plus
the coordinate (prismatic).  A cylinder's piston position ``y`` is in [-stroke/2, stroke/2]; its length
is ``offset + y`` (eq. 10's r_i = y_i + k_i): the prismatic joint's displacement, or the distance
between its two points.

Expressions: a number may be written as a string, ``"0.5*pi"``, ``"d3*cos(gamma3)"``: numbers, ``+ - *
/ **``, parentheses, the constants and functions of :data:`CONSTANTS` and :data:`FUNCTIONS`, and the
file's ``[constants]`` (defined in order: each may use the ones before it).  :func:`expression` parses
with ``ast`` and evaluates only the node types of :data:`EXPRESSION_NODES` itself (no ``eval``): no
attribute, subscript, lambda, comprehension or keyword, no name off the lists, at most
:data:`EXPRESSION_MAX_CHARS` characters, exponents within :data:`POW_MAX`.

Validation (:func:`validate`) refuses, in one line naming the file, the key, the value and the bound:
unknown keys and sections, missing fields, non-numbers, negative or non-finite numbers (each key's
bounds), names that refer to nothing, a joint tree that does not connect every body to ``ground``,
a cylinder whose attachment points cannot reach its stroke (:func:`reach`), a chamber without a valve
or with two, a valve map whose pressure rows do not reach the supply pressure (the loader gives the
rows: the map's format is the run-time map of ``models/valve_data.py``).  Not yet: a singular task
Jacobian at a scenario's reference needs the generated kinematics (issue 24, section 2).
"""
from __future__ import annotations

import ast
import math
import operator
import re
from dataclasses import dataclass, replace

import numpy as np

from .params import Param, ParameterError


class RobotFileError(ValueError):
    """A robot file the schema refuses: the message is one line naming the file, the key, the value and the bound."""


class ExpressionError(ValueError):
    """An expression the restricted parser refuses (the caller adds the file and the key)."""


# ----------------------------------------------------------------------------- expressions
CONSTANTS = {"pi": math.pi, "e": math.e}
FUNCTIONS = {"sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos,
             "atan": math.atan, "atan2": math.atan2, "sqrt": math.sqrt, "exp": math.exp, "log": math.log,
             "hypot": math.hypot, "radians": math.radians, "degrees": math.degrees, "abs": abs}
_BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
           ast.Pow: operator.pow}
_UNARY = {ast.UAdd: operator.pos, ast.USub: operator.neg}
EXPRESSION_NODES = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Constant, ast.Name, ast.Call, ast.Load,
                    *_BINARY, *_UNARY)
EXPRESSION_MAX_CHARS = 200   # an expression of a robot file is a formula of a few terms  [own]
POW_MAX = 64.0               # |exponent| of ** (a square, a cube, a root; never 10**1000)  [own]
NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,31}$")
ENTRY_RE = re.compile(r"^[A-Za-z0-9_]{1,32}$")     # names of bodies, joints, cylinders...: later element names


def expression(text: str, names: dict | None = None) -> float:
    """The value of ``text``, an arithmetic expression over numbers, :data:`CONSTANTS`, :data:`FUNCTIONS`
    and ``names`` (name -> float); ExpressionError (one line) for anything else."""
    if not isinstance(text, str):
        raise ExpressionError(f"{text!r} is not an expression")
    if len(text) > EXPRESSION_MAX_CHARS:
        raise ExpressionError(f"{len(text)} characters, above the {EXPRESSION_MAX_CHARS} of an expression")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"{text!r} is not an arithmetic expression ({exc.msg})") from None
    for node in ast.walk(tree):
        if not isinstance(node, EXPRESSION_NODES):
            raise ExpressionError(f"{text!r}: {type(node).__name__} is not allowed in an expression (numbers, "
                                  f"+ - * / **, parentheses, {', '.join(sorted(FUNCTIONS))}, constants)")
    env = {**CONSTANTS, **(names or {})}
    try:
        v = _eval(tree.body, env, text)
    except (OverflowError, ZeroDivisionError, ValueError, TypeError) as exc:
        if isinstance(exc, ExpressionError):
            raise
        raise ExpressionError(f"{text!r} cannot be evaluated ({exc})") from None
    if not math.isfinite(v):
        raise ExpressionError(f"{text!r} = {v} is not finite")
    return v


def _eval(node, env: dict, text: str) -> float:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise ExpressionError(f"{text!r}: {node.value!r} is not a number")
        return float(node.value)
    if isinstance(node, ast.Name):
        if node.id not in env:
            raise ExpressionError(f"{text!r}: unknown name {node.id!r} (known: {', '.join(sorted(env))})")
        return float(env[node.id])
    if isinstance(node, ast.UnaryOp):
        return _UNARY[type(node.op)](_eval(node.operand, env, text))
    if isinstance(node, ast.BinOp):
        a, b = _eval(node.left, env, text), _eval(node.right, env, text)
        if isinstance(node.op, ast.Pow) and abs(b) > POW_MAX:
            raise ExpressionError(f"{text!r}: exponent {b:g} is beyond +/-{POW_MAX:g}")
        v = _BINARY[type(node.op)](a, b)
        if isinstance(v, complex):
            raise ExpressionError(f"{text!r}: a negative number to a fractional power")
        return float(v)
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            what = node.func.id if isinstance(node.func, ast.Name) else type(node.func).__name__
            raise ExpressionError(f"{text!r}: function {what!r} is not one of {', '.join(sorted(FUNCTIONS))}")
        if node.keywords:
            raise ExpressionError(f"{text!r}: keyword arguments are not allowed")
        return float(FUNCTIONS[node.func.id](*(_eval(a, env, text) for a in node.args)))
    raise ExpressionError(f"{text!r}: {type(node).__name__} is not allowed")       # unreachable: walked above


# ----------------------------------------------------------------------------- the schema
REQUIRED = math.nan      # a Param default that marks a key without a default


@dataclass(frozen=True)
class Key:
    """One key of a section: ``kind`` number (``param`` gives unit, default, bounds, doc, source), vector
    (``size`` numbers, each checked by ``param``), string, choice (one of ``choices``), ref (the name of
    an entry of section ``refers``), refs (a list of such names or of ``choices``); ``variant``: the
    ``type`` it belongs to ("" every type)."""
    name: str
    kind: str
    doc: str
    param: Param | None = None
    default: object = None
    choices: tuple = ()
    refers: str = ""
    size: int = 0
    variant: str = ""
    source: str = ""
    required: bool = False


def _num(name, unit, default, lo, hi, doc, source, variant="", required=None):
    req = required if required is not None else (isinstance(default, float) and math.isnan(default))
    return Key(name, "number", doc, Param(name, unit, default, lo, hi, doc, source), variant=variant, source=source,
               required=req)


def _vec(name, unit, default, lo, hi, doc, source, size=3, variant="", required=False):
    return Key(name, "vector", doc, Param(name, unit, REQUIRED, lo, hi, doc, source), default=default, size=size,
               variant=variant, source=source, required=required or default is None)


def _str(name, doc, default=None, choices=(), refers="", kind=None, variant="", source="", required=None):
    kind = kind or ("choice" if choices else ("ref" if refers else "string"))
    return Key(name, kind, doc, default=default, choices=tuple(choices), refers=refers, variant=variant,
               source=source, required=default is None if required is None else required)


@dataclass(frozen=True)
class Section:
    """A table of the file: one table (``named`` False) or a table of named entries (``[bodies.NAME]``);
    ``types``: the values of its ``type`` key (each entry's keys are those of its type and the common ones)."""
    name: str
    doc: str
    keys: tuple
    named: bool = True
    required: bool = True
    types: tuple = ()

    def keys_of(self, variant: str):
        return {k.name: k for k in self.keys if k.variant in ("", variant)}


GROUND = "ground"        # the fixed body: every tree starts there (a reserved name)
CHAMBERS = ("p", "n")    # the piston side (area_p) and the rod side (area_n) of a cylinder
TASK_COORDS = ("x", "y", "z", "roll", "pitch", "yaw")
PI2 = 2 * math.pi

SECTIONS: tuple[Section, ...] = (
    Section("robot", "what the file describes", (
        _str("name", "the robot's name (the generated library and its element names use it)"),
        _str("doc", "one line on the robot", default=""),
        _str("source", "where its numbers come from (a paper, a datasheet, NOTES n)", default=""),
    ), named=False),
    Section("constants", "named numbers of the file (`name = number` or `name = {value, unit, source, doc}`): "
            "the expressions of the other keys use them; defined in order, each may use those before it",
            (), named=True, required=False),
    Section("environment", "gravity, atmosphere, gas", (
        _vec("gravity", "m/s^2", None, -100.0, 100.0, "gravity vector in the ground frame", "the robot's mounting"),
        _num("P_atm", "Pa", 1.0e5, 5e4, 1.2e5, "atmospheric (exhaust) pressure, absolute", "paper T3"),
        _num("T_env", "K", 298.0, 200.0, 400.0, "environment temperature (the chambers' walls)", "paper T3"),
        _num("r", "J/(kg K)", 287.0, 200.0, 400.0, "specific gas constant of air", "paper T3"),
        _num("gamma", "-", 1.4, 1.0, 1.7, "heat capacity ratio of air", "paper T3"),
    ), named=False),
    Section("supplies", "pressure supplies", (
        _num("pressure", "Pa", REQUIRED, 1.5e5, 1.2e6, "supply pressure, absolute", "the rig"),
        _num("temperature", "K", 298.0, 200.0, 400.0, "supply air temperature", "paper T3 (T_s = T_env)"),
    )),
    Section("bodies", "point masses and rigid bodies (the frame of each is set by the joint whose child it is)", (
        _str("type", "point: a point mass at com; rigid: mass, com and inertia", choices=("point", "rigid")),
        _num("mass", "kg", REQUIRED, 0.0, 1e4, "mass (0: a massless link)", "the robot"),
        _vec("com", "m", (0.0, 0.0, 0.0), -10.0, 10.0, "centre of mass (the point mass) in the body frame",
             "the robot"),
        _vec("inertia", "kg m^2", None, -1e3, 1e3, "inertia about the centre of mass in body axes: Ixx, Iyy, Izz, "
             "Ixy, Ixz, Iyz (positive semi-definite, principal moments obeying the triangle inequality)", "the robot",
             size=6, variant="rigid"),
    ), types=("point", "rigid")),
    Section("joints", "revolute and prismatic joints: a tree rooted at the body `ground`; the generalized "
            "coordinates are the joints' (each has one)", (
        _str("type", "revolute (angle about axis) or prismatic (displacement along axis)",
             choices=("revolute", "prismatic")),
        _str("parent", "the parent body (`ground` or a body)", refers="bodies+ground"),
        _str("child", "the child body (each body is the child of exactly one joint)", refers="bodies"),
        _vec("origin", "m", (0.0, 0.0, 0.0), -10.0, 10.0, "the joint frame's origin in the parent's frame",
             "the robot"),
        _vec("rpy", "rad", (0.0, 0.0, 0.0), -PI2, PI2, "the joint frame's roll, pitch, yaw in the parent's frame",
             "the robot"),
        _vec("axis", "-", (0.0, 0.0, 1.0), -1.0, 1.0, "the joint axis in the joint frame (normalized; not zero)",
             "the robot"),
        _num("lower", "rad", -math.pi, -PI2, PI2, "lowest angle (its mechanical limit)", "the robot",
             variant="revolute"),
        _num("upper", "rad", math.pi, -PI2, PI2, "highest angle", "the robot", variant="revolute"),
        _num("lower", "m", REQUIRED, -10.0, 10.0, "lowest coordinate (absent when a cylinder is this joint: "
             "its stroke sets it)", "the robot", variant="prismatic", required=False),
        _num("upper", "m", REQUIRED, -10.0, 10.0, "highest coordinate (absent for a cylinder's joint)", "the robot",
             variant="prismatic", required=False),
        _num("offset", "m", 0.0, -10.0, 10.0, "displacement at coordinate 0 (absent for a cylinder's joint: the "
             "cylinder's offset)", "the robot", variant="prismatic"),
    ), types=("revolute", "prismatic")),
    Section("points", "named points fixed on bodies (cylinder attachments, the task point)", (
        _str("body", "the body (or `ground`) it is fixed on", refers="bodies+ground"),
        _vec("at", "m", None, -10.0, 10.0, "position in the body frame", "the robot"),
    )),
    Section("cylinders", "double-acting cylinders: chambers p (piston side) and n (rod side)", (
        _str("type", "joint: the cylinder is a prismatic joint; points: it acts between two points",
             choices=("joint", "points")),
        _str("joint", "the prismatic joint it is (its coordinate is the piston position y)", refers="joints",
             variant="joint"),
        _str("from", "attachment point (its length is the distance between the two)", refers="points",
             variant="points"),
        _str("to", "the other attachment point (on another body)", refers="points", variant="points"),
        _num("stroke", "m", REQUIRED, 1e-3, 5.0, "stroke l: the piston position y in [-l/2, l/2]", "datasheet"),
        _num("offset", "m", REQUIRED, 0.0, 10.0, "length at mid-stroke k: length = k + y (eq. 10)", "the robot"),
        _num("area_p", "m^2", REQUIRED, 1e-6, 0.1, "piston area of chamber p (or bore, rod)", "datasheet",
             required=False),
        _num("area_n", "m^2", REQUIRED, 1e-6, 0.1, "annular area of chamber n, < area_p (or bore, rod)", "datasheet",
             required=False),
        _num("bore", "m", REQUIRED, 1e-3, 0.5, "piston diameter (the chamber walls of eq. 11; the areas when "
             "area_p, area_n are absent; within 1 % (AREA_TOL) of them when both are given)", "datasheet",
             required=False),
        _num("rod", "m", REQUIRED, 0.0, 0.5, "rod diameter (round) or side (square), < bore", "datasheet",
             required=False),
        _str("rod_shape", "round or square", default="round", choices=("round", "square")),
        _num("dead_volume_p", "m^3", REQUIRED, 1e-8, 1e-2, "dead volume of chamber p (ports, tube, valve)",
             "NOTES 1 [est]"),
        _num("dead_volume_n", "m^3", REQUIRED, 1e-8, 1e-2, "dead volume of chamber n", "NOTES 1 [est]"),
        _str("friction", "eq9: Coulomb (tanh(v / v_sgn)) + viscous (eq. 9); lugre: LuGre (NOTES 6)", default="eq9",
             choices=("eq9", "lugre")),
        _num("F_c", "N", REQUIRED, 0.0, 1e4, "Coulomb friction (eq. 9; LuGre's F_c)", "measured / paper T3"),
        _num("F_v", "N s/m", REQUIRED, 0.0, 1e5, "viscous friction (eq. 9; LuGre's sigma2)", "measured / paper T3"),
        _num("v_sgn", "m/s", 2e-3, 1e-6, 1.0, "eq. (9)'s sgn(v) -> tanh(v / v_sgn) (finite at v = 0)", "own choice"),
        _num("F_s", "N", REQUIRED, 0.0, 1e4, "LuGre static (breakaway) friction, >= F_c (required for lugre)",
             "NOTES 6 [est]", required=False),
        _num("v_s", "m/s", REQUIRED, 1e-5, 1.0, "LuGre Stribeck velocity (required for lugre)", "NOTES 6 [est]",
             required=False),
        _num("sigma0", "N/m", REQUIRED, 1e3, 1e8, "LuGre bristle stiffness (required for lugre)", "NOTES 6 [est]",
             required=False),
        _num("sigma1", "N s/m", REQUIRED, 0.0, 1e5, "LuGre bristle damping (required for lugre)", "NOTES 6 [est]",
             required=False),
        _num("k_stop", "N/m", 1e6, 0.0, 1e9, "end stop: penalty stiffness beyond +/- stroke/2", "own choice"),
        _num("b_stop", "N s/m", 500.0, 0.0, 1e6, "end stop: penalty damping while in contact", "own choice"),
        _num("heat_transfer", "W/(m^2 K)", 30.0, 0.0, 500.0, "convective heat transfer coefficient of eq. (11) "
             "(needs bore and rod: the wall area)", "NOTES 1 [est]"),
        _str("supply", "the supply its valves draw from (default: the only one)", refers="supplies", required=False),
    ), types=("joint", "points")),
    Section("valves", "servovalves: one per chamber, or one 5/3 on both chambers of a cylinder", (
        _str("type", "chamber: one valve feeds one chamber; 5/3: one valve feeds p and n of a cylinder (2 maps of "
             "the same valve: port A to p, port B to n)", choices=("chamber", "5/3")),
        _str("cylinder", "the cylinder", refers="cylinders"),
        _str("chamber", "p or n", choices=CHAMBERS, variant="chamber"),
        _str("map", "the map file (docs/valve_maps.md; a path relative to the robot file's folder): mass flow "
             "into the chamber against voltage and chamber pressure, rows from P_atm to the supply pressure",
             variant="chamber"),
        _str("map_p", "the map of port A, into chamber p", variant="5/3"),
        _str("map_n", "the map of port B, into chamber n", variant="5/3"),
        _num("tau", "s", REQUIRED, 0.0, 0.1, "spool lag, first order (0: none)", "datasheet (NOTES 1)"),
    ), required=True, types=("chamber", "5/3")),
    Section("sensors", "pressure sensors, position sensors (an encoder per cylinder, a tracker of a point)", (
        _str("type", "pressure (one chamber), encoder (a cylinder's piston), tracker (a point's position)",
             choices=("pressure", "encoder", "tracker")),
        _str("cylinder", "the cylinder", refers="cylinders", variant="pressure"),
        _str("chamber", "p or n", choices=CHAMBERS, variant="pressure"),
        _str("cylinder", "the cylinder", refers="cylinders", variant="encoder"),
        _str("point", "the tracked point", refers="points", variant="tracker"),
        _num("rate", "Hz", REQUIRED, 1.0, 1e5, "sample rate", "datasheet"),
        _num("noise", "Pa", 0.0, 0.0, 1e5, "white noise, RMS", "datasheet", variant="pressure"),
        _num("noise", "m", 0.0, 0.0, 0.1, "white noise, RMS (the encoder's resolution / sqrt(12) at least)",
             "datasheet", variant="encoder"),
        _num("noise", "m", 0.0, 0.0, 0.1, "white noise per axis, RMS", "datasheet", variant="tracker"),
        _num("latency", "s", 0.0, 0.0, 0.1, "measurement to availability", "datasheet"),
    ), required=False, types=("pressure", "encoder", "tracker")),
    Section("task", "the task point and its task coordinates (the controllers' space)", (
        _str("point", "the task point", refers="points"),
        Key("coordinates", "refs", "task coordinates of the point in the ground frame: x, y, z, and roll, pitch, "
            "yaw of its body (x, y for BirthSIM; x for a 1-DOF bench)", choices=TASK_COORDS, required=True),
    ), named=False),
)
SECTION = {s.name: s for s in SECTIONS}
AREA_TOL = 0.01          # areas given with bore and rod: within 1 % of pi/4 (bore^2 - rod^2)  [own]
REACH_TOL = 1e-9         # m: a stroke end may lie this far outside the reachable distances (rounding)  [own]


# ----------------------------------------------------------------------------- validation
@dataclass
class Robot:
    """A validated robot file: every section's values resolved (numbers as floats, vectors as tuples),
    named sections as {entry: {key: value}}; ``file``: the name the messages use."""
    file: str
    name: str
    constants: dict
    environment: dict
    supplies: dict
    bodies: dict
    joints: dict
    points: dict
    cylinders: dict
    valves: dict
    sensors: dict
    task: dict
    robot: dict

    def coordinates(self) -> list[str]:
        """The tree's generalized coordinates: one per joint, in the order of the file."""
        return list(self.joints)


class _Ctx:
    def __init__(self, file: str):
        self.file = file
        self.names: dict = {}

    def fail(self, path: str, value, problem: str):
        raise RobotFileError(f"{self.file}: {path} = {_show(value)} {problem}")

    def missing(self, path: str, problem: str):
        raise RobotFileError(f"{self.file}: {path} is missing: {problem}")


def _show(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, dict):
        return "a table"
    s = repr(v)
    return s if len(s) <= 80 else s[:77] + "..."


def _number(ctx: _Ctx, path: str, value, param: Param) -> float:
    text = value if isinstance(value, str) else None
    if isinstance(value, str):
        try:
            value = expression(value, ctx.names)
        except ExpressionError as exc:
            raise RobotFileError(f"{ctx.file}: {path}: {exc}") from None
    elif isinstance(value, (bool, dict, list)) or not isinstance(value, (int, float)):
        ctx.fail(path, value, f"is not a number ({param.unit})")
    try:
        return replace(param, name=path).check(value)
    except ParameterError as exc:
        msg = str(exc).replace(f"parameter {path!r}", path, 1)
        raise RobotFileError(f"{ctx.file}: {msg}" + (f" (the expression {text!r})" if text else "")) from None


def _value(ctx: _Ctx, path: str, key: Key, value, entries: dict):
    if key.kind == "number":
        return _number(ctx, path, value, key.param)
    if key.kind == "vector":
        if not isinstance(value, list) or len(value) != key.size:
            ctx.fail(path, value, f"must be a list of {key.size} numbers ({key.param.unit})")
        return tuple(_number(ctx, f"{path}[{i}]", v, key.param) for i, v in enumerate(value))
    if key.kind == "refs":
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            ctx.fail(path, value, f"must be a non-empty list of names from {', '.join(key.choices)}")
        for v in value:
            if v not in key.choices:
                ctx.fail(path, v, f"is not a task coordinate: one of {', '.join(key.choices)}")
        if len(set(value)) != len(value):
            ctx.fail(path, value, "names a coordinate twice")
        return tuple(value)
    if not isinstance(value, str):
        ctx.fail(path, value, "must be a string")
    if key.kind == "choice" and value not in key.choices:
        ctx.fail(path, value, f"is not one of {', '.join(map(repr, key.choices))}")
    if key.kind == "ref":
        targets = key.refers.split("+")
        known = [n for t in targets if t != GROUND for n in entries.get(t, {})] + ([GROUND] if GROUND in targets
                                                                                 else [])
        if value not in known:
            ctx.fail(path, value, f"names no entry of [{targets[0]}] (known: {', '.join(known) or 'none'})")
    return value


def _entry(ctx: _Ctx, section: Section, path: str, table, entries: dict) -> dict:
    if not isinstance(table, dict):
        ctx.fail(path, table, "must be a table")
    variant = ""
    if section.types:
        if "type" not in table:
            ctx.missing(f"{path}.type", f"one of {', '.join(map(repr, section.types))}")
        variant = _value(ctx, f"{path}.type", section.keys_of("")["type"], table["type"], entries)
    keys = section.keys_of(variant)
    for k in table:
        if k not in keys:
            other = [s.variant for s in section.keys if s.name == k]
            hint = (f"belongs to type {', '.join(map(repr, other))}, not {variant!r}" if other else
                    f"is not a key of [{section.name}] (keys: {', '.join(keys)})")
            ctx.fail(f"{path}.{k}", table[k], f"refused: unknown key, {hint}")
    out = {}
    for name, key in keys.items():
        if name in table:
            out[name] = _value(ctx, f"{path}.{name}", key, table[name], entries)
        elif key.required:
            ctx.missing(f"{path}.{name}", f"{key.doc}")
        elif key.kind in ("number",) and not math.isnan(key.param.default):
            out[name] = key.param.default
        elif key.kind == "vector" and key.default is not None:
            out[name] = tuple(key.default)
        elif key.default is not None:
            out[name] = key.default
    return out


def _constants(ctx: _Ctx, table) -> dict:
    if not isinstance(table, dict):
        ctx.fail("constants", table, "must be a table of name = number")
    out = {}
    for name, v in table.items():
        path = f"constants.{name}"
        if not NAME_RE.match(name) or name in CONSTANTS or name in FUNCTIONS:
            ctx.fail(path, v, "refused: a constant's name is an identifier of at most 32 characters, not a "
                              f"built-in ({', '.join(sorted({**CONSTANTS, **FUNCTIONS}))})")
        doc = {}
        if isinstance(v, dict):
            extra = set(v) - {"value", "unit", "source", "doc"}
            if extra or "value" not in v:
                ctx.fail(path, v, "must be a number, an expression or {value, unit, source, doc} "
                                  f"({'unknown key ' + repr(sorted(extra)[0]) if extra else 'no value'})")
            doc, v = v, v["value"]
        param = Param(path, str(doc.get("unit", "-")), REQUIRED, -1e12, 1e12, "", str(doc.get("source", "")))
        ctx.names[name] = out[name] = _number(ctx, path, v, param)
    return out


def validate(data: dict, file: str = "robot file", map_pressures=None) -> Robot:
    """A :class:`Robot` from the parsed file ``data`` (the TOML's tables), refused in one line
    (RobotFileError) at the first problem.  ``map_pressures(path) -> (P_lo, P_hi)``: the pressure rows of
    a valve map file (the loader reads it; None: the maps are not checked)."""
    ctx = _Ctx(file)
    if not isinstance(data, dict):
        ctx.fail("the file", data, "must be a TOML document of tables")
    for k in data:
        if k not in SECTION:
            ctx.fail(k, data[k], f"refused: unknown section (sections: {', '.join(SECTION)})")
    for s in SECTIONS:
        if s.required and s.name not in data:
            ctx.missing(f"[{s.name}]", f"{s.doc}")
    constants = _constants(ctx, data.get("constants", {}))
    entries: dict = {}
    for s in SECTIONS:
        if s.name == "constants":
            continue
        raw = data.get(s.name, {})
        if not s.named:
            entries[s.name] = _entry(ctx, s, s.name, raw, entries)
            continue
        if not isinstance(raw, dict):
            ctx.fail(s.name, raw, f"must be a table of named entries ([{s.name}.NAME])")
        for n in raw:
            if not ENTRY_RE.match(n) or n == GROUND:
                ctx.fail(f"{s.name}.{n}", raw[n], f"refused: a name is 1-32 letters, digits or _ (not {GROUND!r})")
        entries[s.name] = {}
        # an entry may refer to entries of its own section (none does today) or of earlier ones
        for n, t in raw.items():
            entries[s.name][n] = _entry(ctx, s, f"{s.name}.{n}", t, entries)
        if s.required and not entries[s.name]:
            ctx.missing(f"[{s.name}]", f"at least one entry ({s.doc})")
    robot = Robot(file=file, name=entries["robot"]["name"], constants=constants, robot=entries["robot"],
                  **{k: entries[k] for k in ("environment", "supplies", "bodies", "joints", "points", "cylinders",
                                            "valves", "sensors", "task")})
    _check_structure(ctx, robot)
    if map_pressures is not None:
        _check_maps(ctx, robot, map_pressures)
    return robot


def _check_structure(ctx: _Ctx, r: Robot) -> None:
    if not NAME_RE.match(r.name):
        ctx.fail("robot.name", r.name, "refused: an identifier of at most 32 characters")
    for n, b in r.bodies.items():
        if b["type"] == "rigid":
            _check_inertia(ctx, f"bodies.{n}.inertia", b["inertia"])
    parent_of = {}
    for n, j in r.joints.items():
        if j["child"] in parent_of:
            ctx.fail(f"joints.{n}.child", j["child"], f"refused: body {j['child']!r} is already the child of joints."
                     f"{parent_of[j['child']]} (a tree: one parent joint per body; a closed chain closes through a "
                     f"cylinder between points)")
        parent_of[j["child"]] = n
        if np.linalg.norm(j["axis"]) < 1e-9:
            ctx.fail(f"joints.{n}.axis", list(j["axis"]), "refused: the axis has no direction (norm below 1e-9)")
        if j["type"] == "revolute" and not j["lower"] < j["upper"]:
            ctx.fail(f"joints.{n}.upper", j["upper"], f"must be above lower = {j['lower']:g} rad")
    reached, frontier = {GROUND}, [GROUND]
    while frontier:
        b = frontier.pop()
        for j in r.joints.values():
            if j["parent"] == b and j["child"] not in reached:
                reached.add(j["child"])
                frontier.append(j["child"])
    for n in r.bodies:
        if n not in reached:
            chain, seen = n, set()
            while chain in parent_of and chain not in seen:
                seen.add(chain)
                chain = r.joints[parent_of[chain]]["parent"]
            ctx.fail(f"bodies.{n}", n, f"refused: the joint tree does not connect it to {GROUND!r} "
                     + ("(its chain of parent joints is a loop)" if chain in seen else
                        f"(its chain of parent joints ends at {chain!r}, which no joint connects)"))
    cyl_of_joint = {}
    supplies = list(r.supplies)
    for n, c in r.cylinders.items():
        path = f"cylinders.{n}"
        if c["type"] == "joint":
            j = r.joints[c["joint"]]
            if j["type"] != "prismatic":
                ctx.fail(f"{path}.joint", c["joint"], "refused: a cylinder is a prismatic joint, not a revolute one")
            if c["joint"] in cyl_of_joint:
                ctx.fail(f"{path}.joint", c["joint"],
                         f"refused: already the joint of cylinders.{cyl_of_joint[c['joint']]}")
            cyl_of_joint[c["joint"]] = n
            raw = {k for k in ("lower", "upper") if not math.isnan(j.get(k, math.nan))}
            if raw or j["offset"] != 0.0:
                k = sorted(raw)[0] if raw else "offset"
                ctx.fail(f"joints.{c['joint']}.{k}", j[k], f"refused: cylinders.{n} is this joint, so its stroke "
                         f"and offset set the joint's range and offset")
        else:
            a, b = r.points[c["from"]]["body"], r.points[c["to"]]["body"]
            if a == b:
                ctx.fail(f"{path}.to", c["to"], f"refused: on the body {a!r} of {c['from']!r}: the length could "
                                                "not change")
        _check_areas(ctx, path, c)
        if c["friction"] == "lugre":
            for k in ("F_s", "v_s", "sigma0", "sigma1"):
                if k not in c:
                    ctx.missing(f"{path}.{k}", "required with friction = 'lugre'")
            if c["F_s"] < c["F_c"]:
                ctx.fail(f"{path}.F_s", c["F_s"], f"must be at least F_c = {c['F_c']:g} N (static above Coulomb)")
            if c["F_c"] <= 0:
                ctx.fail(f"{path}.F_c", c["F_c"], "must be positive with friction = 'lugre' (g(v) tends to F_c)")
        if "supply" not in c:
            if len(supplies) != 1:
                ctx.missing(f"{path}.supply", f"{len(supplies)} supplies, name one of "
                                                 f"{', '.join(supplies)}")
            c["supply"] = supplies[0]
    for n, j in r.joints.items():
        if j["type"] == "prismatic" and n not in cyl_of_joint:
            for k in ("lower", "upper"):
                if math.isnan(j.get(k, math.nan)):
                    ctx.missing(f"joints.{n}.{k}", "a prismatic joint that is no cylinder needs "
                                                      "its range")
            if not j["lower"] < j["upper"]:
                ctx.fail(f"joints.{n}.upper", j["upper"], f"must be above lower = {j['lower']:g} m")
    fed = {}
    for n, v in r.valves.items():
        chambers = (v["chamber"],) if v["type"] == "chamber" else CHAMBERS
        for ch in chambers:
            if (v["cylinder"], ch) in fed:
                ctx.fail(f"valves.{n}.cylinder", v["cylinder"], f"refused: chamber {ch} is already fed by "
                                                               f"valves.{fed[(v['cylinder'], ch)]}")
            fed[(v["cylinder"], ch)] = n
    for c in r.cylinders:
        for ch in CHAMBERS:
            if (c, ch) not in fed:
                ctx.fail(f"cylinders.{c}", c, f"refused: chamber {ch} has no valve (a [valves.NAME] with cylinder = "
                                              f"{c!r}, chamber = {ch!r}, or a 5/3 valve)")
    for n, c in r.cylinders.items():
        if c["type"] == "points":
            lo, hi = reach(r, n)
            want = (c["offset"] - c["stroke"] / 2, c["offset"] + c["stroke"] / 2)
            if want[0] < lo - REACH_TOL or want[1] > hi + REACH_TOL:
                ctx.fail(f"cylinders.{n}.stroke", c["stroke"], f"refused: its lengths offset -/+ stroke/2 = "
                         f"[{want[0]:.6g}, {want[1]:.6g}] m are outside the distances its points "
                         f"{c['from']!r}, {c['to']!r} reach over the joints' ranges, [{lo:.6g}, {hi:.6g}] m")


def _check_inertia(ctx: _Ctx, path: str, v) -> None:
    Ixx, Iyy, Izz, Ixy, Ixz, Iyz = v
    I = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    ev = np.linalg.eigvalsh(I)
    tol = 1e-12 * max(1.0, float(np.abs(ev).max()))
    if ev.min() < -tol:
        ctx.fail(path, list(v), f"refused: not positive semi-definite (smallest principal moment {ev.min():.3g} "
                                "kg m^2 < 0)")
    a, b, c = sorted(ev)
    if c > a + b + tol:
        ctx.fail(path, list(v), f"refused: the principal moments {a:.3g}, {b:.3g}, {c:.3g} kg m^2 break the "
                                "triangle inequality (largest <= sum of the others)")


def chamber_areas(c: dict) -> tuple[float, float]:
    """(area_p, area_n) of a cylinder: given, or from bore and rod (round: pi/4 rod^2; square: rod^2)."""
    if "area_p" in c:
        return c["area_p"], c["area_n"]
    rod = math.pi / 4 * c["rod"] ** 2 if c["rod_shape"] == "round" else c["rod"] ** 2
    return math.pi / 4 * c["bore"] ** 2, math.pi / 4 * c["bore"] ** 2 - rod


def _check_areas(ctx: _Ctx, path: str, c: dict) -> None:
    given_a = [k for k in ("area_p", "area_n") if k in c]
    given_b = [k for k in ("bore", "rod") if k in c]
    if len(given_a) == 1:
        k = ({"area_p", "area_n"} - set(given_a)).pop()
        ctx.missing(f"{path}.{k}", f"{given_a[0]} is given, so both areas are")
    if len(given_b) == 1:
        k = ({"bore", "rod"} - set(given_b)).pop()
        ctx.missing(f"{path}.{k}", f"{given_b[0]} is given, so bore and rod both are")
    if not given_a and not given_b:
        ctx.missing(f"{path}.area_p", "area_p and area_n, or bore and rod")
    if given_b:
        side = "side" if c["rod_shape"] == "square" else "diameter"
        if not c["rod"] < c["bore"] * (1 / math.sqrt(2) if c["rod_shape"] == "square" else 1.0):
            ctx.fail(f"{path}.rod", c["rod"], f"must be below the bore {c['bore']:g} m (a rod {side} inside it)")
    if given_a:
        if not c["area_n"] < c["area_p"]:
            ctx.fail(f"{path}.area_n", c["area_n"], f"must be below area_p = {c['area_p']:g} m^2 (the rod side)")
        if given_b:
            d = {"bore": c["bore"], "rod": c["rod"], "rod_shape": c["rod_shape"]}
            for k, v in zip(("area_p", "area_n"), chamber_areas(d), strict=True):
                if abs(c[k] - v) > AREA_TOL * v:
                    ctx.fail(f"{path}.{k}", c[k], f"is more than {100 * AREA_TOL:g} % from {v:.4g} m^2, the area "
                                                  f"of bore {c['bore']:g} m and rod {c['rod']:g} m ({c['rod_shape']})")
    if c["heat_transfer"] > 0 and not given_b:
        ctx.missing(f"{path}.bore", f"heat_transfer = {c['heat_transfer']:g} W/(m^2 K) needs the "
                                       "wall area (bore and rod; or heat_transfer = 0)")


def _check_maps(ctx: _Ctx, r: Robot, map_pressures) -> None:
    """Each map's pressure rows reach from the atmosphere to the supply pressure of its cylinder."""
    for n, v in r.valves.items():
        P_s = r.supplies[r.cylinders[v["cylinder"]]["supply"]]["pressure"]
        for k in (("map",) if v["type"] == "chamber" else ("map_p", "map_n")):
            try:
                lo, hi = map_pressures(v[k])
            except ValueError as exc:         # the map's own one-line refusal (a missing or malformed file)
                raise RobotFileError(f"{ctx.file}: valves.{n}.{k} = {v[k]!r}: {exc}") from None
            if hi < P_s * (1 - 1e-12):
                ctx.fail(f"valves.{n}.{k}", v[k], f"refused: its pressure rows end at {hi:g} Pa, below the supply "
                         f"pressure {P_s:g} Pa of supplies.{r.cylinders[v['cylinder']]['supply']}")
            P_atm = r.environment["P_atm"]
            if lo > P_atm * (1 + 1e-12):
                ctx.fail(f"valves.{n}.{k}", v[k], f"refused: its pressure rows start at {lo:g} Pa, above the "
                                                  f"atmosphere P_atm = {P_atm:g} Pa")


# ----------------------------------------------------------------------------- kinematics (a check)
def rpy_matrix(rpy) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def axis_rotation(axis, angle) -> np.ndarray:
    """Rotations about the unit ``axis`` by each of ``angle`` (n,): (n, 3, 3) (Rodrigues)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.asarray(angle, float).reshape(-1, 1, 1)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * (K @ K)


def joint_range(r: Robot, joint: str) -> tuple[float, float]:
    """The range of a joint's coordinate: its limits, or its cylinder's stroke (the piston position)."""
    for c in r.cylinders.values():
        if c["type"] == "joint" and c["joint"] == joint:
            return -c["stroke"] / 2, c["stroke"] / 2
    j = r.joints[joint]
    return j["lower"], j["upper"]


def joint_offset(r: Robot, joint: str) -> float:
    """A prismatic joint's displacement at coordinate 0 (its cylinder's offset when it is a cylinder)."""
    for c in r.cylinders.values():
        if c["type"] == "joint" and c["joint"] == joint:
            return c["offset"]
    return r.joints[joint].get("offset", 0.0)


def body_poses(r: Robot, q: dict, n: int) -> dict:
    """{body: (R (n, 3, 3), t (n, 3))} in the ground frame for the joint coordinates ``q`` (joint -> (n,);
    a joint left out is at 0): forward kinematics of the tree, a NumPy evaluator for the checks."""
    poses = {GROUND: (np.broadcast_to(np.eye(3), (n, 3, 3)), np.zeros((n, 3)))}
    pending = dict(r.joints)
    while pending:
        for name, j in list(pending.items()):
            if j["parent"] not in poses:
                continue
            Rp, tp = poses[j["parent"]]
            Rj = Rp @ rpy_matrix(j["rpy"])
            tj = tp + Rp @ np.asarray(j["origin"], float)
            qj = np.broadcast_to(np.asarray(q.get(name, 0.0), float), (n,))
            if j["type"] == "revolute":
                poses[j["child"]] = (Rj @ axis_rotation(j["axis"], qj), tj)
            else:
                k = np.asarray(j["axis"], float) / np.linalg.norm(j["axis"])
                d = joint_offset(r, name) + qj
                poses[j["child"]] = (Rj, tj + np.einsum("nij,j->ni", Rj, k) * d[:, None])
            del pending[name]
    return poses


def point_position(r: Robot, point: str, poses: dict) -> np.ndarray:
    """(n, 3): a point in the ground frame."""
    p = r.points[point]
    R, t = poses[p["body"]]
    return t + np.einsum("nij,j->ni", R, np.asarray(p["at"], float))


def _path_joints(r: Robot, body: str) -> list[str]:
    parent_of = {j["child"]: n for n, j in r.joints.items()}
    out = []
    while body != GROUND:
        out.append(parent_of[body])
        body = r.joints[parent_of[body]]["parent"]
    return out


REACH_GRID = 20000       # grid points over the joints between two attachment points  [own]


def reach(r: Robot, cylinder: str) -> tuple[float, float]:
    """(smallest, largest) distance between the attachment points of a cylinder between points, over the
    ranges of the joints between their bodies (their limits; a cylinder's joint: its stroke).

    Method: the joints on the paths from both bodies to their common ancestor (the others move both points
    alike) span a box of ranges; the distance is continuous on it, so its values form one interval.  The
    box is sampled on a grid of about :data:`REACH_GRID` points, then a pattern search from the grid's
    best point (steps along each coordinate, halved when none improves, down to 1e-12 of the range)
    refines the minimum and the maximum.  Exact at the grid's corners and where the extreme is on an edge
    of the box (a stroke end, a limit); a local refinement: an extreme narrower than the grid's spacing
    could be missed (a finer grid is a larger REACH_GRID)."""
    c = r.cylinders[cylinder]
    a, b = r.points[c["from"]]["body"], r.points[c["to"]]["body"]
    pa, pb = _path_joints(r, a), _path_joints(r, b)
    joints = [j for j in pa if j not in pb] + [j for j in pb if j not in pa]
    ranges = np.array([joint_range(r, j) for j in joints]) if joints else np.zeros((0, 2))

    def dist(Q):
        Q = np.atleast_2d(Q)
        poses = body_poses(r, {j: Q[:, i] for i, j in enumerate(joints)}, Q.shape[0])
        return np.linalg.norm(point_position(r, c["from"], poses) - point_position(r, c["to"], poses), axis=1)

    if not joints:
        d = float(dist(np.zeros((1, 0)))[0])
        return d, d
    m = max(3, int(round(REACH_GRID ** (1 / len(joints)))))
    axes = [np.linspace(lo, hi, m) for lo, hi in ranges]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(joints))
    d = dist(grid)
    span = ranges[:, 1] - ranges[:, 0]
    out = []
    for sign in (1.0, -1.0):                         # the minimum, then the maximum
        x = grid[np.argmin(sign * d)].copy()
        best = sign * float(dist(x)[0])
        step = span / (m - 1)
        while np.any(step > 1e-12 * np.maximum(span, 1e-300)):
            moved = False
            for i in range(len(joints)):
                for s in (1.0, -1.0):
                    y = x.copy()
                    y[i] = np.clip(y[i] + s * step[i], ranges[i, 0], ranges[i, 1])
                    v = sign * float(dist(y)[0])
                    if v < best:
                        x, best, moved = y, v, True
            if not moved:
                step = step / 2
        out.append(sign * best)
    return out[0], out[1]


# ----------------------------------------------------------------------------- the reference (docs/robots.md)
DOC_HEADER = """# Robot files: the format reference

Generated from the schema by `python -m birthsim_codegen.robot_file --doc > docs/robots.md` (do not
edit: `tests/test_robot_file.py` checks that this file is what the code generates).  A robot file is a
TOML file in `robots/` describing one pneumatic robot; `python -m birthsim_codegen.robot_file --check
FILE` validates one.  Nothing in it is executed.  An unknown key, a missing field, a value outside its
bounds, a name that refers to nothing, a joint tree that does not connect, a cylinder whose points cannot
reach its stroke, a chamber without its valve or a valve map whose rows do not reach the supply pressure
is refused in one line naming the file, the key, the value and the bound.

Shipped: `robots/birthsim.toml` (the paper's robot, every number from `models/params.py`, the closed
triangle of eq. (2) as a cylinder between two points), `robots/cylinder_1dof.toml` (a horizontal
1-DOF bench, a draft: docs/NOTES.md section 8), `robots/arm_3link.toml` (a planar three-link arm with a
cylinder across each joint, under gravity, task x, y, yaw: NOTES 8).  The mechanics (kinematics, cylinder
lengths and lever arms, M, C, G) are built from a robot file (`birthsim_models.robot_kinematics`,
`birthsim_models.robot_dynamics`; checked by `tests/test_robot_mechanics.py`), and so are the chambers
of eq. (11), the valves and their spool lag, friction, end stops, the plant's steps (RK4, IMEX) and the
control model of eqs. (13)-(16) with dead volumes (`birthsim_models.robot_plant`; checked by
`tests/test_robot_plant.py`); the controllers are not yet.

Conventions: every body has a frame, `ground` is the fixed one.  A joint's frame sits at `origin` in its
parent's frame, turned by `rpy` (R = Rz(yaw) Ry(pitch) Rx(roll)); the child's frame is the joint's frame
turned about `axis` by the coordinate (revolute) or moved along it by `offset` plus the coordinate
(prismatic).  A cylinder's piston position y lies in [-stroke/2, stroke/2] and its length is
`offset + y` (eq. 10): its joint's displacement, or the distance between its two points.  The reach of a
cylinder between points is computed from the joint ranges (a grid over the joints between the two bodies,
refined by a pattern search: `birthsim_models.robot.reach`) and must contain `offset -/+ stroke/2`.

Numbers may be expressions: `"0.5*pi"`, `"d3*cos(gamma3)"`; numbers, `+ - * / **` (exponents within
+/-{pow_max:g}), parentheses, the constants {consts}, the functions {funcs}, and the names of
`[constants]`; at most {max_chars} characters.  Anything else (attributes, calls of other names,
lambdas, comprehensions, subscripts) is refused.

A table with a `type` key has one set of keys per type; the column *variant* names the type a key
belongs to (*all*: every type).  Bounds are closed.  Sources: `paper Tn`/`paper sN` (Herzig et al.
2018, Table n / section N), `NOTES n` (docs/NOTES.md), `[est]` estimated, `[pub]` published data.
"""


def _cell_default(k: Key) -> str:
    if k.required:
        return "**required**"
    if k.kind == "number":
        return "-" if math.isnan(k.param.default) else f"`{k.param.default:g}`"
    if k.kind == "vector":
        return "-" if k.default is None else "`[" + ", ".join(f"{v:g}" for v in k.default) + "]`"
    if k.default is None:
        return "-"
    return f'`"{k.default}"`'


def _cell_bounds(k: Key) -> str:
    if k.kind in ("number", "vector"):
        return f"[{k.param.lo:g}, {k.param.hi:g}]"
    if k.choices:
        return ", ".join(f"`{c}`" for c in k.choices)
    if k.refers:
        return "a name of [" + k.refers.replace("+", "] or `") + ("`" if "+" in k.refers else "]")
    return "text"


def _md(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def render_doc() -> str:
    """docs/robots.md: every section and key of :data:`SECTIONS`."""
    out = [DOC_HEADER.format(pow_max=POW_MAX, consts=", ".join(f"`{c}`" for c in CONSTANTS),
                             funcs=", ".join(f"`{f}`" for f in sorted(FUNCTIONS)), max_chars=EXPRESSION_MAX_CHARS)]
    for s in SECTIONS:
        head = f"[{s.name}.NAME]" if s.named else f"[{s.name}]"
        req = "required" if s.required else "optional"
        out.append(f"## `{head}` ({req})\n\n{_md(s.doc)}.\n")
        if not s.keys:
            continue
        out.append("| key | variant | kind | unit | default | bounds | doc | source |")
        out.append("|---|---|---|---|---|---|---|---|")
        for k in s.keys:
            unit = k.param.unit if k.param else "-"
            kind = f"{k.size} numbers" if k.kind == "vector" else ("list of names" if k.kind == "refs" else k.kind)
            out.append(f"| `{k.name}` | {k.variant or 'all'} | {kind} | {unit} | {_cell_default(k)} | "
                       f"{_cell_bounds(k)} | {_md(k.doc)} | {_md(k.source) or '-'} |")
        out.append("")
    return "\n".join(out).rstrip() + "\n"
