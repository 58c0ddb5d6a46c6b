"""How cost grows with the number of cylinders (issue 24, Targets): build, generate, compile, step, per robot.

For n = 1 (``robots/cylinder_1dof.toml``), 2 (``robots/birthsim.toml``), 3 (``robots/arm_3link.toml``) and a
synthetic planar 6-link chain with a cylinder across each joint (:func:`chain_toml`: the arm's links, masses,
brackets, cylinders and valves, repeated; written into a temporary folder and validated by the reader
``birthsim_codegen.robot_file``), this reports:

- ``build_s``: the symbolic build of the plant from the file (``robot_plant.build`` with the maps, then
  ``robot_plant.functions``: every plant and control-model function, the split RK4 step ``plant_step``
  among them);
- ``law_build_s``: the n-cylinder full-model law (``robot_control.build`` and ``functions``) where it builds,
  else the one-line refusal (the 6-chain is planar: 6 cylinders for 3 task coordinates x, y, yaw);
- ``codegen_s``, ``c_bytes``: CasADi C generation of ``plant_step`` alone (``casadi.CodeGenerator``, into a
  temporary folder) and the C file's size (most of it the valve map's table, built in); ``c_deterministic``:
  a second generation gives the same bytes;
- ``gcc_s``: ``gcc -O2 -fPIC -shared`` of that C with a small timing loop (:data:`LOOP_C`) into a .so;
- ``ns_per_step``: the compiled step's cost, the loop run in C (loaded with ctypes, one call of N steps, the
  step's output fed back as its next input, so no Python call is timed), best of :data:`REPEATS`;
- ``rt_factor``: the real-time factor of a 0.1 ms RK4 plant alone, ``H / cost``.

It is the plant step alone: not the closed loop (plant, sensing, controller, the tick) that the issue's
>= 500x (1-DOF) and >= 100x (3-link arm) targets speak of, which needs the toolchain's per-robot wiring.

State of the timed steps (the benchmark's, not a model's): pistons at mid-stroke, at rest, both chambers at
:data:`P_START` absolute, the environment's temperature, no bristle deflection, every valve at
:data:`U_CLOSED` (its centre), no task force; the parameters are the file's (the table's defaults).

Run: ``make bench-robots`` (or ``.venv/bin/python benchmarks/robot_scaling.py [--steps N]``): a table on
stdout and ``runs/bench/robot_scaling.json``.  Timings, not checks: nothing here fails on a number
(``tests/test_robot_scaling.py`` checks the 6-chain file validates and its step is finite).
"""
from __future__ import annotations

import argparse
import ctypes
import json
import math
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from birthsim_codegen import robot_file
from birthsim_models import robot_control as RC
from birthsim_models import robot_plant as RP
from birthsim_models.robot import RobotFileError

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "runs" / "bench" / "robot_scaling.json"
H = 1e-4            # s: the plant step the targets name (RK4 at 0.1 ms, issue 24 Targets)
P_START = 4.0e5     # Pa, absolute: both chambers' pressure in the timed state (between P_atm and the supply) [own]
U_CLOSED = 5.0      # V: an MPYE-5's centre, the valve closed (NOTES 2)
STEPS = 200_000     # steps per timed run (default of --steps)  [own]
REPEATS = 5         # timed runs; the best is reported  [own]
CHAIN_LINKS = 6     # the synthetic chain's links (and cylinders)

# the timing loop compiled with the generated step: N steps, x_next fed back as x  [own]
LOOP_C = r"""
#include "plant_step.h"
#include <string.h>
int bench_loop(long long N, double* x, const double* U, const double* F, double h, const double* p,
               casadi_int* iw, casadi_real* w, double* xn) {
  const casadi_real* arg[5]; casadi_real* res[1];
  arg[1] = U; arg[2] = F; arg[3] = &h; arg[4] = p;
  casadi_int sz_arg, sz_res, sz_iw, sz_w; plant_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  casadi_int nx = plant_step_sparsity_in(0)[0];
  for (long long k = 0; k < N; ++k) {
    arg[0] = x; res[0] = xn;
    if (plant_step(arg, res, iw, w, 0)) return 1;
    memcpy(x, xn, (size_t)nx * sizeof(double));
  }
  return 0;
}
"""


# ----------------------------------------------------------------------------- the synthetic chain
def chain_toml(n: int = CHAIN_LINKS) -> str:
    """A planar serial chain of ``n`` links with a cylinder across each joint: robots/arm_3link.toml's
    geometry (links of 0.40, 0.35, 0.30 m and 2.0, 1.5, 1.0 kg repeated, slender rods, the bracket h below
    each joint, the child point at bf of the link), its DSNU-32-160-like cylinders and valves; each
    cylinder's offset the middle of its reach over the joint's [-1, 1] rad (as the arm's offsets are)."""
    L = [0.40, 0.35, 0.30]
    m = [2.0, 1.5, 1.0]
    h, bf, rr = 0.12, 0.85, 0.025
    out = [f"# A synthetic planar {n}-link chain, a cylinder across each joint (benchmarks/robot_scaling.py:",
           "# robots/arm_3link.toml's numbers, repeated).", "",
           "[robot]", f'name = "chain_{n}"',
           f'doc = "a synthetic planar {n}-link chain, a DSNU-like cylinder across each joint; task x, y, yaw"',
           'source = "robots/arm_3link.toml (NOTES 8 estimates, Festo DSNU catalogue, NOTES 2), repeated"', "",
           "[constants]",
           f'h = {{ value = {h}, unit = "m", source = "robots/arm_3link.toml h" }}',
           f'bf = {{ value = {bf}, unit = "-", source = "robots/arm_3link.toml bf" }}',
           f'rr = {{ value = {rr}, unit = "m", source = "robots/arm_3link.toml rr" }}']
    for i in range(1, n + 1):
        k = (i - 1) % 3
        out += [f'L{i} = {{ value = {L[k]}, unit = "m", source = "robots/arm_3link.toml L{k + 1}" }}',
                f'm{i} = {{ value = {m[k]}, unit = "kg", source = "robots/arm_3link.toml m{k + 1}" }}']
    out += ["", "[environment]", "gravity = [0.0, -9.81, 0.0]", "P_atm = 1.0e5", "T_env = 298.0", "",
            "[supplies.main]", "pressure = 7.0e5", "temperature = 298.0"]
    for i in range(1, n + 1):
        out += ["", f"[bodies.link{i}]", 'type = "rigid"', f'mass = "m{i}"', f'com = ["L{i}/2", 0.0, 0.0]',
                f'inertia = ["m{i}*rr**2/2", "m{i}*L{i}**2/12", "m{i}*L{i}**2/12", 0.0, 0.0, 0.0]']
    for i in range(1, n + 1):
        parent = "ground" if i == 1 else f"link{i - 1}"
        out += ["", f"[joints.theta{i}]", 'type = "revolute"', f'parent = "{parent}"', f'child = "link{i}"']
        if i > 1:
            out.append(f'origin = ["L{i - 1}", 0.0, 0.0]')
        out += ["axis = [0.0, 0.0, 1.0]", "lower = -1.0", "upper = 1.0"]
    for i in range(1, n + 1):
        at_a = '[0.0, "-h", 0.0]' if i == 1 else f'["L{i - 1}", "-h", 0.0]'
        out += ["", f"[points.A{i}]", f'body = "{"ground" if i == 1 else f"link{i - 1}"}"', f"at = {at_a}",
                "", f"[points.B{i}]", f'body = "link{i}"', f'at = ["bf*L{i}", 0.0, 0.0]']
    out += ["", "[points.tip]", f'body = "link{n}"', f'at = ["L{n}", 0.0, 0.0]']
    for i in range(1, n + 1):
        b = bf * L[(i - 1) % 3]
        reach = [math.sqrt(h * h + b * b + 2 * h * b * math.sin(t)) for t in (-1.0, 1.0)]
        out += ["", f"[cylinders.{i}]", 'type = "points"', f'from = "A{i}"', f'to = "B{i}"', "stroke = 0.16",
                f"offset = {round(sum(reach) / 2, 4)}", "bore = 32e-3", "rod = 12e-3", "dead_volume_p = 5e-6",
                "dead_volume_n = 5e-6", "F_c = 10.0", "F_v = 30.0"]
    mp = (REPO / "data" / "valve" / "mpye5_m5_010b_synthetic.csv").as_posix()
    for i in range(1, n + 1):
        for side in ("p", "n"):
            out += ["", f"[valves.{side}{i}]", 'type = "chamber"', f'cylinder = "{i}"', f'chamber = "{side}"',
                    f'map = "{mp}"', "tau = 1.4e-3"]
    for i in range(1, n + 1):
        out += ["", f"[sensors.enc{i}]", 'type = "encoder"', f'cylinder = "{i}"', "rate = 1000.0",
                'noise = "1e-6 / sqrt(12)"']
    out += ["", "[task]", 'point = "tip"', 'coordinates = ["x", "y", "yaw"]', ""]
    return "\n".join(out)


def write_chain(folder: Path, n: int = CHAIN_LINKS) -> Path:
    """The chain's robot file in ``folder`` (its valve map an absolute path, so any folder serves)."""
    path = Path(folder) / f"chain_{n}.toml"
    path.write_text(chain_toml(n))
    return path


# ----------------------------------------------------------------------------- the plant of a file
maps_of = robot_file.valve_tables


def plant_of(path) -> tuple:
    """(robot, plant, its functions) of a robot file (name or path)."""
    r = robot_file.load(path)
    pl = RP.build(r, maps=maps_of(r, path))
    return r, pl, RP.functions(pl)


def start(pl) -> tuple:
    """(x, U, F, p) of the timed steps (module docstring)."""
    x = np.zeros(pl.state.size)
    x[pl.state["P"]] = P_START
    x[pl.state["T"]] = pl.robot.environment["T_env"]
    if "s" in pl.state.groups:
        x[pl.state["s"]] = U_CLOSED
    return x, np.full(pl.inputs.size, U_CLOSED), np.zeros(pl.force.size), pl.params().defaults()


# ----------------------------------------------------------------------------- one robot
def measure(label: str, path, work: Path, steps: int) -> dict:
    t0 = time.perf_counter()
    r, pl, fns = plant_of(path)
    build_s = time.perf_counter() - t0
    row = {"robot": label, "file": str(path), "n": pl.n, "state": pl.state.size, "build_s": build_s}
    t0 = time.perf_counter()
    try:
        RC.functions(RC.build(r))
        row["law_build_s"], row["law"] = time.perf_counter() - t0, "built"
    except RC.ControlRequestError as exc:
        row["law_build_s"], row["law"] = None, str(exc)
    step = fns["plant_step"]
    d = work / label
    d.mkdir()
    t0 = time.perf_counter()
    g = ca.CodeGenerator("plant_step.c", {"with_header": True})
    g.add(step)
    g.generate(str(d) + "/")
    row["codegen_s"] = time.perf_counter() - t0
    row["c_bytes"] = (d / "plant_step.c").stat().st_size
    again = d / "again"
    again.mkdir()
    g2 = ca.CodeGenerator("plant_step.c", {"with_header": True})
    g2.add(step)
    g2.generate(str(again) + "/")
    row["c_deterministic"] = (again / "plant_step.c").read_bytes() == (d / "plant_step.c").read_bytes()
    (d / "loop.c").write_text(LOOP_C)
    so = d / "plant_step.so"
    t0 = time.perf_counter()
    subprocess.run(["gcc", "-O2", "-fPIC", "-shared", "-o", str(so), str(d / "plant_step.c"), str(d / "loop.c"),
                    "-lm"], check=True, cwd=d)
    row["gcc_s"] = time.perf_counter() - t0
    row["so_bytes"] = so.stat().st_size
    lib = ctypes.CDLL(str(so))
    x0, U, F, p = start(pl)
    sz = [ctypes.c_longlong() for _ in range(4)]
    lib.plant_step_work(*[ctypes.byref(s) for s in sz])
    iw = (ctypes.c_longlong * max(sz[2].value, 1))()
    w = (ctypes.c_double * max(sz[3].value, 1))()
    dbl = ctypes.POINTER(ctypes.c_double)
    arr = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
    U, F, p = arr(U), arr(F), arr(p)
    best = math.inf
    for _ in range(REPEATS):
        x, xn = arr(x0.copy()), np.zeros_like(x0)
        t0 = time.perf_counter()
        rc = lib.bench_loop(ctypes.c_longlong(steps), x.ctypes.data_as(dbl), U.ctypes.data_as(dbl),
                            F.ctypes.data_as(dbl), ctypes.c_double(H), p.ctypes.data_as(dbl), iw, w,
                            xn.ctypes.data_as(dbl))
        best = min(best, time.perf_counter() - t0)
        if rc:
            raise RuntimeError(f"{label}: plant_step returned {rc}")
    x_c = x.copy()
    # the same steps through the symbolic function (a check that the timed C computed the plant: first step)
    x1 = np.array(step(x0, U, F, H, p)).ravel()
    x, xn = arr(x0.copy()), np.zeros_like(x0)
    lib.bench_loop(ctypes.c_longlong(1), x.ctypes.data_as(dbl), U.ctypes.data_as(dbl), F.ctypes.data_as(dbl),
                   ctypes.c_double(H), p.ctypes.data_as(dbl), iw, w, xn.ctypes.data_as(dbl))
    row["c_vs_symbolic_first_step"] = float(np.max(np.abs(x - x1) / np.maximum(np.abs(x1), 1.0)))
    row["finite_after_steps"] = bool(np.all(np.isfinite(x_c)))
    row["ns_per_step"] = best / steps * 1e9
    row["rt_factor"] = H / (best / steps)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=STEPS, help=f"steps per timed run (default {STEPS})")
    ap.add_argument("--out", type=Path, default=OUT, help=f"the JSON (default {OUT.relative_to(REPO)})")
    a = ap.parse_args(argv)
    if a.steps < 1:
        print(f"--steps {a.steps}: must be >= 1", file=sys.stderr)
        return 2
    if shutil.which("gcc") is None:
        print("gcc not found: the benchmark compiles the generated step with gcc -O2", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="robot_scaling_") as tmp:
        tmp = Path(tmp)
        chain = write_chain(tmp)
        try:
            robot_file.load(chain)
        except RobotFileError as exc:
            print(exc, file=sys.stderr)
            return 1
        for label, path in (("cylinder_1dof", "cylinder_1dof"), ("birthsim", "birthsim"),
                            ("arm_3link", "arm_3link"), (f"chain_{CHAIN_LINKS}", chain)):
            print(f"{label}: building, generating, compiling, timing {a.steps} steps x {REPEATS} ...",
                  file=sys.stderr, flush=True)
            rows.append(measure(label, path, tmp, a.steps))
    hdr = (f"{'robot':<14}{'n':>2}{'state':>6}{'build s':>9}{'law s':>8}{'codegen s':>10}{'C KB':>8}"
           f"{'gcc s':>7}{'ns/step':>9}{'RT x':>8}")
    print("plant step alone (split RK4, maps, h = 0.1 ms), not the closed loop of the issue's targets")
    print(hdr)
    for r in rows:
        law = f"{r['law_build_s']:8.2f}" if r["law_build_s"] is not None else f"{'refused':>8}"
        print(f"{r['robot']:<14}{r['n']:>2}{r['state']:>6}{r['build_s']:9.2f}{law}{r['codegen_s']:10.3f}"
              f"{r['c_bytes'] / 1024:8.1f}{r['gcc_s']:7.2f}{r['ns_per_step']:9.0f}{r['rt_factor']:8.0f}")
    for r in rows:
        if r["law_build_s"] is None:
            print(f"law of {r['robot']}: {r['law']}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({
        "what": "plant step alone (split RK4 with the maps, h = 0.1 ms), compiled with gcc -O2; not the closed "
                "loop of issue 24's >= 500x / >= 100x targets",
        "h_s": H, "steps": a.steps, "repeats": REPEATS, "best_of_repeats": True,
        "machine": {"python": platform.python_version(), "casadi": ca.__version__, "cpu": platform.processor(),
                    "gcc": subprocess.run(["gcc", "-dumpfullversion"], capture_output=True, text=True).stdout.strip()},
        "robots": rows}, indent=2) + "\n")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
