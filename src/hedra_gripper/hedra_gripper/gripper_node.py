"""
Gripper node: the Grasp action server of the three-jaw gripper, working through the driver.

- action server ``/hedra/gripper/grasp`` (hedra_msgs/action/Grasp), one goal at a time:
  a new goal preempts the running one (which ends ABORTED), cancel stops the jaws where they
  are;
- publishes ``/hedra/gripper/state`` (hedra_msgs/GripperState) at ``state_rate``;
- commands its motor on ``/hedra/actuator_command`` (hedra_msgs/ActuatorCommand, reliable,
  keep-last 1) and reads it back from ``/hedra/joint_states`` (position of the actuator
  ``actuator_name``, effort = cable tension) and ``/hedra/board_status``;
- aborts a goal with the reason when the driver is disabled, faulted or gone (no joint
  states for ``joint_state_timeout``).  It never opens the serial port.

The driver's position for the gripper actuator maps linearly to the cable pull of the model:
``position = open_position + position_per_pull * pull`` (with ``command_kind`` rest_length
the position is the cable rest length in m, so ``position_per_pull`` is -1: winding the cable
in shortens it; with counts it is the encoder counts per m of pull).  The behaviour itself
lives in :mod:`hedra_gripper.behaviour`, the model in :mod:`hedra_gripper.kinematics`.
"""

import math
import sys
import threading

from hedra_common.executors import HandOverExecutor
from hedra_common.qos import COMMAND_QOS
from hedra_common.safe_yaml import InputError
from hedra_gripper import behaviour as bh
from hedra_gripper.behaviour import BehaviourConfig, GraspBehaviour, Measurement
from hedra_gripper.kinematics import GripperModel, load_geometry
from hedra_msgs.action import Grasp
from hedra_msgs.msg import ActuatorCommand, BoardStatus, GripperState
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                        reliability=ReliabilityPolicy.RELIABLE)

# name: (default, description, (min, max) for floats or None)
FLOAT_PARAMETERS = {
    'open_position': (0.10, 'driver position of the gripper actuator when fully open '
                      '(m of rest length, or counts; hedra_driver calibration: 0.10 m)',
                      (-1e7, 1e7)),
    'position_per_pull': (-1.0, 'driver position units per m of cable pull (-1 for rest '
                          'length: winding in shortens it; counts per m for counts)',
                          (-1e7, 1e7)),
    'goal_tolerance': (0.002, 'm of aperture: the goal is reached within this', (0.0, 0.02)),
    'stall_velocity_threshold': (0.005, 'm/s of aperture: slower than this may be a stall',
                                 (0.0, 0.5)),
    'stall_timeout': (0.25, 's the stall condition must hold', (0.0, 5.0)),
    'stall_effort_threshold': (2.0, 'N of cable tension above the empty-gripper tension '
                               'that counts as a load', (0.0, 100.0)),
    'stall_effort_fraction': (0.9, 'fraction of max_effort that counts as a load',
                              (0.05, 1.0)),
    'closing_lead': (0.0015, 'm of aperture the command leads the measurement while '
                     'closing', (0.0, 0.02)),
    'hold_squeeze': (0.0015, 'm of aperture commanded inside the stall point', (0.0, 0.02)),
    'hold_backoff_speed': (0.01, 'm/s of aperture: the fastest the hold loop moves the '
                           'command', (0.0, 0.5)),
    'hold_gain': (3.0e-4, 'm/s of aperture per N of tension outside the hold band: the '
                  'integral gain of the hold loop (at most hold_backoff_speed)', (0.0, 0.01)),
    'hold_release_fraction': (0.8, 'fraction of max_effort below which the hold squeezes '
                              'again', (0.0, 0.99)),
    'effort_time_constant': (0.05, 's, low-pass of the tension while holding', (0.0, 1.0)),
    'goal_timeout': (10.0, 's before a goal that is neither reached nor stalled aborts',
                     (0.1, 120.0)),
    'default_max_effort': (15.0, 'N of cable tension when a goal gives max_effort 0',
                           (0.1, 200.0)),
    'effort_per_amp': (35.0, 'N of cable tension per A of motor current above free_current '
                       '(the driver calibration\'s tension_per_amp), to turn max_effort into '
                       'the motor current limit (0: send no current limit)', (0.0, 1000.0)),
    'free_current': (0.08, 'A the motor draws without load (the driver calibration\'s '
                     'free_current)', (0.0, 5.0)),
    'current_limit_margin': (1.25, 'motor current limit sent = free_current + margin * '
                             'max_effort / effort_per_amp: a backstop above the tension the '
                             'hold loop keeps (the board latches OVERCURRENT after 100 ms '
                             'above it)', (1.0, 5.0)),
    'max_speed': (0.0, 'm/s of cable pull sent as the speed limit (0: driver default)',
                  (0.0, 1.0)),
    'control_rate': (50.0, 'Hz of the behaviour loop and of commands during a goal',
                     (1.0, 500.0)),
    'state_rate': (20.0, 'Hz of /hedra/gripper/state', (0.5, 200.0)),
    'joint_state_timeout': (0.5, 's without joint states before the driver counts as gone',
                            (0.01, 10.0)),
    'board_status_timeout': (1.0, 's without board status before the driver counts as gone',
                             (0.01, 10.0)),
}
BOOL_PARAMETERS = {
    'allow_stalling': (True, 'a stall on an object ends the goal SUCCEEDED with stalled true '
                       '(false: ABORTED)'),
    'require_board_status': (True, 'treat the driver as gone without /hedra/board_status'),
}
BEHAVIOUR_PARAMETERS = (
    'goal_tolerance', 'stall_velocity_threshold', 'stall_timeout', 'stall_effort_threshold',
    'stall_effort_fraction', 'allow_stalling', 'closing_lead', 'hold_squeeze',
    'hold_backoff_speed', 'hold_gain', 'hold_release_fraction', 'effort_time_constant',
    'goal_timeout')
STRING_PARAMETERS = {
    'geometry_file': ('', 'gripper geometry YAML (empty: share/hedra_gripper/config/'
                      'gripper.yaml)'),
    'actuator_name': ('gripper', 'name of the gripper actuator in the driver calibration'),
    'command_kind': ('rest_length', 'ActuatorCommand kind: rest_length or counts'),
}


class GripperNode(Node):
    """Grasp action server over the driver's actuator command and joint states."""

    def __init__(self, **kwargs):
        """Declare parameters, load the geometry, create topics, timers and the action."""
        super().__init__('gripper_node', **kwargs)
        self._declare_parameters()
        p = self._param
        kind = p('command_kind')
        if kind not in ('rest_length', 'counts'):
            raise ValueError(f'command_kind must be rest_length or counts, got {kind!r}')
        if p('position_per_pull') == 0.0:
            raise ValueError('position_per_pull must not be 0')
        self._kind = (ActuatorCommand.KIND_REST_LENGTH if kind == 'rest_length'
                      else ActuatorCommand.KIND_COUNTS)
        self.model = GripperModel(load_geometry(p('geometry_file') or None))
        config = self._behaviour_config({})
        self.behaviour = GraspBehaviour(config, self._free_tension)
        self._name = p('actuator_name')
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._goal_handle = None
        self._running_key = None  # goal id whose goal the behaviour runs
        self._results = {}
        self._joint = None       # (t received, t stamped, position, effort)
        self._joint_seq = 0      # samples received
        self._fed_seq = 0        # last sample fed to the behaviour
        self._sent = None        # last aperture commanded
        self._board = None       # (t, BoardStatus)
        self._uptimes = {}       # header stamp -> board uptime (ms) of recent board statuses
        self._fed_uptime = None  # board uptime of the last sample fed to the behaviour
        self._output = None
        self._max_effort = p('default_max_effort')

        self._cmd_pub = self.create_publisher(ActuatorCommand, '/hedra/actuator_command',
                                              COMMAND_QOS)
        self._state_pub = self.create_publisher(GripperState, '/hedra/gripper/state', 10)
        sensors = MutuallyExclusiveCallbackGroup()
        self.create_subscription(JointState, '/hedra/joint_states', self._on_joint_states,
                                 SENSOR_QOS, callback_group=sensors)
        self.create_subscription(BoardStatus, '/hedra/board_status', self._on_board_status,
                                 SENSOR_QOS, callback_group=sensors)
        timers = MutuallyExclusiveCallbackGroup()
        self.create_timer(1.0 / p('control_rate'), self._control_step, callback_group=timers)
        self.create_timer(1.0 / p('state_rate'), self._publish_state, callback_group=timers)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._action = ActionServer(
            self, Grasp, '/hedra/gripper/grasp',
            execute_callback=self._execute, goal_callback=self._on_goal,
            handle_accepted_callback=self._on_accepted, cancel_callback=self._on_cancel,
            callback_group=ReentrantCallbackGroup())
        self.get_logger().info(
            f'gripper_node: actuator {self._name!r}, aperture '
            f'{self.model.closed_aperture * 1e3:.1f} ... {self.model.open_aperture * 1e3:.1f} mm')

    # -- parameters --------------------------------------------------------------------
    def _declare_parameters(self):
        for name, (default, text, bounds) in FLOAT_PARAMETERS.items():
            rng = FloatingPointRange(from_value=bounds[0], to_value=bounds[1], step=0.0)
            self.declare_parameter(name, float(default), ParameterDescriptor(
                description=text, floating_point_range=[rng]))
        for name, (default, text) in BOOL_PARAMETERS.items():
            self.declare_parameter(name, bool(default), ParameterDescriptor(description=text))
        for name, (default, text) in STRING_PARAMETERS.items():
            self.declare_parameter(name, str(default), ParameterDescriptor(description=text))

    def _param(self, name):
        return self.get_parameter(name).value

    def _behaviour_config(self, changes):
        """Return a validated BehaviourConfig from the parameters with ``changes`` applied."""
        values = {name: changes.get(name, self._param(name)) for name in BEHAVIOUR_PARAMETERS}
        config = BehaviourConfig(open_aperture=self.model.open_aperture,
                                 closed_aperture=self.model.closed_aperture, **values)
        config.validate()
        return config

    def _on_set_parameters(self, params):
        """Apply behaviour parameters at run time; refuse the ones read only at start."""
        changes = {p.name: p.value for p in params}
        fixed = sorted(set(changes) & set(STRING_PARAMETERS))
        if fixed:
            return SetParametersResult(
                successful=False, reason=f'{", ".join(fixed)}: read at start only')
        try:
            config = self._behaviour_config(changes)
        except (TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if 'position_per_pull' in changes and changes['position_per_pull'] == 0.0:
            return SetParametersResult(successful=False, reason='position_per_pull must not be 0')
        with self._lock:
            self.behaviour.config = config
        return SetParametersResult(successful=True)

    # -- model helpers -----------------------------------------------------------------
    def _free_tension(self, aperture):
        return self.model.holding_tension(self.model.clamp_aperture(aperture), 0.0)

    def _aperture_of_position(self, position):
        pull = (position - self._param('open_position')) / self._param('position_per_pull')
        return self.model.aperture(min(max(pull, 0.0), self.model.max_pull))

    def _position_of_aperture(self, aperture):
        pull = self.model.pull(self.model.clamp_aperture(aperture))
        return self._param('open_position') + self._param('position_per_pull') * pull

    # -- inputs ------------------------------------------------------------------------
    def _on_joint_states(self, msg):
        try:
            i = list(msg.name).index(self._name)
        except ValueError:
            return
        if i >= len(msg.position) or not math.isfinite(msg.position[i]):
            return
        effort = msg.effort[i] if i < len(msg.effort) else math.nan
        now = self._now()
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        t = stamp if stamp > 0.0 else now
        with self._lock:
            if self._joint is not None and t <= self._joint[1]:
                return  # a repeated or out-of-order sample
            self._joint = (now, t, msg.position[i], effort)
            self._joint_seq += 1

    def _on_board_status(self, msg):
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._lock:
            self._board = (self._now(), msg)
            if msg.board_uptime > 0 and stamp > 0.0:
                self._uptimes[stamp] = msg.board_uptime
                while len(self._uptimes) > 50:
                    del self._uptimes[next(iter(self._uptimes))]

    def _now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _last_t(self):
        """Time base of the behaviour: the last sample's time (lock held)."""
        return self._joint[1] if self._joint is not None else self._now()

    def _health(self, now):
        """Return (ok, reason) of the driver for the gripper motor (lock held)."""
        if self._joint is None:
            return False, 'no joint states from the driver yet'
        if now - self._joint[0] > self._param('joint_state_timeout'):
            return False, (f'driver gone: no joint states for '
                           f'{now - self._joint[0]:.2f} s')
        if self._board is None:
            if self._param('require_board_status'):
                return False, 'no board status from the driver yet'
            return True, ''
        t, status = self._board
        if now - t > self._param('board_status_timeout'):
            return False, f'driver gone: no board status for {now - t:.2f} s'
        if status.link_state != BoardStatus.LINK_CONNECTED:
            return False, 'driver has no link to the board'
        if status.driver_state != 'ENABLED':
            reason = f': {status.fault_reason}' if status.fault_reason else ''
            return False, f'driver is {status.driver_state or "not enabled"}{reason}'
        names = list(status.motor_names)
        if self._name in names:
            k = names.index(self._name)
            if k < len(status.fault_flags) and status.fault_flags[k]:
                return False, f'gripper motor fault bits 0x{status.fault_flags[k]:02x}'
            if k < len(status.enabled) and not status.enabled[k]:
                return False, 'gripper motor is disabled'
        return True, ''

    # -- control loop ------------------------------------------------------------------
    def _control_step(self):
        now = self._now()
        with self._lock:
            ok, reason = self._health(now)
            if ok and self._joint_seq == self._fed_seq:
                return  # no new sample: a repeated one would read as zero speed
            self._fed_seq = self._joint_seq
            # hedra_driver publishes joint states on a timer from its latest board STATUS,
            # stamped at publishing; when the board exchange falls behind (loaded host) the
            # same STATUS goes out again under a new stamp.  Its BoardStatus twin carries the
            # same stamp and the board's uptime: a sample of an uptime already fed is a
            # repeat, and fed as new it would read as zero speed (a false stall).
            uptime = self._uptimes.get(self._joint[1]) if self._joint is not None else None
            if ok and uptime is not None and uptime == self._fed_uptime:
                return
            if uptime is not None:
                self._fed_uptime = uptime
            if self._joint is None:
                t, aperture, effort = now, math.nan, math.nan
            else:
                t = self._joint[1] if ok else now
                aperture = self._aperture_of_position(self._joint[2])
                effort = self._joint[3] if math.isfinite(self._joint[3]) else 0.0
            was_active = self.behaviour.active
            age = max(0.0, now - t) if ok else 0.0
            out = self.behaviour.update(Measurement(t, aperture, effort, ok, reason, age))
            self._output = out
            if out.result is not None and self._running_key is not None:
                self._results[self._running_key] = out.result
                self._running_key = None
                self._wake.notify_all()
            holding = out.state == bh.STALLED and out.command != self._sent
            if (was_active or holding) and math.isfinite(out.command):
                self._send(out.command)

    def _send(self, aperture):
        """Publish the actuator command for an aperture (lock held)."""
        self._sent = aperture
        msg = ActuatorCommand()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.names = [self._name]
        msg.targets = [float(self._position_of_aperture(aperture))]
        msg.kind = self._kind
        speed = self._param('max_speed')
        if speed > 0.0:
            msg.max_speeds = [speed * abs(self._param('position_per_pull'))]
        per_amp = self._param('effort_per_amp')
        if per_amp > 0.0:
            margin = self._param('current_limit_margin')
            msg.max_currents = [self._param('free_current')
                                + margin * self._max_effort / per_amp]
        self._cmd_pub.publish(msg)

    def _publish_state(self):
        msg = GripperState()
        msg.header.stamp = self.get_clock().now().to_msg()
        with self._lock:
            out = self._output
            state = self.behaviour.state
        if out is not None:
            msg.aperture = float(out.position)
            msg.effort = float(out.effort)
            msg.object_detected = bool(out.object_detected)
        else:
            msg.aperture = math.nan
            msg.effort = math.nan
        msg.state = state
        msg.state_name = bh.STATE_NAMES[state]
        self._state_pub.publish(msg)

    # -- action ------------------------------------------------------------------------
    def _on_goal(self, goal):
        if not (math.isfinite(goal.position) and math.isfinite(goal.max_effort)
                and goal.max_effort >= 0.0):
            self.get_logger().warn(f'rejecting grasp goal {goal.position}, {goal.max_effort}')
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_accepted(self, goal_handle):
        with self._lock:
            old = self._goal_handle
            if old is not None and old.is_active:
                self.get_logger().info('grasp goal preempted by a new goal')
                old.abort()
            self._goal_handle = goal_handle
            self._wake.notify_all()
        goal_handle.execute()

    def _on_cancel(self, goal_handle):
        return CancelResponse.ACCEPT

    def _execute(self, goal_handle):
        goal = goal_handle.request
        key = bytes(goal_handle.goal_id.uuid)
        max_effort = goal.max_effort or self._param('default_max_effort')
        with self._lock:
            if self._goal_handle is not goal_handle:  # preempted before it started
                return self._result_msg(None, 'preempted by a new goal')
            self._max_effort = max_effort
            self.behaviour.start(self._last_t(), goal.position, max_effort)
            self._running_key = key
            self._results.clear()  # results of earlier goals nobody waits for any more
        period = 1.0 / self._param('control_rate')
        while rclpy.ok(context=self.context):
            with self._lock:
                self._wake.wait(timeout=period)
                if not goal_handle.is_active:
                    self._results.pop(key, None)
                    return self._result_msg(None, 'preempted by a new goal')
                if goal_handle.is_cancel_requested:
                    result = None
                    if self._running_key == key:
                        result = self.behaviour.cancel(self._last_t())
                        self._running_key = None
                    if result is not None and math.isfinite(result.position):
                        self._send(result.position)
                    result = result or self._results.pop(key, None)
                    goal_handle.canceled()
                    return self._result_msg(result, 'canceled')
                result = self._results.pop(key, None)
                out = self._output
                if result is not None:  # end the goal under the lock: no preempt races
                    msg = self._result_msg(result, result.message)
                    if result.outcome == bh.SUCCEEDED:
                        goal_handle.succeed()
                    else:
                        self.get_logger().warn(f'grasp goal aborted: {result.message}')
                        goal_handle.abort()
                    return msg
            if out is not None:
                feedback = Grasp.Feedback()
                feedback.position = float(out.position)
                feedback.effort = float(out.effort)
                feedback.stalled = bool(out.stalled)
                feedback.reached_goal = bool(out.reached_goal)
                goal_handle.publish_feedback(feedback)
        goal_handle.abort()
        return self._result_msg(None, 'shutting down')

    def _result_msg(self, result, message):
        msg = Grasp.Result()
        out = self._output
        if result is not None:
            msg.position, msg.effort = float(result.position), float(result.effort)
            msg.stalled, msg.reached_goal = bool(result.stalled), bool(result.reached_goal)
        elif out is not None:
            msg.position, msg.effort = float(out.position), float(out.effort)
        msg.message = message
        return msg

    def destroy_node(self):
        """Destroy the action server, then the node."""
        self._action.destroy()
        super().destroy_node()


def main(args=None):
    """
    Run the gripper node on a multi-threaded executor; 2 on an invalid configuration.

    The grasp action's execute loop holds a thread while the subscriptions and timers go on,
    so it needs threads: hedra_common's HandOverExecutor, not rclpy's MultiThreadedExecutor,
    whose hand-out loop kept this node's callbacks waiting on an idle machine.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = GripperNode()
        executor = HandOverExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except InputError as exc:  # a bad geometry file: its message names the file and field
        print(f'gripper_node: not starting: {exc}', file=sys.stderr)
        return 2
    except (ValueError, OSError, ParameterException) as exc:  # bad parameters, no file
        print(f'gripper_node: not starting: {type(exc).__name__}: {exc}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
