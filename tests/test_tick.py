"""The control tick in C (codegen/c/birthsim_tick.c): the same loop as the Python one it replaced, and
each rule of the watchdog, the supervisor, the commands, the moves and the integrators on its own.

- equivalence: the loop on the in-process simulated rig (virtual clock) gives, on three
  scenarios (commands, refusals, repeated faults and re-arming), the outputs, events and
  replies that the loop implemented in Python recorded (tests/data/tick_reference.npz,
  written by tests/data/tick_reference.py at commit d440e78);
- the path checks of the tick word their refusals as workspace.py and feasibility.py do, on
  random targets and schedules;
- every fault kind raised (with the numbers of its message) and cleared; reset, auto_recover,
  arm_after; integrator catch-up after missed ticks; clamps; a non-finite controller output;
- the moves are C^3 (central differences of the joint reference);
- the C source: strict C99, no symbol beyond libm and the library's own.
"""
import importlib.util
import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import birthsim
from birthsim.errors import InfeasibleGainsError, WorkspaceError
from birthsim.feasibility import check as check_gains
from birthsim.rt import protocol, ticklog
from birthsim.rt.config import LoopConfig, override
from birthsim.rt.safety import BIT, KINDS, RUN, SAFE, STOP, WAIT
from birthsim.rt.tick import CTick, check_message
from birthsim.workspace import check_cartesian
from birthsim_models import layout as L
from birthsim_models import params

DATA = Path(__file__).parent / "data"
GENERATED = Path(__file__).parent.parent / "generated"
P_ATM = 1e5


@pytest.fixture(scope="module")
def lib():
    return birthsim.load()


def _reference_module():
    spec = importlib.util.spec_from_file_location("tick_reference", DATA / "tick_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


REF = _reference_module()


# --------------------------------------------------------------------------- the same loop as before
@pytest.mark.parametrize("scenario", list(REF.SCENARIOS))
def test_the_loop_gives_what_the_python_loop_recorded(lib, tmp_path, scenario):
    ref = np.load(DATA / "tick_reference.npz")
    meta = json.loads(str(ref["__meta__"]))[scenario]
    cols, events, replies = REF.run(scenario, lib, tmp_path)
    for c in REF.DISCRETE:
        np.testing.assert_array_equal(cols[c], ref[f"{scenario}/{c}"], err_msg=c)
    for c in REF.SIGNALS:                 # bit-identical on the machine that recorded them; libm may differ elsewhere
        np.testing.assert_allclose(cols[c], ref[f"{scenario}/{c}"], rtol=1e-9, atol=1e-12, err_msg=c)
    assert [REF.as_recorded(r) for r in json.loads(json.dumps(replies, default=float))] == meta["replies"]
    got = json.loads(json.dumps(events, default=float))
    assert not ticklog.missing_units(got)                 # every number of every event says its unit
    assert [(e["event"], e.get("kind"), e.get("k")) for e in got] == \
        [(e["event"], e.get("kind"), e.get("k")) for e in meta["events"]]
    for e, r in zip(got, meta["events"], strict=True):
        reply = REF.as_recorded(e["reply"]) if "reply" in e else None
        assert e.get("cause") == r.get("cause") and e.get("why") == r.get("why") and reply == r.get("reply")
    assert len(meta["events"]) > 5 and len(meta["replies"]) == len(REF.SCENARIOS[scenario][3])


# --------------------------------------------------------------------------- a tick driven by hand
class Rig:
    """Feeds a CTick with synthetic samples: the chambers at rest, the tracker at a pose, one sample a tick."""

    def __init__(self, lib, sets=(), p=None):
        self.cfg = override(LoopConfig(), list(sets))
        self.p = params.defaults() if p is None else p
        self.ct = CTick(lib, self.cfg, self.p)
        self.lib = lib
        self.k = -1
        self.seq = 0
        self.pose = np.array([self.cfg.x_cd, self.cfg.y_cd])
        ps = self.cfg.pressure
        self.volts = np.full(4, ps.v_zero + ps.v_span * (3e5 - P_ATM) / ps.span_pa)   # 3 bar abs

    def tick(self, steps=1, sample=True, cmd=None, **fields):
        """One tick ``steps`` periods after the last; fields override the sample's (tick_in names)."""
        self.k += steps
        T = self.cfg.period
        now = self.k * T
        self.seq += 1
        I, inp = L.TICK_IN, self.ct.inp
        inp[:] = 0.0
        inp[I[("k", "t", "now")]] = (self.k, self.k * T, now)
        if sample:
            inp[I["new_sample"]] = 1.0
            inp[I[("t_rx", "seq", "t_rig")]] = (now, self.seq, now)
            inp[I["volts"]] = self.volts
            inp[I["pose"]] = self.pose
            inp[I[("tracker_age", "tracker_seq", "age_bound", "rig_flags")]] = (0.005, self.seq, 0.001, 0)
        for name, v in fields.items():
            inp[I[name]] = v
        self.ct.cmd[:] = 0.0
        if cmd is not None:
            kind, values = cmd
            self.ct.cmd[L.TICK_CMD["kind"]] = L.TICK_COMMANDS.index(kind)
            given = 0
            for n, v in values.items():
                self.ct.cmd[L.TICK_CMD[n]] = v
                given |= 1 << (L.TICK_CMD[n] - L.TICK_CMD["values"].start)
            self.ct.cmd[L.TICK_CMD["given"]] = given
        bits = self.ct.tick()
        assert bits == int(self.ct.get("active"))
        return self.ct

    def events(self, typ):
        E = L.TICK_EVENT
        return [row for row in self.ct.events[:self.ct.n_events()]
                if L.TICK_EVENT_TYPES[int(row[E["type"]])] == typ]

    def run_until(self, state, ticks=400, **kw):
        for _ in range(ticks):
            if int(self.tick(**kw).get("state")) == state:
                return
        raise AssertionError(f"state {state} not reached in {ticks} ticks")

    def fault(self, kind):
        return self.ct.get("faults").reshape(len(KINDS), -1)[KINDS.index(kind)]


def _armed(lib, sets=(), p=None):
    rig = Rig(lib, ["arm_after=0.01", "arm_samples=10", "auto_recover=0.01", *sets], p)   # 11 datagrams: time decides
    rig.run_until(RUN)
    for _ in range(20):
        rig.tick()
    while rig.ct.get("moving") == 1:            # the arming move ends
        rig.tick()
    assert int(rig.ct.get("state")) == RUN and rig.ct.get("run") == 1
    return rig


def _stroke_pose(lib, p):
    l1 = p[params.INDEX["l1"]]
    q = np.array([l1 / 2 - 1e-3, 0.1])
    return np.asarray(lib.fkm(q=q, p=p), float)


# kind -> (sample fields while the fault lasts, ticks it lasts)
CONDITIONS = {
    "timeout": ({"sample": False}, 30),
    "packet": ({"n_pkt_err": 1}, 1),
    "delayed": ({"age_bound": 0.03}, 3),
    "tracker_stale": ({"tracker_age": 0.06}, 3),
    "nan": ({"V_n1": math.nan}, 3),
    "sensor_range": ({"V_p2": 4.7}, 3),
    "pressure": ({"V_n2": 4.4}, 3),
    "workspace": ({"x_m": 1.5e308, "y_m": 1.5e308}, 3),     # finite, but the IKM's distance overflows
    "rig": ({"rig_flags": protocol.RIG_INTERLOCK}, 3),
}


@pytest.mark.parametrize("kind", [*CONDITIONS, "stroke"])
def test_each_watchdog_fault_is_raised_with_its_numbers_and_cleared(lib, kind):
    rig = _armed(lib)
    c = rig.cfg
    seen, rising = 0, 0
    if kind == "stroke":                      # the estimate follows the pose to the stroke's end
        rig.pose = _stroke_pose(lib, rig.p)
        for _ in range(400):
            out = rig.tick()
            seen, rising = seen | int(out.get("active")), rising | int(out.get("rising"))
            if seen & BIT["stroke"]:
                break
        fields, ticks = {}, 0
    else:
        fields, ticks = CONDITIONS[kind]
    for _ in range(ticks):
        out = rig.tick(**fields)
        seen, rising = seen | int(out.get("active")), rising | int(out.get("rising"))
    assert seen & BIT[kind] and rising & BIT[kind], (kind, seen, rising)
    assert int(rig.ct.get("state")) == SAFE and int(rig.ct.get("latched")) & BIT[kind]
    assert rig.ct.get("run") == 0 and np.all(rig.ct.get("U") == c.u_safe)
    variant, index, value, bound = rig.fault(kind)
    expect = {"timeout": lambda: value > bound == c.sensor_timeout,
              "delayed": lambda: (value, bound) == (0.03, c.packet_age_max),
              "tracker_stale": lambda: value > bound == c.tracker_timeout,
              "nan": lambda: variant == 0,
              "sensor_range": lambda: (index, value, bound) == (2, 4.7, c.pressure.v_valid_hi),
              "pressure": lambda: index == 3 and value > bound == c.p_max,
              "workspace": lambda: variant == 0 and (value, bound) == (1.5e308, 1.5e308),
              "rig": lambda: int(value) == protocol.RIG_INTERLOCK,
              "stroke": lambda: index == 0 and bound == pytest.approx(rig.p[params.INDEX["l1"]] / 2 - c.stroke_margin)
                        and abs(value) > bound,
              "packet": lambda: variant == 0}
    assert expect[kind](), (kind, variant, index, value, bound)
    rig.pose = np.array([c.x_cd, c.y_cd])
    rig.run_until(RUN, ticks=2000)            # cleared, then re-armed by auto_recover
    assert not int(rig.ct.get("active")) and rig.events("arm")


def test_a_packet_fault_is_held_packet_fault_hold_after_the_last_datagram(lib):
    rig = _armed(lib)
    rig.tick(n_pkt_err=2)
    assert rig.ct.get("pkt_new_cause") == 1 and int(rig.ct.get("rising")) & BIT["packet"]
    held = 1
    while int(rig.tick().get("active")) & BIT["packet"]:
        held += 1
    assert held == round(rig.cfg.packet_fault_hold / rig.cfg.period)
    rig.tick(n_pkt_err=1)
    assert rig.ct.get("pkt_new_cause") == 1                   # a new episode


def test_internal_and_operator_faults_latch_and_reset_rearms(lib):
    rig = _armed(lib)
    rig.ct.fault("internal", rig.k * rig.cfg.period)
    assert int(rig.ct.get("state")) == SAFE and int(rig.ct.get("rising")) == BIT["internal"]
    rig.run_until(RUN)                                         # auto_recover
    rig.tick(cmd=("safe", {}))
    assert rig.ct.get("cmd_result") == L.TICK_RESULTS.index("safe_latched")
    assert int(rig.ct.get("state")) == SAFE and int(rig.ct.get("latched")) == BIT["operator"]
    for _ in range(100):                                       # auto_recover never clears the operator's safe
        assert int(rig.tick().get("state")) == SAFE
    rig.tick(cmd=("reset", {}))
    assert rig.ct.get("cmd_result") == L.TICK_RESULTS.index("reset_done")
    st = rig.events("state")
    assert int(st[0][L.TICK_EVENT["b"]]) == WAIT and L.TICK_WHY[int(st[0][L.TICK_EVENT["why"]])] == "reset"
    n = 0
    while int(rig.tick().get("state")) != RUN:
        n += 1
    assert n == pytest.approx(rig.cfg.arm_after / rig.cfg.period, abs=1)   # arm_after of healthy data


def test_reset_is_refused_while_a_fault_is_active_and_latching_without_auto_recover(lib):
    rig = Rig(lib, ["auto_recover=0"])
    rig.run_until(RUN)
    rig.tick(V_p1=4.7)
    rig.tick(V_p1=4.7, cmd=("reset", {}))
    assert rig.ct.get("cmd_result") == L.TICK_RESULTS.index("reset_active")
    assert int(rig.ct.get("cmd_value")) & BIT["sensor_range"]
    for _ in range(200):
        assert int(rig.tick().get("state")) == SAFE           # latched
    rig.tick(cmd=("reset", {}))
    rig.run_until(RUN)
    rig.tick(cmd=("reset", {}))
    assert rig.ct.get("cmd_result") == L.TICK_RESULTS.index("reset_running")
    rig.ct.cmd[:] = 0.0
    assert rig.ct.stop() == RUN and rig.ct.command(0.0) == L.TICK_RESULTS.index("ok")
    rig.ct.cmd[L.TICK_CMD["kind"]] = L.TICK_COMMANDS.index("reset")
    assert rig.ct.command(0.0) == L.TICK_RESULTS.index("reset_stopping") and int(rig.ct.get("state")) == STOP


def test_a_fault_in_wait_delays_the_arming_without_latching(lib):
    rig = Rig(lib, ["arm_after=0.02", "arm_samples=20"])     # 21 datagrams in 0.02 s: the time decides
    for _ in range(10):
        rig.tick(V_p1=4.7)
    assert int(rig.ct.get("state")) == WAIT and not int(rig.ct.get("latched"))
    n = 0
    while int(rig.tick().get("state")) != RUN:
        n += 1
    assert n == 20                                              # arm_after counted from the healthy tick


def test_without_data_the_loop_never_arms_and_times_out(lib):
    rig = Rig(lib)
    rising, called = 0, 0
    for _ in range(300):
        out = rig.tick(sample=False)
        rising |= int(out.get("rising"))
        called |= int(out.get("ctl_called"))
        assert int(out.get("state")) == WAIT and out.get("run") == 0 and np.all(out.get("U") == rig.cfg.u_safe)
    assert rising == BIT["timeout"] and not called
    variant, _, value, bound = rig.fault("timeout")
    assert variant == 1 and value > bound == rig.cfg.sensor_timeout         # "none since the loop started"
    assert not rig.events("arm") and not int(rig.ct.get("latched"))
    rig.run_until(RUN)                                                      # data at last: it arms
    assert rig.events("arm")


def test_arming_counts_the_datagrams_that_arrived(lib):
    rig = Rig(lib, ["arm_after=0.005", "arm_samples=20"])   # one datagram every third tick: the count decides
    n = 0
    while True:
        out = rig.tick(sample=rig.k % 3 == 2)
        n += rig.k % 3 == 0
        if int(out.get("state")) == RUN:
            break
    E = L.TICK_EVENT
    st = rig.events("state")[0]
    assert n == 20 and rig.k % 3 == 0 and st[E["value"]] == 20    # on the tick of the 20th datagram in a row
    rig2 = Rig(lib, ["arm_after=0.005", "arm_samples=20"])
    for i in range(100):                                        # a fault every 15th datagram: never 20 in a row
        out = rig2.tick(**({"V_p1": 4.7} if i % 15 == 14 else {}))
        assert int(out.get("state")) == WAIT


def test_integrators_catch_up_over_missed_ticks(lib):
    rig = _armed(lib)
    for steps in (1, 3, 7):
        xi0 = rig.ct.get("xi").copy()
        out = rig.tick(steps=steps)
        assert out.get("run") == 1
        np.testing.assert_array_equal(out.get("xi"), xi0 + rig.cfg.period * steps * out.get("xi_dot"))
        assert np.any(out.get("xi_dot") != 0)


def test_voltages_are_clamped_and_safe_when_not_running(lib):
    rig = Rig(lib, ["u_min=4.5", "u_max=5.5", "u_safe=5.0"])
    Us = []
    for _ in range(300):
        out = rig.tick()
        Us.append(out.get("U").copy())
        if out.get("run") == 0:
            assert np.all(out.get("U") == 5.0)
    Us = np.array(Us)
    assert np.all((Us >= 4.5) & (Us <= 5.5)) and np.any((Us == 4.5) | (Us == 5.5))


def test_a_non_finite_controller_output_is_a_controller_fault(lib):
    rig = _armed(lib)
    p = rig.ct.p                                # the tick's own copy
    p[params.INDEX["ctl_v_sgn"]] = math.nan     # the controller's friction smoothing alone: its xi_dot goes NaN
    out = rig.tick()
    assert int(out.get("rising")) == BIT["controller"] and int(out.get("state")) == SAFE
    assert out.get("ctl_called") == 1 and out.get("run") == 0 and np.all(out.get("U") == rig.cfg.u_safe)
    assert np.all(np.isfinite(rig.fault("controller")))          # the four voltages of the message
    assert not np.all(np.isfinite(out.get("xi_dot")))


def test_a_failed_arming_is_a_workspace_fault_with_the_reason(lib):
    rig = Rig(lib, ["K_clx=0"])                   # the schedule is checked along the arming move: eq. (64) fails
    for _ in range(200):
        rig.tick()
        if int(rig.ct.get("active")) & BIT["workspace"]:
            break
    arm = rig.ct.get("arm_chk")
    assert L.TICK_CHECKS[int(arm[L.TICK_CHECK["code"]])] == "eq64"
    assert rig.fault("workspace")[0] == 1 and int(rig.ct.get("state")) == SAFE
    msg = check_message("arming move", arm, rig.ct.get("sched"), "backstepping")
    assert msg.startswith("arming move: K_cl") and "violates eq. (64)" in msg and "bound" in msg


# --------------------------------------------------------------------------- the path checks
def _python_message(lib, p, points, sched, what, controller="backstepping"):
    try:
        for pt in points:
            q = check_cartesian(lib, pt, p, what=what)
            check_gains(lib, q, sched, p, what=what, controller=controller)
    except WorkspaceError as exc:                  # a move names the first failing point along its path as such
        where = "" if what == "set" else "the first failing point along the path, "
        msg = str(exc)
        for head in (f"{what} (x_c, y_c)", f"{what}: (x_c, y_c)"):
            if msg.startswith(head):
                return f"{what}: {where}(x_c, y_c)" + msg[len(head):]
        return msg
    except InfeasibleGainsError as exc:
        return str(exc)
    return None


@pytest.mark.parametrize("controller", ["backstepping", "backstepping_full"])
def test_set_and_ref_are_checked_as_workspace_and_feasibility_check(lib, controller):
    rng = np.random.default_rng(3)
    rig = Rig(lib, [f"controller={controller}"])
    rig.tick()
    target = np.array([rig.cfg.x_cd, rig.cfg.y_cd])
    base = rig.ct.get("sched").copy()
    n_refused = 0
    for i in range(40):
        sched = base * rng.uniform(0.0, 3.0, base.size) if i % 2 else base.copy()
        sched[L.SCHED["K_clxy"]] = rng.choice([0.0, 0.0, 50.0]) if i % 2 else 0.0
        if i % 5 == 1:
            sched[L.SCHED["B_cl1"]] = -1.0
        ct = rig.ct
        ct.cmd[:] = 0.0
        ct.cmd[L.TICK_CMD["kind"]] = L.TICK_COMMANDS.index("set")
        ct.cmd[L.TICK_CMD["sched"]] = sched
        ct.cmd[L.TICK_CMD["given"]] = (1 << L.SCHED.size) - 1
        ct.command(0.0)
        want = _python_message(lib, rig.p, [target], sched, "set", controller)
        res = L.TICK_RESULTS[int(ct.get("cmd_result"))]
        got = check_message("set", ct.get("cmd_chk"), sched, controller) if res == "check" else None
        assert got == want, (sched, got, want)
        n_refused += want is not None
        if want is None:                                     # accepted: back to the base schedule
            ct.cmd[L.TICK_CMD["sched"]] = base
            ct.command(0.0)
        pos = target + rng.uniform(-0.15, 0.15, 2)
        ct.cmd[:] = 0.0
        ct.cmd[L.TICK_CMD["kind"]] = L.TICK_COMMANDS.index("ref")
        ct.cmd[L.TICK_CMD[("x", "y")]] = pos
        ct.cmd[L.TICK_CMD["given"]] = 0b11 << L.SCHED.size
        ct.command(0.0)
        res = L.TICK_RESULTS[int(ct.get("cmd_result"))]
        want = _python_message(lib, rig.p, [target + (pos - target) * s for s in np.linspace(0, 1, 11)], base, "ref",
                               controller)
        got = check_message("ref", ct.get("cmd_chk"), base, controller) if res == "check" else None
        assert got == want, (pos, got, want)
        n_refused += want is not None
        if res == "ok":                                      # back, and the move is over by the next check
            rig.ct = CTick(lib, rig.cfg, rig.p)
    assert 10 < n_refused < 70                               # both outcomes were tried


# --------------------------------------------------------------------------- moves
def test_a_reference_move_is_c3_and_ends_at_its_target(lib):
    rig = _armed(lib)
    rig.tick(cmd=("ref", {"x": 0.36, "K_pneud1": 5000.0, "duration": 0.3}))
    assert rig.ct.get("cmd_result") == L.TICK_RESULTS.index("ok") and rig.ct.get("cmd_duration") == 0.5
    refs, pos = [], []
    for _ in range(520):
        out = rig.tick()
        refs.append(out.get("ref").copy())
        pos.append(out.get("pos_d").copy())
    R, T = np.array(refs), rig.cfg.period
    for cyl in ("cyl1", "cyl2"):
        y, v, a, j = (R[:, L.REF[cyl].start + i] for i in range(4))
        # central differences: O(T^2) inside; at both ends the snap jumps (C^3, not C^4), an O(T) error there
        for f, df, tol in ((y, v, 1e-4), (v, a, 1e-3), (a, j, 2e-2)):
            fd = (f[2:] - f[:-2]) / (2 * T)
            scale = np.max(np.abs(df)) + 1e-12
            assert np.max(np.abs(fd - df[1:-1])) < tol * scale
        assert abs(v[-1]) == 0 and abs(v[0]) < 1e-3 * np.max(np.abs(v))
    np.testing.assert_allclose(pos[-1], [0.36, rig.cfg.y_cd], atol=1e-15)
    assert R[-1, L.REF["K_pneud1"]] == pytest.approx(5000.0) and R[-1, L.REF["dK_pneud1"]] == 0


# --------------------------------------------------------------------------- the C source
def test_the_tick_is_strict_c99_and_needs_nothing_but_libm(tmp_path):
    cc = shutil.which(os.environ.get("CC", "gcc"))
    if cc is None:
        if os.environ.get("CI"):
            pytest.fail("no C compiler")
        pytest.skip("no C compiler")
    obj = tmp_path / "tick.o"
    subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wvla", "-Wshadow",
                    "-Wno-unused-parameter", "-I", str(GENERATED), "-c", str(GENERATED / "birthsim_tick.c"),
                    "-o", str(obj)], check=True)
    nm = subprocess.run(["nm", "-u", str(obj)], check=True, capture_output=True, text=True).stdout
    undefined = {line.split()[-1] for line in nm.splitlines() if line.strip() and "_GLOBAL_OFFSET_TABLE_" not in line}
    libm = {"sqrt", "fma", "pow", "fabs", "fmin", "fmax", "memcpy", "memset"}
    assert {s for s in undefined if not s.startswith("birthsim_")} <= libm, undefined
    src = (GENERATED / "birthsim_tick.c").read_text()
    assert not re.search(r"\b(malloc|free|printf|fopen|long double|static\s+(double|int|unsigned)\s+\w+\s*[;=\[])",
                         src.replace("static const", "")), "allocation, I/O or mutable static state"


# --------------------------------------------------------------------------- the shell around the tick
def test_an_exception_in_the_shell_is_an_internal_fault_and_the_loop_goes_on(lib, tmp_path):
    from birthsim.rt import ticklog
    from birthsim.rt.config import RigConfig
    from birthsim.rt.control_loop import ControlLoop
    from birthsim.rt.rig_io import SimRig
    from birthsim.rt.rigsim import ForceSchedule
    from birthsim.rt.timing import VirtualClock

    class Flaky(SimRig):
        def read(self, now):
            if abs(now - 0.3) < 0.5e-3:
                raise RuntimeError("the board did not answer")
            return super().read(now)

    cfg = override(LoopConfig(), ["auto_recover=0.1"])
    rig = Flaky(cfg, lib, RigConfig(), ForceSchedule.parse("none"))
    rep = ControlLoop(lib, cfg, rig, VirtualClock(), tmp_path / "flaky", 0.6, None).run()
    assert rep["faults"] == {"internal": 1} and rep["final_state"] == "stop"
    ev = [e for e in ticklog.read_events(tmp_path / "flaky") if e.get("event") in ("fault", "state")]
    fault = next(e for e in ev if e["event"] == "fault")
    assert fault["kind"] == "internal" and fault["cause"] == "RuntimeError: the board did not answer"
    assert any(e["event"] == "state" and e["why"].startswith("internal: RuntimeError") for e in ev)
    assert any(e["event"] == "state" and e["why"].startswith("auto-recover") for e in ev)
    log = ticklog.read(tmp_path / "flaky")
    assert log["state"][-1] == RUN
