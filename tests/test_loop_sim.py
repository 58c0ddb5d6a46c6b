"""The loop against the in-process simulated rig on the virtual clock: fast and reproducible.

The same code path as the real-time loop (estimator, watchdog, controller through
ctypes, log), with ``SimRig`` in place of UDP and simulated time in place of sleeps.
"""
import logging

import numpy as np
import pytest

import birthsim
from birthsim.errors import InfeasibleGainsError, WorkspaceError
from birthsim.rt import ticklog
from birthsim.rt.config import LoopConfig, RigConfig, override
from birthsim.rt.control_loop import ControlLoop
from birthsim.rt.rig_io import SimRig
from birthsim.rt.rigsim import ForceSchedule
from birthsim.rt.timing import VirtualClock

logging.getLogger("birthsim").setLevel(logging.WARNING)

# columns that measure the machine, not the run
TIMING = {"compute", "busy"}


@pytest.fixture(scope="module")
def lib():
    return birthsim.load()


def run(lib, base, loop_set=(), rig_set=(), forces="none", duration=2.0):
    cfg = override(LoopConfig(), list(loop_set))
    rig = SimRig(cfg, lib, override(RigConfig(), list(rig_set)), ForceSchedule.parse(forces))
    rep = ControlLoop(lib, cfg, rig, VirtualClock(), base, duration, None).run()
    return rep, ticklog.read(base), rig


def test_same_seed_gives_a_bit_identical_run(lib, tmp_path):
    a = run(lib, tmp_path / "a", rig_set=["seed=5"], forces="steps:0.5=-20,10", duration=1.0)[1]
    b = run(lib, tmp_path / "b", rig_set=["seed=5"], forces="steps:0.5=-20,10", duration=1.0)[1]
    c = run(lib, tmp_path / "c", rig_set=["seed=6"], forces="steps:0.5=-20,10", duration=1.0)[1]
    for name in a:
        if name not in TIMING:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert not np.array_equal(a["x_m"], c["x_m"])      # the seed reaches the sensor models


def _cartesian(lib, d, every=10):
    q = np.c_[d["y1"], d["y2"]][::every]
    return d["t"][::every], np.array([lib.fkm(q=qq) for qq in q])


@pytest.mark.parametrize("controller", ["backstepping", "impedance"])
def test_holds_the_reference_and_yields_with_the_requested_stiffness(lib, tmp_path, controller):
    # disturbance-like: F_ex = -50 N on [1.5, 3.0) s, F_ey = +50 N on [3.5, 5.0) s; NOTES 3 sensors (1.4 mm, 80 Hz)
    rep, d, rig = run(lib, tmp_path / controller, [f"controller={controller}"],
                      forces="steps:1.5=-50,0;3.0=0,0;3.5=0,50;5.0=0,0", duration=5.0)
    assert rep["faults"] == {} and rep["final_state"] == "stop"
    t, pos = _cartesian(lib, d)
    m = lambda a, b, i: pos[(t >= a) & (t < b), i].mean()
    # holds: before the force, within 3 mm of (0.350, -0.005) m (Coulomb friction 15 N / 1500 N/m = 10 mm at worst)
    assert abs(m(0.8, 1.5, 0) - 0.350) < 3e-3 and abs(m(0.8, 1.5, 1) + 0.005) < 3e-3
    Kx = -50.0 / (m(2.2, 3.0, 0) - m(0.8, 1.5, 0))
    Ky = 50.0 / (m(4.2, 5.0, 1) - m(3.0, 3.5, 1))
    # requested K_clx = K_cly = 1500 N/m (paper s7.2).  Tolerance 30 %: the tracker noise
    # (1.4 mm RMS, NOTES 3) through the estimator and the friction the plateau's short
    # window leaves unsettled; offline (exact sensors) both controllers are within 2 %.
    assert Kx == pytest.approx(1500, rel=0.3) and Ky == pytest.approx(1500, rel=0.3), (controller, Kx, Ky)


def test_infeasible_start_is_refused(lib):
    cfg = override(LoopConfig(), ["B_cl2=50"])          # B_cl2 >= 2 sqrt(M (K_cl2 - M)) = 110 N s/m violated
    rig = SimRig(cfg, lib, RigConfig(), ForceSchedule.parse("none"))
    with pytest.raises(InfeasibleGainsError, match="eq. \\(64\\)"):
        ControlLoop(lib, cfg, rig, VirtualClock())
    with pytest.raises(WorkspaceError):
        ControlLoop(lib, override(LoopConfig(), ["x_cd=0.9"]), rig, VirtualClock())


def test_voltages_stay_within_0_10_and_safe_before_arming(lib, tmp_path):
    rep, d, _ = run(lib, tmp_path / "u", duration=0.5)
    U = np.c_[d["U_p1"], d["U_n1"], d["U_p2"], d["U_n2"]]
    assert U.min() >= 0.0 and U.max() <= 10.0
    waiting = d["state"] == 0
    assert waiting.any() and np.all(U[waiting] == 5.0)
