"""
Stand-in boards as child processes (plain Python, no rclpy).

:class:`BoardProcess` starts ``hedra-mock-board`` (hedra_driver) or
``hedra-sim-board`` (hedra_sim: the MuJoCo robot, with the gripper and an object
between its jaws when the calibration names a gripper) in its own session, reads its
``PTY <path>`` first line, keeps its stdin open (both boards exit when it closes) and stops
and reaps it.  The modules are started with ``python -m`` so that the same interpreter and
paths are used with or without ``install/`` on PATH.
"""

import os
import select
import signal
import subprocess
import sys
import threading
import time

MODULES = {'mock': 'hedra_driver.mock_board', 'sim': 'hedra_sim.sim_board'}
EXECUTABLES = {'mock': ('hedra_driver', 'hedra-mock-board'),
               'sim': ('hedra_sim', 'hedra-sim-board')}


class BoardError(RuntimeError):
    """The board did not start or died."""


class BoardProcess:
    """One board child process: ``start()`` returns its pty path, ``stop()`` reaps it."""

    def __init__(self, kind, args=(), log_path=None, start_timeout=60.0):
        """
        Describe the board (nothing runs before :meth:`start`).

        :param kind: ``mock`` or ``sim``
        :param args: extra command-line arguments of the board
        :param log_path: file for the board's stderr (default: inherited)
        :param start_timeout: s to wait for the ``PTY`` line (the sim settles first)
        """
        if kind not in MODULES:
            raise ValueError(f'board kind must be one of {sorted(MODULES)}, got {kind!r}')
        self.kind = kind
        self.command = [sys.executable, '-u', '-m', MODULES[kind]] + [str(a) for a in args]
        self.log_path = log_path
        self.start_timeout = start_timeout
        self.proc = None
        self.path = None
        self.lines = []  # stdout lines after the first PTY line
        self._reader = None
        self._lock = threading.Lock()

    def start(self):
        """Start the process and return the pty path it prints first."""
        log = open(self.log_path, 'ab') if self.log_path else None
        try:
            self.proc = subprocess.Popen(self.command, stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=log,
                                         start_new_session=True)
        finally:
            if log is not None:
                log.close()
        try:
            line = self._first_line()
        except BoardError:
            self.stop()
            raise
        if not line.startswith('PTY '):
            self.stop()
            raise BoardError(f'{self.kind} board printed {line!r}, not "PTY <path>"')
        self.path = line[4:].strip()
        self._reader = threading.Thread(target=self._read_rest, daemon=True,
                                        name=f'{self.kind}-board-stdout')
        self._reader.start()
        return self.path

    def _first_line(self):
        deadline = time.monotonic() + self.start_timeout
        data = b''
        fd = self.proc.stdout.fileno()
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], 0.2)
            if not ready:
                if self.proc.poll() is not None:
                    break
                continue
            ch = os.read(fd, 1)
            if not ch:
                break
            if ch == b'\n':
                return data.decode(errors='replace')
            data += ch
        code = self.proc.poll()
        raise BoardError(f'{self.kind} board gave no PTY line within {self.start_timeout:.0f} s'
                         + (f' (exited with {code})' if code is not None else '')
                         + (f'; see {self.log_path}' if self.log_path else ''))

    def _read_rest(self):
        for raw in self.proc.stdout:
            with self._lock:
                self.lines.append(raw.decode(errors='replace').rstrip('\n'))

    def send(self, line):
        """Write one command line to the board's stdin (fault commands, ``object ball``)."""
        if self.proc is None or self.proc.poll() is not None:
            raise BoardError(f'{self.kind} board is not running')
        self.proc.stdin.write((line.rstrip('\n') + '\n').encode())
        self.proc.stdin.flush()

    def wait_line(self, prefix, timeout=5.0):
        """Return the first stdout line starting with ``prefix`` (consumed), or None."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                for i, line in enumerate(self.lines):
                    if line.startswith(prefix):
                        return self.lines.pop(i)
            time.sleep(0.02)
        return None

    def alive(self):
        """Tell whether the process is still running."""
        return self.proc is not None and self.proc.poll() is None

    def stop(self, timeout=5.0):
        """Close stdin, SIGTERM its session, SIGKILL after ``timeout``; return the exit code."""
        proc = self.proc
        if proc is None:
            return None
        if proc.poll() is None:
            try:
                proc.stdin.close()
            except (BrokenPipeError, OSError):
                pass
            try:
                proc.wait(timeout=0.5)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait()
        for stream in (proc.stdin, proc.stdout):
            try:
                if stream is not None:
                    stream.close()
            except (BrokenPipeError, OSError):
                pass
        if self._reader is not None:
            self._reader.join(timeout=1.0)
        return proc.returncode
