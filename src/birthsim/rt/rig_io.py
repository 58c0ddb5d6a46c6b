"""The rig interface the loop talks to, and its backends.

A backend reads the sensors (four chamber pressures, the end-effector pose, timestamps)
and writes the four valve set-points; :meth:`RigInterface.safe` writes the safe state
(all valves at the closed mid position, 5 V).  Backends:

- ``udp`` (:class:`UdpRig`): an I/O target on the network speaking
  :mod:`birthsim.rt.protocol` (the simulated rig of ``python -m birthsim.rig``, or a real
  board's firmware), in a session the loop opens (:mod:`birthsim.rt.session`: a key and
  fixed addresses in an owner-only file);
- ``sim`` (:class:`SimRig`): the simulated rig in the loop's own process, advanced
  between the loop's ticks (with the virtual clock a run is faster than real time and
  reproducible bit for bit).

Choosing a backend is the loop's ``--backend`` flag; adding one (a vendor board) is a
subclass registered with :func:`register`, in any module the loop imports
(``--backend-module mypkg.myboard``; a module that cannot be imported, for whatever reason,
is refused in one line naming it and the error, :func:`import_backend_module`)::

    @register("myboard")
    class MyBoard(RigInterface):
        @classmethod
        def add_arguments(cls, parser): parser.add_argument("--myboard-device", default="/dev/xyz0")
        @classmethod
        def from_args(cls, args, cfg, lib, p): return cls(cfg, args.myboard_device)
        def read(self, now) -> ReadResult: ...
        def write(self, U, safe, now, echo_seq, loop_state): ...

Pressures are converted from the sensor outputs (V) with the loop's calibration
(:class:`~birthsim.rt.config.PressureSensor`), so a backend passes raw volts on.
"""
from __future__ import annotations

import abc
import errno
import logging
import math
import socket
from dataclasses import dataclass, field

import numpy as np

from birthsim_models import layout as L

from . import protocol, session
from .config import TAKEOVER_REPLY, TAKEOVER_WAIT, LoopConfig, RigConfig
from .rigsim import ForceSchedule, SimulatedRig
from .safety import RigGuard

log = logging.getLogger(__name__)


@dataclass
class SensorSample:
    """One sensor reading as the loop sees it (loop clock for ``t_rx``)."""

    t_rx: float                 # s, loop clock at receipt
    seq: int                    # the target's datagram counter
    t_rig: float                # s, the target's clock at sending
    volts: np.ndarray           # (4,) V, pressure sensor outputs
    P: np.ndarray               # (4,) Pa abs (loop calibration)
    pose: np.ndarray            # (2,) m, (x_c, y_c) of the latest tracker sample
    tracker_age: float          # s, age of the pose sample at t_rig
    tracker_seq: int            # tracker sample counter
    age_bound: float            # s, upper bound of the datagram's age at t_rx (nan: unknown)
    rig_flags: int              # protocol.RIG_* bits


@dataclass
class ReadResult:
    sample: SensorSample | None                           # the newest valid reading since the last read
    errors: list = field(default_factory=list)            # [(kind, message)] of malformed datagrams (faults)
    n_rx: int = 0                                         # datagrams received
    dropped: list = field(default_factory=list)           # [(kind, message)]: peer, auth, replay (no fault)


BACKENDS: dict[str, type] = {}


def register(name):
    def deco(cls):
        BACKENDS[name] = cls
        cls.name = name
        return cls
    return deco


class BackendModuleError(ImportError):
    """A ``--backend-module`` that cannot be imported; the message names the module and the error."""


def import_backend_module(name: str):
    """Import the module ``name`` (``--backend-module``: it registers its backends with :func:`register`).

    Any error of the import (no such module, a syntax error, an exception the module raises
    while it loads) is a :class:`BackendModuleError` of one line naming the module and the
    error, so the loop refuses it as it refuses any other bad input."""
    import importlib
    try:
        return importlib.import_module(name)
    except Exception as exc:            # whatever the module raises while it loads
        why = " ".join(str(exc).split()) or "(no message)"
        raise BackendModuleError(f"--backend-module {name}: cannot import it: {type(exc).__name__}: {why}") \
            from None


class RigInterface(abc.ABC):
    """Read sensors, write valve set-points, fall back to the safe state."""

    name = "abstract"

    def __init__(self, cfg: LoopConfig):
        self.cfg = cfg
        self.safe_U = np.full(4, cfg.u_safe)

    @classmethod
    def add_arguments(cls, parser) -> None:
        """Command-line options of this backend (prefix them with the backend's name); none by default."""
        return None

    @classmethod
    def from_args(cls, args, cfg: LoopConfig, lib, p) -> "RigInterface":
        """Build the backend from the parsed command line."""
        raise NotImplementedError(f"backend {cls.name!r} cannot be built from the command line")

    @abc.abstractmethod
    def read(self, now: float) -> ReadResult:
        """Everything that arrived since the last call; the newest valid sample."""

    @abc.abstractmethod
    def write(self, U, safe: bool, now: float, echo_seq: int, loop_state: int) -> None:
        """Send four set-points (V); ``safe`` asks the target for its safe state too."""

    def safe(self, now: float, echo_seq: int = 0, loop_state: int = 0) -> None:
        self.write(self.safe_U, True, now, echo_seq, loop_state)

    def close(self) -> None:
        """Release the backend's resources; nothing to release by default."""
        return None

    def record_owner(self, **info) -> None:
        """Record the loop's command port and control file with the session's owner (none by default)."""
        return None

    def describe(self) -> dict:
        return {"backend": self.name}

    def log_columns(self) -> tuple:
        """``(name, unit)`` of the columns this backend adds to the loop's log, after the loop's own (none here)."""
        return ()

    def log_values(self, row) -> None:
        """Fill this tick's values of :meth:`log_columns` into ``row`` (a view of those columns)."""
        return None


@register("udp")
class UdpRig(RigInterface):
    """An I/O target over UDP (:mod:`birthsim.rt.protocol`), in a session this end opens.

    The socket is bound to ``(bind_host, local_port)`` and ``connect()``-ed to the target, so
    the kernel delivers nothing from any other sender; then the session file is written
    (:func:`birthsim.rt.session.create`: a fresh key, both addresses), which the target
    reads.  Before that it takes the session's lock (:func:`birthsim.rt.session.acquire`:
    one owner per rig; a second loop is refused, or with ``take_over`` ends the first
    one's session).  :meth:`close` removes the session file, ending the session, then gives
    the lock up.

    Parameters
    ----------
    cfg : LoopConfig
        The loop's settings (safe state, pressure calibration).
    host, port : str, int
        The target's address.
    P_atm : float
        Atmospheric pressure, Pa (gauge sensor outputs to absolute pressure).
    local_port : int
        Local UDP port (0: ephemeral).
    bind_host : str
        Local address to bind.
    session_file : str or os.PathLike, optional
        The session file (default: :func:`~birthsim.rt.session.default_session_path` of ``port``).
    take_over : bool
        End the session of another loop that holds this rig (``--take-over``) instead of
        refusing to start.
    """

    HISTORY = 4096        # commands whose send times are kept for the echo age bound

    def __init__(self, cfg: LoopConfig, host: str, port: int, P_atm: float, local_port: int = 0,
                 bind_host: str = "127.0.0.1", session_file=None, take_over: bool = False):
        super().__init__(cfg)
        session.check_port(port, "--rig port", lo=1)
        session.check_port(local_port, "--local-port")
        self._p_atm = float(P_atm)
        self.addr = (host, int(port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((bind_host, int(local_port)))
            self.sock.connect(self.addr)          # the kernel now drops datagrams of any other sender
            self.sock.setblocking(False)
            self.addr = self.sock.getpeername()
            path = session_file if session_file is not None else session.default_session_path(port)
            self.owner = session.acquire(path, take_over, TAKEOVER_WAIT, TAKEOVER_REPLY)   # before the file
            try:
                self.session = session.create(path, self.sock.getsockname(), self.addr)
            except BaseException:
                self.owner.release()
                raise
        except BaseException:
            self.sock.close()
            raise
        self.key = self.session.key
        self.guard = protocol.SeqGuard()
        self.seq = 0
        self._sent_seq = np.full(self.HISTORY, -1, dtype=np.int64)
        self._sent_t = np.zeros(self.HISTORY)
        self.n_tx = 0
        self.dropped = {k: 0 for k in protocol.DROP_KINDS}

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--rig", default="127.0.0.1:47000", help="udp: the I/O target's HOST:PORT")
        parser.add_argument("--local-port", type=int, default=0, help="udp: local port (0: ephemeral)")
        parser.add_argument("--session-file", help="udp: the session file the loop writes and the target reads "
                                                   "(default: rig-<port>.session in the private folder)")
        parser.add_argument("--take-over", action="store_true",
                            help="udp: if another loop holds this rig's session, end it (it goes safe, stops and "
                                 "exits) and open a new one; without it such a start is refused")

    @classmethod
    def from_args(cls, args, cfg, lib, p):
        from birthsim_models import params as _params
        host, port = session.parse_addr(args.rig, "--rig")
        return cls(cfg, host, port, float(p[_params.INDEX["P_atm"]]), args.local_port,
                   session_file=args.session_file, take_over=getattr(args, "take_over", False))

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def read(self, now: float) -> ReadResult:
        """Everything that arrived since the last call: the newest datagram that passes every check.

        Checks, in order: the sender is the target (``peer``; the connected socket already
        makes the kernel drop any other), the decoder's (malformed kinds: ``errors``; the
        tag: ``auth``), then the replay rules of :class:`~birthsim.rt.protocol.SeqGuard`
        (``replay``).  ``peer``, ``auth`` and ``replay`` are :attr:`ReadResult.dropped`.
        """
        res = ReadResult(None)
        newest = None
        while True:
            try:
                data, addr = self.sock.recvfrom(2048)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno == errno.ECONNREFUSED:   # ICMP port unreachable after an earlier send: not data
                    continue
                res.errors.append(("socket", str(exc)))
                break
            res.n_rx += 1
            if addr != self.addr:
                self._drop(res, "peer", f"datagram from {addr[0]}:{addr[1]}, not the target")
                continue
            try:
                msg = protocol.decode(data, self.key, expect=protocol.TYPE_SENSOR)
            except protocol.ProtocolError as exc:
                if exc.kind == "auth":
                    self._drop(res, "auth", str(exc))
                else:
                    res.errors.append((exc.kind, str(exc)))
                continue
            why = self.guard.check(msg.seq, msg.echo_seq)
            if why:
                self._drop(res, "replay", why)
                continue
            self.guard.accept(msg.seq, msg.echo_seq)
            newest = msg
        if newest is not None:
            res.sample = self._sample(newest, now)
        return res

    def _drop(self, res, kind, why):
        self.dropped[kind] += 1
        res.dropped.append((kind, why))

    def _sample(self, m: protocol.Sensor, now: float) -> SensorSample:
        age = math.nan
        if m.echo_seq:
            i = m.echo_seq % self.HISTORY
            if self._sent_seq[i] == m.echo_seq:
                age = now - self._sent_t[i]
        P = self.cfg.pressure.pascal(m.volts, self._p_atm)
        return SensorSample(now, m.seq, m.t_send, m.volts, P, m.pose, m.tracker_age, m.tracker_seq, age, m.flags)

    def write(self, U, safe, now, echo_seq, loop_state) -> None:
        """Send one COMMAND datagram and remember its send time for the echo age bound.

        Parameters
        ----------
        U : array_like, shape (4,)
            Valve set-points, V.
        safe : bool
            Ask the target for its safe state too (``CMD_SAFE``).
        now : float
            Loop clock, s (the datagram's timestamp).
        echo_seq : int
            Sequence number of the newest SENSOR datagram the loop has read.
        loop_state : int
            The loop's state (:data:`~birthsim.rt.safety.STATE_NAMES`).
        """
        self.seq = protocol.next_seq(self.seq)
        data = protocol.encode_command(self.key, self.seq, now, protocol.CMD_SAFE if safe else 0, U, echo_seq,
                                       loop_state)
        i = self.seq % self.HISTORY
        self._sent_seq[i] = self.seq
        self._sent_t[i] = now
        try:
            self.sock.send(data)
            self.n_tx += 1
        except OSError:          # the target is not there (yet): the watchdog sees the silence
            pass

    def record_owner(self, **info) -> None:
        """The loop's ``command_port`` and ``control_file`` in the session's lock file (for a ``--take-over``)."""
        self.owner.record(**info)

    def close(self) -> None:
        """End the session (its file removed if it is still this loop's), give its lock up, close the socket."""
        if self.owner.held:
            session.remove(self.session)
            self.owner.release()
        self.sock.close()

    def describe(self) -> dict:
        d = {"backend": self.name, "target": f"{self.addr[0]}:{self.addr[1]}", "local_port": self.local_port,
             "protocol_version": protocol.PROTOCOL_VERSION, "session_file": str(self.session.path),
             "session_lock": str(self.owner.path)}
        if self.owner.took_over:
            d["took_over"] = self.owner.took_over
        return d


@register("sim")
class SimRig(RigInterface):
    """The simulated rig inside the loop's process: advanced to ``now`` at each read.

    Set-points written at tick k act until the next read; with a plant period of
    ``rig.period`` the plant is advanced by the whole rig ticks between the two.  The
    rig-side guard (clamp, interlocks) applies as on the UDP target; the command timeout
    cannot occur in-process.

    Parameters
    ----------
    cfg : LoopConfig
        The loop's settings (set-point range, safe state, pressure calibration).
    lib : Library
        The loaded generated library (the plant).
    rig_cfg : RigConfig
        The simulated rig's settings (rate, sensors, seed, interlocks).
    forces : ForceSchedule
        External force at the end effector.
    p : array_like, optional
        Plant parameters (default: the parameter table's defaults).
    valve_map : ValveMap, optional
        The plant's valve map (:mod:`birthsim.valve_maps`; default: the synthesized map).
    """

    def __init__(self, cfg: LoopConfig, lib, rig_cfg: RigConfig, forces: ForceSchedule, p=None, valve_map=None):
        super().__init__(cfg)
        from .. import valve_maps
        self.plant_map = valve_map if valve_map is not None else valve_maps.default()
        self.sim = SimulatedRig(lib, rig_cfg, forces, p, self.plant_map)
        self.guard = RigGuard(rig_cfg, self.sim.l, cfg.u_min, cfg.u_max, cfg.u_safe)
        self.U_cmd = self.safe_U.copy()
        self.cmd_safe = True
        self.t0 = None
        self.seq = 0
        self.flags = protocol.RIG_SAFE

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--forces", default="none", help="sim: external force schedule (rigsim.ForceSchedule)")
        parser.add_argument("--rig-set", action="append", default=[], metavar="KEY=VALUE",
                            help="sim: RigConfig override, e.g. tracker.rate_hz=250")
        parser.add_argument("--plant-valve-map", metavar="FILE",
                            help="sim: the valve map of the simulated plant's valves (default: the synthesized map; "
                                 "docs/valve_maps.md)")

    @classmethod
    def from_args(cls, args, cfg, lib, p):
        from .. import valve_maps
        from .config import check_forces, override
        forces = ForceSchedule.parse(args.forces)
        check_forces(forces)
        vmap = valve_maps.load(args.plant_valve_map) if getattr(args, "plant_valve_map", None) else None
        return cls(cfg, lib, override(RigConfig(), args.rig_set, "--rig-set"), forces, p, vmap)

    def read(self, now: float) -> ReadResult:
        """Advance the simulated rig to ``now`` under the last set-points, then sample its sensors.

        Parameters
        ----------
        now : float
            Loop clock, s; the first call sets the rig's time origin.

        Returns
        -------
        ReadResult
            One fresh sample, no errors, one datagram's worth of receipt.
        """
        if self.t0 is None:
            self.t0 = now
        target = int(math.floor((now - self.t0) / self.sim.cfg.period + 1e-9))
        n = target - self.sim.ticks
        if n > 0:
            # the rig's own interlock reads the rig's own pressure chain, as RigServer does
            P_meas = self.sim.cfg.pressure.pascal(self.sim.pressure_volts(), self.sim.P_atm)
            U, self.flags, cause = self.guard.decide(self.sim.t, self.U_cmd, self.cmd_safe, 0.0, P_meas,
                                                     self.sim.x[L.STATE["q"]], self.sim.diverged)
            if cause:
                log.warning("simulated rig: %s", cause)
            self.sim.advance(U, n)
        volts, pose, age, tseq = self.sim.sense()
        self.seq += 1
        P = self.cfg.pressure.pascal(volts, self.sim.P_atm)
        s = SensorSample(now, self.seq, self.sim.t, volts, P, pose, age, tseq, 0.0, self.flags)
        return ReadResult(s, [], 1)

    def write(self, U, safe, now, echo_seq, loop_state) -> None:
        self.U_cmd = np.array(U, float)
        self.cmd_safe = bool(safe)

    # What only a simulated rig knows, in the loop's log (as the UDP rig's own log has them): the force it
    # applies and the true end-effector position, so that the log alone gives eq. (B.1) (birthsim.rt.analysis).
    LOG_COLUMNS = (("F_ex", "N"), ("F_ey", "N"), ("x_c", "m"), ("y_c", "m"))

    def log_columns(self) -> tuple:
        return self.LOG_COLUMNS

    def log_values(self, row) -> None:
        row[0:2] = self.sim.F
        row[2:4] = self.sim.true_cartesian()

    def describe(self) -> dict:
        c = self.sim.cfg
        return {"backend": self.name, "rig_rate_hz": c.rate_hz, "plant_step": c.plant_step, "seed": c.seed,
                "forces": self.sim.forces.spec, "plant_valve_map": self.plant_map.describe()}
