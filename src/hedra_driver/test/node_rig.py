"""Test rig: the driver node, an in-process mock board on a real pty, and a peer node."""

import gc
import os
import time

from hedra_common.executors import make_executor
from hedra_driver.driver_node import DriverNode
from hedra_driver.mock_board import MockBoard
from hedra_msgs.msg import ActuatorCommand, BoardStatus, CableCommand
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rig_calibration import CALIBRATION  # noqa: F401 - the rig's, re-exported for tests
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger
import yaml

# A private DDS domain per test process: other packages' tests may publish on the same
# topics on this machine at the same time.
DOMAIN_ID = 100 + os.getpid() % 100

# The rig's link and watchdog bounds: seconds, for a busy machine where this process (the
# driver, its executor and the in-process mock board share one GIL) goes unscheduled for
# tenths of a second; a test about the node's own bounds passes NODE_BOUNDS.
BUSY_MACHINE_BOUNDS = {'connect_timeout': 10.0, 'reply_timeout': 0.3, 'watchdog_ms': 2000,
                       'garbled_timeout': 3.0}
NODE_BOUNDS = {'reply_timeout': 0.04, 'watchdog_ms': 250, 'garbled_timeout': 1.0}


class Rig:
    """Everything a node test needs; call :meth:`close` in teardown."""

    def __init__(self, tmp_path, board_kwargs=None, start_board=True, calibration=None,
                 executor=None, **params):
        """
        Start the mock board (unless told not to) and create the nodes.

        ``executor``: ``single`` or ``events`` (see :func:`make_executor`); default the
        environment variable ``HEDRA_TEST_EXECUTOR``, else ``single``.
        """
        self.link_path = str(tmp_path / 'board')
        cal_path = tmp_path / 'calibration.yaml'
        cal_path.write_text(yaml.safe_dump(calibration or CALIBRATION))
        self.board = MockBoard(link=self.link_path, **(board_kwargs or {}))
        if start_board:
            self.board.start()
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN_ID)
        overrides = {'port': self.link_path, 'calibration_file': str(cal_path),
                     'reconnect_backoff_initial': 0.05, 'reconnect_backoff_max': 0.2}
        overrides.update(BUSY_MACHINE_BOUNDS)
        overrides.update(params)
        self.node = DriverNode(context=self.ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
        self.peer = rclpy.create_node('driver_test_peer', context=self.ctx)
        self.cable_pub = self.peer.create_publisher(CableCommand, '/hedra/cable_command', 1)
        self.act_pub = self.peer.create_publisher(ActuatorCommand, '/hedra/actuator_command',
                                                  1)
        self.estop_pub = self.peer.create_publisher(Bool, '/hedra/estop', 10)
        self.statuses = []
        self.joints = []
        self.diagnostics = []
        self.peer.create_subscription(BoardStatus, '/hedra/board_status',
                                      lambda m: self.statuses.append((time.monotonic(), m)),
                                      50)
        self.peer.create_subscription(JointState, '/hedra/joint_states', self.joints.append, 50)
        from diagnostic_msgs.msg import DiagnosticArray
        self.peer.create_subscription(DiagnosticArray, '/diagnostics',
                                      self.diagnostics.append, 10)
        self.enable_cli = self.peer.create_client(SetBool, '/driver_node/enable')
        self.clear_cli = self.peer.create_client(Trigger, '/driver_node/clear_fault')
        self.home_cli = self.peer.create_client(Trigger, '/driver_node/home')
        self.change_cli = self.peer.create_client(ChangeState, '/driver_node/change_state')
        self.get_state_cli = self.peer.create_client(GetState, '/driver_node/get_state')
        self.executor = make_executor(
            executor or os.environ.get('HEDRA_TEST_EXECUTOR') or 'single', context=self.ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)

    def close(self):
        """Destroy everything (also when a test failed half-way)."""
        try:
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: B902
            pass
        try:
            self.node.release('test teardown')
        except Exception:  # noqa: B902
            pass
        self.node.destroy_node()
        self.peer.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self.board.stop()
        # Collect the rclpy objects now, in this process: a process forked later (flake8's
        # workers) would otherwise garbage-collect them and crash.
        self.node = self.peer = self.executor = None
        gc.collect()

    # -------------------------------------------------------------- spinning

    def spin_for(self, seconds):
        """Spin for ``seconds``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    def spin_until(self, predicate, timeout=5.0, what='condition'):
        """Spin until ``predicate()`` or fail after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            self.executor.spin_once(timeout_sec=0.005)
        if predicate():
            return
        raise AssertionError(f'{what} not reached within {timeout} s; driver '
                             f'{self.node.safety.state} ({self.node.safety.reason}); '
                             f'board {self.board.status()}')

    def call(self, client, request, timeout=5.0):
        """Call a service and return its response."""
        assert client.wait_for_service(timeout_sec=timeout)
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f'{client.srv_name} response')
        return future.result()

    # -------------------------------------------------------------- actions

    def up(self):
        """Configure and activate through the trigger API."""
        from rclpy.lifecycle import TransitionCallbackReturn
        assert self.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert self.node.trigger_activate() == TransitionCallbackReturn.SUCCESS

    def change_state(self, transition_id):
        """Request a lifecycle transition over ~/change_state."""
        req = ChangeState.Request()
        req.transition = Transition(id=transition_id)
        return self.call(self.change_cli, req).success

    def get_state(self):
        """Lifecycle state label over ~/get_state."""
        return self.call(self.get_state_cli, GetState.Request()).current_state.label

    def enable(self, on=True):
        """Call ~/enable."""
        return self.call(self.enable_cli, SetBool.Request(data=on))

    def clear_fault(self):
        """Call ~/clear_fault."""
        return self.call(self.clear_cli, Trigger.Request())

    def home(self):
        """Call ~/home."""
        return self.call(self.home_cli, Trigger.Request())

    def stamp(self, age=0.0):
        """Header stamp ``age`` s in the past."""
        now = self.node.get_clock().now().nanoseconds - int(age * 1e9)
        from builtin_interfaces.msg import Time
        return Time(sec=now // 10 ** 9, nanosec=now % 10 ** 9)

    def cable(self, lengths, status=CableCommand.OK, age=0.0, names=None):
        """Publish a CableCommand."""
        msg = CableCommand()
        msg.header.stamp = self.stamp(age)
        msg.status = status
        msg.actuator_names = list(names if names is not None else lengths.keys())
        msg.actuator_rest_lengths = [float(v) for v in lengths.values()]
        self.cable_pub.publish(msg)

    def actuator(self, names, targets, kind=ActuatorCommand.KIND_REST_LENGTH, age=0.0,
                 max_speeds=(), max_currents=()):
        """Publish an ActuatorCommand."""
        msg = ActuatorCommand()
        msg.header.stamp = self.stamp(age)
        msg.names = list(names)
        msg.targets = [float(t) for t in targets]
        msg.kind = kind
        msg.max_speeds = [float(v) for v in max_speeds]
        msg.max_currents = [float(v) for v in max_currents]
        self.act_pub.publish(msg)

    def estop(self, pressed):
        """Publish on /hedra/estop."""
        self.estop_pub.publish(Bool(data=pressed))

    # -------------------------------------------------------------- observations

    def state(self):
        """Driver safety state."""
        return self.node.safety.state

    def positions(self):
        """Return the board motor positions in counts, straight from the mock."""
        return [m.position for m in self.board.status().motors]

    def enabled(self):
        """Board motor enabled flags, straight from the mock."""
        return [m.enabled for m in self.board.status().motors]

    def counts(self, name, length):
        """Return the counts of ``length`` for actuator ``name``."""
        return self.node.calibration.by_name()[name].length_to_counts(length)
