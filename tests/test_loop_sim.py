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
from birthsim_models import params as _params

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


# The rendered stiffness's error (%) from the requested 1500 N/m, from the rig's true end-effector position
# (x_c, y_c), on the scenario below: mean and sample SD over the rig's seeds 0-9 (the tracker's and the
# pressure sensors' noise draws), measured with this test's run() and windows:
#     for seed in 0..9: run(lib, base, [f"controller={c}"], [f"seed={seed}"], forces=FORCES, duration=5.0)
# backstepping x 1364.8-1474.7 N/m, y 1404.2-1516.9 N/m; impedance x 1474.5-1614.3 N/m, y 1507.8-1601.9 N/m.
# The noise reaches the true position through the estimate the controller acts on: the bias is the tracker
# noise and the friction the short plateau leaves unsettled (offline, exact sensors: within 2 %).  With the
# force integrators' anti-windup (models/antiwindup.py: the noisy requests clip the valves, 1-11 s of a 60 s
# rig-sensing disturbance run) it moved from +5.15 / +2.77 % (backstepping x / y) and +7.48 / +4.73 %
# (impedance) to the values below.
SPREAD = {("backstepping", "x"): (-4.96, 2.17), ("backstepping", "y"): (-2.71, 2.66),
          ("impedance", "x"): (2.09, 2.56), ("impedance", "y"): (3.17, 2.31)}
N_SD = 4            # a run outside the mean +/- 4 SD of the measured spread is a change, not the noise
FORCES = "steps:1.5=-50,0;3.0=0,0;3.5=0,50;5.0=0,0"


@pytest.mark.parametrize("controller", ["backstepping", "impedance"])
def test_holds_the_reference_and_yields_with_the_requested_stiffness(lib, tmp_path, controller):
    # disturbance-like: F_ex = -50 N on [1.5, 3.0) s, F_ey = +50 N on [3.5, 5.0) s; NOTES 3 sensors (1.4 mm, 80 Hz)
    rep, d, rig = run(lib, tmp_path / controller, [f"controller={controller}"], forces=FORCES, duration=5.0)
    assert rep["faults"] == {} and rep["final_state"] == "stop"      # (the virtual clock: no late tick)
    t = d["t"]
    m = lambda a, b, col: d[col][(t >= a) & (t < b)].mean()          # the rig's true position, not the estimate
    # holds: before the force, within 3 mm of (0.350, -0.005) m (Coulomb friction 15 N / 1500 N/m = 10 mm at worst)
    assert abs(m(0.8, 1.5, "x_c") - 0.350) < 3e-3 and abs(m(0.8, 1.5, "y_c") + 0.005) < 3e-3
    K = {"x": -50.0 / (m(2.2, 3.0, "x_c") - m(0.8, 1.5, "x_c")),
         "y": 50.0 / (m(4.2, 5.0, "y_c") - m(3.0, 3.5, "y_c"))}
    # requested K_clx = K_cly = 1500 N/m (paper s7.2), within the measured spread (SPREAD)
    for axis, k in K.items():
        mean, sd = SPREAD[controller, axis]
        err = 100.0 * (k - 1500.0) / 1500.0
        assert abs(err - mean) <= N_SD * sd, (controller, axis, k, err, mean, sd)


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


# A push onto y1's end stop (issue 23): at (0.32, -0.07) m, F_ex = -50 N drives y1 onto +l1/2 (the stroke fault at
# stroke_margin comes first, then the stop; in SAFE the closed chambers push it off again).
STOP_POSE = ["x_cd=0.32", "y_cd=-0.07"]
STOP_RIG = ["x0=0.32", "y0=-0.07"]
STOP_FORCES = "steps:1.0=-50,0;2.0=0,0"


def end_stop_events(events):
    return [e for e in events if e["event"] == "end_stop"]


def check_end_stop_events(events, pairs: int = 1):
    """Contacts of cylinder 1 at its top stop: begins and ends alternating (one pair per contact, the hysteresis
    of the tick; the last contact may last to the end of the run), at least ``pairs`` begin-end pairs (0 in
    real time, where a late tick can move the contact to the end of the run: at least its begin), with their
    positions and units."""
    ev = end_stop_events(events)
    assert len(ev) >= max(2 * pairs, 1), ev
    want = [(1, "top", "begins"), (1, "top", "ends")] * (len(ev) // 2 + 1)
    assert [(e["cylinder"], e["stop"], e["contact"]) for e in ev] == want[:len(ev)], ev
    p = _params.defaults()
    half, margin = p[_params.INDEX["l1"]] / 2, p[_params.INDEX["ctl_aw_stop_margin"]]
    assert all(e["position"] >= half - margin for e in ev[0::2])
    assert all(e["position"] < half - margin for e in ev[1::2])
    t = [e["t"] for e in ev]
    assert t == sorted(t)                    # an end: off the stop by stop_hysteresis
    assert all(e["units"]["position"] == "m" and e["units"]["cylinder"] == "-" for e in ev)
    assert not ticklog.missing_units(ev)


def test_end_stop_contact_is_an_event_and_status_reads_the_force(lib, tmp_path):
    cfg = override(LoopConfig(), STOP_POSE)
    rig = SimRig(cfg, lib, override(RigConfig(), STOP_RIG), ForceSchedule.parse(STOP_FORCES))
    loop = ControlLoop(lib, cfg, rig, VirtualClock(), tmp_path / "l", 3.0, None)
    loop.run()
    events = ticklog.read_events(tmp_path / "l")
    check_end_stop_events(events)
    assert 1.0 < end_stop_events(events)[0]["t"]      # the push (the rig's clock is the loop's here)
    # the force readout of status: the observer's F_hat of the last tick, null where it is not finite
    st = loop._cmd_status({}, 3.0, 3000)
    for n in ("F_hat_x", "F_hat_y"):
        v = float(loop.ctick.get(n))
        assert st[n] == (v if np.isfinite(v) else None)


def test_status_force_readout_follows_a_push(lib, tmp_path):
    """In RUN under a steady push, status's F_hat is the observer's estimate of it (N, Cartesian)."""
    cfg = override(LoopConfig(), [])
    rig = SimRig(cfg, lib, RigConfig(), ForceSchedule.parse("steps:0.6=-20,10"))
    loop = ControlLoop(lib, cfg, rig, VirtualClock(), tmp_path / "l", 1.2, None)
    loop.run()
    st = loop._cmd_status({}, 1.2, 1200)
    assert st["F_hat_x"] is not None and st["F_hat_y"] is not None
    # within the noise the rig's sensing puts on F_hat (docs/findings.md: 5.6-12.5 N RMS under rig sensing)
    assert abs(st["F_hat_x"] + 20.0) < 40.0 and abs(st["F_hat_y"] - 10.0) < 40.0
    units = ticklog.event_units(st)
    assert units["F_hat_x"] == units["F_hat_y"] == "N"
