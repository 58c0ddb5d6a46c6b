"""Emit the registry's functions as C, with headers and a manifest: :func:`render`, then :func:`write`.

:func:`render` returns ``{file name: text}`` and touches no disk but a scratch folder of
CasADi's; :func:`write` puts the texts into a folder; :func:`generate` does both.  This
module, through :func:`write`, is the only writer of ``generated/``.  Output is
deterministic: the same sources and CasADi version give byte-identical files (no dates,
no absolute paths).  No valve map goes in: maps are run-time data, the input
``valve_map`` of the functions that read one (:mod:`birthsim_models.valve_data`).

Besides CasADi's ``birthsim_gen.c/.h`` the output holds

- ``birthsim_sizes.h``: the work-buffer sizes and, from :mod:`birthsim_models.layout`,
  the size and every element's offset of each named vector (``BIRTHSIM_STATE_N``,
  ``BIRTHSIM_REF_K_PNEUD1``, ``BIRTHSIM_LOG_G_Z``, ...), so the C reads vectors by name;
- ``birthsim_controllers.h``: the C driver's dispatch table of the controllers, in the
  order of :mod:`birthsim_models.controller_table` (a controller's C id is its position);
- ``birthsim_vmap_layout.h``: the packed valve map's layout (:mod:`birthsim_models.valve_data`);
- the hand-written C copied from ``codegen/c/``: the driver ``birthsim_sim.c/.h``, the
  sensing ``birthsim_sense.c/.h`` and the valve-map kernels ``birthsim_vmap.c/.h``, which
  the generated functions call by name (declared to CasADi as external functions: the
  generator compiles ``birthsim_vmap.c`` alone into a scratch library to do so), the link's
  protocol ``birthsim_rt_proto.c/.h``; and the sources of the programs (:data:`PROGRAMS`:
  the real-time loop ``birthsim-rt`` and its timer reference ``birthsim-timer-floor``), which
  are not compiled into the library;
- ``birthsim_lanes_kern.h``, ``birthsim_lanes_n.h``: the plant step and the controller laws for
  several runs per call (:mod:`birthsim_codegen.lanes`), compiled by ``birthsim_lanes.c``;
- ``manifest.json``: content hash, tools, the valve-map layout and default map, parameters,
  layouts, controllers, every function's inputs and outputs, and the SHA-256 of every
  other generated file.
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import casadi as ca

from birthsim_models import controller_table, layout, params, valve_data
from birthsim_models import valve as valve_model

from . import build, lanes, provenance, registry, valve_map

PREFIX = "birthsim_"
C_NAME = "birthsim_gen"
VMAP_LAYOUT = "birthsim_vmap_layout.h"
VMAP_KERNEL = "birthsim_vmap.c"
CG_OPTIONS = {"with_header": True, "casadi_int": "long long int", "casadi_real": "double",
              "cpp": False, "with_export": True, "verbose": False, "mex": False}
HAND_WRITTEN = Path(__file__).parent / "c"
# Hand-written C that is not part of the library: the programs' own sources (a main(), POSIX I/O),
# compiled by `make rt` into build/bin/ (program name -> its sources besides the library's; birthsim-rt's
# rig drivers of birthsim_rt_io.h are listed in birthsim_rt_drivers.c: birthsim_rt_udp.c, and the worked
# example's, whose sources codegen/build.py adds from examples/rig_driver/).  The library stays pure C99
# without I/O, for an I/O board's firmware as much as for ctypes.
PROGRAMS = {"birthsim-rt": ("birthsim_rt_main.c", "birthsim_rt_drivers.c", "birthsim_rt_udp.c",
                            "birthsim_rt_posix.c"),
            "birthsim-timer-floor": ("birthsim_timer_floor.c", "birthsim_rt_posix.c")}
PROGRAM_ONLY = frozenset(f for srcs in PROGRAMS.values() for f in srcs)
# Library sources a control program does not link ("loop_sources" of the manifest: birthsim-rt, a
# rig's firmware, examples/rig_driver): the lane driver runs sweeps on the host, never a loop.
SWEEP_ONLY = frozenset({"birthsim_lanes.c"})

# Columns of one row of the simulation log written by birthsim_simulate (see c/birthsim_sim.c).
LOG_COLUMNS = list(layout.LOG.names)


def _io(f: ca.Function, kind: str):
    n = f.n_in() if kind == "in" else f.n_out()
    out = []
    for i in range(n):
        name = f.name_in(i) if kind == "in" else f.name_out(i)
        sp = f.sparsity_in(i) if kind == "in" else f.sparsity_out(i)
        out.append({"name": name, "shape": [sp.size1(), sp.size2()]})
    return out


def _rename(f: ca.Function, name: str) -> ca.Function:
    """The same function under its exported C symbol name."""
    ins = f.sx_in() if f.is_a("SXFunction") else f.mx_in()
    return ca.Function(name, ins, f.call(ins), f.name_in(), f.name_out())


def _casadi_c(built, banner: str) -> tuple[dict[str, str], dict[str, int]]:
    """CasADi's C and header for every function, and the largest work-buffer sizes."""
    cg = ca.CodeGenerator(C_NAME + ".c", CG_OPTIONS)
    sz = {"arg": 0, "res": 0, "iw": 0, "w": 0}
    for spec, f in built:
        g = _rename(f, PREFIX + spec.name)
        cg.add(g)
        for k in sz:
            sz[k] = max(sz[k], int(getattr(g, f"sz_{k}")()))
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(tmp + "/")
        texts = {C_NAME + s: banner + Path(tmp, C_NAME + s).read_text() for s in (".c", ".h")}
    return texts, sz


def _sizes_header(digest: str, sz: dict) -> str:
    lines = [
        "/* Generated by birthsim codegen from models/layout.py. Do not edit. */",
        "#ifndef BIRTHSIM_SIZES_H", "#define BIRTHSIM_SIZES_H",
        f'#define BIRTHSIM_HASH "{digest}"',
        *[f"#define BIRTHSIM_SZ_{k.upper()} {max(v, 1)}" for k, v in sz.items()],
        "/* parameter vector entries the driver reads (models/params.py) */",
        f"#define BIRTHSIM_P_N {params.N_PARAMS}",
        *[f"#define BIRTHSIM_P_{layout.c_name(q.name)} {params.INDEX[q.name]}  /* {q.unit} */"
          for q in params.PARAMS],
        "/* divergence guard: |y_i| beyond this many strokes stops a run */",
        f"#define BIRTHSIM_STROKE_FACTOR {layout.STROKE_FACTOR!r}",
        "/* what the plant model covers (models/layout.py MODEL_*): the plant's valve map's pressures"
        " (from the map, to MODEL_P_TOL), temperatures, speeds */",
        f"#define BIRTHSIM_MODEL_P_TOL {layout.MODEL_P_TOL!r}",
        f"#define BIRTHSIM_MODEL_T_MIN {layout.MODEL_T_RANGE[0]!r}",
        f"#define BIRTHSIM_MODEL_T_MAX {layout.MODEL_T_RANGE[1]!r}",
        f"#define BIRTHSIM_MODEL_V_MAX {layout.MODEL_V_MAX!r}",
        "/* the imex step's cap on h lambda of the friction mode at rest (models/layout.py), checked along the run */",
        f"#define BIRTHSIM_IMEX_FRICTION_H_LAMBDA_MAX {layout.IMEX_FRICTION_H_LAMBDA_MAX!r}",
    ]
    for lay in layout.ALL:
        lines += lay.c_macros()
    lines += ["/* the control tick (codegen/c/birthsim_tick.h): its codes, in the order of models/layout.py */",
              f"#define BIRTHSIM_TICK_EVENTS_MAX {layout.TICK_EVENTS_MAX}",
              f"#define BIRTHSIM_TICK_PATH_MAX {layout.TICK_PATH_MAX}"]
    for prefix, names in (("FAULT", layout.FAULT_KINDS), ("LOOP", layout.LOOP_STATES),
                          ("TICK_CMD", layout.TICK_COMMANDS), ("TICK_RESULT", layout.TICK_RESULTS),
                          ("TICK_CHECK", layout.TICK_CHECKS), ("TICK_WHY", layout.TICK_WHY),
                          ("TICK_EV", layout.TICK_EVENT_TYPES)):
        lines += [f"#define BIRTHSIM_{prefix}_{layout.c_name(n)} {i}" for i, n in enumerate(names)]
    src = ", ".join(str(layout.STATE.index(n)) for n in layout.MEAS.names)
    lines += ["/* for each element of meas, its position in state (same names) */",
              f"#define BIRTHSIM_MEAS_FROM_STATE {{{src}}}", "#endif", ""]
    return "\n".join(lines)


def _controllers_header() -> str:
    entries = controller_table.CONTROLLERS
    lines = ["/* Generated by birthsim codegen from models/controller_table.py. Do not edit. */",
             "#ifndef BIRTHSIM_CONTROLLERS_H", "#define BIRTHSIM_CONTROLLERS_H", '#include "birthsim_gen.h"',
             f"#define BIRTHSIM_N_CONTROLLERS {len(entries)}",
             "/* controller C id -> generated law; the id is the position in the table */",
             *[f"#define BIRTHSIM_CONTROLLER_{e.name.upper()} {i}" for i, e in enumerate(entries)],
             "#define BIRTHSIM_CONTROLLER_FUNCTIONS { " + ", ".join(PREFIX + e.name for e in entries) + " }",
             "/* per controller: the stiffness it tracks (eq. 15 or its full-model form), its tuning check",
             " * (BIRTHSIM_TUNING_*: eq. 64 through gain_tuning, or cartesian_tuning's margins), whether it",
             " * renders a full Cartesian stiffness (else K_clxy must be 0), its work-buffer sizes */",
             *[f"#define BIRTHSIM_TUNING_{t.upper()} {i}" for i, t in enumerate(TUNINGS)],
             "#define BIRTHSIM_CONTROLLER_K_PNEU { " + ", ".join(PREFIX + e.k_pneu for e in entries) + " }",
             "#define BIRTHSIM_CONTROLLER_TUNING { " + ", ".join(f"BIRTHSIM_TUNING_{_tuning(e).upper()}"
                                                                for e in entries) + " }",
             "#define BIRTHSIM_CONTROLLER_FULL_STIFFNESS { " + ", ".join(str(int(e.full_stiffness))
                                                                         for e in entries) + " }",
             *[f"#define BIRTHSIM_CONTROLLERS_SZ_{k} ({_max_macro([PREFIX + e.name + '_SZ_' + k for e in entries])})"
               for k in ("ARG", "RES", "IW", "W")],
             "#endif", ""]
    return "\n".join(lines)


# The tunings the control tick can check (codegen/c/birthsim_tick.c): a controller table entry names one.
TUNINGS = ("gain_tuning", "cartesian_tuning")


def _tuning(entry) -> str:
    if entry.tuning not in TUNINGS:
        raise ValueError(f"controller {entry.name!r}: tuning {entry.tuning!r} is not one the control tick checks "
                         f"({', '.join(TUNINGS)}): add it to codegen/c/birthsim_tick.c and TUNINGS")
    return entry.tuning


def _max_macro(names: list[str]) -> str:
    """A C constant expression: the largest of the macros ``names``."""
    expr = names[0]
    for n in names[1:]:
        expr = f"(({n}) > ({expr}) ? ({n}) : ({expr}))"
    return expr


def _vmap_layout_header() -> str:
    return "\n".join(["/* Generated by birthsim codegen from models/valve_data.py. Do not edit. */",
                      "#ifndef BIRTHSIM_VMAP_LAYOUT_H", "#define BIRTHSIM_VMAP_LAYOUT_H",
                      *valve_data.c_macros(), "#endif", ""])


def _valve_map_entry() -> dict:
    """The manifest's ``valve_map``: the packed layout the code reads and the default map file."""
    return {"layout": "models/valve_data.py", "version": valve_data.VERSION, "size": valve_data.N,
            "max_voltages": valve_data.U_MAX, "max_pressures": valve_data.P_MAX, "sigma_points": valve_data.S_MAX,
            "default": provenance.repo_relative(valve_map.DEFAULT_MAP)}


def _manifest(digest, built, files: dict[str, str]) -> dict:
    return {
        "format": 3,
        "content_hash": digest,
        "library": provenance.library_path(digest).name,
        "tools": {"casadi": ca.__version__},
        "valve_map": _valve_map_entry(),
        "casadi_int": "long long",
        "params": [{"name": q.name, "unit": q.unit, "default": q.default} for q in params.PARAMS],
        "layouts": {lay.name: lay.manifest() for lay in layout.ALL},
        "ref": list(layout.REF.names),
        "state": list(layout.STATE.names),
        "log_columns": LOG_COLUMNS,
        "controllers": [{"name": e.name, "c_id": i, "display": e.display, "source": e.source}
                        for i, e in enumerate(controller_table.CONTROLLERS)],
        "sources": sorted(n for n in files if n.endswith(".c") and n not in PROGRAM_ONLY),
        "loop_sources": sorted(n for n in files if n.endswith(".c") and n not in PROGRAM_ONLY | SWEEP_ONLY),
        "programs": {name: list(srcs) for name, srcs in PROGRAMS.items()},
        "files": {n: provenance.text_digest(t) for n, t in sorted(files.items())},
        "functions": [
            {"name": spec.name, "symbol": PREFIX + spec.name, "equations": spec.equations, "doc": spec.doc,
             "inputs": _io(f, "in"), "outputs": _io(f, "out")}
            for spec, f in built
        ],
    }


def _build(layout_h: str) -> list:
    """The registry built on the C valve-map kernels (compiled alone into a scratch library)."""
    with tempfile.TemporaryDirectory() as tmp:
        Path(tmp, VMAP_LAYOUT).write_text(layout_h)
        so = build.compile_kernel(HAND_WRITTEN / VMAP_KERNEL, Path(tmp), Path(tmp) / "libbirthsim_vmap.so")
        return registry.build_all(valve_model.Lookup.external(str(so)))


def render() -> dict[str, str]:
    """Every file of ``generated/`` as text, ``{name: text}``, the manifest included."""
    layout_h = _vmap_layout_header()
    built = _build(layout_h)
    digest = provenance.content_hash(ca.__version__)
    banner = (f"/* Generated by birthsim codegen from models/.\n"
              f" * content hash {digest}\n * CasADi {ca.__version__}. Do not edit: run make codegen. */\n")
    files, sz = _casadi_c(built, banner)
    files["birthsim_sizes.h"] = _sizes_header(digest, sz)
    files["birthsim_controllers.h"] = _controllers_header()
    files[VMAP_LAYOUT] = layout_h
    files.update(lanes.render(built, banner))      # the lane kernels of birthsim_lanes.c
    for src in sorted(HAND_WRITTEN.glob("*")):
        files[src.name] = src.read_text()
    files[provenance.MANIFEST_NAME] = json.dumps(_manifest(digest, built, files), indent=1) + "\n"
    return files


def write(files: dict[str, str], out_dir: Path) -> None:
    """Write rendered files into ``out_dir`` (created if missing)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (out_dir / name).write_text(text)


def generate(out_dir: Path) -> dict:
    """Render and write ``generated/``; return the manifest."""
    files = render()
    write(files, out_dir)
    return json.loads(files[provenance.MANIFEST_NAME])
