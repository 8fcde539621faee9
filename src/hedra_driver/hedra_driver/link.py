"""
Serial link to a protocol v1 board over pyserial (plain Python, no rclpy).

:class:`SerialLink` owns the port.  Reads are split from writes:

- A reader thread (started by the handshake, joined when the port closes) owns every read:
  it parses the byte stream, matches each reply to its request by SEQ, keeps the newest
  STATUS (:attr:`SerialLink.last_status`) and records a fatal condition (read error, board
  reset, garbled or mismatched reply) for the owner to act on.  It never writes and never
  closes the port.
- The owner (one thread at a time: a ROS node's executor callbacks) writes.
  :meth:`SerialLink.send` writes one request and returns at once (split-phase: the reply is
  matched later by the reader; :meth:`SerialLink.take_completed` hands back the replies of
  sent requests, :meth:`SerialLink.check` expires unanswered ones and declares the link lost
  when nothing has answered for ``timeout · (retries + 1)``).  :meth:`SerialLink.request`
  writes and waits for the reply, at most ``timeout`` per attempt and ``retries`` extra
  attempts.  A NACK is returned, not raised.
- :meth:`SerialLink.poll` advances the connection: open the port (a failed open schedules
  the next attempt with exponential backoff), wait out the settle delay without blocking
  (boards that reset on DTR need ~2 s), then handshake (HELLO_REQ, protocol version check,
  GET_STATUS).  It returns True on the call that completes a handshake.

Every call is bounded in time.  The link is lost on silence, an I/O error or a board reset
(``uptime_ms`` going backwards or an unsolicited HELLO): loss closes the link and raises
:class:`LinkLost`; the next ``poll`` reconnects after the backoff.  Silence is nothing at all
from the board for ``timeout · (retries + 1)`` while a request waits, or no *valid* frame for
``garbled_timeout`` (bytes that fail their CRC show the board is alive, they do not answer).
A CRC error, a NACK or a reply that does not fit its request is not a loss: a blocking
:meth:`SerialLink.request` tries again whenever its reply is overdue, and raises
:class:`NoReply` (the link stays up) when every attempt within ``timeout · (retries + 1)``
went unanswered while the board was still heard.  State shared with the reader
thread is guarded by one lock.

The host numbers requests 1 ... 255 and skips 0 (the SEQ of the board's boot HELLO).
"""

from collections import deque, OrderedDict
import os
import select
import threading
import time
from typing import Callable, Deque, List, Optional, Tuple

from hedra_driver import protocol as p
import serial

DISCONNECTED = 'DISCONNECTED'
CONNECTING = 'CONNECTING'
CONNECTED = 'CONNECTED'

READ_TIMEOUT = 0.05  # the reader thread's read timeout, s (a stop also cancels the read)
READ_BATCH = 16  # a read shorter than this waits READ_NAP for the rest of the frame
READ_NAP = 0.0005  # s
HOST_STALL = 0.03  # s between two check() calls beyond which the host itself was stalled
REPLY_SLACK = 0.005  # s beyond the wire's round trip before a reply counts as overdue


def write_all(port, data: bytes, timeout: float) -> None:
    """
    Write every byte of ``data`` to ``port`` within ``timeout`` s, else raise a timeout.

    pyserial 3.5's ``Serial.write`` raises 'Write timeout' when its deadline has passed
    after an ``os.write`` that wrote every byte, i.e. whenever the writing thread was off
    the CPU that long: on a loaded host, a link lost for nothing. A port with a file
    descriptor is written here instead, so that a timeout means bytes were really left
    unwritten; other ports (test doubles) get their own ``write``.
    """
    try:
        fd = port.fileno()
    except (AttributeError, OSError, ValueError):
        port.write(data)
        return
    view = memoryview(data)
    deadline = time.monotonic() + timeout
    while True:
        try:
            view = view[os.write(fd, view):]
        except (BlockingIOError, InterruptedError):
            pass
        if not view:
            return
        left = deadline - time.monotonic()
        if left <= 0.0:
            raise serial.SerialTimeoutException(
                f'write timeout: {len(data) - len(view)} of {len(data)} bytes written')
        select.select([], [fd], [], left)


class LinkError(Exception):
    """Base class of link errors."""


class LinkLost(LinkError):
    """The link went down; :meth:`SerialLink.poll` reconnects."""


class ProtocolMismatch(LinkError):
    """The board speaks another protocol version (or claims more motors than it may)."""


class NoReply(LinkError):
    """A request got no usable reply in any attempt, though the board is still heard."""


class _Pending:
    """One request on the wire, waiting for its reply."""

    __slots__ = ('seq', 'msg', 'sent_at', 'waited', 'event', 'reply')

    def __init__(self, seq: int, msg: p.Message, waited: bool):
        self.seq = seq
        self.msg = msg
        self.sent_at = 0.0
        self.waited = waited  # a request() caller waits for it (and expires it itself)
        self.event = threading.Event()
        self.reply: Optional[p.Message] = None


class SerialLink:
    """Split-phase request/reply link with handshake, retries, reconnect and counters."""

    def __init__(self, port: str, baud: int = 115200, timeout: float = 0.04,
                 retries: int = 2, settle_delay: float = 0.0, backoff_initial: float = 0.1,
                 backoff_max: float = 2.0, protocol_version: int = p.PROTOCOL_VERSION,
                 garbled_timeout: float = 1.0,
                 serial_factory: Callable = serial.Serial,
                 clock: Callable[[], float] = time.monotonic):
        """
        Configure the link (nothing is opened yet: call :meth:`poll` or :meth:`connect`).

        :param timeout: seconds a reply may take (an attempt is repeated sooner once its
            reply is overdue, ``reply_due``).
        :param retries: the link is lost after ``timeout · (retries + 1)`` without a byte.
        :param settle_delay: seconds to wait after opening before the handshake.
        :param backoff_initial: first reconnect delay, doubled per failure up to
            ``backoff_max``.
        :param garbled_timeout: the link is lost after this many seconds with requests
            waiting and bytes arriving, but no valid frame among them.
        """
        self.port = port
        self.baud = int(baud)
        self.timeout = float(timeout)
        self.retries = int(retries)
        self.settle_delay = float(settle_delay)
        self.backoff_initial = float(backoff_initial)
        self.backoff_max = float(backoff_max)
        self.protocol_version = protocol_version
        self.garbled_timeout = max(float(garbled_timeout), self.timeout * (self.retries + 1))
        self.serial_factory = serial_factory
        self.clock = clock
        self.write_timeout = max(0.1, self.timeout)  # s for one frame to leave the host
        self.reply_due = self.timeout  # s after which a reply is overdue (set by the handshake)
        self.ser = None
        self.state = DISCONNECTED
        self.parser = p.FrameParser()
        self.hello: Optional[p.Hello] = None
        self.last_status: Optional[p.Status] = None
        self.last_error = ''
        self.refused = ''  # why the board was refused (protocol, motor count); '' if not
        self.backoff = self.backoff_initial
        self.next_attempt = 0.0
        self._settle_until = 0.0
        self._seq = 0
        self._ever_connected = False
        self._restarting = False  # the next handshake repeats a failed setup (restart())
        self.frames_sent = 0
        self.frames_received = 0
        self.timeouts = 0
        self.reconnects = 0
        self.nacks = 0
        self.board_resets = 0
        self.lost_count = 0
        self.bad_replies = 0  # valid frames that did not answer their request (retried)
        self.longest_silence = 0.0  # s, the longest wait seen with no byte from the board
        self._parser_errors_before = 0  # errors of the parsers of earlier connections
        self.on_write: Optional[Callable[[bytes, float], None]] = None  # for benchmarks
        # Shared with the reader thread, guarded by _lock.
        self._lock = threading.Lock()
        self._answered = threading.Condition(self._lock)  # notified on each completed send
        self._pending: 'OrderedDict[int, _Pending]' = OrderedDict()
        self._completed: Deque[Tuple[p.Message, p.Message]] = deque(maxlen=64)
        self._fault: Optional[str] = None
        self._unanswered_since: Optional[float] = None
        self._last_heard: Optional[float] = None  # when the last valid frame arrived
        self._last_bytes: Optional[float] = None  # when the last bytes of any kind arrived
        self._last_check: Optional[float] = None  # when the owner last called check()
        self._host_stalls: Deque[Tuple[float, float]] = deque(maxlen=32)  # (end, excess s)
        self._reader: Optional[threading.Thread] = None
        self._stop_reader_event = threading.Event()

    # ------------------------------------------------------------------ counters

    @property
    def crc_errors(self) -> int:
        """Frames dropped by the host's parsers for a bad CRC or length, this link's life."""
        return self._parser_errors_before + self.parser.errors

    @property
    def connected(self) -> bool:
        """Handshake done and no loss since."""
        return self.state == CONNECTED

    @property
    def in_flight(self) -> int:
        """Count the requests written whose reply has not arrived (nor expired)."""
        with self._lock:
            return len(self._pending)

    def awaiting(self) -> int:
        """
        Count the requests in flight whose reply is not overdue yet (written < reply_due ago).

        A request the line corrupted on its way gets no reply at all; it stays in flight
        (a late reply still matches) until ``timeout``, but it no longer holds back the next
        request: an owner that caps ``awaiting()`` rather than ``in_flight`` keeps asking at
        its own pace on a noisy line, so the board is heard within the silence bound.
        """
        now = self.clock()
        with self._lock:
            return sum(1 for e in self._pending.values() if now - e.sent_at < self.reply_due)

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
                self.ser = self.serial_factory(self.port, self.baud, timeout=READ_TIMEOUT,
                                               write_timeout=self.write_timeout)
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
                self.refused = str(exc)
                self._failed(str(exc))
                return False
            except LinkError as exc:
                self._failed(f'handshake with {self.port} failed: {exc}')
                return False
            self.state = CONNECTED
            self.backoff = self.backoff_initial
            if self._ever_connected and not self._restarting:
                self.reconnects += 1
            self._restarting = False
            self._ever_connected = True
            self.last_error = ''
            self.refused = ''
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
            if now >= deadline or self.refused:
                return False
            wake = self.next_attempt if self.state == DISCONNECTED else self._settle_until
            time.sleep(max(0.001, min(deadline, wake) - now))

    def _handshake(self) -> None:
        self._stop_reader()
        self._parser_errors_before += self.parser.errors
        self.parser = p.FrameParser()
        try:
            self.ser.reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(str(exc)) from exc
        with self._lock:
            self._fault = None
            self._pending.clear()
            self._completed.clear()
            self._unanswered_since = None
            self._last_heard = None
            self._last_bytes = None
            self.last_status = None
        self._start_reader()
        self.reply_due = self.timeout  # until the HELLO says how long the frames are
        hello = self._transact(p.HelloReq())
        if not isinstance(hello, p.Hello):
            raise LinkLost(f'expected HELLO, got {hello}')
        if hello.protocol != self.protocol_version:
            raise ProtocolMismatch(
                f'board on {self.port} speaks protocol version {hello.protocol}, '
                f'this driver needs {self.protocol_version}; refusing it')
        if not 1 <= hello.motor_count <= p.MAX_MOTORS:
            raise ProtocolMismatch(
                f'board on {self.port} claims {hello.motor_count} motors (protocol v1 allows '
                f'1 ... {p.MAX_MOTORS}); refusing it')
        self.hello = hello
        # The longest frame this board may send: its STATUS (PROTOCOL.md bounds it anyway).
        self.parser.max_payload = min(p.MAX_PAYLOAD, max(11, 8 + 10 * hello.motor_count))
        self.reply_due = min(self.timeout, self.round_trip(hello) + REPLY_SLACK)
        status = self._transact(p.GetStatus())
        if not isinstance(status, p.Status):
            raise LinkLost(f'expected STATUS, got {status}')

    def round_trip(self, hello: p.Hello) -> float:
        """Seconds from writing the longest request to reading its STATUS, on the wire."""
        n = hello.motor_count
        wire = p.frame_size(p.SET_TARGETS, n, p.TARGETS_SPEEDS | p.TARGETS_CURRENTS) + \
            p.frame_size(p.STATUS, n)
        return wire * 10.0 / self.baud + 1.0 / max(1, hello.loop_hz)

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

    def restart(self, why: str) -> None:
        """Close the port for a new handshake after the backoff (neither loss nor reconnect)."""
        self._failed(why)
        self._restarting = True

    def close(self) -> None:
        """Close the port and stay disconnected until the next poll."""
        self._close_port()
        self.state = DISCONNECTED
        self.refused = ''
        self.next_attempt = 0.0
        self.backoff = self.backoff_initial

    def _close_port(self) -> None:
        self._stop_reader()
        if self.ser is not None:
            try:
                self.ser.close()
            except (serial.SerialException, OSError):
                pass
        self.ser = None
        with self._lock:
            for entry in self._pending.values():
                entry.event.set()
            self._pending.clear()
            self._unanswered_since = None

    # ------------------------------------------------------------------ reader thread

    def _start_reader(self) -> None:
        self._stop_reader_event = threading.Event()
        self._reader = threading.Thread(
            target=self._read_loop, args=(self.ser, self._stop_reader_event),
            name=f'hedra-link-reader {self.port}', daemon=True)
        self._reader.start()

    def _stop_reader(self) -> None:
        reader = self._reader
        if reader is None:
            return
        self._stop_reader_event.set()
        cancel = getattr(self.ser, 'cancel_read', None)
        if cancel is not None:
            try:
                cancel()
            except (serial.SerialException, OSError, AttributeError, TypeError):
                pass
        if reader is not threading.current_thread():
            reader.join(timeout=2.0)
        self._reader = None

    def _read_loop(self, ser, stop: threading.Event) -> None:
        """Reader thread: read, parse and dispatch until stopped or the port fails."""
        while not stop.is_set():
            try:
                data = ser.read(max(1, ser.in_waiting))
                if data and len(data) < READ_BATCH and not stop.is_set():
                    # At the line's pace a read returns a byte or two: without a pause this
                    # thread would wake (and take the GIL) for every byte, starving the
                    # executor and any board simulated in this process. A short nap lets
                    # the rest of the frame arrive (a few bytes at 115200 baud).
                    stop.wait(READ_NAP)
                    if ser.in_waiting:
                        data += ser.read(ser.in_waiting)
            except Exception as exc:  # noqa: B902 - any failure of the port is a link loss
                if not stop.is_set():
                    self._set_fault(f'read failed: {exc}')
                return
            if not data or stop.is_set():
                continue
            now = self.clock()
            with self._lock:
                self._last_bytes = now
                if self._fault is not None:
                    continue  # the owner closes the link; ignore what still arrives
                try:
                    errors = self.parser.errors
                    for frame in self.parser.feed(data):
                        self.frames_received += 1
                        self._last_heard = now
                        self._dispatch(frame, now)
                        if self._fault is not None:
                            break
                    if self.parser.errors > errors:
                        self._garbled_reply_locked()
                except Exception as exc:  # noqa: B902 - a bad frame must not end the thread
                    self._set_fault_locked(f'reader failed on a frame: '
                                           f'{type(exc).__name__}: {exc}')

    def _garbled_reply_locked(self) -> None:
        """
        Give up the oldest request: a frame failed its CRC, most likely its reply.

        The board answers in order, so that request is given up at once (a waiting caller
        tries again) instead of ``timeout`` later: on a noisy line the requests keep flowing.
        """
        if not self._pending:
            return
        seq = next(iter(self._pending))
        entry = self._pending.pop(seq)
        self.timeouts += 1
        entry.event.set()

    def _set_fault(self, why: str) -> None:
        with self._lock:
            self._set_fault_locked(why)

    def _set_fault_locked(self, why: str) -> None:
        if self._fault is None:
            self._fault = why
        for entry in self._pending.values():
            entry.event.set()
        self._answered.notify_all()

    def _dispatch(self, frame: p.Frame, now: float) -> None:
        """Match one received frame to its request (called with the lock held)."""
        entry = self._pending.get(frame.seq)
        if frame.type == p.HELLO and (entry is None or entry.msg.TYPE != p.HELLO_REQ):
            if any(e.msg.TYPE == p.HELLO_REQ for e in self._pending.values()):
                return  # the boot HELLO of a board reset by opening the port
            self.board_resets += 1
            self._set_fault_locked('board reset (unsolicited HELLO)')
            return
        if entry is None:
            return  # a late reply to an expired request or an earlier attempt
        # The board answers in order: requests sent before this one lost their replies.
        for seq in list(self._pending):
            if seq == frame.seq:
                break
            older = self._pending.pop(seq)
            self.timeouts += 1
            older.event.set()
        del self._pending[frame.seq]
        req_type = entry.msg.TYPE
        try:
            reply = p.decode(frame)
        except p.DecodeError:
            reply = None
        if reply is None or not self._fits(req_type, reply):
            # Not an answer to this request (a corrupted frame that passed its CRC, or a
            # board bug): the request goes unanswered, a waiting caller tries again.
            self.bad_replies += 1
            entry.event.set()
            return
        if isinstance(reply, p.Nack):
            self.nacks += 1
        elif isinstance(reply, p.Status):
            if self.hello is not None and len(reply.motors) != self.hello.motor_count:
                self.bad_replies += 1  # HELLO said otherwise: not this board's answer
                entry.event.set()
                return
            why = self._status_problem(reply)
            if why:
                self._set_fault_locked(why)
                return
            self.last_status = reply
        self._unanswered_since = next(iter(self._pending.values())).sent_at \
            if self._pending else None
        entry.reply = reply
        if not entry.waited:
            self._completed.append((entry.msg, reply))
            self._answered.notify_all()
        entry.event.set()

    @staticmethod
    def _fits(req_type: int, reply: p.Message) -> bool:
        """Whether ``reply`` can answer a request of ``req_type`` (PROTOCOL.md's table)."""
        if isinstance(reply, p.Nack):
            return reply.rejected_type == req_type
        if isinstance(reply, p.Ack):
            return reply.acked_type == req_type and req_type not in (
                p.HELLO_REQ, p.GET_STATUS, p.SET_TARGETS)
        if isinstance(reply, p.Status):
            return req_type in (p.GET_STATUS, p.SET_TARGETS)
        if isinstance(reply, p.Hello):
            return req_type == p.HELLO_REQ
        return False

    def _status_problem(self, status: p.Status) -> str:
        last = self.last_status
        if last is not None and status.uptime_ms < last.uptime_ms and \
                last.uptime_ms - status.uptime_ms < 0x80000000:
            self.board_resets += 1
            self.last_status = None
            return f'board reset (uptime {last.uptime_ms} -> {status.uptime_ms} ms)'
        return ''

    # ------------------------------------------------------------------ requests

    def send(self, msg: p.Message) -> int:
        """Write ``msg`` without waiting for its reply; return its SEQ; raises LinkLost."""
        self.check()
        try:
            entry = self._write(msg, waited=False)
        except LinkLost as exc:
            self.lose(str(exc))
            raise
        return entry.seq

    def check(self) -> None:
        """Expire unanswered sent requests; raise LinkLost (and close) if the link is lost."""
        if self.state != CONNECTED:
            raise LinkLost(f'not connected ({self.last_error or self.state})')
        now = self.clock()
        if self._last_check is not None and now - self._last_check > HOST_STALL:
            # The owner did not run for a while (a loaded host): the board cannot be blamed
            # for that time, its replies may not even have been read.
            self._host_stalls.append((now, now - self._last_check - HOST_STALL))
        self._last_check = now
        with self._lock:
            why = self._fault
            for seq in [s for s, e in self._pending.items()
                        if not e.waited and now - e.sent_at > self.timeout]:
                del self._pending[seq]
                self.timeouts += 1
            if why is None:
                why = self._silence_locked(now)
        if why is not None and self._fault is None and self._unread():
            why = None  # bytes wait in the port: the reader thread is late, the board is not
        if why is not None:
            self.lose(why)
            raise LinkLost(why)

    def _silence_locked(self, now: float) -> Optional[str]:
        """Why the board counts as silent at ``now`` (None if it does not); lock held."""
        waiting = self._unanswered_since
        if waiting is None:
            return None  # nothing asked, nothing due
        # A board that still answers, late (replies to requests already counted as timed
        # out), is slow, not lost: silence counts from its last frame, or its last bytes.
        quiet = max(waiting, self._last_bytes or waiting)
        silent = now - quiet - self._stalled_since(quiet)
        self.longest_silence = max(self.longest_silence, silent)
        if silent > self.timeout * (self.retries + 1):
            return f'no reply for {silent * 1000:.0f} ms'
        garbled = max(waiting, self._last_heard or waiting)
        if now - garbled - self._stalled_since(garbled) > self.garbled_timeout:
            return f'no valid frame for {(now - garbled) * 1000:.0f} ms ' \
                   f'({self.crc_errors} CRC errors so far)'
        return None

    def _stalled_since(self, since: float) -> float:
        """Seconds the owner stalled (beyond HOST_STALL per gap) in gaps ending after since."""
        return sum(excess for end, excess in self._host_stalls if end > since)

    def _unread(self) -> bool:
        """Whether bytes wait in the port that the reader thread has not read yet."""
        try:
            return bool(self.ser is not None and self.ser.in_waiting)
        except (serial.SerialException, OSError, AttributeError, TypeError, ValueError):
            return False

    def take_completed(self) -> List[Tuple[p.Message, p.Message]]:
        """Return (and forget) the (request, reply) pairs of :meth:`send` answered since."""
        with self._lock:
            done = list(self._completed)
            self._completed.clear()
        return done

    def wait_completed(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s until a sent request has been answered; True if one has."""
        with self._answered:
            if not self._completed and self._fault is None:
                self._answered.wait(timeout)
            return bool(self._completed)

    def request(self, msg: p.Message) -> p.Message:
        """
        Send ``msg``, return its reply (ACK/NACK/STATUS/HELLO).

        :raises LinkLost: the link is lost (and closed).
        :raises NoReply: no attempt got an answer, but the board is not silent: the link
            stays up.
        """
        if self.state != CONNECTED:
            raise LinkLost(f'not connected ({self.last_error or self.state})')
        try:
            return self._transact(msg)
        except LinkLost as exc:
            self.lose(str(exc))
            raise

    def _next_seq(self) -> int:
        self._seq = self._seq % 255 + 1
        return self._seq

    def _write(self, msg: p.Message, waited: bool) -> _Pending:
        """Register and write one request (the reply may arrive before this returns)."""
        payload = msg.pack()
        with self._lock:
            if self._fault is not None:
                raise LinkLost(self._fault)
            seq = self._next_seq()
            stale = self._pending.pop(seq, None)
            if stale is not None:
                stale.event.set()
            entry = _Pending(seq, msg, waited)
            entry.sent_at = self.clock()
            if self._unanswered_since is None:
                self._unanswered_since = entry.sent_at
            self._pending[seq] = entry
        wire = p.encode_frame(msg.TYPE, seq, payload)
        try:
            write_all(self.ser, wire, self.write_timeout)
        except (serial.SerialException, OSError, AttributeError) as exc:
            raise LinkLost(f'write failed: {exc}') from exc
        if self.on_write is not None:
            self.on_write(wire, self.clock())
        self.frames_sent += 1
        return entry

    def _transact(self, msg: p.Message) -> p.Message:
        """
        Write ``msg`` and wait for its reply, with retries (raises LinkLost).

        For ``timeout · (retries + 1)`` in all, a new attempt whenever the last one's reply
        is overdue (``reply_due``, at most ``timeout``): a request the line corrupted on its
        way gets no reply at all, and waiting out ``timeout`` for each would leave the
        board silent for the whole bound.  A reply to any attempt answers.
        """
        window = self.timeout * (self.retries + 1)
        start = self.clock()
        entries: List[_Pending] = []
        answered = False
        try:
            while True:
                entry = self._write(msg, waited=True)
                entries.append(entry)
                left = start + window - self.clock()
                entry.event.wait(max(0.0, min(self.reply_due, left)))
                with self._lock:
                    if self._fault is not None:
                        raise LinkLost(self._fault)
                    for e in entries:
                        if e.reply is not None:
                            answered = True
                            return e.reply
                if self.clock() - start >= window:
                    break
        finally:
            with self._lock:
                for e in entries:
                    if self._pending.get(e.seq) is e:
                        del self._pending[e.seq]  # its late reply is ignored
                        if not answered:
                            self.timeouts += 1
        why = f'no reply to {p.TYPE_NAMES.get(msg.TYPE)} after {len(entries)} attempts ' \
              f'in {window * 1000:.0f} ms'
        with self._lock:
            heard = self._last_bytes is not None and \
                self.clock() - self._last_bytes <= self.timeout * (self.retries + 1)
        if heard:
            raise NoReply(why + ' (the board is heard: the line is noisy)')
        raise LinkLost(why)
