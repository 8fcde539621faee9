"""
HEDRA board wire protocol v1: constants, CRC, message codec and a streaming frame parser.

The bytes are specified in ``PROTOCOL.md`` beside this package; this module implements that
page exactly and imports nothing from ROS.  A frame is::

    0xA5 | LEN u16 LE | TYPE u8 | SEQ u8 | PAYLOAD (LEN bytes) | CRC16 u16 LE

with CRC-16/CCITT-FALSE over ``LEN TYPE SEQ PAYLOAD``.

Typical use::

    wire = encode(SetTargets(targets=(0, 10, 20, 30)), seq=7)
    parser = FrameParser()
    for frame in parser.feed(wire):
        msg = decode(frame)          # -> SetTargets(...)
"""

from dataclasses import dataclass
import struct
from typing import ClassVar, Dict, Iterable, List, Optional, Tuple, Type

PROTOCOL_VERSION = 1
START = 0xA5
MAX_PAYLOAD = 1024
FRAME_OVERHEAD = 7  # start, LEN (2), TYPE, SEQ, CRC (2)
MAX_MOTORS = 64

# Message types, host -> board.
HELLO_REQ = 0x01
SET_TARGETS = 0x02
ENABLE = 0x03
DISABLE = 0x04
ZERO = 0x05
SET_GAINS = 0x06
SET_LIMITS = 0x07
GET_STATUS = 0x08
CLEAR_FAULTS = 0x09
SET_WATCHDOG = 0x0A
# Message types, board -> host.
ACK = 0x80
HELLO = 0x81
STATUS = 0x82
NACK = 0x83

TYPE_NAMES = {
    HELLO_REQ: 'HELLO_REQ', SET_TARGETS: 'SET_TARGETS', ENABLE: 'ENABLE', DISABLE: 'DISABLE',
    ZERO: 'ZERO', SET_GAINS: 'SET_GAINS', SET_LIMITS: 'SET_LIMITS', GET_STATUS: 'GET_STATUS',
    CLEAR_FAULTS: 'CLEAR_FAULTS', SET_WATCHDOG: 'SET_WATCHDOG', ACK: 'ACK', HELLO: 'HELLO',
    STATUS: 'STATUS', NACK: 'NACK',
}

# NACK reasons.
NACK_UNKNOWN_TYPE = 1
NACK_BAD_LENGTH = 2
NACK_BAD_MOTOR = 3
NACK_OUT_OF_RANGE = 4
NACK_FAULT_LATCHED = 5
NACK_NAMES = {
    NACK_UNKNOWN_TYPE: 'UNKNOWN_TYPE', NACK_BAD_LENGTH: 'BAD_LENGTH',
    NACK_BAD_MOTOR: 'BAD_MOTOR', NACK_OUT_OF_RANGE: 'OUT_OF_RANGE',
    NACK_FAULT_LATCHED: 'FAULT_LATCHED',
}

# Per-motor fault bits (equal to hedra_msgs/BoardStatus.FAULT_*).
FAULT_DRIVER = 0x01
FAULT_OVERCURRENT = 0x02
FAULT_STALL = 0x04
FAULT_TRAVEL_LIMIT = 0x08
FAULT_WATCHDOG = 0x10
FAULT_ENCODER = 0x20
FAULT_NAMES = {
    FAULT_DRIVER: 'DRIVER', FAULT_OVERCURRENT: 'OVERCURRENT', FAULT_STALL: 'STALL',
    FAULT_TRAVEL_LIMIT: 'TRAVEL_LIMIT', FAULT_WATCHDOG: 'WATCHDOG', FAULT_ENCODER: 'ENCODER',
}

# STATUS board_flags and per-motor state bits.
BOARD_WATCHDOG_TRIPPED = 0x01
BOARD_FAULT_LATCHED = 0x02
STATE_ENABLED = 0x01
STATE_AT_TARGET = 0x02

# SET_TARGETS flags.
TARGETS_SPEEDS = 0x01
TARGETS_CURRENTS = 0x02

ALL_MOTORS = 0xFF  # motor index in SET_GAINS / SET_LIMITS meaning every motor

# Board defaults after reset.
DEFAULT_KP = 0.01
DEFAULT_KI = 0.0
DEFAULT_KD = 0.0
DEFAULT_I_LIMIT = 0.3
DEFAULT_MIN_POS = -2_000_000
DEFAULT_MAX_POS = 2_000_000
DEFAULT_MAX_SPEED = 3000
DEFAULT_MAX_CURRENT = 2000
DEFAULT_WATCHDOG_MS = 250
WATCHDOG_MIN_MS = 20
WATCHDOG_MAX_MS = 5000
AT_TARGET_COUNTS = 2


def fault_names(bits: int) -> List[str]:
    """Names of the fault bits set in ``bits`` (lowest bit first)."""
    return [name for bit, name in sorted(FAULT_NAMES.items()) if bits & bit]


# --------------------------------------------------------------------------- CRC

def _make_crc_table() -> Tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _make_crc_table()


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final XOR)."""
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[((crc >> 8) ^ byte) & 0xFF]
    return crc


# --------------------------------------------------------------------------- frames

@dataclass(frozen=True)
class Frame:
    """One valid frame as it came off the wire (CRC already checked)."""

    type: int
    seq: int
    payload: bytes

    @property
    def type_name(self) -> str:
        """Name of the message type, or ``0x..`` for an unknown one."""
        return TYPE_NAMES.get(self.type, f'0x{self.type:02X}')


def encode_frame(msg_type: int, seq: int, payload: bytes = b'') -> bytes:
    """Wrap ``payload`` in a frame; raises ValueError on out-of-range fields."""
    if not 0 <= msg_type <= 0xFF or not 0 <= seq <= 0xFF:
        raise ValueError(f'type {msg_type} or seq {seq} outside 0..255')
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f'payload of {len(payload)} B exceeds {MAX_PAYLOAD} B')
    body = struct.pack('<HBB', len(payload), msg_type, seq) + bytes(payload)
    return bytes((START,)) + body + struct.pack('<H', crc16(body))


class FrameParser:
    """
    Streaming frame parser: feed it bytes, get valid frames; it never raises.

    On a bad ``LEN`` or a bad CRC it drops only the start byte and rescans from the byte
    after it, so frames hidden in garbage (or behind a false 0xA5) are still found.  A
    partial frame is given up the same way (counted as a CRC error) as soon as a complete
    frame with a valid CRC starts at a later 0xA5 among the bytes received: a corrupted
    ``LEN`` cannot hold the frames behind it back until that many bytes have come.
    ``expire()`` drops the start byte of a pending partial frame (call it after a silence,
    e.g. 50 ms, so a false start with a large LEN cannot hold later frames back).

    Counters: ``crc_errors``, ``len_errors`` (bad LEN), ``dropped_bytes`` (bytes skipped while
    scanning for a start byte, not counting start bytes of rejected frames) and ``frames``.
    """

    def __init__(self, max_payload: int = MAX_PAYLOAD):
        self.max_payload = max(0, min(int(max_payload), MAX_PAYLOAD))
        self._buf = bytearray()
        self.crc_errors = 0
        self.len_errors = 0
        self.dropped_bytes = 0
        self.frames = 0

    @property
    def errors(self) -> int:
        """Frames dropped for a bad length or a bad CRC."""
        return self.crc_errors + self.len_errors

    @property
    def pending(self) -> int:
        """Bytes buffered while waiting for the rest of a frame."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget buffered bytes (counters are kept)."""
        self._buf.clear()

    def expire(self) -> List[Frame]:
        """Give up on a pending partial frame: drop its start byte and rescan the rest."""
        if not self._buf:
            return []
        del self._buf[:1]
        return self._scan()

    def feed(self, data: Iterable[int]) -> List[Frame]:
        """Append ``data`` and return every complete valid frame now found, in order."""
        try:
            self._buf += bytes(data)
        except (TypeError, ValueError):
            return []
        return self._scan()

    def _whole_frame_after_start(self, buf: bytearray) -> bool:
        """Whether a complete frame with a valid CRC starts at a later 0xA5 of ``buf``."""
        j = buf.find(START, 1)
        while 0 < j <= len(buf) - FRAME_OVERHEAD:
            length = buf[j + 1] | (buf[j + 2] << 8)
            end = j + length + FRAME_OVERHEAD
            if length <= self.max_payload and end <= len(buf) and \
                    crc16(memoryview(buf)[j + 1:end - 2]) == buf[end - 2] | (buf[end - 1] << 8):
                return True
            j = buf.find(START, j + 1)
        return False

    def _scan(self) -> List[Frame]:
        buf = self._buf
        out: List[Frame] = []
        while buf:
            start = buf.find(START)
            if start < 0:
                self.dropped_bytes += len(buf)
                buf.clear()
                break
            if start:
                self.dropped_bytes += start
                del buf[:start]
            if len(buf) < 3:
                break
            length = buf[1] | (buf[2] << 8)
            if length > self.max_payload:
                self.len_errors += 1
                del buf[:1]
                continue
            total = length + FRAME_OVERHEAD
            if len(buf) < total:
                if self._whole_frame_after_start(buf):
                    self.crc_errors += 1  # its LEN was wrong: it cannot be valid
                    del buf[:1]
                    continue
                break
            rx_crc = buf[total - 2] | (buf[total - 1] << 8)
            if crc16(memoryview(buf)[1:total - 2]) != rx_crc:
                self.crc_errors += 1
                del buf[:1]
                continue
            out.append(Frame(buf[3], buf[4], bytes(buf[5:total - 2])))
            self.frames += 1
            del buf[:total]
        return out


# --------------------------------------------------------------------------- messages

class DecodeError(ValueError):
    """A payload that does not decode; ``reason`` is the NACK reason a board answers with."""

    def __init__(self, reason: int, message: str):
        super().__init__(message)
        self.reason = reason


def _check_len(payload: bytes, expected: int, name: str) -> None:
    if len(payload) != expected:
        raise DecodeError(NACK_BAD_LENGTH,
                          f'{name}: payload of {len(payload)} B, expected {expected} B')


class Message:
    """Base class of every message: ``TYPE``, ``pack()`` and ``unpack(payload)``."""

    TYPE: ClassVar[int] = -1

    def pack(self) -> bytes:
        """Payload bytes of this message."""
        return b''

    @classmethod
    def unpack(cls, payload: bytes) -> 'Message':
        """Decode a payload; raises DecodeError."""
        _check_len(payload, 0, cls.__name__)
        return cls()


@dataclass(frozen=True)
class HelloReq(Message):
    """Ask the board for its HELLO."""

    TYPE: ClassVar[int] = HELLO_REQ


@dataclass(frozen=True)
class GetStatus(Message):
    """Ask the board for a STATUS."""

    TYPE: ClassVar[int] = GET_STATUS


@dataclass(frozen=True)
class _MaskMessage(Message):
    mask: int = 0

    def pack(self) -> bytes:
        return struct.pack('<Q', self.mask)

    @classmethod
    def unpack(cls, payload: bytes) -> 'Message':
        _check_len(payload, 8, cls.__name__)
        return cls(struct.unpack('<Q', payload)[0])

    def motors(self) -> List[int]:
        """Return the indices of the motors selected by the mask."""
        return [i for i in range(64) if self.mask >> i & 1]


@dataclass(frozen=True)
class Enable(_MaskMessage):
    """Enable the motors of ``mask`` (their targets become their positions)."""

    TYPE: ClassVar[int] = ENABLE


@dataclass(frozen=True)
class Disable(_MaskMessage):
    """Disable the motors of ``mask``."""

    TYPE: ClassVar[int] = DISABLE


@dataclass(frozen=True)
class Zero(_MaskMessage):
    """Set the positions and targets of the (disabled) motors of ``mask`` to 0."""

    TYPE: ClassVar[int] = ZERO


@dataclass(frozen=True)
class ClearFaults(_MaskMessage):
    """Clear the latched faults whose cause is gone on the motors of ``mask``."""

    TYPE: ClassVar[int] = CLEAR_FAULTS


def mask_of(motors: Iterable[int]) -> int:
    """Bit mask selecting ``motors`` (indices 0..63)."""
    mask = 0
    for i in motors:
        mask |= 1 << int(i)
    return mask


@dataclass(frozen=True)
class SetTargets(Message):
    """Position targets (counts) for every motor, optional speed (counts/s) and current (mA)."""

    TYPE: ClassVar[int] = SET_TARGETS
    targets: Tuple[int, ...] = ()
    max_speeds: Optional[Tuple[int, ...]] = None
    max_currents: Optional[Tuple[int, ...]] = None

    def pack(self) -> bytes:
        n = len(self.targets)
        flags = (TARGETS_SPEEDS if self.max_speeds is not None else 0) | \
            (TARGETS_CURRENTS if self.max_currents is not None else 0)
        out = struct.pack(f'<BB{n}i', flags, n, *self.targets)
        for extra in (self.max_speeds, self.max_currents):
            if extra is not None:
                if len(extra) != n:
                    raise ValueError('limit arrays must have one value per target')
                out += struct.pack(f'<{n}H', *extra)
        return out

    @classmethod
    def unpack(cls, payload: bytes) -> 'SetTargets':
        if len(payload) < 2:
            raise DecodeError(NACK_BAD_LENGTH, 'SetTargets: payload shorter than 2 B')
        flags, n = payload[0], payload[1]
        has_speeds, has_currents = bool(flags & TARGETS_SPEEDS), bool(flags & TARGETS_CURRENTS)
        _check_len(payload, 2 + 4 * n + 2 * n * (has_speeds + has_currents), 'SetTargets')
        targets = struct.unpack_from(f'<{n}i', payload, 2)
        offset = 2 + 4 * n
        speeds = currents = None
        if has_speeds:
            speeds = struct.unpack_from(f'<{n}H', payload, offset)
            offset += 2 * n
        if has_currents:
            currents = struct.unpack_from(f'<{n}H', payload, offset)
        return cls(tuple(targets), speeds, currents)


@dataclass(frozen=True)
class SetGains(Message):
    """Position-loop gains of one motor (or ``ALL_MOTORS``); floats travel as f32."""

    TYPE: ClassVar[int] = SET_GAINS
    motor: int = ALL_MOTORS
    kp: float = DEFAULT_KP
    ki: float = DEFAULT_KI
    kd: float = DEFAULT_KD
    i_limit: float = DEFAULT_I_LIMIT

    def pack(self) -> bytes:
        return struct.pack('<Bffff', self.motor, self.kp, self.ki, self.kd, self.i_limit)

    @classmethod
    def unpack(cls, payload: bytes) -> 'SetGains':
        _check_len(payload, 17, cls.__name__)
        return cls(*struct.unpack('<Bffff', payload))


@dataclass(frozen=True)
class SetLimits(Message):
    """Travel (counts), speed (counts/s) and current (mA) limits of one motor or all."""

    TYPE: ClassVar[int] = SET_LIMITS
    motor: int = ALL_MOTORS
    min_pos: int = DEFAULT_MIN_POS
    max_pos: int = DEFAULT_MAX_POS
    max_speed: int = DEFAULT_MAX_SPEED
    max_current: int = DEFAULT_MAX_CURRENT

    def pack(self) -> bytes:
        return struct.pack('<BiiHH', self.motor, self.min_pos, self.max_pos, self.max_speed,
                           self.max_current)

    @classmethod
    def unpack(cls, payload: bytes) -> 'SetLimits':
        _check_len(payload, 13, cls.__name__)
        return cls(*struct.unpack('<BiiHH', payload))


@dataclass(frozen=True)
class SetWatchdog(Message):
    """Watchdog period in ms (20 ... 5000)."""

    TYPE: ClassVar[int] = SET_WATCHDOG
    watchdog_ms: int = DEFAULT_WATCHDOG_MS

    def pack(self) -> bytes:
        return struct.pack('<H', self.watchdog_ms)

    @classmethod
    def unpack(cls, payload: bytes) -> 'SetWatchdog':
        _check_len(payload, 2, cls.__name__)
        return cls(struct.unpack('<H', payload)[0])


@dataclass(frozen=True)
class Ack(Message):
    """Positive reply to ``acked_type``."""

    TYPE: ClassVar[int] = ACK
    acked_type: int = 0

    def pack(self) -> bytes:
        return bytes((self.acked_type,))

    @classmethod
    def unpack(cls, payload: bytes) -> 'Ack':
        _check_len(payload, 1, cls.__name__)
        return cls(payload[0])


@dataclass(frozen=True)
class Nack(Message):
    """Negative reply to ``rejected_type`` with a NACK reason."""

    TYPE: ClassVar[int] = NACK
    rejected_type: int = 0
    reason: int = 0

    def pack(self) -> bytes:
        return bytes((self.rejected_type, self.reason))

    @classmethod
    def unpack(cls, payload: bytes) -> 'Nack':
        _check_len(payload, 2, cls.__name__)
        return cls(payload[0], payload[1])

    @property
    def reason_name(self) -> str:
        """Name of the reason code."""
        return NACK_NAMES.get(self.reason, f'reason {self.reason}')


@dataclass(frozen=True)
class Hello(Message):
    """Board identity, sent after reset and in reply to HELLO_REQ."""

    TYPE: ClassVar[int] = HELLO
    protocol: int = PROTOCOL_VERSION
    fw_major: int = 0
    fw_minor: int = 0
    fw_patch: int = 0
    motor_count: int = 4
    counts_per_rev: int = 20
    loop_hz: int = 1000
    watchdog_ms: int = DEFAULT_WATCHDOG_MS

    def pack(self) -> bytes:
        return struct.pack('<BBBBBHHH', self.protocol, self.fw_major, self.fw_minor,
                           self.fw_patch, self.motor_count, self.counts_per_rev, self.loop_hz,
                           self.watchdog_ms)

    @classmethod
    def unpack(cls, payload: bytes) -> 'Hello':
        _check_len(payload, 11, cls.__name__)
        return cls(*struct.unpack('<BBBBBHHH', payload))

    @property
    def firmware_version(self) -> str:
        """``major.minor.patch``."""
        return f'{self.fw_major}.{self.fw_minor}.{self.fw_patch}'


@dataclass(frozen=True)
class MotorStatus:
    """One motor in a STATUS."""

    position: int = 0
    velocity: int = 0
    current_ma: int = 0
    faults: int = 0
    state: int = 0

    @property
    def enabled(self) -> bool:
        """H-bridge on."""
        return bool(self.state & STATE_ENABLED)

    @property
    def at_target(self) -> bool:
        """Within 2 counts of the target."""
        return bool(self.state & STATE_AT_TARGET)


_MOTOR_FMT = struct.Struct('<ihHBB')


@dataclass(frozen=True)
class Status(Message):
    """Board state: uptime, flags, error counter and one MotorStatus per motor."""

    TYPE: ClassVar[int] = STATUS
    uptime_ms: int = 0
    board_flags: int = 0
    rx_errors: int = 0
    motors: Tuple[MotorStatus, ...] = ()

    def pack(self) -> bytes:
        out = struct.pack('<IBBH', self.uptime_ms, self.board_flags, len(self.motors),
                          self.rx_errors)
        return out + b''.join(_MOTOR_FMT.pack(m.position, m.velocity, m.current_ma, m.faults,
                                              m.state) for m in self.motors)

    @classmethod
    def unpack(cls, payload: bytes) -> 'Status':
        if len(payload) < 8:
            raise DecodeError(NACK_BAD_LENGTH, 'Status: payload shorter than 8 B')
        uptime, flags, n, rx_errors = struct.unpack_from('<IBBH', payload)
        _check_len(payload, 8 + 10 * n, 'Status')
        motors = tuple(MotorStatus(*_MOTOR_FMT.unpack_from(payload, 8 + 10 * i))
                       for i in range(n))
        return cls(uptime, flags, rx_errors, motors)

    @property
    def watchdog_tripped(self) -> bool:
        """Board flag bit 0."""
        return bool(self.board_flags & BOARD_WATCHDOG_TRIPPED)

    @property
    def fault_latched(self) -> bool:
        """Board flag bit 1."""
        return bool(self.board_flags & BOARD_FAULT_LATCHED)


MESSAGE_CLASSES: Dict[int, Type[Message]] = {
    cls.TYPE: cls for cls in (HelloReq, SetTargets, Enable, Disable, Zero, SetGains, SetLimits,
                              GetStatus, ClearFaults, SetWatchdog, Ack, Hello, Status, Nack)
}
REQUEST_TYPES = frozenset(t for t in MESSAGE_CLASSES if t < 0x80)


def encode(msg: Message, seq: int) -> bytes:
    """Frame bytes of ``msg`` with sequence number ``seq``."""
    return encode_frame(msg.TYPE, seq, msg.pack())


def decode(frame: Frame) -> Message:
    """Decode a frame's payload; raises DecodeError (UNKNOWN_TYPE or BAD_LENGTH)."""
    cls = MESSAGE_CLASSES.get(frame.type)
    if cls is None:
        raise DecodeError(NACK_UNKNOWN_TYPE, f'unknown message type 0x{frame.type:02X}')
    return cls.unpack(frame.payload)


def frame_size(msg_type: int, motor_count: int, flags: int = 0) -> int:
    """Bytes on the wire of a frame of ``msg_type`` for a board with ``motor_count`` motors."""
    n = motor_count
    payload = {
        SET_TARGETS: 2 + 4 * n + 2 * n * (bool(flags & 1) + bool(flags & 2)),
        STATUS: 8 + 10 * n, HELLO: 11, ACK: 1, NACK: 2, ENABLE: 8, DISABLE: 8, ZERO: 8,
        CLEAR_FAULTS: 8, SET_GAINS: 17, SET_LIMITS: 13, SET_WATCHDOG: 2,
    }.get(msg_type, 0)
    return payload + FRAME_OVERHEAD
