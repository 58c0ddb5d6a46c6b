"""Every number of the real-time layer, named, with its unit, its bounds and its source.

Tags as in ``docs/NOTES.md``: **[pub]** published (source given), **[paper]** the
paper, **[est]** an engineering estimate (a parameter, never a hidden constant), **[own]** a
design choice of this layer (a safety bound or a software setting), with the reason.

Typed configurations, each a frozen schema of :mod:`birthsim.settings` (every key has a
unit, a default, bounds, a doc and a source; ``--set key=value`` overrides through
:func:`override`; an unknown key, a value of the wrong type, a non-finite value or one
outside its bounds is an error that names the key, the value and the bound):

- :class:`PressureSensor`, :class:`Tracker`, :class:`EstimatorSettings` (declared in
  :mod:`birthsim.sensing`, shared with the simulator's rig sensing): the Honeywell
  40PC100G2A chain and the ADC behind it, the Trackstar tracker (NOTES 3), the estimator;
- :class:`RigConfig`: the simulated rig process (plant step, rates, sensors, watchdog);
- :class:`LoopConfig`: the control loop (rate, watchdog bounds, limits, estimator, log).

**Every timeout and limit has a safe bound** (the ``*_MAX`` constants below, each with its
reason): a value beyond it would switch a safety net off without a word (``--set
sensor_timeout=1e9``, or a unit slip such as milliseconds typed for seconds).

The plant's own physical parameters (areas, masses, the valve lag ``tau_valve``) stay in
:mod:`birthsim_models.params` (``--param NAME=VALUE``, :func:`parse_params`); this module
holds only what the hardware loop adds.
"""
from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from typing import ClassVar

from birthsim_models import params as _params

from .. import settings
from ..scenario import (B_CL_MAX, DT_PLANT, F_MAX, INITIAL_P, INITIAL_T, K_CL_MAX, K_PNEUD, POSITION, SEED_MAX,
                        SLOW_MAX, SPEED_MAX)
from ..scenario import K_PNEUD_MAX  # noqa: F401  (the loop's bound on live K_pneud commands)
from ..scenario import LOAD_MARGIN, LOAD_MARGIN_ATM, LOAD_MARGIN_BOUNDS
from ..sensing import TIMEOUT_MAX, U_CLOSED, EstimatorSettings, PressureSensor, Tracker  # noqa: F401  (re-exported)
from ..settings import Invalid, setting, table
from birthsim_models.controller_table import NAMES as CONTROLLERS


# The MPYE set-point range and its closed mid position (NOTES 2 [pub]: 0-10 V, 5 V = flow
# blocked); the safe state of both sides of the link.
U_MIN, U_MAX, U_SAFE = 0.0, 10.0, U_CLOSED   # V
INJECT_DELAY = 0.05    # s, default extra latency of the rig's "delay" fault injection  [own]
INJECT_RANGE_V = 4.9   # V, sensor output of the "range" fault injection: above v_valid_hi  [own]

# --- safe bounds of the watchdog and the limits  [own], each with its reason -------------------
# TIMEOUT_MAX (birthsim.sensing, 0.1 s): a link or a tracker that stops is noticed within
# it.  Bounds sensor_timeout, tracker_timeout and the rig's command_timeout.
# A packet's age is a delay in the loop: a delay tau costs omega tau of phase.  At the
# stiffest mode of section 7, sqrt(K_cl / M) = sqrt(3000 / 2) = 39 rad/s, 0.05 s is 110
# degrees, more than the closed loop has.
PACKET_AGE_MAX = 0.05      # s
# Holding a fault or waiting longer to arm is safe, only slower: beyond these a unit slip is
# likelier than intent (and the operator's `reset` is the tool for long waits).
HOLD_MAX = 1.0             # s, packet_fault_hold
ARM_MAX = 10.0             # s, arm_after, the rig's interlock_hold
# Arming counts the sensor datagrams that actually arrived: ARM_MAX at the highest rate, RATE[1].
ARM_SAMPLES_MAX = 200000   # datagrams, arm_samples
RECOVER_MAX = 60.0         # s, auto_recover
# The pressure chain saturates at v_sat_hi = 4.75 V, 8.3 bar abs (40PC100G2A line, NOTES 3);
# a pressure limit above 8 bar abs could never fire (p_max, the rig's p_interlock).  Below
# 1.5 bar abs the limit trips with the chambers almost at rest.
P_LIMIT = (1.5e5, 8.0e5)   # Pa abs
# The chambers rest at P_atm = 1 bar abs (paper T3): a low-pressure limit at or above it trips
# at rest.
P_LOW_MAX = 0.9e5          # Pa abs
# Stroke margins: below 1 mm (the tracker's static error is 1.4 mm RMS, NOTES 3) the check fires in
# the end stop; above 5 cm (a quarter of the 0.2 m stroke l1) too little stroke is left.
STROKE_MARGIN = (1.0e-3, 0.05)   # m
# Rates: below 100 Hz the gains of section 7 (up to 200 1/s) give C T = 2, an unstable
# discrete loop; above 20 kHz a tick (50 us) is shorter than one Python tick's work.
RATE = (100.0, 20000.0)    # Hz
VOLTS = (U_MIN, U_MAX)     # V, the MPYE set-point range (NOTES 2)
# The software settings (estimator, reference moves, log intervals, scheduling) and the sensor
# constants are bounded to sanity ranges, given in their docs: beyond them a value is likelier a
# unit slip than a choice.

# --- the command channel, reference moves, forces and run lengths  [own], each with its reason ---
# A tick serves at most CMD_PER_TICK of the owner's requests and starts none once
# CMD_BUDGET_FRACTION of its period went to commands; the rest wait in order.  A set or ref is
# checked by the tick's compiled code (eq. (64) and the workspace at the 11 points of the path:
# 1.7 us p50 and 2.6 us p99 for a set, 3.1 and 5.0 us for a ref, on this loaded two-core
# machine); what a set costs a Python tick is its reading, parsing, reply and event, about
# 45 us p50 (94 us a tick without a command, 139 with one set: benchmarks/rt_flood.py,
# command_cost).  Four requests a tick once made a
# 20,000-request flood miss 20 deadlines against 2 and 1 in the quiet windows of the same run:
# one request a tick (1000 a second, far more than an operator sends) and none started after
# 0.1 ms keep the commands' share of a tick to one request.
CMD_PER_TICK = 1
CMD_BUDGET_FRACTION = 0.1
# --engine c: the supervisor forwards a request to birthsim-rt only while fewer than CMD_IN_FLIGHT
# are waiting for their result; the rest are refused as `busy`, with a reply.  One: the program's
# queue of messages (OUTQ_SLOTS of birthsim_rt_main.c) then holds at most one result, so an owner's
# flood cannot crowd out the tick's fault and state events, and a result is never dropped (a flood
# of 2,116 commands lost 1,708 of its results without it).
CMD_IN_FLIGHT = 1
# A forwarded request whose result has not come back within CMD_RESULT_TIMEOUT is answered as lost
# and its credit returned; it takes one tick (1 ms) and a message, so 2 s is a program stalled or
# a queue overflowed (counted in the report's messages_lost), never a slow tick.
CMD_RESULT_TIMEOUT = 2.0   # s
# A datagram without the token costs no reply and none of that budget: a tick reads and drops up
# to CMD_DROP_PER_TICK of them (a recvfrom and a substring search, about 2.2 us each here, so
# some 0.1 ms a tick at the cap; more when the machine is loaded).  32 a tick drains 32,000 a
# second at 1 kHz, three times the 20,000-in-2-s flood of issue 22, so that the socket's queue
# (CMD_RCVBUF) keeps room for the owner's requests and a backlog after a stall is gone within a
# few ticks.  The owner's requests read
# meanwhile wait, in order, in a queue of CMD_QUEUE_MAX (served CMD_PER_TICK a tick; when it is
# full the tick stops reading and the rest wait in the socket).
CMD_DROP_PER_TICK = 32
CMD_QUEUE_MAX = 16
# The command socket's receive buffer, asked for (the kernel doubles it for its bookkeeping and
# caps it at net.core.rmem_max): 512 KiB queues 1,260 small requests here, 126 ms of the
# 10,000-a-second flood, against 256 (25 ms) at the default 208 KiB.  A stall of the reader (the
# C engine's supervisor, not a real-time process, once fell that far behind on this loaded
# machine and the kernel dropped one of the owner's requests with the flood) then loses nothing,
# and a full queue is still drained within 40 ticks at CMD_DROP_PER_TICK.
CMD_RCVBUF = 512 * 1024    # bytes
# One reference move at a time: a move blocks every later `ref` until it ends.  The longest
# move of the defaults (the 0.2 m stroke l1 at ref_speed 0.05 m/s) takes 4 s; beyond a minute
# (ref_min_time's bound too) a unit slip (ms typed for s) is likelier than intent.
REF_DURATION_MAX = 60.0    # s
# A reference path (a `set` along the rest of a move, a `ref`, the arming move) is checked for the
# workspace and eq. (64) at PATH_POINTS points, evenly spaced in the move's parameter: 11 keeps a
# check within the command budget's order (0.1-0.3 ms in Python, a few us in C) and the points
# within 2 cm of each other on the longest straight move of the workspace (0.2 m).
PATH_POINTS = 11
# An arming move starts the K_pneud reference from the measured K_pneu, floored at this (a
# measured K_pneu of 0 or less would be an invalid reference; the bound K_PNEUD is positive).
K_PNEUD_ARM_MIN = 1.0      # N/m
# The rig's external forces (--forces): the scenarios' F_MAX (above the cylinders' 295 N at
# 6 bar, paper T1, a force only drives the robot into a stroke end); at most as many steps
# as the scenarios' 1000 force periods hold (4 each), ramps at most SLOW_MAX.
FORCE_MAX = F_MAX          # N, each axis
FORCE_STEPS_MAX = 4000
FORCE_RAMP_MAX = SLOW_MAX  # s
# --duration of the loop and the rig: 0 runs until stopped; a stated length is at most a week
# (a tick log of 1 kHz records grows by about 0.5 GB an hour).
RUN_DURATION_MAX = 7 * 86400.0   # s
# The rig reads at most RIG_RX_PER_TICK datagrams a tick, before its first session as during one
# (rig_server.RigServer._drain); the rest wait in the socket's queue, which the kernel bounds
# (what overflows it is dropped).  A session's loop sends one command a tick, so a cap of 32
# drains what a stall left waiting (at most the whole queue: 256 COMMAND datagrams of 80 bytes
# in the default 208 KB buffer) in 9 ticks.  One datagram costs 3-4 us malformed or without a
# session, 7 us with its tag checked (p50, `benchmarks/rig_rx.py`): 32 of them take 0.1-0.23 ms,
# under a quarter of the 1 ms period, whatever an unconnected sender floods in before a session.
RIG_RX_PER_TICK = 32
# --take-over (rt/session.py acquire): the old loop is given TAKEOVER_REPLY for each reply of its
# command channel (`safe`, then `stop`; a tick serves a request within a period, the client's
# default timeout) and TAKEOVER_WAIT to give the session's lock up after it was asked (its next
# tick ends it; then the safe state, the log and report written; the C engine's supervisor waits
# up to STOP_TIMEOUT = 5 s for its program): twice that, before a refusal in one line.
TAKEOVER_REPLY = 2.0       # s
TAKEOVER_WAIT = 10.0       # s


class ConfigError(settings.SettingError):
    """A configuration key or value that the tables refuse."""


_Table = settings.schema_base(ConfigError)


@dataclass(frozen=True)
class RigConfig(_Table):
    """The simulated rig process (``python -m birthsim.rig``)."""

    NAME: ClassVar[str] = "rig"

    rate_hz: float = setting(1000.0, "Hz", RATE, "rig tick (plant advance + one sensor packet)", "[own] = control rate")
    plant_step: float = setting(1.0e-4, "s", DT_PLANT, "RK4 step inside birthsim_plant_advance; a whole number per "
                                "tick", "[est] NOTES 1 (0.1 ms)")
    command_timeout: float = setting(0.05, "s", (0.0, TIMEOUT_MAX), "without a valid command -> valves to 5 V",
                                     "[own] 50 control periods; bound: TIMEOUT_MAX", open="lo")
    max_catch_up: float = setting(0.5, "s", (0.0, 1.0), "a longer stall is not integrated (plant paused); 1 s = 1e4 "
                                  "RK4 steps in one call", "[own] keeps one call bounded", open="lo")
    interlock_hold: float = setting(0.1, "s", (0.0, ARM_MAX), "the rig keeps the safe state after an interlock",
                                    "[own]", open="lo")
    sync_phase: float = setting(0.5, "periods", (0.0, 1.0), "the rig's tick after the loop's, from the commands' "
                                "timestamps (loopback: one clock): the loop's command waits half a period for the "
                                "rig's tick, the rig's sample half a period for the loop's, and the rig never ticks "
                                "at the loop's deadline", "[own] docs/realtime.md, the stiffness over UDP in real time",
                                open="hi")
    sync_step: float = setting(2.0e-6, "s", (0.0, 1.0e-4), "most the rig's deadlines move per command to keep "
                               "sync_phase (0: a free-running rig tick)", "[own] 0.25 s to lock from half a period "
                               "off; a late loop tick moves the phase by one step")
    stroke_switch_margin: float = setting(2.0e-3, "m", STROKE_MARGIN, "before a stroke end: end-of-stroke switch "
                                          "opens", "[own] reed switches")
    p_interlock: float = setting(7.5e5, "Pa", P_LIMIT, "absolute, measured: above it the rig goes safe",
                                 "[own] supply + 0.5 bar; bound: P_LIMIT")
    seed: int = setting(0, "-", (0, SEED_MAX), "RNG seed of every sensor model",
                        "[own] explicit, so that a run is reproducible from its configuration")
    # initial plant state: at rest at this Cartesian position, chambers at p0, T0 (NOTES 5, scenario 7.2)
    x0: float = setting(0.350, "m", POSITION, "initial x_c", "[paper] s7.2 reference")
    y0: float = setting(-0.005, "m", POSITION, "initial y_c", "[paper] s7.2 reference")
    p0: float = setting(1.0e5, "Pa", INITIAL_P, "absolute, in all four chambers", "[paper] T3 / NOTES 4", open="lo")
    T0: float = setting(298.0, "K", INITIAL_T, "in all four chambers", "[paper] T3", open="both")
    pressure: PressureSensor = table(PressureSensor, "the rig's pressure chain")
    tracker: Tracker = table(Tracker, "the rig's tracker")

    def validate(self):
        # the ratio of rig period to plant step is validated here, once, so the rig and the loop cannot disagree
        ratio = self.period / self.plant_step
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise Invalid(f"the rig period 1/{{0}} = {self.period:g} s is not a whole number of plant steps "
                          f"of {{1}} = {self.plant_step:g} s", "rate_hz", "plant_step")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def n_sub(self) -> int:
        """Plant steps per rig tick (an integer: :meth:`validate`)."""
        return int(round(self.period / self.plant_step))


@dataclass(frozen=True)
class LoopConfig(_Table):
    """The control loop (``python -m birthsim.loop``)."""

    NAME: ClassVar[str] = "loop"

    rate_hz: float = setting(1000.0, "Hz", RATE, "control rate", "[est] NOTES 1 (1 ms ZOH)")
    controller: str = setting("backstepping", "-", None, "the control law", "[paper] s5 / s7", choices=CONTROLLERS)
    # reference and schedule: the disturbance scenario 7.2 (NOTES 5)
    x_cd: float = setting(0.350, "m", POSITION, "reference x", "[paper] s7.2")
    y_cd: float = setting(-0.005, "m", POSITION, "reference y", "[paper] s7.2")
    K_pneud1: float = setting(6000.0, "N/m", K_PNEUD, "pneumatic stiffness reference, cylinder 1",
                              "[paper] s7.2")
    K_pneud2: float = setting(3000.0, "N/m", K_PNEUD, "pneumatic stiffness reference, cylinder 2",
                              "[paper] s7.2")
    K_clx: float = setting(1500.0, "N/m", (0.0, K_CL_MAX), "closed-loop stiffness along x (eq. 64 checked)",
                           "[paper] s7.2")
    K_cly: float = setting(1500.0, "N/m", (0.0, K_CL_MAX), "closed-loop stiffness along y", "[paper] s7.2")
    B_cl1: float = setting(250.0, "N s/m", (0.0, B_CL_MAX), "closed-loop damping, cylinder 1", "[paper] s7.2")
    B_cl2: float = setting(500.0, "N s/m", (0.0, B_CL_MAX), "closed-loop damping, cylinder 2", "[paper] s7.2")
    K_clxy: float = setting(0.0, "N/m", (-K_CL_MAX, K_CL_MAX),
                            "off-diagonal Cartesian stiffness (controllers with a full Cartesian stiffness only)",
                            "own (the paper's K_cart is diagonal)")
    # the static load (birthsim.feasibility.check_load): the start request and every set and ref
    load_force_max: float = setting(0.0, "N", (0.0, F_MAX), "largest expected end-effector force: the start "
                                    "request and every set or ref must hold it in every direction (LOAD_DIRECTIONS) "
                                    "at the target, the chamber pressures within [P_atm, P_s] less the margins and "
                                    "the loaded pose inside the strokes; 0: not checked",
                                    "[own] the loop does not know the rig's forces: 50 N is section 7.2's push "
                                    "(docs/realtime.md, the load check)")
    load_margin: float = setting(LOAD_MARGIN, "-", LOAD_MARGIN_BOUNDS, "share of P_s - P_atm kept below the supply "
                                 "by the predicted chamber pressures", "[own] birthsim.scenario.LOAD_MARGIN")
    load_margin_atm: float = setting(LOAD_MARGIN_ATM, "-", LOAD_MARGIN_BOUNDS, "share of P_s - P_atm kept above the "
                                     "atmosphere", "[own] birthsim.scenario.LOAD_MARGIN_ATM")
    ref_speed: float = setting(0.05, "m/s", (1e-4, SPEED_MAX), "mean speed of a reference move",
                               "[own] slow, haptic use")
    ref_min_time: float = setting(0.5, "s", (0.0, 60.0), "shortest reference move (also the K_pneud ramp)", "[own]")
    # watchdog bounds (see the *_MAX constants for the reasons of their upper bounds)
    sensor_timeout: float = setting(0.02, "s", (0.0, TIMEOUT_MAX), "without a valid sensor packet -> safe; at least "
                                    "one control period", "[own] 20 rig periods; bound: TIMEOUT_MAX", open="lo")
    packet_age_max: float = setting(0.02, "s", (0.0, PACKET_AGE_MAX), "bound on a packet's age from the echoed "
                                    "command", "[own] catches delayed links; bound: PACKET_AGE_MAX", open="lo")
    tracker_timeout: float = setting(0.05, "s", (0.0, TIMEOUT_MAX), "oldest acceptable tracker sample",
                                     "[own] 3 periods at 80 Hz + latency; bound: TIMEOUT_MAX", open="lo")
    packet_fault_hold: float = setting(0.05, "s", (0.0, HOLD_MAX), "a malformed datagram keeps the packet fault "
                                       "active", "[own] a burst is one episode; bound: HOLD_MAX")
    arm_after: float = setting(0.05, "s", (0.0, ARM_MAX), "of healthy data before the first arming",
                               "[own] estimator settles; bound: ARM_MAX")
    arm_samples: int = setting(50, "-", (1, ARM_SAMPLES_MAX), "sensor datagrams received in a row with no fault "
                               "before an arming (and an auto-recover), besides arm_after: without data the loop never "
                               "arms", "[own] the 50 ticks of docs/deploy.md at 1 kHz, one datagram a tick (arm_after "
                               "decides then: 51 datagrams); bound: ARM_SAMPLES_MAX")
    auto_recover: float = setting(0.0, "s", (0.0, RECOVER_MAX), "of healthy data after a fault to re-arm; 0: latch; "
                                  "else at least arm_after", "[own] a real rig waits for `reset`; bound: RECOVER_MAX")
    # limits
    u_min: float = setting(U_MIN, "V", VOLTS, "lowest set-point sent", "[pub] MPYE 0-10 V set-point (NOTES 2)")
    u_max: float = setting(U_MAX, "V", VOLTS, "highest set-point sent", "[pub] NOTES 2")
    u_safe: float = setting(U_SAFE, "V", VOLTS, "the safe state: closed mid position", "[pub] NOTES 2")
    stroke_margin: float = setting(5.0e-3, "m", STROKE_MARGIN, "kept from each stroke end by the estimate",
                                   "[own]; bounds: STROKE_MARGIN")
    stop_hysteresis: float = setting(2.0e-3, "m", (0.0, 0.02), "an end-stop contact (within the controller's "
                                     "ctl_aw_stop_margin of a stroke end: an end_stop event) ends once the estimate "
                                     "is this much farther from the end",
                                     "[own] above the estimate's sample-to-sample scatter at the stop (0.3 mm in the "
                                     "simulated rig), so that one contact is one begin and one end")
    p_min: float = setting(0.5e5, "Pa", (0.0, P_LOW_MAX), "absolute; below: sensor or model fault",
                           "[own] half an atmosphere; bound: P_LOW_MAX")
    p_max: float = setting(7.5e5, "Pa", P_LIMIT, "absolute; above: over-pressure",
                           "[own] supply 7 bar + 0.5 bar; bounds: P_LIMIT")
    # real-time settings
    rt_priority: int = setting(10, "-", (0, 99), "SCHED_FIFO priority where allowed (Linux: 1-99); 0: do not ask",
                               "[own] sleeps, never spins: cannot starve the machine")
    spin: float = setting(0.0, "s", (0.0, 1e-3), "of busy-wait before each deadline; below one period",
                          "[own] 0: sleep only (shared cores)")
    flush_interval: float = setting(0.1, "s", (0.0, 10.0), "between log flushes (what a crash may lose)",
                                    "[own] a crash loses at most a fraction of a second", open="lo")
    fsync_interval: float = setting(1.0, "s", (0.0, 60.0), "between fsyncs by a helper thread; 0: none", "[own]")
    pressure: PressureSensor = table(PressureSensor, "the loop's model of the pressure chain")
    tare_samples: int = setting(0, "-", (0, 100000), "pressure samples before the first arming averaged to zero "
                                "each sensor's offset (0: none); only with the chambers vented during the wait, e.g. "
                                "the supply off: closed MPYE valves leak (NOTES 2), so the simulated rig's chambers "
                                "rise by kPa within 50 ms", "[own] docs/findings.md (offsets of 0.2 % of span bias the "
                                "rendered stiffness from the reference, not from the rest)")
    estimator: EstimatorSettings = table(EstimatorSettings, "the position/velocity estimator (estimator.py)")

    def validate(self):
        # cross-field rules the single bounds cannot express
        if not self.p_min < self.p_max:
            raise Invalid(f"{{0}} = {self.p_min:g} Pa must be below {{1}} = {self.p_max:g} Pa", "p_min", "p_max")
        if not self.u_min < self.u_max:
            raise Invalid(f"{{0}} = {self.u_min:g} V must be below {{1}} = {self.u_max:g} V", "u_min", "u_max")
        if not self.u_min <= self.u_safe <= self.u_max:
            raise Invalid(f"{{0}} = {self.u_safe:g} V must lie in [{{1}}, {{2}}] = [{self.u_min:g}, {self.u_max:g}] V",
                          "u_safe", "u_min", "u_max")
        if self.sensor_timeout < self.period:
            raise Invalid(f"{{0}} = {self.sensor_timeout:g} s is shorter than one control period 1/{{1}} = "
                          f"{self.period:g} s", "sensor_timeout", "rate_hz")
        if not self.spin < self.period:
            raise Invalid(f"{{0}} = {self.spin:g} s must be shorter than one control period 1/{{1}} = "
                          f"{self.period:g} s (it would busy-wait always)", "spin", "rate_hz")
        if self.auto_recover and self.auto_recover < self.arm_after:
            raise Invalid(f"{{0}} = {self.auto_recover:g} s must be 0 (latch) or at least {{1}} = "
                          f"{self.arm_after:g} s: re-arming after a fault needs the data healthy as long as "
                          f"the first arming", "auto_recover", "arm_after")

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


def override(cfg, assignments: typing.Iterable[str], origin: str = "--set"):
    """``cfg`` with ``key=value`` overrides (values as TOML); nested tables as ``pressure.noise_v_rms=2e-3``."""
    return settings.override(cfg, assignments, origin)


def parse_params(assignments: typing.Iterable[str], flag: str = "--param") -> dict[str, float]:
    """``NAME=VALUE`` plant/controller parameter overrides, checked against :mod:`birthsim_models.params`."""
    out = settings.parse_param_assignments(_params.PARAMS, assignments, flag, ConfigError)
    try:                                   # relations between parameters (S_n < S_p, ...)
        _params.pack(out)
    except _params.ParameterError as exc:
        raise ConfigError(f"{flag}: {exc}") from None
    return out


def check_forces(forces) -> None:
    """Refuse a force schedule (:class:`~birthsim.rt.rigsim.ForceSchedule`) beyond :data:`FORCE_MAX`,
    :data:`FORCE_STEPS_MAX` or :data:`FORCE_RAMP_MAX`, naming the value and the bound (ConfigError)."""
    if not 0.0 < forces.ramp <= FORCE_RAMP_MAX:
        raise ConfigError(f"--forces {forces.spec!r}: ramp = {forces.ramp:g} s is outside (0, {FORCE_RAMP_MAX:g}] s")
    for axis, steps in (("x", forces.steps_x), ("y", forces.steps_y)):
        if len(steps) > FORCE_STEPS_MAX:
            raise ConfigError(f"--forces {forces.spec!r}: {len(steps)} steps along {axis}, at most {FORCE_STEPS_MAX}")
        level = 0.0
        for t, dF in sorted(steps):
            level += dF
            if not (math.isfinite(t) and t >= 0.0):
                raise ConfigError(f"--forces {forces.spec!r}: step time {t!r} s must be finite and not negative")
            if not abs(level) <= FORCE_MAX:
                raise ConfigError(f"--forces {forces.spec!r}: F_{axis} = {level:g} N from t = {t:g} s is outside "
                                  f"[-{FORCE_MAX:g}, {FORCE_MAX:g}] N")


def check_duration(value: float, flag: str = "--duration") -> float:
    """A run length: 0 (until stopped) or in (0, :data:`RUN_DURATION_MAX`] s; ConfigError naming the value and bound."""
    if not (math.isfinite(value) and 0.0 <= value <= RUN_DURATION_MAX):
        raise ConfigError(f"{flag} {value!r} s is outside [0, {RUN_DURATION_MAX:g}] s (0: until stopped)")
    return float(value)


def check_rig(cfg: RigConfig) -> None:
    """Check a rig configuration (bounds and cross-field rules; :meth:`RigConfig.validate`)."""
    settings.check(cfg)


def check_loop(cfg: LoopConfig) -> None:
    """Check a loop configuration (bounds and cross-field rules; :meth:`LoopConfig.validate`)."""
    settings.check(cfg)


def describe(schema=LoopConfig) -> list[settings.Entry]:
    """Every key of ``LoopConfig`` or ``RigConfig`` (unit, default, bounds, doc, source): for generated docs."""
    return settings.describe(schema)
