"""Emit the lane kernels: the plant step and the controller laws for ``N_LANES`` runs per call.

Every scalar of a CasADi SX function becomes a vector of ``N_LANES`` doubles (GCC vector
extensions, ``bl_v`` of ``codegen/c/birthsim_lanes.c``): one statement per SX instruction,
the same operation in the same order as CasADi's own C of that function, so that a lane
computes what the scalar code computes.  Inputs and outputs are structure-of-arrays:
element ``nz`` of lane ``l`` of an input is at ``arg[i][nz * N_LANES + l]``.

The text is written once, as ``birthsim_lanes_kern.h``; the driver includes it once per
instruction set (baseline SSE2, AVX2, AVX-512F: ``#pragma GCC target``) and picks one at
run time by cpuid.  The operations map to helpers the driver defines per instruction set
(``BL_F(name)``): arithmetic, comparisons and selects are exact vector operations (IEEE,
correctly rounded, no contraction: the library is compiled ``-std=c99``, which means
``-ffp-contract=off``); square root is the vector instruction (correctly rounded, bit for
bit the scalar ``sqrt``); the transcendental functions either call the scalar libm per
lane (``exact``: bit for bit the scalar path) or glibc's vector math library libmvec
(within 4 ulp of libm per call; the default for sweeps).  Each kernel is emitted twice:
for ``exact`` as above, for ``fast`` with each shared denominator inverted once
(:func:`kernel`).

What is emitted: the plant step's flow part of each friction law, ``plant_step_flows_eq9``
and ``plant_step_flows_lugre`` (the SX functions ``plant_step_eq9`` and ``plant_step_lugre``
call after the valve map's forward lookup, which runs per lane through the scalar kernel
of ``birthsim_vmap.c`` or its uniform-grid lane form; the driver runs the law of the
call's parameters, one law per call) and each controller's law ``<name>_law`` (found in
the controller's composition; the inverse map that follows it runs per lane the same way),
then the anti-windup stage ``anti_windup`` every controller calls after its inverse map.
Their input and output names are checked here against what the driver assumes, so that a
model change that breaks the correspondence stops ``make codegen`` instead of giving other
numbers.
"""
from __future__ import annotations

import collections
import math

import casadi as ca

from birthsim_models import controller_table

N_LANES = 8          # runs per call: one AVX-512 vector of doubles, two AVX2, four SSE2

KERNEL_HEADER = "birthsim_lanes_kern.h"
COUNT_HEADER = "birthsim_lanes_n.h"

# (inputs, outputs) the driver (c/birthsim_lanes.c) passes, by function
PLANT_IO = (["x", "q_m", "F_cart", "h", "p"], ["x_next"])
LAW_IO = (["meas", "ref", "sched", "xi", "p"], ["xi_dot", "z", "u_AT", "q_req", "gains", "F_hat", "dq_dxi"])
AW_IO = (["xi_rate", "dq_dxi", "q_req", "q_sat", "meas", "p"], ["xi_dot", "aw"])

_BIN = {ca.OP_ADD: "+", ca.OP_SUB: "-", ca.OP_MUL: "*", ca.OP_DIV: "/"}
# comparisons and logic: 1.0 / 0.0 as CasADi's C gives them
_CMP = {ca.OP_LT: "lt", ca.OP_LE: "le", ca.OP_EQ: "eq", ca.OP_NE: "ne", ca.OP_AND: "and", ca.OP_OR: "or"}
# unary operations by helper name (BL_F(name) in the driver; the math functions take the exact flag)
_UNARY_EXACT = {ca.OP_NOT: "not", ca.OP_FABS: "fabs", ca.OP_SIGN: "sign", ca.OP_SQRT: "sqrt"}
_UNARY_MATH = {ca.OP_EXP: "exp", ca.OP_LOG: "log", ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_TAN: "tan",
               ca.OP_ASIN: "asin", ca.OP_ACOS: "acos", ca.OP_ATAN: "atan", ca.OP_SINH: "sinh", ca.OP_COSH: "cosh",
               ca.OP_TANH: "tanh", ca.OP_ASINH: "asinh", ca.OP_ACOSH: "acosh", ca.OP_ATANH: "atanh",
               ca.OP_EXPM1: "expm1", ca.OP_LOG1P: "log1p", ca.OP_ERF: "erf", ca.OP_FLOOR: "floor",
               ca.OP_CEIL: "ceil"}
_BINARY_EXACT = {ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax", ca.OP_IF_ELSE_ZERO: "if_else_zero", **_CMP}
_BINARY_MATH = {ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow", ca.OP_ATAN2: "atan2", ca.OP_FMOD: "fmod",
                ca.OP_HYPOT: "hypot", ca.OP_COPYSIGN: "copysign"}
_OP_NAMES = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}


def _const(v: float) -> str:
    if math.isnan(v):
        return "BL_SPLAT(NAN)"
    if math.isinf(v):
        return f"BL_SPLAT({'-' if v < 0 else ''}INFINITY)"
    return f"BL_SPLAT({v!r})"       # repr: the shortest text that reads back as the same double


def _shared_denominators(f: ca.Function) -> dict:
    """``{division's instruction: its denominator}`` for the divisions of ``f`` whose denominator divides
    more than once; a denominator is named by the instruction that computes it (or ``("in", slot)``),
    found by following CasADi's reuse of work slots."""
    last, den = {}, {}
    for k in range(f.n_instructions()):
        op, i, o = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_DIV:
            den[k] = last.get(i[1], ("in", i[1]))
        if op != ca.OP_OUTPUT:
            last[o[0]] = k
    uses = collections.Counter(den.values())
    return {k: d for k, d in den.items() if uses[d] > 1}


def kernel(f: ca.Function, name: str, fast: bool = False) -> str:
    """The lane C of the SX function ``f`` as ``static void BL_K(name)(arg, res, ex)``.

    ``fast``: each denominator that divides more than once is inverted once and multiplied
    (x / d -> x * (1 / d), within one ulp of the division each time): the plant step's 122
    divisions are 49 distinct denominators, and a vector division costs as much as eight to
    sixteen multiplications (measured: a lane run 21 % faster).  The fast mode's kernels only;
    the exact ones divide as CasADi's C does.
    """
    if not f.is_a("SXFunction"):
        raise TypeError(f"lane kernel {name}: {f.name()} is a {f.class_name()}, expected an SXFunction")
    lines = [f"/* {f.name()}: {f.n_instructions()} instructions, inputs "
             f"{', '.join(f.name_in())}, outputs {', '.join(f.name_out())}"
             + (", shared denominators inverted once (fast mode)" if fast else "") + " */",
             f"static void BL_K({name})(const double *const *arg, double *const *res, int ex)", "{"]
    n_w = max(int(f.sz_w()), 1)
    lines.append("    bl_v " + ", ".join(f"w{i}" for i in range(n_w)) + ";")
    shared = _shared_denominators(f) if fast else {}
    if shared:
        lines.append("    bl_v " + ", ".join(f"r{i}" for i in range(len(set(shared.values())))) + ";")
    lines.append("    (void)ex;")
    recip = {}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        i, o = f.instruction_input(k), f.instruction_output(k)
        if k in shared:
            d = shared[k]
            if d not in recip:
                recip[d] = f"r{len(recip)}"
                lines.append(f"    {recip[d]} = BL_SPLAT(1.) / w{i[1]};")
            lines.append(f"    w{o[0]} = w{i[0]} * {recip[d]};")
            continue
        if op == ca.OP_INPUT:
            s = f"w{o[0]} = BL_LOAD(arg[{i[0]}] + {i[1] * N_LANES});"
        elif op == ca.OP_OUTPUT:
            s = f"BL_STORE(res[{o[0]}] + {o[1] * N_LANES}, w{i[0]});"
        elif op == ca.OP_CONST:
            s = f"w{o[0]} = {_const(float(f.instruction_constant(k)))};"
        elif op == ca.OP_ASSIGN:
            s = f"w{o[0]} = w{i[0]};"
        elif op in _BIN:
            s = f"w{o[0]} = w{i[0]} {_BIN[op]} w{i[1]};"
        elif op == ca.OP_NEG:
            s = f"w{o[0]} = -w{i[0]};"
        elif op == ca.OP_SQ:
            s = f"w{o[0]} = w{i[0]} * w{i[0]};"
        elif op == ca.OP_TWICE:
            s = f"w{o[0]} = BL_SPLAT(2.) * w{i[0]};"
        elif op == ca.OP_INV:
            s = f"w{o[0]} = BL_SPLAT(1.) / w{i[0]};"
        elif op in _UNARY_EXACT:
            s = f"w{o[0]} = BL_F({_UNARY_EXACT[op]})(w{i[0]});"
        elif op in _UNARY_MATH:
            s = f"w{o[0]} = BL_F({_UNARY_MATH[op]})(w{i[0]}, ex);"
        elif op in _BINARY_EXACT:
            s = f"w{o[0]} = BL_F({_BINARY_EXACT[op]})(w{i[0]}, w{i[1]});"
        elif op in _BINARY_MATH:
            s = f"w{o[0]} = BL_F({_BINARY_MATH[op]})(w{i[0]}, w{i[1]}, ex);"
        else:
            raise NotImplementedError(f"lane kernel {name}: CasADi operation {_OP_NAMES.get(op, op)} "
                                      f"(instruction {k} of {f.name()}) has no lane form in codegen/lanes.py")
        lines.append("    " + s)
    lines.append("}")
    return "\n".join(lines)


def _check_io(f: ca.Function, io) -> None:
    got = (list(f.name_in()), list(f.name_out()))
    if got != (list(io[0]), list(io[1])):
        raise ValueError(f"lane kernel of {f.name()}: inputs/outputs {got}, the lane driver "
                         f"(codegen/c/birthsim_lanes.c) expects {io}")


def _flows_of(f: ca.Function) -> ca.Function:
    """The one SX function a law-specific plant step (``plant_step_eq9``, ``plant_step_lugre``) calls
    after its lookup: its flow part, ``<name>_flows`` (:func:`birthsim_codegen.registry._flat`)."""
    parts = [g for g in f.find_functions() if g.name() == f.name() + "_flows"]
    if len(parts) != 1 or not parts[0].is_a("SXFunction"):
        raise ValueError(f"lane kernels: {f.name()} does not call one SX function {f.name()}_flows "
                         f"(it calls {[g.name() for g in f.find_functions()]})")
    return parts[0]


def _law_of(f: ca.Function, name: str) -> ca.Function:
    laws = [g for g in f.find_functions() if g.name() == name + "_law"]
    if len(laws) != 1 or not laws[0].is_a("SXFunction"):
        raise ValueError(f"lane kernels: the controller {name} does not call one SX law {name}_law "
                         f"(it calls {[g.name() for g in f.find_functions()]})")
    return laws[0]


def _anti_windup_of(f: ca.Function) -> ca.Function:
    """The anti-windup stage a controller's composition calls after its inverse map (registry._anti_windup)."""
    stages = [g for g in f.find_functions() if g.name() == "anti_windup"]
    if len(stages) != 1 or not stages[0].is_a("SXFunction"):
        raise ValueError(f"lane kernels: the controller {f.name()} does not call one SX function anti_windup "
                         f"(it calls {[g.name() for g in f.find_functions()]})")
    return stages[0]


def render(built, banner: str) -> dict[str, str]:
    """``{birthsim_lanes_kern.h: the plant step's flow part and every controller's law in lanes,
    birthsim_lanes_n.h: the lane count}``.

    ``built``: the registry's ``[(Spec, Function)]`` (:func:`birthsim_codegen.registry.build_all`).
    """
    fns = {spec.name: f for spec, f in built}
    parts = [banner.rstrip("\n"),
             "/* Lane kernels (codegen/lanes.py), included by birthsim_lanes.c once per instruction set;",
             " * BL_K(name) names a kernel in that set, BL_F(name) a helper of the driver. */"]
    for law in ("eq9", "lugre"):
        step = _flows_of(fns["plant_step_" + law])
        _check_io(step, PLANT_IO)
        parts += [kernel(step, "plant_step_flows_" + law), kernel(step, "plant_step_flows_" + law + "_fast", True)]
    laws = {False: [], True: []}
    for e in controller_table.CONTROLLERS:
        law = _law_of(fns[e.name], e.name)
        _check_io(law, LAW_IO)
        for fast in (False, True):
            k_name = e.name + "_law" + ("_fast" if fast else "")
            parts.append(kernel(law, k_name, fast))
            laws[fast].append(f"BL_K({k_name})")
    aw = _anti_windup_of(fns[controller_table.CONTROLLERS[0].name])
    _check_io(aw, AW_IO)
    parts += [kernel(aw, "anti_windup"), kernel(aw, "anti_windup_fast", True)]
    parts.append("/* the laws by controller C id (birthsim_controllers.h), exact mode's and fast mode's */")
    for fast, suffix in ((False, ""), (True, "_fast")):
        parts.append(f"static void (*const BL_K(laws{suffix})[{len(laws[fast])}])(const double *const *, "
                     f"double *const *, int) = {{{', '.join(laws[fast])}}};")
    parts.append("")
    count = "\n".join(["/* Generated by birthsim codegen (codegen/lanes.py). Do not edit. */",
                       "#ifndef BIRTHSIM_LANES_N_H", "#define BIRTHSIM_LANES_N_H",
                       "/* runs per call of birthsim_simulate_lanes */", f"#define BIRTHSIM_LANES_N {N_LANES}",
                       "/* an initialiser of BIRTHSIM_LANES_N copies of c */",
                       f"#define BIRTHSIM_LANES_SPLAT(c) {{{', '.join(['c'] * N_LANES)}}}",
                       "#endif", ""])
    return {KERNEL_HEADER: "\n\n".join(parts), COUNT_HEADER: count}
