"""
Mock motor board on a pseudo-terminal: protocol v1 at a paced baud rate, scriptable faults.

In-process use (tests, a simulated robot)::

    board = MockBoard(plants=[DCMotorPlant() for _ in range(4)], baud=115200,
                      link='/tmp/hedra_board')
    board.start()              # opens the pty, sends the boot HELLO, runs a thread
    ...  board.path / board.link is the device to open with pyserial
    board.stall(1); board.driver_fault(0); board.reboot(); board.hangup(1.0)
    board.stop()

``MockBoard(fd=master_fd)`` serves an already open pty master instead of opening one.
The board logic itself (:class:`hedra_driver.board.BoardLogic`) has no I/O and can be
reused on its own.

Executable ``hedra-mock-board``: prints ``PTY <path>`` as its first line (flushed), then
serves until stdin closes, SIGTERM, or its parent process dies.  Faults are given as flags
(``--help``) or as lines on stdin, e.g. ``stall 1``, ``unstall 1``, ``driver-fault 0``,
``driver-ok 0``, ``drop 0.05``, ``corrupt 0.01``, ``garble 8`` (the next 8 frames from the
host fail their CRC), ``delay 30`` (ms), ``hangup 1.5`` (s,
closes the pty and opens a new one, re-pointing ``--link``), ``silence 1.5`` (s, keeps the
port but answers nothing), ``reboot``, ``protocol 2``, ``load 2 0.5``, ``glitch 0 500``.
Each time a pty is (re)opened a ``PTY <path>`` line is printed.
"""

import argparse
import os
import random
import select
import signal
import sys
import termios
import threading
import time
import tty
from typing import Callable, List, Optional, Sequence

from hedra_common.text import help_text
from hedra_driver import protocol as p
from hedra_driver.board import BoardLogic
from hedra_driver.plant import DCMotorPlant


class MockBoard:
    """A protocol v1 board served on a pty master by a background thread."""

    def __init__(self, plants: Optional[Sequence] = None, motors: int = 4, baud: int = 115200,
                 link: Optional[str] = None, fd: Optional[int] = None,
                 counts_per_rev: int = 20, loop_hz: int = 1000, firmware=(0, 1, 0),
                 protocol_version: int = p.PROTOCOL_VERSION, seed: int = 0,
                 tick_hook: Optional[Callable[[float], None]] = None,
                 on_pty: Optional[Callable[[str], None]] = None,
                 clock: Callable[[], float] = time.monotonic):
        """
        Create the board (not yet serving: call :meth:`start`).

        :param plants: one plant per motor (default: ``motors`` DCMotorPlant objects).
        :param baud: bytes are paced at 10 bits per byte at this rate, both directions.
        :param link: optional symlink kept pointing at the current pty.
        :param fd: serve this pty master fd instead of opening a pty (no hangup then).
        :param tick_hook: passed to BoardLogic, called once per loop period.
        :param on_pty: called with the slave path each time a pty is opened.
        """
        if plants is None:
            plants = [DCMotorPlant() for _ in range(motors)]
        self.clock = clock
        self.logic = BoardLogic(plants, counts_per_rev=counts_per_rev, loop_hz=loop_hz,
                                firmware=firmware, protocol_version=protocol_version,
                                now=clock(), tick_hook=tick_hook)
        self.plants = self.logic.plants
        self.baud = int(baud)
        self.byte_time = 10.0 / self.baud
        self.link = link
        self.on_pty = on_pty
        self._given_fd = fd
        self.master: Optional[int] = None
        self._slave: Optional[int] = None
        self.path: Optional[str] = None
        # One generator per direction, so that which bytes of each stream are dropped or
        # corrupted depends on the seed and the byte's place in its stream only, not on how
        # the two directions interleave in time: a seeded noisy line is the same line.
        self.rng = random.Random(2 * seed)  # host -> board
        self.tx_rng = random.Random(2 * seed + 1)  # board -> host
        self.drop_rate = 0.0
        self.corrupt_rate = 0.0
        self.reply_delay = 0.0
        self._lock = threading.RLock()
        self._thread: Optional[threading.Thread] = None
        self._running = False
        self._parser = p.FrameParser(self._max_request())
        self._rx_queue: List = []  # (time the last byte has arrived, bytes)
        self._tx_queue: List = []  # (time the last byte has left, bytes)
        self._rx_line = 0.0
        self._tx_line = 0.0
        self._last_byte = 0.0
        self._silent_until = 0.0
        self._garble = 0  # the next frames from the host to fail their CRC
        self._reopen_at: Optional[float] = None
        self._last_service = 0.0
        self._reboot_on_reopen = True
        self.frames_received = 0
        self.frames_sent = 0
        self.requests: List[p.Frame] = []  # every valid frame received (for tests)
        self.keep_requests = False

    def _max_request(self) -> int:
        return 2 + 8 * self.logic.n

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> 'MockBoard':
        """Open the pty (unless given an fd), send the boot HELLO and start serving."""
        with self._lock:
            if self._given_fd is not None:
                self.master = self._given_fd
                os.set_blocking(self.master, False)
            else:
                self._open_pty()
            self._queue_tx(self.logic.reset(self.clock()))
        self._running = True
        self._thread = threading.Thread(target=self._run, name='mock-board', daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the pty (the given fd is left open)."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._lock:
            self._close_pty()

    def __enter__(self):
        """Start on entering a ``with`` block."""
        return self.start()

    def __exit__(self, *exc):
        """Stop on leaving it."""
        self.stop()

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave, termios.TCSANOW)
        attrs = termios.tcgetattr(slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        os.set_blocking(master, False)
        self.master, self._slave = master, slave
        self.path = os.ttyname(slave)
        if self.link:
            tmp = f'{self.link}.tmp{os.getpid()}'
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            os.symlink(self.path, tmp)
            os.replace(tmp, self.link)
        if self.on_pty:
            self.on_pty(self.path)

    def _close_pty(self) -> None:
        if self._given_fd is not None:
            self.master = None
            return
        if self.link:
            try:
                if os.path.islink(self.link) and os.readlink(self.link) == self.path:
                    os.unlink(self.link)
            except OSError:
                pass
        for fd in (self.master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self._slave = None

    # ------------------------------------------------------------------ faults (API)

    def stall(self, motor: int, on: bool = True) -> None:
        """Block (or free) a motor's shaft."""
        with self._lock:
            self.plants[motor].stalled = on

    def driver_fault(self, motor: int, on: bool = True) -> None:
        """Assert (or release) the MC33926 status flag of a motor."""
        with self._lock:
            self.plants[motor].driver_fault = on

    def set_load(self, motor: int, load: float) -> None:
        """Constant load on a motor, as a fraction of its stall torque."""
        with self._lock:
            self.plants[motor].external_load = load

    def encoder_glitch(self, motor: int, counts: int) -> None:
        """Make a motor's encoder counter jump by ``counts`` at the next loop."""
        with self._lock:
            self.logic.motors[motor].encoder_glitch = int(counts)

    def set_byte_faults(self, drop: float = 0.0, corrupt: float = 0.0) -> None:
        """Drop / corrupt (flip one bit of) this fraction of bytes, both directions."""
        with self._lock:
            self.drop_rate, self.corrupt_rate = float(drop), float(corrupt)

    def garble_requests(self, count: int) -> None:
        """Make the next ``count`` frames from the host fail their CRC (none is answered)."""
        with self._lock:
            self._garble = max(0, int(count))

    def set_reply_delay(self, seconds: float) -> None:
        """Hold every reply this long before sending it."""
        with self._lock:
            self.reply_delay = max(0.0, float(seconds))

    def set_protocol_version(self, version: int) -> None:
        """Report this protocol version in HELLO (takes effect at the next HELLO)."""
        with self._lock:
            self.logic.protocol_version = int(version)

    def silence(self, seconds: float) -> None:
        """Keep the port open but ignore every byte and send nothing for ``seconds``."""
        with self._lock:
            self._silent_until = self.clock() + seconds
            self._tx_queue.clear()
            self._rx_queue.clear()

    def hangup(self, seconds: float, reboot: bool = True) -> None:
        """Close the pty (the host sees the device vanish), reopen after ``seconds``."""
        with self._lock:
            if self._given_fd is not None:
                raise RuntimeError('hangup needs a pty the board opened itself')
            self._close_pty()
            self._tx_queue.clear()
            self._rx_queue.clear()
            self._parser.reset()
            self._reopen_at = self.clock() + seconds
            self._reboot_on_reopen = reboot

    def reboot(self) -> None:
        """Reset as a DTR pulse does: uptime restarts, motors off, positions 0, HELLO sent."""
        with self._lock:
            self._parser.reset()
            self._rx_queue.clear()
            self._tx_queue.clear()
            self._queue_tx(self.logic.reset(self.clock()))

    def status(self) -> p.Status:
        """Return the board's STATUS now (for tests)."""
        with self._lock:
            now = self.clock()
            self.logic.advance(now)
            return self.logic.status(now)

    # ------------------------------------------------------------------ serving

    def _queue_tx(self, data: bytes, at: Optional[float] = None) -> None:
        now = self.clock() if at is None else max(at, self.clock())
        start = max(now + self.reply_delay, self._tx_line)
        self._tx_line = start + len(data) * self.byte_time
        self._tx_queue.append((self._tx_line, data))

    def _mangle(self, data: bytes, rng: random.Random) -> bytes:
        if not self.drop_rate and not self.corrupt_rate:
            return data
        out = bytearray()
        for b in data:
            r = rng.random()
            if r < self.drop_rate:
                continue
            if r < self.drop_rate + self.corrupt_rate:
                b ^= 1 << rng.randrange(8)
            out.append(b)
        return bytes(out)

    def _run(self) -> None:
        while self._running:
            with self._lock:
                timeout = self._service()
            try:
                fds = [self.master] if self.master is not None else []
                if fds:
                    select.select(fds, [], [], timeout)
                else:
                    time.sleep(timeout)
            except (OSError, ValueError):
                time.sleep(0.005)

    def _service(self) -> float:
        """Do everything due now; return how long the thread may wait."""
        now = self.clock()
        if self._reopen_at is not None:
            if now < self._reopen_at:
                self.logic.advance(now)
                return min(0.01, self._reopen_at - now)
            self._reopen_at = None
            self._open_pty()
            if self._reboot_on_reopen:
                self._queue_tx(self.logic.reset(now))
        if self.master is None:
            return 0.01
        if now - self._last_service > 0.05:
            # This thread did not run for a while (a loaded machine): the host's bytes of
            # that time are still unread, so the watchdog cannot judge it.  A real board
            # never stalls; do not invent a host silence.
            self.logic.advance(now, watchdog=False)
        self._last_service = now
        self._read(now)
        self._feed(now)
        self.logic.advance(self.clock())
        self._write(self.clock())
        wait = 0.002
        if self._rx_queue:
            wait = min(wait, self._rx_queue[0][0] - self.clock())
        if self._tx_queue:
            wait = min(wait, self._tx_queue[0][0] - self.clock())
        return max(0.0, wait)

    def _read(self, now: float) -> None:
        try:
            data = os.read(self.master, 4096)
        except BlockingIOError:
            return
        except OSError:
            return  # EIO while nobody has the slave open: nothing to read
        if not data or now < self._silent_until:
            return
        # The bytes finish arriving (at the baud rate) at _rx_line.  Frames are decoded now
        # but take effect, and are answered, as of that time: one wakeup less per cycle.
        self._rx_line = max(self._rx_line, now) + len(data) * self.byte_time
        self._rx_queue.append((self._rx_line, self._mangle(data, self.rng)))
        self._feed_chunks()

    def _feed_chunks(self) -> None:
        while self._rx_queue:
            arrived, data = self._rx_queue.pop(0)
            self._last_byte = arrived
            errors = self._parser.errors
            frames = self._parser.feed(data)
            self.logic.count_rx_error(self._parser.errors - errors)
            self._handle_frames(frames, arrived)

    def _feed(self, now: float) -> None:
        if self._parser.pending and now - self._last_byte > 0.05:
            self._handle_frames(self._parser.expire(), now)
        self._feed_chunks()

    def _handle_frames(self, frames: List[p.Frame], now: float) -> None:
        for frame in frames:
            if self._garble > 0:
                self._garble -= 1
                self.logic.count_rx_error()  # as a frame that failed its CRC: no reply
                continue
            self.frames_received += 1
            if self.keep_requests:
                self.requests.append(frame)
            reply = self.logic.handle(frame, now)
            if self.clock() >= self._silent_until:
                self._queue_tx(reply, at=now)

    def _write(self, now: float) -> None:
        while self._tx_queue and self._tx_queue[0][0] <= now:
            _, data = self._tx_queue.pop(0)
            data = self._mangle(data, self.tx_rng)
            try:
                os.write(self.master, data)
                self.frames_sent += 1
            except (BlockingIOError, OSError):
                pass  # nobody reads: the bytes are lost, as on a UART


# ---------------------------------------------------------------------- command line

def apply_command(board: MockBoard, line: str) -> str:
    """Apply one fault command line (see the module docstring); return a short answer."""
    words = line.split()
    if not words:
        return ''
    cmd, args = words[0].lower(), words[1:]
    try:
        if cmd == 'stall':
            board.stall(int(args[0]), True)
        elif cmd == 'unstall':
            board.stall(int(args[0]), False)
        elif cmd == 'driver-fault':
            board.driver_fault(int(args[0]), True)
        elif cmd == 'driver-ok':
            board.driver_fault(int(args[0]), False)
        elif cmd == 'drop':
            board.set_byte_faults(float(args[0]), board.corrupt_rate)
        elif cmd == 'corrupt':
            board.set_byte_faults(board.drop_rate, float(args[0]))
        elif cmd == 'garble':
            board.garble_requests(int(args[0]))
        elif cmd == 'delay':
            board.set_reply_delay(float(args[0]) / 1000.0)
        elif cmd == 'hangup':
            board.hangup(float(args[0]))
        elif cmd == 'silence':
            board.silence(float(args[0]))
        elif cmd == 'reboot':
            board.reboot()
        elif cmd == 'protocol':
            board.set_protocol_version(int(args[0]))
        elif cmd == 'load':
            board.set_load(int(args[0]), float(args[1]))
        elif cmd == 'glitch':
            board.encoder_glitch(int(args[0]), int(args[1]))
        else:
            return f'ERR unknown command {cmd}'
    except (IndexError, ValueError, RuntimeError) as exc:
        return f'ERR {cmd}: {exc}'
    return f'OK {line.strip()}'


def build_parser() -> argparse.ArgumentParser:
    """Command line of ``hedra-mock-board``."""
    ap = argparse.ArgumentParser(prog='hedra-mock-board', description=help_text(__doc__))
    ap.add_argument('--baud', type=int, default=115200, help='pacing rate, bit/s')
    ap.add_argument('--motors', type=int, default=4, help='motor count (1 ... 64)')
    ap.add_argument('--link', help='keep this symlink pointing at the pty')
    ap.add_argument('--counts-per-rev', type=int, default=20)
    ap.add_argument('--loop-hz', type=int, default=1000)
    ap.add_argument('--protocol', type=int, default=p.PROTOCOL_VERSION,
                    help='protocol version reported in HELLO (test a wrong one)')
    ap.add_argument('--drop', type=float, default=0.0, help='fraction of bytes dropped')
    ap.add_argument('--corrupt', type=float, default=0.0, help='fraction of bytes corrupted')
    ap.add_argument('--delay-ms', type=float, default=0.0, help='extra delay of every reply')
    ap.add_argument('--stall', type=int, action='append', default=[], metavar='MOTOR')
    ap.add_argument('--driver-fault', type=int, action='append', default=[], metavar='MOTOR')
    ap.add_argument('--hangup-at', type=float, nargs=2, metavar=('T', 'DURATION'),
                    help='close the pty T s after start, reopen DURATION s later')
    ap.add_argument('--reboot-at', type=float, metavar='T', help='reboot T s after start')
    ap.add_argument('--seed', type=int, default=0,
                    help='seed of the dropped and corrupted bytes (one stream per direction)')
    ap.add_argument('--no-stdin', action='store_true',
                    help='do not read commands from stdin (and do not exit on its EOF)')
    return ap


def main(argv=None) -> int:
    """Run the mock board until stdin closes, SIGTERM or the parent dies."""
    args = build_parser().parse_args(argv)
    out_lock = threading.Lock()

    def say(text):
        with out_lock:
            sys.stdout.write(text + '\n')
            sys.stdout.flush()

    board = MockBoard(motors=args.motors, baud=args.baud, link=args.link,
                      counts_per_rev=args.counts_per_rev, loop_hz=args.loop_hz,
                      protocol_version=args.protocol, seed=args.seed,
                      on_pty=lambda path: say(f'PTY {path}'))
    board.set_byte_faults(args.drop, args.corrupt)
    board.set_reply_delay(args.delay_ms / 1000.0)
    for m in args.stall:
        board.stall(m)
    for m in args.driver_fault:
        board.driver_fault(m)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    board.start()
    parent = os.getppid()
    if not args.no_stdin:
        def read_stdin():
            for line in sys.stdin:
                answer = apply_command(board, line)
                if answer:
                    say(answer)
            stop.set()
        threading.Thread(target=read_stdin, daemon=True).start()
    started = time.monotonic()
    hangup_at = args.hangup_at
    reboot_at = args.reboot_at
    try:
        while not stop.wait(0.1):
            elapsed = time.monotonic() - started
            if os.getppid() != parent:
                break
            if hangup_at and elapsed >= hangup_at[0]:
                board.hangup(hangup_at[1])
                hangup_at = None
            if reboot_at is not None and elapsed >= reboot_at:
                board.reboot()
                reboot_at = None
    finally:
        board.stop()
    return 0


if __name__ == '__main__':
    sys.exit(main())
