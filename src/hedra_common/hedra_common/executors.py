"""
The executor every HEDRA node process spins on, and a spin loop that ends cleanly.

``make_executor`` picks rclpy.experimental.EventsExecutor by default (its C++ loop hands each
ready subscription, timer and service to Python without rebuilding a wait set, so a message
reaches its callback sooner) or rclpy's SingleThreadedExecutor; the environment variable
``HEDRA_EXECUTOR`` (``events`` or ``single``) chooses when no kind is given.

A node whose callbacks block (an action's execute loop) needs threads: ``HandOverExecutor``
is rclpy's MultiThreadedExecutor without its busy hand-out loop, so that such a node is
timely on an idle machine as on a busy one.

``run_node`` is the standalone ``main`` of a node process: init, build, spin until
shutdown, a one-line refusal when the node cannot be built, and a clean end.
"""

import contextlib
import os
import signal
import sys
import threading
import time
from typing import Callable, Optional, Tuple

import rclpy
from rclpy.signals import SignalHandlerOptions
from rclpy.executors import (ConditionReachedException, Executor, ExternalShutdownException,
                             MultiThreadedExecutor, ShutdownException, SingleThreadedExecutor,
                             TimeoutException)

EXECUTOR_ENV = 'HEDRA_EXECUTOR'
EXECUTORS = ('events', 'single')


def make_executor(kind: Optional[str] = None, context=None) -> Executor:
    """
    Return a new executor of ``kind``.

    :param kind: ``events`` (the default) or ``single``; None reads ``HEDRA_EXECUTOR``.
        An rclpy without the EventsExecutor gets the SingleThreadedExecutor.
    :raises ValueError: for any other kind (the message names the variable and the choices).
    """
    kind = kind if kind is not None else (os.environ.get(EXECUTOR_ENV) or EXECUTORS[0])
    if kind not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_ENV}={kind!r}: choose one of {", ".join(EXECUTORS)}')
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def executor_kind(executor: Executor) -> str:
    """Return ``events`` or ``single`` for an executor made by :func:`make_executor`."""
    return 'single' if isinstance(executor, SingleThreadedExecutor) else 'events'


def spin(executor: Executor, context=None, stop: Optional[threading.Event] = None) -> None:
    """
    Spin ``executor`` until its context shuts down (SIGINT, SIGTERM, ``rclpy.shutdown``).

    In steps of ``spin_once``: the EventsExecutor's own ``spin()`` of this rclpy (7.1.6)
    busy-waits at 100 % CPU without ever running a timer, and ignores SIGINT.  A callback
    that fails because the context shut down under it (a timer publishing just after
    SIGTERM) ends the spin like the shutdown itself; any other failure is raised.
    ``stop`` ends it too, and so does a failure while it is set.
    """
    def running():
        return rclpy.ok(context=context) and not (stop is not None and stop.is_set())
    while running():
        try:
            executor.spin_once(timeout_sec=0.1)
        except Exception:  # noqa: B902 - decided by the context's state just below
            if running():
                raise
            return


class HandOverExecutor(MultiThreadedExecutor):
    """
    A :class:`MultiThreadedExecutor` that waits until a worker has taken what it handed out.

    rclpy 7.1's MultiThreadedExecutor hands a ready entity to its thread pool and waits
    again at once.  Until a worker begins that callback, its mutually exclusive callback
    group still looks free, so a second ready entity of the group (gripper_node's joint
    state and board status subscriptions, its two timers) is handed out too; its handler
    finds the group busy, triggers the executor's guard condition and the loop rebuilds
    its wait set for it again, and again: one core at 100 % holding the GIL while the
    workers (and every other thread of the process) wait for it.  Here each hand-out waits
    (up to ``HAND_OVER_TIMEOUT``, sleeping 0.1 ms steps, the GIL released) until the worker
    has taken the entity or the handler is done.  Written against rclpy 7.1.6's
    ``MultiThreadedExecutor._spin_once_impl`` (its pool ``_executor``, ``_futures`` and the
    entities' ``_executor_event``); test_graph_executors.py checks the behaviour.
    """

    HAND_OVER_TIMEOUT = 0.01

    def _spin_once_impl(self, timeout_sec=None, wait_condition=lambda: False):
        try:
            handler, entity, _ = self.wait_for_ready_callbacks(timeout_sec, None,
                                                               wait_condition)
        except (ExternalShutdownException, ShutdownException, TimeoutException,
                ConditionReachedException):
            return
        self._executor.submit(handler)
        self._futures.append(handler)
        for future in self._futures[:]:
            if future.done():
                self._futures.remove(future)
                future.result()  # raise any exceptions
        deadline = time.monotonic() + self.HAND_OVER_TIMEOUT
        while (entity is not None and entity._executor_event and not handler.done() and
               time.monotonic() < deadline):  # entity None: a task (create_task) resumed
            time.sleep(0.0001)


@contextlib.contextmanager
def stop_on_signals(stop: threading.Event, signals=(signal.SIGINT, signal.SIGTERM)):
    """
    Within the block SIGINT and SIGTERM set ``stop``; the previous handlers after it.

    For a process that spins with rclpy's signal handler off
    (``SignalHandlerOptions.NO``): a loop that checks ``stop`` between spins ends where it
    chooses, with its files closed, instead of a KeyboardInterrupt raised inside a callback
    or the default SIGTERM ending the process on the spot.
    """
    before = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in signals}
    try:
        yield stop
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


def run_node(name: str, node_factory: Callable, executor_factory: Callable = make_executor,
             refusals: Tuple = (ValueError, RuntimeError), args=None,
             bad_input: Tuple = ()) -> None:
    """
    Run one node until shutdown: what a node's standalone ``main`` does.

    ``rclpy.init(args)``, ``executor_factory()`` (a ValueError from it, e.g. a bad
    ``HEDRA_EXECUTOR``: ``NAME: ...`` on stderr, exit 2), ``node_factory()`` (one of
    ``refusals`` from it, e.g. a bad profile: ``NAME: refusing to start: ...``, exit 1, or
    exit 2 for one of ``bad_input``, the bad file or parameter every CLI exits 2 for; the
    same exceptions raised later are bugs and propagate), then :func:`spin` until SIGINT,
    SIGTERM or an external shutdown, which end it quietly; the executor, the node and rclpy
    are shut down in every case.
    """
    # No rclpy signal handler: it raises KeyboardInterrupt inside whatever callback runs
    # (the EventsExecutor logs '[FATAL] Exception in timers callback') or shuts the context
    # down under it. Until the node exists Ctrl-C interrupts as usual (a planner child may
    # take seconds to start); from then on SIGINT and SIGTERM only end the spin.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    try:
        executor = executor_factory()
    except ValueError as exc:
        rclpy.try_shutdown()
        print(f'{name}: {exc}', file=sys.stderr)
        raise SystemExit(2)
    node = None
    try:
        node = node_factory()
        executor.add_node(node)
        with stop_on_signals(stop):
            spin(executor, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except tuple(bad_input) + tuple(refusals) as exc:
        if node is not None:
            raise
        print(f'{name}: refusing to start: {exc}', file=sys.stderr)
        raise SystemExit(2 if isinstance(exc, tuple(bad_input)) else 1)
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
