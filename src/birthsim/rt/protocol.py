"""The loop <-> I/O target wire protocol (UDP datagrams, one message per datagram).

Version 1.  All fields little-endian.  Every datagram is::

    offset size  field
    0      2     magic        b"BS"
    2      1     version      1 (PROTOCOL_VERSION)
    3      1     type         1 = SENSOR (I/O target -> loop), 2 = COMMAND (loop -> I/O target)
    4      4     seq          uint32, the sender's counter, +1 per datagram of this type (wraps)
    8      8     t_send       float64, sender's monotonic clock at sending (s); only ever
                              compared with the same sender's own clock
    16     2     length       uint16, payload bytes that follow (fixed per type, below)
    18     2     flags        uint16, per type (below)
    20     n     payload
    20+n   4     crc32        uint32, CRC-32 (IEEE 802.3, zlib.crc32) of bytes [0, 20+n)

SENSOR payload (n = 64), flags: RIG_* bits below::

    0   4 x float64  pressure sensor outputs (V): P_p1, P_n1, P_p2, P_n2 (raw, not Pa:
                     the loop owns the calibration, PressureSensor in config.py)
    32  2 x float64  end-effector pose (x_c, y_c) in R0 (m), the tracker's latest sample
    48  float64      tracker_age: age of that pose sample at t_send (s)
    56  uint32       tracker_seq: counter of tracker samples (a new sample increments it)
    60  uint32       echo_seq: seq of the last valid COMMAND the target received (0: none)

COMMAND payload (n = 40), flags: CMD_SAFE = the target must apply the safe state (5 V)::

    0   4 x float64  valve set-points (V): U_p1, U_n1, U_p2, U_n2
    32  uint32       echo_seq: seq of the SENSOR datagram this command was computed from
    36  uint32       loop_state: the loop's state code (informative)

Decoding checks, in this order, and names the first failure (:class:`ProtocolError.kind`):
``short`` (fewer than 24 bytes), ``magic``, ``version``, ``type``, ``length`` (the
length field is not the type's), ``truncated`` (fewer bytes than the length field says),
``oversize`` (more), ``crc``.  Values are not judged here (NaN, range): that is the
safety layer's job.

Sequence numbers: a receiver keeps only datagrams newer than the last it accepted
(duplicates and reordering are dropped), except one more than ``REORDER_WINDOW`` behind,
which means the sender restarted (:func:`seq_accept`).

The echo fields give each side a bound on the age of what it receives without a shared
clock: a SENSOR datagram echoing command ``k`` was sent after command ``k`` was received,
so it is at most ``now - t_sent(k)`` old on the loop's clock.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np

MAGIC = b"BS"
PROTOCOL_VERSION = 1
TYPE_SENSOR = 1
TYPE_COMMAND = 2

HEADER = struct.Struct("<2sBBIdHH")      # magic, version, type, seq, t_send, length, flags
CRC = struct.Struct("<I")
SENSOR_PAYLOAD = struct.Struct("<4d2ddII")
COMMAND_PAYLOAD = struct.Struct("<4dII")
PAYLOAD = {TYPE_SENSOR: SENSOR_PAYLOAD, TYPE_COMMAND: COMMAND_PAYLOAD}
SIZE = {t: HEADER.size + s.size + CRC.size for t, s in PAYLOAD.items()}
MIN_SIZE = HEADER.size + CRC.size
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


def _frame(mtype: int, seq: int, t_send: float, flags: int, payload: bytes, version: int = PROTOCOL_VERSION) -> bytes:
    head = HEADER.pack(MAGIC, version, mtype, seq % MAX_SEQ, float(t_send), len(payload), flags & 0xFFFF)
    body = head + payload
    return body + CRC.pack(zlib.crc32(body))


def encode_sensor(seq, t_send, flags, volts, pose, tracker_age, tracker_seq, echo_seq) -> bytes:
    v = [float(x) for x in volts]
    p = [float(x) for x in pose]
    payload = SENSOR_PAYLOAD.pack(*v, *p, float(tracker_age), tracker_seq % MAX_SEQ, echo_seq % MAX_SEQ)
    return _frame(TYPE_SENSOR, seq, t_send, flags, payload)


def encode_command(seq, t_send, flags, U, echo_seq, loop_state) -> bytes:
    payload = COMMAND_PAYLOAD.pack(*[float(u) for u in U], echo_seq % MAX_SEQ, loop_state % MAX_SEQ)
    return _frame(TYPE_COMMAND, seq, t_send, flags, payload)


def decode(data: bytes, expect: int | None = None):
    """A :class:`Sensor` or :class:`Command` from one datagram; ProtocolError otherwise."""
    n = len(data)
    if n < MIN_SIZE:
        raise ProtocolError("short", f"datagram of {n} bytes, shorter than a header + CRC ({MIN_SIZE})")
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
    total = HEADER.size + length + CRC.size
    if n < total:
        raise ProtocolError("truncated", f"datagram of {n} bytes, {total} announced")
    if n > total:
        raise ProtocolError("oversize", f"datagram of {n} bytes, {total} announced")
    (crc,) = CRC.unpack_from(data, HEADER.size + length)
    if crc != zlib.crc32(memoryview(data)[: HEADER.size + length]):
        raise ProtocolError("crc", f"CRC mismatch on seq {seq}")
    fields = PAYLOAD[mtype].unpack_from(data, HEADER.size)
    if mtype == TYPE_SENSOR:
        return Sensor(seq, t_send, flags, np.array(fields[0:4]), np.array(fields[4:6]), fields[6], fields[7], fields[8])
    return Command(seq, t_send, flags, np.array(fields[0:4]), fields[4], fields[5])


def seq_newer(a: int, b: int) -> bool:
    """True if uint32 sequence number ``a`` is after ``b`` (serial-number arithmetic, RFC 1982)."""
    return 0 < (a - b) % MAX_SEQ < MAX_SEQ // 2


REORDER_WINDOW = 64   # datagrams; an "older" one further back than this means the peer restarted   [own]


def seq_accept(a: int, last: int | None) -> tuple[bool, bool]:
    """(accept, restarted) for datagram ``a`` after ``last``: newer ones, or a restarted sender.

    A datagram at most REORDER_WINDOW behind ``last`` is a duplicate or reordered one
    (dropped); one further behind can only come from a sender that restarted its counter.
    """
    if last is None or seq_newer(a, last):
        return True, False
    behind = (last - a) % MAX_SEQ
    return (True, True) if behind > REORDER_WINDOW else (False, False)
