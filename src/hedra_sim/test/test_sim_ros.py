"""Ground-truth topics of the simulated board over rclpy (own context, own executor)."""

import time

import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('hedra_driver.board')

from geometry_msgs.msg import PoseStamped  # noqa: E402
from hedra_sim.sim_board import SimRobot  # noqa: E402
from hedra_sim.sim_ros import SimPublisher  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402


@pytest.fixture
def context():
    """Return a fresh rclpy context, shut down afterwards."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    ctx.try_shutdown()


def test_ee_pose_and_markers_are_published(context):
    world = SimRobot('prototype')
    pub = SimPublisher(world, rate=50.0, marker_rate=20.0, context=context)
    peer = rclpy.create_node('hedra_sim_test_peer', context=context)
    got = {}
    peer.create_subscription(PoseStamped, '/hedra/sim/ee_pose',
                             lambda m: got.setdefault('pose', m), 10)
    peer.create_subscription(MarkerArray, '/hedra/sim/markers',
                             lambda m: got.setdefault('markers', m), 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(pub)
    executor.add_node(peer)
    try:
        deadline = time.monotonic() + 20.0
        while len(got) < 2 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert 'pose' in got and 'markers' in got
        pose = got['pose']
        assert pose.header.frame_id == 'hedra_base'
        snap = world.latest()
        assert pose.pose.position.z == pytest.approx(snap['ee_position'][2], abs=1e-9)
        assert pose.pose.position.z == pytest.approx(0.2574, abs=1e-3)
        assert pose.pose.orientation.w == pytest.approx(1.0, abs=1e-6)
        bars, cables, ee = got['markers'].markers
        assert len(bars.points) == 2 * 6 * world.robot.n_bodies
        # 30 passive cables + 3 clustered actuators of 5 segments each.
        assert len(cables.points) == 2 * 45 and len(cables.colors) == 2 * 45
        assert all(m.header.frame_id == 'hedra_base' for m in (bars, cables, ee))
    finally:
        executor.shutdown()
        peer.destroy_node()
        pub.destroy_node()
