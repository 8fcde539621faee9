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

Parameters: ``profile`` (built-in name or YAML path; default ``prototype``),
``branch_residual`` (N, 0 = off), ``branch_time`` (s), ``still_speed`` (m/s).
"""

import time

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from hedra_common.executors import run_node
from hedra_ik.ik_node import pose_msg, markers_from_result
from hedra_ik.pose_estimate import PoseEstimator
from hedra_ik.solver import BASE_FRAME
import numpy as np

STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE)


class EstimateNode(Node):
    """Pose estimate node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Build the estimator of the ``profile`` parameter and the interfaces."""
        super().__init__('estimate_node', **kwargs)
        profile = self.declare_parameter('profile', 'prototype', ParameterDescriptor(
            description='built-in profile name (paper_sim, prototype) or a YAML path',
            read_only=True)).value
        self.branch_residual = self._float_parameter(
            'branch_residual', 0.0, 'N, a measured tension this far from the estimate\'s '
            'for branch_time with the motors still: solve the estimate again from other '
            'starts (0: never)')
        self.branch_time = self._float_parameter(
            'branch_time', 3.0, 's the residual must last (longer than the bodies take to '
            'settle after their motors)')
        self.still_speed = self._float_parameter(
            'still_speed', 1e-4, 'm/s, every actuator slower than this: the motors stand still')
        self.estimator = PoseEstimator(profile)
        self.count = 0
        self.failures = 0
        self.relocations = 0
        self.last = None
        self._off_since = None
        self._last_relocation = -float('inf')
        self._pose_pub = self.create_publisher(PoseStamped, '/hedra/ee_pose_estimate', 10)
        self._residual_pub = self.create_publisher(JointState, '/hedra/estimate_residual', 10)
        self._marker_pub = self.create_publisher(MarkerArray, '/hedra/estimate_markers', 1)
        self._sub = self.create_subscription(JointState, '/hedra/joint_states', self._on_state,
                                             STATE_QOS)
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
        if tensions is not None:
            est = self._check_branch(msg, lengths, tensions, est)
            residual = JointState()
            residual.header.stamp = stamp
            residual.name = list(self.estimator.model.actuator_names)
            residual.position = [float(v) for v in lengths]
            residual.effort = [float(v) for v in self.estimator.residual(est, tensions)]
            self._residual_pub.publish(residual)
        self.count += 1
        self.last = est
        out = PoseStamped()
        out.header.stamp = stamp
        out.header.frame_id = BASE_FRAME
        out.pose = pose_msg(est.ee_position, est.ee_quat)
        self._pose_pub.publish(out)
        if self._marker_pub.get_subscription_count() > 0:
            self._marker_pub.publish(markers_from_result(est.result, stamp))

    def _float_parameter(self, name, default, text):
        return float(self.declare_parameter(name, float(default), ParameterDescriptor(
            description=text, read_only=True)).value)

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

    def _check_branch(self, msg, lengths, tensions, est):
        """Return the estimate to publish: ``est``, or a relocated one (module docstring)."""
        if self.branch_residual <= 0.0:
            return est
        now = time.monotonic()
        speeds = self._measured(msg, 'velocity')
        still = speeds is not None and bool(np.all(np.abs(speeds) < self.still_speed))
        off = float(np.max(np.abs(self.estimator.residual(est, tensions))))
        if not still or off <= self.branch_residual:
            self._off_since = None
            return est
        if self._off_since is None:
            self._off_since = now
        if now - self._off_since < self.branch_time or \
                now - self._last_relocation < self.branch_time:
            return est
        self._last_relocation = now
        found = self.estimator.relocate(lengths, tensions)
        if found is None:
            self.get_logger().warning(
                f'measured tensions {off:.2f} N off the estimate\'s for '
                f'{now - self._off_since:.1f} s, and no other equilibrium matches them',
                throttle_duration_sec=10.0)
            return est
        self.relocations += 1
        self._off_since = None
        moved = float(np.linalg.norm(found.ee_position - est.ee_position))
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
