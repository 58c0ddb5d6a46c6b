"""``python -m birthsim.bench`` (``make bench``): simulator speed, four ways, in one run.

One scenario (the 60 s disturbance run of section 7.2), one controller (backstepping by
default), one machine, one process; every ratio is taken between numbers of this run.

1. generated: ``sim.simulate`` with ``birthsim.load()`` (the compiled library; one C call
   per ~1 s chunk of simulated time);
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
   (``clock_gettime``): the floor for the generated path.

The paths run in rounds (1 and 4 in every round, 2 and 3 in the first rounds), back to back,
so that the two sides of each ratio see the same machine load; a ratio is the median over
rounds of its within-round value, a time the median over rounds.  Wall time is the measure
(and the targets' measure); process CPU time is reported beside it because a shared machine
inflates it less.

Also: the controller's per-call cost (through the loader, bare ctypes, CasADi, inside C), one
plant step in C, the split of the C loop between controller and plant, the Python overhead
per chunk, ``make codegen`` split into emission and compile, the generated C size, and peak
memory of this process (ru_maxrss), of a Python process doing one generated run and of the
C driver (VmHWM).

Writes ``bench/results.json`` and ``bench/results.txt`` (the printed table).
"""
from __future__ import annotations

import argparse
import ctypes
import filecmp
import importlib.util
import json
import os
import platform
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np

from birthsim_codegen import provenance

from . import scenario, sim
from .loader import load
from birthsim_codegen.provenance import REPO

BENCH_SRC = REPO / "benchmarks"
BENCH_BUILD = REPO / "build" / "bench"
DRIVER_MAGIC = 0x314E454248534242          # "BBSHBEN1": header word 0 of the C driver's input file

TARGETS = {   # the speed targets of the toolchain; ratios as measured in this run
    "generated_real_time_factor": (">=", 100.0, "generated path, x real time"),
    "casadi_over_generated": (">=", 20.0, "CasADi path time / generated path time"),
    "numpy_over_generated": (">=", 100.0, "NumPy/SciPy (RK45) time / generated path time"),
    "generated_over_c": ("<=", 2.0, "generated path time / pure C time"),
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
    """Compile benchmarks/c_driver.c with generated/*.c and the library's flags; (exe, seconds)."""
    from birthsim_codegen import build
    BENCH_BUILD.mkdir(parents=True, exist_ok=True)
    exe = BENCH_BUILD / "c_driver"
    sources = [str(provenance.GENERATED / s) for s in manifest["sources"]]
    cmd = [os.environ.get("CC", "gcc"), *build.CFLAGS, "-I", str(provenance.GENERATED), "-o", str(exe),
           str(BENCH_SRC / "c_driver.c"), *sources, "-lm"]
    t, _ = _timed(lambda: subprocess.run(cmd, check=True))
    return exe, t


def write_driver_input(path: Path, *, n_sub, h, ctl_id, p_plant, p_ctl, x0, inp, repeats, n_calls, call_repeats):
    n = inp.ref.shape[0]
    hdr = np.array([DRIVER_MAGIC, n, n_sub, p_plant.size, ctl_id, repeats, n_calls, call_repeats], dtype=np.int64)
    with open(path, "wb") as f:
        f.write(hdr.tobytes())
        for a in (np.array([h]), p_plant, p_ctl, x0, inp.ref, inp.sched, inp.fext):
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
    vmap = Path(manifest["valve_map"]["file"])
    vmap = vmap if vmap.is_absolute() else REPO / vmap
    BENCH_BUILD.mkdir(parents=True, exist_ok=True)
    emit_wall, emit_inner, compile_s, identical = [], [], [], True
    lib_bytes = 0
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, "-m", "birthsim_codegen", "--out", tmp, "--no-build", "--valve-map", str(vmap)]
            t, out = _timed(lambda: subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=REPO))
            emit_wall.append(t)
            m = re.search(r"in ([0-9.]+) s", out.stdout)
            if m:
                emit_inner.append(float(m.group(1)))
            names = sorted(p.name for p in Path(tmp).iterdir())
            _, mismatch, errors = filecmp.cmpfiles(tmp, provenance.GENERATED, names, shallow=False)
            identical &= not (mismatch or errors)
            em = json.loads((Path(tmp) / "manifest.json").read_text())
            target = BENCH_BUILD / f"libbirthsim_codegen_timing_{em['content_hash'][:16]}.so"
            with mock.patch.object(provenance, "library_path", lambda _h: target):
                t, so = _timed(lambda: build.compile_library(Path(tmp), em))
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
    return {"max_abs_dy_m": float(np.max(np.abs(x_ref[:, :2] - x_gen[:, :2]))),
            "max_rel_dP": float(np.max(np.abs(x_ref[:, 4:8] - x_gen[:, 4:8]) / x_gen[:, 4:8])),
            "max_abs_dT_K": float(np.max(np.abs(x_ref[:, 8:12] - x_gen[:, 8:12])))}


# ----------------------------------------------------------------------------- main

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


def main(argv=None) -> int:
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
    ap.add_argument("--out", type=Path, default=REPO / "bench")
    args = ap.parse_args(argv)
    args.repeats = max(1, args.repeats)
    args.casadi_repeats = max(1, min(args.casadi_repeats, args.repeats))
    args.numpy_repeats = max(1, min(args.numpy_repeats, args.repeats))
    with_numpy = args.controller == "backstepping"
    if not with_numpy:
        print("note: path 3 (NumPy reference) implements the backstepping controller only; it is skipped",
              file=sys.stderr)
    t_bench0 = time.perf_counter()
    res: dict = {"machine": _machine()}
    rss = {"start": _rss_mb()}

    lib = load()
    sc = scenario.load("disturbance")
    p_plant, p_ctl = sc.p_plant(), sc.p_ctl()
    inp = sim.prepare(lib, sc, p_ctl)
    n, n_sub, h, dur = sc.n_periods, sc.n_sub, float(sc.dt_plant), float(sc.duration)
    ctl_id = sim.CONTROLLERS.index(args.controller)
    res["scenario"] = {"name": sc.name, "controller": args.controller, "duration_s": dur,
                       "dt_control_s": sc.dt_control, "dt_plant_s": sc.dt_plant, "n_periods": n, "n_sub": n_sub,
                       "chunk_s": sim.CHUNK_SECONDS}
    run = lambda L: sim.simulate(L, sc, args.controller, progress=False, inputs=inp)
    x0 = sim.initial_state(lib, sc, p_plant)
    gen = run(lib)                                              # warm-up (page-in, bindings); its log seeds path 3
    rss["after_generated_run"] = _rss_mb()

    # --- set-up of paths 4, 2, 3 (untimed) ------------------------------------------------------
    exe, t_driver_cc = build_c_driver(lib.manifest)
    drv_in = BENCH_BUILD / "disturbance_input.bin"
    kw = dict(n_sub=n_sub, h=h, ctl_id=ctl_id, p_plant=p_plant, p_ctl=p_ctl, x0=x0, inp=inp)
    write_driver_input(drv_in, repeats=1, n_calls=1, call_repeats=1, **kw)
    t_load_sym, sym = _timed(lambda: load(generated=False))
    rss["after_casadi_load"] = _rss_mb()
    if with_numpy:
        nr = _numpy_reference()
        vmap = Path(lib.manifest["valve_map"]["file"])
        valves = nr.ValveMap(vmap if vmap.is_absolute() else REPO / vmap)
        ix = gen.columns.index("xi1")
        starts, m = _segments(dur, sc.dt_control, args.numpy_segments, args.numpy_segment_s)
        simulated = len(starts) * m * sc.dt_control
        scale = dur / simulated
        seg = lambda k0: nr.simulate(gen.log[k0, :12], inp.ref[k0:k0 + m], inp.sched[k0:k0 + m],
                                     inp.fext[k0:k0 + m], p_plant, p_ctl, sc.dt_control, sc.dt_plant, "RK45",
                                     valves=valves, xi0=gen.log[k0, ix:ix + 2])

    # --- the library called once for the whole run from Python (no chunks), and a zero-period chunk call
    f_sim = sim._bind_simulate(lib)
    P = ctypes.POINTER(ctypes.c_double)
    D = lambda a: a.ctypes.data_as(P)
    ref_c, sched_c, fext_c = (np.ascontiguousarray(a) for a in (inp.ref, inp.sched, inp.fext))
    done = ctypes.c_long(0)

    def one_call():
        x, xi, log = x0.copy(), np.zeros(2), np.zeros((n, len(gen.columns)))
        f_sim(ctl_id, n, n_sub, h, D(p_plant), D(p_ctl), D(x), D(xi), D(ref_c), D(sched_c), D(fext_c), D(log),
              ctypes.byref(done))
        return x

    xb, xib, logbuf = x0.copy(), np.zeros(2), np.zeros((2, len(gen.columns)))
    chunk_call = lambda: f_sim(ctl_id, 0, n_sub, h, D(p_plant), D(p_ctl), D(xb), D(xib), D(ref_c[1000:]),
                               D(sched_c[1000:]), D(fext_c[1000:]), D(logbuf[1:]), ctypes.byref(done))

    # --- rounds: path 1 and path 4 every round, path 2 and path 3 in the first rounds ------------
    t_gen, cpu_gen, t_loop, t_c, cpu_c, t_cas, cpu_cas, t_np, cpu_np, t_one, cpu_one = ([] for _ in range(11))
    seg_costs, agree, nfev = [], [], 0
    for i in range(args.repeats):
        t, c, g = _cpu_timed(lambda: run(lib))
        t_gen.append(t)
        cpu_gen.append(c)
        t_loop.append(g.wall_time_s)
        t, c, _ = _cpu_timed(one_call)
        t_one.append(t)
        cpu_one.append(c)
        d = run_driver(exe, drv_in)
        t_c.append(d["runs_s"][0])
        cpu_c.append(d["cpu_s"][0])
        if i < args.casadi_repeats:
            t, c, cas = _cpu_timed(lambda: run(sym))
            t_cas.append(t)
            cpu_cas.append(c)
            rss.setdefault("after_first_casadi_run", _rss_mb())
        if with_numpy and i < args.numpy_repeats:
            total = total_cpu = 0.0
            for k0 in starts:
                t, c, r3 = _cpu_timed(lambda: seg(k0))
                total += t
                total_cpu += c
                if i == 0:
                    seg_costs.append(t / (m * sc.dt_control))
                    agree.append(_agreement(r3.x, gen.log[k0:k0 + m, :12]))
                    nfev += r3.n_rhs
            t_np.append(total * scale)
            cpu_np.append(total_cpu * scale)
            rss.setdefault("after_first_numpy_segments", _rss_mb())
        print(f"round {i + 1}/{args.repeats}: generated {t_gen[-1]:.3f} s, C {t_c[-1]:.3f} s"
              + (f", CasADi {t_cas[-1]:.1f} s" if i < args.casadi_repeats else "")
              + (f", NumPy (scaled) {t_np[-1]:.1f} s" if with_numpy and i < args.numpy_repeats else ""),
              file=sys.stderr, flush=True)
    dx_cas = float(np.max(np.abs(cas.x_final - gen.x_final)))
    rss["after_rounds"] = _rss_mb()
    write_driver_input(drv_in, repeats=3, n_calls=100_000, call_repeats=5, **kw)
    drv = run_driver(exe, drv_in)
    dx_c = float(np.max(np.abs(np.array(drv["x_final"]) - gen.x_final)))
    T_gen, T_c = _median(t_gen), _median(t_c)

    t_chunk = _per_call(chunk_call, 5000, 5)
    n_chunks = int(np.ceil(n / max(1, int(round(sim.CHUNK_SECONDS / sc.dt_control)))))

    # --- controller per call: loader, bare ctypes, CasADi (in C: from the driver) ----------------
    meas = np.r_[-0.016, 0.1, 0, 0, [3e5] * 4]
    ref = np.zeros(12)
    ref[[0, 4, 8, 10]] = [-0.016, 0.1, 6000, 3000]
    ckw = dict(meas=meas, ref=ref, sched=[1500, 1500, 250, 500], xi=[0, 0])
    fc = getattr(lib, args.controller)
    fc(**ckw)
    bare = lambda: fc._f(fc._arg, fc._res, fc._iw, fc._w, 0)     # the loader's bound call, buffers filled
    calls = {"loader_wrapper": _per_call(lambda: fc(**ckw), 20000, 5), "bare_ctypes": _per_call(bare, 50000, 5),
             "casadi": _per_call(lambda: getattr(sym, args.controller)(**ckw), 2000, 3)}
    del sym, cas

    # --- path 3 extras: the RK4 variant, optionally the whole RK45 run ---------------------------
    numpy_res = {}
    if with_numpy:
        T_np = _median(t_np)
        numpy_res["rk45"] = {
            "what": "benchmarks/numpy_reference.py: scipy.integrate.solve_ivp RK45, rtol 1e-6, atol 1e-6 x "
                    "(0.1 m, 0.1 m, 1 m/s, 1 m/s, 1e5 Pa, 300 K), restarted at every control instant; "
                    "valve flows from the map at every evaluation",
            "wall_s": T_np, "runs_s": t_np, "estimated": True, "real_time_factor": dur / T_np,
            "timed": {"how": f"{len(starts)} segments of {args.numpy_segment_s:g} s spread over the run, each started "
                             f"from the generated run's state and integrators; wall time scaled by {scale:.3f}",
                      "segment_start_s": [k * sc.dt_control for k in starts], "simulated_s": simulated,
                      "scale": scale,
                      "cost_per_simulated_s": {"min": min(seg_costs), "max": max(seg_costs), "by_segment": seg_costs}},
            "rhs_evaluations_per_period": nfev / (len(starts) * m),
            "agreement_with_generated": {k: max(a[k] for a in agree) for k in agree[0]},
        }
        if args.numpy_full:
            t, r3 = _timed(lambda: nr.simulate(x0, inp.ref, inp.sched, inp.fext, p_plant, p_ctl, sc.dt_control,
                                               sc.dt_plant, "RK45", valves=valves))
            numpy_res["rk45"]["full_run"] = {"wall_s": t, "rhs_evaluations_per_period": r3.n_rhs / n,
                                             "agreement_with_generated": _agreement(r3.x, gen.log[:, :12]),
                                             "segment_estimate_error": T_np / t - 1}
        m4 = int(round(args.rk4_seconds / sc.dt_control))
        t_rk4 = []
        for _ in range(2):
            t, r4 = _timed(lambda: nr.simulate(x0, inp.ref[:m4], inp.sched[:m4], inp.fext[:m4], p_plant, p_ctl,
                                               sc.dt_control, sc.dt_plant, "RK4", valves=valves))
            t_rk4.append(t)
        T_rk4 = _median(t_rk4) * dur / (m4 * sc.dt_control)
        numpy_res["rk4"] = {"what": f"benchmarks/numpy_reference.py: fixed-step classical RK4, h = {sc.dt_plant:g} s, "
                                    "valve flows held over each step (as the generated plant_step)",
                            "wall_s": T_rk4, "estimated": True, "real_time_factor": dur / T_rk4,
                            "timed": {"how": f"the first {args.rk4_seconds:g} s (cost per period is constant), "
                                             f"scaled by {dur / (m4 * sc.dt_control):.1f}", "runs_s": t_rk4},
                            "ratio_to_generated_note": "against the median generated time of the rounds",
                            "agreement_with_generated": _agreement(r4.x, gen.log[:m4, :12])}
        rss["after_numpy"] = _rss_mb()

    # --- codegen, sizes, memory of a plain user process -------------------------------------------
    cg = time_codegen(lib.manifest, args.codegen_repeats)
    sizes = {s: (provenance.GENERATED / s).stat().st_size for s in lib.manifest["sources"]}
    out = subprocess.run([sys.executable, "-c", _USER_PROCESS, args.controller], capture_output=True, text=True,
                         check=True, cwd=REPO).stdout.split()
    user_maxrss_kb, user_hwm_kb = int(out[-2]), int(out[-1])

    # --- assemble ---------------------------------------------------------------------------------
    ctl_ns, step_ns = _median(drv["controller_call_ns"]), _median(drv["plant_step_ns"])
    ctl_rep, plant_rep = _median(drv["controller_replay_s"]), _median(drv["plant_replay_s"])
    calls_us = {k: 1e6 * v for k, v in calls.items()}
    calls_us["in_c"] = ctl_ns / 1e3
    pairs = lambda a, b: [x / y for x, y in zip(a, b)]
    res["paths"] = {
        "generated": {"what": "sim.simulate(birthsim.load(), ...): one birthsim_simulate call per chunk",
                      "wall_s": T_gen, "runs_s": t_gen, "real_time_factor": dur / T_gen,
                      "cpu_s": _median(cpu_gen), "cpu_runs_s": cpu_gen, "real_time_factor_cpu": dur / _median(cpu_gen),
                      "c_loop_s": _median(t_loop), "c_loop_runs_s": t_loop},
        "casadi": {"what": "sim.simulate(birthsim.load(generated=False), ...)", "wall_s": _median(t_cas),
                   "runs_s": t_cas, "real_time_factor": dur / _median(t_cas),
                   "cpu_s": _median(cpu_cas), "cpu_runs_s": cpu_cas, "load_s": t_load_sym,
                   "final_state_max_abs_diff_vs_generated": dx_cas},
        "c_driver": {"what": "benchmarks/c_driver.c: birthsim_simulate over the whole run, timed in C",
                     "wall_s": T_c, "runs_s": t_c, "real_time_factor": dur / T_c,
                     "cpu_s": _median(cpu_c), "cpu_runs_s": cpu_c, "real_time_factor_cpu": dur / _median(cpu_c),
                     "final_state_max_abs_diff_vs_generated": dx_c, "compile_s": t_driver_cc,
                     "executable": str(exe.relative_to(REPO))},
    }
    ratios = {"generated_real_time_factor": dur / T_gen,
              "casadi_over_generated": _median(pairs(t_cas, t_gen)),
              "generated_over_c": _median(pairs(t_gen, t_c)),
              "per_round": {"casadi_over_generated": pairs(t_cas, t_gen), "generated_over_c": pairs(t_gen, t_c)},
              "cpu_time": {"generated_real_time_factor": dur / _median(cpu_gen),
                           "casadi_over_generated": _median(pairs(cpu_cas, cpu_gen)),
                           "generated_over_c": _median(pairs(cpu_gen, cpu_c))},
              "note": "each ratio is the median over rounds of the ratio within a round (paths timed back to back); "
                      "cpu_time: the same from process CPU time, which a busy machine inflates less than wall time"}
    if with_numpy:
        res["paths"]["numpy_rk45"] = numpy_res["rk45"]
        res["paths"]["numpy_rk45"].update(cpu_s=_median(cpu_np), cpu_runs_s=cpu_np)
        res["paths"]["numpy_rk4"] = numpy_res["rk4"]
        ratios["numpy_over_generated"] = _median(pairs(t_np, t_gen))
        ratios["per_round"]["numpy_over_generated"] = pairs(t_np, t_gen)
        ratios["cpu_time"]["numpy_over_generated"] = _median(pairs(cpu_np, cpu_gen))
        ratios["numpy_rk4_over_generated"] = T_rk4 / T_gen
    res["ratios"] = ratios
    res["targets"] = {}
    for k, (op, lim, doc) in TARGETS.items():
        if k in ratios:
            ok = lambda v: bool(v >= lim if op == ">=" else v <= lim)
            v, vc = ratios[k], ratios["cpu_time"][k]
            res["targets"][k] = {"what": doc, "target": f"{op} {lim:g}", "measured": v, "met": ok(v),
                                 "measured_cpu_time": vc, "met_cpu_time": ok(vc)}
    res["profile"] = {
        "c": {"controller_call_ns": ctl_ns, "plant_step_ns": step_ns,
              "per_period_from_isolated_calls_us": (ctl_ns + n_sub * step_ns) / 1e3,
              "per_period_measured_us": 1e6 * T_c / n,
              "controller_replay_s": ctl_rep, "plant_replay_s": plant_rep,
              "controller_share": ctl_rep / (ctl_rep + plant_rep), "plant_share": plant_rep / (ctl_rep + plant_rep),
              "note": "replay: the run's controller calls alone, then its plant steps alone, on the logged inputs; "
                      "isolated calls: one fixed input repeated (everything in cache)"},
        "python": {"per_chunk_call_us": 1e6 * t_chunk, "n_chunks": n_chunks,
                   "chunk_calls_total_ms": 1e3 * t_chunk * n_chunks,
                   "simulate_minus_c_loop_ms": 1e3 * (T_gen - _median(t_loop)),
                   "c_loop_minus_c_driver_ms": 1e3 * (_median(t_loop) - T_c),
                   "generated_minus_c_cpu_ms": 1e3 * (_median(cpu_gen) - _median(cpu_c)),
                   "one_call_whole_run_s": _median(t_one), "one_call_whole_run_cpu_s": _median(cpu_one),
                   "one_call_whole_run_runs_s": t_one,
                   "note": "simulate() = set-up (initial state, log allocation) + the chunk loop + post-processing "
                           "(fkm over the log); the chunk loop = the C work + one ctypes call per chunk; "
                           "one_call_whole_run: birthsim_simulate of the library called once through ctypes for "
                           "the whole run (the library from Python without chunks or set-up)"},
    }
    res["controller_call_us"] = calls_us
    res["plant_step_us_in_c"] = step_ns / 1e3
    res["codegen"] = cg
    res["size"] = {"generated_c_bytes": sum(sizes.values()), "generated_c_files": sizes,
                   "library_bytes": Path(lib.path).stat().st_size}
    rss["end"] = _rss_mb()
    res["memory_peak_mb"] = {
        "bench_process_ru_maxrss": rss, "bench_process_vm_hwm": _vm_hwm_mb(),
        "c_driver_vm_hwm": drv["vm_hwm_kb"] / 1024.0, "c_driver_ru_maxrss": drv["maxrss_kb"] / 1024.0,
        "user_process_generated_run_vm_hwm": user_hwm_kb / 1024.0,
        "user_process_generated_run_ru_maxrss": user_maxrss_kb / 1024.0,
        "note": "bench_process checkpoints are cumulative peaks; for a child process started from this one, "
                "Linux's ru_maxrss also counts the parent's peak before exec, so VmHWM (the child's own "
                "address space) is the figure to read"}
    res["machine"]["load_avg_end"] = list(os.getloadavg())
    res["bench_wall_s"] = time.perf_counter() - t_bench0

    table = format_table(res)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(res, indent=1) + "\n")
    (args.out / "results.txt").write_text(table + "\n")
    print(table)
    print(f"wrote {args.out / 'results.json'} and {args.out / 'results.txt'}")
    return 0


def format_table(res: dict) -> str:
    s, p, r = res["scenario"], res["paths"], res["ratios"]
    m = res["machine"]
    dur = s["duration_s"]
    gen = p["generated"]["wall_s"]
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
    row("2 CasADi, same functions (load(generated=False))", p["casadi"], r["casadi_over_generated"])
    if "numpy_rk45" in p:
        row("3 NumPy/SciPy by hand, solve_ivp RK45 rtol 1e-6", p["numpy_rk45"], r["numpy_over_generated"],
            "  estimated (*)")
        row("  NumPy/SciPy by hand, fixed-step RK4 0.1 ms", p["numpy_rk4"], r["numpy_rk4_over_generated"],
            "  estimated (**)")
    row("4 C driver: birthsim_simulate from C", p["c_driver"], 1 / r["generated_over_c"])
    L.append("time / generated: median over rounds of the ratio within a round (paths timed back to back);")
    L.append(f"wall times: medians ({len(p['generated']['runs_s'])} rounds; CasADi {len(p['casadi']['runs_s'])}"
             + (f", NumPy {len(p['numpy_rk45']['runs_s'])}" if "numpy_rk45" in p else "") + ")")
    if "numpy_rk45" in p:
        n3 = p["numpy_rk45"]
        t = n3["timed"]
        L.append(f"(*)  {t['how']}; {n3['rhs_evaluations_per_period']:.1f} rhs evaluations per period; "
                 f"cost {t['cost_per_simulated_s']['min']:.2f} to {t['cost_per_simulated_s']['max']:.2f} s per simulated s "
                 "by segment (friction-stiff phases at rest cost most)")
        a = n3["agreement_with_generated"]
        L.append(f"     agrees with the generated run: |dy| <= {a['max_abs_dy_m']:.1e} m, |dP|/P <= {a['max_rel_dP']:.1e}, "
                 f"|dT| <= {a['max_abs_dT_K']:.1e} K")
        if "full_run" in n3:
            fr = n3["full_run"]
            L.append(f"     whole run timed once: {fr['wall_s']:.1f} s (segment estimate off by "
                     f"{100 * fr['segment_estimate_error']:+.1f} %)")
        L.append(f"(**) {p['numpy_rk4']['timed']['how']}; agrees with the generated run to "
                 f"|dy| <= {p['numpy_rk4']['agreement_with_generated']['max_abs_dy_m']:.1e} m")
    L.append("")
    L.append("targets:")
    for k, t in res["targets"].items():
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
    L.append("")
    pc, pp = res["profile"]["c"], res["profile"]["python"]
    L.append("where the time goes:")
    L.append(f"  in C, per control period {pc['per_period_measured_us']:.2f} us: replayed alone, the controller takes "
             f"{100 * pc['controller_share']:.0f} % and the {s['n_sub']} plant steps {100 * pc['plant_share']:.0f} % "
             f"({pc['controller_replay_s']:.3f} s + {pc['plant_replay_s']:.3f} s per run)")
    L.append(f"  isolated calls (one input, in cache): controller {pc['controller_call_ns'] / 1e3:.2f} us, plant step "
             f"{pc['plant_step_ns'] / 1e3:.3f} us -> {pc['per_period_from_isolated_calls_us']:.2f} us per period")
    L.append(f"  Python: {pp['per_chunk_call_us']:.1f} us per chunk call x {pp['n_chunks']} chunks = "
             f"{pp['chunk_calls_total_ms']:.2f} ms; simulate() minus its C loop {pp['simulate_minus_c_loop_ms']:.1f} ms "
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
             f"{b['after_casadi_load']:.1f} with CasADi loaded, {b.get('after_first_casadi_run', float('nan')):.1f} after "
             f"a CasADi run)")
    L.append(f"bench wall time {res['bench_wall_s']:.0f} s")
    return "\n".join(L)


if __name__ == "__main__":
    sys.exit(main())
