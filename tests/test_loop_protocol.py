"""The loop <-> I/O target wire protocol (birthsim.rt.protocol): round trips, every rejection, the tag, replays."""
import hmac
import math
import struct
import zlib

import numpy as np
import pytest

from birthsim.rt import protocol as pr

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def _sensor(seq=7, flags=pr.RIG_SAFE, key=KEY, echo=99):
    return pr.encode_sensor(key, seq, 12.5, flags, [0.5, 1.25, 2.0, 4.5], [0.35, -0.005], 0.0125, 42, echo)


def _command(seq=8):
    return pr.encode_command(KEY, seq, 3.25, pr.CMD_SAFE, [5.0, 0.0, 10.0, 7.5], 41, 2)


def test_sensor_round_trip_is_exact():
    m = pr.decode(_sensor(), KEY)
    assert isinstance(m, pr.Sensor)
    assert (m.seq, m.t_send, m.flags, m.tracker_seq, m.echo_seq) == (7, 12.5, pr.RIG_SAFE, 42, 99)
    np.testing.assert_array_equal(m.volts, [0.5, 1.25, 2.0, 4.5])     # float64 on the wire: bit exact
    np.testing.assert_array_equal(m.pose, [0.35, -0.005])
    assert m.tracker_age == 0.0125


def test_command_round_trip_is_exact():
    m = pr.decode(_command(), KEY)
    assert isinstance(m, pr.Command)
    assert (m.seq, m.t_send, m.flags, m.echo_seq, m.loop_state) == (8, 3.25, pr.CMD_SAFE, 41, 2)
    np.testing.assert_array_equal(m.U, [5.0, 0.0, 10.0, 7.5])


def test_sizes_match_the_documented_layout():
    # header 20 + payload + CRC 4 + tag 16 (module docstring)
    assert pr.HEADER.size == 20 and pr.TAG_SIZE == 16 and pr.PROTOCOL_VERSION == 2
    assert pr.SIZE[pr.TYPE_SENSOR] == 20 + 64 + 4 + 16 == len(_sensor())
    assert pr.SIZE[pr.TYPE_COMMAND] == 20 + 40 + 4 + 16 == len(_command())


def test_nan_passes_the_protocol_it_is_the_safety_layers_job():
    m = pr.decode(pr.encode_sensor(KEY, 1, 0.0, 0, [math.nan, 1, 1, 1], [0, 0], 0, 0, 0), KEY)
    assert math.isnan(m.volts[0])


def test_crc_is_zlib_crc32_of_header_and_payload_and_the_tag_hmac_sha256_of_all_before_it():
    d = _sensor()
    (crc,) = struct.unpack_from("<I", d, len(d) - 20)
    assert crc == zlib.crc32(d[:-20])
    assert d[-16:] == hmac.new(KEY, d[:-16], "sha256").digest()[:16]


@pytest.mark.parametrize("i", range(pr.SIZE[pr.TYPE_SENSOR]))
def test_any_single_bit_flip_is_rejected(i):
    b = bytearray(_sensor())
    b[i] ^= 0x10
    with pytest.raises(pr.ProtocolError):
        pr.decode(bytes(b), KEY, expect=pr.TYPE_SENSOR)


@pytest.mark.parametrize("n", range(0, pr.SIZE[pr.TYPE_SENSOR]))
def test_every_truncation_is_rejected(n):
    with pytest.raises(pr.ProtocolError) as e:
        pr.decode(_sensor()[:n], KEY)
    assert e.value.kind in ("short", "truncated")


def test_rejections_name_their_cause():
    d = _sensor()
    cases = {
        "short": d[:10],
        "magic": b"XX" + d[2:],
        "version": d[:2] + bytes([pr.PROTOCOL_VERSION + 1]) + d[3:],
        "auth": d[:-1] + bytes([d[-1] ^ 1]),
        "type": d[:3] + bytes([9]) + d[4:],
        "truncated": d[:-1],
        "oversize": d + b"\0",
        "crc": d[:-20] + bytes([d[-20] ^ 1]) + d[-19:],
    }
    for kind, data in cases.items():
        with pytest.raises(pr.ProtocolError) as e:
            pr.decode(data, KEY)
        assert e.value.kind == kind, (kind, str(e.value))
    # a length field that is not the type's
    bad = bytearray(d)
    struct.pack_into("<H", bad, 16, 63)
    with pytest.raises(pr.ProtocolError) as e:
        pr.decode(bytes(bad), KEY)
    assert e.value.kind == "length"
    # a valid command where a sensor datagram is expected
    with pytest.raises(pr.ProtocolError) as e:
        pr.decode(_command(), KEY, expect=pr.TYPE_SENSOR)
    assert e.value.kind == "type"


def test_version_is_checked_before_the_crc():
    # a newer peer's datagram says "version", not "crc", even though its CRC is then wrong
    d = _sensor()
    with pytest.raises(pr.ProtocolError) as e:
        pr.decode(d[:2] + bytes([3]) + d[3:], KEY)
    assert e.value.kind == "version" and "version 3" in str(e.value)


def test_a_datagram_of_the_old_crc_only_version_is_refused_by_its_version():
    """Version 1 (header + payload + CRC, no tag), valid in every other respect: refused as ``version``."""
    payload = pr.SENSOR_PAYLOAD.pack(0.5, 1.25, 2.0, 4.5, 0.35, -0.005, 0.0125, 42, 0)
    body = pr.HEADER.pack(pr.MAGIC, 1, pr.TYPE_SENSOR, 7, 12.5, len(payload), 0) + payload
    v1 = body + struct.pack("<I", zlib.crc32(body))
    with pytest.raises(pr.ProtocolError) as e:
        pr.decode(v1, KEY, expect=pr.TYPE_SENSOR)
    assert e.value.kind == "version" and "version 1" in str(e.value)


def test_the_tag_is_the_session_keys():
    """A datagram with a valid CRC under another key, or with no key at the receiver, is ``auth``."""
    for data, key in ((_sensor(key=OTHER), KEY), (_sensor(), None), (_sensor(), OTHER)):
        with pytest.raises(pr.ProtocolError) as e:
            pr.decode(data, key)
        assert e.value.kind == "auth", str(e.value)
    # a valid CRC is no longer enough: recomputing it over a changed payload fails the tag
    b = bytearray(_sensor())
    struct.pack_into("<d", b, pr.HEADER.size + 32, 0.36)                    # pose x + 10 mm
    struct.pack_into("<I", b, len(b) - 20, zlib.crc32(bytes(b[:-20])))
    with pytest.raises(pr.ProtocolError) as e:
        pr.decode(bytes(b), KEY)
    assert e.value.kind == "auth"


def test_sequence_numbers_never_wrap():
    assert pr.next_seq(1) == 2 and pr.next_seq(pr.MAX_SEQ - 1) == pr.MAX_SEQ - 1
    m = pr.decode(pr.encode_command(KEY, pr.MAX_SEQ - 1, 0.0, 0, [5] * 4, 0, 0), KEY)
    assert m.seq == pr.MAX_SEQ - 1


def test_old_sequence_numbers_and_a_late_echo_of_zero_are_replays_not_restarts():
    g = pr.SeqGuard()
    assert g.check(10, 0) == ""                          # the session's first datagram: any sequence number
    g.accept(10, 0)
    assert g.check(11, 0) == ""                          # no echo yet: 0 is still the start
    g.accept(11, 5)
    assert "not after" in g.check(11, 6)                 # a duplicate
    assert "not after" in g.check(9, 6)                  # reordered / replayed
    assert "not after" in g.check(1, 6)                  # far behind: a replay, never a "restarted sender"
    assert "echoes 0" in g.check(12, 0)                  # the start's echo after non-zero ones: a replay
    assert g.check(12, 6) == ""
