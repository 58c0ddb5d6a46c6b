"""The loop <-> I/O target wire protocol (UDP datagrams, one message per datagram).

Version 2.  All fields little-endian.  Every datagram is::

    offset size  field
    0      2     magic        b"BS"
    2      1     version      2 (PROTOCOL_VERSION)
    3      1     type         1 = SENSOR (I/O target -> loop), 2 = COMMAND (loop -> I/O target)
    4      4     seq          uint32, the sender's counter: 1 for the first datagram of a session,
                              +1 per datagram (strictly increasing, never wraps: see below)
    8      8     t_send       float64, sender's monotonic clock at sending (s); only ever
                              compared with the same sender's own clock
    16     2     length       uint16, payload bytes that follow (fixed per type, below)
    18     2     flags        uint16, per type (below)
    20     n     payload
    20+n   4     crc32        uint32, CRC-32 (IEEE 802.3, zlib.crc32) of bytes [0, 20+n)
    24+n   16    tag          HMAC-SHA256 with the session's key of bytes [0, 24+n), its first
                              16 bytes (TAG_SIZE)

SENSOR payload (n = 64), flags: RIG_* bits below::

    0   4 x float64  pressure sensor outputs (V): P_p1, P_n1, P_p2, P_n2 (raw, not Pa:
                     the loop owns the calibration, PressureSensor in config.py)
    32  2 x float64  end-effector pose (x_c, y_c) in R0 (m), the tracker's latest sample
    48  float64      tracker_age: age of that pose sample at t_send (s)
    56  uint32       tracker_seq: counter of tracker samples (a new sample increments it)
    60  uint32       echo_seq: seq of the last valid COMMAND the target received (0: none yet)

COMMAND payload (n = 40), flags: CMD_SAFE = the target must apply the safe state (5 V)::

    0   4 x float64  valve set-points (V): U_p1, U_n1, U_p2, U_n2
    32  uint32       echo_seq: seq of the SENSOR datagram this command was computed from (0: none yet)
    36  uint32       loop_state: the loop's state code (informative)

Decoding checks, in this order, and names the first failure (:class:`ProtocolError.kind`):
``short`` (fewer than 40 bytes), ``magic``, ``version`` (version 1, the CRC-only protocol,
is refused like any other), ``type``, ``length`` (the length field is not the type's),
``truncated`` (fewer bytes than the length field says), ``oversize`` (more), ``crc``,
``auth`` (no session key, or a tag that is not the key's: :data:`DROP_KINDS`).  Values are
not judged here (NaN, range): that is the safety layer's job.

**Sessions** (:mod:`birthsim.rt.session`): the key is the session's, each end's socket is
``connect()``-ed to the other's fixed address (the kernel drops datagrams of any other
sender) and each end checks the sender's address again.  Within a session a receiver
accepts only datagrams newer than the last it accepted (:class:`SeqGuard`): an older or
repeated sequence number, or ``echo_seq = 0`` once a non-zero echo was seen, is a replay,
dropped (never a "restart": a restarted peer opens a new session with a new key).  A
sender stops at ``MAX_SEQ - 1`` (49 days at 1 kHz): the receiver's watchdog then fires.
Datagrams dropped for their sender (``peer``), their tag (``auth``) or as replays
(``replay``) are counted by kind but raise no fault: they are not the peer's, so they say
nothing about its health, and a forger must not be able to send the loop to its safe
state; the malformed kinds above, which only the fixed peer's address can deliver, are
packet faults.

The tag costs one HMAC-SHA256 of 84 or 108 bytes per datagram (a few microseconds in
Python, :mod:`hmac`'s one-shot C path; compared with :func:`hmac.compare_digest`).

The echo fields give each side a bound on the age of what it receives without a shared
clock: a SENSOR datagram echoing command ``k`` was sent after command ``k`` was received,
so it is at most ``now - t_sent(k)`` old on the loop's clock.
"""
from __future__ import annotations

import hmac
import struct
import zlib
from dataclasses import dataclass

import numpy as np

MAGIC = b"BS"
PROTOCOL_VERSION = 2
TYPE_SENSOR = 1
TYPE_COMMAND = 2

HEADER = struct.Struct("<2sBBIdHH")      # magic, version, type, seq, t_send, length, flags
CRC = struct.Struct("<I")
SENSOR_PAYLOAD = struct.Struct("<4d2ddII")
COMMAND_PAYLOAD = struct.Struct("<4dII")
PAYLOAD = {TYPE_SENSOR: SENSOR_PAYLOAD, TYPE_COMMAND: COMMAND_PAYLOAD}
TAG_SIZE = 16                            # bytes of HMAC-SHA256 kept (128 bits)
SIZE = {t: HEADER.size + s.size + CRC.size + TAG_SIZE for t, s in PAYLOAD.items()}
MIN_SIZE = HEADER.size + CRC.size + TAG_SIZE
MAX_SEQ = 2**32

# SENSOR flags: the target's own state
RIG_SAFE = 1 << 0          # the target applies the safe state (for any reason)
RIG_CMD_TIMEOUT = 1 << 1   # ... because commands stopped arriving
RIG_INTERLOCK = 1 << 2     # ... because of an interlock (over-pressure, end-of-stroke switch)
RIG_DIVERGED = 1 << 3      # the simulated plant left its physical range (simulation only)
RIG_EXIT = 1 << 4          # the target is shutting down (its last datagram): valves at the safe state
RIG_FAULT_MASK = RIG_CMD_TIMEOUT | RIG_INTERLOCK | RIG_DIVERGED | RIG_EXIT
# COMMAND flags
CMD_SAFE = 1 << 0

ERROR_KINDS = ("short", "magic", "version", "type", "length", "truncated", "oversize", "crc")
# dropped and counted, no fault (module docstring): not the session's peer, not its key, a replay
DROP_KINDS = ("peer", "auth", "replay")


class ProtocolError(ValueError):
    """A datagram that is not a valid message; ``kind`` is one of :data:`ERROR_KINDS`."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


@dataclass
class Sensor:
    seq: int
    t_send: float
    flags: int
    volts: np.ndarray          # (4,) V
    pose: np.ndarray           # (2,) m
    tracker_age: float         # s
    tracker_seq: int
    echo_seq: int


@dataclass
class Command:
    seq: int
    t_send: float
    flags: int
    U: np.ndarray              # (4,) V
    echo_seq: int
    loop_state: int


def tag(key: bytes, body) -> bytes:
    """The authentication tag of ``body`` (header, payload and CRC): truncated HMAC-SHA256 with ``key``."""
    return hmac.digest(key, body, "sha256")[:TAG_SIZE]


def _frame(key: bytes, mtype: int, seq: int, t_send: float, flags: int, payload: bytes,
           version: int = PROTOCOL_VERSION) -> bytes:
    head = HEADER.pack(MAGIC, version, mtype, seq % MAX_SEQ, float(t_send), len(payload), flags & 0xFFFF)
    body = head + payload
    body += CRC.pack(zlib.crc32(body))
    return body + tag(key, body)


def encode_sensor(key, seq, t_send, flags, volts, pose, tracker_age, tracker_seq, echo_seq) -> bytes:
    v = [float(x) for x in volts]
    p = [float(x) for x in pose]
    payload = SENSOR_PAYLOAD.pack(*v, *p, float(tracker_age), tracker_seq % MAX_SEQ, echo_seq % MAX_SEQ)
    return _frame(key, TYPE_SENSOR, seq, t_send, flags, payload)


def encode_command(key, seq, t_send, flags, U, echo_seq, loop_state) -> bytes:
    payload = COMMAND_PAYLOAD.pack(*[float(u) for u in U], echo_seq % MAX_SEQ, loop_state % MAX_SEQ)
    return _frame(key, TYPE_COMMAND, seq, t_send, flags, payload)


def decode(data: bytes, key: bytes | None, expect: int | None = None):
    """A :class:`Sensor` or :class:`Command` from one datagram, its tag checked with ``key``; ProtocolError otherwise.

    ``key`` None (no session) refuses every datagram as ``auth``.
    """
    n = len(data)
    if n < MIN_SIZE:
        raise ProtocolError("short", f"datagram of {n} bytes, shorter than a header + CRC + tag ({MIN_SIZE})")
    magic, version, mtype, seq, t_send, length, flags = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError("magic", f"bad magic {magic!r} (expected {MAGIC!r})")
    if version != PROTOCOL_VERSION:
        raise ProtocolError("version", f"protocol version {version}, this end speaks {PROTOCOL_VERSION}")
    if mtype not in PAYLOAD or (expect is not None and mtype != expect):
        expected = expect if expect is not None else sorted(PAYLOAD)
        raise ProtocolError("type", f"message type {mtype} (expected {expected})")
    want = PAYLOAD[mtype].size
    if length != want:
        raise ProtocolError("length", f"length field {length}, type {mtype} has {want} payload bytes")
    total = HEADER.size + length + CRC.size + TAG_SIZE
    if n < total:
        raise ProtocolError("truncated", f"datagram of {n} bytes, {total} announced")
    if n > total:
        raise ProtocolError("oversize", f"datagram of {n} bytes, {total} announced")
    (crc,) = CRC.unpack_from(data, HEADER.size + length)
    if crc != zlib.crc32(memoryview(data)[: HEADER.size + length]):
        raise ProtocolError("crc", f"CRC mismatch on seq {seq}")
    if key is None:
        raise ProtocolError("auth", f"seq {seq}: no session key")
    end = HEADER.size + length + CRC.size
    if not hmac.compare_digest(memoryview(data)[end:], tag(key, memoryview(data)[:end])):
        raise ProtocolError("auth", f"seq {seq}: authentication tag is not the session key's")
    fields = PAYLOAD[mtype].unpack_from(data, HEADER.size)
    if mtype == TYPE_SENSOR:
        return Sensor(seq, t_send, flags, np.array(fields[0:4]), np.array(fields[4:6]), fields[6], fields[7], fields[8])
    return Command(seq, t_send, flags, np.array(fields[0:4]), fields[4], fields[5])


class SeqGuard:
    """A receiver's replay rules for one session (module docstring): strictly newer ``seq``; no
    ``echo_seq = 0`` once a non-zero echo was seen.  :meth:`check` names a replay; :meth:`accept`
    records an accepted datagram."""

    def __init__(self):
        self.last: int | None = None
        self.echoed = False

    def check(self, seq: int, echo_seq: int) -> str:
        """The reason the datagram is a replay, or ``""``."""
        if self.last is not None and seq <= self.last:
            return f"seq {seq} is not after {self.last}, the last accepted"
        if self.echoed and echo_seq == 0:
            return f"seq {seq} echoes 0 after non-zero echoes (a datagram from the session's start)"
        return ""

    def accept(self, seq: int, echo_seq: int) -> None:
        self.last = seq
        self.echoed = self.echoed or echo_seq != 0


def next_seq(seq: int) -> int:
    """The sender's next sequence number: +1, held at ``MAX_SEQ - 1`` (never wraps: a receiver then drops
    the repeats and its watchdog fires)."""
    return min(seq + 1, MAX_SEQ - 1)
