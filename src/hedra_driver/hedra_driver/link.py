"""
Serial link to a protocol v1 board over pyserial (plain Python, no rclpy).

:class:`SerialLink` owns the port.  Every call is bounded in time so that a ROS node can
call it from executor timers:

- :meth:`SerialLink.poll` advances the connection: open the port (a failed open schedules
  the next attempt with exponential backoff), wait out the settle delay without blocking
  (boards that reset on DTR need ~2 s), then handshake (HELLO_REQ, protocol version check,
  GET_STATUS).  It returns True on the call that completes a handshake.
- :meth:`SerialLink.request` sends one request and waits for the reply with the same SEQ,
  at most ``timeout`` per attempt and ``retries`` extra attempts.  A request that gets no
  reply after its retries, an I/O error, a board reset (``uptime_ms`` going backwards or an
  unsolicited HELLO) or a garbled reply closes the link and raises :class:`LinkLost`; the
  next ``poll`` reconnects after the backoff.  A NACK is returned, not raised.

The host numbers requests 1 ... 255 and skips 0 (the SEQ of the board's boot HELLO).
"""

import time
from typing import Callable, Optional

from hedra_driver import protocol as p
import serial

DISCONNECTED = 'DISCONNECTED'
CONNECTING = 'CONNECTING'
CONNECTED = 'CONNECTED'


class LinkError(Exception):
    """Base class of link errors."""


class LinkLost(LinkError):
    """The link went down; :meth:`SerialLink.poll` reconnects."""


class ProtocolMismatch(LinkError):
    """The board speaks another protocol version."""


class SerialLink:
    """Request/reply link with handshake, retries, timeouts, reconnect and counters."""

    def __init__(self, port: str, baud: int = 115200, timeout: float = 0.04,
                 retries: int = 2, settle_delay: float = 0.0, backoff_initial: float = 0.1,
                 backoff_max: float = 2.0, protocol_version: int = p.PROTOCOL_VERSION,
                 serial_factory: Callable = serial.Serial,
                 clock: Callable[[], float] = time.monotonic):
        """
        Configure the link (nothing is opened yet: call :meth:`poll` or :meth:`connect`).

        :param timeout: seconds to wait for one reply (per attempt).
        :param retries: extra attempts after the first before the link is declared lost.
        :param settle_delay: seconds to wait after opening before the handshake.
        :param backoff_initial: first reconnect delay, doubled per failure up to
            ``backoff_max``.
        """
        self.port = port
        self.baud = int(baud)
        self.timeout = float(timeout)
        self.retries = int(retries)
        self.settle_delay = float(settle_delay)
        self.backoff_initial = float(backoff_initial)
        self.backoff_max = float(backoff_max)
        self.protocol_version = protocol_version
        self.serial_factory = serial_factory
        self.clock = clock
        self.ser = None
        self.state = DISCONNECTED
        self.parser = p.FrameParser()
        self.hello: Optional[p.Hello] = None
        self.last_status: Optional[p.Status] = None
        self.last_error = ''
        self.backoff = self.backoff_initial
        self.next_attempt = 0.0
        self._settle_until = 0.0
        self._seq = 0
        self._ever_connected = False
        self.frames_sent = 0
        self.frames_received = 0
        self.timeouts = 0
        self.reconnects = 0
        self.nacks = 0
        self.board_resets = 0
        self.lost_count = 0
        self.on_write: Optional[Callable[[bytes, float], None]] = None  # for benchmarks

    # ------------------------------------------------------------------ counters

    @property
    def crc_errors(self) -> int:
        """Frames dropped by the host's parser for a bad CRC or bad length."""
        return self.parser.errors

    @property
    def connected(self) -> bool:
        """Handshake done and no loss since."""
        return self.state == CONNECTED

    # ------------------------------------------------------------------ connection

    def poll(self) -> bool:
        """Advance the connection state; return True when a handshake has just completed."""
        now = self.clock()
        if self.state == CONNECTED:
            return False
        if self.state == DISCONNECTED:
            if now < self.next_attempt:
                return False
            try:
                self.ser = self.serial_factory(self.port, self.baud, timeout=self.timeout,
                                               write_timeout=max(0.1, self.timeout))
            except (serial.SerialException, OSError, ValueError) as exc:
                self._failed(f'cannot open {self.port}: {exc}')
                return False
            self.state = CONNECTING
            self._settle_until = now + self.settle_delay
        if self.state == CONNECTING:
            if now < self._settle_until:
                return False
            try:
                self._handshake()
            except ProtocolMismatch as exc:
                self._failed(str(exc))
                return False
            except LinkError as exc:
                self._failed(f'handshake with {self.port} failed: {exc}')
                return False
            self.state = CONNECTED
            self.backoff = self.backoff_initial
            if self._ever_connected:
                self.reconnects += 1
            self._ever_connected = True
            self.last_error = ''
            return True
        return False

    def connect(self, timeout: float) -> bool:
        """Poll until connected or ``timeout`` s have passed (blocking, for configure)."""
        deadline = self.clock() + timeout
        self.next_attempt = 0.0
        while True:
            if self.poll() or self.connected:
                return True
            now = self.clock()
            if now >= deadline:
                return False
            wake = self.next_attempt if self.state == DISCONNECTED else self._settle_until
            time.sleep(max(0.001, min(deadline, wake) - now))

    def _handshake(self) -> None:
        self.parser = p.FrameParser()
        try:
            self.ser.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(str(exc)) from exc
        hello = self._exchange(p.HelloReq(), expect_hello=True)
        if not isinstance(hello, p.Hello):
            raise LinkLost(f'expected HELLO, got {hello}')
        if hello.protocol != self.protocol_version:
            raise ProtocolMismatch(
                f'board on {self.port} speaks protocol version {hello.protocol}, '
                f'this driver needs {self.protocol_version}; refusing it')
        self.hello = hello
        self.parser.max_payload = max(11, 8 + 10 * hello.motor_count)
        self.last_status = None
        status = self._exchange(p.GetStatus())
        if not isinstance(status, p.Status):
            raise LinkLost(f'expected STATUS, got {status}')
        self._check_status(status)

    def _failed(self, why: str) -> None:
        self._close_port()
        self.state = DISCONNECTED
        self.last_error = why
        self.next_attempt = self.clock() + self.backoff
        self.backoff = min(self.backoff_max, self.backoff * 2.0)

    def lose(self, why: str) -> None:
        """Declare the link lost (closes the port; the next poll reconnects after backoff)."""
        was = self.state
        self._failed(why)
        if was == CONNECTED:
            self.lost_count += 1

    def close(self) -> None:
        """Close the port and stay disconnected until the next poll."""
        self._close_port()
        self.state = DISCONNECTED
        self.next_attempt = 0.0
        self.backoff = self.backoff_initial

    def _close_port(self) -> None:
        if self.ser is not None:
            try:
                self.ser.close()
            except (serial.SerialException, OSError):
                pass
        self.ser = None

    # ------------------------------------------------------------------ requests

    def request(self, msg: p.Message) -> p.Message:
        """Send ``msg``, return its reply (ACK/NACK/STATUS/HELLO); raises LinkLost."""
        if self.state != CONNECTED:
            raise LinkLost(f'not connected ({self.last_error or self.state})')
        try:
            reply = self._exchange(msg, expect_hello=msg.TYPE == p.HELLO_REQ)
        except LinkLost as exc:
            self.lose(str(exc))
            raise
        if isinstance(reply, p.Status):
            try:
                self._check_status(reply)
            except LinkLost as exc:
                self.lose(str(exc))
                raise
        return reply

    def _next_seq(self) -> int:
        self._seq = self._seq % 255 + 1
        return self._seq

    def _check_status(self, status: p.Status) -> None:
        last = self.last_status
        if last is not None and status.uptime_ms < last.uptime_ms and \
                last.uptime_ms - status.uptime_ms < 0x80000000:
            self.board_resets += 1
            self.last_status = None
            raise LinkLost(f'board reset (uptime {last.uptime_ms} -> {status.uptime_ms} ms)')
        if self.hello is not None and len(status.motors) != self.hello.motor_count:
            raise LinkLost(f'STATUS with {len(status.motors)} motors, HELLO said '
                           f'{self.hello.motor_count}')
        self.last_status = status

    def _exchange(self, msg: p.Message, expect_hello: bool = False) -> p.Message:
        payload = msg.pack()
        for _attempt in range(self.retries + 1):
            seq = self._next_seq()
            wire = p.encode_frame(msg.TYPE, seq, payload)
            try:
                self.ser.write(wire)
                if self.on_write is not None:
                    self.on_write(wire, self.clock())
            except (serial.SerialException, OSError) as exc:
                raise LinkLost(f'write failed: {exc}') from exc
            self.frames_sent += 1
            reply = self._await(seq, msg.TYPE, expect_hello)
            if reply is not None:
                return reply
            self.timeouts += 1
        raise LinkLost(f'no reply to {p.TYPE_NAMES.get(msg.TYPE)} after '
                       f'{self.retries + 1} attempts of {self.timeout * 1000:.0f} ms')

    def _await(self, seq: int, req_type: int, expect_hello: bool) -> Optional[p.Message]:
        deadline = self.clock() + self.timeout
        ser = self.ser
        while True:
            remaining = deadline - self.clock()
            if remaining <= 0:
                return None
            try:
                # Changing pyserial's timeout reconfigures the port (tcsetattr): only
                # shorten it near the deadline.
                if ser.timeout is None or remaining < ser.timeout - 0.001:
                    ser.timeout = remaining
                elif ser.timeout < self.timeout * 0.5 and remaining > self.timeout * 0.9:
                    ser.timeout = self.timeout
                data = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError, TypeError) as exc:
                raise LinkLost(f'read failed: {exc}') from exc
            for frame in self.parser.feed(data):
                self.frames_received += 1
                if frame.type == p.HELLO and not expect_hello:
                    self.board_resets += 1
                    raise LinkLost('board reset (unsolicited HELLO)')
                if frame.seq != seq:
                    continue  # a late reply to an earlier attempt
                try:
                    reply = p.decode(frame)
                except p.DecodeError as exc:
                    raise LinkLost(f'undecodable reply: {exc}') from exc
                if isinstance(reply, p.Nack):
                    self.nacks += 1
                    if reply.rejected_type != req_type:
                        raise LinkLost(f'NACK for type {reply.rejected_type}, sent {req_type}')
                elif isinstance(reply, p.Ack) and reply.acked_type != req_type:
                    raise LinkLost(f'ACK for type {reply.acked_type}, sent {req_type}')
                return reply
