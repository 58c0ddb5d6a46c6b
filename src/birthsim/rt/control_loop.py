"""``python -m birthsim.loop``: the fixed-rate hardware control loop.

One tick (1 kHz by default; absolute deadlines, overruns counted, no catch-up bursts,
see :mod:`birthsim.rt.timing`):

1. **read** the rig (:mod:`birthsim.rt.rig_io`): the newest valid sensor datagram,
   rejected datagrams with their cause (malformed ones are ``packet`` faults; those not of
   the session -- another sender, a wrong tag, a replay -- are dropped and counted,
   ``rx_dropped``, without a fault);
2. **commands** from the command channel (:mod:`birthsim.rt.command`): at most
   ``CMD_DROP_PER_TICK`` datagrams read, those without the loop's token dropped unread and
   counted (no reply); then at most ``CMD_PER_TICK`` of the owner's requests, none started
   after ``CMD_BUDGET_FRACTION`` of the period (:mod:`birthsim.rt.config`); parsed here,
   ``status`` and ``stop`` answered here, the first ``set``, ``ref``, ``reset`` or ``safe``
   decoded into the tick's command vector (checked by the C call);
3. **one C call**, the control tick (``birthsim_tick`` of ``generated/birthsim_tick.c``,
   :mod:`birthsim.rt.tick`), in this order: the packet fault (held ``packet_fault_hold``);
   the new sample judged (NaN, ranges, pressure limits, a delayed datagram, the rig's own
   fault flags) and its pressures converted and tared; the **watchdog** (staleness of the
   link and the tracker, :mod:`birthsim.rt.safety`); the **estimate**
   (:mod:`birthsim.rt.estimator`: pistons from the tracker pose through the IKM,
   velocities, F_pneu and K_pneu; a pose without IKM, an estimate near a stroke end); the
   **command**, applied or refused with its reason and numbers (after every fault check,
   so that a reset is judged against all faults active now); the **control** -- the
   reference move at this tick (C^3 septic moves, ``joint_reference``) and one call of
   the generated controller, voltages clamped to [u_min, u_max]; the **supervisor**
   (WAIT -> RUN <-> SAFE -> STOP, latching, ``auto_recover``; an arming needs ``arm_after``
   of healthy data and ``arm_samples`` sensor datagrams received in a row with no fault, so
   a loop that receives nothing never arms) and, on entering RUN, the arming move from the
   measured position; the integrators advanced
   ``xi += T xi_dot`` over the periods since the last tick that ran;
4. the tick's events (faults, state changes, tare, arming) logged with their messages,
   formatted here from the tick's numbers; the command's reply;
5. **write** the four set-points (or the safe state), then **log** the tick.

At exit (duration, ``stop`` command, SIGINT, SIGTERM) the loop sends the safe state,
flushes its log and writes a timing report (``BASE.report.json``, also logged), and removes
its control file, then its session file, and gives the rig's lock up
(:mod:`birthsim.rt.session`).

**One loop per rig** (the ``udp`` backend): a loop started on a rig whose session another
loop holds is refused in one line naming that loop's pid and command port (exit status 2);
with ``--take-over`` it ends that loop's session first (the old loop goes SAFE, stops,
flushes its log and exits), then opens its own.

Bad input of the command line (a setting or a port out of its bounds, a ``--duration``
that is not 0 or a positive number of seconds, an existing ``--log``, a missing or stale
library) is refused in one line naming the value and the bound, exit status 2.

Two commands, by hand (two shells)::

    python -m birthsim.rig  --port 47000 --forces plateaus:F=50,period=4,n=2,start=2 --log runs/rt/rig
    python -m birthsim.loop --rig 127.0.0.1:47000 --command-port 47010 --duration 12 --log runs/rt/loop

and, while it runs, ``python -m birthsim.rt.command 47010 set K_clx=2250``.

``--ctl-valve-map FILE`` is the valve map the controller inverts (both engines: the C engine
receives it in its setup stream), ``--plant-valve-map FILE`` (``sim`` backend) the in-process
plant's; ``python -m birthsim.rig --plant-valve-map FILE`` is the rig process's.  The default
of each is the synthesized map; the log's header and the report record each map's file and
SHA-256 (``valve_maps``: ``controller``, and ``plant`` where the loop simulates the plant).
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
import time
from dataclasses import asdict

import numpy as np

from birthsim_models import layout as L

from .. import record, valve_maps
from ..errors import InfeasibleGainsError, InfeasibleLoadError, WorkspaceError
from ..feasibility import check as check_gains
from ..feasibility import check_load, directions
from ..workspace import check_cartesian
from ..loader import StaleLibraryError
from . import command as command_mod, protocol, session, ticklog
from .command import CommandChannel
from .config import (CMD_BUDGET_FRACTION, CMD_DROP_PER_TICK, CMD_PER_TICK, K_PNEUD_MAX, REF_DURATION_MAX,
                     ConfigError, LoopConfig, check_duration, check_loop, override, parse_params)
from .rig_io import BACKENDS, BackendModuleError, RigInterface, import_backend_module
from .rigsim import ForceError
from .safety import BIT, KINDS, RUN, STATE_NAMES, STOP, FaultBook
from .tick import RESULTS, CTick, check_message, pack_command
from .timing import GcPause, MonotonicClock, Stat, Ticker, VirtualClock, setup_realtime

log = logging.getLogger("birthsim.loop")

SCHED_KEYS = L.SCHED.names
REF_KEYS = ("x", "y", "K_pneud1", "K_pneud2", "duration")


def loop_columns():
    c = [("t", "s"), ("k", "-"), ("lateness", "s"), ("period", "s"), ("compute", "s"), ("busy", "s"),
         ("n_cmd", "-"), ("cmd_time", "s"), ("state", "-"), ("faults", "bits"), ("n_faults", "-"), ("n_pkt_err", "-"),
         ("rx_seq", "-"), ("t_rig", "s"), ("rx_age", "s"), ("age_bound", "s"), ("tracker_seq", "-"),
         ("tracker_age", "s"), ("rig_flags", "bits"), ("mono", "s")]
    c += [(f"V_{n}", "V") for n in ("p1", "n1", "p2", "n2")]
    c += [(f"P_{n}", "Pa") for n in ("p1", "n1", "p2", "n2")]
    c += [("x_m", "m"), ("y_m", "m"), ("y1_m", "m"), ("y2_m", "m")]
    c += [("y1", "m"), ("y2", "m"), ("v1", "m/s"), ("v2", "m/s"),
          ("F_pneu1", "N"), ("F_pneu2", "N"), ("K_pneu1", "N/m"), ("K_pneu2", "N/m")]
    c += [("x_cd", "m"), ("y_cd", "m"), ("y_d1", "m"), ("y_d2", "m"), ("v_d1", "m/s"), ("v_d2", "m/s"),
          ("K_pneud1", "N/m"), ("K_pneud2", "N/m")]
    for lay in (L.SCHED, L.VOLTAGES, L.XI, L.Z, L.GAINS):            # as the controller sees and returns them
        c += [(e.name, e.unit) for e in lay.elements]
    return c


COLUMNS = loop_columns()
COL = {n: i for i, (n, _) in enumerate(COLUMNS)}


def run_valve_maps(ctl_map, rig) -> dict:
    """The valve maps of a loop run (file, sha256, grid): the controller's, and the plant's where the backend
    simulates one (``sim``)."""
    plant = rig.describe().get("plant_valve_map")
    return {"controller": ctl_map.describe(), **({"plant": plant} if plant else {})}


def check_start_load(lib, cfg: LoopConfig, q, sched, p, ctl_map) -> None:
    """Refuse a start request that cannot hold ``cfg.load_force_max`` in every direction (InfeasibleLoadError)."""
    if cfg.load_force_max > 0:
        check_load(lib, q, sched, [cfg.K_pneud1, cfg.K_pneud2], directions(cfg.load_force_max), p, cfg.controller,
                   cfg.load_margin, ctl_map, f"start request under load_force_max = {cfg.load_force_max:g} N",
                   "refuse", cfg.load_margin_atm)


def load_refusal(loop, kind: str, values: dict) -> str | None:
    """Why a ``set`` or ``ref`` cannot hold ``loop.cfg.load_force_max`` at its target, or None.

    The request as it would apply (the tick's schedule and target with ``values`` put in); one the tick
    refuses anyway (not finite, outside the workspace, eq. 64 or the controller's tuning) is left to it,
    with its own message.  About 1-6 ms a request (LOAD_DIRECTIONS forces in batched library calls).
    """
    cfg = loop.cfg
    if cfg.load_force_max <= 0:
        return None
    sched, target = loop.ctick.get("sched").copy(), loop.ctick.get("target").copy()
    if not (np.all(np.isfinite(sched)) and np.all(np.isfinite(target))):     # no tick yet: the start request
        sched = L.SCHED.pack({n: getattr(cfg, n) for n in L.SCHED.names})
        target = np.array([cfg.x_cd, cfg.y_cd, cfg.K_pneud1, cfg.K_pneud2], float)
    names = L.SCHED.names if kind == "set" else ("x", "y", "K_pneud1", "K_pneud2")
    vec = sched if kind == "set" else target
    for n, v in values.items():
        if n in names:
            vec[names.index(n)] = v
    if not (np.all(np.isfinite(sched)) and np.all(np.isfinite(target)) and np.all(target[2:] > 0)):
        return None
    try:
        q = check_cartesian(loop.lib, target[:2], loop.p, what="reference")
        check_gains(loop.lib, q, sched, loop.p, controller=cfg.controller)
    except (InfeasibleGainsError, WorkspaceError, ValueError):
        return None
    try:
        check_load(loop.lib, q, sched, target[2:], directions(cfg.load_force_max), loop.p, cfg.controller,
                   cfg.load_margin, loop.ctl_map, f"{kind} under load_force_max = {cfg.load_force_max:g} N",
                   "refuse", cfg.load_margin_atm)
    except InfeasibleLoadError as exc:
        return str(exc)
    return None

def force_readout(F_hat) -> dict:
    """``{"F_hat_x": N, "F_hat_y": N}`` of a status reply (both engines): the observer's estimate of the
    external force on the end effector (layout ``f_hat``); null where it is not finite (no controller call yet)."""
    return {n: (float(v) if math.isfinite(float(v)) else None) for n, v in zip(L.F_HAT.names, F_hat, strict=True)}


def _refused(why: str) -> dict:
    """A command's refusal: ``{"ok": False, "error": why}``."""
    return {"ok": False, "error": why}


class ControlLoop:
    """The loop; :meth:`run` until the duration, a ``stop`` command or a signal."""

    def __init__(self, lib, cfg: LoopConfig, rig: RigInterface, clock=None, log_base=None, duration: float = 0.0,
                 command_port: int | None = None, p=None, port_file=None, meta=None, ctl_valve_map=None):
        from birthsim_models import params as _params
        check_loop(cfg)
        self.duration = check_duration(duration)
        if log_base:
            ticklog.check_new(log_base)
        self.lib, self.cfg, self.rig = lib, cfg, rig
        self.clock = clock or MonotonicClock(cfg.spin)
        self.p = np.ascontiguousarray(_params.defaults() if p is None else _params.validate(p))
        self.T = cfg.period
        self.log_base = log_base
        self.port_file = port_file
        self.meta = meta or {}
        # the starting request must be feasible: refuse to start otherwise (raises)
        target = np.array([cfg.x_cd, cfg.y_cd])
        sched = L.SCHED.pack({n: getattr(cfg, n) for n in L.SCHED.names})
        q = check_cartesian(lib, target, self.p, what="reference")
        check_gains(lib, q, sched, self.p, what="schedule", controller=cfg.controller)
        self._check_K(np.array([cfg.K_pneud1, cfg.K_pneud2], float))
        self.ctl_map = ctl_valve_map if ctl_valve_map is not None else valve_maps.default()
        check_start_load(lib, cfg, q, sched, self.p, self.ctl_map)
        self.ctick = CTick(lib, cfg, self.p, self.ctl_map)   # everything a tick computes: rt/tick.py, birthsim_tick.c
        self.faults = FaultBook(log_event=self._event)
        self.cmd = CommandChannel(command_port) if command_port is not None else None
        self.last = None                   # newest valid SensorSample
        self._stop = None
        self._pending = None               # the command of this tick for the C tick: (addr, request, fields)
        self._in_tick = False
        self._defer = False                # _handle called by _command inside a tick: the first command waits
        self._internal_cause = ""          # the exception of an internal fault (_guarded_tick)
        self.pkt_errors = {}
        self._pkt_cause = ""
        # accepted, refused (carried out or refused by the loop), status (answered, not a command), malformed
        # (the owner's, refused unparsed), unauthorized (without the token: dropped unread, no reply);
        # budget_ticks: ticks that stopped reading at the budget (more may have waited)
        self.commands = {"accepted": 0, "refused": 0, "status": 0, "malformed": 0, "unauthorized": 0,
                         "budget_ticks": 0}
        self.dropped = {k: 0 for k in protocol.DROP_KINDS}
        self._throttle = ticklog.Throttle()
        self.state_ticks = {n: 0 for n in STATE_NAMES.values()}
        self.stats = {n: Stat() for n in ("lateness", "jitter", "compute", "busy", "flush", "commands")}
        self._cmd_n, self._cmd_time = 0, 0.0
        self.writer = None
        self._warned_nodata = 0.0
        self._control_files = []
        self.k = 0
        if log_base:
            self._open_log()

    # ---------------------------------------------------------------- what the C tick holds
    @property
    def state(self) -> int:
        return int(self.ctick.get("state"))

    @property
    def sched(self) -> np.ndarray:
        """The schedule in use (layout ``sched``)."""
        return self.ctick.get("sched").copy()

    @property
    def xi(self) -> np.ndarray:
        return self.ctick.get("xi").copy()

    @property
    def U(self) -> np.ndarray:
        return self.ctick.get("U").copy()

    # ---------------------------------------------------------------- helpers
    def _event(self, **fields):
        level = logging.WARNING if fields.get("event") == "fault" else logging.INFO
        log.log(level, "%s", " ".join(f"{k}={v}" for k, v in fields.items()))
        if self.writer is not None:
            self.writer.event(**fields)

    @staticmethod
    def _check_K(K):
        for i, v in enumerate(K):
            if not (math.isfinite(v) and 0 < v <= K_PNEUD_MAX):
                raise ValueError(f"K_pneud{i + 1} = {v!r} N/m outside (0, {K_PNEUD_MAX:g}] N/m")

    def _signal(self, signum, frame):
        self._stop = signal.Signals(signum).name

    # ---------------------------------------------------------------- commands
    def _handle(self, req: dict, t: float, k: int) -> dict | None:
        """Carry out one command-channel request by its handler in :attr:`_COMMANDS`.

        Parameters
        ----------
        req : dict
            The request: ``cmd``, optionally ``id``, and the command's fields.
        t : float
            Loop time of this tick, s.
        k : int
            This tick's index.

        Returns
        -------
        dict or None
            The reply, ``{"ok": True, ...}`` or ``{"ok": False, "error": reason}``; an
            unknown ``cmd`` is refused with the list of known ones.  None: the request goes
            to this tick's C call (the first ``set``, ``ref``, ``reset`` or ``safe`` that
            :meth:`_command` reads inside a tick), its reply follows the call.  Called
            otherwise (between ticks, a second command of a tick), the C tick applies it at
            once (``birthsim_tick_command``).
        """
        cmd = req.get("cmd")
        fields = {kk: v for kk, v in req.items() if kk not in ("cmd", "id", "token")}
        handler = self._COMMANDS.get(cmd) if isinstance(cmd, str) else None
        if handler is None:
            *first, last = self._COMMANDS
            return _refused(f"unknown cmd {cmd!r}: {', '.join(first)} or {last}")
        return handler(self, fields, t, k)

    def _to_tick(self, kind: str, values: dict, t: float, k: int, fields: dict):
        """A decoded command for the C tick: deferred to this tick's call, or applied now (between ticks,
        or a second command of a tick); returns the reply, or None when deferred."""
        pack_command(self.ctick.cmd, kind, values)
        if self._defer and self._pending is None:
            self._pending = (kind, fields)
            return None
        self.ctick.command(t)
        rep = self._reply(kind, fields, t, k)
        self.faults.events(self, self.ctick, t, k)
        self.ctick.cmd[L.TICK_CMD["kind"]] = 0
        return rep

    def _reply(self, kind: str, fields: dict, t: float, k: int) -> dict:
        """The reply to a command the C tick carried out or refused (its ``cmd_*`` outputs)."""
        o = self.ctick
        res = RESULTS[int(o.get("cmd_result"))]
        state = int(o.get("cmd_state"))
        if res == "check":
            sched = o.cmd[L.TICK_CMD["sched"]] if kind == "set" else o.get("sched")
            if kind == "set":
                sched = np.where([f in fields for f in SCHED_KEYS], sched, o.get("sched"))
            return _refused(check_message(kind, o.get("cmd_chk"), sched, self.cfg.controller))
        if res == "moving":
            return _refused("a reference move is in progress; wait for its end")
        if res == "not_finite":
            name = L.TICK_CMD["values"].start + int(o.get("cmd_index"))
            return _refused(f"{L.TICK_CMD.names[name]} = {float(o.get('cmd_value'))!r} is not finite")
        if res == "k_range":
            return _refused(f"K_pneud{int(o.get('cmd_index')) + 1} = {np.float64(o.get('cmd_value'))!r} N/m outside "
                            f"(0, {K_PNEUD_MAX:g}] N/m")
        if res == "duration":
            return _refused(f"duration = {float(o.get('cmd_value'))!r} s is outside [0, {REF_DURATION_MAX:g}] s "
                            f"(REF_DURATION_MAX: one move at a time)")
        if res == "too_long":
            return _refused(f"the move would take {o.get('cmd_value'):g} s at ref_speed = {self.cfg.ref_speed:g} "
                            f"m/s, above REF_DURATION_MAX = {REF_DURATION_MAX:g} s")
        if res == "reset_stopping":
            return {"ok": False, "error": "the loop is stopping"}
        if res == "reset_active":
            bits = int(o.get("cmd_value"))
            return {"ok": False, "error": f"faults still active: {', '.join(kk for kk in KINDS if bits & BIT[kk])}"}
        if res == "reset_running":
            return {"ok": True, "note": "already running"}
        if res == "reset_done":
            return {"ok": True, "note": "reset: re-arming once the data has been healthy for arm_after"}
        if res == "safe_latched":
            return {"ok": True, "note": "safe state latched; send reset to re-arm"}
        if kind == "set":
            return {"ok": True, "applied": dict(zip(SCHED_KEYS, o.get("sched").tolist(), strict=True)), "k": k}
        if kind == "ref":
            x, y, K1, K2 = o.get("target").tolist()
            return {"ok": True, "applied": {"x": x, "y": y, "K_pneud1": K1, "K_pneud2": K2},
                    "duration": float(o.get("cmd_duration")), "k": k, "note": "" if state == RUN else
                    f"the loop is {STATE_NAMES[state]}: the move runs meanwhile"}
        return _refused(f"the tick refused {kind}: {res}")

    def _cmd_set(self, fields: dict, t: float, k: int) -> dict | None:
        """``set``: a new schedule (any of :data:`SCHED_KEYS`), checked by the tick against eq. (64) (or the
        controller's own tuning) along the rest of the reference; nothing changes if refused."""
        bad = set(fields) - set(SCHED_KEYS)
        if bad or not fields:
            return _refused(f"set takes {', '.join(SCHED_KEYS)}; got {sorted(fields) or 'nothing'}")
        values = {}
        for kk, v in fields.items():
            try:
                values[kk] = float(v)
            except (TypeError, ValueError):
                return _refused(f"{kk} = {v!r} is not a number")
        why = load_refusal(self, "set", values)
        if why:
            return _refused(why)
        return self._to_tick("set", values, t, k, fields)

    def _cmd_ref(self, fields: dict, t: float, k: int) -> dict | None:
        """``ref``: a C^3 move to a new target (any of :data:`REF_KEYS`), from where the reference is now.

        ``x``, ``y`` (m), ``K_pneud1``, ``K_pneud2`` (N/m): the new target, unnamed entries
        unchanged; ``duration`` (s): the shortest move wanted.  The tick refuses a move while
        one is in progress, a value that is not finite, a stiffness outside (0, K_PNEUD_MAX],
        a duration outside [0, REF_DURATION_MAX] (asked for, or needed at ``ref_speed``), a
        path outside the workspace or eq. (64).
        """
        bad = set(fields) - set(REF_KEYS)
        if bad or not fields:
            return _refused(f"ref takes {', '.join(REF_KEYS)}; got {sorted(fields) or 'nothing'}")
        values = {}
        try:
            for kk, v in fields.items():
                values[kk] = float(v)
                if kk != "duration" and not math.isfinite(values[kk]):   # the first one is named
                    values = {kk: values[kk]}
                    break
        except (TypeError, ValueError) as exc:
            return _refused(str(exc))
        why = load_refusal(self, "ref", values)
        if why:
            return _refused(why)
        return self._to_tick("ref", values, t, k, fields)

    def _cmd_status(self, fields: dict, t: float, k: int) -> dict:
        """``status``: state, time, schedule, target, fault and packet counters, and the force readout F_hat_x,
        F_hat_y (N: the controller's external-force observer, models/observer.py, at the last tick that ran the
        controller; null before one) (fields ignored)."""
        o = self.ctick
        x, y, K1, K2 = o.get("target").tolist()
        T0, T = float(o.get("move_t0")), float(o.get("move_T"))
        return {"ok": True, "state": STATE_NAMES[self.state], "t": t, "k": k, **force_readout(o.get("F_hat")),
                "sched": dict(zip(SCHED_KEYS, o.get("sched").tolist(), strict=True)),
                "target": {"x": x, "y": y, "K_pneud1": K1, "K_pneud2": K2},
                "moving": bool(T > 0 and t < T0 + T), "faults": self.faults.counts, "latched": self.faults.latched,
                "overruns": self.ticker.overruns if hasattr(self, "ticker") else 0,
                "packet_errors": self.pkt_errors, "rx_dropped": self.dropped, "commands": self.commands}

    def _cmd_reset(self, fields: dict, t: float, k: int) -> dict | None:
        """``reset``: re-arm after a latched fault, if no fault is active now (fields ignored)."""
        return self._to_tick("reset", {}, t, k, fields)

    def _cmd_safe(self, fields: dict, t: float, k: int) -> dict | None:
        """``safe``: the operator's safe state, latched until a ``reset`` (fields ignored)."""
        return self._to_tick("safe", {}, t, k, fields)

    def _cmd_stop(self, fields: dict, t: float, k: int) -> dict:
        """``stop``: end the run after this tick (safe state, log flushed; fields ignored)."""
        self._stop = "stop command"
        return {"ok": True, "note": "stopping"}

    # command name -> handler(self, fields, t, k); the order is the one the refusal of an unknown name lists
    _COMMANDS = {"set": _cmd_set, "ref": _cmd_ref, "status": _cmd_status, "reset": _cmd_reset, "safe": _cmd_safe,
                 "stop": _cmd_stop}

    def _commands(self, t, k):
        """Serve the command channel within this tick's budget (module docstring, step 2).

        First the socket is drained of what waits, at most ``CMD_DROP_PER_TICK`` datagrams
        (:meth:`CommandChannel.drain`): those without the token are dropped unread and
        unanswered, counted (``unauthorized``) and reported by a ``command_dropped`` event at
        most once a second with the count; the owner's wait in order in the channel's queue.
        Then at most ``CMD_PER_TICK`` of the owner's requests are served: the first always (the
        channel makes progress every tick, however slow the machine), the others only while
        less than ``CMD_BUDGET_FRACTION`` of the period went to commands.
        The count and the time spent go to the log (``n_cmd``, ``cmd_time``) and the report.
        """
        self._cmd_n, self._cmd_time = 0, 0.0
        ch = self.cmd
        if ch is None:
            return
        t0 = time.perf_counter()
        read = ch.drain(CMD_DROP_PER_TICK)
        self._count_drops(t, k)
        budget = CMD_BUDGET_FRACTION * self.T
        n = 0
        while n < CMD_PER_TICK and (n == 0 or time.perf_counter() - t0 < budget):
            item = ch.read()
            if item is None:
                break
            n += 1
            self._command(item, t, k)
        else:
            self.commands["budget_ticks"] += 1
        if n or read:                      # cmd_time: the drops' cost too; n_cmd: the owner's requests served
            self._cmd_n, self._cmd_time = n, time.perf_counter() - t0
            self.stats["commands"].add(self._cmd_time)

    def _count_drops(self, t, k):
        """The channel's drops without the token into ``commands["unauthorized"]``; a ``command_dropped``
        event at most once a second with the count (both engines)."""
        ch = self.cmd
        if ch.dropped != self.commands["unauthorized"]:
            self.commands["unauthorized"] = ch.dropped
            drop = ch.drop_report(t, self._throttle.interval)
            if drop:
                self._event(t=t, k=k, event="command_dropped", **drop)

    def _command(self, item, t, k):
        """Answer one of the owner's datagrams (:meth:`CommandChannel.read`): carry out a request, refuse a
        malformed one (the sender has the token: it gets its reply).

        Parameters
        ----------
        item : tuple
            ``(kind, addr, request, reason)`` from :meth:`CommandChannel.read`.
        t, k : float, int
            Loop time (s) and tick index.
        """
        kind, addr, req, err = item
        if kind != command_mod.REQUEST:
            self.commands[kind] += 1
            n = self._throttle(f"command {kind}", t)
            if n:                          # a flood of refusals is one event a second, with its count
                self._event(t=t, k=k, event="command_refused", kind=kind, count=n, cause=err,
                            sender=f"{addr[0]}:{addr[1]}")
            self.cmd.reply(addr, _refused(err))
            return
        self._defer = self._in_tick
        try:
            rep = self._handle(req, t, k)
        except Exception as exc:         # a bad request must never stop the loop
            rep = {"ok": False, "error": f"{exc.__class__.__name__}: {exc}"}
        finally:
            self._defer = False
        if rep is None:                  # answered after this tick's C call
            self._pending = (*self._pending, addr, req)
            return
        self._answer(addr, req, rep, t, k)

    def _answer(self, addr, req, rep, t, k):
        """Count, log and send the reply to a request (``status`` counted apart: it changes nothing).

        The ``command`` event goes to the events log; on stderr only with ``-v`` (a line to a
        terminal or a file costs the tick 20-250 us, the reply and the event's JSON 20 us).
        """
        self.commands["status" if req.get("cmd") == "status" else "accepted" if rep.get("ok") else "refused"] += 1
        shown = {kk: v for kk, v in req.items() if kk != "token"}
        if "id" in req:
            rep["id"] = req["id"]
        if self.cmd is not None and addr is not None:
            self.cmd.reply(addr, rep)
        if self.writer is not None:
            self.writer.event(t=t, k=k, event="command", request=shown, reply=rep)
        if log.isEnabledFor(logging.DEBUG):
            log.debug("t=%s k=%s event=command request=%s reply=%s", t, k, shown, rep)

    def _dropped(self, dropped, t, k):
        """Count the datagrams the rig interface dropped (not the session's); one event per kind a second."""
        for kind, why in dropped:
            self.dropped[kind] += 1
            n = self._throttle(f"rx {kind}", t)
            if n:
                self._event(t=t, k=k, event="rx_dropped", kind=kind, count=n, cause=why)

    # ---------------------------------------------------------------- the messages of the tick's faults
    def cause(self, kind: str, det) -> str:
        """The message of a fault of this tick from its numbers (``tick_out`` ``f_<kind>_*``)."""
        c, s = self.cfg, self.last
        variant, index, value, bound = (float(x) for x in det)
        names = ("P_p1", "P_n1", "P_p2", "P_n2")
        if kind == "timeout":
            if variant == 1:
                return (f"no sensor datagram received since the loop started {value * 1e3:.1f} ms ago "
                        f"(bound {bound * 1e3:g} ms): is the rig running, and on this port?")
            return f"no valid sensor datagram for {value * 1e3:.1f} ms (bound {bound * 1e3:g} ms)"
        if kind == "packet":
            return self._pkt_cause
        if kind == "delayed":
            return (f"sensor datagram up to {value * 1e3:.1f} ms old (bound {bound * 1e3:g} ms, from the echoed "
                    f"command)")
        if kind == "tracker_stale":
            return f"tracker sample {value * 1e3:.1f} ms old (bound {bound * 1e3:g} ms)"
        if kind == "nan":
            if variant == 0 and s is not None:
                return (f"non-finite sensor values: volts {s.volts.tolist()}, pose {s.pose.tolist()}, "
                        f"tracker age {s.tracker_age}")
            return "no valid position/velocity estimate"
        if kind == "sensor_range":
            ps = c.pressure
            return (f"pressure sensor {names[int(index)]} output {value:.3f} V outside "
                    f"[{ps.v_valid_lo}, {ps.v_valid_hi}] V")
        if kind == "pressure":
            return f"{names[int(index)]} = {value:.0f} Pa outside [{c.p_min:g}, {c.p_max:g}] Pa"
        if kind == "stroke":
            return f"y{int(index) + 1} = {value * 1e3:.1f} mm beyond +/-{bound * 1e3:.1f} mm"
        if kind == "workspace":
            if variant == 0:
                return f"tracker pose {[value, bound]} has no inverse kinematics"
            return "cannot arm: " + check_message("arming move", self.ctick.get("arm_chk"), self.ctick.get("sched"),
                                                  self.cfg.controller)
        if kind == "rig":
            flags = ((protocol.RIG_CMD_TIMEOUT, "command timeout"), (protocol.RIG_INTERLOCK, "interlock"),
                     (protocol.RIG_DIVERGED, "plant diverged"), (protocol.RIG_EXIT, "shutting down"))
            return f"the rig reports: {', '.join(n for b, n in flags if int(value) & b)}"
        if kind == "controller":
            return f"non-finite controller output U = {[variant, index, value, bound]}"
        if kind == "internal":
            return self._internal_cause
        return "safe state requested on the command channel"

    # ---------------------------------------------------------------- one tick
    def _tick(self, k, d, late, row):
        """One control tick, the module docstring's steps 1 to 6: read, commands, one C call, write, log.

        Parameters
        ----------
        k : int
            Tick index (loop time ``k T``).
        d : float
            This tick's deadline on the loop clock, s.
        late : float
            How late the tick was released, s.
        row : ndarray or None
            This tick's log record to fill (None: no log).

        Returns
        -------
        now : float
            Loop clock at the tick's start, s.
        t_read, t_ctl : float
            ``time.perf_counter()`` after the rig read and before the rig write (compute time).
        """
        now, t = self.clock.now(), k * self.T
        self.k = k
        rr = self.rig.read(now)
        t_read = time.perf_counter()          # compute time is CPU time spent, on any clock
        if rr.dropped:
            self._dropped(rr.dropped, t, k)
        for kind, _msg in rr.errors:          # counted here; the C tick holds the packet fault
            self.pkt_errors[kind] = self.pkt_errors.get(kind, 0) + 1
        self._fill_input(rr, now, t, k)
        self._pending = None
        self._in_tick = True
        try:
            self._commands(t, k)
        finally:
            self._in_tick = False
        ct = self.ctick
        ct.tick()
        if rr.errors and ct.get("pkt_new_cause") == 1:
            self._pkt_cause = f"{rr.errors[0][0]}: {rr.errors[0][1]}"
        pending, self._pending = self._pending, None
        ct.cmd[L.TICK_CMD["kind"]] = 0
        reply = None
        if pending is not None:
            kind, fields, addr, req = pending
            reply = (addr, req, self._reply(kind, fields, t, k))
        self.faults.events(self, ct, t, k, reply)
        state = self.state
        U = ct.get("U")
        t_ctl = time.perf_counter()
        self.rig.write(U, state != RUN, now, self.last.seq if self.last is not None else 0, state)
        self.state_ticks[STATE_NAMES[state]] += 1
        if row is not None:
            self._record_tick(row, t, k, late, now, t_read, t_ctl, state)
            self._record_signals(row)
            self.rig.log_values(row[len(COLUMNS):])        # the backend's own columns (a simulated rig's truth)
        return now, t_read, t_ctl

    def _fill_input(self, rr, now, t, k):
        """The tick's input vector (layout ``tick_in``): its time and the newest sample, if any."""
        inp, I = self.ctick.inp, L.TICK_IN
        inp[I["k"]], inp[I["t"]], inp[I["now"]], inp[I["n_pkt_err"]] = k, t, now, len(rr.errors)
        s = rr.sample
        if s is None:
            inp[I["new_sample"]] = 0.0
            if self.last is None and t - self._warned_nodata >= 1.0:
                self._warned_nodata = t
                log.warning("no sensor data from the rig yet (t = %.1f s)", t)
            return
        self.last = s
        inp[I["new_sample"]] = 1.0
        inp[I[("t_rx", "seq", "t_rig")]] = (s.t_rx, s.seq, s.t_rig)
        inp[I["volts"]] = s.volts
        inp[I["pose"]] = s.pose
        inp[I[("tracker_age", "tracker_seq", "age_bound", "rig_flags")]] = (s.tracker_age, s.tracker_seq,
                                                                          s.age_bound, s.rig_flags)

    def _record_tick(self, row, t, k, late, now, t_read, t_ctl, state):
        """Log record, part 1: timing, state, fault and packet counters, the sensor sample.

        Parameters
        ----------
        row : ndarray
            The record (columns :data:`COLUMNS`).
        t, k, late, now : float, int, float, float
            Loop time (s), tick index, release lateness (s), loop clock (s).
        t_read, t_ctl : float
            ``perf_counter`` after the read and before the write (the compute time).
        state : int
            The state acted on.
        """
        put, S = self._put, self.last
        put(row, "t", (t, k, late, now - self._prev_start if self._prev_start is not None else self.T,
                       t_ctl - t_read, math.nan, self._cmd_n, self._cmd_time, state, self.ctick.get("active"),
                       sum(self.faults.counts.values()), sum(self.pkt_errors.values())))
        if S is not None:
            put(row, "rx_seq", (S.seq, S.t_rig, now - S.t_rx, S.age_bound, S.tracker_seq, S.tracker_age,
                                S.rig_flags))
            put(row, "V_p1", S.volts)
            put(row, "P_p1", S.P)
            put(row, "x_m", S.pose)
        row[COL["mono"]] = now

    def _record_signals(self, row):
        """Log record, part 2: estimate, reference, schedule, voltages, integrators, controller internals."""
        put, o = self._put, self.ctick
        put(row, "y1_m", o.get("y_m"))
        meas = o.get("meas")
        put(row, "y1", L.MEAS.take(meas, ("y1", "y2", "v1", "v2")))
        put(row, "F_pneu1", o.get("F_pneu"))
        put(row, "K_pneu1", o.get("K_pneu"))
        pos = o.get("pos_d")
        if np.all(np.isfinite(pos)):
            put(row, "x_cd", pos)
            ref = o.get("ref")
            put(row, "y_d1", L.REF.take(ref, ("y_d1", "y_d2", "v_d1", "v_d2", "K_pneud1", "K_pneud2")))
        put(row, "K_clx", o.get("sched"))
        put(row, "U_p1", o.get("U"))
        put(row, "xi1", o.get("xi"))
        if o.get("ctl_called") == 1:
            put(row, "z1", o.get("z"))
            put(row, "C1", o.get("gains"))

    @staticmethod
    def _put(row, first: str, values) -> None:
        """Write consecutive columns starting at column ``first``."""
        i = COL[first]
        row[i:i + len(values)] = values

    # ---------------------------------------------------------------- run
    def run(self) -> dict:
        """Run until the duration, a ``stop`` command or a signal; then the safe state, the log closed.

        Returns
        -------
        dict
            The run's report (:meth:`report`), also written as ``BASE.report.json``.
        """
        installed = self._install_signal_handlers()
        notes = setup_realtime(self.cfg.rt_priority) if not self.clock.virtual else ["virtual clock"]
        self._write_port_file()
        self._event(t=0.0, k=0, event="start", controller=self.cfg.controller, rate_hz=self.cfg.rate_hz,
                    realtime=notes, command_port=self.cmd.port if self.cmd else None, rig=self.rig.describe())
        self._tick_until_stopped()
        return self._shut_down(notes, installed)

    def _open_log(self):
        """Open the tick log (if a base name was given), its header carrying the run's provenance."""
        if self.log_base:
            meta = {"kind": "loop", "config": asdict(self.cfg), "rig": self.rig.describe(), "duration": self.duration,
                    "protocol_version": protocol.PROTOCOL_VERSION, "library_hash": self.lib.manifest["content_hash"],
                    "params": record.params_table(self.p), "valve_maps": run_valve_maps(self.ctl_map, self.rig),
                    "versions": record.versions(), "fault_kinds": list(KINDS), "fault_bits": BIT,
                    "states": STATE_NAMES, **self.meta}
            self.writer = ticklog.Writer(self.log_base, [*COLUMNS, *self.rig.log_columns()], meta,
                                         self.cfg.flush_interval, self.cfg.fsync_interval, clock=time.monotonic)

    def _install_signal_handlers(self) -> dict:
        """SIGINT and SIGTERM stop the loop cleanly; the previous handlers, to restore at exit.

        Returns
        -------
        dict
            Signal -> previous handler (empty outside the main thread, where the caller
            stops the loop by :meth:`stop`).
        """
        installed = {}
        try:
            for sg in (signal.SIGINT, signal.SIGTERM):
                installed[sg] = signal.signal(sg, self._signal)
        except ValueError:              # not the main thread: the caller stops us by stop()
            pass
        return installed

    def _write_port_file(self):
        """The control file(s): command port, local port, pid and the command token, owner-only (mode 0600).

        Written to ``port_file`` if given, and with a command channel always to
        :func:`~birthsim.rt.session.default_control_path` of its port, where
        ``python -m birthsim.rt.command PORT`` finds the token.
        """
        ports = {"command_port": self.cmd.port if self.cmd else None,
                 "local_port": getattr(self.rig, "local_port", None), "pid": os.getpid(),
                 "token": self.cmd.token if self.cmd else None}
        paths = ([self.port_file] if self.port_file else []) + \
            ([session.default_control_path(self.cmd.port)] if self.cmd else [])
        for path in paths:
            session.write_private(path, json.dumps(ports))
            self._control_files.append(path)
        # in the session's lock file, for a --take-over by the next loop on this rig (rt/session.py)
        self.rig.record_owner(command_port=self.cmd.port if self.cmd else None,
                              control_file=str(paths[-1]) if self.cmd else None)

    def _tick_until_stopped(self):
        """Release ticks at absolute deadlines until the duration, a ``stop`` or a signal."""
        self.ticker = Ticker(self.T, self.clock)
        self._prev_start = None
        self.k = 0
        with GcPause() as gcp:
            self.ticker.start()
            while True:
                k, d, late = self.ticker.next()
                if self._stop is not None or (self.duration and k * self.T >= self.duration - 1e-12):
                    break
                row = self.writer.next_row() if self.writer is not None else None
                now, t_read, t_ctl = self._guarded_tick(k, d, late, row)
                self._account(now, d, late, t_read, t_ctl, row)
                gcp.idle(now)

    def _guarded_tick(self, k, d, late, row):
        """:meth:`_tick`; an exception inside it is an ``internal`` fault with the safe state sent.

        Parameters and returns as :meth:`_tick`.
        """
        try:
            return self._tick(k, d, late, row)
        except Exception as exc:          # never crash with the valves open
            log.exception("tick %d", k)
            self._in_tick, self._pending = False, None
            self._internal_cause = f"{exc.__class__.__name__}: {exc}"
            self.ctick.fault("internal", k * self.T)
            self.faults.events(self, self.ctick, k * self.T, k)
            self.rig.safe(self.clock.now(), self.last.seq if self.last is not None else 0, self.state)
            now = self.clock.now()
            t_read = t_ctl = time.perf_counter()
            return now, t_read, t_ctl

    def _account(self, now, d, late, t_read, t_ctl, row):
        """Timing statistics of the tick just run; the record's ``busy`` column; the log's periodic flush.

        Parameters
        ----------
        now : float
            Loop clock at the tick's start, s.
        d : float
            The tick's deadline, s.
        late : float
            Release lateness, s.
        t_read, t_ctl : float
            ``perf_counter`` after the read and before the write.
        row : ndarray or None
            The tick's log record.
        """
        if self._prev_start is not None:
            self.stats["jitter"].add(abs(now - self._prev_start - self.T))
        self._prev_start = now
        self.stats["lateness"].add(late)
        self.stats["compute"].add(t_ctl - t_read)
        busy = self.clock.now() - d
        if row is not None:
            row[COL["busy"]] = busy        # before the flush below writes the record out
        self.stats["busy"].add(busy)
        if self.writer is not None:
            t_f = time.perf_counter()
            if self.writer.tick():
                self.stats["flush"].add(time.perf_counter() - t_f)

    def _shut_down(self, notes, installed) -> dict:
        """The safe state (sent three times), the report, the log closed, handlers and sockets released.

        Parameters
        ----------
        notes : list of str
            What the real-time setup was granted (for the report).
        installed : dict
            Signal -> previous handler, restored here.

        Returns
        -------
        dict
            The run's report.
        """
        reason = self._stop or "duration"
        before = self.ctick.stop()
        if before != STOP:
            self._event(t=self.ticker.k * self.T, k=self.ticker.k, event="state", old=STATE_NAMES[before],
                        new=STATE_NAMES[STOP], why=reason)
        self.ctick.out[L.TICK_OUT["state"]] = STOP
        for _ in range(3):                        # UDP: say it more than once
            self.rig.safe(self.clock.now(), self.last.seq if self.last is not None else 0, STOP)
        report = self.report(notes, reason)
        self._event(t=self.ticker.k * self.T, k=self.ticker.k, event="exit", reason=reason)
        if self.writer is not None:
            self.writer.close()
            ticklog.write_report(self.log_base, report)
        for sg, h in installed.items():
            signal.signal(sg, h)
        if self.cmd is not None:
            self.cmd.close()
        for path in self._control_files[1 if self.port_file else 0:]:   # the default one; --port-file is the caller's
            try:
                os.unlink(path)
            except OSError:
                pass
        self.rig.close()           # last: it ends the session and gives the rig's lock to a next loop
        log.info("timing report: %s", json.dumps(report["timing"]))
        log.info("faults: %s; packet errors: %s; dropped: %s; commands: %s", report["faults"],
                 report["packet_errors"], report["rx_dropped"], report["commands"])
        return report

    def stop(self, reason="stop()"):
        self._stop = reason

    def report(self, notes, reason) -> dict:
        tk = self.ticker
        return {"kind": "loop", "stop_reason": reason, "ticks": tk.k, "duration_s": tk.k * self.T,
                "timing": {"period_us": self.T * 1e6, "overruns": tk.overruns, "missed_deadlines": tk.missed,
                           "lateness_us": self.stats["lateness"].summary(),
                           "period_jitter_us": self.stats["jitter"].summary(),
                           "compute_us": self.stats["compute"].summary(),
                           "busy_us": self.stats["busy"].summary(),
                           "log_flush_us": self.stats["flush"].summary(),
                           "commands_us": self.stats["commands"].summary()},
                "faults": {k: v for k, v in self.faults.counts.items() if v},
                "first_fault_t": self.faults.first_fault_t,
                "packet_errors": self.pkt_errors, "rx_dropped": self.dropped, "commands": self.commands,
                "command_budget": {"per_tick": CMD_PER_TICK, "us": CMD_BUDGET_FRACTION * self.T * 1e6},
                "state_ticks": self.state_ticks, "valve_maps": run_valve_maps(self.ctl_map, self.rig),
                "final_state": STATE_NAMES[self.state], "realtime": notes,
                "rx_tx": {"tx": getattr(self.rig, "n_tx", None)}}


# -------------------------------------------------------------------- the CLI
def build_parser(backends=None):
    ap = argparse.ArgumentParser(prog="python -m birthsim.loop", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__,
                                 allow_abbrev=False)
    ap.add_argument("--backend-module", action="append", default=[], metavar="MODULE",
                    help="import MODULE first (it registers more backends, e.g. a vendor board)")
    ap.add_argument("--backend", choices=sorted(backends or BACKENDS), default="udp", help="rig backend (default udp)")
    ap.add_argument("--command-port", type=int, default=47010,
                    help="command channel port on 127.0.0.1 (0: ephemeral, -1: none)")
    ap.add_argument("--port-file", help="write {command_port, local_port, pid, token} as JSON to this file (mode 0600)")
    ap.add_argument("--duration", type=float, default=0.0, help="seconds to run (0: until stop / SIGINT / SIGTERM)")
    ap.add_argument("--log", help="log base name (BASE.bin, .json, .events.jsonl, .report.json)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="LoopConfig override, e.g. K_clx=2000")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="controller parameter override")
    ap.add_argument("--ctl-valve-map", metavar="FILE",
                    help="the valve map the controller inverts (both engines; default: the synthesized map; "
                         "docs/valve_maps.md); recorded in the log and the report")
    ap.add_argument("--virtual-clock", action="store_true", help="sim backend: simulated time (faster than real time)")
    ap.add_argument("--engine", choices=("python", "c"), default="python",
                    help="who runs the ticks: this process, or the C program build/bin/birthsim-rt (make rt) "
                         "supervised by it (rt/engine_c.py; udp backend)")
    ap.add_argument("--driver", metavar="NAME",
                    help="--engine c: the rig I/O driver compiled into birthsim-rt (udp, the default; example-daq: "
                         "the worked example's DAQ driver on its simulated board; birthsim-rt --describe lists them)")
    ap.add_argument("--driver-arg", metavar="TEXT",
                    help="--engine c: the driver's argument (example-daq: examples/rig_driver/export_setup.py's file)")
    ap.add_argument("-v", "--verbose", action="store_true")
    for name, cls in sorted((backends or BACKENDS).items()):
        cls.add_arguments(ap.add_argument_group(f"backend {name}"))
    return ap


def main(argv=None):
    pre = argparse.ArgumentParser(add_help=False, allow_abbrev=False)   # "--backend" is not "--backend-module"
    pre.add_argument("--backend-module", action="append", default=[])
    try:
        for mod in pre.parse_known_args(argv)[0].backend_module:
            import_backend_module(mod)         # registers its backends
    except BackendModuleError as exc:          # one line naming the module and the error
        print(f"error: {exc}", file=sys.stderr)
        return 2
    a = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if a.verbose else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    import birthsim
    from birthsim_models import params

    if a.virtual_clock and a.backend != "sim":
        log.error("--virtual-clock needs --backend sim")
        return 2
    rig = None
    try:
        cfg = override(LoopConfig(), a.set)
        check_loop(cfg)
        duration = check_duration(a.duration)
        if a.command_port != -1:
            session.check_port(a.command_port, "--command-port")
        p = params.pack(parse_params(a.param)) if a.param else params.defaults()
        if a.log:
            ticklog.check_new(a.log)
        ctl_map = valve_maps.load(a.ctl_valve_map) if a.ctl_valve_map else valve_maps.default()
        lib = birthsim.load()
        if a.engine != "c" and (a.driver is not None or a.driver_arg is not None):
            raise ValueError("--driver and --driver-arg choose birthsim-rt's rig driver: they need --engine c")
        if a.engine == "c":
            from . import engine_c
            if a.virtual_clock:
                raise ValueError("--virtual-clock needs --engine python (a separate process keeps real time)")
            a.argv = sys.argv if argv is None else argv
            return engine_c.main(a, cfg, lib, p, duration, ctl_map)
        rig = BACKENDS[a.backend].from_args(a, cfg, lib, p)
        loop = ControlLoop(lib, cfg, rig, VirtualClock() if a.virtual_clock else MonotonicClock(cfg.spin),
                           a.log, duration, None if a.command_port == -1 else a.command_port, p, a.port_file,
                           meta={"argv": sys.argv if argv is None else argv}, ctl_valve_map=ctl_map)
    except (ConfigError, ForceError, InfeasibleGainsError, WorkspaceError, StaleLibraryError, ValueError,
            OSError) as exc:
        if rig is not None:
            rig.close()
        print(f"error: {exc}", file=sys.stderr)
        return 2
    loop.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
