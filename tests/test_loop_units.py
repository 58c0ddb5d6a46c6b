"""Pieces of the real-time layer on their own: timing, forces, log, the rig's guard (the tick: test_tick.py)."""
import json
import math

import numpy as np
import pytest

from birthsim.rt import protocol, ticklog
from birthsim.rt.config import ConfigError, LoopConfig, PressureSensor, RigConfig, check_rig, override
from birthsim.rt.rigsim import ForceError, ForceSchedule
from birthsim.rt.safety import RigGuard
from birthsim.rt.timing import Stat, Ticker, VirtualClock


# --------------------------------------------------------------------------- timing
def test_ticker_keeps_absolute_deadlines_without_drift():
    clk = VirtualClock(100.0)
    tk = Ticker(1e-3, clk)
    tk.start()
    for _ in range(10_000):
        k, d, late = tk.next()
        clk.advance(0.3e-3)                       # work shorter than a period
    assert k == 9_999 and d == pytest.approx(100.0 + 9_999e-3, abs=1e-9)   # no drift
    assert tk.overruns == 0 and tk.missed == 0


def test_ticker_counts_overruns_and_never_bursts():
    clk = VirtualClock()
    tk = Ticker(1e-3, clk)
    tk.start()
    starts = []
    for i in range(20):
        k, d, late = tk.next()
        starts.append((k, clk.now()))
        clk.advance(5.2e-3 if i == 5 else 0.1e-3)   # one stall of 5.2 periods
    ks = [k for k, _ in starts]
    assert tk.overruns == 1 and tk.missed == 5      # deadlines 6..10 skipped
    assert ks[6] == 11                              # the next tick is the next future deadline
    gaps = np.diff([t for _, t in starts])
    assert np.all(gaps >= 1e-3 - 1e-12)             # never two ticks closer than a period: no burst


def test_ticker_starts_at_once_when_only_slightly_late():
    clk = VirtualClock()
    tk = Ticker(1e-3, clk)
    tk.start()
    tk.next()
    clk.advance(1.2e-3)                           # 0.2 periods past the next deadline
    k, d, late = tk.next()
    assert k == 1 and late == pytest.approx(0.2e-3) and tk.overruns == 1 and tk.missed == 0


def test_stat_percentiles_within_one_bin():
    s = Stat()
    x = np.random.default_rng(1).uniform(0, 1e-3, 20_000)
    for v in x:
        s.add(float(v))
    for q in (50, 90, 99):
        assert s.percentile(q) == pytest.approx(np.percentile(x, q), abs=2 * Stat.BIN)
    assert s.max == x.max()


# --------------------------------------------------------------------------- forces
def test_plateaus_give_y_only_both_x_only_then_rest():
    f = ForceSchedule.parse("plateaus:F=50,period=4,n=2,start=1,ramp=0.05")
    # NOTES 5: F_ex < 0, F_ey > 0; per period: y-only, both, x-only, rest
    assert f(1.5) == pytest.approx((0.0, 50.0))
    assert f(2.5) == pytest.approx((-50.0, 50.0))
    assert f(3.5) == pytest.approx((-50.0, 0.0))
    assert f(4.5) == pytest.approx((0.0, 0.0))
    assert f(7.5) == pytest.approx((-50.0, 0.0))          # second period
    assert f(9.5) == pytest.approx((0.0, 0.0))            # after the last one


def test_force_specs():
    assert ForceSchedule.parse("const:-10,5")(1.0) == pytest.approx((-10, 5))
    s = ForceSchedule.parse("steps:1=-50,0;2=0,30;ramp=0.1")
    assert s(0.5) == (0, 0) and s(1.5) == pytest.approx((-50, 0)) and s(2.5) == pytest.approx((0, 30))
    assert 0 > s(1.05)[0] > -50                            # ramped, not a step
    for bad in ("wave:1", "const:1", "plateaus:G=3", "steps:x=1,2"):
        with pytest.raises(ForceError):
            ForceSchedule.parse(bad)


# --------------------------------------------------------------------------- config
@pytest.mark.parametrize("bad, message", [
    (["K_clz=1"], "--set: unknown key 'K_clz' in [loop]; known: B_cl1, B_cl2, K_clx,"),
    (["K_clx=abc"], "--set: K_clx = 'abc' is not a number (N/m)"),
    (["pressure=1"], "--set: pressure = 1 is not a table"),
    (["pressure.nope=1"], "--set: unknown key 'nope' in [pressure]; known: accuracy,"),
    (["K_clx"], "--set 'K_clx': expected key=value"),
    (["K_clx=nan"], "--set: K_clx = nan is not finite"),
    (["rt_priority=5.5"], "--set: rt_priority = 5.5 is not an integer"),
    (["controller=pid"], "--set: controller = 'pid' is not one of: backstepping, impedance"),
    (["p_min=6e5"], "--set: p_min = 600000 Pa is outside [0, 90000] Pa"),
    (["u_min=6", "u_safe=5.5", "u_max=5"], "--set: u_min = 6 V must be below u_max = 5 V"),
    (["rate_hz=100", "sensor_timeout=0.005"], "--set: sensor_timeout = 0.005 s is shorter than one control period "
                                              "1/rate_hz = 0.01 s"),
    (["auto_recover=0.01"], "--set: auto_recover = 0.01 s must be 0 (latch) or at least arm_after = 0.05 s"),
    (["pressure.v_valid_hi=4.8"], "--set: need pressure.v_sat_lo < pressure.v_valid_lo < pressure.v_valid_hi < "
                                  "pressure.v_sat_hi (a saturated output must read as a fault)"),
], ids=lambda x: x[0] if isinstance(x, list) else None)
def test_config_overrides_refuse_unknown_keys_and_bad_values(bad, message):
    c = override(LoopConfig(), ["K_clx=2000", "pressure.noise_v_rms=0", "controller=impedance"])
    assert c.K_clx == 2000.0 and c.pressure.noise_v_rms == 0.0 and c.controller == "impedance"
    with pytest.raises(ConfigError) as exc:
        override(LoopConfig(), bad)
    assert str(exc.value).startswith(message), str(exc.value)


def test_rig_config_cross_checks():
    with pytest.raises(ConfigError, match=r"^--set: the rig period 1/rate_hz = 0.001 s is not a whole number of "
                                          r"plant steps of plant_step = 0.00015 s$"):
        check_rig(override(RigConfig(), ["plant_step=0.00015"]))        # 1 ms is not a whole number of steps
    with pytest.raises(ConfigError, match=r"^--set: tracker.rate_hz = 400 Hz is above tracker.rate_max_hz = 250 Hz$"):
        check_rig(override(RigConfig(), ["tracker.rate_hz=400"]))       # above the tracker's 250 Hz
    assert override(RigConfig(), ["tracker.rate_hz=250"]).tracker.rate_hz == 250.0


# Each timeout and limit of the watchdog, above its safe bound: refused, the bound named (config.py gives
# the reasons).  1e9 s is the "switch it off" value; the others are unit slips (ms typed for s, bar for Pa).
WATCHDOG = [
    (LoopConfig, "sensor_timeout=1e9", "sensor_timeout = 1e+09 s is outside (0, 0.1] s"),
    (LoopConfig, "sensor_timeout=20", "sensor_timeout = 20 s is outside (0, 0.1] s"),
    (LoopConfig, "packet_age_max=0.2", "packet_age_max = 0.2 s is outside (0, 0.05] s"),
    (LoopConfig, "tracker_timeout=50", "tracker_timeout = 50 s is outside (0, 0.1] s"),
    (LoopConfig, "packet_fault_hold=50", "packet_fault_hold = 50 s is outside [0, 1] s"),
    (LoopConfig, "arm_after=50", "arm_after = 50 s is outside [0, 10] s"),
    (LoopConfig, "auto_recover=1e9", "auto_recover = 1e+09 s is outside [0, 60] s"),
    (LoopConfig, "p_max=2e6", "p_max = 2e+06 Pa is outside [150000, 800000] Pa"),
    (LoopConfig, "p_min=1.2e5", "p_min = 120000 Pa is outside [0, 90000] Pa"),
    (LoopConfig, "stroke_margin=0", "stroke_margin = 0 m is outside [0.001, 0.05] m"),
    (LoopConfig, "stroke_margin=5", "stroke_margin = 5 m is outside [0.001, 0.05] m"),
    (RigConfig, "command_timeout=50", "command_timeout = 50 s is outside (0, 0.1] s"),
    (RigConfig, "max_catch_up=5", "max_catch_up = 5 s is outside (0, 1] s"),
    (RigConfig, "interlock_hold=0", "interlock_hold = 0 s is outside (0, 10] s"),
    (RigConfig, "p_interlock=7.5", "p_interlock = 7.5 Pa is outside [150000, 800000] Pa"),
    (RigConfig, "stroke_switch_margin=2", "stroke_switch_margin = 2 m is outside [0.001, 0.05] m"),
    (RigConfig, "pressure.noise_v_rms=1", "pressure.noise_v_rms = 1 V is outside [0, 0.1] V"),
    (RigConfig, "tracker.latency=1", "tracker.latency = 1 s is outside [0, 0.1] s"),
]


@pytest.mark.parametrize("schema, item, message", WATCHDOG, ids=[w[1] for w in WATCHDOG])
def test_watchdog_settings_beyond_their_bound_are_refused(schema, item, message):
    with pytest.raises(ConfigError) as exc:
        override(schema(), [item])
    assert str(exc.value) == f"--set: {message}"
    key, value = item.split("=")
    if "." not in key:                                     # built in code, it is refused as well
        with pytest.raises(ConfigError) as exc:
            schema(**{key: float(value)})
        assert str(exc.value) == f"{schema.__name__}: {message}"


def test_watchdog_bounds_themselves_are_accepted():
    c = override(LoopConfig(), ["sensor_timeout=0.1", "tracker_timeout=0.1", "packet_age_max=0.05",
                                "auto_recover=60", "p_max=8e5", "stroke_margin=1e-3"])
    assert (c.sensor_timeout, c.p_max, c.auto_recover) == (0.1, 8e5, 60.0)
    assert override(RigConfig(), ["command_timeout=0.1"]).command_timeout == 0.1


@pytest.mark.parametrize("argv, message", [
    (["--set", "sensor_timeout=1e9"], "error: --set: sensor_timeout = 1e+09 s is outside (0, 0.1] s"),
    (["--set", "sensor_timout=0.01"], "error: --set: unknown key 'sensor_timout' in [loop]; known: "),
    (["--set", "pressure.noise_v_rms=2e-3", "--set", "K_clx=fast"], "error: --set: K_clx = 'fast' is not a number"),
    (["--param", "M=1e3"], "error: --param: M = 1000 kg is outside [0.05, 50] kg"),
    (["--param", "Mass=2"], "error: --param: unknown key 'Mass' in the parameter table; known: M, g,"),
    (["--param", "S_n1=5e-4"], "error: --param: S_n1 = 0.0005 m^2 must be smaller than S_p1"),
    (["--backend", "sim", "--rig-set", "command_timeout=1"], "error: --rig-set: command_timeout = 1 s is outside "
                                                             "(0, 0.1] s"),
], ids=lambda x: x[1] if isinstance(x, list) else None)
def test_loop_cli_refuses_bad_settings_with_one_line(argv, message, capsys):
    from birthsim.rt.control_loop import main

    assert main(argv + ["--command-port", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1, err


@pytest.mark.parametrize("argv, message", [
    (["--set", "command_timeout=1e9"], "error: --set: command_timeout = 1e+09 s is outside (0, 0.1] s"),
    (["--set", "tracker.rate_hz=400"], "error: --set: tracker.rate_hz = 400 Hz is above tracker.rate_max_hz = 250 Hz"),
    (["--seed", "-1"], "error: --seed: seed = -1 is outside [0, 9223372036854775807]"),
    (["--param", "tau_valve=1"], "error: --param: tau_valve = 1 s is outside [0, 0.1] s"),
], ids=lambda x: x[1] if isinstance(x, list) else None)
def test_rig_cli_refuses_bad_settings_with_one_line(argv, message, capsys):
    from birthsim.rt.rig_server import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1, err


def test_pressure_line_inverts():
    ps = PressureSensor()
    P = np.array([1e5, 3.5e5, 7e5])
    np.testing.assert_allclose(ps.pascal(ps.volts(P, 1e5), 1e5), P)
    assert ps.volts(1e5, 1e5) == 0.5 and ps.volts(1e5 + ps.span_pa, 1e5) == pytest.approx(4.5)


# --------------------------------------------------------------------------- log
def test_rtlog_round_trip_partial_record_and_npz(tmp_path):
    base = tmp_path / "run"
    cols = [("t", "s"), ("a", "V"), ("b", "-")]
    with ticklog.Writer(base, cols, {"seed": 3}, flush_interval=0.0, fsync_interval=0) as w:
        for i in range(1000):
            w.row([i * 1e-3, math.sin(i), i])
            w.tick()
        w.event(event="fault", kind="nan", cause="test")
    d = ticklog.read(base)
    assert list(d) == ["t", "a", "b"] and len(d["t"]) == 1000
    assert d["a"][10] == math.sin(10)
    assert ticklog.read_meta(str(base) + ".bin")["meta"]["seed"] == 3
    assert ticklog.read_events(base)[0]["cause"] == "test"
    with open(str(base) + ".bin", "ab") as f:    # a crash mid-record: 12 stray bytes
        f.write(b"\1" * 12)
    assert len(ticklog.read(base)["t"]) == 1000
    out = ticklog.to_npz(base)
    z = np.load(out)
    np.testing.assert_array_equal(z["b"], d["b"])
    assert json.loads(str(z["__events__"]))[0]["kind"] == "nan"


def test_rtlog_flushes_while_running(tmp_path):
    """A crash loses at most the unflushed part: records are on disk before close()."""
    base = tmp_path / "live"
    clock = VirtualClock()
    w = ticklog.Writer(base, [("t", "s")], flush_interval=0.1, fsync_interval=0, clock=clock.now)
    for i in range(250):
        w.row([i * 1e-3])
        clock.advance(1e-3)
        w.tick()
    n_on_disk = len(ticklog.read(base)["t"])
    assert 200 <= n_on_disk <= 250 and 250 - n_on_disk <= 100       # at most 0.1 s behind at 1 kHz
    w.close()


# --------------------------------------------------------------------------- safety
def test_rig_guard_clamps_times_out_and_refuses_nan():
    g = RigGuard(RigConfig(), (0.2, 0.4))
    P = np.full(4, 3e5)
    y = np.zeros(2)
    U, f, _ = g.decide(0.0, None, False, math.inf, P, y, False)          # no command yet
    assert np.all(U == 5.0) and f & protocol.RIG_SAFE and not f & protocol.RIG_CMD_TIMEOUT
    U, f, _ = g.decide(0.0, np.array([12.0, -1.0, 5.0, 7.0]), False, 0.0, P, y, False)
    np.testing.assert_array_equal(U, [10.0, 0.0, 5.0, 7.0]) and f == 0
    U, f, cause = g.decide(0.1, np.array([7.0] * 4), False, 0.051, P, y, False)
    assert np.all(U == 5.0) and f & protocol.RIG_CMD_TIMEOUT and "no valid command" in cause
    U, f, _ = g.decide(0.2, np.array([math.nan, 5, 5, 5]), False, 0.0, P, y, False)
    assert np.all(U == 5.0) and f & protocol.RIG_SAFE
    U, f, cause = g.decide(0.3, np.array([7.0] * 4), False, 0.0, np.array([3e5, 3e5, 8e5, 3e5]), y, False)
    assert np.all(U == 5.0) and f & protocol.RIG_INTERLOCK and "over-pressure" in cause


# --------------------------------------------------------------------------- real-time setup, backends
def test_refused_realtime_scheduling_falls_back_with_a_note(monkeypatch):
    import os

    from birthsim.rt import timing

    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(timing, "_MCL_CURRENT", 0)            # keep mlockall a no-op in the test process
    monkeypatch.setattr(timing, "_MCL_FUTURE", 0)
    notes = timing.setup_realtime(10)
    assert any("SCHED_FIFO refused" in n for n in notes)


def test_a_new_backend_is_one_registered_class():
    from birthsim.rt import rig_io
    from birthsim.rt.control_loop import build_parser

    @rig_io.register("fakeboard")
    class FakeBoard(rig_io.RigInterface):
        @classmethod
        def add_arguments(cls, parser):
            parser.add_argument("--fakeboard-device", default="/dev/null")

        @classmethod
        def from_args(cls, args, cfg, lib, p):
            b = cls(cfg)
            b.device = args.fakeboard_device
            return b

        def read(self, now):
            return rig_io.ReadResult(None)

        def write(self, U, safe, now, echo_seq, loop_state):
            self.last = (list(U), safe)

    try:
        a = build_parser().parse_args(["--backend", "fakeboard", "--fakeboard-device", "/dev/x"])
        b = rig_io.BACKENDS[a.backend].from_args(a, LoopConfig(), None, None)
        b.safe(0.0)
        assert b.device == "/dev/x" and b.last == ([5.0] * 4, True)
    finally:
        del rig_io.BACKENDS["fakeboard"]


def test_cli_backend_flag_is_not_taken_for_backend_module(tmp_path):
    from birthsim.rt.control_loop import main

    rc = main(["--backend", "sim", "--virtual-clock", "--duration", "0.2", "--command-port", "-1",
               "--log", str(tmp_path / "cli")])
    assert rc == 0 and len(ticklog.read(tmp_path / "cli")["t"]) == 200
