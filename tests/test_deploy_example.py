"""The worked example of docs/deploy.md: a rig driver (examples/rig_driver/my_daq.c, the birthsim_rt_io.h
interface) and the C tick at 1 kHz against the simulated DAQ board (birthsim_rig_tick in-process, the plant and
sensors of python -m birthsim.rig), compiled with its own Makefile and run on the virtual clock."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import birthsim  # noqa: F401  (a stale generated/ is refused before anything is built)
from birthsim.rt import analysis

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "rig_driver"
sys.path.insert(0, str(EXAMPLE))
import analyse  # noqa: E402
from birthsim.rt import protocol, ticklog  # noqa: E402
from birthsim.rt.config import LoopConfig, RigConfig  # noqa: E402
from birthsim.rt.control_loop import ControlLoop  # noqa: E402
from birthsim.rt.rig_io import SimRig  # noqa: E402
from birthsim.rt.rigsim import ForceSchedule  # noqa: E402
from birthsim.rt.timing import VirtualClock  # noqa: E402

# F_ey = +50 N, then both, then F_ex = -50 N, one plateau of 1 s each (rigsim plateaus, scenario 7.2)
FORCES = "plateaus:F=50,period=4,n=1,start=2"
DURATION = 6.5
# different requested stiffnesses per axis, so that the measured ones tell the axes apart
K_SET = {"x": 1500.0, "y": 2500.0}
# eq. (B.1) through the rig's sensors (tracker 1.4 mm RMS at 80 Hz, NOTES 3) on 0.5 s windows: the tolerance of
# tests/test_loop_sim.py and tests/test_rt_analysis.py for the same loop on the same simulated rig
REL = 0.3
# holding the reference at rest: Coulomb friction 15 N / 1500 N/m = 10 mm at worst; as tests/test_loop_sim.py
HOLD = 3e-3


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    out = tmp_path_factory.mktemp("example")
    subprocess.run(["make", "-s", "-C", str(EXAMPLE), f"OUT={out}", f"PYTHON={sys.executable}"], check=True)
    return out / "rig-driver-example"


def export(tmp_path, *sets):
    setup = tmp_path / "setup.bin"
    subprocess.run([sys.executable, str(EXAMPLE / "export_setup.py"), str(setup), "--forces", FORCES,
                    "--duration", str(DURATION), *[a for s in sets for a in ("--set", s)]], check=True,
                   capture_output=True)
    return setup


def run(example, setup, log, duration=DURATION):
    r = subprocess.run([str(example), str(setup), str(duration), str(log)], check=True, capture_output=True,
                       text=True)
    return r.stdout, analyse.read(log)


def test_example_holds_the_reference_and_yields_with_the_requested_stiffness(example, tmp_path):
    setup = export(tmp_path, f"K_clx={K_SET['x']:g}", f"K_cly={K_SET['y']:g}")
    out, d = run(example, setup, tmp_path / "log.csv")
    assert "driver my_daq" in out and f"{int(DURATION * 1000)} ticks" in out, out
    # armed, then running to the end: no fault, no safe state, the board never timed out or went safe
    assert np.all(d["active"] == 0) and np.all(d["state"][d["t"] >= 0.5] == 1), out
    assert np.all(d["rig_flags"][d["t"] >= 0.5] == 0), out
    t, x, y = d["t"], d["x_m"], d["y_m"]
    rest = (t >= 1.0) & (t < 2.0)
    assert abs(x[rest].mean() - d["x_cd"][-1]) < HOLD and abs(y[rest].mean() - d["y_cd"][-1]) < HOLD
    K = {}
    for s in analysis.stiffness(d):
        assert s["K_set"] == pytest.approx(K_SET[s["axis"]]), s      # the schedule the tick ran
        assert s["K"] == pytest.approx(K_SET[s["axis"]], rel=REL), s
        K.setdefault(s["axis"], []).append(s["K"])
    assert sorted(K) == ["x", "y"] and all(len(v) == 2 for v in K.values()), K      # x, xy, y windows
    # the measured stiffnesses follow the requested ones: y stiffer than x by about K_cly / K_clx
    assert np.mean(K["y"]) / np.mean(K["x"]) == pytest.approx(K_SET["y"] / K_SET["x"], rel=REL), K


def test_example_is_deterministic_and_the_setup_reaches_the_tick(example, tmp_path):
    a = run(example, export(tmp_path), tmp_path / "a.csv")[1]
    b = run(example, export(tmp_path), tmp_path / "b.csv")[1]
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    c = run(example, export(tmp_path, "K_clx=3000"), tmp_path / "c.csv")[1]
    assert np.all(c["K_clx"] == 3000.0) and np.all(a["K_clx"] == 1500.0)
    assert not np.array_equal(a["x_m"], c["x_m"])                      # the stiffer x yields less


def test_example_equals_the_python_loop_on_the_in_process_rig_bit_for_bit(example, tmp_path):
    # the same tick, plant and sensors, once through the example's driver and board, once through
    # python -m birthsim.loop's SimRig (rt/rig_io.py) on the virtual clock: the driver interface carries the
    # same sample and set-points, so every value the two logs share is the same double
    forces, duration = "plateaus:F=50,period=2,n=1,start=1", 2.5
    setup = tmp_path / "setup.bin"
    subprocess.run([sys.executable, str(EXAMPLE / "export_setup.py"), str(setup), "--forces", forces,
                    "--duration", str(duration), "--set", "K_cly=2500"], check=True, capture_output=True)
    c = run(example, setup, tmp_path / "c.csv", duration)[1]
    cfg = LoopConfig(K_cly=2500.0)
    rig = SimRig(cfg, birthsim.load(), RigConfig(), ForceSchedule.parse(forces))
    ControlLoop(birthsim.load(), cfg, rig, VirtualClock(), tmp_path / "py", duration, None).run()
    d = ticklog.read(tmp_path / "py")
    assert len(d["t"]) == len(c["t"]) == round(duration * 1000)
    np.testing.assert_allclose(d["t"], c["t"], rtol=0, atol=1e-9)
    assert np.any(c["F_ex"] != 0) and np.any(c["F_ey"] != 0) and np.any(c["state"] == 1)
    for name in ("state", "x_m", "y_m", "x_cd", "y_cd", "K_clx", "K_cly", "F_ex", "F_ey",
                 "U_p1", "U_n1", "U_p2", "U_n2"):
        np.testing.assert_array_equal(d[name], c[name], err_msg=name)
    # the rig's safe flag: the same, but for the sample after the first RUN tick.  On that tick the tick's U is
    # the safe state (tick_out run = 0): birthsim-rt and this example write it as the safe state, the Python loop
    # as a command of 5 V (safe = state != RUN); the valves get 5 V either way (U above)
    first_run = int(np.flatnonzero(c["state"] == 1)[0])
    assert c["U_p1"][first_run] == cfg.u_safe
    assert c["rig_flags"][first_run + 1] == protocol.RIG_SAFE and d["rig_flags"][first_run + 1] == 0
    keep = np.arange(len(c["t"])) != first_run + 1
    np.testing.assert_array_equal(d["rig_flags"][keep], c["rig_flags"][keep])
