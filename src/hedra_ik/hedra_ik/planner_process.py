"""
The motion planner in a process of its own (plain Python, no rclpy).

Planning a path is seconds of pure-Python and small-matrix work that holds the interpreter
lock: in hedra-bringup's one-process graph that starved driver_node's serial exchange (the
board's 250 ms watchdog tripped while a plan was computed).  :class:`PlannerProcess` keeps
one :class:`hedra_ik.motion.MotionPlanner` in a child process (``python -m
hedra_ik.planner_process``), built once at start (the IK's warm-up included) and asked for
one plan at a time over its stdin/stdout (length-prefixed pickles between the same
interpreter and sources); the caller's threads keep running meanwhile.
"""

import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
import time

_HEADER = struct.Struct('>Q')


class PlannerProcessError(RuntimeError):
    """The planner process failed to start, died, or did not answer in time."""


def _write(stream, obj):
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def _read_exactly(fd, size, deadline):
    chunks, left = [], size
    while left:
        wait = None if deadline is None else deadline - time.monotonic()
        if wait is not None and wait <= 0:
            raise TimeoutError('no answer from the planner process in time')
        ready, _, _ = select.select([fd], [], [], wait)
        if not ready:
            continue
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            raise PlannerProcessError('the planner process exited')
        chunks.append(chunk)
        left -= len(chunk)
    return b''.join(chunks)


def _read(fd, deadline=None):
    size, = _HEADER.unpack(_read_exactly(fd, _HEADER.size, deadline))
    return pickle.loads(_read_exactly(fd, size, deadline))


class PlannerProcess:
    """A :class:`hedra_ik.motion.MotionPlanner` in a child process (see the module)."""

    def __init__(self, profile, max_speeds, min_actuator_tension, travel=None):
        """
        Start the child; it builds the IK of ``profile`` and the planner.

        :param max_speeds: ``{actuator: m/s}`` cable speeds
        :param min_actuator_tension: N, every waypoint keeps every actuator this taut
        :param travel: ``{name: (shortest, longest)}`` rest lengths, m, or None (unbounded)
        """
        self._lock = threading.Lock()
        self._setup = (profile, dict(max_speeds), float(min_actuator_tension),
                       dict(travel or {}))
        self._proc = None
        self._start()

    def _start(self):
        self._proc = subprocess.Popen(
            [sys.executable, '-m', 'hedra_ik.planner_process'], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
        _write(self._proc.stdin, self._setup)
        self._ready = False

    def wait_ready(self, timeout=None):
        """Wait until the child has built its planner; raise why it could not."""
        with self._lock:
            if not self._ready:
                self._answer(timeout)
                self._ready = True

    def _answer(self, timeout):
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            ok, value = _read(self._proc.stdout.fileno(), deadline)
        except TimeoutError:
            self.close()  # a late answer would be read as the next plan's: start afresh
            self._start()
            raise
        if not ok:
            raise PlannerProcessError(value)
        return value

    def plan(self, start, goal, speed_scale=None, timeout=None, start_pose=None):
        """
        Return the child's :meth:`hedra_ik.motion.MotionPlanner.plan` (``goal_result`` None).

        :param start_pose: (position, quaternion xyzw) of the pose estimate: the start's
            branch (see the planner)

        :raises TimeoutError: no plan within ``timeout`` s (the child is stopped)
        :raises PlannerProcessError: the child died or raised
        """
        with self._lock:
            if self._proc.poll() is not None:
                raise PlannerProcessError('the planner process is not running')
            if not self._ready:
                self._answer(timeout)
                self._ready = True
            _write(self._proc.stdin, (dict(start), goal, speed_scale, start_pose))
            return self._answer(timeout)

    def close(self):
        """Stop the child (a plan in progress is abandoned)."""
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        for stream in (self._proc.stdin, self._proc.stdout):
            try:
                stream.close()
            except OSError:
                pass


def _serve():
    """Child: build the planner from the first request, then answer plans until EOF."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop
    os.nice(5)  # a plan may wait; the parent's serial link and streaming may not
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing but answers on the pipe
    fd = stdin.fileno()
    try:
        profile, max_speeds, min_tension, travel = _read(fd)
    except PlannerProcessError:
        return
    try:
        from hedra_ik.ik_interface import solver_for
        from hedra_ik.motion import MotionPlanner, MotionSettings
        solver = solver_for(profile).warm_up()
        planner = MotionPlanner(solver, MotionSettings.for_model(
            solver.model, max_speeds, min_actuator_tension=min_tension, travel=travel))
    except Exception as exc:  # noqa: B902 - reported to the parent, which refuses to start
        _write(stdout, (False, f'{type(exc).__name__}: {exc}'))
        return
    _write(stdout, (True, None))
    while True:
        try:
            start, goal, speed_scale, start_pose = _read(fd)
        except PlannerProcessError:
            return  # the parent closed the pipe
        try:
            plan = planner.plan(start, goal, speed_scale=speed_scale, start_pose=start_pose)
            plan.goal_result = None  # the IK's full answer (model, configuration): not sent
            _write(stdout, (True, plan))
        except Exception as exc:  # noqa: B902 - a failed plan is the parent's to report
            _write(stdout, (False, f'planner failed: {type(exc).__name__}: {exc}'))


if __name__ == '__main__':
    _serve()
