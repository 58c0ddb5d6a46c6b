"""Issue 12 item 7: ``python -m birthsim.rt.analysis`` on the loop's log of an in-process rig run.

The in-process rig (``SimRig``) puts the force it applies and the true end-effector
position into the loop's log, so the log alone gives eq. (B.1); each window is reported
once, with the K_set the loop was asked for during it (a live retune shows up).
"""
import numpy as np
import pytest

import birthsim
from birthsim.rt import analysis, protocol, ticklog
from birthsim.rt.config import LoopConfig, RigConfig, override
from birthsim.rt.control_loop import ControlLoop
from birthsim.rt.rig_io import SimRig
from birthsim.rt.rigsim import ForceSchedule
from birthsim.rt.timing import VirtualClock

# Two F_ex = -50 N plateaus; K_clx retuned from 1500 to 3000 N/m between them (at RETUNE_T)
FORCES = "steps:1.0=-50,0;2.5=0,0;4.0=-50,0;5.5=0,0"
RETUNE_T = 3.0
# eq. (B.1) through the rig's sensors (tracker 1.4 mm RMS at 80 Hz, NOTES 3) and a 1 s plateau: the tolerance of
# tests/test_loop_sim.py (offline, with exact sensors, both controllers are within 2 %)
REL = 0.3


@pytest.fixture(scope="module")
def lib():
    return birthsim.load()


def run(lib, base, forces, duration, retune=None, rig_cls=SimRig):
    cfg = LoopConfig()
    rig = rig_cls(cfg, lib, override(RigConfig(), []), ForceSchedule.parse(forces))
    loop = ControlLoop(lib, cfg, rig, VirtualClock(), base, duration, None)
    if retune:
        t_at, fields = retune
        serve = loop._commands

        def commands(t, k):                 # the command channel's "set", at one tick
            serve(t, k)
            if k == int(round(t_at / cfg.period)):
                assert loop._handle({"cmd": "set", **fields}, t, k)["ok"]
        loop._commands = commands
    loop.run()
    return base


@pytest.fixture(scope="module")
def retuned(lib, tmp_path_factory):
    return run(lib, tmp_path_factory.mktemp("rt") / "loop", FORCES, 6.0, (RETUNE_T, {"K_clx": 3000.0}))


def test_the_loop_log_of_an_in_process_run_gives_the_stiffness(retuned):
    cols = ticklog.read_meta(retuned)["columns"]
    assert {"F_ex", "F_ey", "x_c", "y_c"} <= set(cols)
    xs = [s for s in analysis.stiffness(retuned) if s["axis"] == "x"]
    assert [s["direction"] for s in xs] == ["x", "x"]
    # K_set per window from the log: the retune between the plateaus shows up in the second
    assert [s["K_set"] for s in xs] == [1500.0, 3000.0]
    assert xs[0]["K"] == pytest.approx(1500, rel=REL) and xs[1]["K"] == pytest.approx(3000, rel=REL), xs
    for s in xs:
        assert s["err_pct"] == pytest.approx(100 * (s["K"] - s["K_set"]) / s["K_set"])


def test_each_window_is_reported_once(lib, tmp_path, capsys):
    base = run(lib, tmp_path / "p", "plateaus:F=50,period=4,n=2,start=1", 9.5)
    ws = analysis.windows(base)
    assert [w["direction"] for w in ws] == ["y", "xy", "x", "y", "xy", "x"]
    assert all(a["t_end"] < b["t_start"] for a, b in zip(ws, ws[1:], strict=False))     # disjoint, in order
    assert all(set(w["axes"]) == set(w["direction"]) for w in ws)                        # both axes of xy in one
    assert analysis.main([str(base)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == len(ws) and sum(" xy " in ln for ln in lines) == 2
    assert all(ln.count("K_set 1500") == len(w["axes"]) for ln, w in zip(lines, ws, strict=True))


class _OldSimRig(SimRig):
    """The in-process rig as it logged before its own columns: nothing but the loop's."""

    def log_columns(self):
        return ()

    def log_values(self, row):
        return None


def test_an_older_in_process_log_reads_its_forces_from_the_meta(lib, tmp_path):
    base = run(lib, tmp_path / "old", FORCES, 6.0, rig_cls=_OldSimRig)
    assert "F_ex" not in ticklog.read_meta(base)["columns"]           # the KeyError 'F_ex' of issue 12
    d = analysis.signals(base)
    assert "schedule" in d["source"] and "tracker" in d["source"]
    xs = [s for s in analysis.stiffness(base) if s["axis"] == "x"]
    assert len(xs) == 2 and all(s["K"] == pytest.approx(1500, rel=REL) for s in xs), xs


def test_a_log_without_forces_is_refused_in_one_line(tmp_path, capsys):
    with ticklog.Writer(tmp_path / "bare", [("t", "s"), ("x", "m")], fsync_interval=0) as w:
        for k in range(10):
            w.row([k * 1e-3, 0.0])
    assert analysis.main([str(tmp_path / "bare")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no force columns (F_ex, F_ey)" in err
    assert analysis.main([str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.startswith(f"error: {tmp_path / 'missing'}: not a readable tick log")
    assert analysis.main([str(tmp_path / "bare"), "--settle", "-1"]) == 2
    assert capsys.readouterr().err == "error: --settle -1 is outside [0, 60] s\n"


def test_a_rig_log_takes_K_set_from_the_loops_log_by_mono():
    t = np.arange(0, 4, 1e-3)
    F = np.where((t > 1) & (t < 2), -50.0, 0.0) + np.where((t > 2.5) & (t < 3.5), -50.0, 0.0)
    rig = {"t": t, "mono": t + 100.0, "F_ex": F, "F_ey": 0 * t, "x_c": 0.35 + F / 1500.0 * (t < 2.2)
           + F / 3000.0 * (t >= 2.2), "y_c": 0 * t - 0.005}
    loop = {"mono": t + 100.0 - 0.01, "K_clx": np.where(t < 2.2, 1500.0, 3000.0), "K_cly": 1500.0 + 0 * t}
    xs = analysis.stiffness(rig, loop=loop)
    assert [s["K_set"] for s in xs] == [1500.0, 3000.0]
    assert [s["K"] for s in xs] == pytest.approx([1500.0, 3000.0])


def test_windows_after_the_loop_stopped_and_in_safe_are_marked(capsys):
    """Three F_ex plateaus on a rig log; the loop runs through the first, is SAFE for half the second's measured
    part, and has stopped (its log ends) before the third."""
    t = np.arange(0, 7, 1e-3)
    F = sum(np.where((t > a) & (t < a + 1.0), -50.0, 0.0) for a in (1.0, 3.0, 5.0))
    rig = {"t": t, "mono": t + 100.0, "F_ex": F, "F_ey": 0 * t, "x_c": 0.35 + F / 1500.0, "y_c": 0 * t - 0.005,
           "flags": 0 * t}
    tl = t[t < 4.6]
    state = np.where(tl < 0.2, 0, np.where((tl > 3.75) & (tl < 4.6), 2, 1))
    loop = {"mono": tl + 100.0, "state": state.astype(float), "K_clx": 1500.0 + 0 * tl, "K_cly": 1500.0 + 0 * tl}
    ws = analysis.windows(rig, loop=loop)
    assert len(ws) == 3
    assert ws[0]["marks"] == {}
    assert set(ws[1]["marks"]) == {"safe"} and ws[1]["marks"]["safe"] == pytest.approx(0.5, abs=0.01)
    assert ws[2]["marks"] == {"stopped": 1.0}
    assert analysis.stiffness(rig, loop=loop)[2]["marks"] == {"stopped": 1.0}
    lines = [analysis.format_window(w) for w in ws]
    assert "[" not in lines[0] and "[loop in SAFE: 50 % of it]" in lines[1]
    assert lines[2].endswith("[after the loop stopped: 100 % of it]")
    # a rig log alone: its own flags (the rig's safe state once commands stopped)
    alone = {**rig, "flags": np.where(t > 4.6, protocol.RIG_SAFE | protocol.RIG_CMD_TIMEOUT, 0).astype(float)}
    assert [w["marks"] for w in analysis.windows(alone, K_set=1500.0)] == [{}, {}, {"stopped": 1.0}]


def test_an_in_process_run_ends_with_no_marked_window(retuned):
    assert all(w["marks"] == {} for w in analysis.windows(retuned))    # it ran throughout every window
