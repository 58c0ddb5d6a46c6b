"""The loop's command channel: small JSON requests over UDP on 127.0.0.1, one reply each.

A request is a JSON object with ``cmd``, ``token`` and, optionally, ``id`` (echoed in the
reply).  The reply is ``{"ok": true, ...}`` or ``{"ok": false, "error": "<reason>"}``.

**Only the owner may change the loop.**  The loop draws a token (16 random bytes, hex) at
its start and writes it to its control file, readable by its owner only (mode 0600,
:mod:`birthsim.rt.session`); every request must carry it.  A datagram without it, or with
another one, is dropped unread (``unauthorized``): no JSON parse, no reply, none of the
owner's budget; it is counted (the report's and ``status``'s ``commands``) and reported by a
``command_dropped`` event at most once a second with the count, as ``rx_dropped``.  The check
comes before any parsing: the bytes must hold a ``"token"`` key whose string value equals the
token (:func:`hmac.compare_digest`), or the datagram cannot be the owner's.  (A token rather
than a Unix socket's peer credentials: the channel stays one datagram per request, which a
tick reads without ever waiting, and any client that can read the owner's file -- the
owner, root -- may use it.)

**The tick never waits on the channel.**  A tick reads what waits, at most
:data:`~birthsim.rt.config.CMD_DROP_PER_TICK` datagrams, dropping those without the token and
queueing the owner's (at most :data:`~birthsim.rt.config.CMD_QUEUE_MAX`, in order); then it
serves at most :data:`~birthsim.rt.config.CMD_PER_TICK` of the owner's requests, and starts
none once :data:`~birthsim.rt.config.CMD_BUDGET_FRACTION` of the period went to commands;
the rest wait for the next ticks (in the queue, then in the socket's, whose overflow the
kernel drops).  A change takes effect in the tick that reads it; a ``set`` or ``ref`` is
checked by the tick's compiled code (``birthsim_tick_command``), never in Python.

**Malformed requests of the owner are refusals** with a reply: longer than
:data:`MAX_REQUEST` bytes, more than :data:`MAX_BRACKETS` brackets (a request is one flat
object: no parser recursion), not UTF-8 JSON, not an object with a string ``cmd``.  A
malformed datagram without the token is dropped unread like any other without it.

``status`` is counted apart (``commands["status"]``), not among the ``accepted`` commands.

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
import collections
import hmac
import json
import math
import socket
import sys

from . import session
from .config import CMD_QUEUE_MAX, CMD_RCVBUF

MAX_REQUEST = 4096       # bytes
MAX_BRACKETS = 8         # "[" and "{" in one request: one object, a few short lists at most
TOKEN_SCAN_MAX = 8       # '"token"' strings looked at in one datagram (keys or values) before it is dropped

# what a datagram read from the channel is: a request to carry out, a refusal before it (the owner's), or
# one without the token (dropped unread, counted)
REQUEST, MALFORMED, UNAUTHORIZED = "request", "malformed", "unauthorized"


class CommandChannel:
    """The loop's end of the channel: a non-blocking UDP socket on 127.0.0.1 and the session's token.

    A tick calls :meth:`drain` once, then :meth:`read` for each request it serves.
    :meth:`drain` reads what waits in the socket, at most ``cap`` datagrams: one without
    the token (no ``"token"`` field, or another value) is dropped there, unparsed and
    unanswered, and counted (:attr:`dropped`, :meth:`drop_report`); one with the token
    joins a queue of at most :data:`~birthsim.rt.config.CMD_QUEUE_MAX`, served in order by
    :meth:`read`.  Without the token a sender costs the loop a ``recvfrom`` and a
    substring search (2-3 us), never a JSON parse, a reply or the one-request budget.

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
        self._queue = collections.deque()      # (data, addr) of the owner's datagrams, in arrival order
        self.dropped = 0                       # datagrams without the token, dropped unread
        self._drop_last = ("", None)           # (cause, sender) of the newest one
        self._drop_reported = 0
        self._drop_next = -math.inf            # loop time of the next drop report allowed
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(("127.0.0.1", int(port)))     # loopback only
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        try:                                             # room for a flood while the reader stalls
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, CMD_RCVBUF)
        except OSError:
            pass
        self.rcvbuf = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)   # bytes granted

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def _has_token(self, data: bytes) -> str:
        """Why ``data`` is not the owner's (``""``: it carries the token).

        Cheap before JSON: the bytes must hold a ``"token"`` key whose string value is the
        token, compared with :func:`hmac.compare_digest` (its time does not depend on where
        a guess differs).  The value is read as the client writes it (hex, no escapes).
        """
        i = data.find(b'"token"')
        if i < 0:
            return "no token"
        for _ in range(TOKEN_SCAN_MAX):
            j = i + 7
            n = len(data)
            while j < n and data[j] in b" \t\r\n":
                j += 1
            if j < n and data[j] == 0x3A:     # ":" -- a key, its value follows
                j += 1
                while j < n and data[j] in b" \t\r\n":
                    j += 1
                if j < n and data[j] == 0x22:  # the value's opening quote
                    end = data.find(b'"', j + 1)
                    if end > j and hmac.compare_digest(data[j + 1:end], self._token):
                        return ""
            i = data.find(b'"token"', i + 7)
            if i < 0:
                break
        return "another token"

    def drain(self, cap: int) -> int:
        """Read at most ``cap`` waiting datagrams: drop those without the token, queue the owner's.

        Stops early when the socket is empty or the owner's queue holds
        :data:`~birthsim.rt.config.CMD_QUEUE_MAX` (the rest wait in the socket: an owner's own
        flood is served at the tick's pace, never dropped here).  Returns the number read.
        """
        q, n = self._queue, 0
        while n < cap and len(q) < CMD_QUEUE_MAX:
            try:
                data, addr = self.sock.recvfrom(MAX_REQUEST + 1)
            except OSError:                 # nothing waiting (BlockingIOError) or an ICMP error of a reply
                break
            n += 1
            why = self._has_token(data)
            if why:
                self.dropped += 1
                self._drop_last = (why, addr)
            else:
                q.append((data, addr))
        return n

    def drop_report(self, t: float, interval: float = 1.0) -> dict | None:
        """The fields of a ``command_dropped`` event, at most one per ``interval`` s of loop time ``t``
        with the count since the last one (as ``rx_dropped``); None: nothing to report now."""
        n = self.dropped - self._drop_reported
        if n <= 0 or t < self._drop_next:
            return None
        self._drop_reported, self._drop_next = self.dropped, t + interval
        why, addr = self._drop_last
        return {"kind": UNAUTHORIZED, "count": n,
                "cause": f"unauthorized ({why}): dropped unread, no reply; a request needs the token of the "
                         f"loop's control file (mode 0600, readable by the loop's owner only)",
                "sender": f"{addr[0]}:{addr[1]}" if addr else ""}

    def read(self):
        """The owner's next request, judged: ``(kind, addr, request or None, reason)``; None if none waits.

        ``kind`` is :data:`REQUEST` (carry it out) or :data:`MALFORMED` (refuse it with
        ``reason``: the sender has the token, so it gets its reply).  Only what :meth:`drain`
        queued: the socket is read there, within its cap.  Never raises for what a sender sent.
        """
        if not self._queue:
            return None
        data, addr = self._queue.popleft()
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
        tok = req.get("token")          # the parsed field itself (the bytes' "token" may have been another one)
        if not (isinstance(tok, str) and hmac.compare_digest(tok.encode("utf-8", "replace"), self._token)):
            return MALFORMED, addr, None, 'the "token" field is not a string of the token'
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
        print(f"no reply from 127.0.0.1:{a.port} within {a.timeout} s (a request without the running loop's "
              f"token gets none: is the control file that loop's?)", file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(rep, indent=1))
    return 0 if rep.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main())
