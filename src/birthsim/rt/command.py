"""The loop's command channel: small JSON requests over UDP on 127.0.0.1, one reply each.

A request is a JSON object with ``cmd`` and, optionally, ``id`` (echoed in the reply).
The reply is ``{"ok": true, ...}`` or ``{"ok": false, "error": "<reason>"}``.  Requests
are read once per tick, at the tick's start, so a change takes effect in the tick that
reads it.

=========  ====================================================  ===========================================
cmd        fields                                                effect
=========  ====================================================  ===========================================
``set``    any of K_clx, K_cly (N/m), B_cl1, B_cl2 (N s/m)       new closed-loop stiffness/damping, checked
                                                                 against eq. (64) along the reference
``ref``    any of x, y (m), K_pneud1, K_pneud2 (N/m), duration   a C^3 move to a new reference (workspace
           (s, optional)                                         and eq. (64) checked along the path)
``status`` -                                                     state, counters, schedule, reference
``reset``  -                                                     re-arm after a latched fault
``safe``   -                                                     the safe state, latched (operator)
``stop``   -                                                     safe state, log flushed, clean exit
=========  ====================================================  ===========================================

From a shell::

    python -m birthsim.rt.command 47010 set K_clx=2000 K_cly=2000
    python -m birthsim.rt.command 47010 ref x=0.36 y=0.0
    python -m birthsim.rt.command 47010 status
"""
from __future__ import annotations

import argparse
import json
import socket
import sys

MAX_REQUEST = 4096       # bytes


class CommandChannel:
    def __init__(self, port: int = 0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", int(port)))     # loopback only
        self.sock.setblocking(False)

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def poll(self):
        """[(addr, request dict or None, error or None)] of everything waiting."""
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_REQUEST + 1)
            except (BlockingIOError, OSError):
                return out
            if len(data) > MAX_REQUEST:
                out.append((addr, None, f"request longer than {MAX_REQUEST} bytes"))
                continue
            try:
                req = json.loads(data.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                out.append((addr, None, f"not JSON: {exc}"))
                continue
            if not isinstance(req, dict) or not isinstance(req.get("cmd"), str):
                out.append((addr, None, 'a request is a JSON object with a string field "cmd"'))
                continue
            out.append((addr, req, None))

    def reply(self, addr, obj: dict) -> None:
        try:
            self.sock.sendto(json.dumps(obj, default=float).encode(), addr)
        except OSError:
            pass

    def close(self):
        self.sock.close()


def request(port: int, obj: dict, timeout: float = 2.0, host: str = "127.0.0.1") -> dict:
    """Send one request, wait for its reply (client side)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout)
        s.sendto(json.dumps(obj).encode(), (host, int(port)))
        data, _ = s.recvfrom(65536)
        return json.loads(data)


def _value(v: str):
    try:
        return float(v)
    except ValueError:
        return v


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m birthsim.rt.command", description=__doc__.split("\n\n")[0])
    ap.add_argument("port", type=int)
    ap.add_argument("cmd")
    ap.add_argument("fields", nargs="*", metavar="KEY=VALUE")
    ap.add_argument("--timeout", type=float, default=2.0)
    a = ap.parse_args(argv)
    req = {"cmd": a.cmd}
    for f in a.fields:
        k, _, v = f.partition("=")
        req[k] = _value(v)
    try:
        rep = request(a.port, req, a.timeout)
    except socket.timeout:
        print(f"no reply from 127.0.0.1:{a.port} within {a.timeout} s", file=sys.stderr)
        return 1
    print(json.dumps(rep, indent=1))
    return 0 if rep.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main())
