"""Codec round trips, the checked-in test vectors and a fuzz of the frame parser."""

import json
import os
import struct

from hedra_driver import protocol as p
from hedra_driver import vectors
from hypothesis import given, settings, strategies as st
import pytest

VECTORS_PATH = os.path.join(os.path.dirname(__file__), 'protocol_vectors.json')


@pytest.fixture(scope='module')
def doc():
    with open(VECTORS_PATH, encoding='utf-8') as f:
        return json.load(f)


def test_vector_file_is_generated_file(doc):
    assert doc == json.loads(vectors.dumps(vectors.build_vectors())), \
        'test/protocol_vectors.json is stale: run python -m hedra_driver.vectors'


def test_crc_check_value():
    assert p.crc16(b'123456789') == 0x29B1


def test_crc_vectors(doc):
    for entry in doc['crc']:
        assert p.crc16(bytes.fromhex(entry['hex'])) == entry['crc']


def _message_fields(msg):
    return vectors._fields(msg)


def test_frame_vectors_decode(doc):
    assert len(doc['frames']) > 30
    for entry in doc['frames']:
        wire = bytes.fromhex(entry['hex'])
        frames = p.FrameParser().feed(wire)
        assert len(frames) == 1, entry['name']
        frame = frames[0]
        assert (frame.type, frame.seq, frame.payload.hex()) == \
            (entry['type'], entry['seq'], entry['payload_hex']), entry['name']
        if 'message' in entry:
            msg = p.decode(frame)
            assert _message_fields(msg) == entry['message'], entry['name']
            assert p.encode(msg, frame.seq) == wire, entry['name']
        else:
            with pytest.raises(p.DecodeError) as info:
                p.decode(frame)
            assert p.NACK_NAMES[info.value.reason] == entry['decode_error']


def test_frame_vectors_cover_every_type(doc):
    types = {e['type'] for e in doc['frames'] if 'message' in e}
    assert types == set(p.MESSAGE_CLASSES)


@pytest.mark.parametrize('bytewise', [False, True])
def test_stream_vectors(doc, bytewise):
    for entry in doc['streams']:
        data = bytes.fromhex(entry['hex'])
        for limit in (entry['min_receiver_max_len'], 1024):
            parser = p.FrameParser(limit)
            if bytewise:
                frames = [f for b in data for f in parser.feed(bytes((b,)))]
            else:
                frames = parser.feed(data)
            got = [{'type': f.type, 'seq': f.seq, 'payload_hex': f.payload.hex()}
                   for f in frames]
            assert got == entry['frames'], entry['name']
            assert parser.len_errors == entry['len_errors'], entry['name']
            assert parser.crc_errors == entry['crc_errors'], entry['name']
            assert parser.pending == entry['pending'], entry['name']


def test_known_bytes():
    # Hand-checked: GET_STATUS seq 1 -> A5 00 00 08 01 CRC(00 00 08 01).
    wire = p.encode(p.GetStatus(), 1)
    assert wire[:5] == bytes.fromhex('a500000801')
    assert struct.unpack('<H', wire[5:])[0] == p.crc16(bytes.fromhex('00000801'))
    assert len(p.encode(p.SetTargets((0, 0, 0, 0)), 0)) == 25
    status = p.Status(0, 0, 0, (p.MotorStatus(),) * 4)
    assert len(p.encode(status, 0)) == 55
    assert p.frame_size(p.STATUS, 4) == 55 and p.frame_size(p.SET_TARGETS, 4) == 25


ROUND_TRIP = [
    p.HelloReq(), p.GetStatus(), p.SetTargets((1, -2, 3, -4)),
    p.SetTargets((5,), (6,), (7,)), p.SetTargets((5, 6), None, (7, 8)), p.Enable(0xF),
    p.Disable(1), p.Zero(1 << 63), p.ClearFaults(3), p.SetGains(0, 0.5, 0.25, 0.0, 0.125),
    p.SetLimits(3, -5, 5, 100, 200), p.SetWatchdog(20), p.Ack(p.ZERO), p.Nack(2, 5),
    p.Hello(1, 2, 3, 4, 5, 6, 7, 8),
    p.Status(5, 3, 9, (p.MotorStatus(-1, -2, 3, 4, 1), p.MotorStatus(7, 8, 9, 0, 2))),
]


@pytest.mark.parametrize('msg', ROUND_TRIP, ids=lambda m: type(m).__name__)
def test_round_trip(msg):
    for seq in (0, 1, 255):
        frames = p.FrameParser().feed(p.encode(msg, seq))
        assert len(frames) == 1 and frames[0].seq == seq
        assert p.decode(frames[0]) == msg


def test_encode_rejects_out_of_range():
    with pytest.raises(ValueError):
        p.encode_frame(1, 256)
    with pytest.raises(ValueError):
        p.encode_frame(1, 0, bytes(1025))
    with pytest.raises(struct.error):
        p.SetTargets((2 ** 31,)).pack()
    with pytest.raises(ValueError):
        p.SetTargets((1, 2), (1,)).pack()


def test_decode_errors():
    with pytest.raises(p.DecodeError) as info:
        p.decode(p.Frame(0x77, 0, b''))
    assert info.value.reason == p.NACK_UNKNOWN_TYPE
    for msg_type in p.MESSAGE_CLASSES:
        with pytest.raises(p.DecodeError) as info:
            p.decode(p.Frame(msg_type, 0, bytes(1000)))
        assert info.value.reason == p.NACK_BAD_LENGTH


def test_a_false_start_does_not_hold_a_whole_frame_back():
    """A corrupted LEN (1023) is given up once a whole valid frame follows it."""
    parser = p.FrameParser()
    good = p.encode(p.GetStatus(), 4)
    frames = parser.feed(bytes.fromhex('a5ff03') + good)
    assert [f.seq for f in frames] == [4], 'held back until 1030 bytes had come'
    assert parser.crc_errors == 1 and parser.pending == 0


def test_expire_drops_false_start():
    parser = p.FrameParser()
    good = p.encode(p.GetStatus(), 4)
    assert parser.feed(bytes.fromhex('a5ff03') + good[:-1]) == []  # LEN 1023 waits
    assert parser.expire() == [] and parser.pending == len(good) - 1  # the cut frame waits
    assert [f.seq for f in parser.feed(good[-1:])] == [4]
    assert parser.pending == 0


def test_parser_ignores_non_bytes():
    parser = p.FrameParser()
    assert parser.feed(None) == []
    assert parser.feed([300]) == []
    assert parser.feed(p.encode(p.GetStatus(), 1))[0].seq == 1


def test_fault_names():
    assert p.fault_names(p.FAULT_DRIVER | p.FAULT_WATCHDOG) == ['DRIVER', 'WATCHDOG']


# ----------------------------------------------------------------- fuzz

def _assert_valid(frames):
    for f in frames:
        wire = p.encode_frame(f.type, f.seq, f.payload)
        body = wire[1:-2]
        assert struct.unpack('<H', wire[-2:])[0] == p.crc16(body)
        assert len(f.payload) <= p.MAX_PAYLOAD


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2000), st.integers(min_value=0, max_value=1024))
def test_fuzz_random_bytes(data, limit):
    parser = p.FrameParser(limit)
    frames = parser.feed(data) + parser.expire()
    _assert_valid(frames)
    for f in frames:
        assert len(f.payload) <= limit


_frame_strategy = st.builds(
    lambda t, s, pl: p.encode_frame(t, s, pl),
    st.integers(0, 255), st.integers(0, 255), st.binary(max_size=64))


@settings(max_examples=300, deadline=None)
@given(st.lists(_frame_strategy, min_size=1, max_size=6), st.data())
def test_fuzz_truncation_and_bit_flips(frames, data):
    wire = bytearray(b''.join(frames))
    flips = data.draw(st.lists(st.integers(0, len(wire) * 8 - 1), max_size=4))
    for bit in flips:
        wire[bit // 8] ^= 1 << (bit % 8)
    cut = data.draw(st.integers(0, len(wire)))
    wire = bytes(wire[:cut])
    chunk = data.draw(st.integers(1, 50))
    parser = p.FrameParser()
    got = []
    for i in range(0, len(wire), chunk):
        got += parser.feed(wire[i:i + chunk])
    _assert_valid(got)
    if not flips:
        # Without corruption, every complete frame before the cut comes out, in order.
        complete, offset = [], 0
        for frame in frames:
            offset += len(frame)
            if offset <= cut:
                complete.append(frame)
        assert [p.encode_frame(f.type, f.seq, f.payload) for f in got] == complete


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=300), _frame_strategy, st.binary(max_size=300))
def test_fuzz_frame_found_after_garbage(before, frame, after):
    """A valid frame after garbage free of start bytes is always found."""
    before = before.replace(b'\xa5', b'')
    parser = p.FrameParser()
    got = parser.feed(before + frame + after) + parser.expire()
    assert p.FrameParser().feed(frame)[0] in got
