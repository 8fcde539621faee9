"""
Generate ``test/protocol_vectors.json``, the protocol test vectors every implementation passes.

Run ``python -m hedra_driver.vectors [OUT]`` to (re)write the file; the test suite checks that
the checked-in file equals what this module generates.  The format is described in the
file's own ``format`` field (and in PROTOCOL.md).
"""

import dataclasses
import json
import os
import struct
import sys
from typing import Dict, List

from hedra_driver import protocol as p

FORMAT = (
    'hedra.protocol_vectors/1. "crc": inputs (hex) with their CRC-16/CCITT-FALSE. '
    '"frames": one valid frame each: "hex" is the whole frame on the wire; "type", "seq", '
    '"payload_hex" its fields; "message" the decoded payload (field names as in PROTOCOL.md, '
    'floats are the exact f32 values; per-motor STATUS entries under "motors"); '
    '"decode_error" instead of "message" names the NACK reason a board answers a request '
    'with when its payload cannot be decoded (wrong length, unknown type) - such frames are '
    'still valid frames. "requests": a frame sent to a board freshly reset with '
    '"board_motor_count" motors and default settings, and the reply "expect" (type name and '
    'for NACK the reason name; for ACK the acked type) - each request is independent, sent to '
    'a freshly reset board. "streams": a byte stream (hex) fed to a frame parser; "frames" '
    'lists the frames it must yield in order (type, seq, payload_hex), "len_errors" and '
    '"crc_errors" the frames it must drop for bad LEN / bad CRC, "pending" the bytes it still '
    'waits on at the end; results must be the same whether the stream is fed at once or one '
    'byte at a time, and hold for any receiver whose largest accepted LEN is at least '
    '"min_receiver_max_len" and at most 1024.'
)


def _fields(msg: p.Message) -> Dict:
    out = {'name': type(msg).__name__}
    for field in dataclasses.fields(msg):
        value = getattr(msg, field.name)
        if field.name == 'motors':
            value = [dataclasses.asdict(m) for m in value]
        elif isinstance(value, tuple):
            value = list(value)
        out[field.name] = value
    return out


def _f32(x: float) -> float:
    return struct.unpack('<f', struct.pack('<f', x))[0]


def _frame_entry(name: str, msg: p.Message, seq: int) -> Dict:
    wire = p.encode(msg, seq)
    msg = p.decode(p.Frame(msg.TYPE, seq, msg.pack()))  # f32 fields as they travel
    return {'name': name, 'hex': wire.hex(), 'type': msg.TYPE,
            'type_name': p.TYPE_NAMES[msg.TYPE], 'seq': seq, 'payload_hex': msg.pack().hex(),
            'message': _fields(msg)}


def _raw_entry(name: str, msg_type: int, seq: int, payload: bytes) -> Dict:
    entry = {'name': name, 'hex': p.encode_frame(msg_type, seq, payload).hex(),
             'type': msg_type, 'type_name': p.TYPE_NAMES.get(msg_type, f'0x{msg_type:02X}'),
             'seq': seq, 'payload_hex': payload.hex()}
    try:
        entry['message'] = _fields(p.decode(p.Frame(msg_type, seq, payload)))
    except p.DecodeError as exc:
        entry['decode_error'] = p.NACK_NAMES[exc.reason]
    return entry


def _frames() -> List[Dict]:
    m = p.MotorStatus
    gains = p.SetGains(motor=0, kp=_f32(0.01), ki=0.5, kd=-0.25, i_limit=_f32(0.3))
    return [
        _frame_entry('hello_req', p.HelloReq(), 0),
        _frame_entry('get_status', p.GetStatus(), 1),
        _frame_entry('set_targets_4_zero', p.SetTargets((0, 0, 0, 0)), 2),
        _frame_entry('set_targets_4_mixed', p.SetTargets((1, -1, 123456, -2000000)), 3),
        _frame_entry('set_targets_4_extremes',
                     p.SetTargets((2 ** 31 - 1, -2 ** 31, 0xA5A5, -0x5A5A5A5B)), 4),
        _frame_entry('set_targets_speeds', p.SetTargets((10, 20, 30, 40), (0, 1, 3000, 65535)),
                     5),
        _frame_entry('set_targets_currents',
                     p.SetTargets((10, 20, 30, 40), None, (2000, 0, 65535, 1)), 6),
        _frame_entry('set_targets_both',
                     p.SetTargets((-5, 5, -50, 50), (100, 200, 300, 400), (500, 600, 700, 800)),
                     7),
        _frame_entry('set_targets_1', p.SetTargets((42,)), 8),
        _frame_entry('set_targets_64', p.SetTargets(tuple(range(-32, 32))), 9),
        _frame_entry('enable_all4', p.Enable(0x0F), 10),
        _frame_entry('enable_motor63', p.Enable(1 << 63), 11),
        _frame_entry('disable_all', p.Disable(0xFFFFFFFFFFFFFFFF), 12),
        _frame_entry('zero_m1', p.Zero(0x02), 13),
        _frame_entry('clear_faults_m0_m3', p.ClearFaults(0x09), 14),
        _frame_entry('set_gains_m0', gains, 15),
        _frame_entry('set_gains_all_defaults', p.SetGains(), 16),
        _frame_entry('set_limits_m2', p.SetLimits(2, -1000, 250000, 1500, 1200), 17),
        _frame_entry('set_limits_all_defaults', p.SetLimits(), 18),
        _frame_entry('set_watchdog_250', p.SetWatchdog(250), 19),
        _frame_entry('set_watchdog_5000', p.SetWatchdog(5000), 255),
        _frame_entry('ack_enable', p.Ack(p.ENABLE), 10),
        _frame_entry('nack_out_of_range', p.Nack(p.SET_TARGETS, p.NACK_OUT_OF_RANGE), 3),
        _frame_entry('nack_fault_latched', p.Nack(p.ENABLE, p.NACK_FAULT_LATCHED), 200),
        _frame_entry('hello_boot', p.Hello(1, 1, 2, 3, 4, 20, 1000, 250), 0),
        _frame_entry('hello_64_motors', p.Hello(1, 0, 0, 1, 64, 80, 500, 5000), 1),
        _frame_entry('status_4', p.Status(123456, 0, 0, (
            m(100, 50, 300, 0, 3), m(-100, -50, 310, 0, 1), m(0, 0, 0, 0, 0),
            m(2000000, 32767, 2500, 0, 1))), 2),
        _frame_entry('status_4_faults', p.Status(0xFFFFFFFF, 3, 65535, (
            m(-2 ** 31, -32767, 65535, p.FAULT_DRIVER | p.FAULT_WATCHDOG, 0),
            m(2 ** 31 - 1, -32768, 0, 0x3F, 0), m(0xA5, 0, 0xA5A5, p.FAULT_STALL, 2),
            m(0, 0, 0, p.FAULT_WATCHDOG, 0))), 3),
        _frame_entry('status_0_motors', p.Status(1, 0, 7, ()), 4),
        _raw_entry('set_targets_bad_length', p.SET_TARGETS, 20, bytes((0, 4)) + bytes(15)),
        _raw_entry('set_targets_flags_without_limits', p.SET_TARGETS, 21,
                   p.SetTargets((1, 2, 3, 4)).pack()[:1].replace(b'\x00', b'\x01')
                   + p.SetTargets((1, 2, 3, 4)).pack()[1:]),
        _raw_entry('enable_short_mask', p.ENABLE, 22, bytes(4)),
        _raw_entry('hello_req_with_payload', p.HELLO_REQ, 23, b'\x00'),
        _raw_entry('unknown_type_0x42', 0x42, 24, b'\x01\x02'),
        _raw_entry('unknown_type_0x00', 0x00, 25, b''),
    ]


def _requests() -> List[Dict]:
    n = 4

    def req(name, msg_type, payload, expect, reason=None, acked=None):
        out = {'name': name, 'hex': p.encode_frame(msg_type, 0x30, payload).hex(),
               'board_motor_count': n, 'expect': {'type_name': expect, 'seq': 0x30}}
        if reason is not None:
            out['expect']['reason'] = reason
        if acked is not None:
            out['expect']['acked_type'] = acked
        return out

    targets = p.SetTargets((0, 0, 0, 0)).pack()
    return [
        req('hello_req', p.HELLO_REQ, b'', 'HELLO'),
        req('get_status', p.GET_STATUS, b'', 'STATUS'),
        req('set_targets_ok', p.SET_TARGETS, targets, 'STATUS'),
        req('set_targets_count_mismatch', p.SET_TARGETS, p.SetTargets((0, 0, 0)).pack(),
            'NACK', 'BAD_LENGTH'),
        req('set_targets_truncated', p.SET_TARGETS, targets[:-1], 'NACK', 'BAD_LENGTH'),
        req('set_targets_beyond_default_limit', p.SET_TARGETS,
            p.SetTargets((0, 2000001, 0, 0)).pack(), 'NACK', 'OUT_OF_RANGE'),
        req('set_targets_at_default_limit', p.SET_TARGETS,
            p.SetTargets((-2000000, 2000000, 0, 0)).pack(), 'STATUS'),
        req('enable_ok', p.ENABLE, p.Enable(0x0F).pack(), 'ACK', acked='ENABLE'),
        req('enable_bad_motor', p.ENABLE, p.Enable(0x10).pack(), 'NACK', 'BAD_MOTOR'),
        req('disable_ok', p.DISABLE, p.Disable(0x01).pack(), 'ACK', acked='DISABLE'),
        req('disable_every_bit', p.DISABLE, p.Disable(0xFFFFFFFFFFFFFFFF).pack(), 'ACK',
            acked='DISABLE'),
        req('zero_disabled_ok', p.ZERO, p.Zero(0x0F).pack(), 'ACK', acked='ZERO'),
        req('zero_bad_motor', p.ZERO, p.Zero(1 << 63).pack(), 'NACK', 'BAD_MOTOR'),
        req('clear_faults_ok', p.CLEAR_FAULTS, p.ClearFaults(0x0F).pack(), 'ACK',
            acked='CLEAR_FAULTS'),
        req('set_gains_ok', p.SET_GAINS, p.SetGains(1, 0.02, 0.0, 0.0, 0.3).pack(), 'ACK',
            acked='SET_GAINS'),
        req('set_gains_negative', p.SET_GAINS, p.SetGains(1, -0.02, 0.0, 0.0, 0.3).pack(),
            'NACK', 'OUT_OF_RANGE'),
        req('set_gains_bad_motor', p.SET_GAINS, p.SetGains(4).pack(), 'NACK', 'BAD_MOTOR'),
        req('set_limits_ok', p.SET_LIMITS, p.SetLimits(0xFF, -100, 100, 500, 1000).pack(),
            'ACK', acked='SET_LIMITS'),
        req('set_limits_min_above_max', p.SET_LIMITS, p.SetLimits(0, 100, -100).pack(),
            'NACK', 'OUT_OF_RANGE'),
        req('set_limits_bad_length', p.SET_LIMITS, p.SetLimits(0).pack()[:-1], 'NACK',
            'BAD_LENGTH'),
        req('set_watchdog_ok', p.SET_WATCHDOG, p.SetWatchdog(500).pack(), 'ACK',
            acked='SET_WATCHDOG'),
        req('set_watchdog_too_short', p.SET_WATCHDOG, p.SetWatchdog(19).pack(), 'NACK',
            'OUT_OF_RANGE'),
        req('set_watchdog_too_long', p.SET_WATCHDOG, p.SetWatchdog(5001).pack(), 'NACK',
            'OUT_OF_RANGE'),
        req('unknown_type', 0x42, b'', 'NACK', 'UNKNOWN_TYPE'),
        req('reply_type_sent_to_board', p.ACK, b'\x01', 'NACK', 'UNKNOWN_TYPE'),
    ]


def _stream(name: str, chunks: List[bytes], note: str) -> Dict:
    data = b''.join(chunks)

    def run(limit):
        parser = p.FrameParser(limit)
        frames = parser.feed(data)
        one = p.FrameParser(limit)
        bytewise = [f for b in data for f in one.feed(bytes((b,)))]
        assert frames == bytewise, name
        assert (parser.len_errors, parser.crc_errors, parser.pending) == \
            (one.len_errors, one.crc_errors, one.pending), name
        return frames, parser.len_errors, parser.crc_errors, parser.pending

    # The outcome only changes where the receiver maximum crosses a LEN found after some
    # 0xA5: find the smallest maximum from which on it equals the outcome at 1024.
    lens = {data[i + 1] | data[i + 2] << 8 for i in range(len(data) - 2) if data[i] == p.START}
    candidates = sorted({n for n in lens if n <= p.MAX_PAYLOAD} | {1, p.MAX_PAYLOAD})
    reference = run(p.MAX_PAYLOAD)
    max_len = p.MAX_PAYLOAD
    for limit in reversed(candidates):
        if run(limit) != reference:
            break
        max_len = limit
    frames, len_errors, crc_errors, pending = reference
    return {'name': name, 'note': note, 'hex': data.hex(),
            'min_receiver_max_len': max_len,
            'frames': [{'type': f.type, 'seq': f.seq, 'payload_hex': f.payload.hex()}
                       for f in frames],
            'len_errors': len_errors, 'crc_errors': crc_errors, 'pending': pending}


def _corrupt_crc(frame: bytes) -> bytes:
    return frame[:-1] + bytes(((frame[-1] ^ 0x01),))


def _streams() -> List[Dict]:
    a = p.encode(p.SetTargets((1, 2, 3, 4)), 1)
    b = p.encode(p.GetStatus(), 2)
    c = p.encode(p.Enable(0x0F), 3)
    hidden = p.encode(p.SetTargets((0xA5, 0xA5A5, -0x5A5B, 7)), 0xA5)  # 0xA5 inside
    status = p.encode(p.Status(1000, 0, 0, (p.MotorStatus(0xA5, 0, 0, 0, 1),) * 4), 9)
    flipped_payload = bytearray(a)
    flipped_payload[7] ^= 0x10
    flipped_len = bytearray(b)
    flipped_len[1] ^= 0x01  # LEN 0 -> 1: CRC fails once the frame is complete
    long_len = bytearray(b)
    long_len[1] ^= 0x20  # LEN 0 -> 32: longer than the frames that follow
    return [
        _stream('one_frame', [a], 'a single valid frame'),
        _stream('back_to_back', [a, b, c], 'three frames without gaps'),
        _stream('garbage_before', [bytes.fromhex('00ff1234'), a], 'garbage, then a frame'),
        _stream('garbage_between', [a, bytes.fromhex('deadbeef00'), b],
                'garbage between two frames'),
        _stream('start_byte_in_payload', [hidden, b], '0xA5 bytes inside payload and SEQ'),
        _stream('status_with_a5', [status], 'a STATUS with 0xA5 in its fields'),
        _stream('bad_crc_then_good', [_corrupt_crc(a), b],
                'last CRC byte flipped: dropped, the next frame is found'),
        _stream('payload_bit_flip', [bytes(flipped_payload), c],
                'one bit flipped in a payload: dropped'),
        _stream('len_bit_flip', [bytes(flipped_len), c],
                'LEN corrupted from 0 to 1: the CRC check fails, resync finds the next frame'),
        _stream('len_bit_flip_long', [bytes(long_len), c],
                'LEN corrupted from 0 to 32, then a whole frame: the frame is found at once, '
                'not held back until 32 more bytes have come (nor lost when the partial '
                'frame expires)'),
        _stream('bad_len_1025', [bytes.fromhex('a5010402'), b],
                'LEN 1025 exceeds every receiver maximum: only the start byte is dropped'),
        _stream('bad_len_ffff', [bytes.fromhex('a5ffff'), a], 'LEN 0xFFFF'),
        _stream('false_start_short_len', [bytes.fromhex('a50300'), b],
                'false start whose LEN 3 spans into the real frame: CRC fails, '
                'the real frame is found'),
        _stream('frame_inside_corrupt_frame', [bytes.fromhex('a50400'), b, bytes(4)],
                'a false start whose LEN covers a real frame; the real frame is still found'),
        _stream('double_start', [bytes.fromhex('a5'), a],
                'a stray start byte right before a frame'),
        _stream('truncated', [a[:-3]], 'a frame cut short: no frame, no error, bytes pending'),
        _stream('truncated_then_frame', [a[:10], b, c, b],
                'a cut frame followed by a whole one: the partial frame swallows the start of '
                'the next one, the CRC fails and resync finds the whole frame'),
        _stream('only_header', [bytes.fromhex('a5')], 'a lone start byte: pending'),
        _stream('all_garbage', [bytes(range(0, 0xA5)), bytes(range(0xA6, 0x100))],
                'no start byte at all'),
        _stream('zero_length_frames', [b, b, b], 'three zero-payload frames'),
    ]


def _crc() -> List[Dict]:
    inputs = [b'123456789', b'', b'\x00', b'\xff\xff', bytes(range(16))]
    return [{'hex': x.hex(), 'crc': p.crc16(x)} for x in inputs]


def build_vectors() -> Dict:
    """Build the complete vector document."""
    return {'format': FORMAT, 'protocol': p.PROTOCOL_VERSION,
            'crc': _crc(), 'frames': _frames(), 'requests': _requests(),
            'streams': _streams()}


def dumps(doc: Dict) -> str:
    """Serialise the document in the checked-in layout."""
    return json.dumps(doc, indent=1, sort_keys=False) + '\n'


def default_path() -> str:
    """``test/protocol_vectors.json`` of the source package."""
    return os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        'test', 'protocol_vectors.json')


def main(argv=None) -> int:
    """Write the vector file (default: the package's test/protocol_vectors.json)."""
    argv = sys.argv[1:] if argv is None else argv
    path = argv[0] if argv else default_path()
    with open(path, 'w', encoding='utf-8') as f:
        f.write(dumps(build_vectors()))
    print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
