"""``python -m birthsim.bench`` (``make bench``): simulator speed, four ways, in one run.

One scenario (the 60 s disturbance run of section 7.2), one controller (backstepping by
default), one machine, one process; every ratio is taken between numbers of this run.

1. generated: ``sim.simulate`` with ``birthsim.load()`` (the compiled library; one C call
   per chunk of ``sim.CHUNK_PLANT_STEPS`` plant steps); 1'. the same with ``[sim] integrator = "imex"`` (one
   linearly implicit plant step per 1 ms control period instead of ten RK4 steps,
   docs/integrators.md), timed in the same rounds, back to back with 1;
2. CasADi: the same symbolic functions evaluated through CasADi
   (``birthsim.load(generated=False)``), one call per control period;
3. NumPy/SciPy: ``benchmarks/numpy_reference.py``, the plant and the controller written by
   hand, ``solve_ivp`` RK45 (rtol 1e-6) restarted at every 1 ms control instant.  Too slow
   to run whole every time, it is timed on segments spread over the 60 s run (each started
   from the generated run's state and integrators at that instant) and scaled; the JSON and
   the table say so (``--numpy-full`` also times the whole run once).  Its fixed-step RK4
   variant (what ``plant_step`` does, in NumPy) is timed on the first second and scaled;
4. C: ``benchmarks/c_driver.c`` built against the generated C with the library's compiler
   flags into ``build/bench/``, calling ``birthsim_simulate`` for the whole run, timed in C
   (``clock_gettime``): the generated path without Python;
5. the floor: the run's controller calls, then its plant steps, replayed alone in C on the
   logged inputs (the arithmetic of the run, without the driver's loop, log and checks), with
   the isolated costs of one plant step, one controller call and one imex step beside it;
6. lanes: 8 runs of the benchmark's run in one lane call (``birthsim.batch.lanes``, fast and
   exact), per run, against the same 8 runs one by one.

The paths run in rounds (1 and 4 in every round, 2 and 3 in the first rounds), back to back,
so that the two sides of each ratio see the same machine load; a ratio is the median over
rounds of its within-round value, a time the median over rounds.  Wall time is the measure
(and the targets' measure); process CPU time is reported beside it because a shared machine
inflates it less.

Also: the controller's per-call cost (through the loader, bare ctypes, CasADi, inside C), one plant
step in C, the split of the C loop between controller and plant, the Python overhead per
chunk, ``make codegen`` split into emission and compile, the generated C size, and peak
memory of this process (ru_maxrss), of a Python process doing one generated run and of the
C driver (VmHWM), and the Monte Carlo lines: the whole ``make sweep`` (300 runs) and its
two-controller form (backstepping and impedance, 200 runs), each timed in a child process
against the 15 s target, wall and CPU time (``--no-sweep`` skips them).

Writes ``bench/results.json`` and ``bench/results.txt`` (the printed table).
"""
from __future__ import annotations

import argparse
import filecmp
import importlib.util
import json
import math
import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from birthsim_codegen import provenance
from birthsim_codegen.provenance import REPO
from birthsim_models import layout as lay

from . import scenario, sim, valve_maps
from .loader import load

BENCH_SRC = REPO / "benchmarks"
BENCH_BUILD = REPO / "build" / "bench"
DRIVER_MAGIC = 0x314E454248534242          # "BBSHBEN1": header word 0 of the C driver's input file

TARGETS = {   # the speed targets of the toolchain; ratios as measured in this run
    "generated_real_time_factor": (">=", 200.0, "generated path (RK4, 0.1 ms), x real time"),
    "casadi_over_generated": (">=", 40.0, "CasADi path time / generated path time"),
    "numpy_over_generated": (">=", 100.0, "NumPy/SciPy (RK45) time / generated path time"),
    "generated_over_c": ("<=", 2.0, "generated path time / pure C time"),
    "imex_real_time_factor": (">=", 1000.0, "generated path, integrator imex (1 ms), x real time"),
}


# ----------------------------------------------------------------------------- helpers

def _median(xs):
    return float(statistics.median(xs))


def _rss_mb() -> float:
    """Peak resident set size of this process so far (MB; ru_maxrss is in kB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _cpu_timed(fn):
    """(wall s, process CPU s, result) of fn(); CPU time is what a busy machine inflates least."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def _per_call(fn, n: int, blocks: int) -> float:
    """Median over blocks of the mean time (s) of n calls of fn()."""
    out = []
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        out.append((time.perf_counter() - t0) / n)
    return _median(out)


def _numpy_reference():
    """benchmarks/numpy_reference.py (a folder outside the package), imported by path."""
    spec = importlib.util.spec_from_file_location("birthsim_bench_numpy_reference", BENCH_SRC / "numpy_reference.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _machine() -> dict:
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cc = os.environ.get("CC", "gcc")
    try:
        cc_version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    except (OSError, IndexError):
        cc_version = "?"
    import casadi
    import scipy
    return {"cpu": cpu, "cpus": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "casadi": casadi.__version__, "cc": cc_version, "load_avg_start": list(os.getloadavg())}


# ----------------------------------------------------------------------------- path 4: the C driver

def build_c_driver(manifest: dict) -> tuple[Path, float]:
    """Compile benchmarks/c_driver.c with generated/*.c and the library's flags; (exe, seconds).

    The sources a loop links (``loop_sources``: all but the sweeps' lane driver, which the driver
    does not call and which is most of the compile time)."""
    from birthsim_codegen import build
    BENCH_BUILD.mkdir(parents=True, exist_ok=True)
    exe = BENCH_BUILD / "c_driver"
    sources = [str(provenance.GENERATED / s) for s in manifest["loop_sources"]]
    cmd = [os.environ.get("CC", "gcc"), *build.CFLAGS, "-I", str(provenance.GENERATED), "-o", str(exe),
           str(BENCH_SRC / "c_driver.c"), *sources, *build.LIBS]
    t, _ = _timed(lambda: subprocess.run(cmd, check=True))
    return exe, t


def write_driver_input(path: Path, *, n_sub, h, ctl_id, p_plant, p_ctl, x0, inp, repeats, n_calls, call_repeats):
    n = inp.ref.shape[0]
    hdr = np.array([DRIVER_MAGIC, n, n_sub, p_plant.size, ctl_id, repeats, n_calls, call_repeats], dtype=np.int64)
    with open(path, "wb") as f:
        f.write(hdr.tobytes())
        vmap = valve_maps.default().vector                     # the plant's and the controller's map
        for a in (np.array([h]), p_plant, p_ctl, x0, inp.ref, inp.sched, inp.fext, vmap, vmap):
            f.write(np.ascontiguousarray(a, dtype=np.float64).tobytes())


def run_driver(exe: Path, inp_file: Path) -> dict:
    out = subprocess.run([str(exe), str(inp_file)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


# ----------------------------------------------------------------------------- codegen

def time_codegen(manifest: dict, repeats: int) -> dict:
    """`make codegen` in two parts: emission (`python -m birthsim_codegen --out TMP --no-build`,
    a fresh interpreter as make runs it) and the compile (``birthsim_codegen.build.compile_library``
    on the emitted folder, its output redirected to build/bench/ so that build/lib/ is untouched)."""
    from birthsim_codegen import build
    BENCH_BUILD.mkdir(parents=True, exist_ok=True)
    emit_wall, emit_inner, compile_s, identical = [], [], [], True
    lib_bytes = 0
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, "-m", "birthsim_codegen", "--out", tmp, "--no-build"]
            t, out = _timed(lambda cmd=cmd: subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=REPO))
            emit_wall.append(t)
            m = re.search(r"in ([0-9.]+) s", out.stdout)
            if m:
                emit_inner.append(float(m.group(1)))
            names = sorted(p.name for p in Path(tmp).iterdir())
            _, mismatch, errors = filecmp.cmpfiles(tmp, provenance.GENERATED, names, shallow=False)
            identical &= not (mismatch or errors)
            em = json.loads((Path(tmp) / "manifest.json").read_text())
            target = BENCH_BUILD / f"libbirthsim_codegen_timing_{em['content_hash'][:16]}.so"
            t, so = _timed(lambda em=em, target=target: build.compile_library(Path(tmp), em, out=target))
            compile_s.append(t)
            lib_bytes = so.stat().st_size
            so.unlink()
    return {"emit_wall_s": _median(emit_wall), "emit_wall_runs_s": emit_wall,
            "emit_reported_s": _median(emit_inner) if emit_inner else None,
            "compile_s": _median(compile_s), "compile_runs_s": compile_s,
            "total_s": _median(emit_wall) + _median(compile_s),
            "byte_identical_to_generated": identical, "library_bytes": lib_bytes,
            "note": "emit_wall_s includes interpreter start and imports (what make codegen pays); "
                    "emit_reported_s is the generator's own figure (graph building + C emission)"}


# ----------------------------------------------------------------------------- path 3 helpers

def _segments(duration, dt_control, n_seg, seg_len):
    """Start periods of n_seg segments of seg_len s spread over the run (stride duration / n_seg,
    not a divisor of the 10 s force cycle, so the segments fall at different phases of it)."""
    n_total = int(round(duration / dt_control))
    m = int(round(seg_len / dt_control))
    starts = [min(int(round(j * duration / n_seg / dt_control)), n_total - m) for j in range(n_seg)]
    return starts, m


def _agreement(x_ref, x_gen) -> dict:
    """Largest differences of two plant-state trajectories (layout state): positions, pressures, temperatures."""
    d = lambda g: lay.STATE.take(x_ref, g) - lay.STATE.take(x_gen, g)      # noqa: E731
    return {"max_abs_dy_m": float(np.max(np.abs(d("q")))),
            "max_rel_dP": float(np.max(np.abs(d("P")) / lay.STATE.take(x_gen, "P"))),
            "max_abs_dT_K": float(np.max(np.abs(d("T"))))}


# ----------------------------------------------------------------------------- memory

def _vm_hwm_mb() -> float:
    """This process's own peak resident set (VmHWM of /proc/self/status), MB; ru_maxrss if unavailable."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return _rss_mb()


_USER_PROCESS = """
import resource, sys
import birthsim
from birthsim import scenario, sim
lib = birthsim.load()
sim.simulate(lib, scenario.load("disturbance"), sys.argv[1], progress=False)
hwm = [l for l in open("/proc/self/status") if l.startswith("VmHWM:")][0].split()[1]
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, hwm)
"""


# ----------------------------------------------------------------------------- set-up (untimed)

@dataclass
class _Context:
    """What every measurement shares, set up once and untimed.

    The arguments, the library, the scenario and its inputs, the warm-up run of path 1 (its
    log seeds path 3) and the set-up of paths 2 to 4.
    """

    args: argparse.Namespace
    rss: dict                     # MB, peak resident set size at named checkpoints
    lib: object
    sc: object
    p_plant: np.ndarray
    p_ctl: np.ndarray
    inp: object                   # sim.prepare(...): ref, sched, fext per control period
    x0: np.ndarray
    ctl_id: int
    gen: object = None            # the warm-up generated run (sim.Result)
    exe: Path | None = None       # path 4: the C driver and its input file
    drv_in: Path | None = None
    drv_kw: dict | None = None
    t_driver_cc: float = math.nan
    sym: object = None            # path 2: the library evaluated through CasADi
    t_load_sym: float = math.nan
    numpy: "_NumpySetup | None" = None
    sc_imex: object = None        # path 1 with [sim] integrator = "imex" (docs/integrators.md)
    one_call: object = None       # the library's birthsim_simulate for the whole run, from Python
    chunk_call: object = None     # ... for a zero-period chunk (the per-chunk overhead)

    @property
    def with_numpy(self) -> bool:
        """Path 3 implements the backstepping controller only."""
        return self.args.controller == "backstepping"

    @property
    def n(self) -> int:
        """Control periods of the run."""
        return self.sc.n_periods

    @property
    def dur(self) -> float:
        """Simulated duration of the run, s."""
        return float(self.sc.duration)

    def simulate(self, L, sc=None):
        """Path 1 or 2: ``sim.simulate`` of the scenario (or ``sc``) with library ``L`` on the prepared inputs."""
        return sim.simulate(L, self.sc if sc is None else sc, self.args.controller, progress=False, inputs=self.inp)


@dataclass
class _NumpySetup:
    """Path 3: the NumPy/SciPy reference, its valve map, the segments timed and what round 0 records."""

    nr: object                    # the benchmarks/numpy_reference.py module
    valves: object
    starts: list                  # first control period of each segment
    m: int                        # control periods per segment
    simulated: float              # s of simulated time in all the segments
    scale: float                  # whole run / simulated
    segment: object               # k0 -> the reference's result on segment k0
    seg_costs: list = field(default_factory=list)
    agree: list = field(default_factory=list)
    nfev: int = 0


def _parse_args(argv):
    """The command line, with the round counts made consistent (path 2 and 3 rounds within the rounds)."""
    ap = argparse.ArgumentParser(prog="python -m birthsim.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default="backstepping", choices=sim.CONTROLLERS)
    ap.add_argument("--repeats", type=int, default=7, help="rounds; each times paths 1 and 4 (median)")
    ap.add_argument("--casadi-repeats", type=int, default=3, help="rounds that also time path 2")
    ap.add_argument("--numpy-repeats", type=int, default=3, help="rounds that also time path 3")
    ap.add_argument("--numpy-segments", type=int, default=13, help="path 3: number of segments timed")
    ap.add_argument("--numpy-segment-s", type=float, default=0.5, help="path 3: length of each segment (s)")
    ap.add_argument("--numpy-full", action="store_true", help="path 3: also time the whole run once (minutes)")
    ap.add_argument("--rk4-seconds", type=float, default=1.0, help="RK4 variant of path 3: seconds timed")
    ap.add_argument("--codegen-repeats", type=int, default=3)
    ap.add_argument("--no-sweep", dest="sweep", action="store_false",
                    help="skip the Monte Carlo line (the whole make sweep, about a minute)")
    ap.add_argument("--out", type=Path, default=REPO / "bench")
    args = ap.parse_args(argv)
    args.repeats = max(1, args.repeats)
    args.casadi_repeats = max(1, min(args.casadi_repeats, args.repeats))
    args.numpy_repeats = max(1, min(args.numpy_repeats, args.repeats))
    return args


def _setup(args) -> _Context:
    """Load the library and the scenario, run path 1 once (warm-up), set up paths 4, 2 and 3."""
    rss = {"start": _rss_mb()}
    lib = load()
    sc = scenario.load("disturbance")
    p_plant, p_ctl = sc.p_plant(), sc.p_ctl()
    ctx = _Context(args, rss, lib, sc, p_plant, p_ctl, sim.prepare(lib, sc, p_ctl),
                   sim.initial_state(lib, sc, p_plant), lib.driver.controller_id(args.controller))
    ctx.gen = ctx.simulate(lib)                             # warm-up (page-in, bindings); its log seeds path 3
    ctx.sc_imex = scenario.validate(sc.tables, sc.source, ['sim.integrator="imex"'])
    ctx.simulate(lib, ctx.sc_imex)                          # warm-up of the imex path
    rss["after_generated_run"] = _rss_mb()
    _setup_c_driver(ctx)
    ctx.t_load_sym, ctx.sym = _timed(lambda: load(generated=False))
    rss["after_casadi_load"] = _rss_mb()
    if ctx.with_numpy:
        ctx.numpy = _setup_numpy(ctx)
    ctx.one_call, ctx.chunk_call = _c_entry_calls(ctx)
    return ctx


def _setup_c_driver(ctx: _Context) -> None:
    """Path 4: build the C driver and write its input file for the timed runs (one run, no call loops)."""
    ctx.exe, ctx.t_driver_cc = build_c_driver(ctx.lib.manifest)
    ctx.drv_in = BENCH_BUILD / "disturbance_input.bin"
    sc = ctx.sc
    ctx.drv_kw = dict(n_sub=sc.n_sub, h=float(sc.dt_plant), ctl_id=ctx.ctl_id, p_plant=ctx.p_plant, p_ctl=ctx.p_ctl,
                      x0=ctx.x0, inp=ctx.inp)
    write_driver_input(ctx.drv_in, repeats=1, n_calls=1, call_repeats=1, **ctx.drv_kw)


def _setup_numpy(ctx: _Context) -> _NumpySetup:
    """Path 3: import the reference, read the valve map, choose the segments timed."""
    args, sc, inp, gen = ctx.args, ctx.sc, ctx.inp, ctx.gen
    nr = _numpy_reference()
    valves = nr.ValveMap(valve_maps.default().path)
    ix = gen.columns.index("xi1")
    starts, m = _segments(ctx.dur, sc.dt_control, args.numpy_segments, args.numpy_segment_s)
    simulated = len(starts) * m * sc.dt_control
    p_plant, p_ctl = ctx.p_plant, ctx.p_ctl
    seg = lambda k0: nr.simulate(gen.log[k0, :12], inp.ref[k0:k0 + m], inp.sched[k0:k0 + m],
                                 inp.fext[k0:k0 + m], p_plant, p_ctl, sc.dt_control, sc.dt_plant, "RK45",
                                 valves=valves, xi0=gen.log[k0, ix:ix + 2])
    return _NumpySetup(nr, valves, starts, m, simulated, ctx.dur / simulated, seg)


def _c_entry_calls(ctx: _Context):
    """The library's ``birthsim_simulate`` called from Python without ``sim.simulate``'s chunks and set-up.

    Returns
    -------
    one_call : callable
        The whole run in one ctypes call; returns the final state.
    chunk_call : callable
        One call for a zero-period chunk: the fixed cost ``sim.simulate`` pays per chunk.
    """
    drv, inp, gen, name = ctx.lib.driver, ctx.inp, ctx.gen, ctx.args.controller
    n, n_sub, h = ctx.n, ctx.sc.n_sub, float(ctx.sc.dt_plant)
    p_plant, p_ctl, x0 = ctx.p_plant, ctx.p_ctl, ctx.x0
    ref_c, sched_c, fext_c = (np.ascontiguousarray(a) for a in (inp.ref, inp.sched, inp.fext))

    def one_call():
        x, xi, log = x0.copy(), np.zeros(lay.XI.size), np.zeros((n, len(gen.columns)))
        drv.simulate(name, n_sub, h, p_plant, p_ctl, x, xi, ref_c, sched_c, fext_c, log)
        return x

    xb, xib, logbuf = x0.copy(), np.zeros(lay.XI.size), np.zeros((2, len(gen.columns)))
    chunk_call = lambda: drv.simulate(name, n_sub, h, p_plant, p_ctl, xb, xib, ref_c[1000:1000],  # noqa: E731
                                      sched_c[1000:1000], fext_c[1000:1000], logbuf[1:])
    return one_call, chunk_call


# ----------------------------------------------------------------------------- the rounds

def _measure_generated(ctx: _Context, i: int) -> dict:
    """Path 1: one ``sim.simulate`` with the compiled library (and the time of its chunked C loop)."""
    t, c, g = _cpu_timed(lambda: ctx.simulate(ctx.lib))
    return {"wall": t, "cpu": c, "c_loop": g.wall_time_s}


def _measure_generated_imex(ctx: _Context, i: int) -> dict:
    """Path 1 with the linearly implicit integrator, one plant step per 1 ms control period."""
    t, c, g = _cpu_timed(lambda: ctx.simulate(ctx.lib, ctx.sc_imex))
    return {"wall": t, "cpu": c, "c_loop": g.wall_time_s, "x_final": g.x_final}


def _measure_one_call(ctx: _Context, i: int) -> dict:
    """The library called once for the whole run through ctypes (no chunks, no set-up)."""
    t, c, _ = _cpu_timed(ctx.one_call)
    return {"wall": t, "cpu": c}


def _measure_c_driver(ctx: _Context, i: int) -> dict:
    """Path 4: one run of the C driver, timed in C."""
    d = run_driver(ctx.exe, ctx.drv_in)
    return {"wall": d["runs_s"][0], "cpu": d["cpu_s"][0]}


def _measure_casadi(ctx: _Context, i: int) -> dict:
    """Path 2: one ``sim.simulate`` with the functions evaluated through CasADi."""
    t, c, cas = _cpu_timed(lambda: ctx.simulate(ctx.sym))
    ctx.rss.setdefault("after_first_casadi_run", _rss_mb())
    return {"wall": t, "cpu": c, "x_final": cas.x_final}


def _measure_numpy(ctx: _Context, i: int) -> dict:
    """Path 3: the segments, scaled to the whole run; round 0 also records cost, agreement, evaluations."""
    nps, sc = ctx.numpy, ctx.sc
    total = total_cpu = 0.0
    for k0 in nps.starts:
        t, c, r3 = _cpu_timed(lambda k0=k0: nps.segment(k0))
        total += t
        total_cpu += c
        if i == 0:
            nps.seg_costs.append(t / (nps.m * sc.dt_control))
            nps.agree.append(_agreement(r3.x, ctx.gen.log[k0:k0 + nps.m, :12]))
            nps.nfev += r3.n_rhs
    ctx.rss.setdefault("after_first_numpy_segments", _rss_mb())
    return {"wall": total * nps.scale, "cpu": total_cpu * nps.scale}


@dataclass(frozen=True)
class _Case:
    """A path timed in the rounds: its name, in how many of the first rounds, one measurement, its progress label."""

    name: str
    rounds: object                # ctx -> number of rounds (from the first) that time this case
    measure: object               # (ctx, round index) -> {"wall": s, "cpu": s, ...}
    label: str | None = None      # in the progress line (None: not shown)
    fmt: str = ".3f"


# the rounds, in the order each round times them (paths timed back to back see the same machine load)
CASES = (
    _Case("generated", lambda ctx: ctx.args.repeats, _measure_generated, "generated"),
    _Case("generated_imex", lambda ctx: ctx.args.repeats, _measure_generated_imex, "imex"),
    _Case("one_call", lambda ctx: ctx.args.repeats, _measure_one_call),
    _Case("c_driver", lambda ctx: ctx.args.repeats, _measure_c_driver, "C"),
    _Case("casadi", lambda ctx: ctx.args.casadi_repeats, _measure_casadi, "CasADi", ".1f"),
    _Case("numpy_rk45", lambda ctx: ctx.args.numpy_repeats if ctx.with_numpy else 0, _measure_numpy,
          "NumPy (scaled)", ".1f"),
)


def time_rounds(ctx: _Context) -> dict:
    """Every case of :data:`CASES` in its rounds; a progress line per round on stderr.

    Returns
    -------
    dict
        Case name -> measured quantity -> list over the rounds that timed it.
    """
    samples = {case.name: {} for case in CASES}
    for i in range(ctx.args.repeats):
        shown = []
        for case in CASES:
            if i < case.rounds(ctx):
                for key, v in case.measure(ctx, i).items():
                    samples[case.name].setdefault(key, []).append(v)
                if case.label:
                    shown.append(f"{case.label} {samples[case.name]['wall'][-1]:{case.fmt}} s")
        print(f"round {i + 1}/{ctx.args.repeats}: " + ", ".join(shown), file=sys.stderr, flush=True)
    return samples


# ----------------------------------------------------------------------------- after the rounds

def _bench_controller_calls(ctx: _Context) -> dict:
    """The controller's cost per call (s): through the loader, bare ctypes, CasADi (in C: from the driver)."""
    meas = lay.MEAS.pack({**{n: 0.0 for n in lay.MEAS.names}, "y1": -0.016, "y2": 0.1,
                        **{n: 3e5 for n in lay.MEAS.group_names("P")}})
    ref = lay.REF.pack({**{n: 0.0 for n in lay.REF.names}, "y_d1": -0.016, "y_d2": 0.1, "K_pneud1": 6000.0,
                      "K_pneud2": 3000.0})
    ckw = dict(meas=meas, ref=ref, sched=lay.SCHED.pack({"K_clx": 1500.0, "K_cly": 1500.0, "B_cl1": 250.0,
                                                       "B_cl2": 500.0, "K_clxy": 0.0}), xi=np.zeros(lay.XI.size))
    fc = getattr(ctx.lib, ctx.args.controller)
    bare = fc.bare(**ckw)                                       # one ctypes call, no argument handling
    sym, name = ctx.sym, ctx.args.controller
    return {"loader_wrapper": _per_call(lambda: fc(**ckw), 20000, 5), "bare_ctypes": _per_call(bare, 50000, 5),
            "casadi": _per_call(lambda: getattr(sym, name)(**ckw), 2000, 3)}


CONTROLLER_RUNS = 3      # timed runs per controller of the table (median), after one warm-up
RIG_SENSING_REAL_TIME = 50.0   # x real time with the rig's sensors and estimator (the sensing target)


def _controller_speeds(ctx: _Context) -> dict:
    """Every controller of the table on the same run: the generated path's wall and CPU time (median),
    with exact sensing and (``rig_sensing``) with the rig's sensors and estimator (scenario [sensors])."""
    out = {}
    sc_rig = scenario.load("disturbance", ['sensors.mode="rig"'])
    for name in sim.CONTROLLERS:
        entry = None
        for sc in (ctx.sc, sc_rig):
            run = lambda name=name, sc=sc: sim.simulate(ctx.lib, sc, name, progress=False,  # noqa: E731
                                                        inputs=ctx.inp)
            run()
            walls, cpus = [], []
            for _ in range(CONTROLLER_RUNS):
                t, c, _ = _cpu_timed(run)
                walls.append(t)
                cpus.append(c)
            r = {"wall_s": _median(walls), "runs_s": walls, "cpu_s": _median(cpus),
                 "real_time_factor": ctx.dur / _median(walls), "real_time_factor_cpu": ctx.dur / _median(cpus)}
            if entry is None:
                entry = r
            else:
                entry["rig_sensing"] = r
        out[name] = entry
    return out


BATCH_RUNS = 8           # runs of the batch line: one lane call
BATCH_ROUNDS = 2         # back-to-back rounds (scalar, lanes fast, lanes exact), median


def _batch_speeds(ctx: _Context) -> dict:
    """The batch line: BATCH_RUNS runs of the benchmark's run one by one (``sim.simulate``) and in lanes
    (``birthsim.batch.lanes``, fast and exact), back to back in each round; wall per run and ratios."""
    from .batch import lanes
    if not lanes.available(ctx.lib):
        return {}
    name = ctx.args.controller
    p_plant, p_ctl = ctx.sc.p_plant(), ctx.sc.p_ctl()
    plants = [p_plant] * BATCH_RUNS

    def scalar():
        for p in plants:
            sim.simulate(ctx.lib, ctx.sc, name, progress=False, inputs=ctx.inp, p_plant=p, p_ctl=p_ctl)

    runs = {"scalar": scalar,
            **{m: (lambda m=m: lanes.simulate(ctx.lib, ctx.sc, name, ctx.inp, plants, p_ctl, mode=m))
               for m in lanes.MODES}}
    t = {k: [] for k in runs}
    c = {k: [] for k in runs}
    ratio = {m: [] for m in lanes.MODES}
    for _ in range(BATCH_ROUNDS):
        for k, fn in runs.items():
            w, cpu, _ = _cpu_timed(fn)
            t[k].append(w / BATCH_RUNS)
            c[k].append(cpu / BATCH_RUNS)
        for m in lanes.MODES:
            ratio[m].append(t["scalar"][-1] / t[m][-1])
    return {"runs": BATCH_RUNS, "lanes": lanes.n_lanes(ctx.lib), "isa": lanes.best_isa(ctx.lib),
            "per_run_wall_s": {k: _median(v) for k, v in t.items()},
            "per_run_cpu_s": {k: _median(v) for k, v in c.items()},
            "scalar_over_lanes": {m: _median(v) for m, v in ratio.items()}}


MONTE_CARLO_SWEEP = REPO / "sweeps" / "monte_carlo.toml"    # the Monte Carlo line's sweep (make sweep)
MONTE_CARLO_TARGET_S = 15.0     # s wall for a whole Monte Carlo sweep (2 cores, start-up and figures included)
# The second Monte Carlo line: the same sweep with these controllers only (100 plants x 2 = 200 runs), the study
# as it was before the full-model controller joined the table; the same 15 s target.
MONTE_CARLO_TWO_CONTROLLERS = ("backstepping", "impedance")


def _two_controller_sweep(folder: Path) -> Path | None:
    """sweeps/monte_carlo.toml with ``controllers`` set to :data:`MONTE_CARLO_TWO_CONTROLLERS`, written into
    ``folder``; None if the file does not have the one ``controllers = [...]`` line this replaces."""
    import re
    import tomllib
    text, n = re.subn(r"(?m)^controllers\s*=.*$", "controllers = " + json.dumps(list(MONTE_CARLO_TWO_CONTROLLERS)),
                      MONTE_CARLO_SWEEP.read_text())
    if n != 1 or tomllib.loads(text)["sweep"].get("controllers") != list(MONTE_CARLO_TWO_CONTROLLERS):
        return None
    path = folder / "monte_carlo_two_controllers.toml"
    path.write_text(text)
    return path


def _monte_carlo() -> dict:
    """The Monte Carlo lines: ``make sweep``'s command (``python -m birthsim.sweep sweeps/monte_carlo.toml``,
    process engine, lanes, figures) into a fresh folder, in a child process, and the same for its
    two-controller form (:data:`MONTE_CARLO_TWO_CONTROLLERS`); per line the runs, the wall time (start-up
    included) and CPU time (the child and its workers), and the wall its CPU time would take on all
    of this machine's cores (what the wall would be on a machine left to it)."""
    import subprocess
    import tempfile
    if not MONTE_CARLO_SWEEP.exists():
        return {}
    from .batch import spec as spec_mod
    ru = lambda: resource.getrusage(resource.RUSAGE_CHILDREN)      # noqa: E731
    out = {}
    with tempfile.TemporaryDirectory(prefix="birthsim-bench-sweep-") as tmp:
        two = _two_controller_sweep(Path(tmp))
        for key, path in (("all", MONTE_CARLO_SWEEP), ("two_controllers", two)):
            if path is None:
                continue
            cmd = [sys.executable, "-m", "birthsim.sweep", str(path), "--out", str(Path(tmp) / key), "--quiet"]
            load0, r0, t0 = os.getloadavg()[0], ru(), time.perf_counter()
            subprocess.run(cmd, check=True, cwd=REPO, stdout=subprocess.DEVNULL)
            wall, r1 = time.perf_counter() - t0, ru()
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            cpus = _machine()["cpus"]
            shown = MONTE_CARLO_SWEEP.relative_to(REPO) if path == MONTE_CARLO_SWEEP else \
                f"{MONTE_CARLO_SWEEP.relative_to(REPO)} with controllers = {list(MONTE_CARLO_TWO_CONTROLLERS)}"
            sp = spec_mod.load(path)
            out[key] = {"command": f"python -m birthsim.sweep {shown} --out TMP --quiet", "runs": sp.n_runs,
                        "controllers": list(sp.controllers),
                        "wall_s": wall, "cpu_s": cpu, "cpus": cpus, "wall_at_full_cpus_s": cpu / cpus,
                        "load_avg_start": load0, "load_avg_end": os.getloadavg()[0]}
    return out


def _numpy_rk45_result(ctx: _Context, t_np: list) -> dict:
    """Path 3's entry of the results (segments timed in the rounds), optionally the whole run timed once."""
    args, sc, nps = ctx.args, ctx.sc, ctx.numpy
    T_np = _median(t_np)
    res = {
        "what": "benchmarks/numpy_reference.py: scipy.integrate.solve_ivp RK45, rtol 1e-6, atol 1e-6 x "
                "(0.1 m, 0.1 m, 1 m/s, 1 m/s, 1e5 Pa, 300 K), restarted at every control instant; "
                "valve flows from the map at every evaluation",
        "wall_s": T_np, "runs_s": t_np, "estimated": True, "real_time_factor": ctx.dur / T_np,
        "timed": {"how": f"{len(nps.starts)} segments of {args.numpy_segment_s:g} s spread over the run, each "
                         f"started from the generated run's state and integrators; wall time scaled by {nps.scale:.3f}",
                  "segment_start_s": [k * sc.dt_control for k in nps.starts], "simulated_s": nps.simulated,
                  "scale": nps.scale,
                  "cost_per_simulated_s": {"min": min(nps.seg_costs), "max": max(nps.seg_costs),
                                           "by_segment": nps.seg_costs}},
        "rhs_evaluations_per_period": nps.nfev / (len(nps.starts) * nps.m),
        "agreement_with_generated": {k: max(a[k] for a in nps.agree) for k in nps.agree[0]},
    }
    if args.numpy_full:
        inp = ctx.inp
        # the reference is eq. (9)'s plant: the state without the LuGre bristles (layout state's first 12)
        t, r3 = _timed(lambda: nps.nr.simulate(ctx.x0[:nps.nr.N_STATE], inp.ref, inp.sched, inp.fext, ctx.p_plant,
                                                ctx.p_ctl, sc.dt_control, sc.dt_plant, "RK45", valves=nps.valves))
        res["full_run"] = {"wall_s": t, "rhs_evaluations_per_period": r3.n_rhs / ctx.n,
                           "agreement_with_generated": _agreement(r3.x, ctx.gen.cols("x")),
                           "segment_estimate_error": T_np / t - 1}
    return res


def _numpy_rk4_result(ctx: _Context) -> dict:
    """Path 3's fixed-step RK4 variant: the first ``--rk4-seconds`` timed twice, scaled to the run."""
    args, sc, nps, inp = ctx.args, ctx.sc, ctx.numpy, ctx.inp
    m4 = int(round(args.rk4_seconds / sc.dt_control))
    t_rk4 = []
    for _ in range(2):
        t, r4 = _timed(lambda: nps.nr.simulate(ctx.x0[:nps.nr.N_STATE], inp.ref[:m4], inp.sched[:m4], inp.fext[:m4],
                                                ctx.p_plant, ctx.p_ctl, sc.dt_control, sc.dt_plant, "RK4",
                                                valves=nps.valves))
        t_rk4.append(t)
    T_rk4 = _median(t_rk4) * ctx.dur / (m4 * sc.dt_control)
    return {"what": f"benchmarks/numpy_reference.py: fixed-step classical RK4, h = {sc.dt_plant:g} s, "
                    "valve flows held over each step (as the generated plant_step)",
            "wall_s": T_rk4, "estimated": True, "real_time_factor": ctx.dur / T_rk4,
            "timed": {"how": f"the first {args.rk4_seconds:g} s (cost per period is constant), "
                             f"scaled by {ctx.dur / (m4 * sc.dt_control):.1f}", "runs_s": t_rk4},
            "ratio_to_generated_note": "against the median generated time of the rounds",
            "agreement_with_generated": _agreement(r4.x, ctx.gen.log[:m4, :12])}


def _user_process_memory(controller: str) -> tuple[int, int]:
    """(ru_maxrss kB, VmHWM kB) of a fresh Python process doing one generated run."""
    out = subprocess.run([sys.executable, "-c", _USER_PROCESS, controller], capture_output=True, text=True,
                         check=True, cwd=REPO).stdout.split()
    return int(out[-2]), int(out[-1])


# ----------------------------------------------------------------------------- the results

def _pairs(a, b):
    """Within-round ratios a[i] / b[i] (over the rounds both timed)."""
    # a has one entry per round that timed both paths (the first rounds), b one per round: pair the first ones
    return [x / y for x, y in zip(a, b, strict=False)]


def _paths(ctx: _Context, S: dict, drv: dict, numpy_res: dict) -> dict:
    """The ``paths`` entry: each path's times, real-time factors and agreement with the generated run."""
    dur, g, cas, c = ctx.dur, S["generated"], S["casadi"], S["c_driver"]
    T_gen, T_c = _median(g["wall"]), _median(c["wall"])
    paths = {
        "generated": {"what": "sim.simulate(birthsim.load(), ...): one birthsim_simulate call per chunk",
                      "wall_s": T_gen, "runs_s": g["wall"], "real_time_factor": dur / T_gen,
                      "cpu_s": _median(g["cpu"]), "cpu_runs_s": g["cpu"],
                      "real_time_factor_cpu": dur / _median(g["cpu"]),
                      "c_loop_s": _median(g["c_loop"]), "c_loop_runs_s": g["c_loop"]},
        "generated_imex": {"what": "sim.simulate(birthsim.load(), ...) with [sim] integrator = 'imex' (one "
                                   "plant_step_imex per 1 ms period)",
                           "wall_s": _median(S["generated_imex"]["wall"]), "runs_s": S["generated_imex"]["wall"],
                           "real_time_factor": dur / _median(S["generated_imex"]["wall"]),
                           "cpu_s": _median(S["generated_imex"]["cpu"]), "cpu_runs_s": S["generated_imex"]["cpu"],
                           "real_time_factor_cpu": dur / _median(S["generated_imex"]["cpu"]),
                           "c_loop_s": _median(S["generated_imex"]["c_loop"]),
                           "final_position_max_abs_diff_vs_rk4_m":
                               float(np.max(np.abs(S["generated_imex"]["x_final"][-1][:2] - ctx.gen.x_final[:2])))},
        "casadi": {"what": "sim.simulate(birthsim.load(generated=False), ...)", "wall_s": _median(cas["wall"]),
                   "runs_s": cas["wall"], "real_time_factor": dur / _median(cas["wall"]),
                   "cpu_s": _median(cas["cpu"]), "cpu_runs_s": cas["cpu"], "load_s": ctx.t_load_sym,
                   "final_state_max_abs_diff_vs_generated":
                       float(np.max(np.abs(cas["x_final"][-1] - ctx.gen.x_final)))},
        "c_driver": {"what": "benchmarks/c_driver.c: birthsim_simulate over the whole run, timed in C",
                     "wall_s": T_c, "runs_s": c["wall"], "real_time_factor": dur / T_c,
                     "cpu_s": _median(c["cpu"]), "cpu_runs_s": c["cpu"],
                     "real_time_factor_cpu": dur / _median(c["cpu"]),
                     "final_state_max_abs_diff_vs_generated":
                         float(np.max(np.abs(np.array(drv["x_final"]) - ctx.gen.x_final))),
                     "compile_s": ctx.t_driver_cc, "executable": str(ctx.exe.relative_to(REPO))},
    }
    floor = _median(drv["controller_replay_s"]) + _median(drv["plant_replay_s"])
    paths["c_floor"] = {"what": "the run's controller calls, then its plant steps, replayed alone in C on the "
                                "logged inputs (benchmarks/c_driver.c): the arithmetic of the run without the "
                                "driver's loop, log and checks",
                        "wall_s": floor, "real_time_factor": dur / floor}
    if ctx.with_numpy:
        paths["numpy_rk45"] = numpy_res["rk45"]
        paths["numpy_rk45"].update(cpu_s=_median(S["numpy_rk45"]["cpu"]), cpu_runs_s=S["numpy_rk45"]["cpu"])
        paths["numpy_rk4"] = numpy_res["rk4"]
    return paths


def _ratios(ctx: _Context, S: dict, paths: dict) -> dict:
    """The ``ratios`` entry: each a median over rounds of its within-round value, also in CPU time."""
    g, cas, c = S["generated"], S["casadi"], S["c_driver"]
    im = S["generated_imex"]
    ratios = {"generated_real_time_factor": ctx.dur / _median(g["wall"]),
              "imex_real_time_factor": ctx.dur / _median(im["wall"]),
              "rk4_over_imex": _median(_pairs(g["wall"], im["wall"])),
              "casadi_over_generated": _median(_pairs(cas["wall"], g["wall"])),
              "generated_over_c": _median(_pairs(g["wall"], c["wall"])),
              "per_round": {"casadi_over_generated": _pairs(cas["wall"], g["wall"]),
                            "generated_over_c": _pairs(g["wall"], c["wall"])},
              "cpu_time": {"generated_real_time_factor": ctx.dur / _median(g["cpu"]),
                           "imex_real_time_factor": ctx.dur / _median(im["cpu"]),
                           "rk4_over_imex": _median(_pairs(g["cpu"], im["cpu"])),
                           "casadi_over_generated": _median(_pairs(cas["cpu"], g["cpu"])),
                           "generated_over_c": _median(_pairs(g["cpu"], c["cpu"]))},
              "note": "each ratio is the median over rounds of the ratio within a round (paths timed back to back); "
                      "cpu_time: the same from process CPU time, which a busy machine inflates less than wall time"}
    if ctx.with_numpy:
        npy = S["numpy_rk45"]
        ratios["numpy_over_generated"] = _median(_pairs(npy["wall"], g["wall"]))
        ratios["per_round"]["numpy_over_generated"] = _pairs(npy["wall"], g["wall"])
        ratios["cpu_time"]["numpy_over_generated"] = _median(_pairs(npy["cpu"], g["cpu"]))
        ratios["numpy_rk4_over_generated"] = paths["numpy_rk4"]["wall_s"] / _median(g["wall"])
    return ratios


def _targets(ratios: dict, controllers: dict | None = None) -> dict:
    """The ``targets`` entry: each speed target of :data:`TARGETS` this run measured, met or not.

    With ``controllers`` (:func:`_controller_speeds`), also the real-time target for the
    slowest controller of the table.
    """
    targets = {}
    if controllers:
        slow = min(controllers, key=lambda c: controllers[c]["real_time_factor"])
        op, lim, _ = TARGETS["generated_real_time_factor"]
        v, vc = controllers[slow]["real_time_factor"], controllers[slow]["real_time_factor_cpu"]
        targets["slowest_controller_real_time_factor"] = {
            "what": f"slowest controller ({slow}), x real time", "target": f"{op} {lim:g}", "measured": v,
            "met": bool(v >= lim), "measured_cpu_time": vc, "met_cpu_time": bool(vc >= lim)}
        rig = {c: e["rig_sensing"] for c, e in controllers.items() if "rig_sensing" in e}
        if rig:
            slow = min(rig, key=lambda c: rig[c]["real_time_factor"])
            lim = RIG_SENSING_REAL_TIME
            v, vc = rig[slow]["real_time_factor"], rig[slow]["real_time_factor_cpu"]
            targets["slowest_controller_rig_sensing_real_time_factor"] = {
                "what": f"slowest controller ({slow}) with rig sensing, x real time", "target": f">= {lim:g}",
                "measured": v, "met": bool(v >= lim), "measured_cpu_time": vc, "met_cpu_time": bool(vc >= lim)}
    for k, (op, lim, doc) in TARGETS.items():
        if k in ratios:
            ok = lambda v, op=op, lim=lim: bool(v >= lim if op == ">=" else v <= lim)  # noqa: E731
            v, vc = ratios[k], ratios["cpu_time"][k]
            targets[k] = {"what": doc, "target": f"{op} {lim:g}", "measured": v, "met": ok(v),
                          "measured_cpu_time": vc, "met_cpu_time": ok(vc)}
    return targets


def _profile(ctx: _Context, S: dict, drv: dict, t_chunk: float, n_chunks: int) -> dict:
    """The ``profile`` entry: where the time goes, in C (controller vs plant) and in Python (chunks, set-up)."""
    ctl_ns, step_ns = _median(drv["controller_call_ns"]), _median(drv["plant_step_ns"])
    imex_ns = _median(drv["imex_step_ns"])
    ctl_rep, plant_rep = _median(drv["controller_replay_s"]), _median(drv["plant_replay_s"])
    T_gen, T_c = _median(S["generated"]["wall"]), _median(S["c_driver"]["wall"])
    T_loop = _median(S["generated"]["c_loop"])
    one = S["one_call"]
    return {
        "c": {"controller_call_ns": ctl_ns, "plant_step_ns": step_ns, "imex_step_ns": imex_ns,
              "per_period_from_isolated_calls_us": (ctl_ns + ctx.sc.n_sub * step_ns) / 1e3,
              "imex_floor_real_time_factor": ctx.sc.dt_control / (1e-9 * (ctl_ns + imex_ns)),
              "per_period_measured_us": 1e6 * T_c / ctx.n,
              "controller_replay_s": ctl_rep, "plant_replay_s": plant_rep,
              "controller_share": ctl_rep / (ctl_rep + plant_rep), "plant_share": plant_rep / (ctl_rep + plant_rep),
              "note": "replay: the run's controller calls alone, then its plant steps alone, on the logged inputs; "
                      "isolated calls: one fixed input repeated (everything in cache); imex floor: one controller "
                      "call and one imex step per control period at the isolated costs"},
        "python": {"per_chunk_call_us": 1e6 * t_chunk, "n_chunks": n_chunks,
                   "chunk_calls_total_ms": 1e3 * t_chunk * n_chunks,
                   "simulate_minus_c_loop_ms": 1e3 * (T_gen - T_loop),
                   "c_loop_minus_c_driver_ms": 1e3 * (T_loop - T_c),
                   "generated_minus_c_cpu_ms": 1e3 * (_median(S["generated"]["cpu"]) - _median(S["c_driver"]["cpu"])),
                   "one_call_whole_run_s": _median(one["wall"]), "one_call_whole_run_cpu_s": _median(one["cpu"]),
                   "one_call_whole_run_runs_s": one["wall"],
                   "note": "simulate() = set-up (initial state, log allocation) + the chunk loop + post-processing "
                           "(fkm over the log); the chunk loop = the C work + one ctypes call per chunk; "
                           "one_call_whole_run: birthsim_simulate of the library called once through ctypes for "
                           "the whole run (the library from Python without chunks or set-up)"},
    }


def _memory(rss: dict, drv: dict, user_maxrss_kb: int, user_hwm_kb: int) -> dict:
    """The ``memory_peak_mb`` entry: this process's checkpoints, the C driver, a plain user process."""
    return {
        "bench_process_ru_maxrss": rss, "bench_process_vm_hwm": _vm_hwm_mb(),
        "c_driver_vm_hwm": drv["vm_hwm_kb"] / 1024.0, "c_driver_ru_maxrss": drv["maxrss_kb"] / 1024.0,
        "user_process_generated_run_vm_hwm": user_hwm_kb / 1024.0,
        "user_process_generated_run_ru_maxrss": user_maxrss_kb / 1024.0,
        "note": "bench_process checkpoints are cumulative peaks; for a child process started from this one, "
                "Linux's ru_maxrss also counts the parent's peak before exec, so VmHWM (the child's own "
                "address space) is the figure to read"}


def _write_results(res: dict, out: Path) -> None:
    """Write ``results.json`` and ``results.txt`` (the table) into ``out``; print the table."""
    table = format_table(res)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(res, indent=1) + "\n")
    (out / "results.txt").write_text(table + "\n")
    print(table)
    print(f"wrote {out / 'results.json'} and {out / 'results.txt'}")


# ----------------------------------------------------------------------------- main

def main(argv=None) -> int:
    """Run the benchmarks (see the module docstring); write and print the results.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``); ``--help`` lists them.

    Returns
    -------
    int
        0.
    """
    args = _parse_args(argv)
    if args.controller != "backstepping":
        print("note: path 3 (NumPy reference) implements the backstepping controller only; it is skipped",
              file=sys.stderr)
    t_bench0 = time.perf_counter()
    res: dict = {"machine": _machine()}
    ctx = _setup(args)
    sc = ctx.sc
    res["scenario"] = {"name": sc.name, "controller": args.controller, "duration_s": ctx.dur,
                       "dt_control_s": sc.dt_control, "dt_plant_s": sc.dt_plant, "n_periods": ctx.n,
                       "n_sub": sc.n_sub, "chunk_periods": sim.chunk_periods(sc.n_sub)}

    S = time_rounds(ctx)
    ctx.rss["after_rounds"] = _rss_mb()
    write_driver_input(ctx.drv_in, repeats=3, n_calls=100_000, call_repeats=5, **ctx.drv_kw)   # profile mode
    drv = run_driver(ctx.exe, ctx.drv_in)
    t_chunk = _per_call(ctx.chunk_call, 5000, 5)
    n_chunks = int(np.ceil(ctx.n / sim.chunk_periods(ctx.sc.n_sub)))
    calls = _bench_controller_calls(ctx)
    ctx.sym = None
    numpy_res = {}
    if ctx.with_numpy:
        numpy_res["rk45"] = _numpy_rk45_result(ctx, S["numpy_rk45"]["wall"])
        numpy_res["rk4"] = _numpy_rk4_result(ctx)
        ctx.rss["after_numpy"] = _rss_mb()
    cg = time_codegen(ctx.lib.manifest, args.codegen_repeats)
    sizes = {s: (provenance.GENERATED / s).stat().st_size for s in ctx.lib.manifest["sources"]}
    user_maxrss_kb, user_hwm_kb = _user_process_memory(args.controller)

    res["paths"] = _paths(ctx, S, drv, numpy_res)
    res["ratios"] = _ratios(ctx, S, res["paths"])
    res["controllers"] = _controller_speeds(ctx)
    res["batch"] = _batch_speeds(ctx)
    res["targets"] = _targets(res["ratios"], res["controllers"])
    if args.sweep:
        res["monte_carlo"] = _monte_carlo()
        for key, mc in res["monte_carlo"].items():
            what = "make sweep" if key == "all" else "+".join(mc["controllers"])
            res["targets"][f"monte_carlo_{key}_wall_s"] = {
                "what": f"Monte Carlo {mc['runs']} runs wall (s), {what}", "target": f"<= {MONTE_CARLO_TARGET_S:g}",
                "measured": mc["wall_s"], "met": mc["wall_s"] <= MONTE_CARLO_TARGET_S,
                "measured_cpu_time": mc["wall_at_full_cpus_s"],
                "met_cpu_time": mc["wall_at_full_cpus_s"] <= MONTE_CARLO_TARGET_S}
    res["profile"] = _profile(ctx, S, drv, t_chunk, n_chunks)
    res["controller_call_us"] = {**{k: 1e6 * v for k, v in calls.items()},
                                 "in_c": res["profile"]["c"]["controller_call_ns"] / 1e3}
    res["plant_step_us_in_c"] = res["profile"]["c"]["plant_step_ns"] / 1e3
    res["codegen"] = cg
    res["size"] = {"generated_c_bytes": sum(sizes.values()), "generated_c_files": sizes,
                   "library_bytes": Path(ctx.lib.path).stat().st_size}
    ctx.rss["end"] = _rss_mb()
    res["memory_peak_mb"] = _memory(ctx.rss, drv, user_maxrss_kb, user_hwm_kb)
    res["machine"]["load_avg_end"] = list(os.getloadavg())
    res["bench_wall_s"] = time.perf_counter() - t_bench0
    _write_results(res, args.out)
    return 0


def format_table(res: dict) -> str:
    """The printed summary of a results dict (``results.txt``): paths, targets, where the time goes.

    Parameters
    ----------
    res : dict
        What :func:`main` writes to ``results.json``.

    Returns
    -------
    str
        The table, lines joined by newlines.
    """
    return "\n".join(_table_paths(res) + [""] + _table_controllers(res) + _table_batch(res) + [""]
                     + _table_targets(res) + [""] + _table_costs(res))


def _table_batch(res: dict) -> list[str]:
    """The batch line: runs per lane call, instruction set, wall per run one by one and in lanes."""
    b = res.get("batch")
    if not b:
        return []
    w, r = b["per_run_wall_s"], b["scalar_over_lanes"]
    out = [f"batch of {b['runs']} runs, {b['lanes']} lanes per call ({b['isa']}), wall per run, median of "
           f"{BATCH_ROUNDS} back-to-back rounds:",
           f"  one by one {w['scalar']:.3f} s   lanes fast {w['fast']:.3f} s ({r['fast']:.1f}x)   "
           f"lanes exact {w['exact']:.3f} s ({r['exact']:.1f}x, bit for bit)"]
    for mc in (res.get("monte_carlo") or {}).values():
        out.append(f"Monte Carlo {mc['runs']} runs wall {mc['wall_s']:.1f} s (target <= {MONTE_CARLO_TARGET_S:g} s), "
                   f"CPU {mc['cpu_s']:.1f} s = {mc['wall_at_full_cpus_s']:.1f} s on {mc['cpus']} cores, load average "
                   f"{mc['load_avg_start']:.1f} to {mc['load_avg_end']:.1f}  ({mc['command']})")
    return out


def _table_controllers(res: dict) -> list[str]:
    """One row per controller of the table: the generated path on the same run."""
    L = [f"every controller, generated path, median of {CONTROLLER_RUNS} runs:"]
    for name, c in res.get("controllers", {}).items():
        L.append(f"  {name:18s} {c['wall_s']:7.3f} s wall  {c['real_time_factor']:7.1f}x real time   "
                 f"(CPU {c['cpu_s']:.3f} s, {c['real_time_factor_cpu']:.1f}x)")
        if "rig_sensing" in c:
            r = c["rig_sensing"]
            L.append(f"  {'  rig sensing':18s} {r['wall_s']:7.3f} s wall  {r['real_time_factor']:7.1f}x real time   "
                     f"(CPU {r['cpu_s']:.3f} s, {r['real_time_factor_cpu']:.1f}x)")
    return L


def _table_paths(res: dict) -> list[str]:
    """The header and one row per path, with the notes on the estimated NumPy paths."""
    s, p, r, m = res["scenario"], res["paths"], res["ratios"], res["machine"]
    dur = s["duration_s"]
    L = [f"birthsim bench: {dur:g} s {s['name']} run, {s['controller']}, {s['n_periods']} control periods x "
         f"{s['n_sub']} plant steps; {m['cpu']} ({m['cpus']} CPUs), load avg {m['load_avg_start'][0]:.2f} -> "
         f"{m['load_avg_end'][0]:.2f}",
         "",
         f"{'path':52s} {'wall (s)':>10s} {'x real time':>12s} {'time / generated':>17s} {'CPU (s)':>9s}",
         "-" * 103]

    def row(name, path, ratio, note=""):
        wall, cpu = path["wall_s"], path.get("cpu_s")
        cpu = f"{cpu:9.3f}" if cpu is not None else " " * 9
        L.append(f"{name:52s} {wall:10.3f} {dur / wall:12.1f} {ratio:17.2f} {cpu}{note}")

    row("1 generated library (sim.simulate, load())", p["generated"], 1.0)
    L.append(f"{'    of which the chunked C loop':52s} {p['generated']['c_loop_s']:10.3f}")
    row("1' generated library, integrator imex at 1 ms", p["generated_imex"], 1 / r["rk4_over_imex"])
    row("2 CasADi, same functions (load(generated=False))", p["casadi"], r["casadi_over_generated"])
    if "numpy_rk45" in p:
        row("3 NumPy/SciPy by hand, solve_ivp RK45 rtol 1e-6", p["numpy_rk45"], r["numpy_over_generated"],
            "  estimated (*)")
        row("  NumPy/SciPy by hand, fixed-step RK4 0.1 ms", p["numpy_rk4"], r["numpy_rk4_over_generated"],
            "  estimated (**)")
    row("4 C driver: birthsim_simulate from C", p["c_driver"], 1 / r["generated_over_c"])
    if "c_floor" in p:
        row("5 floor: the run's calls replayed alone in C", p["c_floor"],
            p["c_floor"]["wall_s"] / p["generated"]["wall_s"], "  (***)")
    b = res.get("batch")
    if b:
        for m, name in (("fast", f"6 lanes fast, per run ({b['lanes']} per call, {b['isa']})"),
                        ("exact", "6' lanes exact, per run (bit for bit)")):
            row(name,
                {"wall_s": b["per_run_wall_s"][m], "cpu_s": b["per_run_cpu_s"][m]}, 1 / b["scalar_over_lanes"][m],
                "  (****)")
    L.append("time / generated: median over rounds of the ratio within a round (paths timed back to back);")
    L.append(f"wall times: medians ({len(p['generated']['runs_s'])} rounds; CasADi {len(p['casadi']['runs_s'])}"
             + (f", NumPy {len(p['numpy_rk45']['runs_s'])}" if "numpy_rk45" in p else "") + ")")
    if "numpy_rk45" in p:
        L += _table_numpy_notes(p)
    if "c_floor" in p:
        pc = res["profile"]["c"]
        L.append(f"(***) {pc['controller_replay_s']:.3f} s of controller calls + {pc['plant_replay_s']:.3f} s of plant "
                 f"steps; isolated (one input, in cache): plant step {pc['plant_step_ns'] / 1e3:.3f} us, controller "
                 f"{pc['controller_call_ns'] / 1e3:.3f} us, imex step {pc['imex_step_ns'] / 1e3:.3f} us "
                 f"-> imex floor {pc['imex_floor_real_time_factor']:.0f}x real time; time / generated of row 5: "
                 f"the ratio of the medians")
    if b:
        L.append(f"(****) {b['runs']} runs, one by one and in lanes, back to back in {BATCH_ROUNDS} rounds of their "
                 f"own (time / generated: against the one-by-one runs of those rounds)")
    return L


def _table_numpy_notes(p: dict) -> list[str]:
    """Notes (*) and (**): how the NumPy paths were timed and how well they agree with the generated run."""
    n3 = p["numpy_rk45"]
    t = n3["timed"]
    L = [f"(*)  {t['how']}; {n3['rhs_evaluations_per_period']:.1f} rhs evaluations per period; "
         f"cost {t['cost_per_simulated_s']['min']:.2f} to {t['cost_per_simulated_s']['max']:.2f} s per simulated s "
         "by segment (friction-stiff phases at rest cost most)"]
    a = n3["agreement_with_generated"]
    L.append(f"     agrees with the generated run: |dy| <= {a['max_abs_dy_m']:.1e} m, |dP|/P <= {a['max_rel_dP']:.1e}, "
             f"|dT| <= {a['max_abs_dT_K']:.1e} K")
    if "full_run" in n3:
        fr = n3["full_run"]
        L.append(f"     whole run timed once: {fr['wall_s']:.1f} s (segment estimate off by "
                 f"{100 * fr['segment_estimate_error']:+.1f} %)")
    L.append(f"(**) {p['numpy_rk4']['timed']['how']}; agrees with the generated run to "
             f"|dy| <= {p['numpy_rk4']['agreement_with_generated']['max_abs_dy_m']:.1e} m")
    return L


def _table_targets(res: dict) -> list[str]:
    """The speed targets, met or missed; the spread over rounds; a note if the machine was busy."""
    r, m = res["ratios"], res["machine"]
    L = ["targets:"]
    for t in res["targets"].values():
        L.append(f"  {t['what']:48s} {t['target']:>8s}   measured {t['measured']:8.2f}   "
                 f"{'met' if t['met'] else 'MISSED':6s}   (in CPU time {t['measured_cpu_time']:.2f}: "
                 f"{'met' if t['met_cpu_time'] else 'missed'})")
    pr = r["per_round"]
    L.append(f"  per round: generated / C {min(pr['generated_over_c']):.2f} to {max(pr['generated_over_c']):.2f}; "
             f"CasADi / generated {min(pr['casadi_over_generated']):.1f} to {max(pr['casadi_over_generated']):.1f}"
             + (f"; NumPy / generated {min(pr['numpy_over_generated']):.0f} to {max(pr['numpy_over_generated']):.0f}"
                if "numpy_over_generated" in pr else "")
             )
    busy = max(m["load_avg_start"][0], m["load_avg_end"][0])
    if busy > m["cpus"]:                     # this process itself counts 1
        L.append(f"  NOTE: the machine was busy (load average up to {busy:.1f} on {m['cpus']} CPUs): wall times are "
                 "inflated and noisy; the CPU-time figures are less affected")
    return L


def _table_costs(res: dict) -> list[str]:
    """Where the time goes (C, Python), the controller per call, codegen, sizes, memory, the bench's own time."""
    s, p = res["scenario"], res["paths"]
    pc, pp = res["profile"]["c"], res["profile"]["python"]
    L = ["where the time goes:"]
    L.append(f"  in C, per control period {pc['per_period_measured_us']:.2f} us: replayed alone, the controller takes "
             f"{100 * pc['controller_share']:.0f} % and the {s['n_sub']} plant steps {100 * pc['plant_share']:.0f} % "
             f"({pc['controller_replay_s']:.3f} s + {pc['plant_replay_s']:.3f} s per run)")
    L.append(f"  isolated calls (one input, in cache): controller {pc['controller_call_ns'] / 1e3:.2f} us, plant step "
             f"{pc['plant_step_ns'] / 1e3:.3f} us -> {pc['per_period_from_isolated_calls_us']:.2f} us per period")
    L.append(f"  Python: {pp['per_chunk_call_us']:.1f} us per chunk call x {pp['n_chunks']} chunks = "
             f"{pp['chunk_calls_total_ms']:.2f} ms; simulate() minus its C loop "
             f"{pp['simulate_minus_c_loop_ms']:.1f} ms "
             f"(set-up, log, fkm); generated minus C driver: {pp['generated_minus_c_cpu_ms']:.0f} ms CPU, "
             f"{1e3 * (p['generated']['wall_s'] - p['c_driver']['wall_s']):.0f} ms wall")
    L.append(f"  the library called once for the whole run through ctypes: {pp['one_call_whole_run_s']:.3f} s wall, "
             f"{pp['one_call_whole_run_cpu_s']:.3f} s CPU (C driver {p['c_driver']['wall_s']:.3f} s, "
             f"{p['c_driver']['cpu_s']:.3f} s CPU)")
    c = res["controller_call_us"]
    L.append(f"controller, one call: in C {c['in_c']:.2f} us; bare ctypes {c['bare_ctypes']:.2f} us; "
             f"through the loader {c['loader_wrapper']:.1f} us; CasADi {c['casadi']:.1f} us")
    cg = res["codegen"]
    L.append(f"make codegen: emission {cg['emit_wall_s']:.2f} s (generator's own figure {cg['emit_reported_s']} s) + "
             f"compile {cg['compile_s']:.2f} s = {cg['total_s']:.2f} s; emitted C byte-identical to generated/: "
             f"{cg['byte_identical_to_generated']}; C driver compile {p['c_driver']['compile_s']:.2f} s")
    sz = res["size"]
    L.append(f"generated C: {sz['generated_c_bytes']:,} bytes ("
             + ", ".join(f"{k} {v:,}" for k, v in sz["generated_c_files"].items())
             + f"); library {sz['library_bytes']:,} bytes")
    mem = res["memory_peak_mb"]
    b = mem["bench_process_ru_maxrss"]
    L.append(f"peak memory: C driver {mem['c_driver_vm_hwm']:.1f} MB; a Python process doing one generated run "
             f"{mem['user_process_generated_run_vm_hwm']:.1f} MB (VmHWM); this bench process {b['end']:.1f} MB "
             f"(ru_maxrss; {b['after_generated_run']:.1f} after the first generated run, "
             f"{b['after_casadi_load']:.1f} with CasADi loaded, "
             f"{b.get('after_first_casadi_run', float('nan')):.1f} after "
             f"a CasADi run)")
    L.append(f"bench wall time {res['bench_wall_s']:.0f} s")
    return L


if __name__ == "__main__":
    sys.exit(main())
