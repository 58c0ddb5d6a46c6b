"""``python -m birthsim.loop --engine c``: the loop's ticks run by the C program ``build/bin/birthsim-rt``.

The program (``codegen/c/birthsim_rt_main.c``, built by ``make rt``) is the I/O shell of the
one C tick (``birthsim_tick``): the clock, the UDP datagrams, one binary command a tick, the
log records.  This module is its supervisor and does, once and in Python, everything the
Python loop does around its ticks, with the same code:

- **settings**: ``LoopConfig`` with ``--set``, ``--param``, the starting request checked
  (workspace, eq. (64)) as :class:`~birthsim.rt.control_loop.ControlLoop` does, then packed
  into the tick's layouts (``tick_cfg``, ``sense``, ``p``, the controller's valve map);
- **the session** with the rig: :class:`~birthsim.rt.rig_io.UdpRig` binds and connects the
  socket and writes the session file (:mod:`birthsim.rt.session`); the program inherits the
  connected socket and receives the key on its setup pipe, never from a file or the network;
- **the command channel**: :class:`~birthsim.rt.command.CommandChannel` and its token in the
  owner-only control file.  An authorized ``set``/``ref``/``reset``/``safe`` is packed into
  the layout ``tick_cmd`` and forwarded over a ``SOCK_SEQPACKET`` socketpair that only this
  process and the program hold (created here, inherited by the program: nobody else can open
  it); the tick applies or refuses it and the result comes back the same way.  ``status`` and
  ``stop`` are answered from the program's status.  A request without the token is dropped
  unread, counted and unanswered, as in the Python loop (:class:`CommandChannel`).  The tick
  never parses JSON, and a tick reads at most one command (``CMD_PER_TICK``).  Parsing JSON
  in the C program was rejected: a second parser of untrusted input, in C, in the real-time
  process, for requests an operator sends a few times a minute.  **Flow control**: at most ``CMD_IN_FLIGHT`` (one)
  request is forwarded and waiting for its result; the others are refused at once as
  ``busy``, with a reply (``commands["busy"]``; ``stop`` never is), and one whose result has
  not come within ``CMD_RESULT_TIMEOUT`` is answered as lost (``commands["lost"]``).  The
  program queues its messages and holds the commands while its queue is nearly full
  (``OUTQ_SLOTS`` of birthsim_rt_main.c), so no result and no fault, state or command event
  is dropped on the way back (the report's ``messages_lost``, ``message_queue``);
- **the driver** (``--driver NAME``, ``--driver-arg TEXT``): one of the rig I/O drivers
  compiled into the program (its ``--describe`` lists them; an unknown one is refused in one
  line naming them).  ``udp``, the default, runs on the session above; another
  (``example-daq``: the worked example's DAQ driver on its simulated board) opens its own
  I/O from its argument, and the session is a :class:`DriverRig` (no socket, no session file);
- **the log**: :class:`~birthsim.rt.ticklog.Writer` writes the header (the columns of the
  Python loop, :data:`~birthsim.rt.control_loop.COLUMNS`) and the events, and fsyncs; the
  program appends the records to ``BASE.bin`` (the inherited file), filling each column
  from the source this module maps it to by name (:func:`column_map`);
- **signals**: SIGINT and SIGTERM are forwarded to the program, which stops cleanly (state
  STOP, the safe state three times, the log flushed).  Nothing is restarted; the program's
  exit status is reported, and the report ``BASE.report.json`` has the Python loop's keys.

If the program dies, the rig's own command timeout applies its safe state (the watchdog of
``python -m birthsim.rig``).
"""
from __future__ import annotations

import json
import logging
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from birthsim_models import layout as L

from .. import record, sensing, valve_maps
from . import command as command_mod, protocol, session, ticklog
from .command import CommandChannel
from .control_loop import ControlLoop, force_readout, run_valve_maps
from .safety import FaultBook
from .tick import pack_cfg, pack_command
from .config import (CMD_BUDGET_FRACTION, CMD_DROP_PER_TICK, CMD_IN_FLIGHT, CMD_PER_TICK, CMD_QUEUE_MAX,
                     CMD_RESULT_TIMEOUT)

log = logging.getLogger("birthsim.loop")

SETUP_VERSION = 1.0          # birthsim_rt_main.c SETUP_VERSION: the layout of the setup stream
MSG_CMD, MSG_STOP, MSG_STATUS = 2, 3, 4
MSG_READY, MSG_TICK, MSG_STATUS_REPLY, MSG_REPORT = 10, 11, 12, 13
SRC_NAN, SRC_SHELL, SRC_IN, SRC_OUT = 0, 1, 2, 3
READY_TIMEOUT = 10.0         # s for the program to read its setup and report its real-time setup  [own]
STOP_TIMEOUT = 5.0           # s for the program to stop after a forwarded signal before it is killed  [own]
POLL = 0.05                  # s between the supervisor's checks of the program  [own]
CTL_PER_WAKE = 256           # messages of the program read at most before the command channel is looked at again  [own]
SCHED_KEYS = L.SCHED.names
# Python loop column -> tick_out element, where the names differ (the rest are the same name or the shell's)
OUT_ALIASES = {"faults": "active", **{n: f"est_{n}" for n in ("y1", "y2", "v1", "v2")},
               **{n: f"ref_{n}" for n in ("y_d1", "y_d2", "v_d1", "v_d2", "K_pneud1", "K_pneud2")},
               **{n: f"sched_{n}" for n in SCHED_KEYS}}


class EngineError(RuntimeError):
    """The C program is missing, stale, or did not start."""


def program_path(lib) -> Path:
    """``build/bin/birthsim-rt`` next to the library's ``build/lib``."""
    return Path(lib.path).resolve().parent.parent / "bin" / "birthsim-rt"


def describe(program: Path, lib) -> dict:
    """The program's ``--describe`` (its vectors' names and sizes), checked against the library's sources."""
    if not program.is_file() or not os.access(program, os.X_OK):
        raise EngineError(f"{program} does not exist: run `make rt`")
    try:
        out = subprocess.run([str(program), "--describe"], capture_output=True, text=True, timeout=10, check=True)
        d = json.loads(out.stdout)
    except (subprocess.SubprocessError, OSError, ValueError) as exc:
        raise EngineError(f"{program} --describe failed ({exc}): run `make rt`") from None
    if d.get("hash") != lib.manifest["content_hash"]:
        raise EngineError(f"{program} was built from other sources than generated/ (hash {d.get('hash', '?')[:16]}, "
                          f"library {lib.manifest['content_hash'][:16]}): run `make rt`")
    want = {"setup_version": SETUP_VERSION, "tick_cfg_n": L.TICK_CFG.size, "sense_n": L.SENSE.size,
            "tick_in_n": L.TICK_IN.size, "tick_out_n": L.TICK_OUT.size, "tick_cmd_n": L.TICK_CMD.size,
            "tick_event_n": L.TICK_EVENT.size}
    bad = {k: (d.get(k), v) for k, v in want.items() if d.get(k) != v}
    if bad:
        raise EngineError(f"{program} does not match models/layout.py ({bad}): run `make rt`")
    return d


def column_map(columns, shell_names) -> tuple[np.ndarray, list[str]]:
    """Where the program takes each log column from: ``(source, index)`` pairs, and the columns left NaN.

    A column is the shell's value of that name (timing, the last sample), else the ``tick_out``
    element of that name or its alias (:data:`OUT_ALIASES`), else NaN.
    """
    shell = {n: i for i, n in enumerate(shell_names)}
    out = {n: i for i, n in enumerate(L.TICK_OUT.names)}
    pairs, unfilled = [], []
    for name in columns:
        if name in shell:
            pairs.append((SRC_SHELL, shell[name]))
        elif OUT_ALIASES.get(name, name) in out:
            pairs.append((SRC_OUT, out[OUT_ALIASES.get(name, name)]))
        else:
            pairs.append((SRC_NAN, 0))
            unfilled.append(name)
    return np.array(pairs, float).reshape(-1), unfilled


def setup_bytes(cfg, duration, key: bytes, tick_cfg, sense, p, vmap, cols) -> bytes:
    """The program's setup stream (birthsim_rt_main.c's header comment), float64 little-endian."""
    head = [SETUP_VERSION, cfg.rate_hz, duration, float(cfg.rt_priority), cfg.spin, cfg.flush_interval,
            1.0 if cfg.rt_priority > 0 else 0.0,          # mlockall with SCHED_FIFO, as timing.setup_realtime
            tick_cfg.size, sense.size, p.size, vmap.size, cols.size // 2]
    parts = [np.array(head, float), np.frombuffer(key, np.uint8).astype(float), tick_cfg, sense, p, vmap, cols]
    return np.concatenate([np.asarray(x, "<f8").reshape(-1) for x in parts]).tobytes()


class DriverRig:
    """The rig of a driver other than ``udp`` (``--driver NAME``): birthsim-rt opens it itself (its ``--driver-arg``);
    no socket, no session file, no key (what :class:`CEngine` reads of a rig: :meth:`describe`, :meth:`log_columns`,
    ``sock``, ``key``, ``local_port``, :meth:`record_owner`, :meth:`close`)."""

    sock = None
    local_port = None
    key = bytes(32)                # no session: the setup's key slot, unused by the driver

    def __init__(self, name: str, arg: str | None):
        self.name, self.arg = name, arg

    def describe(self) -> dict:
        return {"backend": "driver", "driver": self.name, "driver_arg": self.arg}

    def log_columns(self) -> tuple:
        return ()

    def record_owner(self, **info) -> None:
        """No session, so no lock file to record the loop's command port in (``RigInterface.record_owner``)."""
        return None

    def close(self) -> None:
        return None


def check_driver(name: str, desc: dict) -> str:
    """``--driver NAME`` against the drivers compiled into the program (its ``--describe``); refused in one line."""
    known = desc.get("drivers", ["udp"])
    if name not in known:
        raise EngineError(f"--driver {name!r}: unknown driver; birthsim-rt has {', '.join(known)}")
    return name


class _TickView:
    """What the Python loop's formatters read of a tick (:class:`~birthsim.rt.tick.CTick`'s interface):
    the ``tick_out`` and events of a tick the program ran, and the command it was given."""

    def __init__(self):
        self.out = np.full(L.TICK_OUT.size, np.nan)
        self.events = np.zeros((0, L.TICK_EVENT.size))
        self.cmd = np.zeros(L.TICK_CMD.size)

    def get(self, name):
        return self.out[L.TICK_OUT[name]]

    def n_events(self) -> int:
        return len(self.events)


def _packet_cause(code: int, n: float, version: float, seq: float) -> str:
    """The cause of a packet fault from what the program reports of the first malformed datagram (the
    wording of :func:`birthsim.rt.protocol.decode`)."""
    kind = protocol.ERROR_KINDS[code - 1] if 1 <= code <= len(protocol.ERROR_KINDS) else f"code {code}"
    if kind == "version":
        return f"{kind}: protocol version {version:g}, this end speaks {protocol.PROTOCOL_VERSION}"
    if kind == "crc":
        return f"{kind}: CRC mismatch on seq {seq:g}"
    if kind in ("short", "truncated", "oversize"):
        return f"{kind}: datagram of {n:g} bytes"
    return f"{kind}: malformed datagram of {n:g} bytes (seq {seq:g})"


class CEngine:
    """Start, feed and supervise ``birthsim-rt`` for one run; :meth:`run` returns the report.

    Parameters
    ----------
    lib : Library
        The loaded library (manifest, valve map, the starting request's checks).
    cfg : LoopConfig
        The loop's settings.
    rig : UdpRig
        The session with the rig (its socket is handed to the program).
    log_base : str, optional
        The tick log.
    duration : float
        s (0: until stopped).
    command_port : int, optional
        The command channel's port (None: none).
    p : ndarray
        Controller parameters.
    port_file : str, optional
        Also write the control file here.
    meta : dict, optional
        Extra header entries of the log.
    ctl_valve_map : ValveMap, optional
        The map the controller inverts (default: the synthesized map); sent in the setup stream.
    """

    def __init__(self, lib, cfg, rig, log_base=None, duration=0.0, command_port=None, p=None, port_file=None,
                 meta=None, ctl_valve_map=None, driver="udp", driver_arg=None):
        from birthsim_models import params as _params

        from ..errors import InfeasibleGainsError, WorkspaceError  # noqa: F401  (raised by the checks below)
        from ..feasibility import check as check_gains
        from ..workspace import check_cartesian
        self.lib, self.cfg, self.rig = lib, cfg, rig
        self.ctl_map = ctl_valve_map if ctl_valve_map is not None else valve_maps.default()
        self.p = np.ascontiguousarray(_params.defaults() if p is None else _params.validate(p))
        self.duration = duration
        self.program = program_path(lib)
        self.desc = describe(self.program, lib)
        self.driver, self.driver_arg = check_driver(driver, self.desc), driver_arg
        # the starting request must be feasible: refuse to start otherwise (as ControlLoop)
        q = check_cartesian(lib, np.array([cfg.x_cd, cfg.y_cd]), self.p, what="reference")
        check_gains(lib, q, L.SCHED.pack({n: getattr(cfg, n) for n in SCHED_KEYS}), self.p, what="schedule",
                    controller=cfg.controller)
        ControlLoop._check_K(np.array([cfg.K_pneud1, cfg.K_pneud2], float))
        from .control_loop import check_start_load
        check_start_load(lib, cfg, q, L.SCHED.pack({n: getattr(cfg, n) for n in SCHED_KEYS}), self.p, self.ctl_map)
        self.log_base = log_base
        self.port_file = port_file
        self.meta = meta or {}
        from .control_loop import COLUMNS
        self.columns = [*COLUMNS, *rig.log_columns()]
        self.colmap, self.unfilled = column_map([c[0] for c in self.columns], self.desc["shell"])
        self.cmd = CommandChannel(command_port) if command_port is not None else None
        self.writer = None
        if log_base:
            meta = {"kind": "loop", "engine": "c", "program": str(self.program), "driver": self.driver,
                    "driver_arg": self.driver_arg, "config": asdict(cfg),
                    "rig": rig.describe(), "duration": duration, "protocol_version": protocol.PROTOCOL_VERSION,
                    "library_hash": lib.manifest["content_hash"], "params": record.params_table(self.p),
                    "valve_maps": run_valve_maps(self.ctl_map, rig), "versions": record.versions(),
                    "fault_kinds": list(L.FAULT_KINDS), "fault_bits": {k: 1 << i for i, k in enumerate(L.FAULT_KINDS)},
                    "states": dict(enumerate(L.LOOP_STATES)), "columns_unfilled": self.unfilled, **self.meta}
            self.writer = ticklog.Writer(log_base, self.columns, meta, cfg.flush_interval, cfg.fsync_interval,
                                         clock=time.monotonic)
        # busy: refused because a request was in flight (CMD_IN_FLIGHT); lost: no result within CMD_RESULT_TIMEOUT
        self.commands = {"accepted": 0, "refused": 0, "status": 0, "malformed": 0, "unauthorized": 0,
                         "budget_ticks": 0, "busy": 0, "lost": 0}
        self._throttle = ticklog.Throttle()
        self._pending = {}            # request id -> [addr, request, fields, tick_cmd]: forwarded, no result yet
        self._sent_at = {}            # request id -> time.monotonic() of its forwarding (CMD_RESULT_TIMEOUT)
        self._next_id = 1
        self._current = None
        self._k = 0                   # the newest tick index the program reported
        self.ctick = _TickView()
        self.last = None              # the newest sensor sample the program reported (for the causes)
        self._pkt_cause = ""
        self._internal_cause = ""
        self.faults = FaultBook(self._event)
        self._status = None
        self._dropped_seen = {k: 0 for k in protocol.DROP_KINDS}
        self._control_files = []
        self._stop_reason = None
        self._signal = None
        self.child = None

    # ---------------------------------------------------------------- events and replies
    def _event(self, **fields):
        level = logging.WARNING if fields.get("event") == "fault" else logging.INFO
        log.log(level, "%s", " ".join(f"{k}={v}" for k, v in fields.items()))
        if self.writer is not None:
            self.writer.event(**fields)

    # The Python loop's own wording of causes and replies, run on this object (it has what they read:
    # cfg, last, ctick, _pkt_cause, _internal_cause, _to_tick, commands, cmd, _event): one text for both engines.
    cause = ControlLoop.cause
    _reply = ControlLoop._reply
    _handle = ControlLoop._handle
    _answer = ControlLoop._answer        # count, log and send a reply, as the Python loop does
    _count_drops = ControlLoop._count_drops   # requests without the token: counted, one event a second

    def _cmd_status(self, fields, t, k):
        """``status``: forwarded; answered from the program's status message."""
        self._forward(MSG_STATUS, fields)
        return None

    def _cmd_stop(self, fields, t, k):
        """``stop``: forwarded once (never refused as busy: a flood of stops must not fill the socketpair);
        the program ends after its current tick."""
        if self._stop_reason is None:
            self._send(MSG_STOP, 0)
        self._stop_reason = "stop command"
        return {"ok": True, "note": "stopping"}

    # command name -> handler: the Python loop's (its checks and messages), status and stop served here
    _COMMANDS = {**ControlLoop._COMMANDS, "status": _cmd_status, "stop": _cmd_stop}

    def _to_tick(self, kind: str, values: dict, t: float, k: int, fields: dict):
        """A decoded command for the program's tick (tick.pack_command, as the Python loop packs it);
        its reply comes with that tick."""
        self._forward(MSG_CMD, fields, pack_command(np.zeros(L.TICK_CMD.size), kind, values))
        return None

    def _forward(self, typ, fields, vec=None):
        rid = self._next_id
        self._next_id += 1
        self._pending[rid] = [None, None, fields, vec]        # addr and request filled by _request
        self._sent_at[rid] = time.monotonic()
        self._current = rid
        self._send(typ, rid, *([] if vec is None else [vec]))

    def _request(self, item):
        """One datagram of the command channel: refused here, or forwarded to the program's tick."""
        kind, addr, req, err = item
        k = self._k
        t = k * self.cfg.period
        if kind != command_mod.REQUEST:    # the owner's malformed request (one without the token never comes here)
            self.commands[kind] += 1
            n = self._throttle(f"command {kind}", t)
            if n:
                self._event(t=t, k=k, event="command_refused", kind=kind, count=n, cause=err,
                            sender=f"{addr[0]}:{addr[1]}")
            self.cmd.reply(addr, {"ok": False, "error": err})
            return
        if len(self._pending) >= CMD_IN_FLIGHT and req.get("cmd") != "stop":
            self._busy(addr, req, t, k)
            return
        self._current = None
        try:
            rep = self._handle(req, t, k)
        except Exception as exc:         # a bad request must never stop the loop
            rep = {"ok": False, "error": f"{exc.__class__.__name__}: {exc}"}
        if rep is not None:
            self._answer(addr, req, rep, t, k)
        elif self._current is not None:          # forwarded: answered when the program reports its tick
            self._pending[self._current][:2] = [addr, req]

    def _busy(self, addr, req, t, k):
        """Refused, with a reply, because a request is in flight to the program (the credit: CMD_IN_FLIGHT).
        Counted; one ``command_refused`` event a second with the count (ticklog.Throttle), as other refusals."""
        self.commands["busy"] += 1
        n = self._throttle("command busy", t)
        if n:
            self._event(t=t, k=k, event="command_refused", kind="busy", count=n,
                        cause="busy: a request in flight to birthsim-rt", sender=f"{addr[0]}:{addr[1]}")
        rep = {"ok": False, "error": f"busy: {CMD_IN_FLIGHT} request(s) in flight to birthsim-rt's tick; "
                                     "send again after its reply"}
        if "id" in req:
            rep["id"] = req["id"]
        self.cmd.reply(addr, rep)

    def _expire(self):
        """A forwarded request with no result within CMD_RESULT_TIMEOUT (the program's queue overflowed, or it
        stalled): answered as lost, counted, its credit returned."""
        now = time.monotonic()
        for rid in [r for r, t0 in self._sent_at.items() if now - t0 > CMD_RESULT_TIMEOUT]:
            self._sent_at.pop(rid)
            entry = self._pending.pop(rid, None)
            if entry is None:
                continue
            self.commands["lost"] += 1
            addr, req = entry[:2]
            if addr is not None:
                self._answer(addr, req, {"ok": False, "error": f"no result from birthsim-rt within "
                                                               f"{CMD_RESULT_TIMEOUT:g} s (CMD_RESULT_TIMEOUT)"},
                             self._k * self.cfg.period, self._k)

    def _send(self, typ, rid, *vecs):
        msg = np.concatenate([np.array([typ, rid], float), *[np.asarray(v, float) for v in vecs]])
        try:
            self.ctl.send(msg.astype("<f8").tobytes())
        except OSError as exc:
            log.warning("cannot reach birthsim-rt: %s", exc)

    # ---------------------------------------------------------------- messages from the program
    def _message(self, data: bytes):
        if len(data) < 8:
            return None, None
        typ = struct.unpack_from("<d", data)[0]
        if typ in (MSG_READY, MSG_REPORT):
            return typ, json.loads(data[8:].decode("utf-8"))
        v = np.frombuffer(data, "<f8")
        if typ == MSG_TICK:
            k, t, rid, n_ev = int(v[1]), float(v[2]), int(v[4]), int(v[5])
            self._k = k
            code, nbytes, version, seq = v[6:10]
            i0 = 10 + L.TICK_IN.size
            inp = v[10:i0]
            ct = self.ctick
            ct.out = v[i0:i0 + L.TICK_OUT.size].copy()
            ct.events = v[i0 + L.TICK_OUT.size:].reshape(n_ev, L.TICK_EVENT.size)
            if inp[L.TICK_IN["new_sample"]] == 1:
                self.last = SimpleNamespace(volts=inp[L.TICK_IN["volts"]].copy(), pose=inp[L.TICK_IN["pose"]].copy(),
                                            tracker_age=float(inp[L.TICK_IN["tracker_age"]]))
            if ct.out[L.TICK_OUT["pkt_new_cause"]] == 1 and code == code:
                self._pkt_cause = _packet_cause(int(code), nbytes, version, seq)
            reply = None
            if rid > 0 and rid in self._pending:
                self._sent_at.pop(rid, None)
                addr, req, fields, vec = self._pending.pop(rid)
                ct.cmd = vec
                reply = (addr, req, self._reply(req["cmd"], fields, t, k))
            self.faults.events(self, ct, t, k, reply)
        elif typ == MSG_STATUS_REPLY:
            st = dict(zip(self.desc["status"], v[2:].tolist(), strict=True))
            self._status = st
            for kind in protocol.DROP_KINDS:
                n = int(st[f"drop_{kind}"])
                if n > self._dropped_seen[kind]:
                    self._event(event="rx_dropped", kind=kind, count=n - self._dropped_seen[kind],
                                cause=f"{kind}: dropped by birthsim-rt (not the session's)")
                    self._dropped_seen[kind] = n
            self._k = int(st["k"])
            rid = int(v[1])
            if rid > 0 and rid in self._pending:
                self._sent_at.pop(rid, None)
                addr, req, _, _ = self._pending.pop(rid)
                self._answer(addr, req, self._status_reply(st), self._k * self.cfg.period, self._k)
        return typ, None

    def _status_reply(self, st) -> dict:
        return {"ok": True, "state": L.LOOP_STATES[int(st["state"])], "k": int(st["k"]), "t": st["k"] * self.cfg.period,
                "faults_active": [n for i, n in enumerate(L.FAULT_KINDS) if int(st["active"]) >> i & 1],
                "latched": [n for i, n in enumerate(L.FAULT_KINDS) if int(st["latched"]) >> i & 1],
                "overruns": int(st["overruns"]), "missed_deadlines": int(st["missed_deadlines"]),
                "packet_errors": {k: int(st[f"pkt_{k}"]) for k in protocol.ERROR_KINDS if st.get(f"pkt_{k}")},
                "rx_dropped": {k: int(st[f"drop_{k}"]) for k in protocol.DROP_KINDS}, "commands": self.commands,
                **force_readout([st[n] for n in L.F_HAT.names]), "engine": "c"}

    # ---------------------------------------------------------------- run
    def _on_signal(self, signum, frame):
        self._signal = signal.Signals(signum).name
        if self.child is not None and self.child.poll() is None:
            self.child.send_signal(signum)

    def _start(self):
        """Start the program with the session socket, the control socketpair and the log file; its setup."""
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.ctl = ours
        fds = [theirs.fileno()]
        argv = [str(self.program), "--driver", self.driver, "--ctl-fd", str(fds[0])]
        if self.driver_arg is not None:
            argv += ["--driver-arg", self.driver_arg]
        if self.rig.sock is not None:
            fds.append(self.rig.sock.fileno())
            argv += ["--udp-fd", str(fds[-1])]
        if self.writer is not None:
            fds.append(self.writer._bin.fileno())
            argv += ["--log-fd", str(fds[-1])]
        self.child = subprocess.Popen(argv, stdin=subprocess.PIPE, pass_fds=fds)
        theirs.close()
        vmap = self.lib.driver.valve_map("map_ctl", self.ctl_map)   # the controller's map, as CTick
        # the tick's vectors packed as the Python loop packs them (rt/tick.py CTick)
        sense = sensing.pack(sensing.PressureSensor(), sensing.Tracker(), self.cfg.estimator)
        setup = setup_bytes(self.cfg, self.duration, self.rig.key, pack_cfg(self.cfg, self.lib), sense, self.p,
                            np.asarray(vmap, float), self.colmap)
        try:
            self.child.stdin.write(setup)
            self.child.stdin.close()
        except BrokenPipeError:
            pass
        r, _, _ = select.select([self.ctl], [], [], READY_TIMEOUT)
        if not r:
            self.child.kill()
            raise EngineError(f"{self.program} did not start within {READY_TIMEOUT:g} s")
        data = self.ctl.recv(65536)
        msg = self._message(data) if data else None
        if not msg or msg[0] != MSG_READY:
            rc = self.child.wait(timeout=STOP_TIMEOUT)
            raise EngineError(f"{self.program} exited with status {rc} before its first tick (its message above)")
        return msg[1]

    def _write_control_file(self):
        ports = {"command_port": self.cmd.port if self.cmd else None, "local_port": self.rig.local_port,
                 "pid": os.getpid(), "engine_pid": self.child.pid, "token": self.cmd.token if self.cmd else None}
        paths = ([self.port_file] if self.port_file else []) + \
            ([session.default_control_path(self.cmd.port)] if self.cmd else [])
        for path in paths:
            session.write_private(path, json.dumps(ports))
            self._control_files.append(path)
        # in the session's lock file, for a --take-over by the next loop on this rig (rt/session.py)
        self.rig.record_owner(command_port=self.cmd.port if self.cmd else None,
                              control_file=str(paths[-1]) if self.cmd else None)

    def run(self) -> dict:
        """Start the program, serve the command channel and the program's messages until it exits; the report."""
        installed = {}
        for sg in (signal.SIGINT, signal.SIGTERM):
            try:
                installed[sg] = signal.signal(sg, self._on_signal)
            except ValueError:           # not the main thread
                pass
        report_c, ready = None, {}
        try:
            try:
                ready = self._start()
            except BaseException:
                self._abort()
                raise
            self._write_control_file()
            self._event(t=0.0, k=0, event="start", engine="c", program=str(self.program), pid=self.child.pid,
                        controller=self.cfg.controller, rate_hz=self.cfg.rate_hz, realtime=ready.get("realtime"),
                        command_port=self.cmd.port if self.cmd else None, rig=self.rig.describe())
            report_c = self._serve()
        finally:
            rc = self._reap()
            for sg, h in installed.items():
                signal.signal(sg, h)
        return self._shut_down(report_c, rc, ready)

    def _serve(self):
        socks = [self.ctl] + ([self.cmd.sock] if self.cmd else [])
        report_c = None
        while True:
            r, _, _ = select.select(socks, [], [], POLL)
            if self.cmd is not None and self.cmd.sock in r:
                # what waits now, as a Python tick reads it: those without the token dropped unanswered
                # (CMD_DROP_PER_TICK a pass), the owner's forwarded; the tick reads one a tick from the socketpair
                self.cmd.drain(CMD_DROP_PER_TICK)
                for _ in range(CMD_QUEUE_MAX):
                    item = self.cmd.read()
                    if item is None:
                        break
                    self._request(item)
                self._count_drops(self._k * self.cfg.period, self._k)
            if self.ctl in r:
                gone = False
                for i in range(CTL_PER_WAKE):       # what the program queued: every message, in order
                    try:
                        data = self.ctl.recv(1 << 20, 0 if i == 0 else socket.MSG_DONTWAIT)
                    except BlockingIOError:
                        break
                    except OSError:
                        data = b""
                    if not data:            # the program closed its end: it exited
                        gone = True
                        break
                    typ, doc = self._message(data)
                    if typ == MSG_REPORT:
                        report_c = doc
                if gone:
                    break
            elif self.child.poll() is not None and not select.select([self.ctl], [], [], 0)[0]:
                break                       # exited, and nothing it sent is left unread (its end's EOF included)
            if self._sent_at:
                self._expire()
        return report_c

    def _abort(self):
        """The program did not start: release what was opened (the session file first: the rig sees the end)."""
        if self.child is not None and self.child.poll() is None:
            self.child.kill()
            self.child.wait()
        self.rig.close()
        if self.cmd is not None:
            self.cmd.close()
        if self.writer is not None:
            self.writer.event(event="exit", reason="birthsim-rt did not start")
            self.writer.close()

    def _reap(self) -> int:
        if self.child is None:
            return -1
        try:
            return self.child.wait(timeout=STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.child.kill()
            return self.child.wait()

    def _shut_down(self, rc_report, rc, ready) -> dict:
        for addr, _req, _, _ in list(self._pending.values()):
            if addr is not None:
                self.cmd.reply(addr, {"ok": False, "error": "the loop stopped before it carried out the request"})
        self._pending.clear()
        report = self.report(rc_report, rc, ready)
        self._event(t=report.get("duration_s", 0.0), k=report.get("ticks", 0), event="exit",
                    reason=report["stop_reason"], exit_status=rc)
        if self.writer is not None:
            self.writer.close()
            ticklog.write_report(self.log_base, report)
        if self.cmd is not None:
            self.cmd.close()
        self.ctl.close()
        for path in self._control_files[1 if self.port_file else 0:]:
            try:
                os.unlink(path)
            except OSError:
                pass
        self.rig.close()           # last: it ends the session and gives the rig's lock to a next loop
        log.info("timing report: %s", json.dumps(report.get("timing")))
        return report

    def report(self, c, rc, ready) -> dict:
        """The Python loop's report keys, from the program's report (names for its codes), plus the engine's."""
        base = {"kind": "loop", "engine": "c", "program": str(self.program), "driver": self.driver, "exit_status": rc,
                "commands": self.commands, "valve_maps": run_valve_maps(self.ctl_map, self.rig),
                "command_budget": {"per_tick": CMD_PER_TICK, "us": CMD_BUDGET_FRACTION * self.cfg.period * 1e6},
                "columns_unfilled": self.unfilled}
        if c is None:
            return {**base, "stop_reason": f"birthsim-rt exited with status {rc} without a report",
                    "realtime": ready.get("realtime")}
        faults = {n: c["fault_counts_by_bit"][i] for i, n in enumerate(L.FAULT_KINDS) if c["fault_counts_by_bit"][i]}
        states = {n: c["state_ticks_by_code"][i] for i, n in enumerate(L.LOOP_STATES)}
        reason = c["stop_reason"]
        if self._stop_reason and reason == "stop command":
            reason = self._stop_reason
        if self._signal and reason in ("SIGINT", "SIGTERM"):
            reason = self._signal
        out = {**base, "stop_reason": reason, "ticks": c["ticks"], "duration_s": c["duration_s"],
               "timing": c["timing"], "faults": faults, "first_fault_t": c["first_fault_t"],
               "packet_errors": c["packet_errors"], "rx_dropped": c["rx_dropped"], "state_ticks": states,
               "final_state": L.LOOP_STATES[c["final_state_code"]], "realtime": c["realtime"], "rx_tx": c["rx_tx"],
               "rows_written": c["rows_written"], "rows_lost": c.get("rows_lost"), "messages_lost": c["messages_lost"],
               "message_queue": c.get("message_queue"), "io": c.get("io")}
        self.commands["budget_ticks"] = 0        # one command a tick by construction (the socketpair queues the rest)
        return out


def main(a, cfg, lib, p, duration, ctl_map=None) -> int:
    """``--engine c`` of ``python -m birthsim.loop`` after its common checks; the exit status."""
    from ..errors import InfeasibleGainsError, WorkspaceError
    from .rig_io import BACKENDS
    if a.backend != "udp":
        print(f"error: --engine c talks to a rig over UDP (--backend udp) or through a driver of birthsim-rt "
              f"(--driver), not --backend {a.backend}",
              file=sys.stderr)
        return 2
    rig = None
    driver = a.driver if getattr(a, "driver", None) is not None else "udp"
    driver_arg = getattr(a, "driver_arg", None)
    try:
        check_driver(driver, describe(program_path(lib), lib))       # before a session is opened for nothing
        if driver == "udp":
            if driver_arg is not None:
                raise ValueError("--driver-arg: the udp driver takes none (its session comes from --rig)")
            rig = BACKENDS["udp"].from_args(a, cfg, lib, p)
        else:
            rig = DriverRig(driver, driver_arg)
        eng = CEngine(lib, cfg, rig, a.log, duration, None if a.command_port == -1 else a.command_port, p,
                      a.port_file, meta={"argv": a.argv}, ctl_valve_map=ctl_map, driver=driver, driver_arg=driver_arg)
    except (EngineError, InfeasibleGainsError, WorkspaceError, ValueError, OSError) as exc:
        if rig is not None:
            rig.close()
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        report = eng.run()
    except EngineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    rc = report.get("exit_status", 0)
    if rc != 0:
        print(f"error: birthsim-rt exited with status {rc}", file=sys.stderr)
        return 1
    return 0
