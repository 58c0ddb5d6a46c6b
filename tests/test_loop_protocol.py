"""The loop <-> I/O target wire protocol (birthsim.rt.protocol): round trips and every rejection."""
import math
import struct
import zlib

import numpy as np
import pytest

from birthsim.rt import protocol as pr


def _sensor(seq=7, flags=pr.RIG_SAFE):
    return pr.encode_sensor(seq, 12.5, flags, [0.5, 1.25, 2.0, 4.5], [0.35, -0.005], 0.0125, 42, 99)


def _command(seq=8):
    return pr.encode_command(seq, 3.25, pr.CMD_SAFE, [5.0, 0.0, 10.0, 7.5], 41, 2)


def test_sensor_round_trip_is_exact():
    m = pr.decode(_sensor())
    assert isinstance(m, pr.Sensor)
    assert (m.seq, m.t_send, m.flags, m.tracker_seq, m.echo_seq) == (7, 12.5, pr.RIG_SAFE, 42, 99)
    np.testing.assert_array_equal(m.volts, [0.5, 1.25, 2.0, 4.5])     # float64 on the wire: bit exact
    np.testing.assert_array_equal(m.pose, [0.35, -0.005])
    assert m.tracker_age == 0.0125


def test_command_round_trip_is_exact():
    m = pr.decode(_command())
    assert isinstance(m, pr.Command)
    assert (m.seq, m.t_send, m.flags, m.echo_seq, m.loop_state) == (8, 3.25, pr.CMD_SAFE, 41, 2)
    np.testing.assert_array_equal(m.U, [5.0, 0.0, 10.0, 7.5])


def test_sizes_match_the_documented_layout():
    # header 20 + payload + CRC 4 (module docstring)
    assert pr.HEADER.size == 20
    assert pr.SIZE[pr.TYPE_SENSOR] == 20 + 64 + 4 == len(_sensor())
    assert pr.SIZE[pr.TYPE_COMMAND] == 20 + 40 + 4 == len(_command())


def test_nan_passes_the_protocol_it_is_the_safety_layers_job():
    m = pr.decode(pr.encode_sensor(1, 0.0, 0, [math.nan, 1, 1, 1], [0, 0], 0, 0, 0))
    assert math.isnan(m.volts[0])


def test_crc_is_zlib_crc32_of_everything_before_it():
    d = _sensor()
    (crc,) = struct.unpack_from("<I", d, len(d) - 4)
    assert crc == zlib.crc32(d[:-4])


@pytest.mark.parametrize("i", range(pr.SIZE[pr.TYPE_SENSOR]))
def test_any_single_bit_flip_is_rejected(i):
    b = bytearray(_sensor())
    b[i] ^= 0x10
    with pytest.raises(pr.ProtocolError):
        pr.decode(bytes(b), expect=pr.TYPE_SENSOR)


@pytest.mark.parametrize("n", range(0, pr.SIZE[pr.TYPE_SENSOR]))
def test_every_truncation_is_rejected(n):
    with pytest.raises(pr.ProtocolError) as e:
        pr.decode(_sensor()[:n])
    assert e.value.kind in ("short", "truncated")


def test_rejections_name_their_cause():
    d = _sensor()
    cases = {
        "short": d[:10],
        "magic": b"XX" + d[2:],
        "version": d[:2] + bytes([pr.PROTOCOL_VERSION + 1]) + d[3:],
        "type": d[:3] + bytes([9]) + d[4:],
        "truncated": d[:-1],
        "oversize": d + b"\0",
        "crc": d[:-1] + bytes([d[-1] ^ 1]),
    }
    for kind, data in cases.items():
        with pytest.raises(pr.ProtocolError) as e:
            pr.decode(data)
        assert e.value.kind == kind, (kind, str(e.value))
    # a length field that is not the type's
    bad = bytearray(d)
    struct.pack_into("<H", bad, 16, 63)
    with pytest.raises(pr.ProtocolError) as e:
        pr.decode(bytes(bad))
    assert e.value.kind == "length"
    # a valid command where a sensor datagram is expected
    with pytest.raises(pr.ProtocolError) as e:
        pr.decode(_command(), expect=pr.TYPE_SENSOR)
    assert e.value.kind == "type"


def test_version_is_checked_before_the_crc():
    # a newer peer's datagram says "version", not "crc", even though its CRC is then wrong
    d = _sensor()
    with pytest.raises(pr.ProtocolError) as e:
        pr.decode(d[:2] + bytes([2]) + d[3:])
    assert e.value.kind == "version" and "version 2" in str(e.value)


def test_sequence_numbers_wrap():
    assert pr.seq_newer(1, 0) and not pr.seq_newer(0, 1) and not pr.seq_newer(5, 5)
    assert pr.seq_newer(3, pr.MAX_SEQ - 2)          # across the wrap
    m = pr.decode(pr.encode_command(pr.MAX_SEQ + 5, 0.0, 0, [5] * 4, 0, 0))
    assert m.seq == 5


def test_restarted_sender_is_accepted_reordered_datagrams_are_not():
    assert pr.seq_accept(10, None) == (True, False)
    assert pr.seq_accept(11, 10) == (True, False)
    assert pr.seq_accept(9, 10) == (False, False)                      # reordered / duplicate: dropped
    assert pr.seq_accept(10, 10) == (False, False)
    assert pr.seq_accept(1, 5000) == (True, True)                      # far behind: the sender restarted
