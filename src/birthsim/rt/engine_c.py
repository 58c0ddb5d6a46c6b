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
  ``stop`` are answered from the program's status.  The tick never parses JSON, and a tick
  reads at most one command (``CMD_PER_TICK``).  Parsing JSON in the C program was rejected:
  a second parser of untrusted input, in C, in the real-time process, for requests an
  operator sends a few times a minute;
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
import math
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

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L

from .. import record, sensing
from . import command as command_mod, protocol, session, ticklog
from .command import CommandChannel
from .config import CMD_BUDGET_FRACTION, CMD_PER_TICK, K_PNEUD_MAX, REF_DURATION_MAX

log = logging.getLogger("birthsim.loop")

SETUP_VERSION = 1.0          # birthsim_rt_main.c SETUP_VERSION: the layout of the setup stream
PATH_POINTS = 11             # points checked along a straight reference move (control_loop._straight_move)
MSG_CMD, MSG_STOP, MSG_STATUS = 2, 3, 4
MSG_READY, MSG_TICK, MSG_STATUS_REPLY, MSG_REPORT = 10, 11, 12, 13
SRC_NAN, SRC_SHELL, SRC_IN, SRC_OUT = 0, 1, 2, 3
READY_TIMEOUT = 10.0         # s for the program to read its setup and report its real-time setup  [own]
STOP_TIMEOUT = 5.0           # s for the program to stop after a forwarded signal before it is killed  [own]
POLL = 0.05                  # s between the supervisor's checks of the program  [own]
SCHED_KEYS = L.SCHED.names
REF_KEYS = ("x", "y", "K_pneud1", "K_pneud2", "duration")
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


def pack_tick_cfg(cfg, p) -> np.ndarray:
    """The tick's settings (layout ``tick_cfg``) from the loop's :class:`~birthsim.rt.config.LoopConfig`.

    Parameters
    ----------
    cfg : LoopConfig
        The loop's settings.
    p : ndarray
        Controller parameters (unused here; the tick reads them from its own input).

    Returns
    -------
    ndarray, shape (BIRTHSIM_TICK_CFG_N,)
    """
    ps = cfg.pressure
    values = {"period": cfg.period, "controller": float(controller_table.NAMES.index(cfg.controller)),
              "u_min": cfg.u_min, "u_max": cfg.u_max, "u_safe": cfg.u_safe, "sensor_timeout": cfg.sensor_timeout,
              "packet_age_max": cfg.packet_age_max, "tracker_timeout": cfg.tracker_timeout,
              "packet_fault_hold": cfg.packet_fault_hold, "arm_after": cfg.arm_after, "auto_recover": cfg.auto_recover,
              "stroke_margin": cfg.stroke_margin, "p_min": cfg.p_min, "p_max": cfg.p_max,
              "v_valid_lo": ps.v_valid_lo, "v_valid_hi": ps.v_valid_hi, "p_span": ps.span_pa,
              "p_v_zero": ps.v_zero, "p_v_span": ps.v_span, "tare_samples": float(cfg.tare_samples),
              "rig_fault_mask": float(protocol.RIG_FAULT_MASK), "ref_speed": cfg.ref_speed,
              "ref_min_time": cfg.ref_min_time, "ref_duration_max": REF_DURATION_MAX, "k_pneud_max": K_PNEUD_MAX,
              "path_points": float(PATH_POINTS), "x_cd": cfg.x_cd, "y_cd": cfg.y_cd, "K_pneud1": cfg.K_pneud1,
              "K_pneud2": cfg.K_pneud2, **{n: getattr(cfg, n) for n in SCHED_KEYS}}
    return L.TICK_CFG.pack(values)


def pack_sense(cfg) -> np.ndarray:
    """The estimator's settings (layout ``sense``), as :class:`~birthsim.rt.estimator.Estimator` packs them."""
    return sensing.pack(sensing.PressureSensor(), sensing.Tracker(), cfg.estimator)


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


def pack_command(req: dict):
    """A command-channel request as one ``tick_cmd`` vector; ``(vector, None)`` or ``(None, refusal)``."""
    cmd = req.get("cmd")
    fields = {k: v for k, v in req.items() if k not in ("cmd", "id", "token")}
    keys = SCHED_KEYS if cmd == "set" else REF_KEYS if cmd == "ref" else ()
    if cmd in ("set", "ref"):
        bad = set(fields) - set(keys)
        if bad or not fields:
            return None, f"{cmd} takes {', '.join(keys)}; got {sorted(fields) or 'nothing'}"
    v = np.zeros(L.TICK_CMD.size)
    v[L.TICK_CMD["kind"]] = L.TICK_COMMANDS.index(cmd)
    names = L.TICK_CMD.group_names("values")
    given = 0
    for k, val in fields.items():
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            try:
                val = float(val)
            except (TypeError, ValueError):
                return None, f"{k} = {val!r} is not a number"
        i = names.index(k)
        v[L.TICK_CMD[k]] = float(val)
        given |= 1 << i
    v[L.TICK_CMD["given"]] = given
    return v, None


def _named(vec, group):
    return {n: float(vec[L.TICK_OUT[n]]) for n in group}


def _check_text(out, prefix: str) -> str:
    """A path check's refusal (layout tick_check inside tick_out, ``prefix`` cmd_chk_ or arm_chk_)."""
    g = {e: float(out[L.TICK_OUT[f"{prefix}{e}"]]) for e in L.TICK_CHECK.names}
    code = L.TICK_CHECKS[int(g["code"])] if 0 <= g["code"] < len(L.TICK_CHECKS) else f"code {g['code']:g}"
    margins = ", ".join(f"{g[f'm{i + 1}']:.4g}" for i in range(5) if math.isfinite(g[f"m{i + 1}"]))
    return (f"{code} at x = {g['x']:.4f} m, y = {g['y']:.4f} m (y1 = {g['q1']:.4f} m, y2 = {g['q2']:.4f} m): element "
            f"{g['index']:g}, value {g['value']:.6g}; margins [{margins}] (each must be > 0); K_cl = "
            f"({g['K_cl1']:.1f}, {g['K_cl2']:.1f}) N/m")


def reply_of(cmd: str, out, k: int) -> dict:
    """The reply to a forwarded command, from the tick's result (``tick_out``: cmd_result and its numbers)."""
    res = int(out[L.TICK_OUT["cmd_result"]])
    name = L.TICK_RESULTS[res] if 0 <= res < len(L.TICK_RESULTS) else f"result {res}"
    state = L.LOOP_STATES[int(out[L.TICK_OUT["cmd_state"]])] if math.isfinite(out[L.TICK_OUT["cmd_state"]]) else "?"
    if name in ("ok", "reset_done", "safe_latched"):
        rep = {"ok": True, "k": k}
        if cmd == "set":
            rep["applied"] = {n: float(out[L.TICK_OUT[f"sched_{n}"]]) for n in SCHED_KEYS}
        elif cmd == "ref":
            t = _named(out, ("target_x", "target_y", "target_K1", "target_K2"))
            rep["applied"] = {"x": t["target_x"], "y": t["target_y"], "K_pneud1": t["target_K1"],
                              "K_pneud2": t["target_K2"]}
            rep["duration"] = float(out[L.TICK_OUT["cmd_duration"]])
            if state != "run":
                rep["note"] = f"the loop is {state}: the move runs meanwhile"
        elif cmd == "safe":
            rep["note"] = "safe state latched; send reset to re-arm"
        elif cmd == "reset":
            rep["note"] = "re-armed"
        return rep
    idx, val, bound = (float(out[L.TICK_OUT[n]]) for n in ("cmd_index", "cmd_value", "cmd_bound"))
    why = f"{cmd} refused: {name}"
    if name == "check":
        why += ": " + _check_text(out, "cmd_chk_")
    else:
        why += f" (element {idx:g}: value {val:.6g}, bound {bound:.6g})"
    return {"ok": False, "error": why, "result": name, "value": val, "bound": bound, "k": k}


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
    """

    def __init__(self, lib, cfg, rig, log_base=None, duration=0.0, command_port=None, p=None, port_file=None,
                 meta=None):
        from birthsim_models import params as _params

        from ..errors import InfeasibleGainsError, WorkspaceError  # noqa: F401  (raised by the checks below)
        from ..feasibility import check as check_gains
        from ..workspace import check_cartesian
        self.lib, self.cfg, self.rig = lib, cfg, rig
        self.p = np.ascontiguousarray(_params.defaults() if p is None else _params.validate(p))
        self.duration = duration
        self.program = program_path(lib)
        self.desc = describe(self.program, lib)
        # the starting request must be feasible: refuse to start otherwise (as ControlLoop)
        q = check_cartesian(lib, np.array([cfg.x_cd, cfg.y_cd]), self.p, what="reference")
        check_gains(lib, q, L.SCHED.pack({n: getattr(cfg, n) for n in SCHED_KEYS}), self.p, what="schedule",
                    controller=cfg.controller)
        for i, v in enumerate((cfg.K_pneud1, cfg.K_pneud2)):
            if not 0 < v <= K_PNEUD_MAX:
                raise ValueError(f"K_pneud{i + 1} = {v!r} N/m outside (0, {K_PNEUD_MAX:g}] N/m")
        self.log_base = log_base
        self.port_file = port_file
        self.meta = meta or {}
        from .control_loop import COLUMNS
        self.columns = [*COLUMNS, *rig.log_columns()]
        self.colmap, self.unfilled = column_map([c[0] for c in self.columns], self.desc["shell"])
        self.cmd = CommandChannel(command_port) if command_port is not None else None
        self.writer = None
        if log_base:
            meta = {"kind": "loop", "engine": "c", "program": str(self.program), "config": asdict(cfg),
                    "rig": rig.describe(), "duration": duration, "protocol_version": protocol.PROTOCOL_VERSION,
                    "library_hash": lib.manifest["content_hash"], "params": record.params_table(self.p),
                    "valve_maps": record.valve_maps(), "versions": record.versions(),
                    "fault_kinds": list(L.FAULT_KINDS), "fault_bits": {k: 1 << i for i, k in enumerate(L.FAULT_KINDS)},
                    "states": dict(enumerate(L.LOOP_STATES)), "columns_unfilled": self.unfilled, **self.meta}
            self.writer = ticklog.Writer(log_base, self.columns, meta, cfg.flush_interval, cfg.fsync_interval,
                                         clock=time.monotonic)
        self.commands = {"accepted": 0, "refused": 0, "malformed": 0, "unauthorized": 0, "budget_ticks": 0}
        self._throttle = ticklog.Throttle()
        self._pending = {}            # request id -> (addr, request)
        self._next_id = 1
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

    def _tick_events(self, k, t, out, events):
        """The tick's events (layout tick_event) as the Python loop logs them."""
        st = L.LOOP_STATES
        for ev in events:
            typ = L.TICK_EVENT_TYPES[int(ev[0])] if 0 <= ev[0] < len(L.TICK_EVENT_TYPES) else "none"
            if typ == "fault":
                kind = L.FAULT_KINDS[int(ev[1])]
                f = {n: float(out[L.TICK_OUT[f"f_{kind}_{n}"]]) for n in ("variant", "index", "value", "bound")}
                cause = (_check_text(out, "arm_chk_") if kind == "workspace" and ev[3] == 1 else
                         f"value {f['value']:.6g} against the bound {f['bound']:.6g} (element {f['index']:g}, "
                         f"variant {f['variant']:g})")
                self._event(t=t, k=k, event="fault", kind=kind, cause=cause, state_before=st[int(ev[2])])
            elif typ == "state":
                why = L.TICK_WHY[int(ev[3])] if 0 <= ev[3] < len(L.TICK_WHY) else str(ev[3])
                self._event(t=t, k=k, event="state", old=st[int(ev[1])], new=st[int(ev[2])], why=why)
            elif typ == "tare":
                self._event(t=t, k=k, event="tare", samples=int(out[L.TICK_OUT["tare_n"]]),
                            offset_pa=out[L.TICK_OUT["p_offset"]].tolist())
            elif typ == "arm":
                a, tg = out[L.TICK_OUT["arm"]].tolist(), out[L.TICK_OUT["target"]].tolist()
                self._event(t=t, k=k, event="arm", pos=a[0:2], target=tg[0:2], K_from=a[2:4], K_to=tg[2:4],
                            duration=a[4])

    def _request(self, item):
        """One datagram of the command channel: refused here, answered here, or forwarded to the tick."""
        kind, addr, req, err = item
        if kind != command_mod.REQUEST:
            self.commands[kind] += 1
            n = self._throttle(f"command {kind}", time.monotonic())
            if n:
                self._event(event="command_refused", kind=kind, count=n, cause=err, sender=f"{addr[0]}:{addr[1]}")
            self.cmd.reply(addr, {"ok": False, "error": err})
            return
        cmd = req.get("cmd")
        if cmd in ("status", "stop"):
            rid = self._new_id(addr, req)
            self._send(MSG_STATUS if cmd == "status" else MSG_STOP, rid)
            if cmd == "stop":
                self._stop_reason = "stop command"
                self._answer(rid, {"ok": True, "note": "stopping"})
            return
        if cmd not in L.TICK_COMMANDS[1:]:
            self._answer_now(addr, req, {"ok": False, "error": f"unknown cmd {cmd!r}: set, ref, status, reset, safe "
                                                               f"or stop"})
            return
        vec, why = pack_command(req)
        if vec is None:
            self._answer_now(addr, req, {"ok": False, "error": why})
            return
        rid = self._new_id(addr, req)
        self._send(MSG_CMD, rid, vec)

    def _new_id(self, addr, req) -> int:
        rid = self._next_id
        self._next_id += 1
        self._pending[rid] = (addr, req)
        return rid

    def _answer_now(self, addr, req, rep):
        self._pending[0] = (addr, req)
        self._answer(0, rep)

    def _answer(self, rid, rep):
        addr, req = self._pending.pop(rid)
        self.commands["accepted" if rep.get("ok") else "refused"] += 1
        if "id" in req:
            rep["id"] = req["id"]
        self._event(event="command", request={k: v for k, v in req.items() if k != "token"}, reply=rep)
        self.cmd.reply(addr, rep)

    def _send(self, typ, *values):
        parts = [np.array([typ, *values[:1]], float)] + [np.asarray(v, float) for v in values[1:]]
        try:
            self.ctl.send(np.concatenate(parts).astype("<f8").tobytes())
        except OSError as exc:
            log.warning("cannot reach birthsim-rt: %s", exc)

    # ---------------------------------------------------------------- messages from the program
    def _message(self, data: bytes):
        if len(data) < 8:
            return
        typ = struct.unpack_from("<d", data)[0]
        if typ in (MSG_READY, MSG_REPORT):
            return typ, json.loads(data[8:].decode("utf-8"))
        v = np.frombuffer(data, "<f8")
        if typ == MSG_TICK:
            k, t, rid, n_ev = int(v[1]), float(v[2]), int(v[4]), int(v[5])
            i0 = 6 + L.TICK_IN.size
            out = v[i0:i0 + L.TICK_OUT.size]
            ev = v[i0 + L.TICK_OUT.size:].reshape(n_ev, L.TICK_EVENT.size) if n_ev else []
            self._tick_events(k, t, out, ev)
            if rid > 0 and rid in self._pending:
                self._answer(rid, reply_of(self._pending[rid][1]["cmd"], out, k))
        elif typ == MSG_STATUS_REPLY:
            st = dict(zip(self.desc["status"], v[2:].tolist(), strict=True))
            self._status = st
            for kind in protocol.DROP_KINDS:
                n = int(st[f"drop_{kind}"])
                if n > self._dropped_seen[kind]:
                    self._event(event="rx_dropped", kind=kind, count=n - self._dropped_seen[kind],
                                cause=f"{kind}: dropped by birthsim-rt (not the session's)")
                    self._dropped_seen[kind] = n
            rid = int(v[1])
            if rid > 0 and rid in self._pending:
                self._answer(rid, self._status_reply(st))
        return typ, None

    def _status_reply(self, st) -> dict:
        return {"ok": True, "state": L.LOOP_STATES[int(st["state"])], "k": int(st["k"]), "t": st["k"] * self.cfg.period,
                "faults_active": [n for i, n in enumerate(L.FAULT_KINDS) if int(st["active"]) >> i & 1],
                "latched": [n for i, n in enumerate(L.FAULT_KINDS) if int(st["latched"]) >> i & 1],
                "overruns": int(st["overruns"]), "missed_deadlines": int(st["missed_deadlines"]),
                "packet_errors": {k: int(st[f"pkt_{k}"]) for k in protocol.ERROR_KINDS if st.get(f"pkt_{k}")},
                "rx_dropped": {k: int(st[f"drop_{k}"]) for k in protocol.DROP_KINDS}, "commands": self.commands,
                "engine": "c"}

    # ---------------------------------------------------------------- run
    def _on_signal(self, signum, frame):
        self._signal = signal.Signals(signum).name
        if self.child is not None and self.child.poll() is None:
            self.child.send_signal(signum)

    def _start(self):
        """Start the program with the session socket, the control socketpair and the log file; its setup."""
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.ctl = ours
        fds = [self.rig.sock.fileno(), theirs.fileno()]
        argv = [str(self.program), "--udp-fd", str(fds[0]), "--ctl-fd", str(fds[1])]
        if self.writer is not None:
            fds.append(self.writer._bin.fileno())
            argv += ["--log-fd", str(fds[2])]
        self.child = subprocess.Popen(argv, stdin=subprocess.PIPE, pass_fds=fds)
        theirs.close()
        from .. import valve_maps
        from ..loader import valve_map_vector
        vmap = valve_map_vector(valve_maps.default())          # the controller's map, as the generated calls default
        setup = setup_bytes(self.cfg, self.duration, self.rig.key, pack_tick_cfg(self.cfg, self.p),
                            pack_sense(self.cfg), self.p, np.asarray(vmap, float), self.colmap)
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
            ready = self._start()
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
                for _ in range(64):         # what waits now; the tick reads one a tick from the socketpair
                    item = self.cmd.read()
                    if item is None:
                        break
                    self._request(item)
            if self.ctl in r:
                try:
                    data = self.ctl.recv(1 << 20)
                except OSError:
                    data = b""
                if not data:                # the program closed its end: it exited
                    break
                typ, doc = self._message(data)
                if typ == MSG_REPORT:
                    report_c = doc
            elif self.child.poll() is not None:
                break
        return report_c

    def _reap(self) -> int:
        if self.child is None:
            return -1
        try:
            return self.child.wait(timeout=STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.child.kill()
            return self.child.wait()

    def _shut_down(self, rc_report, rc, ready) -> dict:
        for addr, _req in list(self._pending.values()):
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
        self.rig.close()
        for path in self._control_files[1 if self.port_file else 0:]:
            try:
                os.unlink(path)
            except OSError:
                pass
        log.info("timing report: %s", json.dumps(report.get("timing")))
        return report

    def report(self, c, rc, ready) -> dict:
        """The Python loop's report keys, from the program's report (names for its codes), plus the engine's."""
        base = {"kind": "loop", "engine": "c", "program": str(self.program), "exit_status": rc,
                "commands": self.commands,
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
               "rows_written": c["rows_written"], "messages_lost": c["messages_lost"]}
        self.commands["budget_ticks"] = 0        # one command a tick by construction (the socketpair queues the rest)
        return out


def main(a, cfg, lib, p, duration) -> int:
    """``--engine c`` of ``python -m birthsim.loop`` after its common checks; the exit status."""
    from ..errors import InfeasibleGainsError, WorkspaceError
    from .rig_io import BACKENDS
    if a.backend != "udp":
        print(f"error: --engine c talks to a rig over UDP (--backend udp), not --backend {a.backend}",
              file=sys.stderr)
        return 2
    rig = None
    try:
        rig = BACKENDS["udp"].from_args(a, cfg, lib, p)
        eng = CEngine(lib, cfg, rig, a.log, duration, None if a.command_port == -1 else a.command_port, p,
                      a.port_file, meta={"argv": a.argv})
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
