"""No lost event between ``birthsim-rt`` and its supervisor (``rt/engine_c.py``): an owner's command flood.

The supervisor forwards one request at a time (``CMD_IN_FLIGHT``) and refuses the rest as ``busy``, with a
reply; the program queues every message of a tick (``OUTQ_SLOTS`` of ``birthsim_rt_main.c``) and stops
reading commands, not sending events, when its supervisor falls behind.  Outcomes only: every request is
answered, every one carried out has its ``command`` event in the log, the others were answered ``busy``,
and the program lost no message.  No timing is asserted (a shared machine).
"""
import json
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path


from birthsim.rt import ticklog
from birthsim.rt.command import read_token, request

from test_loop_rig import _stderr, _wait_file, loop_cmd, start_rig, stop

N_FLOOD = 2000          # requests sent back to back by the owner (with the token)
BURST = 50              # sent back to back, then their replies awaited (the sockets' buffers hold far more)
WAIT = 60.0             # s to collect the replies: a bound on a stuck test, not a timing asserted
HELD = 1.0              # s without the program taking a command: it holds them (its queue is full)
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rig_driver"


def _request(i, token):
    if i % 10 == 0:
        return {"cmd": "status", "id": i, "token": token}
    return {"cmd": "set", "K_clx": 1500.0 + (i % 7) * 100.0, "id": i, "token": token}   # feasible (eq. (64))


def _drain(sock, replies, timeout):
    r, _, _ = select.select([sock], [], [], timeout)
    while r:
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return
        rep = json.loads(data)
        assert rep["id"] not in replies, rep              # one reply a request
        replies[rep["id"]] = rep
        r, _, _ = select.select([sock], [], [], 0)


def test_c_engine_answers_every_request_of_an_owner_flood_and_logs_every_one_carried_out(tmp_path, procs):
    rig, port = start_rig(tmp_path)
    procs.append(rig)
    loop = subprocess.Popen(
        loop_cmd(tmp_path, port, "--engine", "c", "--command-port", "0", "--set", "auto_recover=0.1"),
        stderr=open(tmp_path / "loop.stderr", "w"), stdout=subprocess.DEVNULL)
    procs.append(loop)
    pf = tmp_path / "loop.port"
    cport = json.loads(_wait_file(pf, loop))["command_port"]
    assert request(cport, {"cmd": "status"}, port_file=pf, timeout=10)["ok"]
    token = read_token(port_file=pf)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    replies = {}
    try:
        t_end = time.monotonic() + WAIT
        for i0 in range(0, N_FLOOD, BURST):
            for i in range(i0, min(N_FLOOD, i0 + BURST)):
                s.sendto(json.dumps(_request(i, token)).encode(), ("127.0.0.1", cport))
            # the burst's replies before the next burst: the command socket's buffer (about 270 datagrams)
            # never overflows, so that every request reaches the supervisor (what the kernel drops never does)
            while len(replies) < min(N_FLOOD, i0 + BURST) and time.monotonic() < t_end and loop.poll() is None:
                _drain(s, replies, 0.2)
    finally:
        s.close()
    assert stop(loop, signal.SIGTERM) == 0, _stderr(tmp_path, "loop")[-3000:]
    assert stop(rig) == 0
    # every request answered, once
    assert sorted(replies) == list(range(N_FLOOD)), f"{N_FLOOD - len(replies)} requests without a reply"
    busy = {i for i, r in replies.items() if not r["ok"] and r["error"].startswith("busy")}
    done = set(replies) - busy
    assert busy and done                                  # the flood was refused in part, carried out in part
    assert all(replies[i]["ok"] for i in done), [replies[i] for i in done if not replies[i]["ok"]][:3]
    # every request carried out has its command event, with the reply it got; no busy one has one
    events = [e for e in ticklog.read_events(tmp_path / "loop") if e.get("event") == "command"]
    flood_events = {e["request"]["id"]: e for e in events if isinstance(e["request"].get("id"), int)}
    assert len(flood_events) == sum(isinstance(e["request"].get("id"), int) for e in events)      # once each
    assert set(flood_events) == done
    for i, e in flood_events.items():
        assert e["reply"] == replies[i], (e, replies[i])
        assert "token" not in e["request"]
    # the program lost nothing; the supervisor counted what it refused
    rep = ticklog.read_report(tmp_path / "loop")
    assert rep["messages_lost"] == 0, rep["message_queue"]
    assert rep["commands"]["busy"] == len(busy) and rep["commands"]["lost"] == 0
    assert rep["stop_reason"] == "SIGTERM" and rep["exit_status"] == 0
    assert rep["message_queue"]["slots"] > 0 and rep["message_queue"]["peak"] >= 1


def test_program_stops_taking_commands_not_sending_results_when_its_supervisor_does_not_read(tmp_path):
    """birthsim-rt alone under a supervisor that forwards commands and stops reading: its queue fills, then it
    leaves the commands waiting in the socket (cmd_held_ticks); once read again, every command has its result,
    in order, and no message was lost."""
    import numpy as np

    import birthsim
    from birthsim.rt import engine_c
    from birthsim.rt.config import LoopConfig
    from birthsim.rt.tick import pack_command
    from birthsim_models import layout as L

    setup = tmp_path / "board.bin"
    subprocess.run([sys.executable, str(EXAMPLE / "export_setup.py"), str(setup), "--duration", "1"], check=True,
                   capture_output=True, timeout=120)
    eng = engine_c.CEngine(birthsim.load(), LoopConfig(), engine_c.DriverRig("example-daq", str(setup)),
                           driver="example-daq", driver_arg=str(setup))
    results, report, sent = [], None, 0
    try:
        eng._start()
        eng.ctl.setblocking(False)
        vec = pack_command(np.zeros(L.TICK_CMD.size), "set", {"K_clx": 1600.0})
        # forward commands and read nothing, until the program has taken none for HELD s (its queue is full)
        last_taken, t_end = time.monotonic(), time.monotonic() + WAIT
        while time.monotonic() - last_taken < HELD:
            assert time.monotonic() < t_end and eng.child.poll() is None
            try:
                eng.ctl.send(np.array([engine_c.MSG_CMD, sent + 1, *vec], "<f8").tobytes())
                sent += 1
                last_taken = time.monotonic()
            except BlockingIOError:
                time.sleep(0.01)
        # read again: every result comes, in the order sent; then stop
        t_end = time.monotonic() + WAIT
        stopped = False
        while report is None:
            assert time.monotonic() < t_end, f"{len(results)} results of {sent}"
            if not stopped and len(results) == sent:
                eng.ctl.send(np.array([engine_c.MSG_STOP, 0], "<f8").tobytes())
                stopped = True
            r, _, _ = select.select([eng.ctl], [], [], 0.2)
            if not r:
                continue
            data = eng.ctl.recv(1 << 20)
            assert data, f"the program exited without its report ({len(results)} results of {sent})"
            typ = np.frombuffer(data[:8], "<f8")[0]
            if typ == engine_c.MSG_TICK and np.frombuffer(data, "<f8")[4] > 0:
                results.append(int(np.frombuffer(data, "<f8")[4]))
            elif typ == engine_c.MSG_REPORT:
                report = json.loads(data[8:].decode())
        assert eng.child.wait(timeout=WAIT) == 0
    finally:
        if eng.child is not None and eng.child.poll() is None:
            eng.child.kill()
            eng.child.wait(timeout=10)
        eng.ctl.close()
    assert results == list(range(1, sent + 1))
    q = report["message_queue"]
    assert report["messages_lost"] == 0 and q["cmd_held_ticks"] > 0 and q["peak"] >= q["slots"] - q["reserve"], q
