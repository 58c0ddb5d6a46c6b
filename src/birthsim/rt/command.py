"""The loop's command channel: small JSON requests over UDP on 127.0.0.1, one reply each.

A request is a JSON object with ``cmd``, ``token`` and, optionally, ``id`` (echoed in the
reply).  The reply is ``{"ok": true, ...}`` or ``{"ok": false, "error": "<reason>"}``.

**Only the owner may change the loop.**  The loop draws a token (16 random bytes, hex) at
its start and writes it to its control file, readable by its owner only (mode 0600,
:mod:`birthsim.rt.session`); every request must carry it.  A request without it, or with
another one, is refused (``unauthorized``) and counted, whatever it asks.  (A token rather
than a Unix socket's peer credentials: the channel stays one datagram per request, which a
tick reads without ever waiting, and any client that can read the owner's file -- the
owner, root -- may use it.)

**The tick never waits on the channel.**  Requests are read at the tick's start, at most
:data:`~birthsim.rt.config.CMD_PER_TICK` of them, and none is started once
:data:`~birthsim.rt.config.CMD_BUDGET_FRACTION` of the period went to commands; the rest
wait in the socket's queue for the next ticks (the kernel drops what overflows it).  A
change takes effect in the tick that reads it.

**Malformed requests are refusals**: longer than :data:`MAX_REQUEST` bytes, more than
:data:`MAX_BRACKETS` brackets (a request is one flat object: no parser recursion), not
UTF-8 JSON, not an object with a string ``cmd``.

=========  ====================================================  ===========================================
cmd        fields                                                effect
=========  ====================================================  ===========================================
``set``    any of K_clx, K_cly (N/m), B_cl1, B_cl2 (N s/m)       new closed-loop stiffness/damping, checked
                                                                 against eq. (64) along the reference
``ref``    any of x, y (m), K_pneud1, K_pneud2 (N/m), duration   a C^3 move to a new reference (workspace
           (s, optional, at most REF_DURATION_MAX)               and eq. (64) checked along the path)
``status`` -                                                     state, counters, schedule, reference
``reset``  -                                                     re-arm after a latched fault
``safe``   -                                                     the safe state, latched (operator)
``stop``   -                                                     safe state, log flushed, clean exit
=========  ====================================================  ===========================================

From a shell (the token is read from the loop's control file for that port, or
``--port-file FILE``)::

    python -m birthsim.rt.command 47010 set K_clx=2000 K_cly=2000
    python -m birthsim.rt.command 47010 ref x=0.36 y=0.0
    python -m birthsim.rt.command 47010 status
"""
from __future__ import annotations

import argparse
import hmac
import json
import socket
import sys

from . import session

MAX_REQUEST = 4096       # bytes
MAX_BRACKETS = 8         # "[" and "{" in one request: one object, a few short lists at most

# what a datagram read from the channel is: a request to carry out, or a refusal before it
REQUEST, MALFORMED, UNAUTHORIZED = "request", "malformed", "unauthorized"


class CommandChannel:
    """The loop's end of the channel: a non-blocking UDP socket on 127.0.0.1 and the session's token.

    Parameters
    ----------
    port : int
        UDP port (0: ephemeral; the bound one is :attr:`port`).
    token : str, optional
        The token requests must carry (default: a new one, :func:`session.new_token`).
    """

    def __init__(self, port: int = 0, token: str | None = None):
        session.check_port(port, "--command-port")
        self.token = token or session.new_token()
        self._token = self.token.encode()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(("127.0.0.1", int(port)))     # loopback only
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def read(self):
        """The next datagram waiting, judged: ``(kind, addr, request or None, reason)``; None if none waits.

        ``kind`` is :data:`REQUEST` (an authorized request: carry it out), :data:`MALFORMED` or
        :data:`UNAUTHORIZED` (refuse it with ``reason``).  Never raises for what a sender sent.
        """
        try:
            data, addr = self.sock.recvfrom(MAX_REQUEST + 1)
        except OSError:                     # nothing waiting (BlockingIOError) or an ICMP error of a reply
            return None
        if len(data) > MAX_REQUEST:
            return MALFORMED, addr, None, f"request longer than {MAX_REQUEST} bytes"
        if data.count(b"[") + data.count(b"{") > MAX_BRACKETS:
            return MALFORMED, addr, None, f"more than {MAX_BRACKETS} brackets: a request is one flat JSON object"
        try:
            req = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            return MALFORMED, addr, None, f"not JSON: {exc}"
        if not isinstance(req, dict) or not isinstance(req.get("cmd"), str):
            return MALFORMED, addr, None, 'a request is a JSON object with a string field "cmd"'
        tok = req.get("token")
        if not (isinstance(tok, str) and hmac.compare_digest(tok.encode("utf-8", "replace"), self._token)):
            return UNAUTHORIZED, addr, req, ("unauthorized: a request needs the token of the loop's control file "
                                             "(mode 0600, readable by the loop's owner only)")
        return REQUEST, addr, req, ""

    def reply(self, addr, obj: dict) -> None:
        try:
            self.sock.sendto(json.dumps(obj, default=float).encode(), addr)
        except (OSError, ValueError, TypeError):
            pass

    def close(self):
        self.sock.close()


def read_token(port: int | None = None, port_file=None) -> str:
    """The token of the loop whose control file is ``port_file`` (default: the one of command ``port``)."""
    path = port_file if port_file is not None else session.default_control_path(port)
    text, _ = session.read_private(path)
    try:
        doc = json.loads(text)
        return str(doc["token"])
    except (ValueError, KeyError, TypeError):
        raise session.SessionError(f"{path}: not a loop control file (no token)") from None


def request(port: int, obj: dict, timeout: float = 2.0, host: str = "127.0.0.1", token: str | None = None,
            port_file=None) -> dict:
    """Send one request with the loop's token, wait for its reply (client side).

    ``token`` defaults to the one in the loop's control file (``port_file``, or the default
    one of ``port``); pass ``token=""`` to send none.
    """
    if token is None:
        token = read_token(port, port_file)
    msg = dict(obj)
    if token:
        msg["token"] = token
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(timeout)
        s.sendto(json.dumps(msg).encode(), (host, int(port)))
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
    ap.add_argument("--port-file", help="the loop's control file (default: the one of PORT in the private folder)")
    a = ap.parse_args(argv)
    req = {"cmd": a.cmd}
    for f in a.fields:
        k, _, v = f.partition("=")
        req[k] = _value(v)
    try:
        session.check_port(a.port, "port", lo=1)
        if not (0 < a.timeout <= 60):
            raise ValueError(f"--timeout {a.timeout!r} s is outside (0, 60] s")
        rep = request(a.port, req, a.timeout, port_file=a.port_file)
    except socket.timeout:
        print(f"no reply from 127.0.0.1:{a.port} within {a.timeout} s", file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(rep, indent=1))
    return 0 if rep.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main())
