"""
The mock board in a process of its own, for the tests against the real driver_node.

A real board is a device with its own processor: it answers the driver while the host is
busy.  Run in the test's process, the mock board's thread would share the interpreter lock
with the driver's and the gripper's executors, and on a loaded machine it went unserved for
over a second at a time (the driver then declared the link lost).  ``BoardProcess`` runs
``gripper_mock_board`` (hedra_driver's MockBoard, GripperPlant on motor 3) instead and talks
to it over its stdin and stdout: fault commands, and ``state`` for the plant and the faults.
"""

import os
import queue
import subprocess
import sys
import threading

from hedra_gripper.mock_board_main import parse_state

PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class BoardProcess:
    """``gripper_mock_board --object NAME --link LINK`` in a child process."""

    def __init__(self, link, obj='nothing', timeout=20.0):
        """Start the board; return once its pty is open (``link`` points at it)."""
        self.timeout = timeout
        self._lock = threading.Lock()
        self._lines = queue.Queue()
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'hedra_gripper.mock_board_main', '--object', obj,
             '--link', str(link)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1,
            cwd=PACKAGE_DIR)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        try:
            self.path = self._expect('PTY ').split()[1]
        except Exception:
            self.stop()
            raise

    def _read(self):
        for line in self.proc.stdout:
            self._lines.put(line.rstrip('\n'))
        self._lines.put(None)  # the board exited

    def _expect(self, *prefixes):
        """Return the next line starting with one of ``prefixes``; skip the others."""
        while True:
            try:
                line = self._lines.get(timeout=self.timeout)
            except queue.Empty:
                raise TimeoutError(f'mock board: no {prefixes} in {self.timeout} s') from None
            if line is None:
                raise RuntimeError(f'mock board exited ({self.proc.wait()})')
            if line.startswith(prefixes):
                return line

    def _ask(self, line, *prefixes):
        with self._lock:
            self.proc.stdin.write(line + '\n')
            self.proc.stdin.flush()
            return self._expect(*prefixes)

    def command(self, line):
        """Send a fault or object command line, e.g. ``driver-fault 3``; return the answer."""
        answer = self._ask(line, 'OK ', 'ERR ')
        if not answer.startswith('OK '):
            raise RuntimeError(answer)
        return answer

    def state(self):
        """Return the board's state now: ``aperture``, ``tension``, ``faults``, ... (dict)."""
        return parse_state(self._ask('state', 'STATE '))

    def stop(self):
        """Close the board's stdin (it exits); kill it if it does not."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(timeout=5.0)
        self.proc.stdout.close()
