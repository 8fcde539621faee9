"""
ROS 2 node ``motion_node``: the MoveTo action server, the one publisher of arm motion.

- serves ``/hedra/move_to`` (hedra_msgs/action/MoveTo), one goal at a time: a new goal
  preempts the running one (which ends ABORTED, "preempted") and starts from where the robot
  is; cancel holds the actuators at their current rest lengths;
- plans with :class:`hedra_ik.motion.MotionPlanner` from the actuators' rest lengths of
  ``/hedra/joint_states`` (the driver's encoders) to the goal, then streams the plan as
  ``/hedra/cable_command`` (status OK only) at ``stream_rate``, publishes feedback at
  ``feedback_rate``, and judges arrival on ``/hedra/ee_pose_estimate`` (estimate_node) with
  the goal's tolerances (:class:`hedra_ik.moveto.PlanRun`), and on
  ``/hedra/estimate_residual`` and ``/hedra/ee_pose_moving`` when estimate_node publishes
  them (the bodies at rest);
- aborts at its next pass (one stream period) when ``/hedra/estop`` is pressed or
  ``/hedra/board_status`` reports a fault, an e-stop, disabled motors or a lost link, or
  when the driver falls silent for ``state_timeout``; nothing is streamed after that;
- ``/hedra/goal_pose`` (PoseStamped, mode POSE) and ``/hedra/goal_point`` (PointStamped,
  mode POSITION) become MoveTo goals of this same server (sent by the node's own action
  client), so a topic goal is planned and ramped like any other; the same target again
  while it is being served is ignored (a planner may repeat its goal).

The decisions (goal checks, errors, arrival, driver health) live in :mod:`hedra_ik.moveto`.
Parameters: see :data:`FLOAT_PARAMETERS` and ``profile``, ``calibration_file``.
"""

import math
import threading
import time

from geometry_msgs.msg import PointStamped, Pose, PoseStamped
from hedra_msgs.action import MoveTo
from hedra_msgs.msg import BoardStatus, CableCommand
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.action import ActionClient, ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from hedra_common.executors import HandOverExecutor, run_node
from hedra_common.qos import COMMAND_QOS, ESTOP_QOS
from hedra_ik import moveto
from hedra_ik.ik_interface import solver_for
from hedra_ik.motion import MotionGoal
from hedra_ik.planner_process import PlannerProcess, PlannerProcessError
from hedra_ik.solver import BASE_FRAME

ACTION_NAME = '/hedra/move_to'
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE)
RESULT_CODES = {name: getattr(MoveTo.Result, name) for name in moveto.OUTCOMES}
PHASE_CODES = {moveto.PLANNING: MoveTo.Feedback.PHASE_PLANNING,
               moveto.MOVING: MoveTo.Feedback.PHASE_MOVING,
               moveto.SETTLING: MoveTo.Feedback.PHASE_SETTLING}

# name: (default, description, (min, max))
FLOAT_PARAMETERS = {
    'stream_rate': (50.0, 'Hz, CableCommands along the plan (and checks of the goal)',
                    (50.0, 500.0)),
    'feedback_rate': (10.0, 'Hz, MoveTo feedback', (10.0, 100.0)),
    'settle_time': (0.3, 's every pose estimate must stay within the tolerances after the '
                    'path ends before the goal is REACHED', (0.0, 10.0)),
    'settle_timeout': (5.0, 's after the path ends without settling before TIMEOUT',
                       (0.1, 120.0)),
    'default_timeout': (60.0, 's, a goal\'s timeout when it gives 0', (1.0, 3600.0)),
    'estimate_timeout': (1.0, 's without a pose estimate while moving before ABORTED',
                         (0.05, 10.0)),
    'state_timeout': (0.5, 's without joint states or board status: the driver or its link '
                      'is lost (ABORTED)', (0.05, 10.0)),
    'tension_tolerance': (0.0, 'N, REACHED also needs every actuator\'s measured tension '
                          'within this of the pose estimate\'s (/hedra/estimate_residual) for '
                          'settle_time: the bodies have come to rest (0: not judged; for '
                          'tension measurements that match the model, e.g. the simulation)',
                          (0.0, 100.0)),
    'settle_gain': (0.0, '1/s, after the path: integral correction of the commanded rest '
                    'lengths by the encoders\' error to the plan\'s end (a proportional '
                    'position loop holds a loaded cable short of its target; 0: none)',
                    (0.0, 20.0)),
    'max_settle_correction': (0.002, 'm, bound of that correction per actuator',
                              (0.0, 0.01)),
    'still_speed': (5e-4, 'm/s: the correction integrates only while every actuator is '
                    'slower (the motors have caught up with the end; above the resolution of '
                    'the joint states\' speeds: a holding motor reads 0 or one step, 0.16 mm/s '
                    'on the simulated prototype)', (1e-7, 1.0)),
    'max_path_deviation': (0.01, 'm, largest distance of the pose estimate from the planned '
                           'end-effector path before ABORTED (another branch)', (1e-3, 1.0)),
    'default_speed_scale': (0.3, 'fraction of the cable speeds for a goal that gives 0: on the '
                            'simulated prototype a 42 deg bend at the full 0.03 m/s of the '
                            'calibration ends on another equilibrium branch (the motion is '
                            'not quasi-static); at 0.3 it follows the plan', (0.01, 1.0)),
    'min_actuator_tension': (2.0, 'N, every waypoint keeps every actuator at least this taut',
                             (0.0, 100.0)),
    'max_cable_speed': (0.03, 'm/s, every actuator\'s cable speed when calibration_file is '
                        'empty', (1e-4, 1.0)),
}
STRING_PARAMETERS = {
    'profile': ('paper_sim', 'hedra_ik profile: built-in name (paper_sim, prototype) or a '
                'YAML path'),
    'calibration_file': ('', 'hedra_driver calibration YAML: its max_cable_speed bounds each '
                         'actuator\'s speed and its min/max_rest_length the travel no plan '
                         'leaves (empty: max_cable_speed for every actuator, no travel '
                         'limit)'),
}


def drive_train(calibration_file, actuator_names, default_speed):
    """
    Return (``{actuator: m/s}``, ``{name: (shortest, longest)}``) from the driver calibration.

    Speeds are the calibration's ``max_cable_speed`` (else ``default_speed``); travel is
    every calibrated motor's ``min_rest_length`` .. ``max_rest_length`` (empty without a
    calibration: the driver then has none either).
    """
    if not calibration_file:
        return {name: float(default_speed) for name in actuator_names}, {}
    from hedra_driver.mapping import load_calibration
    by_name = load_calibration(calibration_file).by_name()
    missing = [n for n in actuator_names if n not in by_name]
    if missing:
        raise ValueError(f'{calibration_file}: no actuator {", ".join(missing)}')
    speeds = {n: float(by_name[n].max_cable_speed) for n in actuator_names}
    travel = {n: (float(a.min_rest_length), float(a.max_rest_length))
              for n, a in by_name.items()}
    return speeds, travel


def _travel_text(travel, names):
    spans = [f'{travel[n][0] * 1000:.0f}..{travel[n][1] * 1000:.0f}' for n in names if n in travel]
    return f'{", ".join(spans)} mm' if spans else 'unbounded'


def _pose(position, quat):
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    (pose.orientation.x, pose.orientation.y, pose.orientation.z,
     pose.orientation.w) = (float(v) for v in quat)
    return pose


class MotionNode(Node):
    """MoveTo action server (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters, build the planner and create the interfaces."""
        super().__init__('motion_node', **kwargs)
        for name, (default, text, (low, high)) in FLOAT_PARAMETERS.items():
            self.declare_parameter(name, float(default), ParameterDescriptor(
                description=text, read_only=True, floating_point_range=[
                    FloatingPointRange(from_value=low, to_value=high, step=0.0)]))
        for name, (default, text) in STRING_PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=text,
                                                                      read_only=True))
        p = self._param
        self.model = solver_for(p('profile')).model  # refuses a bad profile here
        self.actuator_names = list(self.model.actuator_names)
        speeds, travel = drive_train(p('calibration_file'), self.actuator_names,
                                     p('max_cable_speed'))
        self.planner = PlannerProcess(p('profile'), speeds, p('min_actuator_tension'),
                                      travel)
        try:
            self.planner.wait_ready(timeout=300.0)
        except Exception:
            self.planner.close()
            raise
        tolerances = self.model.tolerances  # a goal's zero tolerance: the profile's
        self.defaults = moveto.Defaults(tolerances['goal_position'], tolerances['goal_angle'],
                                        p('default_timeout'), p('default_speed_scale'))
        self.run_settings = moveto.RunSettings(p('settle_time'), p('settle_timeout'),
                                               p('estimate_timeout'), p('max_path_deviation'),
                                               p('tension_tolerance'), p('settle_gain'),
                                               p('max_settle_correction'), p('still_speed'))
        self.period = 1.0 / p('stream_rate')
        self.feedback_period = 1.0 / p('feedback_rate')

        self._lock = threading.Lock()   # the one active goal, and what may publish for it
        self._goal_handle = None
        self._state_lock = threading.Lock()  # what the driver and estimate_node last said
        self.watch = moveto.DriverWatch(p('state_timeout'))
        self._rest_lengths = None       # {actuator: m} of the newest joint state
        self._speeds = None             # {actuator: m/s} of it (None: not given)
        self._estimate = None           # (seq, receive time, PoseStamped)
        self._estimate_seq = 0
        self._residual = None           # (seq, receive time, effort list, stamp)
        self._moving = None             # (seq, receive time, PoseStamped, stamp)
        self._moving_seq = 0
        self._residual_seq = 0
        self._last_command_time = -math.inf
        self._wake = threading.Event()  # set by e-stop / status / new goal: check at once
        self.commands_sent = 0

        group = ReentrantCallbackGroup()
        self._cmd_pub = self.create_publisher(CableCommand, '/hedra/cable_command', COMMAND_QOS)
        self.create_subscription(JointState, '/hedra/joint_states', self._on_joint_states,
                                 STATE_QOS, callback_group=group)
        self.create_subscription(PoseStamped, '/hedra/ee_pose_estimate', self._on_estimate,
                                 STATE_QOS, callback_group=group)
        self.create_subscription(JointState, '/hedra/estimate_residual', self._on_residual,
                                 STATE_QOS, callback_group=group)
        self.create_subscription(PoseStamped, '/hedra/ee_pose_moving', self._on_moving,
                                 STATE_QOS, callback_group=group)
        self.create_subscription(BoardStatus, '/hedra/board_status', self._on_board_status,
                                 STATE_QOS, callback_group=group)
        self.create_subscription(Bool, '/hedra/estop', self._on_estop, ESTOP_QOS,
                                 callback_group=group)
        self.create_subscription(PoseStamped, '/hedra/goal_pose', self._on_goal_pose,
                                 COMMAND_QOS, callback_group=group)
        self.create_subscription(PointStamped, '/hedra/goal_point', self._on_goal_point,
                                 COMMAND_QOS, callback_group=group)
        self._server = ActionServer(
            self, MoveTo, ACTION_NAME, execute_callback=self._execute,
            goal_callback=self._on_goal_request, handle_accepted_callback=self._on_accepted,
            cancel_callback=self._on_cancel, callback_group=group)
        self._client = ActionClient(self, MoveTo, ACTION_NAME, callback_group=group)
        self.get_logger().info(
            f'motion_node ready: profile {self.model.name}, actuators '
            f'{", ".join(self.actuator_names)}, cable speeds '
            f'{", ".join(f"{v:g}" for v in speeds.values())} m/s, travel '
            f'{_travel_text(travel, self.actuator_names)}, stream '
            f'{p("stream_rate"):g} Hz')

    def _param(self, name):
        return self.get_parameter(name).value

    # ------------------------------------------------------------------ inputs
    def _on_joint_states(self, msg):
        values = dict(zip(msg.name, msg.position))
        if not all(n in values for n in self.actuator_names):
            return
        lengths = {n: float(values[n]) for n in self.actuator_names}
        if not all(math.isfinite(v) for v in lengths.values()):
            return
        speeds = None
        if len(msg.velocity) == len(msg.name):
            speeds = dict(zip(msg.name, msg.velocity))
            speeds = {n: float(speeds[n]) for n in self.actuator_names}
        with self._state_lock:
            self._rest_lengths = lengths
            self._speeds = speeds
            self.watch.joint_state(time.monotonic())

    def _on_estimate(self, msg):
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._state_lock:
            self._estimate_seq += 1
            self._estimate = (self._estimate_seq, time.monotonic(), msg, stamp)

    def _on_moving(self, msg):
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._state_lock:
            self._moving_seq += 1
            self._moving = (self._moving_seq, time.monotonic(), msg, stamp)

    def _on_residual(self, msg):
        values = dict(zip(msg.name, msg.effort))
        if not all(n in values for n in self.actuator_names):
            return
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._state_lock:
            self._residual_seq += 1
            self._residual = (self._residual_seq, time.monotonic(),
                              [float(values[n]) for n in self.actuator_names], stamp)

    def _on_board_status(self, msg):
        with self._state_lock:
            before = self.watch.problem(time.monotonic())
            self.watch.board_status(time.monotonic(), msg.link_state == BoardStatus.LINK_CONNECTED,
                                    msg.driver_state, msg.fault_reason)
            changed = self.watch.problem(time.monotonic()) != before
        if changed:
            self._wake.set()

    def _on_estop(self, msg):
        with self._state_lock:
            self.watch.estop_pressed(msg.data)
        if msg.data:
            self._wake.set()

    def _ros_now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _problem(self):
        with self._state_lock:
            return self.watch.problem(time.monotonic())

    def _current(self):
        """Return (rest lengths dict or None, newest estimate PoseStamped or None)."""
        with self._state_lock:
            return (dict(self._rest_lengths) if self._rest_lengths else None,
                    self._estimate[2] if self._estimate else None)

    # ------------------------------------------------------------------ topic goals
    @staticmethod
    def _same_target(a, b):
        """Tell whether two MoveTo goals ask for the same target in the same mode."""
        pa, qa = a.target.pose.position, a.target.pose.orientation
        pb, qb = b.target.pose.position, b.target.pose.orientation
        return (a.mode == b.mode and a.target.header.frame_id == b.target.header.frame_id and
                (pa.x, pa.y, pa.z, qa.x, qa.y, qa.z, qa.w) ==
                (pb.x, pb.y, pb.z, qb.x, qb.y, qb.z, qb.w))

    def _send_own_goal(self, goal, what):
        with self._lock:  # the same goal again (a planner repeating itself) does not restart
            active = self._goal_handle
            if active is not None and active.is_active and \
                    self._same_target(active.request, goal):
                return
        if not self._client.wait_for_server(timeout_sec=2.0):
            self.get_logger().error(f'{what} dropped: {ACTION_NAME} not available')
            return
        future = self._client.send_goal_async(goal)
        future.add_done_callback(lambda f: self._own_goal_sent(f, what))

    def _own_goal_sent(self, future, what):
        handle = future.result()
        if handle is None or not handle.accepted:
            self.get_logger().warning(f'{what} not accepted')
            return
        handle.get_result_async().add_done_callback(lambda f: self._own_goal_done(f, what))

    def _own_goal_done(self, future, what):
        result = future.result().result
        name = moveto.OUTCOMES[result.code] if result.code < len(moveto.OUTCOMES) else '?'
        text = f'{what}: {name} {result.message}'.rstrip()
        if name == moveto.REACHED:
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)

    def _on_goal_pose(self, msg):
        self._send_own_goal(MoveTo.Goal(target=msg, mode=MoveTo.Goal.MODE_POSE),
                            '/hedra/goal_pose goal')

    def _on_goal_point(self, msg):
        target = PoseStamped()
        target.header = msg.header
        target.pose.position = msg.point
        self._send_own_goal(MoveTo.Goal(target=target, mode=MoveTo.Goal.MODE_POSITION),
                            '/hedra/goal_point goal')

    # ------------------------------------------------------------------ action callbacks
    def _on_goal_request(self, goal):
        return GoalResponse.ACCEPT  # checked in execute: a bad goal ends INVALID_GOAL

    def _on_accepted(self, goal_handle):
        with self._lock:
            old = self._goal_handle
            if old is not None and old.is_active:
                old.abort()  # its execute loop sees it inactive and ends "preempted"
            self._goal_handle = goal_handle
        self._wake.set()
        goal_handle.execute()

    def _on_cancel(self, goal_handle):
        self._wake.set()
        return CancelResponse.ACCEPT

    # ------------------------------------------------------------------ execution
    def _publish(self, goal_handle, lengths, target, plan=None, t=0.0, message=''):
        """Publish one OK CableCommand if ``goal_handle`` is still the active goal."""
        msg = CableCommand()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = BASE_FRAME
        msg.goal = target
        msg.status = CableCommand.OK
        msg.message = message
        msg.actuator_names = list(lengths)
        msg.actuator_rest_lengths = [float(v) for v in lengths.values()]
        if plan is not None:
            tensions, position, quat = moveto.plan_prediction(plan, t)
            msg.actuator_tensions = tensions
            msg.predicted_ee_pose = _pose(position, quat)
            cables = plan.sample_cables(t)
            if cables:
                msg.cable_names = list(cables)
                msg.cable_rest_lengths = [float(v) for v in cables.values()]
        with self._lock:
            if self._goal_handle is not goal_handle or not goal_handle.is_active:
                return False
            self._cmd_pub.publish(msg)
            self._last_command_time = time.monotonic()
            self.commands_sent += 1
        return True

    def _hold(self, goal_handle, target, why):
        """Command the actuators' current rest lengths: the motors stop where they are."""
        lengths, _ = self._current()
        if lengths is not None and not self._problem():
            self._publish(goal_handle, lengths, target, message=f'hold: {why}')

    def _result(self, goal_handle, request, target, code, message, accepted, plan=None):
        """End the goal with ``code`` and return its Result."""
        result = MoveTo.Result(code=RESULT_CODES[code], message=message)
        result.elapsed = time.monotonic() - accepted
        _, estimate = self._current()
        if estimate is not None:
            result.final_pose = estimate
            if request is not None:
                p, q = estimate.pose.position, estimate.pose.orientation
                result.position_error, result.angle_error = moveto.pose_error(
                    request.mode, request.position, request.orientation_xyzw,
                    (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
        if plan is not None and plan.nearest_pose is not None:
            result.has_nearest_reachable_pose = True
            result.nearest_reachable_pose = _pose(*plan.nearest_pose)
        with self._lock:
            if goal_handle.is_active:
                if code == moveto.REACHED:
                    goal_handle.succeed()
                elif code == moveto.CANCELED and goal_handle.is_cancel_requested:
                    goal_handle.canceled()
                else:
                    goal_handle.abort()
            if self._goal_handle is goal_handle:
                self._goal_handle = None
                if code == moveto.REACHED:
                    # at rest on its last command: a next goal needs no hold, which would
                    # command the encoders' rest lengths, a loaded cable's position loop
                    # error short of that command (the settling correction lost)
                    self._last_command_time = -math.inf
        text = (f'MoveTo {code} after {result.elapsed:.2f} s: error '
                f'{result.position_error * 1e3:.2f} mm {math.degrees(result.angle_error):.2f} '
                'deg' + (f'; {message}' if message else ''))
        if code == moveto.REACHED:
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)
        return result

    def _feedback(self, goal_handle, request, phase, fraction):
        fb = MoveTo.Feedback(phase=PHASE_CODES[phase], path_fraction=float(fraction))
        _, estimate = self._current()
        if estimate is not None:
            fb.estimated_pose = estimate
            p, q = estimate.pose.position, estimate.pose.orientation
            fb.remaining_distance, fb.remaining_angle = moveto.pose_error(
                request.mode, request.position, request.orientation_xyzw, (p.x, p.y, p.z),
                (q.x, q.y, q.z, q.w))
        goal_handle.publish_feedback(fb)

    def _execute(self, goal_handle):
        accepted = time.monotonic()
        goal = goal_handle.request
        target = goal.target
        p, q = target.pose.position, target.pose.orientation
        if time.monotonic() - self._last_command_time < 1.0:
            self._hold(goal_handle, target, 'new goal')  # preempted a moving goal
        try:
            request = moveto.parse_request(
                target.header.frame_id, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w), goal.mode,
                goal.position_tolerance, goal.angle_tolerance, goal.speed_scale, goal.timeout,
                self.defaults)
        except moveto.GoalError as exc:
            return self._result(goal_handle, None, target, moveto.INVALID_GOAL, str(exc),
                                accepted)
        self._feedback(goal_handle, request, moveto.PLANNING, 0.0)
        problem = self._problem()
        start, estimate = self._current()
        if problem or start is None:
            return self._result(goal_handle, request, target, moveto.ABORTED,
                                f'not moving: {problem or "no joint states"}', accepted)
        motion_goal = MotionGoal(
            position=request.position, orientation_xyzw=request.orientation_xyzw,
            mode=request.mode, position_tolerance=request.position_tolerance,
            angle_tolerance=request.angle_tolerance)
        start_pose = None
        if estimate is not None:  # the branch the robot is on: the estimate's
            ep, eq = estimate.pose.position, estimate.pose.orientation
            start_pose = ((ep.x, ep.y, ep.z), (eq.x, eq.y, eq.z, eq.w))
        left = request.timeout - (time.monotonic() - accepted)
        try:
            plan = self.planner.plan(start, motion_goal, request.speed_scale,
                                     timeout=max(0.1, left), start_pose=start_pose)
        except TimeoutError:
            return self._result(goal_handle, request, target, moveto.TIMEOUT,
                                f'no plan within the timeout of {request.timeout:g} s',
                                accepted)
        except PlannerProcessError as exc:
            return self._result(goal_handle, request, target, moveto.ABORTED, str(exc),
                                accepted)
        if goal_handle.is_cancel_requested:
            return self._result(goal_handle, request, target, moveto.CANCELED,
                                'canceled while planning: nothing moved', accepted)
        if not goal_handle.is_active:
            return self._result(goal_handle, request, target, moveto.ABORTED,
                                'preempted by a newer goal while planning', accepted)
        if plan.code != 'OK':
            code = moveto.INVALID_GOAL if plan.code == 'INVALID_GOAL' else moveto.UNREACHABLE
            return self._result(goal_handle, request, target, code,
                                f'{plan.code}: {plan.message}', accepted, plan)
        return self._follow(goal_handle, request, target, plan, accepted)

    def _follow(self, goal_handle, request, target, plan, accepted):
        """Stream ``plan`` and judge it until it ends; return the Result."""
        run = moveto.PlanRun(plan, request, time.monotonic(), self.run_settings, accepted)
        started = self._ros_now()  # estimates of joint states older than this are not judged
        seen = self._estimate_seq
        seen_residual = self._residual_seq
        seen_moving = self._moving_seq
        next_feedback = 0.0
        while True:
            now = time.monotonic()
            if not goal_handle.is_active:
                return self._result(goal_handle, request, target, moveto.ABORTED,
                                    'preempted by a newer goal', accepted)
            problem = self._problem()
            if problem:  # the driver stopped the motors itself: command nothing more
                return self._result(goal_handle, request, target, moveto.ABORTED, problem,
                                    accepted)
            if goal_handle.is_cancel_requested:
                self._hold(goal_handle, target, 'canceled')
                return self._result(goal_handle, request, target, moveto.CANCELED,
                                    'canceled: holding the current rest lengths', accepted)
            with self._state_lock:
                estimate = self._estimate
                residual = self._residual
                moving = self._moving
                lengths = dict(self._rest_lengths) if self._rest_lengths else None
                speeds = self._speeds
            if lengths is not None:
                run.observe_lengths(now, lengths, speeds)
            if residual is not None and residual[0] != seen_residual and \
                    residual[3] >= started:
                seen_residual = residual[0]
                run.observe_residual(residual[1], residual[2])
            if moving is not None and moving[0] != seen_moving and moving[3] >= started:
                seen_moving = moving[0]
                pos, ori = moving[2].pose.position, moving[2].pose.orientation
                run.observe_moving(moving[1], (pos.x, pos.y, pos.z),
                                   (ori.x, ori.y, ori.z, ori.w))
            if estimate is not None and estimate[0] != seen and estimate[3] >= started:
                seen = estimate[0]
                pos, ori = estimate[2].pose.position, estimate[2].pose.orientation
                run.observe(estimate[1], (pos.x, pos.y, pos.z),
                            (ori.x, ori.y, ori.z, ori.w))
            outcome, message = run.outcome(now)
            if outcome == moveto.TIMEOUT:
                self._hold(goal_handle, target, 'timeout')
            if outcome is not None:
                return self._result(goal_handle, request, target, outcome, message, accepted)
            phase = run.phase(now)
            self._publish(goal_handle, run.command(now), target, plan, run.elapsed(now),
                          f'MoveTo {phase} {run.progress(now):.3f}')
            if now >= next_feedback:
                self._feedback(goal_handle, request, phase, run.progress(now))
                next_feedback = now + self.feedback_period
            self._wake.wait(max(0.0, now + self.period - time.monotonic()))
            self._wake.clear()

    def destroy_node(self):
        """Destroy the action server and client, then the node."""
        self._server.destroy()
        self._client.destroy()
        self.planner.close()
        super().destroy_node()


def main(args=None):
    """
    Run the node until shutdown (a bad profile or calibration: one line, exit 1).

    Its MoveTo execute loop holds a thread while the subscriptions go on: threads, on
    hedra_common's HandOverExecutor (rclpy's MultiThreadedExecutor busy-waits handing out).
    """
    run_node('motion_node', MotionNode, lambda: HandOverExecutor(num_threads=4),
             refusals=(RuntimeError, OSError), bad_input=(ValueError, ParameterException),
             args=args)


if __name__ == '__main__':
    main()
