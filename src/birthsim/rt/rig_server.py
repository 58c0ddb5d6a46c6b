"""``python -m birthsim.rig``: the simulated rig as a real-time UDP I/O target on loopback.

Each rig tick (1 kHz by default, absolute deadlines):

1. check the session file (:mod:`birthsim.rt.session`, every ``SESSION_POLL``): a new one
   is a new session -- its key, its loop address (the socket is ``connect()``-ed to it: the
   rig never takes a peer from a datagram), sequence numbers anew, the safe state until its
   first command; a removed one ends the session; then drain the command socket (the
   sender checked, decoded, the tag checked, replays dropped: :meth:`RigServer.accept`;
   keep the newest valid command);
2. decide the set-points (:class:`~birthsim.rt.safety.RigGuard`: clamp to 0-10 V, the
   safe state at 5 V when commands stop for ``command_timeout`` or the loop asks,
   interlocks);
3. advance the plant through the spool lag by one ``birthsim_plant_advance`` call; after
   a stall it advances by all the ticks that passed (plant time stays locked to wall
   time; one call, no burst);
   and keep the tick ``sync_phase`` periods (half a period) after the loop's: each new
   command's timestamp is the loop's tick start on the same CLOCK_MONOTONIC (the rig is on
   loopback), and the rig's later deadlines move by at most ``sync_step`` toward that phase
   (:func:`~birthsim.rt.timing.phase_step`, the tick index and the plant time unchanged).  So,
   unless one of them is half a period late, the loop's command does not arrive just after
   the rig's tick has taken the last one (a tick of delay, and two commands in the next
   tick), and the rig's tick, at the loop's SCHED_FIFO priority, does not hold the CPU at
   the loop's deadline (docs/realtime.md, "The stiffness over UDP in real time").  Timestamps more than
   ``SYNC_CLOCK_MAX`` away from the rig's clock are another clock's: the rig then runs free
   (a warning and a ``sync`` event say so);
4. read the sensor models and send one SENSOR datagram to the loop (with any fault
   injection active at that time);
5. append a record to the rig's own log (true state, forces, set-points).

On SIGINT or SIGTERM (or at ``--duration``) the rig applies the safe state, sends a last
SENSOR datagram flagged ``RIG_EXIT``, flushes its log and writes its report.

The plant's clock starts on the first valid command (an I/O target waiting for its host);
until then the robot rests at its initial state.  Bound to 127.0.0.1 only.  Without a
session nothing is sent; every datagram is dropped (``auth``: no key).  Dropped datagrams
(``peer``, ``auth``, ``replay``) are counted in the report's ``rx_dropped`` and logged as
``rx_dropped`` events (at most one per kind and second, with the count); malformed ones
likewise in ``rx_errors`` and ``rx_error`` events.  A tick reads at most
``RIG_RX_PER_TICK`` datagrams (:mod:`birthsim.rt.config`), before a session as during one:
a flood waits in the socket's bounded queue instead of stretching the tick.

Fault injection for tests (``--inject KIND@T0+DUR[:ARG]``, rig time, repeatable):
``silence`` (send nothing), ``nan`` (NaN pressure output P_p1 and pose x), ``garbage``
(random bytes), ``truncate`` (datagrams cut short), ``version`` (wrong protocol
version), ``crc`` (one flipped payload byte), ``delay`` (datagrams held ARG seconds,
default 0.05), ``freeze`` (the tracker stops updating), ``range`` (pressure output P_n2
at 4.9 V, above the sensor's band), ``deaf`` (ignore all commands).  ``version`` sends the
previous protocol version's number; ``crc`` flips a byte after the tag was computed.

Example::

    python -m birthsim.rig --port 47000 --forces plateaus:F=50,period=4,n=2,start=1 --log runs/rig/r1

(the loop, started with ``--rig 127.0.0.1:47000``, opens the session: both default to the
same session file).

``--plant-valve-map FILE`` gives the simulated plant's valves another map than the
synthesized one (format and measurement: ``docs/valve_maps.md``); its file and SHA-256 go to
the log's header and the report (``valve_maps``).  The loop's ``--ctl-valve-map`` is the
controller's map, apart.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import socket
import sys
from dataclasses import asdict, dataclass

import numpy as np

from birthsim_models import layout as L

from .. import valve_maps
from . import protocol, session, ticklog
from .config import (INJECT_DELAY, INJECT_RANGE_V, RIG_RX_PER_TICK, RUN_DURATION_MAX, ConfigError, RigConfig,
                     check_duration, check_forces, check_rig, override, parse_params)
from .rigsim import ForceError, ForceSchedule, SimulatedRig
from .safety import RigGuard
from .timing import GcPause, MonotonicClock, Stat, Ticker, phase_step, setup_realtime

log = logging.getLogger("birthsim.rig")

# A command's timestamp further than this from the rig's clock is not on the rig's clock (not the same machine's
# CLOCK_MONOTONIC, or a command many seconds old): the tick's sync to the loop's is then off.  [own] far above any
# delay a live session survives (the loop's watchdog: packet_age_max <= 50 ms), far below boot-time differences.
SYNC_CLOCK_MAX = 1.0       # s

INJECT_KINDS = ("silence", "nan", "garbage", "truncate", "version", "crc", "delay", "freeze", "range", "deaf")


@dataclass(frozen=True)
class Injection:
    kind: str
    t0: float
    duration: float
    arg: float = math.nan

    def active(self, t: float) -> bool:
        return self.t0 <= t < self.t0 + self.duration

    @classmethod
    def parse(cls, spec: str) -> "Injection":
        try:
            kind, _, rest = spec.partition("@")
            when, _, arg = rest.partition(":")
            t0, _, dur = when.partition("+")
            inj = cls(kind.strip(), float(t0), float(dur), float(arg) if arg else math.nan)
        except ValueError:
            raise ValueError(f"--inject {spec!r}: expected KIND@T0+DURATION[:ARG]") from None
        for what, v in (("T0", inj.t0), ("DURATION", inj.duration)):
            if not (math.isfinite(v) and 0.0 <= v <= RUN_DURATION_MAX):
                raise ValueError(f"--inject {spec!r}: {what} = {v!r} s is outside [0, {RUN_DURATION_MAX:g}] s")
        if arg and not (math.isfinite(inj.arg) and 0.0 <= inj.arg <= 1.0):
            raise ValueError(f"--inject {spec!r}: ARG = {inj.arg!r} is outside [0, 1] (the delay, s)")
        if inj.kind not in INJECT_KINDS:
            raise ValueError(f"--inject {spec!r}: kind must be one of {', '.join(INJECT_KINDS)}")
        return inj


def rig_columns():
    cols = [("t", "s"), ("k", "-"), ("lateness", "s"), ("busy", "s"), ("n_adv", "ticks"), ("flags", "-"),
            ("cmd_seq", "-"), ("cmd_age", "s"), ("rx_errors", "-"), ("inject", "-"), ("mono", "s")]
    cols += [(f"U_cmd_{n}", "V") for n in ("p1", "n1", "p2", "n2")]
    cols += [(f"U_app_{n}", "V") for n in ("p1", "n1", "p2", "n2")]
    cols += [(f"spool_{n}", "V") for n in ("p1", "n1", "p2", "n2")]
    cols += [("F_ex", "N"), ("F_ey", "N")]
    cols += [("y1", "m"), ("y2", "m"), ("v1", "m/s"), ("v2", "m/s")]
    cols += [(f"P_{n}", "Pa") for n in ("p1", "n1", "p2", "n2")]
    cols += [(f"T_{n}", "K") for n in ("p1", "n1", "p2", "n2")]
    cols += [("x_c", "m"), ("y_c", "m")]
    cols += [(f"V_{n}", "V") for n in ("p1", "n1", "p2", "n2")]
    cols += [("x_m", "m"), ("y_m", "m"), ("tracker_age", "s"), ("tracker_seq", "-")]
    return cols


RIG_COL = {n: i for i, (n, _) in enumerate(rig_columns())}


def put(row, first: str, values) -> None:
    """Write consecutive columns of a rig record starting at column ``first``."""
    i = RIG_COL[first]
    row[i:i + len(values)] = values


class RigServer:
    """The simulated rig as a UDP I/O target: :meth:`run` serves rig ticks (see the module docstring).

    Parameters
    ----------
    lib : Library
        The loaded generated library (the plant).
    cfg : RigConfig
        Rate, sensors, seed, interlocks, command timeout.
    forces : ForceSchedule
        External force at the end effector.
    port : int
        UDP port on 127.0.0.1 (0: ephemeral; the bound one is :attr:`port`).
    injections : sequence of Injection
        Fault injections (rig time).
    log_base : str or os.PathLike, optional
        Base name of the rig's tick log (None: no log).
    duration : float
        Plant seconds to run after the first command (0: until a signal).
    session_file : str or os.PathLike, optional
        The session file the loop writes (default:
        :func:`~birthsim.rt.session.default_session_path` of the bound port).
    p : array_like, optional
        Plant parameters (default: the parameter table's defaults).
    rt_priority : int
        ``SCHED_FIFO`` priority to ask for (0: do not ask).
    port_file : str or os.PathLike, optional
        Write the bound port to this file.
    clock : optional
        The rig's clock (default :class:`~birthsim.rt.timing.MonotonicClock`).
    valve_map : ValveMap, optional
        The plant's valve map (:mod:`birthsim.valve_maps`; default: the synthesized map).
    """

    def __init__(self, lib, cfg: RigConfig, forces: ForceSchedule, port: int = 0, injections=(),
                 log_base=None, duration: float = 0.0, session_file=None, p=None, rt_priority: int = 0,
                 port_file=None, clock=None, valve_map=None):
        check_rig(cfg)
        check_duration(duration)
        session.check_port(port, "--port")
        if log_base:
            ticklog.check_new(log_base)
        self.cfg = cfg
        self.lib = lib
        self.plant_map = valve_map if valve_map is not None else valve_maps.default()
        self.sim = SimulatedRig(lib, cfg, forces, p, self.plant_map)
        self.guard = RigGuard(cfg, self.sim.l)
        self.injections = list(injections)
        self.duration = float(duration)
        self.clock = clock or MonotonicClock()
        self.rt_priority = rt_priority
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(("127.0.0.1", int(port)))      # loopback only
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.peer = None           # the session's loop address (from the session file only)
        self.key = None            # the session's key (None: no session, every datagram dropped)
        self.seq_guard = protocol.SeqGuard()
        self.watch = session.Watch(session_file if session_file is not None else
                                   session.default_session_path(self.port), self.clock.now)
        self.sessions = 0
        self.dropped = {k: 0 for k in protocol.DROP_KINDS}
        self._throttle = ticklog.Throttle()
        self.port_file = port_file
        self.log_base = log_base
        self.rng = np.random.default_rng(cfg.seed + 1)   # fault-injection draws, apart from the sensors'
        self._stop = None
        self.seq = 0
        self.cmd = None
        self.cmd_seq = 0
        self.cmd_t = -math.inf
        self.cmd_t_send = math.nan     # the newest command's timestamp: the loop's tick start, loop clock
        self.cmd_safe = True
        self.rx_errors = {k: 0 for k in protocol.ERROR_KINDS}
        self.rx_capped_ticks = 0   # ticks that stopped reading at RIG_RX_PER_TICK (more may have waited)
        self.n_rx = self.n_tx = 0
        self.delayed: list = []
        self.stats = {"lateness": Stat(), "busy": Stat()}
        self._frozen = None
        self._volts = self.sim.pressure_volts()
        self.writer = None
        self._started = None       # tick index at which the plant's clock started (None: not yet)
        self._k_adv = 0            # ticks of plant time advanced
        self._ticker = None        # the rig's deadlines (set by _serve), moved by _sync
        self.sync = {"on": cfg.sync_step > 0 and not self.clock.virtual, "steps": 0, "shift_us": 0.0}

    def _signal(self, signum, frame):
        self._stop = signal.Signals(signum).name

    def _drain(self, now, t_rig, deaf):
        """The session file checked, then at most ``RIG_RX_PER_TICK`` datagrams read and judged (:meth:`accept`).

        What is left waits in the socket's queue for the next ticks (the kernel drops what overflows
        it); a tick that stopped at the cap is counted (report ``rx_capped_ticks``).
        """
        self._session(t_rig)
        for _ in range(RIG_RX_PER_TICK):
            try:
                data, addr = self.sock.recvfrom(2048)
            except OSError:               # nothing waiting (BlockingIOError), or an ICMP error of a send
                return
            self.n_rx += 1
            if not deaf:
                self.accept(data, addr, now, t_rig)
        self.rx_capped_ticks += 1

    def _session(self, t_rig):
        """Start or end a session as the session file says (see the module docstring)."""
        change = self.watch.poll()
        if change is None:
            return
        what, arg = change
        if what == "start" and arg.rig[1] != self.port:
            what, arg = "refused", f"{arg.path} names rig port {arg.rig[1]}, this rig listens on {self.port}"
        if what == "start":
            try:
                self.sock.connect(arg.loop)          # the kernel now delivers only the session's loop's datagrams
            except OSError as exc:
                what, arg = "refused", f"cannot connect to the loop at {arg.loop[0]}:{arg.loop[1]}: {exc}"
        if what == "start":
            self.key, self.peer = arg.key, self.sock.getpeername()
            self.seq_guard = protocol.SeqGuard()
            self.cmd_seq, self.cmd_safe = 0, True
            self.sessions += 1
            log.info("session %d: loop %s:%d (pid %d), from %s", self.sessions, *self.peer, arg.pid, arg.path)
            self._rig_event(t=t_rig, event="session", state="start", loop=f"{self.peer[0]}:{self.peer[1]}",
                            pid=arg.pid)
            return
        if self.key is not None or what == "refused":
            log.warning("session ended: %s", arg or "the session file was removed")
            self._rig_event(t=t_rig, event="session", state="end", cause=arg or "session file removed")
        self.key, self.peer, self.cmd_safe = None, None, True

    def _rig_event(self, **fields):
        if self.writer:
            self.writer.event(**fields)

    def accept(self, data: bytes, addr, now: float, t_rig: float) -> bool:
        """Judge one received datagram; keep it as the newest command if it passes every check.

        Checks, in order: the sender is the session's loop (``peer``), the decoder's checks
        (malformed: :attr:`rx_errors`; the tag with the session's key: ``auth``), the replay
        rules (``replay``).  ``peer``, ``auth`` and ``replay`` go to :attr:`dropped`.

        Returns
        -------
        bool
            The datagram was taken as the newest command.
        """
        if self.peer is not None and addr != self.peer:
            return self._drop("peer", f"datagram from {addr[0]}:{addr[1]}, not the session's loop", t_rig)
        try:
            m = protocol.decode(data, self.key, expect=protocol.TYPE_COMMAND)
        except protocol.ProtocolError as exc:
            if exc.kind == "auth":
                return self._drop("auth", str(exc), t_rig)
            self.rx_errors[exc.kind] += 1
            n = self._throttle(f"rx_error {exc.kind}", self.clock.now())
            if n:      # one event per kind a second, with the count since the last one (as rx_dropped)
                log.warning("%d malformed %s datagram(s): %s", n, exc.kind, exc)
                self._rig_event(t=t_rig, event="rx_error", kind=exc.kind, count=n, cause=str(exc))
            return False
        why = self.seq_guard.check(m.seq, m.echo_seq)
        if why:
            return self._drop("replay", why, t_rig)
        self.seq_guard.accept(m.seq, m.echo_seq)
        self.cmd = m.U
        self.cmd_seq = m.seq
        self.cmd_t = now
        self.cmd_t_send = m.t_send
        self.cmd_safe = bool(m.flags & protocol.CMD_SAFE)
        return True

    def _drop(self, kind: str, why: str, t_rig: float) -> bool:
        self.dropped[kind] += 1
        n = self._throttle(kind, self.clock.now())
        if n:      # before the session file is read, the loop's first commands are expected here
            log.log(logging.INFO if self.key is None else logging.WARNING, "dropped %d %s datagram(s): %s", n, kind,
                    why)
            self._rig_event(t=t_rig, event="rx_dropped", kind=kind, count=n, cause=why)
        return False

    def _send(self, data: bytes, now: float, t_rig: float):
        if self.peer is None:
            self.delayed.clear()
            return
        delay = next((i.arg if math.isfinite(i.arg) else INJECT_DELAY for i in self.injections
                      if i.kind == "delay" and i.active(t_rig)), None)
        if delay is not None:
            self.delayed.append((now + delay, data))
        elif not self.delayed:
            self._sendto(data)
        else:
            self.delayed.append((now, data))        # keep the order behind delayed datagrams
        while self.delayed and self.delayed[0][0] <= now:
            self._sendto(self.delayed.pop(0)[1])

    def _sendto(self, data):
        if self.peer is None:
            return
        try:
            self.sock.send(data)          # connected to the session's loop
            self.n_tx += 1
        except OSError:
            pass

    def _packet(self, now, t_rig, flags, volts, pose, age, tseq, active):
        self.seq = protocol.next_seq(self.seq)
        if "nan" in active:
            volts = volts.copy()
            volts[0] = math.nan
            pose = pose.copy()
            pose[0] = math.nan
        if "range" in active:
            volts = volts.copy()
            volts[3] = INJECT_RANGE_V
        data = protocol.encode_sensor(self.key, self.seq, now, flags, volts, pose, age, tseq, self.cmd_seq)
        if "garbage" in active:
            data = self.rng.bytes(int(self.rng.integers(1, 120)))
        elif "truncate" in active:
            data = data[: int(self.rng.integers(1, len(data)))]
        elif "version" in active:
            data = data[:2] + bytes([protocol.PROTOCOL_VERSION - 1]) + data[3:]
        elif "crc" in active:
            b = bytearray(data)
            b[protocol.HEADER.size + 3] ^= 0x40
            data = bytes(b)
        return data

    def run(self) -> dict:
        """Serve rig ticks until a signal or ``duration``; then the safe state, a last datagram, the report.

        Returns
        -------
        dict
            The rig's report (:meth:`report`), also written as ``BASE.report.json``.
        """
        if self.writer is None:
            self._open_log()
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._signal)
        notes = setup_realtime(self.rt_priority)
        self._write_port_file()
        log.info("rig listening on 127.0.0.1:%d (rate %g Hz, %d plant steps of %g s per tick, forces %s)",
                 self.port, self.cfg.rate_hz, self.cfg.n_sub, self.cfg.plant_step, self.sim.forces.spec)
        ticker = Ticker(self.cfg.period, self.clock)
        self._serve(ticker)
        if self._started is not None:
            self._send_exit()
        report = self.report(ticker, notes, self._started)
        if self.writer:
            self.writer.event(t=self.sim.t, event="exit", reason=self._stop)
            self.writer.close()
            ticklog.write_report(self.log_base, report)
        self.sock.close()
        log.info("rig stopped (%s): %s", self._stop, json.dumps(report["timing"]))
        return report

    def _open_log(self):
        """Open the rig's tick log (if a base name was given), its header carrying the run's provenance."""
        self.writer = None
        if self.log_base:
            meta = {"kind": "rig", "config": asdict(self.cfg), "forces": self.sim.forces.spec, "port": self.port,
                    "injections": [asdict(i) for i in self.injections], "protocol_version": protocol.PROTOCOL_VERSION,
                    "library_hash": self.lib.manifest["content_hash"], "params": self.sim.p.tolist(),
                    "valve_maps": {"plant": self.plant_map.describe()}}
            self.writer = ticklog.Writer(self.log_base, rig_columns(), meta)

    def _write_port_file(self):
        """Tell a supervising process the bound port (atomic replace)."""
        if self.port_file:
            ticklog.write_atomic(self.port_file, str(self.port))

    def _serve(self, ticker):
        """Release rig ticks at absolute deadlines until a signal or ``duration`` sets ``_stop``.

        Parameters
        ----------
        ticker : Ticker
            The rig's deadlines (period ``cfg.period``).
        """
        self._ticker = ticker
        with GcPause() as gcp:
            ticker.start()
            while self._stop is None:
                k, d, late = ticker.next()
                now = self.clock.now()
                if self._tick(k, d, late, now):
                    gcp.idle(now)

    def _tick(self, k, d, late, now) -> bool:
        """One rig tick, the module docstring's steps 1 to 5: commands, set-points, plant, sensors, log.

        Parameters
        ----------
        k : int
            Tick index of the ticker.
        d : float
            This tick's deadline, s.
        late : float
            How late the tick was released, s.
        now : float
            Rig clock at the tick's start, s.

        Returns
        -------
        bool
            False while the rig waits for its first valid command (the plant's clock has
            not started; nothing is sent or logged).
        """
        t_rig = (k - self._started) * self.cfg.period if self._started is not None else 0.0
        active = {i.kind for i in self.injections if self._started is not None and i.active(t_rig)}
        seq = self.cmd_seq
        self._drain(now, t_rig, "deaf" in active)
        if self.cmd_seq != seq:
            self._sync(d, t_rig)
        if self._started is None:
            if self.cmd is None:
                return False
            self._start_plant_clock(k)
            t_rig = 0.0
        self.stats["lateness"].add(late)
        n = self._ticks_owed(k, t_rig)
        U, flags = self._apply(t_rig, now, n)
        sensed = self._sense(active)
        if "silence" not in active and self.key is not None:      # without a session nothing is sent
            self._send(self._packet(now, t_rig, flags, *sensed, active), now, t_rig)
        if self.writer:
            self._record(k, d, late, now, n, flags, active, U, sensed)
        self.stats["busy"].add(self.clock.now() - d)
        if self.duration and self.sim.t >= self.duration - 1e-9:
            self._stop = "duration"
        return True

    def _sync(self, d, t_rig):
        """Move the later deadlines toward ``sync_phase`` periods after the newest command's tick (module docstring).

        Parameters
        ----------
        d : float
            This tick's deadline, s (rig clock).
        t_rig : float
            Rig time, s (for the event).
        """
        cfg = self.cfg
        if not self.sync["on"] or self._ticker is None:
            return
        if not abs(d - self.cmd_t_send) <= SYNC_CLOCK_MAX:
            self.sync["on"] = False
            why = (f"a command's timestamp is {d - self.cmd_t_send:+.3g} s from the rig's clock (bound "
                   f"{SYNC_CLOCK_MAX:g} s): not this machine's CLOCK_MONOTONIC")
            log.warning("rig tick not synced to the loop's: %s", why)
            self._rig_event(t=t_rig, event="sync", state="off", cause=why)
            return
        step = phase_step(d, self.cmd_t_send, cfg.sync_phase * cfg.period, cfg.period, cfg.sync_step)
        if step:
            self._ticker.shift(step)
            self.sync["steps"] += 1
            self.sync["shift_us"] += step * 1e6

    def _start_plant_clock(self, k):
        """The first valid command has arrived: plant time 0 is tick ``k``."""
        self._started = k
        if self.writer:
            self.writer.event(t=0.0, event="start", why="first valid command")
        log.info("first command from %s: plant clock started", self.peer)

    def _ticks_owed(self, k, t_rig) -> int:
        """Ticks of plant time to advance now: plant time locked to wall time after a stall, in one call.

        A stall longer than ``max_catch_up`` is not integrated: the plant pauses for the
        rest (an event and a warning say so).

        Parameters
        ----------
        k : int
            Tick index.
        t_rig : float
            Rig time, s (for the event).

        Returns
        -------
        int
            At least 1, at most ``max_catch_up / period``.
        """
        cfg = self.cfg
        n = (k - self._started + 1) - self._k_adv
        cap = max(1, int(cfg.max_catch_up / cfg.period))
        if n > cap:                     # a stall this long is not integrated: the plant pauses
            if self.writer:
                self.writer.event(t=t_rig, event="stall", seconds=n * cfg.period, integrated=cap * cfg.period)
            log.warning("rig stalled %.3f s; %.3f s integrated", n * cfg.period, cap * cfg.period)
            self._k_adv += n - cap
            n = cap
        return max(n, 1)

    def _apply(self, t_rig, now, n):
        """Set-points through the guard (clamp, safe state, interlocks), then the plant advanced ``n`` ticks.

        Parameters
        ----------
        t_rig : float
            Rig time, s.
        now : float
            Rig clock, s (the age of the newest command).
        n : int
            Ticks to advance.

        Returns
        -------
        U : ndarray, shape (4,)
            The set-points applied, V.
        flags : int
            ``protocol.RIG_*`` bits for this tick's SENSOR datagram.
        """
        # the interlock sees what the target measures: the outputs it sent last
        P_meas = self.cfg.pressure.pascal(self._volts, self.sim.P_atm)
        U, flags, cause = self.guard.decide(t_rig, self.cmd, self.cmd_safe, now - self.cmd_t,
                                            P_meas, self.sim.x[L.STATE["q"]], self.sim.diverged)
        if cause and self.writer:
            self.writer.event(t=t_rig, event="rig_fault", cause=cause)
        if cause:
            log.warning("rig: %s at t = %.3f s", cause, t_rig)
        self.sim.advance(U, n)
        self._k_adv += n
        if self.sim.diverged:
            flags |= protocol.RIG_DIVERGED | protocol.RIG_SAFE
        return U, flags

    def _sense(self, active):
        """The sensor outputs after this tick's advance, with a ``freeze`` injection applied.

        Parameters
        ----------
        active : set of str
            The fault injections active now.

        Returns
        -------
        volts : ndarray, shape (4,)
            Pressure sensor outputs, V.
        pose : ndarray, shape (2,)
            The tracker's latest (x_c, y_c), m.
        age : float
            That sample's age, s.
        tseq : int
            Its counter.
        """
        volts, pose, age, tseq = self.sim.sense()
        self._volts = volts
        if "freeze" in active:          # the tracker's output stops changing, its age grows
            if self._frozen is None:
                self._frozen = (pose, tseq, self.sim.t - age)
            pose, tseq, t_meas = self._frozen
            age = self.sim.t - t_meas
        else:
            self._frozen = None
        return volts, pose, age, tseq

    def _record(self, k, d, late, now, n, flags, active, U, sensed):
        """Append this tick's record to the rig's log (columns :func:`rig_columns`) and flush it when due.

        Parameters
        ----------
        k, d, late, now : int, float, float, float
            Tick index, deadline (s), release lateness (s), rig clock at the tick's start (s).
        n : int
            Ticks of plant time advanced.
        flags : int
            The SENSOR datagram's ``RIG_*`` bits.
        active : set of str
            Fault injections active now.
        U : ndarray, shape (4,)
            Set-points applied, V.
        sensed : tuple
            ``(volts, pose, age, tseq)`` as sent (see :meth:`_sense`).
        """
        volts, pose, age, tseq = sensed
        r = self.writer.next_row()
        put(r, "t", (self.sim.t, k - self._started, late, self.clock.now() - d, n, flags, self.cmd_seq,
                     now - self.cmd_t if self.cmd is not None else math.nan,
                     sum(self.rx_errors.values()), sum(1 << INJECT_KINDS.index(a) for a in active), now))
        put(r, "U_cmd_p1", self.cmd if self.cmd is not None else np.full(4, math.nan))
        put(r, "U_app_p1", U)
        put(r, "spool_p1", self.sim.spool)
        put(r, "F_ex", self.sim.F)
        put(r, "y1", self.sim.x)
        put(r, "x_c", self.sim.true_cartesian())
        put(r, "V_p1", volts)
        put(r, "x_m", pose)
        put(r, "tracker_age", (age, tseq))
        self.writer.tick(now)

    def _send_exit(self):
        """The safe state on the way out, and a last datagram saying so (``RIG_EXIT``, sent three times)."""
        self.sim.advance(self.guard.safe_U, 1)
        volts, pose, age, tseq = self.sim.sense()
        if self.key is None:
            return
        for _ in range(3):
            self._sendto(self._packet(self.clock.now(), self.sim.t, protocol.RIG_SAFE | protocol.RIG_EXIT,
                                      volts, pose, age, tseq, set()))

    def report(self, ticker, notes, started) -> dict:
        return {"kind": "rig", "stop_reason": self._stop, "ticks": ticker.k + 1,
                "plant_time": self.sim.t, "started": started is not None,
                "timing": {"period_us": ticker.T * 1e6, "overruns": ticker.overruns, "missed_deadlines": ticker.missed,
                           "lateness_us": self.stats["lateness"].summary(), "busy_us": self.stats["busy"].summary()},
                "rx": self.n_rx, "tx": self.n_tx, "rx_errors": self.rx_errors, "rx_dropped": self.dropped,
                "rx_per_tick": RIG_RX_PER_TICK, "rx_capped_ticks": self.rx_capped_ticks,
                "sessions": self.sessions, "guard": self.guard.counts,
                "valve_maps": {"plant": self.plant_map.describe()},
                "sync": {**self.sync, "phase": self.cfg.sync_phase, "step_us": self.cfg.sync_step * 1e6},
                "diverged": self.sim.diverged, "realtime": notes}


def build_parser():
    ap = argparse.ArgumentParser(prog="python -m birthsim.rig", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--port", type=int, default=47000, help="UDP port on 127.0.0.1 (0: ephemeral; see --port-file)")
    ap.add_argument("--port-file", help="write the bound port number to this file")
    ap.add_argument("--session-file", help="the session file the loop writes (default: rig-<port>.session in the "
                                           "private folder, see birthsim.rt.session)")
    ap.add_argument("--forces", default="none", help="external force schedule (see rigsim.ForceSchedule)")
    ap.add_argument("--inject", action="append", default=[], help="fault injection KIND@T0+DUR[:ARG] (repeatable)")
    ap.add_argument("--duration", type=float, default=0.0,
                    help="plant seconds to run after the first command (0: until a signal)")
    ap.add_argument("--log", help="log base name (BASE.bin, BASE.json, BASE.events.jsonl, BASE.report.json)")
    ap.add_argument("--seed", type=int, help="RNG seed (overrides the config)")
    ap.add_argument("--rt-priority", type=int, default=10, help="SCHED_FIFO priority if allowed (0: do not ask)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="RigConfig override, e.g. tracker.noise_rms=2e-4 or pressure.noise_v_rms=0")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="plant parameter override (birthsim_models.params), e.g. tau_valve=0")
    ap.add_argument("--plant-valve-map", metavar="FILE",
                    help="the valve map of the simulated plant's valves (default: the synthesized map; "
                         "docs/valve_maps.md); recorded in the log and the report")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def main(argv=None):
    a = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if a.verbose else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    import birthsim
    from birthsim_models import params

    from ..loader import StaleLibraryError
    try:
        cfg = override(RigConfig(), a.set)
        if a.seed is not None:
            cfg = override(cfg, [f"seed={a.seed}"], "--seed")
        check_rig(cfg)
        forces = ForceSchedule.parse(a.forces)
        check_forces(forces)
        injections = [Injection.parse(s) for s in a.inject]
        p = params.pack(parse_params(a.param)) if a.param else None
        session.check_port(a.port, "--port")
        check_duration(a.duration)
        if not 0 <= a.rt_priority <= 99:
            raise ConfigError(f"--rt-priority {a.rt_priority} is outside [0, 99]")
        vmap = valve_maps.load(a.plant_valve_map) if a.plant_valve_map else None
        lib = birthsim.load()
        srv = RigServer(lib, cfg, forces, a.port, injections, a.log, a.duration, a.session_file, p, a.rt_priority,
                        a.port_file, valve_map=vmap)
        srv._open_log()
    except (ConfigError, ForceError, ValueError, StaleLibraryError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    srv.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
