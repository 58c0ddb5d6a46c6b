"""``python -m birthsim.loop``: the fixed-rate hardware control loop.

One tick (1 kHz by default; absolute deadlines, overruns counted, no catch-up bursts,
see :mod:`birthsim.rt.timing`):

1. **read** the rig (:mod:`birthsim.rt.rig_io`): the newest valid sensor datagram,
   rejected datagrams with their cause (malformed ones are ``packet`` faults; those not of
   the session -- another sender, a wrong tag, a replay -- are dropped and counted,
   ``rx_dropped``, without a fault);
2. **commands** from the command channel (:mod:`birthsim.rt.command`), applied now: at most
   ``CMD_PER_TICK`` requests, none started after ``CMD_BUDGET_FRACTION`` of the period
   (:mod:`birthsim.rt.config`), each carrying the loop's token;
3. **watchdog** (:mod:`birthsim.rt.safety`): staleness, NaN, ranges, limits, the rig's
   own fault flags; any fault sends the safe state in this tick;
4. **estimate** (:mod:`birthsim.rt.estimator`): pistons from the tracker pose through
   the IKM, velocities by an alpha-beta tracker, F_pneu and K_pneu from the pressures;
5. **control**: the reference move at this tick (:mod:`birthsim.rt.moves`) through
   ``lib.joint_reference``, then one call of the generated controller
   (``lib.backstepping`` or ``lib.impedance``) through ctypes; voltages clamped to
   [u_min, u_max]; the integrators advanced ``xi += T xi_dot``;
6. **write** the four set-points (or the safe state), then **log** the tick.

At exit (duration, ``stop`` command, SIGINT, SIGTERM) the loop sends the safe state,
flushes its log and writes a timing report (``BASE.report.json``, also logged), and removes
its session and control files (:mod:`birthsim.rt.session`).

Bad input of the command line (a setting or a port out of its bounds, a ``--duration``
that is not 0 or a positive number of seconds, an existing ``--log``, a missing or stale
library) is refused in one line naming the value and the bound, exit status 2.

Two commands, by hand (two shells)::

    python -m birthsim.rig  --port 47000 --forces plateaus:F=50,period=4,n=2,start=2 --log runs/rt/rig
    python -m birthsim.loop --rig 127.0.0.1:47000 --command-port 47010 --duration 12 --log runs/rt/loop

and, while it runs, ``python -m birthsim.rt.command 47010 set K_clx=2250``.
"""
from __future__ import annotations

import argparse
import importlib
import json
import logging
import math
import os
import signal
import sys
import time
from dataclasses import asdict

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L

from .. import record
from ..errors import InfeasibleGainsError, WorkspaceError
from ..feasibility import check as check_gains
from ..workspace import check_cartesian
from ..loader import StaleLibraryError
from . import command as command_mod, protocol, session, ticklog
from .command import CommandChannel
from .config import (CMD_BUDGET_FRACTION, CMD_PER_TICK, K_PNEUD_MAX, REF_DURATION_MAX, ConfigError, LoopConfig,
                     check_duration, check_loop, override, parse_params)
from .estimator import Estimator
from .moves import Reference
from .rig_io import BACKENDS, RigInterface
from .rigsim import ForceError
from .safety import BIT, KINDS, RUN, STATE_NAMES, STOP, Supervisor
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


def _refused(why: str) -> dict:
    """A command's refusal: ``{"ok": False, "error": why}``."""
    return {"ok": False, "error": why}


class ControlLoop:
    """The loop; :meth:`run` until the duration, a ``stop`` command or a signal."""

    def __init__(self, lib, cfg: LoopConfig, rig: RigInterface, clock=None, log_base=None, duration: float = 0.0,
                 command_port: int | None = None, p=None, port_file=None, meta=None):
        from birthsim_models import params as _params
        check_loop(cfg)
        self.duration = check_duration(duration)
        if log_base:
            ticklog.check_new(log_base)
        self.lib, self.cfg, self.rig = lib, cfg, rig
        self.clock = clock or MonotonicClock(cfg.spin)
        self.p = np.ascontiguousarray(_params.defaults() if p is None else _params.validate(p))
        self.P_atm = float(self.p[_params.INDEX["P_atm"]])
        self.l = (float(self.p[_params.INDEX["l1"]]), float(self.p[_params.INDEX["l2"]]))
        self.controller = getattr(lib, cfg.controller)
        self.T = cfg.period
        self.log_base = log_base
        self.port_file = port_file
        self.meta = meta or {}
        self.est = Estimator(lib, self.p, cfg.estimator, controller_table.lookup(cfg.controller).k_pneu)
        self.sup = Supervisor(self.T, cfg.arm_after, cfg.auto_recover, log_event=self._event)
        self.sched = L.SCHED.pack({n: getattr(cfg, n) for n in L.SCHED.names})
        target = np.array([cfg.x_cd, cfg.y_cd])
        self.target_K = np.array([cfg.K_pneud1, cfg.K_pneud2], float)
        # the starting request must be feasible: refuse to start otherwise (raises)
        q = check_cartesian(lib, target, self.p, what="reference")
        check_gains(lib, q, self.sched, self.p, what="schedule", controller=cfg.controller)
        self._check_K(self.target_K)
        self.ref = Reference(target, self.target_K)
        self.cmd = CommandChannel(command_port) if command_port is not None else None
        self.xi = np.zeros(2)
        self.U = rig.safe_U.copy()
        self.last = None                   # newest valid SensorSample
        self.sample_faults = []            # faults of the newest sample, asserted until a new one arrives
        self.P = np.full(4, np.nan)
        # pressure tare: the samples before the first arming (valves closed, chambers vented)
        self._tare_sum, self._tare_n, self._tared = np.zeros(4), 0, cfg.tare_samples == 0
        self.p_offset = np.zeros(4)        # Pa, subtracted from every pressure once tared
        self.k_prev_run = None
        self._ref_cache = None
        self._stop = None
        self.pkt_errors = {}
        self._pkt_until = -math.inf
        self._pkt_cause = ""
        # accepted, refused (carried out or refused by the loop), malformed, unauthorized (refused unread);
        # budget_ticks: ticks that stopped reading at the budget (more may have waited)
        self.commands = {"accepted": 0, "refused": 0, "malformed": 0, "unauthorized": 0, "budget_ticks": 0}
        self.dropped = {k: 0 for k in protocol.DROP_KINDS}
        self._throttle = ticklog.Throttle()
        self.state_ticks = {n: 0 for n in STATE_NAMES.values()}
        self.stats = {n: Stat() for n in ("lateness", "jitter", "compute", "busy", "flush", "commands")}
        self._cmd_n, self._cmd_time = 0, 0.0
        self.writer = None
        self._warned_nodata = 0.0
        self.out = None
        self._control_files = []
        if log_base:
            self._open_log()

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

    def _check_path(self, points, sched, what):
        """Workspace and eq. (64) at sampled points of a reference path; raises with the reason."""
        for pt in points:
            q = check_cartesian(self.lib, pt, self.p, what=what)
            check_gains(self.lib, q, sched, self.p, what=what, controller=self.cfg.controller)

    def _straight_move(self, start, end, what: str, duration: float = 0.0) -> float:
        """Check a straight reference move at 11 points along it; its duration.

        Parameters
        ----------
        start, end : ndarray, shape (2,)
            Cartesian end points, m.
        what : str
            Names the move in the error message.
        duration : float
            Shortest duration wanted, s.

        Returns
        -------
        float
            The duration, s: at least ``duration`` and ``ref_min_time``, and long enough
            for ``ref_speed``.

        Raises
        ------
        WorkspaceError, InfeasibleGainsError
            A point of the path outside the workspace or violating eq. (64) with the current schedule.
        """
        dur = max(duration, self.cfg.ref_min_time, float(np.linalg.norm(end - start)) / self.cfg.ref_speed)
        path = [start + (end - start) * s for s in np.linspace(0.0, 1.0, 11)]
        self._check_path(path, self.sched, what)
        return dur

    def _signal(self, signum, frame):
        self._stop = signal.Signals(signum).name

    # ---------------------------------------------------------------- commands
    def _handle(self, req: dict, t: float, k: int) -> dict:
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
        dict
            The reply, ``{"ok": True, ...}`` or ``{"ok": False, "error": reason}``; an
            unknown ``cmd`` is refused with the list of known ones.
        """
        cmd = req.get("cmd")
        fields = {kk: v for kk, v in req.items() if kk not in ("cmd", "id", "token")}
        handler = self._COMMANDS.get(cmd) if isinstance(cmd, str) else None
        if handler is None:
            *first, last = self._COMMANDS
            return _refused(f"unknown cmd {cmd!r}: {', '.join(first)} or {last}")
        return handler(self, fields, t, k)

    def _cmd_set(self, fields: dict, t: float, k: int) -> dict:
        """``set``: a new schedule (any of :data:`SCHED_KEYS`), checked against eq. (64) along the reference.

        Parameters
        ----------
        fields : dict
            Schedule entry name -> new value (N/m or N s/m).
        t : float
            Loop time, s (the rest of a reference move in progress is checked too).
        k : int
            This tick's index (echoed in the reply).

        Returns
        -------
        dict
            The schedule applied, or the reason it was refused (then nothing changes).
        """
        bad = set(fields) - set(SCHED_KEYS)
        if bad or not fields:
            return _refused(f"set takes {', '.join(SCHED_KEYS)}; got {sorted(fields) or 'nothing'}")
        new = self.sched.copy()
        for kk, v in fields.items():
            try:
                new[SCHED_KEYS.index(kk)] = float(v)
            except (TypeError, ValueError):
                return _refused(f"{kk} = {v!r} is not a number")
        try:
            self._check_path(self.ref.path(t), new, "set")
        except (InfeasibleGainsError, WorkspaceError) as exc:
            return _refused(str(exc))
        self.sched = new
        return {"ok": True, "applied": dict(zip(SCHED_KEYS, new.tolist(), strict=True)), "k": k}

    def _cmd_ref(self, fields: dict, t: float, k: int) -> dict:
        """``ref``: a C^3 move to a new target (any of :data:`REF_KEYS`), from where the reference is now.

        Parameters
        ----------
        fields : dict
            ``x``, ``y`` (m), ``K_pneud1``, ``K_pneud2`` (N/m): the new target, unnamed
            entries unchanged; ``duration`` (s): the shortest move wanted.
        t : float
            Loop time, s (the move starts now).
        k : int
            This tick's index (echoed in the reply).

        Returns
        -------
        dict
            The target and duration of the move started, or the reason it was refused
            (a move in progress, a value that is not a finite number, a target or path
            outside the workspace or eq. (64)).
        """
        bad = set(fields) - set(REF_KEYS)
        if bad or not fields:
            return _refused(f"ref takes {', '.join(REF_KEYS)}; got {sorted(fields) or 'nothing'}")
        if self.ref.moving(t):
            return _refused("a reference move is in progress; wait for its end")
        try:
            pos, K, dur = self._requested_move(fields)
        except (InfeasibleGainsError, WorkspaceError, ValueError, TypeError) as exc:
            return _refused(str(exc))
        jet, K_now, _ = self.ref.at(t)
        self.ref.move(jet[:, 0], K_now, pos, K, t, dur)
        self._ref_cache = None
        return {"ok": True, "applied": {"x": pos[0], "y": pos[1], "K_pneud1": K[0], "K_pneud2": K[1]},
                "duration": dur, "k": k, "note": "" if self.sup.state == RUN else
                f"the loop is {STATE_NAMES[self.sup.state]}: the move runs meanwhile"}

    def _requested_move(self, fields: dict):
        """The target and duration a ``ref`` request asks for, checked; raises with the reason.

        Parameters
        ----------
        fields : dict
            The request's fields (names already checked against :data:`REF_KEYS`).

        Returns
        -------
        pos : ndarray, shape (2,)
            Target (x_cd, y_cd), m.
        K : ndarray, shape (2,)
            Target (K_pneud1, K_pneud2), N/m.
        duration : float
            Move duration, s: the requested one, or longer (see :meth:`_straight_move`).

        Raises
        ------
        ValueError, TypeError
            A value that is not a finite number, a stiffness out of range, a duration outside
            [0, REF_DURATION_MAX] (asked for, or needed at ``ref_speed``).
        WorkspaceError, InfeasibleGainsError
            A point of the straight path from the current target outside the workspace or eq. (64).
        """
        pos, K = self.ref.target
        slot = {"x": (pos, 0), "y": (pos, 1), "K_pneud1": (K, 0), "K_pneud2": (K, 1)}
        for kk, v in fields.items():
            if kk == "duration":
                continue
            v = float(v)
            if not math.isfinite(v):
                raise ValueError(f"{kk} = {v!r} is not finite")
            vec, i = slot[kk]
            vec[i] = v
        self._check_K(K)
        dur = float(fields.get("duration", 0.0))
        if not (math.isfinite(dur) and 0.0 <= dur <= REF_DURATION_MAX):
            raise ValueError(f"duration = {dur!r} s is outside [0, {REF_DURATION_MAX:g}] s (REF_DURATION_MAX: one move "
                             f"at a time)")
        start, _ = self.ref.target
        dur = self._straight_move(start, pos, "ref", dur)
        if dur > REF_DURATION_MAX:
            raise ValueError(f"the move would take {dur:g} s at ref_speed = {self.cfg.ref_speed:g} m/s, above "
                             f"REF_DURATION_MAX = {REF_DURATION_MAX:g} s")
        return pos, K, dur

    def _cmd_status(self, fields: dict, t: float, k: int) -> dict:
        """``status``: state, time, schedule, target, fault and packet counters (fields ignored)."""
        pos, K = self.ref.target
        return {"ok": True, "state": STATE_NAMES[self.sup.state], "t": t, "k": k,
                "sched": dict(zip(SCHED_KEYS, self.sched.tolist(), strict=True)),
                "target": {"x": pos[0], "y": pos[1], "K_pneud1": K[0], "K_pneud2": K[1]},
                "moving": self.ref.moving(t), "faults": self.sup.counts, "latched": self.sup.latched,
                "overruns": self.ticker.overruns, "packet_errors": self.pkt_errors, "rx_dropped": self.dropped,
                "commands": self.commands}

    def _cmd_reset(self, fields: dict, t: float, k: int) -> dict:
        """``reset``: re-arm after a latched fault, if no fault is active now (fields ignored)."""
        ok, why = self.sup.reset(t, k)
        return {"ok": ok, **({"note": why} if ok else {"error": why})}

    def _cmd_safe(self, fields: dict, t: float, k: int) -> dict:
        """``safe``: the operator's safe state, latched until a ``reset`` (fields ignored)."""
        self.sup.fault("operator", "safe state requested on the command channel")
        return {"ok": True, "note": "safe state latched; send reset to re-arm"}

    def _cmd_stop(self, fields: dict, t: float, k: int) -> dict:
        """``stop``: end the run after this tick (safe state, log flushed; fields ignored)."""
        self._stop = "stop command"
        return {"ok": True, "note": "stopping"}

    # command name -> handler(self, fields, t, k); the order is the one the refusal of an unknown name lists
    _COMMANDS = {"set": _cmd_set, "ref": _cmd_ref, "status": _cmd_status, "reset": _cmd_reset, "safe": _cmd_safe,
                 "stop": _cmd_stop}

    def _commands(self, t, k):
        """Serve the command channel within this tick's budget (module docstring, step 2).

        At most ``CMD_PER_TICK`` datagrams are read, and none after ``CMD_BUDGET_FRACTION``
        of the period went to commands; the rest wait in the socket for the next ticks.
        The count and the time spent go to the log (``n_cmd``, ``cmd_time``) and the report.
        """
        self._cmd_n, self._cmd_time = 0, 0.0
        if self.cmd is None:
            return
        t0 = time.perf_counter()
        budget = CMD_BUDGET_FRACTION * self.T
        n = 0
        while n < CMD_PER_TICK and time.perf_counter() - t0 < budget:
            item = self.cmd.read()
            if item is None:
                break
            n += 1
            self._command(item, t, k)
        else:
            self.commands["budget_ticks"] += 1
        if n:
            self._cmd_n, self._cmd_time = n, time.perf_counter() - t0
            self.stats["commands"].add(self._cmd_time)

    def _command(self, item, t, k):
        """Answer one datagram of the command channel: carry out an authorized request, refuse the rest.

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
            rep = _refused(err)
            n = self._throttle(f"command {kind}", t)
            if n:                          # a flood of refusals is one event a second, with its count
                self._event(t=t, k=k, event="command_refused", kind=kind, count=n, cause=err,
                            sender=f"{addr[0]}:{addr[1]}")
        else:
            try:
                rep = self._handle(req, t, k)
            except Exception as exc:         # a bad request must never stop the loop
                rep = {"ok": False, "error": f"{exc.__class__.__name__}: {exc}"}
            self.commands["accepted" if rep.get("ok") else "refused"] += 1
            shown = {kk: v for kk, v in req.items() if kk != "token"}
            if "id" in req:
                rep["id"] = req["id"]
            self._event(t=t, k=k, event="command", request=shown, reply=rep)
        self.cmd.reply(addr, rep)

    def _dropped(self, dropped, t, k):
        """Count the datagrams the rig interface dropped (not the session's); one event per kind a second."""
        for kind, why in dropped:
            self.dropped[kind] += 1
            n = self._throttle(f"rx {kind}", t)
            if n:
                self._event(t=t, k=k, event="rx_dropped", kind=kind, count=n, cause=why)

    # ---------------------------------------------------------------- the watchdog
    def _judge(self, s, now):
        """Faults of a new sample (kept until the next one arrives)."""
        c, out = self.cfg, []
        if not (np.all(np.isfinite(s.volts)) and np.all(np.isfinite(s.pose)) and math.isfinite(s.tracker_age)):
            out.append(("nan", f"non-finite sensor values: volts {s.volts.tolist()}, pose {s.pose.tolist()}, "
                               f"tracker age {s.tracker_age}"))
            return out
        ps = c.pressure
        bad = np.flatnonzero((s.volts < ps.v_valid_lo) | (s.volts > ps.v_valid_hi))
        if bad.size:
            i = int(bad[0])
            out.append(("sensor_range", f"pressure sensor {('P_p1', 'P_n1', 'P_p2', 'P_n2')[i]} output "
                                        f"{s.volts[i]:.3f} V outside [{ps.v_valid_lo}, {ps.v_valid_hi}] V"))
        bad = np.flatnonzero((s.P < c.p_min) | (s.P > c.p_max))
        if bad.size:
            i = int(bad[0])
            out.append(("pressure", f"{('P_p1', 'P_n1', 'P_p2', 'P_n2')[i]} = {s.P[i]:.0f} Pa outside "
                                    f"[{c.p_min:g}, {c.p_max:g}] Pa"))
        if math.isfinite(s.age_bound) and s.age_bound > c.packet_age_max:
            out.append(("delayed", f"sensor datagram up to {s.age_bound * 1e3:.1f} ms old "
                                   f"(bound {c.packet_age_max * 1e3:g} ms, from the echoed command)"))
        if s.rig_flags & protocol.RIG_FAULT_MASK:
            flags = ((protocol.RIG_CMD_TIMEOUT, "command timeout"), (protocol.RIG_INTERLOCK, "interlock"),
                     (protocol.RIG_DIVERGED, "plant diverged"), (protocol.RIG_EXIT, "shutting down"))
            names = [n for b, n in flags if s.rig_flags & b]
            out.append(("rig", f"the rig reports: {', '.join(names)}"))
        return out

    def _watch(self, now):
        c, sup = self.cfg, self.sup
        if self.last is None:
            return
        gap = now - self.last.t_rx
        if gap > c.sensor_timeout:
            sup.fault("timeout",
                      f"no valid sensor datagram for {gap * 1e3:.1f} ms (bound {c.sensor_timeout * 1e3:g} ms)")
        for kind, cause in self.sample_faults:
            sup.fault(kind, cause)
        t_age = self.last.tracker_age + (now - self.last.t_rx)
        if math.isfinite(t_age) and t_age > c.tracker_timeout:
            sup.fault("tracker_stale",
                      f"tracker sample {t_age * 1e3:.1f} ms old (bound {c.tracker_timeout * 1e3:g} ms)")

    # ---------------------------------------------------------------- one tick
    def _reference(self, t):
        moving = self.ref.moving(t)
        if self._ref_cache is not None and not moving and self._ref_cache[0] == "static":
            return self._ref_cache[1]
        jet, K, dK = self.ref.at(t)
        j = self.lib.joint_reference(pos_jet=jet, p=self.p)
        ref = L.ref_from_jets(j.q_d, j.v_d, j.a_d, j.j_d, np.asarray(K, float), np.asarray(dK, float))
        self._ref_cache = ("moving" if moving else "static", ref, jet[:, 0].copy())
        return ref

    def _arm(self, t, meas):
        """Entering RUN: integrators to zero, the reference moves from where the robot is.

        Parameters
        ----------
        t : float
            Loop time, s (the move starts now).
        meas : ndarray, shape (8,)
            This tick's estimate; its pistons give the robot's position.

        Raises
        ------
        WorkspaceError, InfeasibleGainsError
            The straight move to the target leaves the workspace or violates eq. (64).
        """
        self.xi[:] = 0.0
        if not self._tared and self._tare_n:
            # the line's output at gauge 0 is v_zero: what is left is each sensor's offset
            ps = self.cfg.pressure
            self.p_offset = (self._tare_sum / self._tare_n - ps.v_zero) * ps.span_pa / ps.v_span
            self._tared = True
            self._event(t=t, k=self.k, event="tare", samples=self._tare_n, offset_pa=self.p_offset)
        pos_now = np.asarray(self.lib.fkm(q=meas[L.MEAS["q"]], p=self.p), float)
        target, K_target = self.ref.target
        K_now = np.where(np.isfinite(self.est.K_pneu), self.est.K_pneu, K_target)
        K_now = np.clip(K_now, 1.0, K_PNEUD_MAX)
        dur = self._straight_move(pos_now, target, "arming move")
        self.ref.move(pos_now, K_now, target, K_target, t, dur)
        self._ref_cache = None
        self._event(t=t, k=self.k, event="arm", pos=pos_now, target=target, K_from=K_now, K_to=K_target, duration=dur)

    def _tick(self, k, d, late, row):
        """One control tick, the module docstring's steps 1 to 6: read, check, command, control, write, log.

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
        self.sup.begin_tick()
        rr = self.rig.read(now)
        t_read = time.perf_counter()          # compute time is CPU time spent, on any clock
        if rr.dropped:
            self._dropped(rr.dropped, t, k)
        self._packet_faults(rr.errors, now)
        self._take_sample(rr.sample, now, t)
        self._watch(now)
        meas, finite = self._estimate(now)
        # operator commands after every fault check of this tick, so that a reset is
        # judged against all the faults active now, not only the packet faults
        self._commands(t, k)
        out, U = self._control(t, meas)
        state = self._settle_state(t, k, meas, finite)
        if state == RUN and U is not None:
            self._integrate(k, out.xi_dot)
        else:
            U = self.rig.safe_U
            self.k_prev_run = None
        self.U = U
        t_ctl = time.perf_counter()
        self.rig.write(U, state != RUN, now, self.last.seq if self.last is not None else 0, state)
        self.state_ticks[STATE_NAMES[state]] += 1
        self.out = out
        if row is not None:
            self._record_tick(row, t, k, late, now, t_read, t_ctl, state)
            self._record_signals(row, meas, U, out)
            self.rig.log_values(row[len(COLUMNS):])        # the backend's own columns (a simulated rig's truth)
        return now, t_read, t_ctl

    def _packet_faults(self, errors, now):
        """Count rejected datagrams by kind; a ``packet`` fault is held ``packet_fault_hold`` after the last.

        Parameters
        ----------
        errors : list of (str, str)
            ``(kind, message)`` of the datagrams the rig interface rejected this tick.
        now : float
            Loop clock, s.
        """
        for kind, msg in errors:
            self.pkt_errors[kind] = self.pkt_errors.get(kind, 0) + 1
            if now >= self._pkt_until:
                self._pkt_cause = f"{kind}: {msg}"
            self._pkt_until = now + self.cfg.packet_fault_hold
        if now < self._pkt_until:           # every datagram counts; a burst is one fault episode
            self.sup.fault("packet", self._pkt_cause)

    def _take_sample(self, s, now, t):
        """Judge a new sensor sample and feed its pressures and tracker pose to the estimator.

        Parameters
        ----------
        s : SensorSample or None
            The newest valid sample since the last tick (None: nothing new; warned about,
            once a second, until the first one arrives).
        now : float
            Loop clock, s.
        t : float
            Loop time, s.
        """
        if s is not None:
            self.last = s
            self.sample_faults = self._judge(s, now)
            if not any(kk == "nan" for kk, _ in self.sample_faults):
                if not self._tared and self._tare_n < self.cfg.tare_samples:
                    self._tare_sum += s.volts
                    self._tare_n += 1
                self.P = s.P - self.p_offset
                self.est.tracker_sample(s.pose, s.t_rx - s.tracker_age, s.tracker_seq)
        elif self.last is None and t - self._warned_nodata >= 1.0:
            self._warned_nodata = t
            log.warning("no sensor data from the rig yet (t = %.1f s)", t)

    def _estimate(self, now):
        """The controller's ``meas`` now, and the end-of-stroke and non-finite-estimate faults.

        Parameters
        ----------
        now : float
            Loop clock, s.

        Returns
        -------
        meas : ndarray, shape (8,)
            Pistons (m), their velocities (m/s), F_pneu (N), K_pneu (N/m).
        finite : bool
            Every entry of ``meas`` is finite.
        """
        meas = self.est.estimate(now, self.P)
        if self.est.rejected_pose is not None:        # asserted now and, with the sample's others, until a new one
            fault = ("workspace", f"tracker pose {self.est.rejected_pose.tolist()} has no inverse kinematics")
            self.sample_faults.append(fault)
            self.sup.fault(*fault)
        finite = bool(np.all(np.isfinite(meas)))
        if finite:
            for i in range(2):
                lim = self.l[i] / 2 - self.cfg.stroke_margin
                if abs(meas[i]) > lim:
                    self.sup.fault("stroke", f"y{i + 1} = {meas[i] * 1e3:.1f} mm beyond +/-{lim * 1e3:.1f} mm")
        elif self.last is not None:
            self.sup.fault("nan", "no valid position/velocity estimate")
        return meas, finite

    def _control(self, t, meas):
        """One call of the generated controller, if the loop runs and no fault is active.

        Parameters
        ----------
        t : float
            Loop time, s (the reference at this instant).
        meas : ndarray, shape (8,)
            This tick's estimate.

        Returns
        -------
        out : Outputs or None
            The controller's outputs (None: it was not called).
        U : ndarray, shape (4,), or None
            Its voltages clamped to [u_min, u_max], V; None if it was not called or
            returned a non-finite voltage or integrator rate (a ``controller`` fault).
        """
        if self.sup.state != RUN or self.sup.active:
            return None, None
        ref = self._reference(t)
        out = self.controller(meas=meas, ref=ref, sched=self.sched, xi=self.xi, p=self.p)
        if not np.all(np.isfinite(out.U)) or not np.all(np.isfinite(out.xi_dot)):
            self.sup.fault("controller", f"non-finite controller output U = {out.U.tolist()}")
            return out, None
        return out, np.clip(out.U, self.cfg.u_min, self.cfg.u_max)

    def _settle_state(self, t, k, meas, finite):
        """Apply this tick's faults to the supervisor; arm (see :meth:`_arm`) on entering RUN.

        Parameters
        ----------
        t : float
            Loop time, s.
        k : int
            Tick index.
        meas : ndarray, shape (8,)
            This tick's estimate (arming starts the reference from it).
        finite : bool
            The estimate is finite (arming waits for one that is).

        Returns
        -------
        int
            The state to act on this tick; a failed arming is a ``workspace`` fault.
        """
        state_before = self.sup.state
        state = self.sup.end_tick(t, k)
        if state == RUN and state_before != RUN and finite:
            try:
                self._arm(t, meas)
            except (InfeasibleGainsError, WorkspaceError) as exc:
                self.sup.begin_tick()
                self.sup.fault("workspace", f"cannot arm: {exc}")
                state = self.sup.end_tick(t, k)
        return state

    def _integrate(self, k, xi_dot):
        """Advance the integrators ``xi += T xi_dot`` over the periods since the last tick that ran.

        Parameters
        ----------
        k : int
            Tick index.
        xi_dot : ndarray, shape (2,)
            The controller's integrator rates.
        """
        steps = k - self.k_prev_run if self.k_prev_run is not None else 1
        self.xi += self.T * max(steps, 1) * xi_dot
        self.k_prev_run = k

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
        put, sup, L = self._put, self.sup, self.last
        put(row, "t", (t, k, late, now - self._prev_start if self._prev_start is not None else self.T,
                       t_ctl - t_read, math.nan, self._cmd_n, self._cmd_time, state, sup.active,
                       sum(sup.counts.values()), sum(self.pkt_errors.values())))
        if L is not None:
            put(row, "rx_seq", (L.seq, L.t_rig, now - L.t_rx, L.age_bound, L.tracker_seq, L.tracker_age,
                                L.rig_flags))
            put(row, "V_p1", L.volts)
            put(row, "P_p1", L.P)
            put(row, "x_m", L.pose)
        row[COL["mono"]] = now

    def _record_signals(self, row, meas, U, out):
        """Log record, part 2: estimate, reference, schedule, voltages, integrators, controller internals.

        Parameters
        ----------
        row : ndarray
            The record (columns :data:`COLUMNS`).
        meas : ndarray, shape (8,)
            This tick's estimate.
        U : ndarray, shape (4,)
            The voltages written, V.
        out : Outputs or None
            The controller's outputs, if it was called.
        """
        put = self._put
        put(row, "y1_m", self.est.y_meas)
        put(row, "y1", L.MEAS.take(meas, ("y1", "y2", "v1", "v2")))
        put(row, "F_pneu1", self.est.F_pneu)
        put(row, "K_pneu1", self.est.K_pneu)
        if self._ref_cache is not None:
            ref, pos = self._ref_cache[1], self._ref_cache[2]
            put(row, "x_cd", pos)
            put(row, "y_d1", L.REF.take(ref, ("y_d1", "y_d2", "v_d1", "v_d2", "K_pneud1", "K_pneud2")))
        put(row, "K_clx", self.sched)
        put(row, "U_p1", U)
        put(row, "xi1", self.xi)
        if out is not None:
            put(row, "z1", out.z)
            put(row, "C1", out.gains)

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
                    "params": record.params_table(self.p), "valve_maps": record.valve_maps(),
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
            self.sup.begin_tick()
            self.sup.fault("internal", f"{exc.__class__.__name__}: {exc}")
            state = self.sup.end_tick(k * self.T, k)
            self.rig.safe(self.clock.now(), self.last.seq if self.last is not None else 0, state)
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
        self.sup.stop(self.ticker.k * self.T, self.ticker.k, reason)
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
        self.rig.close()
        for path in self._control_files[1 if self.port_file else 0:]:   # the default one; --port-file is the caller's
            try:
                os.unlink(path)
            except OSError:
                pass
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
                "faults": {k: v for k, v in self.sup.counts.items() if v},
                "first_fault_t": self.sup.first_fault_t,
                "packet_errors": self.pkt_errors, "rx_dropped": self.dropped, "commands": self.commands,
                "command_budget": {"per_tick": CMD_PER_TICK, "us": CMD_BUDGET_FRACTION * self.T * 1e6},
                "state_ticks": self.state_ticks,
                "final_state": STATE_NAMES[self.sup.state], "realtime": notes,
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
    ap.add_argument("--virtual-clock", action="store_true", help="sim backend: simulated time (faster than real time)")
    ap.add_argument("--engine", choices=("python", "c"), default="python",
                    help="who runs the ticks: this process, or the C program build/bin/birthsim-rt (make rt) "
                         "supervised by it (rt/engine_c.py; udp backend)")
    ap.add_argument("-v", "--verbose", action="store_true")
    for name, cls in sorted((backends or BACKENDS).items()):
        cls.add_arguments(ap.add_argument_group(f"backend {name}"))
    return ap


def main(argv=None):
    pre = argparse.ArgumentParser(add_help=False, allow_abbrev=False)   # "--backend" is not "--backend-module"
    pre.add_argument("--backend-module", action="append", default=[])
    for mod in pre.parse_known_args(argv)[0].backend_module:
        importlib.import_module(mod)           # registers its backends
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
        lib = birthsim.load()
        if a.engine == "c":
            from . import engine_c
            if a.virtual_clock:
                raise ValueError("--virtual-clock needs --engine python (a separate process keeps real time)")
            a.argv = sys.argv if argv is None else argv
            return engine_c.main(a, cfg, lib, p, duration)
        rig = BACKENDS[a.backend].from_args(a, cfg, lib, p)
        loop = ControlLoop(lib, cfg, rig, VirtualClock() if a.virtual_clock else MonotonicClock(cfg.spin),
                           a.log, duration, None if a.command_port == -1 else a.command_port, p, a.port_file,
                           meta={"argv": sys.argv if argv is None else argv})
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
