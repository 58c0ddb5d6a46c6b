"""Safety on both sides of the link: fault kinds, the loop's supervisor, the rig's guard.

**Safe state**: all four valves at the closed mid position, 5 V (NOTES 2: the valve's own
safe state; flow blocked, the air in the chambers holds the pistons).

**Loop side** (the C tick, ``codegen/c/birthsim_tick.c``; its record here, :class:`FaultBook`).
Every tick the watchdog checks the sensor stream and
the estimate; any fault sends the safe state *in the same tick* it is detected, and is
recorded with its cause (an event on its first tick; a count per kind).  Bounds, from
:class:`~birthsim.rt.config.LoopConfig`:

==================  ==========================================================  ===============================
kind                condition                                                   detected within
==================  ==========================================================  ===============================
``timeout``         no valid SENSOR datagram for ``sensor_timeout`` (or none    sensor_timeout + 1 period
                    at all since the loop started: its own message)
``packet``          a malformed datagram (short, magic, version, type, length,  the first tick after it arrives
                    truncated, oversize, crc), cause = the decoder's message;
                    held ``packet_fault_hold`` after the last one (one episode)
``delayed``         a datagram older than ``packet_age_max`` (echo bound)       the first tick after it arrives
``tracker_stale``   tracker sample older than ``tracker_timeout``               1 period after the bound
``nan``             a non-finite pressure output or pose                         the first tick after it arrives
``sensor_range``    a pressure output outside [v_valid_lo, v_valid_hi]          the first tick after it arrives
``pressure``        a pressure outside [p_min, p_max]                            the first tick after it arrives
``stroke``          an estimated piston within ``stroke_margin`` of its end     the first tick it is seen
``workspace``       the tracker pose has no inverse kinematics                   the first tick after it arrives
``rig``             the I/O target reports a fault (timeout, interlock, ...)    the first tick after it arrives
``controller``      the controller returned a non-finite voltage                 the same tick
``internal``        an unexpected exception inside a tick                        the same tick
``operator``        a ``safe`` request on the command channel                    the tick it is read
==================  ==========================================================  ===============================

"1 period" means one control period after the condition starts, plus the tick's
scheduling lateness.

**Arming** (WAIT -> RUN): the data healthy (no fault active) for ``arm_after`` *and* at
least ``arm_samples`` sensor datagrams received in a row with no fault active.  Only a
datagram that arrived counts: with one a tick at 1 kHz the defaults (0.05 s, 50) arm on
the 51st healthy tick, as ``arm_after`` alone did; a loop that receives nothing never arms
and raises the ``timeout`` fault ("no sensor datagram received since the loop started")
once ``sensor_timeout`` has passed.  In WAIT a fault delays the arming and restarts both
counts, without latching.  The controller is called only in RUN, with no fault active and a
finite estimate.  After a fault the loop stays safe (latched) until a ``reset`` command finds
the data healthy (then it arms again by the same rule), or, with ``auto_recover > 0``, until
the data has been healthy for that long and ``arm_samples`` datagrams in a row; integrators
are reset on re-arming.

**Rig side** (:class:`RigGuard`): voltages clamped to [0, 10] V; non-finite set-points
refused; the safe state by itself when no valid command arrived for ``command_timeout``
or the loop asks for it; interlocks (over-pressure, end-of-stroke switches) hold the safe
state for ``interlock_hold``.
"""
from __future__ import annotations

import math

import numpy as np

from . import protocol
from .config import U_MAX, U_MIN, U_SAFE

from birthsim_models import layout as _layout

KINDS = _layout.FAULT_KINDS                      # one declaration: models/layout.py (the C tick's bit order)
BIT = {k: 1 << i for i, k in enumerate(KINDS)}

# loop states (logged as numbers)
WAIT, RUN, SAFE, STOP = (_layout.LOOP_STATES.index(n) for n in ("wait", "run", "safe", "stop"))
STATE_NAMES = dict(enumerate(_layout.LOOP_STATES))


class FaultBook:
    """The shell's record of the C tick's faults: counts of episodes, first times, causes, and the events.

    The supervisor itself (fault bits, states, latching) is the C tick's; this class turns
    its numbers into the loop's log events and the counters of the report and ``status``.

    Parameters
    ----------
    log_event : callable
        ``log_event(**fields)``: one event of the loop's log.
    """

    def __init__(self, log_event):
        self.log_event = log_event
        self.counts = {k: 0 for k in KINDS}
        self.first_fault_t = {}
        self.latched = {}                 # kind -> cause, kept until a reset
        self.causes = {}                  # kind -> the cause of its last episode

    def events(self, loop, ct, t: float, k: int, reply=None) -> None:
        """Log the tick's events in their order (and ``reply`` after the reset that precedes them).

        Parameters
        ----------
        loop : ControlLoop
            Formats the causes (:meth:`ControlLoop.cause`) and answers the command.
        ct : CTick
            The tick just run.
        t, k : float, int
            Loop time and tick index.
        reply : tuple or None
            ``(addr, request, reply)`` of this tick's command.
        """
        E, O = _layout.TICK_EVENT, _layout.TICK_OUT
        det = ct.get("faults").reshape(len(KINDS), -1)
        for row in ct.events[:ct.n_events()]:
            typ = _layout.TICK_EVENT_TYPES[int(row[E["type"]])]
            why = _layout.TICK_WHY[int(row[E["why"]])] if typ == "state" else ""
            if reply is not None and why != "reset":
                loop._answer(*reply[:2], reply[2], t, k)
                reply = None
            a, b = int(row[E["a"]]), int(row[E["b"]])
            if typ == "fault":
                kind = KINDS[a]
                cause = loop.cause(kind, det[a])
                self.counts[kind] += 1
                self.causes[kind] = cause
                self.first_fault_t.setdefault(kind, t)
                self.log_event(t=t, k=k, event="fault", kind=kind, cause=cause, state_before=STATE_NAMES[b])
            elif typ == "state":
                self.log_event(t=t, k=k, event="state", old=STATE_NAMES[a], new=STATE_NAMES[b],
                               why=self._why(why, row[E["value"]]))
            elif typ == "tare":
                self.log_event(t=t, k=k, event="tare", samples=a, offset_pa=ct.get("p_offset").copy())
            elif typ == "arm":
                self.log_event(t=t, k=k, event="arm", pos=ct.get(("arm_x", "arm_y")).copy(),
                               target=ct.get(("target_x", "target_y")).copy(),
                               K_from=ct.get(("arm_K1", "arm_K2")).copy(),
                               K_to=ct.get(("target_K1", "target_K2")).copy(), duration=float(row[E["value"]]))
            elif typ == "end_stop":        # contact by the estimate, the controllers' rule (models/antiwindup.py)
                begins, y = row[E["why"]] == 1, float(row[E["value"]])
                stop = "top" if b > 0 else "bottom"
                self.log_event(t=t, k=k, event="end_stop", cylinder=a, stop=stop,
                               contact="begins" if begins else "ends", position=y,
                               cause=f"y{a} = {y:.4f} m {'reaches' if begins else 'leaves'} its {stop} end stop "
                                     f"({'+' if b > 0 else '-'}l{a}/2, within ctl_aw_stop_margin)")
        if reply is not None:
            loop._answer(*reply[:2], reply[2], t, k)
        bits = ct.out[O["latched"]]
        bits = int(bits) if bits == bits else 0
        active = ct.out[O["active"]]
        active = int(active) if active == active else 0
        for i, kind in enumerate(KINDS):
            if not bits & (1 << i):
                self.latched.pop(kind, None)
            elif kind not in self.latched:
                self.latched[kind] = loop.cause(kind, det[i]) if active & (1 << i) else ""

    def _why(self, why: str, value: float) -> str:
        if why == "data_healthy":
            return "data healthy"
        if why == "auto_recover":
            return f"auto-recover after {value:.3f} s of healthy data"
        if why == "fault":
            kind = KINDS[int(value)] if value == value and value >= 0 else None
            return f"{kind}: {self.causes.get(kind, '')}" if kind else ""
        if why == "reset":
            return "operator reset"
        return why


class RigGuard:
    """The I/O target's own protections (rig side); see the module docstring.

    Parameters
    ----------
    cfg : RigConfig
        Interlock thresholds, hold time and command timeout.
    l_strokes : sequence of float, length 2
        Cylinder strokes l1, l2, m (the end-of-stroke switches sit ``stroke_switch_margin``
        inside their ends).
    u_min, u_max, u_safe : float
        Set-point range and safe state, V.
    """

    def __init__(self, cfg, l_strokes, u_min=U_MIN, u_max=U_MAX, u_safe=U_SAFE):
        self.cfg = cfg
        self.l = l_strokes
        self.u_min, self.u_max, self.u_safe = u_min, u_max, u_safe
        self.safe_U = np.full(4, u_safe)
        self.interlock_until = -math.inf
        self.counts = {"cmd_timeout": 0, "cmd_nan": 0, "interlock": 0, "diverged": 0}
        self._timed_out = False
        self._diverged_seen = False

    def decide(self, t, U_cmd, cmd_safe: bool, cmd_age: float, P_meas, y_true, diverged: bool):
        """Choose the set-points the rig applies this tick: the command, clamped, or the safe state.

        Parameters
        ----------
        t : float
            Rig time, s.
        U_cmd : array_like, shape (4,), or None
            The newest valid command's set-points, V (None before the first command).
        cmd_safe : bool
            The command asks for the safe state.
        cmd_age : float
            Time since that command arrived, s.
        P_meas : array_like, shape (4,)
            Chamber pressures as the rig measures them, Pa abs (the over-pressure interlock).
        y_true : array_like, shape (2,)
            True piston positions, m (the end-of-stroke switches).
        diverged : bool
            The simulated plant left its physical range.

        Returns
        -------
        U : ndarray, shape (4,)
            Set-points to apply, V.
        flags : int
            ``protocol.RIG_*`` bits for the SENSOR datagram.
        cause : str
            The cause of a fault that starts this tick, or ``""``.
        """
        cause = ""
        flags = 0
        if diverged:
            if not self._diverged_seen:
                self.counts["diverged"] += 1
                cause = "plant diverged (simulation): state frozen at its last physical value"
            self._diverged_seen = True
            flags |= protocol.RIG_DIVERGED
        # interlocks: over-pressure (measured), end-of-stroke switches (true position: a switch)
        over = np.flatnonzero(np.asarray(P_meas) > self.cfg.p_interlock)
        ends = [i for i in range(2) if abs(y_true[i]) > self.l[i] / 2 - self.cfg.stroke_switch_margin]
        if over.size or ends:
            if t >= self.interlock_until:
                self.counts["interlock"] += 1
                cause = cause or (f"over-pressure chamber {['P_p1', 'P_n1', 'P_p2', 'P_n2'][over[0]]}" if over.size
                         else f"end-of-stroke switch cylinder {ends[0] + 1}")
            self.interlock_until = t + self.cfg.interlock_hold
        if U_cmd is None or cmd_age > self.cfg.command_timeout:
            if U_cmd is not None and not self._timed_out:
                self.counts["cmd_timeout"] += 1
                cause = cause or f"no valid command for {cmd_age * 1e3:.1f} ms"
            self._timed_out = U_cmd is not None
            timeout = protocol.RIG_CMD_TIMEOUT if U_cmd is not None else 0
            return self.safe_U, flags | protocol.RIG_SAFE | timeout, cause
        self._timed_out = False
        if t < self.interlock_until:
            return self.safe_U, flags | protocol.RIG_SAFE | protocol.RIG_INTERLOCK, cause
        if diverged:
            return self.safe_U, flags | protocol.RIG_SAFE, cause
        if not np.all(np.isfinite(U_cmd)):
            self.counts["cmd_nan"] += 1
            return self.safe_U, flags | protocol.RIG_SAFE, cause or "non-finite set-point"
        if cmd_safe:
            return self.safe_U, flags | protocol.RIG_SAFE, cause
        return np.clip(U_cmd, self.u_min, self.u_max), flags, cause
