"""Safety on both sides of the link: fault kinds, the loop's supervisor, the rig's guard.

**Safe state**: all four valves at the closed mid position, 5 V (NOTES 2: the valve's own
safe state; flow blocked, the air in the chambers holds the pistons).

**Loop side** (:class:`Supervisor`).  Every tick the watchdog checks the sensor stream and
the estimate; any fault sends the safe state *in the same tick* it is detected, and is
recorded with its cause (an event on its first tick; a count per kind).  Bounds, from
:class:`~birthsim.rt.config.LoopConfig`:

==================  ==========================================================  ===============================
kind                condition                                                   detected within
==================  ==========================================================  ===============================
``timeout``         no valid SENSOR datagram for ``sensor_timeout``             sensor_timeout + 1 period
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
scheduling lateness.  After a fault the loop stays safe (latched) until a ``reset``
command finds the data healthy, or, with ``auto_recover > 0``, until the data has been
healthy for that long; integrators are reset on re-arming.

**Rig side** (:class:`RigGuard`): voltages clamped to [0, 10] V; non-finite set-points
refused; the safe state by itself when no valid command arrived for ``command_timeout``
or the loop asks for it; interlocks (over-pressure, end-of-stroke switches) hold the safe
state for ``interlock_hold``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import protocol
from .config import U_MAX, U_MIN, U_SAFE

KINDS = ("timeout", "packet", "delayed", "tracker_stale", "nan", "sensor_range", "pressure", "stroke",
         "workspace", "rig", "controller", "internal", "operator")
BIT = {k: 1 << i for i, k in enumerate(KINDS)}

# loop states (logged as numbers)
WAIT, RUN, SAFE, STOP = 0, 1, 2, 3
STATE_NAMES = {WAIT: "wait", RUN: "run", SAFE: "safe", STOP: "stop"}


@dataclass
class Supervisor:
    """The loop's fault bookkeeping and its state machine WAIT -> RUN <-> SAFE -> STOP."""

    period: float
    arm_after: float
    auto_recover: float
    log_event: callable = None
    state: int = WAIT
    active: int = 0                      # fault bits of the current tick
    latched: dict = field(default_factory=dict)   # kind -> cause, kept until reset
    counts: dict = field(default_factory=lambda: {k: 0 for k in KINDS})
    first_fault_t: dict = field(default_factory=dict)
    healthy_since: float | None = None
    last_cause: str = ""
    _prev: int = 0
    _causes: dict = field(default_factory=dict)   # kind -> cause, of the current tick

    def begin_tick(self) -> None:
        self._prev = self.active
        self.active = 0
        self._causes = {}

    def fault(self, kind: str, cause: str) -> None:
        bit = BIT[kind]
        if not self.active & bit:
            self._causes[kind] = cause
        self.active |= bit

    def end_tick(self, t: float, k: int) -> int:
        """Apply this tick's faults to the state; return the state to act on."""
        rising = self.active & ~self._prev
        for kind in KINDS:
            if rising & BIT[kind]:
                self.counts[kind] += 1
                cause = self._causes.get(kind, "")
                self.last_cause = f"{kind}: {cause}"
                self.first_fault_t.setdefault(kind, t)
                if self.log_event:
                    self.log_event(t=t, k=k, event="fault", kind=kind, cause=cause,
                                   state_before=STATE_NAMES[self.state])
        if self.active:
            self.healthy_since = None
            if self.active & BIT["operator"] and self.state != STOP:   # the operator's safe latches from any state
                self.latched.setdefault("operator", self._causes.get("operator", ""))
                self._set(SAFE, t, k, self.last_cause)
            if self.state in (RUN, SAFE):          # in WAIT a fault only delays the arming
                for kind in KINDS:
                    if self.active & BIT[kind]:
                        self.latched.setdefault(kind, self._causes.get(kind, ""))
                if self.state == RUN:
                    self._set(SAFE, t, k, self.last_cause)
            return self.state
        if self.healthy_since is None:
            self.healthy_since = t
        healthy_for = t - self.healthy_since
        if self.state == WAIT and healthy_for >= self.arm_after - 1e-12 and not self.latched:
            self._set(RUN, t, k, "data healthy")
        elif self.state == SAFE and self.auto_recover > 0 and healthy_for >= self.auto_recover - 1e-12 \
                and "operator" not in self.latched:
            self.latched.clear()
            self._set(RUN, t, k, f"auto-recover after {healthy_for:.3f} s of healthy data")
        return self.state

    def reset(self, t: float, k: int) -> tuple[bool, str]:
        """Operator reset: re-arm if no fault is active now."""
        if self.state == STOP:
            return False, "the loop is stopping"
        if self.active:
            kinds = [kk for kk in KINDS if self.active & BIT[kk]]
            return False, f"faults still active: {', '.join(kinds)}"
        if self.state == RUN:
            return True, "already running"
        self.latched.clear()
        self._set(WAIT, t, k, "operator reset")
        return True, "reset: re-arming once the data has been healthy for arm_after"

    def stop(self, t, k, reason):
        self._set(STOP, t, k, reason)

    def _set(self, new, t, k, why):
        if new != self.state:
            if self.log_event:
                self.log_event(t=t, k=k, event="state", old=STATE_NAMES[self.state], new=STATE_NAMES[new], why=why)
            self.state = new
            if new == WAIT:
                self.healthy_since = None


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
