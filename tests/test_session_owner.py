"""One owner per rig (issue 22 item 3): the session's lock, a second loop refused, ``--take-over``.

The process tests start ``python -m birthsim.rig`` and two loops on loopback (ephemeral
ports, session files in the test's folder) and judge outcomes only: who is refused and how,
who exits, what each log and the session file say.  Both engines: the second loop is
refused on each; a take-over is tested from a Python loop with a command channel (told on
it) to a C loop, and from a C loop without one (SIGTERM to its verified pid) to a Python loop.
"""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from birthsim.rt import session, ticklog
from birthsim.rt.config import LoopConfig
from birthsim.rt.rig_io import UdpRig

PY = sys.executable
WAIT = 60.0          # s: bound on a process starting or ending on a loaded 2-core machine (never asserted)


def _wait(what, cond, procs=(), timeout=WAIT):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = cond()
        if v:
            return v
        for p in procs:
            if p.poll() is not None:
                raise RuntimeError(f"{p.args[:4]} exited with {p.returncode} while waiting for {what}")
        time.sleep(0.05)
    raise TimeoutError(f"{what} within {timeout} s")


def _read(path):
    try:
        return path.read_text()
    except OSError:
        return ""


@pytest.fixture
def rig(tmp_path, procs):
    pf = tmp_path / "rig.port"
    p = subprocess.Popen([PY, "-m", "birthsim.rig", "--port", "0", "--port-file", str(pf), "--session-file",
                          str(tmp_path / "rig.session"), "--log", str(tmp_path / "rig"), "--rt-priority", "0"],
                         stdout=subprocess.DEVNULL, stderr=open(tmp_path / "rig.stderr", "w"))
    procs.append(p)
    port = int(_wait("the rig's port file", lambda: _read(pf).strip(), [p]))
    return p, port


def _loop(tmp, port, name, *args):
    return [PY, "-m", "birthsim.loop", "--rig", f"127.0.0.1:{port}", "--session-file", str(tmp / "rig.session"),
            "--log", str(tmp / name), "--set", "rt_priority=0", *args]


def _start(tmp, port, name, procs, *args):
    p = subprocess.Popen(_loop(tmp, port, name, *args), stdout=subprocess.DEVNULL,
                         stderr=open(tmp / f"{name}.stderr", "w"))
    procs.append(p)
    return p


def _owner(tmp, procs, pid, with_port=True):
    """The lock file's record once the loop ``pid`` wrote it (with its command port, if it has a channel)."""
    def rec():
        try:
            d = json.loads(_read(tmp / "rig.session.lock") or "{}")
        except ValueError:
            return None
        return d if d.get("pid") == pid and (not with_port or "command_port" in d) else None
    return _wait(f"the lock file of pid {pid}", rec, procs)


def _events(base, kind=None):
    evs = [json.loads(line) for line in open(f"{base}.events.jsonl")]
    return [e for e in evs if kind is None or e.get("event") == kind]


def _session_pid(tmp):
    try:
        return session.load(tmp / "rig.session").pid
    except session.SessionError:
        return None


def _stop(p, timeout=WAIT):
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
    return p.wait(timeout=timeout)


# --------------------------------------------------------------------------- in process
def test_the_lock_refuses_a_second_owner_and_a_loop_removes_only_its_own_session(tmp_path):
    path = tmp_path / "rig.session"
    a = UdpRig(LoopConfig(), "127.0.0.1", 9, 1e5, session_file=path)
    try:
        a.record_owner(command_port=47999, control_file=None)
        with pytest.raises(session.SessionBusy) as e:
            UdpRig(LoopConfig(), "127.0.0.1", 9, 1e5, session_file=path)
        msg = str(e.value)
        assert f"pid {os.getpid()}" in msg and "command port 47999" in msg and "--take-over" in msg
        assert "\n" not in msg
        assert session.load(path).key == a.key          # the refused one wrote nothing
        # another writer replaced the session file: the loop's exit leaves that one alone
        session.write_private(path, path.read_text())
    finally:
        a.close()
    assert path.exists()
    b = UdpRig(LoopConfig(), "127.0.0.1", 9, 1e5, session_file=path)   # the lock was given up at close
    b.close()
    assert not path.exists()                            # its own session file: removed


def test_a_dead_owner_leaves_no_lock(tmp_path):
    """An owner killed by SIGKILL: the kernel released its flock; the next one takes it without --take-over."""
    path = tmp_path / "rig.session"
    holder = subprocess.Popen([PY, "-c", "import sys, time\nfrom birthsim.rt import session\n"
                               f"o = session.acquire({str(path)!r}); o.record(command_port=1234)\n"
                               "print('held', flush=True); time.sleep(600)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(session.SessionBusy, match=f"pid {holder.pid} \\(command port 1234\\)"):
            session.acquire(path)
        holder.kill()
        holder.wait(timeout=10)
        owner = session.acquire(path)
        assert owner.took_over is None and owner.held
        owner.release()
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait(timeout=10)


# --------------------------------------------------------------------------- two loops on one rig
def test_a_second_loop_is_refused_on_both_engines_naming_pid_and_port(tmp_path, procs, rig):
    rig_p, port = rig
    first = _start(tmp_path, port, "first", procs, "--command-port", "0")
    rec = _owner(tmp_path, procs, first.pid)
    cport = rec["command_port"]
    assert isinstance(cport, int)
    for engine in ("python", "c"):
        res = subprocess.run(_loop(tmp_path, port, f"second_{engine}", "--engine", engine, "--command-port", "0",
                                   "--duration", "2"), capture_output=True, text=True, timeout=WAIT)
        assert res.returncode == 2, res.stderr[-2000:]
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1, res.stderr
        assert f"pid {first.pid}" in lines[0] and f"command port {cport}" in lines[0], lines[0]
        assert not (tmp_path / f"second_{engine}.json").exists()       # it never started: no log
    assert first.poll() is None                                         # the first loop goes on
    assert session.load(tmp_path / "rig.session").pid == first.pid      # with its session
    assert _stop(first) == 0
    assert _stop(rig_p) == 0
    starts = [e for e in _events(tmp_path / "rig", "session") if e["state"] == "start"]
    assert [e["pid"] for e in starts] == [first.pid]


def test_take_over_tells_the_first_loop_which_goes_safe_and_exits(tmp_path, procs, rig):
    """Python loop with a command channel, taken over by a C loop: told on its channel (safe, stop)."""
    rig_p, port = rig
    first = _start(tmp_path, port, "first", procs, "--command-port", "0")
    _owner(tmp_path, procs, first.pid)
    second = _start(tmp_path, port, "second", procs, "--engine", "c", "--command-port", "0", "--take-over")
    assert first.wait(timeout=WAIT) == 0, _read(tmp_path / "first.stderr")[-2000:]
    # the first loop's log: told by the second (safe, then stop), never running again, flushed and closed
    cmds = _events(tmp_path / "first", "command")
    told = [e for e in cmds if e["request"].get("by") == f"take-over by pid {second.pid}"]
    assert [e["request"]["cmd"] for e in told] == ["safe", "stop"] and all(e["reply"]["ok"] for e in told)
    evs = _events(tmp_path / "first")
    after = evs[evs.index(told[0]):]
    assert not any(e.get("event") == "state" and e["new"] == "run" for e in after)
    assert after[-1]["event"] == "exit"
    rep = ticklog.read_report(tmp_path / "first")
    assert rep["stop_reason"] == "stop command" and rep["final_state"] == "stop"
    # the second one runs in its own session, which the first one's exit left alone
    _wait("the second loop's session", lambda: _session_pid(tmp_path) == second.pid, [second])
    assert second.poll() is None          # (the first one had exited already: its exit left this session alone)
    assert _stop(second) == 0
    start = _events(tmp_path / "second", "start")[0]
    assert start["rig"]["took_over"]["pid"] == first.pid and start["rig"]["took_over"]["how"] == "its command channel"
    assert not (tmp_path / "rig.session").exists()              # its own: removed at its exit
    assert _stop(rig_p) == 0
    starts = [e for e in _events(tmp_path / "rig", "session") if e["state"] == "start"]
    assert [e["pid"] for e in starts] == [first.pid, second.pid]


def test_take_over_without_a_command_channel_signals_the_verified_owner(tmp_path, procs, rig):
    """C loop without a command channel, taken over by a Python loop: SIGTERM to the pid holding the lock."""
    rig_p, port = rig
    first = _start(tmp_path, port, "first", procs, "--engine", "c", "--command-port", "-1")
    assert _owner(tmp_path, procs, first.pid)["command_port"] is None
    second = _start(tmp_path, port, "second", procs, "--command-port", "0", "--take-over")
    assert first.wait(timeout=WAIT) == 0, _read(tmp_path / "first.stderr")[-2000:]
    rep = ticklog.read_report(tmp_path / "first")
    assert rep["stop_reason"] == "SIGTERM" and rep["final_state"] == "stop"
    _wait("the second loop's session", lambda: _session_pid(tmp_path) == second.pid, [second])
    assert second.poll() is None          # (the first one had exited already: its exit left this session alone)
    assert _stop(second) == 0
    start = _events(tmp_path / "second", "start")[0]
    assert start["rig"]["took_over"] == {"pid": first.pid, "command_port": None, "how": "SIGTERM"}
    assert _stop(rig_p) == 0
