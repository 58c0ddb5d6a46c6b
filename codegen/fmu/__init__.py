"""Co-simulation FMUs (FMI 2.0 and 3.0) of the plant and of the controller, generated from the tables.

Two FMUs, built on the generated C (``generated/``) by ``make fmu`` into ``build/fmu/`` (FMI
2.0) and ``build/fmu/fmi3/`` (FMI 3.0: the same variables, value references and C core
``fmu_common.c``; the API wrappers are ``fmu_fmi2.c`` and ``fmu_fmi3.c``):

- ``birthsim_plant.fmu``: the plant of the native simulator (``birthsim_sim.c`` advance:
  ``birthsim_plant_step``, RK4 with the LuGre bristles split off).  Inputs the voltages U
  (layout ``voltages``) and the end-effector force (layout ``force``), held over a
  communication step; outputs the measured quantities (layout ``meas``) and the end-effector
  position (x_c, y_c, eqs. 3, 10); the temperatures and bristles are locals.  A doStep of H
  runs H / dt_plant RK4 steps of dt_plant when that is a whole number (the native run's
  sub-steps exactly), else ceil(H / dt_plant) steps of H / n.
- ``birthsim_controller.fmu``: the controller of the native simulator per control period
  (one call of the law of ``models/controller_table.py``, chosen by the Integer parameter
  ``controller``).  Inputs meas, ref (joint jets and K_pneud, layout ``ref``), sched (layout
  ``sched``); outputs U and its internals (z, u_AT, q_req, q_sat, gains, xi).  Its outputs
  are direct feedthrough of its inputs (declared in ModelStructure): a master sets meas,
  ref and sched at a communication point, reads U, and the doStep of H advances the
  integrators by forward Euler, xi += H xi_dot, as ``birthsim_simulate`` does.

Parameters: every entry of ``models/params.py`` as ``p.<name>`` (unit, start, min, max and
doc from the table; a switch is checked against its choices), plus the few FMU settings of
:data:`SETTINGS` (the plant step, the initial state).  Valve maps are run-time data: each
FMU carries the default map packed (``models/valve_data.py``) in ``resources/valve_map.txt``
and reads another packed map from the String parameter ``valve_map_file`` (a map file of
``birthsim_codegen.valve_map``'s format packed by ``python -m birthsim_codegen.fmu pack-map``).

Printing apart from writing: :func:`render` returns ``{path in the FMU: text}``; :func:`build`
compiles and zips.  No runtime import (``birthsim``), no CasADi: the generator reads the
tables, ``generated/manifest.json`` and the generated C.
"""
from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models import params as P
from birthsim_models.params import Param
from birthsim_models.valve_data import N as VMAP_N, VERSION as VMAP_VERSION, ValveTable

from .. import provenance, valve_map as map_file

HERE = Path(__file__).resolve().parent
FMUS = ("birthsim_plant", "birthsim_controller")
MAP_RESOURCE = "valve_map.txt"
MAP_MAGIC = "birthsim-packed-valve-map"

# The FMU settings that are not model parameters.  Defaults and bounds are the scenario's
# (src/birthsim/scenario.py: Initial, DT_PLANT), so that an FMU starts where the paper's tracking
# scenario does; tests/test_fmu.py checks that they agree.
SETTINGS: dict[str, Param] = {s.name: s for s in (
    Param("dt_plant", "s", 1e-4, 1e-6, 1e-3,
          "plant RK4 step: a doStep of H runs H/dt_plant steps when whole, else ceil(H/dt_plant) steps of H/n",
          "NOTES 1 (0.1 ms); bounds of src/birthsim/scenario.py DT_PLANT"),
    Param("init.x_c", "m", 0.281, -1.0, 1.0, "initial end-effector x (at rest; inside the workspace)",
          "paper s7.1; bounds of scenario.py POSITION"),
    Param("init.y_c", "m", -0.010, -1.0, 1.0, "initial end-effector y (at rest; inside the workspace)",
          "paper s7.1; bounds of scenario.py POSITION"),
    Param("init.P", "Pa", 1.0e5, 0.0, 2e6, "initial absolute pressure, all four chambers",
          "NOTES 4 (atmospheric); bounds of scenario.py INITIAL_P"),
    Param("init.T", "K", 298.0, 200.0, 400.0, "initial temperature, all four chambers",
          "paper T3; bounds of scenario.py INITIAL_T"),
    Param("init.xi1", "N*s", 0.0, -1e6, 1e6, "initial integrator state int z3 dt (31)",
          "birthsim_simulate starts at 0; bounds [own]: far beyond what a run reaches"),
    Param("init.xi2", "N*s", 0.0, -1e6, 1e6, "initial integrator state int z7 dt (47)",
          "birthsim_simulate starts at 0; bounds [own]: far beyond what a run reaches"),
    Param("init.obs_x", "N*s", 0.0, -1e6, 1e6, "initial external-force observer state s_x (models/observer.py; "
          "0 at rest gives F_hat = 0)", "birthsim_simulate starts at 0; bounds [own]: far beyond what a run reaches"),
    Param("init.obs_y", "N*s", 0.0, -1e6, 1e6, "initial external-force observer state s_y",
          "birthsim_simulate starts at 0; bounds [own]: far beyond what a run reaches"),
)}


# ----------------------------------------------------------------------------- units

_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_NAMED = {  # SI derived units in base exponents
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "K": {"K": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2}, "Pa": {"kg": 1, "m": -1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "Hz": {"s": -1}, "1": {},
}


def si_exponents(unit: str) -> dict[str, int]:
    """Base-unit exponents of a unit of the tables (``"N s/m"``, ``"J/(kg K)"``, ``"m^3/(s Pa)"``).

    Grammar: a product of factors separated by spaces or ``*``; ``/`` divides by the next
    factor; a factor is a symbol with an optional integer ``^n`` or a parenthesised product.
    """
    tokens = re.findall(r"[A-Za-z]+|\d+|[()*/^-]", unit)
    pos = 0

    def factor():
        nonlocal pos
        tok = tokens[pos]
        pos += 1
        if tok == "(":
            e = product()
            if tokens[pos] != ")":
                raise ValueError(f"unit {unit!r}: ')' expected")
            pos += 1
        elif tok in _NAMED:
            e = dict(_NAMED[tok])
        else:
            raise ValueError(f"unit {unit!r}: unknown symbol {tok!r}")
        if pos < len(tokens) and tokens[pos] == "^":
            sign = -1 if tokens[pos + 1] == "-" else 1
            pos += 2 if sign > 0 else 3
            n = sign * int(tokens[pos - 1])
            e = {k: v * n for k, v in e.items()}
        return e

    def product():
        nonlocal pos
        e = factor()
        while pos < len(tokens) and tokens[pos] != ")":
            div = tokens[pos] == "/"
            if tokens[pos] in "*/":
                pos += 1
            f = factor()
            for k, v in f.items():
                e[k] = e.get(k, 0) + (-v if div else v)
        return {k: v for k, v in e.items() if v}

    e = product()
    if pos != len(tokens):
        raise ValueError(f"unit {unit!r}: unexpected {tokens[pos]!r}")
    return e


# ----------------------------------------------------------------------------- variables

CAUSALITY = ("parameter", "input", "output", "local")
VARIABILITY = ("fixed", "tunable", "discrete", "continuous")


@dataclass
class Var:
    """One model variable of an FMU."""

    name: str
    type: str                  # Real, Integer, String
    causality: str
    variability: str
    doc: str
    unit: str = "-"
    start: float | int | str | None = None
    lo: float | None = None
    hi: float | None = None
    choices: tuple = ()
    block: str = ""            # the layout block it belongs to (a C offset macro per block)
    vr: int = -1

    @property
    def initial(self) -> str | None:
        if self.causality == "parameter":
            return "exact"
        if self.causality in ("output", "local"):
            return "calculated"
        return None


def _param_var(q: Param, name: str | None = None, block: str = "p", variability: str = "fixed") -> Var:
    return Var(name or f"p.{q.name}", "Real", "parameter", variability, f"{q.doc} [{q.source}]", q.unit,
               q.default, q.lo, q.hi, q.choices, block)


def _layout_vars(lay: L.Layout, causality: str, block: str, variability: str = "continuous",
                 start: dict | None = None) -> list[Var]:
    out = []
    for e in lay.elements:
        s = None if causality in ("output", "local") else (start or {}).get(e.name, 0.0)
        out.append(Var(e.name, "Real", causality, variability, e.doc or f"{lay.name} {e.name}: {lay.doc}",
                       e.unit, s, block=block))
    return out


def _map_var() -> Var:
    return Var("valve_map_file", "String", "parameter", "fixed",
               "packed valve map file (python -m birthsim_codegen.fmu pack-map); empty: the default map in the "
               f"FMU's resources/{MAP_RESOURCE} ({provenance.repo_relative(map_file.DEFAULT_MAP)})", start="",
               block="map")


def plant_variables() -> list[Var]:
    """The plant FMU's variables, in value-reference order per type."""
    rest = [e for e in L.STATE.elements if e.name not in L.MEAS.names]
    v = [_param_var(q) for q in P.PARAMS]
    v += [_param_var(SETTINGS["dt_plant"], "dt_plant", "dt")]
    v += [_param_var(SETTINGS[n], n, "init") for n in ("init.x_c", "init.y_c", "init.P", "init.T")]
    v += _layout_vars(L.VOLTAGES, "input", "U", "continuous", {n: 5.0 for n in L.VOLTAGES.names})   # 5 V: closed
    v += _layout_vars(L.FORCE, "input", "fext")
    v += _layout_vars(L.MEAS, "output", "meas")
    v += [Var("x_c", "Real", "output", "continuous", "end-effector x in R0 (eqs. 3, 10)", "m", block="pos"),
          Var("y_c", "Real", "output", "continuous", "end-effector y in R0 (eqs. 3, 10)", "m", block="pos")]
    v += _layout_vars(L.Layout("rest", rest), "local", "rest")
    v.append(_map_var())
    return v


def controller_variables() -> list[Var]:
    """The controller FMU's variables, in value-reference order per type."""
    ids = ", ".join(f"{i} = {c.name}" for i, c in enumerate(controller_table.CONTROLLERS))
    v = [_param_var(q) for q in P.PARAMS]
    v += [_param_var(SETTINGS[n], n, "init") for n in (f"init.{x}" for x in L.XI.names)]
    v += _layout_vars(L.MEAS, "input", "meas", start={"P_p1": 1e5, "P_n1": 1e5, "P_p2": 1e5, "P_n2": 1e5})
    ref_start = {"K_pneud1": 1091.0, "K_pneud2": 540.0}    # paper s7.1: K_pneu(0) at P_atm (NOTES 4)
    v += _layout_vars(L.REF, "input", "ref", start=ref_start)
    sched_start = {"K_clx": 2000.0, "K_cly": 2000.0, "B_cl1": 300.0, "B_cl2": 400.0}      # paper s7.1
    v += _layout_vars(L.SCHED, "input", "sched", start=sched_start)
    v += _layout_vars(L.VOLTAGES, "output", "U")
    for lay, block in ((L.Z, "z"), (L.U_AT, "u_AT"), (L.QREQ, "q_req"), (L.QSAT, "q_sat"), (L.GAINS, "gains"),
                       (L.XI, "xi"), (L.F_HAT, "F_hat"), (L.AW, "aw")):
        v += _layout_vars(lay, "output", block)
    v.append(Var("controller", "Integer", "parameter", "fixed",
                 f"the controller law (models/controller_table.py): {ids}", start=0, lo=0,
                 hi=len(controller_table.CONTROLLERS) - 1, block="controller"))
    v.append(_map_var())
    return v


VARIABLES = {"birthsim_plant": plant_variables, "birthsim_controller": controller_variables}
DESCRIPTIONS = {
    "birthsim_plant": "BirthSIM 2-DOF pneumatic robot plant (Herzig et al., CEP 2018, section 3): RK4 of eqs. 5, "
                      "8-11 with valve map (Fig. 5), voltages and force held over a step",
    "birthsim_controller": "BirthSIM controller per control period (Herzig et al., CEP 2018, sections 5 and 7): "
                           "backstepping, impedance or full-model backstepping on the measurements",
}


TYPE_ORDER = ("Real", "Integer", "String")


def number(vars_: list[Var]) -> list[Var]:
    """Order by type (Reals, Integers, Strings) and assign value references 0, 1, ... across types.

    Unique across types, as FMI 3.0 requires (FMI 2.0 allows it); the C core finds a value's
    array by the range its reference is in.  FMI 3.0's ``time`` takes the next one.
    """
    vars_ = sorted(vars_, key=lambda v: TYPE_ORDER.index(v.type))
    for k, v in enumerate(vars_):
        v.vr = k
    names = [v.name for v in vars_]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate FMU variable names: {sorted({n for n in names if names.count(n) > 1})}")
    return vars_


def type_index(vars_: list[Var], v: Var) -> int:
    """The position of ``v`` among the variables of its type (its index in the C array of that type)."""
    return v.vr - sum(1 for u in vars_ if TYPE_ORDER.index(u.type) < TYPE_ORDER.index(v.type))


# ----------------------------------------------------------------------------- modelDescription.xml

def _num(x: float) -> str:
    return repr(float(x))


def feeds_through(name: str, v: Var) -> bool:
    """Whether output ``v`` depends on the inputs at the same instant: the controller's law outputs do (its
    integrators xi, advanced by doStep, do not); the plant's outputs are its state's."""
    return name == "birthsim_controller" and v.block != "xi"


def guid(name: str, content_hash: str, vars_: list[Var]) -> str:
    """A GUID from what the binary and the description depend on (the generated C's hash, the variables)."""
    h = hashlib.sha256(f"{name}\0{content_hash}\0".encode())
    for v in vars_:
        h.update(repr((v.name, v.type, v.causality, v.variability, v.unit, v.start, v.lo, v.hi, v.vr)).encode())
    d = h.hexdigest()
    return "{" + f"{d[:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}" + "}"


def _units_to_variables(units) -> list[str]:
    """The description from the units' definitions to the opening of the variables: the same in FMI 2.0
    and 3.0 (units by their SI base exponents, the log categories, the default experiment)."""
    lines = []
    for u in units:
        e = si_exponents(u)
        attrs = "".join(f' {k}="{e[k]}"' for k in _BASE if k in e)
        lines.append(f'    <Unit name="{escape(u, {chr(34): "&quot;"})}"><BaseUnit{attrs}/></Unit>')
    return lines + ['  </UnitDefinitions>', '  <LogCategories>',
                    '    <Category name="logStatusError" description="errors: bad calls, values out of bounds, a '
                    'run that leaves the model"/>',
                    '    <Category name="logStatusWarning" description="warnings"/>',
                    '    <Category name="logAll" description="everything, with the calls"/>',
                    '  </LogCategories>',
                    '  <DefaultExperiment startTime="0.0" stepSize="0.001"/>', '  <ModelVariables>']


def model_description(name: str, vars_: list[Var], content_hash: str, sources: list[str]) -> str:
    """The modelDescription.xml text (FMI 2.0, co-simulation)."""
    units = sorted({v.unit for v in vars_ if v.type == "Real" and v.unit != "-"})
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{guid(name, content_hash, vars_)}"',
             f'  description="{escape(DESCRIPTIONS[name])}"',
             f'  generationTool="birthsim_codegen.fmu (content hash {content_hash[:16]})"',
             '  variableNamingConvention="structured" numberOfEventIndicators="0">',
             f'  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"',
             '    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"',
             '    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false"'
             ' needsExecutionTool="false">',
             '    <SourceFiles>', *[f'      <File name="{s}"/>' for s in sources if s.endswith(".c")],
             '    </SourceFiles>', '  </CoSimulation>', '  <UnitDefinitions>']
    lines += _units_to_variables(units)
    for i, v in enumerate(vars_):
        init = f' initial="{v.initial}"' if v.initial else ""
        lines.append(f'    <!-- index {i + 1} -->')
        lines.append(f'    <ScalarVariable name="{v.name}" valueReference="{v.vr}" causality="{v.causality}" '
                     f'variability="{v.variability}"{init}')
        lines.append(f'      description="{escape(v.doc, {chr(34): "&quot;"})}">')
        attrs = ""
        if v.type == "Real" and v.unit != "-":
            attrs += f' unit="{escape(v.unit)}"'
        if v.lo is not None and v.type in ("Real", "Integer"):
            f = _num if v.type == "Real" else str
            attrs += f' min="{f(v.lo)}" max="{f(v.hi)}"'
        if v.start is not None:
            s = _num(v.start) if v.type == "Real" else (str(v.start) if v.type == "Integer" else escape(v.start))
            attrs += f' start="{s}"'
        lines.append(f'      <{v.type}{attrs}/>')
        lines.append('    </ScalarVariable>')
    index = {v.name: i + 1 for i, v in enumerate(vars_)}
    inputs = [index[v.name] for v in vars_ if v.causality == "input"]
    outs = [v for v in vars_ if v.causality == "output"]
    lines += ['  </ModelVariables>', '  <ModelStructure>', '    <Outputs>']
    for v in outs:
        if feeds_through(name, v):
            lines.append(f'      <Unknown index="{index[v.name]}" dependencies="{" ".join(map(str, inputs))}" '
                         f'dependenciesKind="{" ".join(["dependent"] * len(inputs))}"/>')
        else:
            lines.append(f'      <Unknown index="{index[v.name]}" dependencies=""/>')
    lines += ['    </Outputs>', '    <InitialUnknowns>']
    lines += [f'      <Unknown index="{index[v.name]}"/>' for v in outs]
    lines += ['    </InitialUnknowns>', '  </ModelStructure>', '</fmiModelDescription>', '']
    return "\n".join(lines)


def model_description_3(name: str, vars_: list[Var], content_hash: str) -> str:
    """The modelDescription.xml text (FMI 3.0, co-simulation): the same variables, typed, with ``time``."""
    units = sorted({v.unit for v in vars_ if v.type == "Real" and v.unit != "-"})
    q = {chr(34): "&quot;"}
    t_vr = len(vars_)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<fmiModelDescription fmiVersion="3.0" modelName="{name}" '
             f'instantiationToken="{guid(name, content_hash, vars_)}"',
             f'  description="{escape(DESCRIPTIONS[name])}"',
             f'  generationTool="birthsim_codegen.fmu (content hash {content_hash[:16]})"',
             '  variableNamingConvention="structured">',
             f'  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"',
             '    canGetAndSetFMUState="false" canSerializeFMUState="false" providesDirectionalDerivatives="false"',
             '    providesAdjointDerivatives="false" hasEventMode="false" needsExecutionTool="false"/>',
             '  <UnitDefinitions>']
    lines += _units_to_variables(units)
    lines += [
              f'    <Float64 name="time" valueReference="{t_vr}" causality="independent" variability="continuous" '
              'unit="s" description="simulation time"/>']
    tag = {"Real": "Float64", "Integer": "Int32", "String": "String"}
    for v in vars_:
        attrs = f' name="{v.name}" valueReference="{v.vr}" causality="{v.causality}" variability="{v.variability}"'
        if v.initial:
            attrs += f' initial="{v.initial}"'
        if v.type == "Real" and v.unit != "-":
            attrs += f' unit="{escape(v.unit)}"'
        if v.lo is not None and v.type in ("Real", "Integer"):
            f = _num if v.type == "Real" else str
            attrs += f' min="{f(v.lo)}" max="{f(v.hi)}"'
        if v.start is not None and v.type != "String":
            attrs += f' start="{_num(v.start) if v.type == "Real" else v.start}"'
        attrs += f' description="{escape(v.doc, q)}"'
        if v.type == "String":
            lines.append(f'    <String{attrs}><Start value="{escape(str(v.start), q)}"/></String>')
        else:
            lines.append(f'    <{tag[v.type]}{attrs}/>')
    inputs = [str(v.vr) for v in vars_ if v.causality == "input"]
    dep = f' dependencies="{" ".join(inputs)}" dependenciesKind="{" ".join(["dependent"] * len(inputs))}"'
    outs = [v for v in vars_ if v.causality == "output"]
    lines += ['  </ModelVariables>', '  <ModelStructure>']
    none = ' dependencies=""'
    lines += [f'    <Output valueReference="{v.vr}"{dep if feeds_through(name, v) else none}/>' for v in outs]
    lines += [f'    <InitialUnknown valueReference="{v.vr}"/>' for v in outs]
    lines += ['  </ModelStructure>', '</fmiModelDescription>', '']
    return "\n".join(lines)


def build_description_3(name: str, sources: list[str]) -> str:
    """sources/buildDescription.xml (FMI 3.0): the C files that make the binary."""
    return "\n".join(['<?xml version="1.0" encoding="UTF-8"?>', '<fmiBuildDescription fmiVersion="3.0">',
                      f'  <BuildConfiguration modelIdentifier="{name}">', '    <SourceFileSet language="C99">',
                      *[f'      <SourceFile name="{s}"/>' for s in sources],
                      '    </SourceFileSet>', '  </BuildConfiguration>', '</fmiBuildDescription>', ''])


# ----------------------------------------------------------------------------- the C tables

def _c_str(s: str) -> str:
    return json.dumps(s)     # a C string literal for the ASCII texts of the tables


def c_header(name: str, vars_: list[Var], content_hash: str) -> str:
    """``fmu_model.h``: the GUID, the variable tables and one offset macro per block."""
    reals = [v for v in vars_ if v.type == "Real"]
    ints = [v for v in vars_ if v.type == "Integer"]
    strs = [v for v in vars_ if v.type == "String"]
    out = [f"/* Generated by birthsim_codegen.fmu for {name}. Do not edit. */",
           "#ifndef FMU_MODEL_H", "#define FMU_MODEL_H", '#include "fmu_common_types.h"',
           f"#define FMU_MODEL_IDENTIFIER {_c_str(name)}",
           f"#define FMU_GUID {_c_str(guid(name, content_hash, vars_))}",
           f"#define FMU_IS_{name.upper()} 1",
           f"#define FMU_NR {len(reals)}", f"#define FMU_NI {len(ints)}", f"#define FMU_NS {len(strs)}",
           f"#define FMU_MAP_RESOURCE {_c_str(MAP_RESOURCE)}", f"#define FMU_MAP_MAGIC {_c_str(MAP_MAGIC)}"]
    out.append("#define FMU_STATE_NAMES {" + ", ".join(map(_c_str, L.STATE.names)) + "}")
    out.append("#define FMU_WORKSPACE_MARGIN_NAMES {" + ", ".join(map(_c_str, L.WORKSPACE_MARGIN_NAMES)) + "}")
    out.append(f"#define FMU_VR_TIME {len(vars_)}  /* FMI 3.0's independent variable */")
    blocks: dict[str, int] = {}
    for v in vars_:      # the first index of each block in the C array of its type
        blocks.setdefault(f"{v.type[0]}_{v.block}", type_index(vars_, v))
    out += [f"#define FMU_VR_{k.upper()} {i}" for k, i in blocks.items()]
    choice_rows = []
    for v in reals:
        if v.choices:
            choice_rows.append(f"static const double FMU_CHOICES_{v.vr}[] = {{{', '.join(map(_num, v.choices))}}};")
    out += choice_rows

    def row(v: Var) -> str:
        lo = "-HUGE_VAL" if v.lo is None else (_num(v.lo) if v.type == "Real" else str(v.lo))
        hi = "HUGE_VAL" if v.hi is None else (_num(v.hi) if v.type == "Real" else str(v.hi))
        st = "0" if v.type == "String" or v.start is None else (_num(v.start) if v.type == "Real" else str(v.start))
        ch = f"FMU_CHOICES_{v.vr}, {len(v.choices)}" if v.choices else "0, 0"
        unit = "" if v.unit == "-" or v.type != "Real" else v.unit
        return (f"    {{{_c_str(v.name)}, {_c_str(unit)}, {st}, {lo}, {hi}, FMU_{v.causality.upper()}, "
                f"FMU_{v.variability.upper()}, {ch}}},")

    for label, group in (("FMU_REALS", reals), ("FMU_INTS", ints), ("FMU_STRINGS", strs)):
        out.append(f"static const fmu_var {label}[{max(len(group), 1)}] = {{")
        out += [row(v) for v in group] or ['    {"", "", 0, 0, 0, FMU_LOCAL, FMU_FIXED, 0, 0},']
        out.append("};")
    out += ["#endif", ""]
    return "\n".join(out)


# ----------------------------------------------------------------------------- the packed map

def pack_map(path: str | Path) -> str:
    """The text of a packed valve map (a header line, then one double per line, round-trip exact)."""
    U, Pg, Q = map_file.read(path)
    vec = ValveTable(U, Pg, Q, str(path)).pack()
    return packed_text(vec, provenance.repo_relative(Path(path).resolve()))


def packed_text(vec: np.ndarray, source: str) -> str:
    head = f"{MAP_MAGIC} {VMAP_VERSION} {vec.size} {source}"
    return head + "\n" + "\n".join(repr(float(x)) for x in vec) + "\n"


# ----------------------------------------------------------------------------- rendering

C_SOURCES = ("fmu_common.c", "fmu_common.h", "fmu_common_types.h")
API_C = {"2.0": "fmu_fmi2.c", "3.0": "fmu_fmi3.c"}
FMI_VERSIONS = tuple(API_C)
MODEL_C = {"birthsim_plant": "fmu_plant.c", "birthsim_controller": "fmu_controller.c"}


@dataclass
class Rendered:
    """One FMU as files: ``files`` maps a path inside the FMU to its text."""

    name: str
    files: dict[str, str] = field(default_factory=dict)
    c_sources: list[str] = field(default_factory=list)     # the .c files of sources/, to compile


def render(name: str, fmi_version: str = "2.0", gen_dir: Path = provenance.GENERATED) -> Rendered:
    """Every text file of FMU ``name`` for FMI ``fmi_version`` (modelDescription, sources/, resources/), in memory."""
    manifest = json.loads((Path(gen_dir) / provenance.MANIFEST_NAME).read_text())
    if manifest.get("valve_map", {}).get("size") != VMAP_N:
        raise ValueError("generated/ was made for another valve-map layout: run make codegen")
    vars_ = number(VARIABLES[name]())
    gen_c = [s for s in manifest["sources"] if s in ("birthsim_gen.c", "birthsim_vmap.c")]
    gen_h = sorted(f for f in manifest["files"] if f.endswith(".h"))
    own = [*C_SOURCES, API_C[fmi_version], MODEL_C[name]]
    c_sources = [*gen_c, "fmu_common.c", API_C[fmi_version], MODEL_C[name]]
    r = Rendered(name, c_sources=c_sources)
    if fmi_version == "2.0":
        r.files["modelDescription.xml"] = model_description(name, vars_, manifest["content_hash"], c_sources)
    else:
        r.files["modelDescription.xml"] = model_description_3(name, vars_, manifest["content_hash"])
        r.files["sources/buildDescription.xml"] = build_description_3(name, c_sources)
    for f in [*gen_c, *gen_h]:
        r.files[f"sources/{f}"] = (Path(gen_dir) / f).read_text()
    for f in own:
        r.files[f"sources/{f}"] = (HERE / f).read_text()
    r.files["sources/fmu_model.h"] = c_header(name, vars_, manifest["content_hash"])
    r.files[f"resources/{MAP_RESOURCE}"] = pack_map(map_file.DEFAULT_MAP)
    return r
