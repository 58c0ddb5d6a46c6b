"""Microcontroller builds (birthsim_codegen.mcu; the recorders and studies: birthsim.mcu; docs/deploy.md
"Microcontroller").

- every variant (Cortex-M7 / Cortex-M4F x float64 / float32) cross-compiles with -Werror, and a
  float32 build does its arithmetic in single precision: no call into the soft-double library from
  the generated code, the lookup or the replay;
- 1,000 ticks recorded from host closed-loop runs replayed on QEMU (mps2-an500: Cortex-M7,
  mps2-an386: Cortex-M4) against the host library: float64 to 1e-12 relative, float32 against the
  same code built for the host and against float64 within one step of a 12-bit 0-10 V DAC;
- the whole control tick (birthsim_tick.c with the estimator) on 1,000 recorded calls of the host
  loop, float64 and float32 on both CPUs: discrete outputs equal, float64 to 1e-11 of each output's
  range, float32 within TICK_F32_* of float64; the estimator's stack frames small;
- the compiled-in map: a float table within FLOAT_TABLE_TOL_V of the double one over the whole
  inverse domain; a coarser table exact at its nodes.

Tools missing: skipped locally, a failure when CI is set (.ci/run installs them).
"""
from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from birthsim import mcu as replay
from birthsim import valve_maps
from birthsim_codegen import mcu

# One step of the voltage output: a 12-bit DAC over the MPYE's 0-10 V set-point range (docs/NOTES.md
# section 2), the finest voltage a controller board gives the valve.  float32 must stay below it.
DAC_LSB_V = 10.0 / 4096
# float32 table against the double one: rounding the table's voltages (<= 10 V) costs half a float
# ulp, 4.8e-7 V, and the float grids move the interpolation weights by a few 2^-24 of the steepest
# cell; 1e-5 V allows 20 times the first and is 240 times below one DAC step.
FLOAT_TABLE_TOL_V = 1e-5
# float64 firmware against the host library: the same IEEE arithmetic (no contraction), C libraries
# (newlib, glibc) whose sin, cos, atan2 may differ in the last bit.
F64_RTOL = 1e-12


def _tools(*tools):
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        msg = f"{', '.join(missing)} not installed (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi " \
              f"qemu-system-arm)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)


@pytest.fixture(scope="module")
def recording():
    return replay.record()


@pytest.fixture(scope="module")
def vmap():
    return valve_maps.default()


@pytest.fixture(scope="module")
def firmware(recording, vmap, tmp_path_factory):
    _tools(mcu.CROSS_CC, mcu.CROSS_SIZE, mcu.CROSS_NM, mcu.CROSS_OBJDUMP)
    root = tmp_path_factory.mktemp("mcu")
    return {name: mcu.build(v, recording, vmap, root / name) for name, v in mcu.VARIANTS.items()}


@pytest.fixture(scope="module")
def host_f32(recording, vmap, tmp_path_factory):
    _tools("gcc")
    exe = mcu.build_host(tmp_path_factory.mktemp("host_f32"), recording, vmap, "f32")
    return mcu.replay_host(exe, recording.inputs, recording.p)


def test_recording(recording):
    """1,000 ticks whose voltages and reference derivatives move (a replay of constants would prove little)."""
    assert recording.inputs.shape == (1000, mcu.IN_N) and recording.expected.shape == (1000, mcu.OUT_N)
    assert np.all(np.isfinite(recording.expected))
    # the ticks move: voltages and the reference's derivatives are not constant
    assert np.ptp(recording.expected[:, :4], axis=0).min() > 0.1
    assert np.abs(recording.expected[:, mcu.OUT_OFF["JR"][0] + 2:]).max() > 0


def test_host_float64_replay_is_bit_identical(recording, vmap, tmp_path):
    """The replay code and the compiled-in double table built for the host give the host library's outputs
    (the expected values of the QEMU replays) to the bit."""
    _tools("gcc")
    exe = mcu.build_host(tmp_path, recording, vmap, "f64")
    out = mcu.replay_host(exe, recording.inputs, recording.p)
    np.testing.assert_array_equal(out, recording.expected)


@pytest.mark.parametrize("name", sorted(mcu.VARIANTS))
def test_cross_build(firmware, name):
    """-Werror build, sizes, and float32 without soft double in the control path."""
    fw = firmware[name]
    assert fw.elf.is_file() and fw.text > fw.map_bytes > 0 and fw.flash_control < fw.flash
    n = fw.map_bytes // (8 if fw.variant.precision == "f64" else 4)
    assert n == mcu.n_constants(mcu.inverse_tables(valve_maps.default().vector))
    callers = mcu.soft_double_callers(fw.elf)
    if fw.variant.precision == "f32":
        # the only soft-double calls left are newlib's sinf/cosf reduction of huge arguments (M7 multilib)
        assert set(callers) <= {"sinf", "cosf"}, callers
        if fw.variant.name.startswith("m4f"):
            assert callers == {}
    elif fw.variant.name.startswith("m4f"):
        # double on a single-precision FPU is the soft-double library, in the controller itself
        assert "birthsim_backstepping" in callers


@pytest.mark.parametrize("name", sorted(mcu.VARIANTS))
def test_qemu_replay(firmware, recording, host_f32, name):
    _tools(mcu.QEMU)
    fw = firmware[name]
    r = mcu.run_qemu(fw)
    assert r["returncode"] == 0 and r["end"] == 0 and not r["failed"], r["tail"]
    out, exp = r["outputs"], recording.expected
    assert out.shape == exp.shape
    used, reserved = r["stack"]
    assert 0 < used < reserved
    if fw.variant.precision == "f64":
        np.testing.assert_allclose(out, exp, rtol=F64_RTOL, atol=0)
    else:
        # the same float32 code on the host: libraries' sinf/cosf aside, the same numbers
        np.testing.assert_allclose(out[:, :4], host_f32[:, :4], rtol=0, atol=DAC_LSB_V / 100)
        assert np.abs(out[:, :4] - exp[:, :4]).max() < DAC_LSB_V


def test_float32_over_the_runs(vmap, tmp_path):
    """float32 arithmetic and table against the host library over every tick of the tracking and
    disturbance runs (their inputs replayed open loop): below one DAC step."""
    _tools("gcc")
    r = replay.study(options=(("f64", "f64", 1, 1), ("f32", "f32", 1, 1)), folder=tmp_path)
    full, f32 = r["options"]
    assert full["tracking_dU_V"] == 0 and full["disturbance_dU_V"] == 0
    for run in replay.RUNS:
        assert 0 < f32[f"{run}_dU_V"] < DAC_LSB_V


def test_float_table_error(vmap, tmp_path):
    _tools("gcc")
    q, P = mcu.domain_points(vmap)
    full = mcu.probe(mcu.build_probe(tmp_path / "full", vmap), q, P)
    flt = mcu.probe(mcu.build_probe(tmp_path / "float", vmap, map_precision="f32"), q, P)
    d = np.abs(flt[:, 0] - full[:, 0]).max()
    assert 0 < d < FLOAT_TABLE_TOL_V


def test_coarse_table_exact_at_nodes(vmap, tmp_path):
    """A coarser table (every 4th sigma point, every 2nd pressure row) gives the full table's voltages at
    its own nodes and differs between them."""
    _tools("gcc")
    t = mcu.inverse_tables(vmap.vector, 4, 2)
    assert t["s"][-1] == 1.0 and t["pi"][-1] == vd_pi_hi(vmap)
    S, PP = np.meshgrid(t["s"][1:-1], t["pi"], indexing="xy")
    s = np.sign(S) * S**2
    qmax = np.interp(PP, t["pi"], t["qmax"])
    qmin = np.interp(PP, t["pi"], t["qmin"])
    q = np.where(s >= 0, s * qmax, -s * qmin)
    full = mcu.probe(mcu.build_probe(tmp_path / "full", vmap), q, PP)
    coarse = mcu.probe(mcu.build_probe(tmp_path / "coarse", vmap, 4, 2), q, PP)
    np.testing.assert_allclose(coarse[:, 0], full[:, 0], rtol=0, atol=1e-9)
    qd, Pd = mcu.domain_points(vmap, per_cell=3, n_sigma=801)
    between = mcu.probe(mcu.build_probe(tmp_path / "coarse", vmap, 4, 2), qd, Pd)
    assert np.abs(between[:, 0] - mcu.probe(mcu.build_probe(tmp_path / "full", vmap), qd, Pd)[:, 0]).max() > 1e-3


def vd_pi_hi(vmap) -> float:
    from birthsim_models import valve_data
    return float(valve_data.unpack(vmap.vector)["PI"][-1])


def test_bad_stride():
    with pytest.raises(ValueError, match="stride 0 must be an integer from 1 to 400"):
        mcu.inverse_tables(valve_maps.default().vector, 0, 1)


# Table 4 prints stiffness errors to 0.01 %: float32 must not move one by half of that.
TABLE4_ERR_TOL_PCT = 0.005


def test_closed_loop_float64_is_the_host_run(tmp_path):
    """The firmware's float64 controller and compiled-in double table in the host's closed loop give the
    host simulator's run to the bit, every tick of the disturbance run."""
    _tools("gcc", "ld", "objcopy", "nm")
    lib, sc, ref = replay.simulate("disturbance")
    r = replay.closed_loop(mcu.build_closed_loop(tmp_path, valve_maps.default(), "f64"), "disturbance")
    assert r.status == "ok" and r.n == ref.n
    np.testing.assert_array_equal(r.log, ref.log)


def test_closed_loop_float32_table4(tmp_path):
    """float32 arithmetic and table in the loop of the disturbance run: voltages within one DAC step of the
    float64 run's, Table 4's measured stiffness errors within TABLE4_ERR_TOL_PCT."""
    _tools("gcc", "ld", "objcopy", "nm")
    r = replay.closed_loop_study(runs=("disturbance",), folder=tmp_path, options=(("f32", "f32"),))
    e = r["options"][0]["disturbance"]
    assert e["status"] == "ok" and e["ticks"] == 60000
    assert 0 < e["max_dU_V"] < DAC_LSB_V
    assert e["table4_max_derr_pct"] < TABLE4_ERR_TOL_PCT


# ----------------------------------------------------------------------------- the control tick
# The tick carries state from call to call (estimator, integrators, moves): the C libraries' last-bit
# differences (sin, cos, atan2) stay at a few 1e-13 of each output's range over 1,000 calls; 1e-11 is
# 30 times that and far below anything physical (1e-10 V on a 10 V set-point).
TICK_RTOL_RANGE = 1e-11
TICK_VARIANTS = sorted(mcu.VARIANTS)
# float32 tick against float64: the generated functions round at 2^-24, the tracker pose's IKM first
# (the sample's pistons y_m within 0.14 um of float64, 1e-4 of the tracker's 1.4 mm noise); the Kalman
# estimate carries that from tick to tick (est_y within 0.65 um, est_v within 29 um/s) and the
# backstepping multiplies it by its gains, so the voltages differ most in the fast moves (arming, the
# reference step).  Measured (docs/deploy.md): 99 % of the ticks within 1.9 mV (below one 12-bit DAC
# step), the worst 3 of 1,000 on the M7 at 4.7-4.9 mV (M4F: 1.9 mV; the builds differ in their C library's
# float functions; the recorded ticks come from the host library, so they move with its last bits).
# Required: the 99th percentile within one DAC step, every tick within five, the estimate within 1e-3 of the
# tracker's noise (what float32 adds is far below what the sensor adds).  Since the anti-windup
# (models/antiwindup.py) holds the force integrators while the arming move saturates the valves, the worst
# ticks are those where a valve leaves its saturation, on the steep edge of the inverse map: measured 9.36 mV
# (M7) and 9.23 mV (M4F) at tick 53, 3.8 steps (before: 4.88 / 1.90 mV); the 99th percentile 1.94 / 1.22 mV.
TICK_F32_P99_DU_V = DAC_LSB_V
TICK_F32_MAX_DU_V = 5 * DAC_LSB_V
TICK_F32_EST_REL_NOISE = 1e-3


@pytest.fixture(scope="module")
def tick_recording():
    return replay.record_tick()


@pytest.fixture(scope="module")
def tick_firmware(tick_recording, vmap, tmp_path_factory):
    _tools(mcu.CROSS_CC, mcu.CROSS_SIZE, mcu.CROSS_NM, mcu.CROSS_OBJDUMP)
    root = tmp_path_factory.mktemp("mcu_tick")
    return {n: mcu.build_tick(mcu.VARIANTS[n], tick_recording, vmap, root / n) for n in TICK_VARIANTS}


def test_tick_recording(tick_recording):
    """1,000 calls of the host loop: arming, commands, faults on the command channel and back."""
    r = tick_recording
    assert r.calls.shape == (1000, 3 + mcu.L.TICK_IN.size + mcu.L.TICK_CMD.size)
    st = r.expected[:, mcu.L.TICK_OUT.names.index("state")]
    assert len(set(st[np.isfinite(st)].tolist())) >= 3          # WAIT, RUN, SAFE at least
    assert np.any(r.calls[:, 3 + mcu.L.TICK_IN.size] != 0)        # commands in the ticks' cmd vectors


_TICK_RUNS = {}


def _run_tick(fw):
    """run_qemu_tick once per firmware of this module (the replay and the speed test share it)."""
    if fw.elf not in _TICK_RUNS:
        _TICK_RUNS[fw.elf] = mcu.run_qemu_tick(fw)
    return _TICK_RUNS[fw.elf]


def _generated_functions():
    import re
    gen_h = (mcu.GENERATED / "birthsim_gen.h").read_text()
    return set(re.findall(r"^int (birthsim_\w+)\(const casadi_real\*\* arg", gen_h, re.M))


@pytest.mark.parametrize("name", TICK_VARIANTS)
def test_tick_qemu_replay(tick_firmware, tick_recording, name):
    _tools(mcu.QEMU)
    fw = tick_firmware[name]
    callers = mcu.soft_double_callers(fw.elf)
    if name.startswith("m7"):
        assert set(callers) <= {"sinf", "cosf"}, callers     # newlib's float sin/cos (M7 multilib) only
    elif fw.variant.precision == "f32":
        # the generated functions run in float: soft double only in the tick's own (double) bookkeeping
        gen = _generated_functions()
        assert gen and not any(f in gen or f.startswith("casadi_") for f in callers), callers
        assert "birthsim_tick" in callers
    r = _run_tick(fw)
    assert r["returncode"] == 0 and r["end"] == 0, r["tail"]
    c = mcu.compare_tick(r["outputs"], tick_recording.expected)
    assert c["calls"] == 1000 and "state" in c["discrete"] and "cmd_result" in c["discrete"]
    assert c["discrete_equal"] and c["nan_equal"]
    if fw.variant.precision == "f64":
        assert c["max_rel_to_range"] < TICK_RTOL_RANGE
    else:
        assert 0 < c["p99_dU_V"] < TICK_F32_P99_DU_V and c["max_dU_V"] < TICK_F32_MAX_DU_V, c
        names, tr_noise = mcu.L.TICK_OUT.names, tick_recording.sense[mcu.L.SENSE.names.index("tr_noise")]
        est = [names.index(n) for n in ("est_y1", "est_y2", "y1_m", "y2_m")]
        d_est = np.nanmax(np.abs(r["outputs"][:, est] - tick_recording.expected[:, est]))
        assert 0 < d_est < TICK_F32_EST_REL_NOISE * tr_noise, d_est
    assert 0 < r["state"] <= fw.state_buf and 0 < r["stack"][0] < r["stack"][1]


def test_tick_float32_is_faster_on_m4f(tick_firmware):
    """A float32 tick on the single-precision FPU runs fewer instructions than the soft-double float64 one
    (the numbers themselves: make mcu, docs/deploy.md)."""
    _tools(mcu.QEMU)
    n = {v: _run_tick(tick_firmware[v])["insn_per_call"][0] for v in ("m4f-f64", "m4f-f32")}
    assert n["m4f-f32"] < n["m4f-f64"], n


@pytest.mark.parametrize("name", ["m7-f64", "m4f-f32"])
def test_sense_work_arrays_sized_for_its_calls(tick_firmware, name):
    """birthsim_sense.c's work arrays are sized for the generated functions it calls (the kinematics,
    est_accel), not for the library's largest (BIRTHSIM_SZ_W: the plant step, 1.4 MB): every frame of
    birthsim_sense.c is small (GCC's -fstack-usage of the firmware build)."""
    src = (mcu.GENERATED / "birthsim_sense.c").read_text()
    assert "[BIRTHSIM_SZ_" not in src and "birthsim_est_accel_SZ_##" in src
    su = (tick_firmware[name].elf.parent / "birthsim_sense.su").read_text().splitlines()
    frames = {f.split("\t")[0].split(":")[-1]: int(f.split("\t")[1]) for f in su if "\t" in f}
    assert "birthsim_estimate" in frames and max(frames.values()) < 2048, frames


def test_wheel_lists_the_mcu_package():
    """pyproject.toml's packages: every package directory (an __init__.py under the package-dirs), the
    microcontroller builds with it; their C (codegen/mcu/c/) is package data, so a wheel carries it."""
    import fnmatch
    import tomllib
    root = mcu.provenance.REPO
    st = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = set()
    for pkg, d in st["package-dir"].items():
        for init in (root / d).rglob("__init__.py"):
            rel = init.parent.relative_to(root / d).parts
            found.add(".".join((pkg, *rel)))
    assert "birthsim_codegen.mcu" in found and found <= set(st["packages"]), found - set(st["packages"])
    pats = st["package-data"]["birthsim_codegen.mcu"]
    files = [p.name for p in mcu.C_DIR.iterdir() if p.is_file()]
    assert files and all(any(fnmatch.fnmatch(f"c/{f}", pat) for pat in pats) for f in files), files


def test_old_command_line_names_the_new_one():
    """``python -m birthsim_codegen.mcu`` (the generator's package, which imports nothing of the runtime) refuses
    in one line naming ``python -m birthsim.mcu`` and its arguments."""
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-m", "birthsim_codegen.mcu", "--run"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.strip().splitlines() == [p.stderr.strip()] and "python -m birthsim.mcu --run" in p.stderr
