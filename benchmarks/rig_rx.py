"""What one rig tick's bounded read costs: ``RigServer._drain`` on a full cap of waiting datagrams.

    .venv/bin/python benchmarks/rig_rx.py [--repeats 200]

For each kind of datagram an unconnected sender can put in the rig's queue before a session,
and the costliest one during a session (a full-size COMMAND with a wrong tag: the HMAC is
computed), ``RIG_RX_PER_TICK`` datagrams are sent to an in-process rig (loopback, ephemeral
port), then one ``_drain`` reads them; the time per datagram and per capped tick (p50, p99
over the repeats, microseconds).  Also: how many COMMAND datagrams the kernel's default
receive queue holds (what a stall can leave waiting).

Speed belongs here, not in the test suite (a shared machine's timing is noisy).
"""
from __future__ import annotations

import argparse
import os
import socket
import tempfile
import time

import numpy as np

import birthsim
from birthsim.rt import protocol, rig_server, session
from birthsim.rt.config import RIG_RX_PER_TICK, RigConfig
from birthsim.rt.rigsim import ForceSchedule
from birthsim.rt.timing import VirtualClock


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=200)
    a = ap.parse_args(argv)
    lib = birthsim.load()
    folder = tempfile.mkdtemp()
    srv = rig_server.RigServer(lib, RigConfig(), ForceSchedule.parse("none"), 0,
                               session_file=os.path.join(folder, "none.session"), clock=VirtualClock())
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    command = protocol.encode_command(os.urandom(session.KEY_BYTES), 1, 0.0, 0, np.full(4, 5.0), 0, 0)
    cases = (("malformed (8 bytes, 'short')", b"x" * 8, None),
             (f"COMMAND ({len(command)} bytes), no session ('auth')", command, None),
             (f"COMMAND ({len(command)} bytes), wrong tag ('auth', HMAC)", command, os.urandom(32)))
    print(f"RIG_RX_PER_TICK = {RIG_RX_PER_TICK}; {a.repeats} repeats")
    for name, data, key in cases:
        srv.key = key
        per = []
        for _ in range(a.repeats):
            for _ in range(RIG_RX_PER_TICK):
                tx.sendto(data, ("127.0.0.1", srv.port))
            t0 = time.perf_counter()
            srv._drain(0.0, 0.0, False)
            per.append(time.perf_counter() - t0)
        us = np.array(per) * 1e6
        print(f"{name}: per datagram p50 {np.percentile(us, 50) / RIG_RX_PER_TICK:.1f} us, per capped tick "
              f"p50 {np.percentile(us, 50):.0f} us, p99 {np.percentile(us, 99):.0f} us")
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    for _ in range(5000):
        tx.sendto(command, rx.getsockname())
    n = 0
    while True:
        try:
            rx.recv(2048)
        except BlockingIOError:
            break
        n += 1
    print(f"the kernel's default queue (SO_RCVBUF {rx.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)} bytes) "
          f"holds {n} COMMAND datagrams: {int(np.ceil(n / (RIG_RX_PER_TICK - 1)))} ticks to drain at one "
          f"new command a tick")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
