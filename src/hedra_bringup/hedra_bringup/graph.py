"""
The HEDRA graph in one process: ik_node, driver_node, gripper_node, estimate_node, motion_node.

:class:`HedraGraph` reads a bringup config (``config/<name>.yaml``), starts the mock or
simulated board as a child process when asked (:mod:`hedra_bringup.boards`), creates the
nodes in its own rclpy context with the config as their ``--params-file`` (port,
baud and calibration overridden; ``overrides`` set any other parameter), spins them in
background threads, drives the driver's lifecycle (configure: open the port and handshake;
activate) and enables the motors through ``/driver_node/enable`` when asked.
:meth:`HedraGraph.stop` disables the motors, closes the port (driver shutdown transition),
destroys the nodes and stops and reaps the board.

Executors (``executor``):

- ``events`` (the default): the command path, ik_node and driver_node, on
  rclpy.experimental.EventsExecutor stepped with ``spin_once`` in a thread of its own (its
  ``spin()`` in rclpy 7.1.6 busy-waits and runs no timers); gripper_node and motion_node
  (their actions execute in loops that wait), estimate_node and the extra nodes on a
  :class:`HandOverExecutor`.
- ``single``: the same split with rclpy's :class:`SingleThreadedExecutor` for the command
  path.
- ``handover``: every node on one :class:`HandOverExecutor`.
- ``multi``: every node on one rclpy :class:`MultiThreadedExecutor` (the earlier
  default).  On the 2-core development VM its spin thread alone kept a core busy with the
  idle graph (see :class:`HandOverExecutor`), and the mock-board graph of the latency bench
  then lost its link and wrote no SET_TARGETS at all when the VM was otherwise idle.
"""

import os
import sys
import tempfile
import threading
import time

from hedra_common.executors import HandOverExecutor, make_executor, spin
from hedra_common.safe_yaml import InputError
from hedra_driver.driver_node import DriverNode
from hedra_driver.mapping import load_calibration
from hedra_gripper.gripper_node import GripperNode
from hedra_gripper.kinematics import load_geometry as load_gripper_geometry
from hedra_ik.estimate_node import EstimateNode
from hedra_ik.ik_node import IKNode
from hedra_ik.motion_node import MotionNode
from hedra_ik.profiles import load_profile as load_ik_profile
import rclpy
from rclpy.executors import MultiThreadedExecutor
from rclpy.exceptions import InvalidHandle
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import SetBool, Trigger

from hedra_bringup.boards import BoardProcess
from hedra_bringup.config import (config_path, ConfigError, driver_calibration, EXECUTORS,
                                  HARDWARE, load_parameters, NODES)

COMMAND_PATH = ('ik_node', 'driver_node')  # their own executor for executor events, single


def _collect_handlers(executor, timeout=2.0):
    """
    Wait for a multi-threaded executor's last handlers and take what they raised.

    rclpy 7.1's MultiThreadedExecutor looks at its handlers' outcomes (``_futures``) only on
    its next spin. Once :meth:`HedraGraph.stop` has destroyed the nodes, a handler that was
    still queued raises InvalidHandle, and nobody retrieves it: rclpy then prints "The
    following exception was never retrieved" when the interpreter exits. That one is
    expected on the way out, and so is rclpy's own race of a future completing in a handler
    after the executor shut down (its done callbacks go through ``create_task``, which
    triggers the destroyed guard condition: "'NoneType' object has no attribute
    'trigger'"); anything else a handler raised is reported.
    """
    handlers = list(getattr(executor, '_futures', ()))
    deadline = time.monotonic() + timeout
    while any(not h.done() for h in handlers) and time.monotonic() < deadline:
        time.sleep(0.01)
    for handler in handlers:
        if handler.done():
            exc = handler.exception()  # marks it retrieved
            if exc is not None and not isinstance(exc, InvalidHandle) and \
                    not _shutdown_race(exc):
                print(f'hedra graph: a callback failed while stopping: '
                      f'{type(exc).__name__}: {exc}', file=sys.stderr)


def _shutdown_race(exc):
    return isinstance(exc, AttributeError) and \
        str(exc) == "'NoneType' object has no attribute 'trigger'"


def _check_node_files(parameters, calibration_file):
    """
    Read every file the nodes will read (drive train, robot profile, gripper geometry) first.

    A bad one is then a :class:`ConfigError` naming the file and the field (exit 2 of
    hedra-bringup) before any board or node starts, not a failed lifecycle transition.
    """
    ik = dict(parameters['ik_node'])
    try:
        load_calibration(calibration_file)
        load_ik_profile(ik.pop('profile', 'paper_sim'), ik)
        load_gripper_geometry(parameters['gripper_node'].get('geometry_file') or None)
    except InputError as exc:
        raise ConfigError(str(exc)) from None


class GraphError(RuntimeError):
    """The graph could not be started (the message says which step failed and why)."""


class HedraGraph:
    """The HEDRA nodes (+ a board child process) in one process."""

    def __init__(self, config='prototype', hardware='sim', port=None, baud=None,
                 enable=False, board_args=(), log_dir=None, threads=6, extra_nodes=(),
                 executor='events', overrides=None):
        """
        Describe the graph (nothing runs before :meth:`start`).

        :param config: bringup config name (``paper_sim``, ``prototype``) or YAML path
        :param hardware: ``real`` (open ``port``), ``mock`` (hedra-mock-board) or ``sim``
            (hedra-sim-board: MuJoCo robot)
        :param port: serial device for ``real`` (default: the config's ``port``)
        :param baud: override of the config's baud rate
        :param enable: enable the motors once the driver is active
        :param board_args: extra arguments of the board process
        :param log_dir: where the board writes its log (default: a temporary directory)
        :param threads: threads of the multi-threaded executor
        :param extra_nodes: callables ``f(context) -> Node`` added to the multi-threaded
            executor
        :param executor: ``multi``, ``handover``, ``events`` or ``single`` (see the module
            docstring)
        :param overrides: ``{node: {parameter: value}}`` set over the config's values
            (dotted names for nested parameters, ``limits.max_bend``)
        :raises ConfigError: on an unusable config, hardware, executor or override
        """
        if hardware not in HARDWARE:
            raise ConfigError(f'hardware must be one of {", ".join(HARDWARE)}, got '
                              f'{hardware!r}')
        if executor not in EXECUTORS:
            raise ConfigError(f'executor must be one of {", ".join(EXECUTORS)}, got '
                              f'{executor!r}')
        self.overrides = {node: dict(values) for node, values in (overrides or {}).items()}
        unknown = sorted(set(self.overrides) - set(NODES))
        if unknown:
            raise ConfigError(f'overrides for {", ".join(unknown)}: the nodes are '
                              f'{", ".join(NODES)}')
        self.config_file = config_path(config)
        self.parameters = load_parameters(self.config_file)
        for node, values in self.overrides.items():
            self.parameters[node].update(values)
        self.calibration_file = driver_calibration(self.parameters,
                                                   os.path.dirname(self.config_file))
        _check_node_files(self.parameters, self.calibration_file)
        # The robot model the nodes run (ik_node's hedra_ik profile), e.g. for the sim board.
        self.profile_name = str(self.parameters['ik_node'].get('profile', 'paper_sim'))
        self.hardware = hardware
        self.port = port or self.parameters['driver_node'].get('port', '/dev/ttyACM0')
        try:
            self.baud = int(baud or self.parameters['driver_node'].get('baud', 115200))
        except (TypeError, ValueError):
            raise ConfigError(f'driver_node.baud: not an integer: '
                              f'{self.parameters["driver_node"].get("baud")!r}') from None
        self.enable_motors = enable
        self.board_args = list(board_args)
        self.log_dir = log_dir or tempfile.mkdtemp(prefix='hedra_bringup_')
        self.threads = threads
        self.executor_kind = executor
        self.extra_factories = list(extra_nodes)
        self.board = None
        self.context = None
        self.executor = None     # the multi-threaded executor (gripper_node, extra nodes)
        self.io_executor = None  # ik_node and driver_node's for executor events or single
        self.nodes = {}
        self.extra = []
        self._spin_thread = None
        self._io_thread = None
        self._stopping = threading.Event()
        self._stopped = False

    # ------------------------------------------------------------------ start

    def _start_board(self):
        from hedra_driver.mapping import load_calibration
        motors = load_calibration(self.calibration_file).motor_count
        if self.hardware == 'mock':
            args = ['--baud', self.baud, '--motors', max(4, motors)]
        else:
            # 250 Hz board loop (the firmware's is 500 Hz): the Python position loops of 46
            # motors at 500 Hz cost as much as the physics on this 2-core machine.  Markers
            # of 45 cables at 2 Hz (the bringup's rate; hedra-sim-board's default is 10 Hz).
            args = ['--profile', self.profile_name, '--calibration', self.calibration_file,
                    '--baud', self.baud, '--loop-hz', 250, '--ros', '--marker-rate', 2]
        os.makedirs(self.log_dir, exist_ok=True)  # --log-dir names a folder to write in
        self.board = BoardProcess(self.hardware, args + self.board_args,
                                  log_path=os.path.join(self.log_dir, 'board.log'),
                                  start_timeout=120.0)
        self.port = self.board.start()

    def start(self):
        """
        Start the board (mock/sim), the nodes and the executor; configure and activate.

        :raises GraphError: when a step fails (the graph is stopped again)
        """
        try:
            self._start()
        except Exception:
            self.stop()
            raise
        return self

    def _start(self):
        if self.hardware in ('mock', 'sim'):
            self._start_board()
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        params_file = ['--ros-args', '--params-file', self.config_file]
        driver_overrides = [Parameter('port', value=self.port),
                            Parameter('baud', value=self.baud),
                            Parameter('calibration_file', value=self.calibration_file),
                            Parameter('autostart', value=False)]
        kwargs = {'context': self.context, 'cli_args': params_file}

        def overrides(node, last=()):
            values = self.overrides.get(node, {})
            return [Parameter(k, value=v) for k, v in values.items()] + list(last)
        try:
            self.nodes['ik_node'] = IKNode(parameter_overrides=overrides('ik_node'), **kwargs)
            self.nodes['driver_node'] = DriverNode(
                parameter_overrides=overrides('driver_node', driver_overrides), **kwargs)
            self.nodes['gripper_node'] = GripperNode(
                parameter_overrides=overrides('gripper_node'), **kwargs)
            self.nodes['estimate_node'] = EstimateNode(
                parameter_overrides=overrides('estimate_node'), **kwargs)
            self.nodes['motion_node'] = MotionNode(parameter_overrides=overrides(
                'motion_node', [Parameter('calibration_file', value=self.calibration_file)]),
                **kwargs)
        except Exception as exc:  # noqa: B902 - any refusal of a node is a start failure
            what = ' and the overrides' if self.overrides else ''
            raise GraphError(f'a node refused the config {self.config_file}{what}: '
                             f'{type(exc).__name__}: {exc}') from exc
        driver = self.nodes['driver_node']
        if driver.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise GraphError(f'driver_node configure failed on {self.port} (see its log)')
        if driver.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise GraphError('driver_node activate failed (see its log)')
        self.extra = [factory(self.context) for factory in self.extra_factories]
        self._start_executors()
        if self.enable_motors:
            ok, message = self.set_enabled(True)
            if not ok:
                raise GraphError(f'driver_node refused to enable: {message}')

    def _start_executors(self):
        """Add the nodes to their executors and start the spin threads."""
        multi = MultiThreadedExecutor if self.executor_kind == 'multi' else HandOverExecutor
        self.executor = multi(num_threads=self.threads, context=self.context)
        on_io = COMMAND_PATH if self.executor_kind in ('events', 'single') else ()
        on_multi = [n for name, n in self.nodes.items() if name not in on_io] + self.extra
        if on_io:
            self.io_executor = make_executor(self.executor_kind, context=self.context)
            for name in on_io:
                self.io_executor.add_node(self.nodes[name])
            self._io_thread = threading.Thread(target=self._spin_io, name='hedra-graph-io',
                                               daemon=True)
        for node in on_multi:
            self.executor.add_node(node)
        self._spin_thread = threading.Thread(target=self._spin, name='hedra-graph',
                                             daemon=True)
        self._spin_thread.start()
        if self._io_thread is not None:
            self._io_thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: B902 - shutdown of the context ends the spin
            if not self._stopped:
                raise

    def _spin_io(self):
        """Step the command path's executor until :meth:`stop` (or the context ends)."""
        spin(self.io_executor, self.context, self._stopping)

    def call(self, service, request, kind, timeout=10.0):
        """Call a service of the graph from a short-lived node; return the reply or None."""
        node = rclpy.create_node('hedra_bringup_client', context=self.context)
        local = rclpy.executors.SingleThreadedExecutor(context=self.context)
        try:
            client = node.create_client(kind, service)
            if not client.wait_for_service(timeout_sec=timeout):
                return None
            done = threading.Event()
            future = client.call_async(request)
            future.add_done_callback(lambda _: done.set())
            local.add_node(node)
            deadline = time.monotonic() + timeout
            while not done.is_set() and time.monotonic() < deadline:
                local.spin_once(timeout_sec=0.05)
            return future.result() if future.done() else None
        finally:
            local.shutdown()
            node.destroy_node()

    def set_enabled(self, on, timeout=10.0):
        """Call ``/driver_node/enable``; return (success, message)."""
        reply = self.call('/driver_node/enable', SetBool.Request(data=bool(on)), SetBool,
                          timeout)
        if reply is None:
            return False, 'no reply from /driver_node/enable'
        return bool(reply.success), reply.message

    def home(self, timeout=10.0):
        """Call ``/driver_node/home`` (motors must be disabled); return (success, message)."""
        reply = self.call('/driver_node/home', Trigger.Request(), Trigger, timeout)
        if reply is None:
            return False, 'no reply from /driver_node/home'
        return bool(reply.success), reply.message

    # ------------------------------------------------------------------ running

    def healthy(self):
        """Return (ok, reason): the board process (if any) still runs, the spin thread too."""
        if self.board is not None and not self.board.alive():
            return False, f'{self.hardware} board exited with {self.board.proc.returncode}'
        if self._spin_thread is not None and not self._spin_thread.is_alive():
            return False, 'executor stopped'
        if self._io_thread is not None and not self._io_thread.is_alive():
            return False, f'{self.executor_kind} executor of ik_node and driver_node stopped'
        return True, ''

    # ------------------------------------------------------------------ stop

    def stop(self):
        """Disable the motors, close the port, destroy the nodes, stop and reap the board."""
        if self._stopped:
            return
        self._stopped = True
        self._stopping.set()
        if self._io_thread is not None:
            self._io_thread.join(timeout=5.0)  # spin_once steps of 0.1 s: no callback left
        if self.io_executor is not None:
            self.io_executor.shutdown()
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=2.0)
            # rclpy 7.1's Executor.shutdown() returns without waiting for the callbacks in
            # flight (its wait is skipped once _is_shutdown is set): wait for them here, so
            # that no driver cycle is using the port while the shutdown transition runs.
            tracker = getattr(self.executor, '_work_tracker', None)
            if tracker is not None:
                tracker.wait(3.0)
        if self._spin_thread is not None:
            self._spin_thread.join(timeout=5.0)
        driver = self.nodes.get('driver_node')
        if driver is not None:
            try:
                driver.trigger_shutdown()  # on_shutdown: DISABLE every motor, close the port
            except Exception:  # noqa: B902 - never leave the port open because of a log
                driver.release('bringup exit')
        for node in self.extra + list(self.nodes.values()):
            try:
                node.destroy_node()
            except Exception:  # noqa: B902 - best effort on the way out
                pass
        if self.executor is not None:
            _collect_handlers(self.executor)
        if self.context is not None:
            rclpy.try_shutdown(context=self.context)
        if self.board is not None:
            self.board.stop()
