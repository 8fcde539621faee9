"""estimate_node over rclpy: JointState in, PoseStamped matching forward statics out."""

import os
import time

from geometry_msgs.msg import PoseStamped
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hedra_ik.estimate_node import EstimateNode

DOMAIN = int(os.environ.get('ROS_DOMAIN_ID', 100 + os.getpid() % 100))


@pytest.fixture
def graph():
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    executor = SingleThreadedExecutor(context=context)
    node = EstimateNode(context=context)
    peer = rclpy.create_node('estimate_test_peer', context=context)
    poses = []
    pub = peer.create_publisher(JointState, '/hedra/joint_states', 10)
    peer.create_subscription(PoseStamped, '/hedra/ee_pose_estimate', poses.append, 100)
    executor.add_node(node)
    executor.add_node(peer)
    yield node, pub, poses, executor
    executor.shutdown()
    peer.destroy_node()
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def _state(names, values, sec=0):
    msg = JointState()
    msg.header.stamp.sec = sec
    msg.name = list(names)
    msg.position = [float(v) for v in values]
    return msg


def _spin_until(executor, done, timeout=10.0):
    end = time.monotonic() + timeout
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return done()


def test_joint_state_in_pose_out(graph):
    node, pub, poses, executor = graph
    uik = node.estimator.uik
    lengths = uik.reference_l0 + np.array([-0.006, 0.003, -0.002])
    expected = uik.fs.solve_vectors(uik.passive_l0, lengths, uik.ik.reference.config)
    names = list(reversed(node.estimator.model.actuator_names))
    for _ in range(100):  # until discovery is done
        pub.publish(_state(names, lengths[::-1], sec=42))
        if _spin_until(executor, lambda: poses, timeout=0.1):
            break
    assert poses, 'no PoseStamped received'
    msg = poses[-1]
    assert msg.header.frame_id == 'hedra_base' and msg.header.stamp.sec == 42
    p = msg.pose.position
    assert np.linalg.norm([p.x - expected.ee_position[0], p.y - expected.ee_position[1],
                           p.z - expected.ee_position[2]]) <= 1e-9
    q = msg.pose.orientation
    assert abs(abs(np.dot([q.x, q.y, q.z, q.w], expected.ee_quat)) - 1.0) <= 1e-9


def test_bad_joint_state_publishes_nothing(graph):
    node, pub, poses, executor = graph
    for _ in range(20):
        pub.publish(_state(['a0', 'a1'], [0.28, 0.28]))
        executor.spin_once(timeout_sec=0.05)
    _spin_until(executor, lambda: node.failures > 0, timeout=5.0)
    assert node.failures > 0
    assert not poses and node.count == 0


def test_measured_tensions_give_the_residual_to_the_estimate(graph):
    node, pub, poses, executor = graph
    residuals = []
    peer = rclpy.create_node('estimate_test_residual', context=node.context)
    peer.create_subscription(JointState, '/hedra/estimate_residual', residuals.append, 100)
    executor.add_node(peer)
    try:
        uik = node.estimator.uik
        names = list(node.estimator.model.actuator_names)
        lengths = uik.reference_l0 + np.array([-0.006, 0.003, -0.002])
        expected = uik.fs.solve_vectors(uik.passive_l0, lengths, uik.ik.reference.config)
        measured = expected.actuator_tensions + np.array([0.5, -1.0, 0.0])
        for _ in range(100):
            msg = _state(names, lengths, sec=7)
            msg.effort = [float(v) for v in measured]
            pub.publish(msg)
            if _spin_until(executor, lambda: residuals, timeout=0.1):
                break
        assert residuals, 'no residual received'
        got = residuals[-1]
        assert got.header.stamp.sec == 7 and list(got.name) == names
        assert np.allclose(got.effort, [0.5, -1.0, 0.0], atol=1e-6)
        assert np.allclose(got.position, lengths)
        count = len(residuals)
        pub.publish(_state(names, lengths, sec=8))  # no tensions: no residual
        _spin_until(executor, lambda: poses and poses[-1].header.stamp.sec == 8, 5.0)
        executor.spin_once(timeout_sec=0.2)
        assert len(residuals) == count
    finally:
        executor.remove_node(peer)
        peer.destroy_node()


def test_a_damping_model_publishes_where_the_bodies_are_now(graph):
    """Without one: no /hedra/ee_pose_moving; with one: it lags the estimate, then meets it."""
    node, pub, poses, executor = graph
    assert node.moving is None
    context = node.context
    damped = EstimateNode(context=context, parameter_overrides=[
        Parameter('body_damping', value=[0.4, 0.4, 0.4, 0.4, 16.0]),
        Parameter('body_angular_damping', value=[5e-4]),
        Parameter('cable_damping_ratio', value=0.5)])
    moving = []
    peer = rclpy.create_node('estimate_test_moving', context=context)
    peer.create_subscription(PoseStamped, '/hedra/ee_pose_moving', moving.append, 1000)
    executor.add_node(damped)
    executor.add_node(peer)
    try:
        uik = damped.estimator.uik
        names = list(damped.estimator.model.actuator_names)
        lengths = uik.reference_l0 + np.array([-0.004, 0.002, 0.002])
        for k in range(100):  # until discovery is done: at rest upright
            pub.publish(_state(names, uik.reference_l0, sec=k))
            if _spin_until(executor, lambda: moving, timeout=0.1):
                break
        assert moving, 'no /hedra/ee_pose_moving received'
        start = len(moving)
        for k in range(1, 301):  # a step, then 6 s of joint states at 50 Hz
            msg = _state(names, lengths, sec=200 + k // 50)
            msg.header.stamp.nanosec = (k % 50) * 20000000
            pub.publish(msg)
            assert _spin_until(executor, lambda: len(moving) >= start + k, timeout=10.0)
        rest = damped.last.ee_position

        def gap(msg):
            p = msg.pose.position
            return float(np.linalg.norm(np.array([p.x, p.y, p.z]) - rest))
        assert gap(moving[start]) > 3e-3  # the bodies lag the 7 mm move
        assert gap(moving[-1]) < 1e-5
        assert moving[-1].header.stamp.sec == 206 and moving[-1].header.frame_id == 'hedra_base'
    finally:
        for n in (peer, damped):
            executor.remove_node(n)
            n.destroy_node()
