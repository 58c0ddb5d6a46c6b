"""Microcontroller builds of the control path (Cortex-M7 and Cortex-M4F, float64 and float32).

A firmware is built for one controller valve map: the map's inverse tables (the sigma grid, the
pressure rows, the voltages, the flow limits: the part of the packed map the controller's
saturated inverse reads, eq. 59's flows to voltages) are written as a C const table (flash) in
the chosen precision (``double`` or ``float``) and resolution (every ``stride_s``-th sigma point
and ``stride_p``-th pressure row of the synthesized map, the last always kept: a coarser table
exact at its nodes).  The table, the recorded ticks and every object go to ``build/mcu/``, not
``generated/``: they depend on a map file (run-time data, docs/valve_maps.md) and on the
cross tools, and ``generated/`` stays the deterministic output of the models alone.

Pieces:

- :func:`inverse_tables`, :func:`map_c`: the compiled-in map (``codegen/mcu/c/birthsim_mcu_vmap.c``
  reads it);
- :class:`Recording`, :func:`replay_c`: ticks of host closed-loop runs as the replay's C data;
  :class:`TickRecording`, :func:`tick_data_c`: calls of the host loop into the tick.  The recorders
  themselves run the simulator and the host loop, so they are the runtime's (``birthsim.mcu.record``,
  ``birthsim.mcu.record_tick``): this package imports nothing of the runtime (tests/test_layering.py);
- :func:`build`, :func:`build_tick`: one variant (:data:`VARIANTS`) cross-compiled with ``-Werror``
  into an ELF for QEMU's MPS2 boards (``codegen/mcu/c/``: start-up, link script, replay harnesses),
  with its sizes (:func:`inspect`) and the ``__aeabi_d*`` soft-double routines it links
  (:func:`soft_double_callers`); :func:`run_qemu`, :func:`run_qemu_tick`: run one, parse its outputs;
- :func:`build_host`, :func:`build_probe`, :func:`build_closed_loop`: the same code for the host, in
  either precision, for the runtime's studies (``birthsim.mcu.study``: float32 and the map options
  over whole runs and over the map's domain; ``birthsim.mcu.closed_loop_study``: the firmware's
  controller in the host's closed loop).

Command line: ``python -m birthsim.mcu`` (``make mcu``) builds every variant and prints the size
table (it records host runs first, so it is the runtime's); docs/deploy.md, "Microcontroller", has
the measurements.
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

from birthsim_models import layout as L
from birthsim_models import valve_data as vd

from .. import build as host_build
from .. import provenance

HERE = Path(__file__).parent
C_DIR = HERE / "c"
OUT = provenance.REPO / "build" / "mcu"
GENERATED = provenance.GENERATED

CROSS_CC = os.environ.get("ARM_CC", "arm-none-eabi-gcc")
CROSS_SIZE = os.environ.get("ARM_SIZE", "arm-none-eabi-size")
CROSS_NM = os.environ.get("ARM_NM", "arm-none-eabi-nm")
QEMU = os.environ.get("QEMU_ARM", "qemu-system-arm")

# The host's warnings (birthsim_codegen.build.CFLAGS: strict, errors; unused parameters allowed
# for CasADi's generated signatures) without -fPIC and -fno-semantic-interposition (a shared
# object's options; a firmware is one static image).  -ffp-contract=off: no fused multiply-add
# (GCC contracts by default on ARM, not on x86-64), so a float64 firmware computes what the host
# computes.  -fno-math-errno: sqrt becomes the FPU's instruction (the code never reads errno).
WARN = [f for f in host_build.CFLAGS if f not in ("-fPIC", "-fno-semantic-interposition") and not f.startswith("-O")]
COMMON = ["-ffp-contract=off", "-fno-math-errno", "-Dcasadi_int=int"]
CROSS = ["-mthumb", "-mfloat-abi=hard", "-ffunction-sections", "-fdata-sections", "-fstack-usage",
         "--specs=nano.specs"]
LINK = ["-nostartfiles", "-Wl,--gc-sections", "-lm"]
# float32: casadi_real is float, and so are the generated code's literals (CasADi prints them as
# double constants, which would promote every operation to double)
FLOAT32 = ["-Dcasadi_real=float", "-DBIRTHSIM_MCU_FLOAT32=1", "-fsingle-precision-constant",
           "-include", str(C_DIR / "birthsim_mcu_float32.h")]
FLOAT64 = ["-Dcasadi_real=double", "-DBIRTHSIM_MCU_FLOAT32=0"]


@dataclasses.dataclass(frozen=True)
class Variant:
    """One firmware: CPU, arithmetic precision, optimisation, and the QEMU board that runs it."""
    name: str
    cpu: list
    precision: str        # "f64" or "f32"
    opt: str
    machine: str          # qemu-system-arm -M

    @property
    def bits(self) -> int:
        return 64 if self.precision == "f64" else 32


M7 = ["-mcpu=cortex-m7", "-mfpu=fpv5-d16"]
M4F = ["-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16"]
VARIANTS = {v.name: v for v in (
    Variant("m7-f64", M7, "f64", "-O2", "mps2-an500"),
    Variant("m7-f32", M7, "f32", "-O2", "mps2-an500"),
    Variant("m4f-f64", M4F, "f64", "-Os", "mps2-an386"),
    Variant("m4f-f32", M4F, "f32", "-O2", "mps2-an386"),
)}


class ToolMissing(RuntimeError):
    """A cross tool (arm-none-eabi-gcc, qemu-system-arm) is not installed."""


def have(tool: str) -> bool:
    return shutil.which(tool) is not None


def need(tool: str) -> str:
    path = shutil.which(tool)
    if not path:
        raise ToolMissing(f"{tool} not found: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi "
                          f"qemu-system-arm (docs/deploy.md, Microcontroller)")
    return path


# ----------------------------------------------------------------------------- the compiled-in map
def _keep(n: int, stride: int) -> np.ndarray:
    """Indices 0, stride, 2 stride, ... and n - 1 (the table's range is kept whole)."""
    if not (isinstance(stride, int) and 1 <= stride <= n - 1):
        raise ValueError(f"stride {stride!r} must be an integer from 1 to {n - 1} (the grid has {n} points)")
    idx = list(range(0, n, stride))
    if idx[-1] != n - 1:
        idx.append(n - 1)
    return np.asarray(idx)


def inverse_tables(vector, stride_s: int = 1, stride_p: int = 1) -> dict:
    """The inverse tables of a packed map (models/valve_data.py), every ``stride_s``-th sigma point and
    ``stride_p``-th pressure row (the last of each kept), at their actual sizes."""
    u = vd.unpack(vector)
    i_s, i_p = _keep(u["S"].size, stride_s), _keep(u["PI"].size, stride_p)
    t = {"s": u["S"][i_s], "pi": u["PI"][i_p], "inv": u["INV"][np.ix_(i_p, i_s)],
         "qmax": u["QMAX"][i_p], "qmin": u["QMIN"][i_p], "stride_s": stride_s, "stride_p": stride_p}
    t["mode_s"], t["mode_pi"] = vd.lookup_mode(t["s"]), vd.lookup_mode(t["pi"])
    return t


def n_constants(t: dict) -> int:
    """Numbers in a table's arrays (grids, voltages, limits)."""
    return sum(int(np.size(t[k])) for k in ("s", "pi", "inv", "qmax", "qmin"))


def _lit(x: float, precision: str) -> str:
    """An exact C literal: hexadecimal floating point of the double, or of its nearest float (suffix f)."""
    if precision == "f32":
        return float(np.float32(x)).hex() + "f"
    return float(x).hex()


def _array(name: str, a, precision: str, per_line: int = 4) -> str:
    a = np.asarray(a, float).reshape(-1)
    rows = [", ".join(_lit(v, precision) for v in a[i:i + per_line]) for i in range(0, a.size, per_line)]
    return f"static const bsm_map_t {name}[{a.size}] = {{\n  " + ",\n  ".join(rows) + "\n};\n"


def map_c(t: dict, precision: str, info: str) -> str:
    """The C source of a compiled-in map (birthsim_mcu_vmap.h) in ``precision`` ("f64": double, "f32": float)."""
    if precision not in ("f64", "f32"):
        raise ValueError(f"map precision {precision!r} must be 'f64' or 'f32'")
    guard = "1" if precision == "f32" else "0"
    out = [f"/* The controller's inverse valve map, compiled in (birthsim_codegen.mcu): {info}. Do not edit. */",
           "#include \"birthsim_vmap_layout.h\"", "#include \"birthsim_mcu_vmap.h\"",
           f"#if BIRTHSIM_MCU_MAP_FLOAT != {guard}",
           f"#error \"this table is {'float' if guard == '1' else 'double'}: "
           f"build with -DBIRTHSIM_MCU_MAP_FLOAT={guard}\"",
           "#endif", f"const char birthsim_mcu_map_info[] = {json.dumps(info)};"]
    for key, name in (("s", "map_s"), ("pi", "map_pi"), ("inv", "map_inv"), ("qmax", "map_qmax"),
                      ("qmin", "map_qmin")):
        out.append(_array(name, t[key], precision))
    out.append("const birthsim_mcu_map birthsim_mcu_inverse_map = {\n"
               f"  {t['s'].size}, {t['pi'].size}, {t['mode_s']}, {t['mode_pi']},\n"
               f"  {_lit(t['pi'][0], precision)}, {_lit(t['pi'][-1], precision)},\n"
               "  map_s, map_pi, map_inv, map_qmax, map_qmin\n};\n")
    return "\n".join(out)


def map_info(vmap, t: dict, precision: str) -> str:
    return (f"{vmap.name} sha256 {vmap.sha256[:16]} {precision} stride_s {t['stride_s']} stride_p {t['stride_p']} "
            f"{t['s'].size}x{t['pi'].size}")


# ----------------------------------------------------------------------------- recorded ticks
IN_BLOCKS = (("MEAS", L.MEAS.size), ("REF", L.REF.size), ("SCHED", L.SCHED.size), ("XI", L.XI.size),
             ("JET", 8))
OUT_BLOCKS = (("U", 4), ("Q_SAT", 4), ("XI_DOT", L.XI.size), ("JR", 8))


def _offsets(blocks):
    off, o = {}, 0
    for name, n in blocks:
        off[name] = (o, n)
        o += n
    return off, o


IN_OFF, IN_N = _offsets(IN_BLOCKS)
OUT_OFF, OUT_N = _offsets(OUT_BLOCKS)


def replay_header() -> str:
    lines = ["/* Replay layout (birthsim_codegen.mcu IN_BLOCKS, OUT_BLOCKS). Do not edit. */",
             "#ifndef BIRTHSIM_MCU_REPLAY_H", "#define BIRTHSIM_MCU_REPLAY_H"]
    for pre, off, n in (("IN", IN_OFF, IN_N), ("OUT", OUT_OFF, OUT_N)):
        lines += [f"#define REPLAY_{pre}_{k} {o}  /* {m} values */" for k, (o, m) in off.items()]
        lines.append(f"#define REPLAY_{pre}_N {n}")
    lines += ["extern const int replay_n;", "extern const casadi_real replay_p[];",
              "extern const casadi_real replay_in[][REPLAY_IN_N];",
              "extern const char birthsim_mcu_map_info[];", "#endif", ""]
    return "\n".join(lines)


@dataclasses.dataclass
class Recording:
    """Ticks of closed-loop runs (``scenario`` names the segments): ``inputs`` (n, IN_N), ``p`` (the
    controller's parameters), and the host library's outputs for them, ``expected`` (n, OUT_N)."""
    scenario: str
    controller: str
    inputs: np.ndarray
    p: np.ndarray
    expected: np.ndarray


def replay_c(rec: Recording, precision: str) -> str:
    lit = lambda x: _lit(x, precision)  # noqa: E731
    rows = ",\n".join("  {" + ", ".join(lit(v) for v in row) + "}" for row in rec.inputs)
    return "\n".join([
        f"/* {rec.inputs.shape[0]} recorded ticks: {rec.scenario} / {rec.controller} "
        f"(birthsim.mcu.record). Do not edit. */",
        "#include \"birthsim_gen.h\"", "#include \"birthsim_mcu_replay.h\"",
        f"const int replay_n = {rec.inputs.shape[0]};",
        "const casadi_real replay_p[] = {" + ", ".join(lit(v) for v in rec.p) + "};",
        f"const casadi_real replay_in[][REPLAY_IN_N] = {{\n{rows}\n}};", ""])


# ----------------------------------------------------------------------------- builds
def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
    return path


def _run(cmd, **kw):
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    if p.returncode:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed ({p.returncode}):\n{p.stdout}{p.stderr}")
    return p


@dataclasses.dataclass
class Firmware:
    """A built variant: its ELF, sizes (bytes), the soft-double routines linked, the largest stack frames."""
    variant: Variant
    elf: Path
    text: int
    data: int
    bss: int
    soft_double: list
    map_bytes: int
    zeros_bytes: int
    replay_bytes: int
    frames: list
    state_buf: int = 0    # the tick replay's state buffer (bss; the tick uses birthsim_tick_state_size() of it)

    @property
    def flash(self) -> int:
        return self.text + self.data

    @property
    def ram(self) -> int:
        return self.data + self.bss

    @property
    def flash_control(self) -> int:
        """Flash without the recorded ticks: what the control path needs."""
        return self.flash - self.replay_bytes


def precision_flags(precision: str, map_precision: str | None = None) -> list[str]:
    map_precision = map_precision or precision
    return (FLOAT32 if precision == "f32" else FLOAT64) + [f"-DBIRTHSIM_MCU_MAP_FLOAT={int(map_precision == 'f32')}"]


def sources(folder: Path) -> list[Path]:
    """The firmware's C: the generated functions, the compiled-in lookup, start-up, the replay."""
    return [GENERATED / "birthsim_gen.c", C_DIR / "birthsim_mcu_vmap.c", C_DIR / "startup.c", C_DIR / "replay.c",
            folder / "map.c", folder / "replay_data.c"]


def prepare(folder: Path, rec: Recording, vmap, precision: str, stride_s: int = 1, stride_p: int = 1,
            map_precision: str | None = None) -> None:
    """Write the map, the recorded ticks and the replay header into ``folder``."""
    map_precision = map_precision or precision
    t = inverse_tables(vmap.vector, stride_s, stride_p)
    _write(folder / "map.c", map_c(t, map_precision, map_info(vmap, t, map_precision)))
    _write(folder / "replay_data.c", replay_c(rec, precision))
    _write(folder / "birthsim_mcu_replay.h", replay_header())


def build(variant: Variant, rec: Recording, vmap, folder: Path | None = None, **map_opts) -> Firmware:
    """Cross-compile ``variant`` (-Werror) with ``rec``'s ticks and ``vmap``'s inverse into ``folder``/fw.elf."""
    cc = need(CROSS_CC)
    folder = Path(folder or OUT / variant.name)
    prepare(folder, rec, vmap, variant.precision, **map_opts)
    mp = map_opts.get("map_precision")
    flags = [*WARN, *COMMON, *CROSS, *variant.cpu, variant.opt, *precision_flags(variant.precision, mp),
             f"-DBSM_CTL={rec.controller}",
             "-I", folder, "-I", GENERATED, "-I", C_DIR]
    objs = []
    for src in sources(folder):
        obj = folder / (src.stem + ".o")
        _run([cc, *flags, "-c", src, "-o", obj], cwd=folder)
        objs.append(obj)
    elf = folder / "fw.elf"
    _run([cc, *CROSS, *variant.cpu, "-T", C_DIR / "mcu.ld", *objs, "-o", elf, *LINK,
          f"-Wl,-Map={folder / 'fw.map'}"], cwd=folder)
    return inspect(variant, elf, folder)


# the recorded data a replay firmware carries (not part of the control path's flash)
RECORDED = ("replay_in", "replay_p", "tick_calls", "tick_cfg", "tick_sense", "tick_p")


def inspect(variant: Variant, elf: Path, folder: Path) -> Firmware:
    out = _run([need(CROSS_SIZE), "-A", elf]).stdout
    sec = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\.\S+)\s+(\d+)\s+\d+", out, re.M)}
    text = sec.get(".isr_vector", 0) + sec.get(".text", 0) + sec.get(".ARM.exidx", 0)
    syms = _run([need(CROSS_NM), "-S", "--size-sort", elf]).stdout
    soft = sorted({m.group(1) for m in re.finditer(r"\b(__aeabi_d\w+|__aeabi_[fil]2d|__aeabi_d2\w+)\b", syms)})
    size_of = {}
    for line in syms.splitlines():
        parts = line.split()
        if len(parts) == 4:
            size_of[parts[3]] = size_of.get(parts[3], 0) + int(parts[1], 16)
    map_bytes = sum(v for k, v in size_of.items() if k.startswith("map_"))
    frames = []
    for su in folder.glob("*.su"):
        for line in su.read_text().splitlines():
            f = line.split("\t")
            if len(f) >= 2:
                frames.append((int(f[1]), f[0].split(":")[-1]))
    return Firmware(variant, elf, text, sec.get(".data", 0), sec.get(".bss", 0), soft, map_bytes,
                    sum(v for k, v in size_of.items() if k.endswith("_zeros")),
                    sum(size_of.get(k, 0) for k in RECORDED), sorted(frames, reverse=True)[:3],
                    size_of.get("state_buf", 0))


def build_host(folder: Path, rec: Recording, vmap, precision: str, **map_opts) -> Path:
    """The replay for the host (gcc, BSM_HOST): ``exe in.bin out.bin``."""
    cc = os.environ.get("CC", "gcc")
    prepare(folder, rec, vmap, precision, **map_opts)
    mp = map_opts.get("map_precision")
    exe = folder / "replay_host"
    srcs = [s for s in sources(folder) if s.name != "startup.c"]
    _run([cc, *WARN, "-O2", *COMMON, *precision_flags(precision, mp), "-DBSM_HOST", f"-DBSM_CTL={rec.controller}",
          "-I", folder, "-I", GENERATED,
          "-I", C_DIR, *srcs, "-o", exe, "-lm"], cwd=folder)
    return exe


def replay_host(exe: Path, inputs: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Replay rows of ``inputs`` (IN_BLOCKS) through a host build; the outputs (OUT_BLOCKS) as doubles."""
    folder = exe.parent
    fin, fout = folder / "in.bin", folder / "out.bin"
    np.concatenate([np.asarray(p, "<f8"), np.asarray(inputs, "<f8").reshape(-1)]).tofile(fin)
    _run([exe, fin, fout])
    return np.fromfile(fout, "<f8").reshape(-1, OUT_N)


# QEMU's MPS2 boards clock SysTick from their 25 MHz system clock; with -icount shift=0 every instruction
# takes 1 ns of virtual time, so one SysTick count is 40 instructions (QEMU counts instructions, not cycles)
MPS2_SYSCLK_HZ = 25e6
ICOUNT_NS_PER_INSN = 1.0
INSN_PER_COUNT = 1e9 / MPS2_SYSCLK_HZ / ICOUNT_NS_PER_INSN


def qemu_command(fw: Firmware) -> list:
    return [need(QEMU), "-M", fw.variant.machine, "-nographic", "-monitor", "none", "-serial", "none",
            "-icount", "shift=0", "-semihosting-config", "enable=on,target=native", "-kernel", fw.elf]


def _clock(f, res: dict, n: int) -> None:
    """The replay's "CLOCK sum max" line as instructions per call (mean, max)."""
    res["insn_per_call"] = (INSN_PER_COUNT * int(f[1]) / max(n, 1), INSN_PER_COUNT * int(f[2]))


def run_qemu(fw: Firmware, timeout: float = 600.0) -> dict:
    """Run a firmware on its QEMU board; its outputs (n, OUT_N), the stack it used, its status."""
    cmd = qemu_command(fw)
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout)
    dt = np.dtype("<u8") if fw.variant.bits == 64 else np.dtype("<u4")
    ft = np.float64 if fw.variant.bits == 64 else np.float32
    rows, failed, stack, end, begin, clock = [], [], None, None, None, None
    # QEMU writes the semihosting console (SYS_WRITE0) to its standard error
    for line in (p.stdout + p.stderr).splitlines():
        f = line.split()
        if not f:
            continue
        if f[0] in ("R", "F"):
            bits = np.array([int(h, 16) for h in f[2:]], dtype=dt)
            rows.append(bits.view(ft).astype(float))
            if f[0] == "F":
                failed.append(int(f[1]))
        elif f[0] == "STACK":
            stack = int(f[1]), int(f[2])
        elif f[0] == "END":
            end = int(f[1])
        elif f[0] == "BEGIN":
            begin = line[6:]
        elif f[0] == "CLOCK":
            clock = f
    res = {"returncode": p.returncode, "outputs": np.array(rows).reshape(-1, OUT_N), "failed": failed,
           "stack": stack, "end": end, "map": begin, "tail": (p.stdout + p.stderr)[-500:], "insn_per_call": None}
    if clock:
        _clock(clock, res, len(rows))
    return res


def build_probe(folder: Path, vmap, stride_s: int = 1, stride_p: int = 1, map_precision: str = "f64",
                precision: str = "f64") -> Path:
    """The map probe (codegen/mcu/c/map_probe.c) for the host with one compiled-in table."""
    cc = os.environ.get("CC", "gcc")
    t = inverse_tables(vmap.vector, stride_s, stride_p)
    _write(folder / "map.c", map_c(t, map_precision, map_info(vmap, t, map_precision)))
    exe = folder / "map_probe"
    _run([cc, *WARN, "-O2", *COMMON, *precision_flags(precision, map_precision), "-I", folder, "-I", GENERATED,
          "-I", C_DIR, C_DIR / "map_probe.c", C_DIR / "birthsim_mcu_vmap.c", folder / "map.c", "-o", exe, "-lm"],
         cwd=folder)
    return exe


def probe(exe: Path, q, P) -> np.ndarray:
    """(U, q_sat) of a map probe at the pairs (q, P)."""
    fin, fout = exe.parent / "probe_in.bin", exe.parent / "probe_out.bin"
    np.column_stack([np.asarray(q, "<f8").ravel(), np.asarray(P, "<f8").ravel()]).tofile(fin)
    _run([exe, fin, fout])
    return np.fromfile(fout, "<f8").reshape(-1, 2)


def domain_points(vmap, per_cell: int = 7, n_sigma: int = 4001):
    """Requests over the inverse's whole domain: pressures ``per_cell`` per pressure cell (off the nodes),
    flows from the full exhaust to the full fill at each (uniform in sigma, dense near zero flow), and a
    margin of 2 % beyond both (saturated)."""
    u = vd.unpack(vmap.vector)
    pi = u["PI"]
    P = np.linspace(pi[0], pi[-1], (pi.size - 1) * per_cell + 2)
    sig = np.linspace(-1.02, 1.02, n_sigma)
    s = np.sign(sig) * sig**2
    qmax, qmin = np.interp(P, pi, u["QMAX"]), np.interp(P, pi, u["QMIN"])
    q = np.where(s[None, :] >= 0, s[None, :] * qmax[:, None], -s[None, :] * qmin[:, None])
    return q.ravel(), np.repeat(P, sig.size)


# one step of a 12-bit DAC over the valve's 0-10 V set-point range (docs/NOTES.md section 2)
DAC_LSB_V = 10.0 / 4096


def compare_tick(out: np.ndarray, expected: np.ndarray) -> dict:
    """A tick replay's outputs against the host's: the discrete elements (unit "-", integral: states, flags,
    counts, codes) equal, NaN where the host has NaN, the largest difference of each element relative to
    its largest magnitude over the calls."""
    names = L.TICK_OUT.names
    fin = np.where(np.isfinite(expected), expected, 0.0)
    disc = [j for j, n in enumerate(names)
            if L.TICK_OUT.unit(n) in ("-", "bits") and np.array_equal(fin[:, j], np.round(fin[:, j]))]
    both = np.isnan(out) & np.isnan(expected)
    nan_equal = bool(np.array_equal(np.isnan(out), np.isnan(expected)))
    discrete_equal = bool(np.array_equal(np.where(both, 0, out)[:, disc], np.where(both, 0, expected)[:, disc]))
    d = np.where(both, 0.0, np.abs(out - expected))
    scale = np.where(np.isnan(expected), 0.0, np.abs(expected)).max(axis=0)
    scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
    u = [names.index(n) for n in ("U_p1", "U_n1", "U_p2", "U_n2")]
    du_tick = np.where(np.isnan(d[:, u]), np.inf, d[:, u]).max(axis=1)   # a NaN on one side only: infinite
    return {"calls": int(out.shape[0]), "discrete": [names[j] for j in disc],
            "discrete_equal": discrete_equal, "nan_equal": nan_equal,
            "max_rel_to_range": float(np.nanmax(d / scale)), "max_dU_V": float(np.nanmax(d[:, u])),
            "p99_dU_V": float(np.percentile(du_tick, 99)), "ticks_over_dac_lsb": int(np.sum(du_tick > DAC_LSB_V)),
            "bit_identical_fraction": float(np.mean((d == 0)))}


def size_table(fws, runs: dict | None = None) -> str:
    """The size table (bytes): flash = text + data ("control": without the recorded data), RAM = data + bss +
    the stack the replay used (for the tick: its state, birthsim_tick_state_size(), not the replay's buffer)."""
    head = (f"{'variant':9} {'flash':>9} {'control':>9} {'map':>8} {'zeros':>8} {'data':>5} {'bss':>6} "
            f"{'stack':>6} {'RAM':>7}  soft-double")
    lines = [head]
    for fw in fws:
        r = (runs or {}).get(fw.variant.name)
        st = r["stack"][0] if r and r.get("stack") else None
        ram = fw.ram + (st or 0) - fw.state_buf + ((r or {}).get("state") or 0)
        lines.append(f"{fw.variant.name:9} {fw.flash:9d} {fw.flash_control:9d} {fw.map_bytes:8d} {fw.zeros_bytes:8d} "
                     f"{fw.data:5d} {fw.bss:6d} {st if st is not None else '-':>6} {ram:7d}  "
                     + (",".join(fw.soft_double) if fw.soft_double else "none"))
    return "\n".join(lines)


CROSS_OBJDUMP = os.environ.get("ARM_OBJDUMP", "arm-none-eabi-objdump")
SOFT_DOUBLE = re.compile(r"<(__aeabi_d\w+|__aeabi_[fil]2d|__aeabi_ul2d)>")


def soft_double_callers(elf: Path) -> dict:
    """{function: sorted soft-double routines it calls} from the disassembly (calls between the soft-double
    routines themselves left out)."""
    out = _run([need(CROSS_OBJDUMP), "-d", elf]).stdout
    calls, fn = {}, None
    for line in out.splitlines():
        m = re.match(r"^[0-9a-f]+ <(.+)>:$", line)
        if m:
            fn = m.group(1)
            continue
        m = SOFT_DOUBLE.search(line)
        if m and fn and re.search(r"\sbl?\s", line) and not SOFT_DOUBLE.match(f"<{fn}>") \
                and not fn.startswith("__"):
            calls.setdefault(fn, set()).add(m.group(1))
    return {k: sorted(v) for k, v in sorted(calls.items())}


# ----------------------------------------------------------------------------- closed loop on the host
def build_closed_loop(folder: Path, vmap, precision: str, map_precision: str | None = None, stride_s: int = 1,
                      stride_p: int = 1) -> Path:
    """The host simulator's driver and double plant around the firmware's controllers (codegen/mcu/c/
    closed_loop.c): ``exe in.bin out.bin``."""
    cc = os.environ.get("CC", "gcc")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    map_precision = map_precision or precision
    t = inverse_tables(vmap.vector, stride_s, stride_p)
    _write(folder / "map.c", map_c(t, map_precision, map_info(vmap, t, map_precision)))
    fw_flags = [*WARN, "-O2", *COMMON, *precision_flags(precision, map_precision), "-I", folder, "-I", GENERATED,
                "-I", C_DIR]
    objs = []
    for src in (GENERATED / "birthsim_gen.c", C_DIR / "birthsim_mcu_vmap.c", folder / "map.c"):
        obj = folder / f"fw_{src.stem}.o"
        _run([cc, *fw_flags, "-c", src, "-o", obj])
        objs.append(obj)
    fw = folder / "fw.o"
    _run([shutil.which("ld") or "ld", "-r", "-o", fw, *objs])
    names = _run(["nm", "-g", "--defined-only", fw]).stdout.split()[2::3]
    (folder / "fw.syms").write_text("".join(f"{s} fw_{s}\n" for s in names))
    _run(["objcopy", f"--redefine-syms={folder / 'fw.syms'}", fw])
    host = [*WARN, "-O2", "-I", GENERATED, "-I", C_DIR, f"-DFW_REAL={'float' if precision == 'f32' else 'double'}"]
    rename = [f"-Dbirthsim_{c}=bsm_fw_{c}" for c in ("backstepping", "impedance", "backstepping_full")]
    sim_o = folder / "sim.o"
    _run([cc, *host, *rename, "-c", GENERATED / "birthsim_sim.c", "-o", sim_o])
    exe = folder / "closed_loop"
    _run([cc, *host, C_DIR / "closed_loop.c", sim_o, *(GENERATED / f for f in ("birthsim_gen.c", "birthsim_vmap.c",
                                                                                "birthsim_sense.c")),
          fw, "-o", exe, "-lm"])
    return exe


# ----------------------------------------------------------------------------- the tick
TICK_CALL_KINDS = ("tick", "command", "fault")


@dataclasses.dataclass
class TickRecording:
    """The calls of a host loop into the C tick: ``calls`` (n, 3 + TICK_IN_N + TICK_CMD_N: kind, t, fault
    kind, tick_in, tick_cmd), the configuration vectors, and the host's ``tick_out`` after each call."""
    calls: np.ndarray
    loop_cfg: np.ndarray
    sense: np.ndarray
    p: np.ndarray
    expected: np.ndarray
    controller: str


def tick_data_c(rec: TickRecording, precision: str = "f64") -> tuple[str, str]:
    """The header and the C source of a tick recording: the calls and the settings in doubles (the tick's
    interface is double), the parameters in ``precision`` (casadi_real: they go to the generated
    functions as they are, birthsim_tick_cfg's p)."""
    if precision not in ("f64", "f32"):
        raise ValueError(f"tick precision {precision!r} must be 'f64' or 'f32'")
    lit = lambda x, prec="f64": _lit(x, prec) if np.isfinite(x) else (  # noqa: E731
        "(0.0 / 0.0)" if np.isnan(x) else ("HUGE_VAL" if x > 0 else "-HUGE_VAL"))
    n_in, n_cmd = L.TICK_IN.size, L.TICK_CMD.size
    h = "\n".join(["/* Tick replay layout (birthsim_codegen.mcu.tick_data_c). Do not edit. */",
                   "#ifndef BIRTHSIM_MCU_TICK_DATA_H", "#define BIRTHSIM_MCU_TICK_DATA_H",
                   "#include \"birthsim_gen.h\"",
                   *(f"#define TICK_CALL_{k.upper()} {i}" for i, k in enumerate(TICK_CALL_KINDS)),
                   "#define TICK_CALL_KIND 0", "#define TICK_CALL_T 1", "#define TICK_CALL_FAULT 2",
                   "#define TICK_CALL_IN 3", f"#define TICK_CALL_CMD {3 + n_in}",
                   f"#define TICK_CALL_N {3 + n_in + n_cmd}",
                   "extern const int tick_n;", "extern const double tick_cfg[], tick_sense[];",
                   "extern const casadi_real tick_p[];",
                   "extern const double tick_calls[][TICK_CALL_N];", "extern const char birthsim_mcu_map_info[];",
                   "#endif", ""])
    arr = lambda name, a, typ="double", prec="f64": (  # noqa: E731
        f"const {typ} {name}[] = {{" + ", ".join(lit(v, prec) for v in a) + "};")
    rows = ",\n".join("  {" + ", ".join(lit(v) for v in row) + "}" for row in rec.calls)
    c = "\n".join([f"/* {rec.calls.shape[0]} recorded calls of the host loop into the tick "
                   "(birthsim.mcu.record_tick). Do not edit. */", "#include <math.h>",
                   "#include \"birthsim_mcu_tick_data.h\"", f"const int tick_n = {rec.calls.shape[0]};",
                   arr("tick_cfg", rec.loop_cfg), arr("tick_sense", rec.sense),
                   arr("tick_p", rec.p, "casadi_real", precision),
                   f"const double tick_calls[][TICK_CALL_N] = {{\n{rows}\n}};", ""])
    return h, c


# The tick's hand-written C (birthsim_tick.c, birthsim_sense.c) and the replay harness keep their own
# numbers in double in a float32 build: only casadi_real is float there (the generated functions and what
# goes into them), not its literals (-fsingle-precision-constant would turn 1e-300 into 0 and round the
# recorded inputs) nor the C library (the float32 header would round the times and the covariances).
TICK_HANDWRITTEN = ("birthsim_tick.c", "birthsim_sense.c", "tick_replay.c", "tick_data.c")
TICK_FLOAT32_HANDWRITTEN = ["-Dcasadi_real=float", "-DBIRTHSIM_MCU_FLOAT32=1"]


def build_tick(variant: Variant, rec: TickRecording, vmap, folder: Path | None = None) -> Firmware:
    """The control tick (generated/birthsim_tick.c, birthsim_sense.c) with the tick replay for ``variant``:
    in float32 the generated functions, the compiled-in map and the parameters are float
    (:data:`FLOAT32`), the tick's own bookkeeping double (:data:`TICK_HANDWRITTEN`)."""
    cc = need(CROSS_CC)
    prec = variant.precision
    folder = Path(folder or OUT / f"{variant.name}-tick")
    t = inverse_tables(vmap.vector)
    _write(folder / "map.c", map_c(t, prec, map_info(vmap, t, prec)))
    h, c = tick_data_c(rec, prec)
    _write(folder / "birthsim_mcu_tick_data.h", h)
    _write(folder / "tick_data.c", c)
    base = [*WARN, *COMMON, *CROSS, *variant.cpu, variant.opt, "-I", folder, "-I", GENERATED, "-I", C_DIR]
    hand = TICK_FLOAT32_HANDWRITTEN if prec == "f32" else FLOAT64
    map_flag = f"-DBIRTHSIM_MCU_MAP_FLOAT={int(prec == 'f32')}"
    srcs = [GENERATED / "birthsim_gen.c", GENERATED / "birthsim_tick.c", GENERATED / "birthsim_sense.c",
            C_DIR / "birthsim_mcu_vmap.c", C_DIR / "startup.c", C_DIR / "tick_replay.c", folder / "map.c",
            folder / "tick_data.c"]
    objs = []
    for src in srcs:
        obj = folder / (src.stem + ".o")
        flags = [*hand, map_flag] if src.name in TICK_HANDWRITTEN else precision_flags(prec)
        _run([cc, *base, *flags, "-c", src, "-o", obj], cwd=folder)
        objs.append(obj)
    elf = folder / "fw.elf"
    _run([cc, *CROSS, *variant.cpu, "-T", C_DIR / "mcu.ld", *objs, "-o", elf, *LINK,
          f"-Wl,-Map={folder / 'fw.map'}"], cwd=folder)
    return inspect(variant, elf, folder)


def run_qemu_tick(fw: Firmware, timeout: float = 600.0) -> dict:
    """Run a tick firmware on its QEMU board: tick_out per call (n, TICK_OUT_N), return codes, state size,
    stack, status."""
    cmd = qemu_command(fw)
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout)
    rows, rcs, clock = [], [], None
    res = {"returncode": p.returncode, "state": None, "stack": None, "end": None, "insn_per_call": None}
    for line in (p.stdout + p.stderr).splitlines():
        f = line.split()
        if f and f[0] == "T":
            rcs.append(int(f[2]))
            rows.append(np.array([int(x, 16) for x in f[3:]], dtype="<u8").view(np.float64))
        elif f and f[0] == "STATE":
            res["state"] = int(f[1])
        elif f and f[0] == "STACK":
            res["stack"] = int(f[1]), int(f[2])
        elif f and f[0] == "END":
            res["end"] = int(f[1])
        elif f and f[0] == "CLOCK":
            clock = f
    res["outputs"] = np.array(rows).reshape(-1, L.TICK_OUT.size)
    res["returns"] = np.array(rcs)
    if clock:
        _clock(clock, res, len(rows))
    res["tail"] = (p.stdout + p.stderr)[-500:]
    return res
