"""
ROS 2 node ``estimate_node``: encoder rest lengths in, estimated end-effector pose out.

Subscribes ``/hedra/joint_states`` (sensor_msgs/JointState from hedra_driver: ``position`` is
each actuator's clustered rest length, m; keep-last 1, so a slow estimate never builds a
backlog and the newest state wins), runs the forward statics of
:class:`hedra_ik.pose_estimate.PoseEstimator` (passive cables as built; it follows the robot's
equilibrium branch from the last estimate, or from upright after a start) on every message and
publishes ``/hedra/ee_pose_estimate`` (PoseStamped, frame ``hedra_base``, stamped with the
joint state's stamp) and, when someone listens, ``/hedra/estimate_markers`` (MarkerArray,
bars and cables coloured by tension). A joint state without every actuator, with a
non-finite value, or without a stable equilibrium publishes nothing and logs the reason.

When the joint state carries every actuator's tension (``effort``, N, from the motor
currents), it also publishes ``/hedra/estimate_residual`` (sensor_msgs/JointState, same
stamp: ``position`` the rest lengths used, ``effort`` the measured minus the estimated
tension, N): motion_node waits on it for the robot to come to rest. With
``branch_residual`` > 0, a residual above it on some actuator for ``branch_time`` while
every motor stands still means the robot rests on another equilibrium than the estimate's:
the estimate is solved again from other starts (:meth:`PoseEstimator.relocate`) and
follows the one whose tensions match, with a warning.

The pose estimate is where the robot rests at these rest lengths; the bodies lag it (on
soft poses for seconds). With a damping model (``body_damping``, ``body_angular_damping``,
``cable_damping_ratio``: :class:`hedra_ik.pose_estimate.DampedPose`) it also publishes
``/hedra/ee_pose_moving`` (PoseStamped, same stamp): where that model puts the
end-effector now, moved on by the robot's time: the joint states' stamps scaled by the
board's clock (``board_uptime`` of ``/hedra/board_status`` against its stamps; a simulated
board that falls behind the wall clock slows its physics down, and the model with it).
motion_node's REACHED waits for it.

Parameters: ``profile`` (built-in name or YAML path; default ``prototype``), the damping
model's arrays (N s/m and N m s/rad per free body, or one value for all; 0: no model, no
topic) and :data:`FLOAT_PARAMETERS`.
"""

import collections
import time

from geometry_msgs.msg import PoseStamped
from hedra_msgs.msg import BoardStatus
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from hedra_common.executors import run_node
from hedra_ik.ik_node import pose_msg, markers_from_result
from hedra_ik.pose_estimate import DampedPose, PoseEstimator
from hedra_ik.solver import BASE_FRAME
import numpy as np

STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE)
# name: (default, description, (min, max))
FLOAT_PARAMETERS = {
    'branch_residual': (0.0, 'N, a measured tension this far from the estimate\'s for '
                        'branch_time with the motors still: solve the estimate again from '
                        'other starts (0: never)', (0.0, 1000.0)),
    'branch_time': (3.0, 's the residual must last (longer than the bodies take to settle '
                    'after their motors)', (0.1, 600.0)),
    'still_speed': (5e-4, 'm/s, every actuator slower than this: the motors stand still '
                    '(above the speeds\' resolution: a holding motor reads 0 or one step, '
                    '0.16 mm/s on the simulated prototype)', (1e-7, 1.0)),
    'cable_damping_ratio': (0.0, 'damping model: every cable\'s stretch rate damped by '
                            'c = 2 ratio sqrt(K m), m the lightest free body\'s mass',
                            (0.0, 100.0)),
}
MOVING_RESET = 0.1  # m: a damping model this far from the estimate has lost it; restart
ARRAY_PARAMETERS = {
    'body_damping': 'damping model: N s/m on each free body\'s velocity (one value: all '
                    'bodies; 0: no model)',
    'body_angular_damping': 'damping model: N m s/rad on each free body\'s angular '
                            'velocity (one value: all bodies)',
}


class EstimateNode(Node):
    """Pose estimate node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Build the estimator of the ``profile`` parameter and the interfaces."""
        super().__init__('estimate_node', **kwargs)
        profile = self.declare_parameter('profile', 'prototype', ParameterDescriptor(
            description='built-in profile name (paper_sim, prototype) or a YAML path',
            read_only=True)).value
        for name, (default, text, (low, high)) in FLOAT_PARAMETERS.items():
            self.declare_parameter(name, float(default), ParameterDescriptor(
                description=text, read_only=True, floating_point_range=[
                    FloatingPointRange(from_value=low, to_value=high, step=0.0)]))
        for name, text in ARRAY_PARAMETERS.items():
            self.declare_parameter(name, [0.0], ParameterDescriptor(
                type=ParameterType.PARAMETER_DOUBLE_ARRAY, description=text, read_only=True))
        p = self._param
        self.branch_residual = p('branch_residual')
        self.branch_time = p('branch_time')
        self.still_speed = p('still_speed')
        self.estimator = PoseEstimator(profile)
        moving = DampedPose(self.estimator.uik, list(p('body_damping')),
                            list(p('body_angular_damping')), p('cable_damping_ratio'))
        self.moving = moving if moving.damped else None
        self._moving_time = None
        self._board_times = collections.deque()  # (stamp s, board uptime s), the last 2 s
        self.count = 0
        self.failures = 0
        self.relocations = 0
        self.last = None
        self._off_since = None
        self._last_relocation = -float('inf')
        self._pose_pub = self.create_publisher(PoseStamped, '/hedra/ee_pose_estimate', 10)
        self._residual_pub = self.create_publisher(JointState, '/hedra/estimate_residual', 10)
        self._moving_pub = self.create_publisher(PoseStamped, '/hedra/ee_pose_moving', 10)
        self._marker_pub = self.create_publisher(MarkerArray, '/hedra/estimate_markers', 1)
        self._sub = self.create_subscription(JointState, '/hedra/joint_states', self._on_state,
                                             STATE_QOS)
        if self.moving is not None:
            self.create_subscription(BoardStatus, '/hedra/board_status', self._on_board_status,
                                     10)
        self.get_logger().info(f'estimate_node ready: profile {self.estimator.model.name}, '
                               f'actuators {", ".join(self.estimator.model.actuator_names)}')

    def _on_state(self, msg):
        try:
            lengths = self.estimator.rest_lengths_from_joint_state(msg.name, msg.position)
        except ValueError as exc:
            self._fail(f'joint state refused: {exc}')
            return
        est = self.estimator.estimate(lengths)
        if not est.ok:
            self._fail(f'no estimate ({est.code}): {est.message}')
            return
        stamp = msg.header.stamp
        if stamp.sec == 0 and stamp.nanosec == 0:
            stamp = self.get_clock().now().to_msg()
        tensions = self._measured(msg, 'effort')
        relocated = False
        if tensions is not None:
            off = self.estimator.residual(est, tensions)
            found = self._check_branch(msg, lengths, tensions, off)
            if found is not None:
                est, off, relocated = found, self.estimator.residual(found, tensions), True
            residual = JointState()
            residual.header.stamp = stamp
            residual.name = list(self.estimator.model.actuator_names)
            residual.position = [float(v) for v in lengths]
            residual.effort = [float(v) for v in off]
            self._residual_pub.publish(residual)
        self.count += 1
        self.last = est
        self._pose_pub.publish(self._pose(stamp, est.ee_position, est.ee_quat))
        if self.moving is not None:
            self._move_on(stamp, lengths, est, relocated)
        if self._marker_pub.get_subscription_count() > 0:
            self._marker_pub.publish(markers_from_result(est.result, stamp))

    def _param(self, name):
        return self.get_parameter(name).value

    @staticmethod
    def _pose(stamp, position, quat):
        out = PoseStamped()
        out.header.stamp = stamp
        out.header.frame_id = BASE_FRAME
        out.pose = pose_msg(position, quat)
        return out

    def _on_board_status(self, msg):
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        uptime = msg.board_uptime * 1e-3
        times = self._board_times
        if times and (uptime < times[-1][1] or stamp <= times[-1][0]):
            times.clear()  # the board restarted (or a stamp repeated): start over
        times.append((stamp, uptime))
        while stamp - times[0][0] > 2.0:
            times.popleft()

    def board_rate(self):
        """Return the board's seconds per second of the joint states' stamps (1: unknown)."""
        times = self._board_times
        if len(times) < 2 or times[-1][0] - times[0][0] < 0.2:
            return 1.0
        rate = (times[-1][1] - times[0][1]) / (times[-1][0] - times[0][0])
        return min(max(rate, 0.0), 2.0)

    def _move_on(self, stamp, lengths, est, relocated):
        """Advance the damping model to this joint state's time and publish its pose."""
        t = stamp.sec + stamp.nanosec * 1e-9
        last, self._moving_time = self._moving_time, t
        if last is None or relocated:
            self.moving.reset(est.equilibrium)  # at rest where the estimate is
            dt = 0.0
        else:
            # a gap in the joint states: one bounded step
            dt = min(max(0.0, t - last), 0.1) * self.board_rate()
        if dt > 0.0:
            position, quat, _ = self.moving.step(lengths, dt)
            if not np.all(np.isfinite(position)) or \
                    float(np.linalg.norm(position - est.ee_position)) > MOVING_RESET:
                self.moving.reset(est.equilibrium)
        position, quat = self.moving.ee_pose()
        self._moving_pub.publish(self._pose(stamp, position, quat))

    def _measured(self, msg, field):
        """Return the actuators' values of a JointState field (model order), or None."""
        values = list(getattr(msg, field))
        if len(values) != len(msg.name):
            return None
        by_name = dict(zip(msg.name, values))
        try:
            out = np.array([float(by_name[a]) for a in self.estimator.model.actuator_names])
        except KeyError:
            return None
        return out if np.all(np.isfinite(out)) else None

    def _check_branch(self, msg, lengths, tensions, residual):
        """
        Return a relocated estimate, or None to keep the current one (module docstring).

        :param residual: measured minus the current estimate's tensions (N)
        """
        if self.branch_residual <= 0.0:
            return None
        now = time.monotonic()
        speeds = self._measured(msg, 'velocity')
        still = speeds is not None and bool(np.all(np.abs(speeds) < self.still_speed))
        off = float(np.max(np.abs(residual)))
        if not still or off <= self.branch_residual:
            self._off_since = None
            return None
        if self._off_since is None:
            self._off_since = now
        if now - self._off_since < self.branch_time or \
                now - self._last_relocation < self.branch_time:
            return None
        self._last_relocation = now
        before = self.estimator.last
        found = self.estimator.relocate(lengths, tensions)
        if found is None:
            self.get_logger().warning(
                f'measured tensions {off:.2f} N off the estimate\'s for '
                f'{now - self._off_since:.1f} s, and no other equilibrium matches them',
                throttle_duration_sec=10.0)
            return None
        self.relocations += 1
        self._off_since = None
        moved = float(np.linalg.norm(found.ee_position - before.ee_position))
        self.get_logger().warning(
            f'the robot rests on another equilibrium than the estimate\'s (tensions '
            f'{off:.2f} N off): estimate moved {moved * 1e3:.1f} mm to the one whose '
            f'tensions match within '
            f'{float(np.max(np.abs(self.estimator.residual(found, tensions)))):.2f} N')
        return found

    def _fail(self, text):
        self.failures += 1
        self.get_logger().warning(text, throttle_duration_sec=1.0)


def main(args=None):
    """Run the node until shutdown (a bad profile or parameter: one line, exit 2)."""
    run_node('estimate_node', EstimateNode, refusals=(RuntimeError,),
             bad_input=(ValueError, ParameterException), args=args)


if __name__ == '__main__':
    main()
