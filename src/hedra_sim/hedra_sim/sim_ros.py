"""
Ground truth of the simulated robot on ROS: ``/hedra/sim/ee_pose`` and ``/hedra/sim/markers``.

The only rclpy module of hedra_sim; ``hedra-sim-board --ros`` starts it. It reads the
snapshots :class:`hedra_sim.sim_board.SimRobot` takes in the board loop (under a lock), so
the physics thread never waits for ROS.
"""

import threading

from geometry_msgs.msg import Point, PoseStamped
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from hedra_ik.model import BAR_PAIRS

FRAME = 'hedra_base'


def _point(xyz):
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def tension_colour(tension, scale):
    """Blue (slack) to red (``scale`` N and above)."""
    if tension <= 0.0:
        return ColorRGBA(r=0.2, g=0.4, b=1.0, a=1.0)
    x = min(1.0, tension / scale) if scale > 0 else 1.0
    return ColorRGBA(r=float(x), g=float(0.8 * (1.0 - x)), b=0.1, a=1.0)


class SimPublisher(Node):
    """Publishes the simulated end-effector pose and markers of bars and cables."""

    def __init__(self, world, rate=30.0, marker_rate=10.0, context=None):
        """
        Create the publishers and timers.

        :param world: :class:`hedra_sim.sim_board.SimRobot`
        :param rate: ``/hedra/sim/ee_pose`` rate, Hz
        :param marker_rate: ``/hedra/sim/markers`` rate, Hz
        :param context: rclpy context (default: the global one, initialised if needed)
        """
        if context is None and not rclpy.ok():
            rclpy.init()
        self._owns_context = context is None
        super().__init__('hedra_sim_board', context=context)
        self.world = world
        self.pose_pub = self.create_publisher(PoseStamped, '/hedra/sim/ee_pose', 10)
        self.marker_pub = self.create_publisher(MarkerArray, '/hedra/sim/markers', 1)
        self.create_timer(1.0 / rate, self.publish_pose)
        self.create_timer(1.0 / marker_rate, self.publish_markers)
        self.segments = []
        for name, sites, _, _ in world.sim.layout:
            idx = [4 * int(s[1:s.index('n')]) + int(s[s.index('n') + 1:]) for s in sites]
            self.segments.append((name, list(zip(idx[:-1], idx[1:]))))
        self._executor = None
        self._thread = None

    def pose_message(self):
        """Return the latest end-effector pose as a PoseStamped in hedra_base."""
        snap = self.world.latest()
        msg = PoseStamped()
        msg.header.frame_id = FRAME
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.pose.position = _point(snap['ee_position'])
        x, y, z, w = snap['ee_orientation_xyzw']
        msg.pose.orientation.x, msg.pose.orientation.y = float(x), float(y)
        msg.pose.orientation.z, msg.pose.orientation.w = float(z), float(w)
        return msg

    def publish_pose(self):
        """Publish ``/hedra/sim/ee_pose``."""
        self.pose_pub.publish(self.pose_message())

    def markers(self):
        """Return the MarkerArray: bars (grey lines), cables (coloured by tension), the ee."""
        snap = self.world.latest()
        nodes = snap['nodes']
        stamp = self.get_clock().now().to_msg()
        bars = Marker(type=Marker.LINE_LIST, action=Marker.ADD, id=0, ns='hedra_sim/bars')
        bars.scale.x = 0.004
        bars.color = ColorRGBA(r=0.7, g=0.7, b=0.75, a=1.0)
        for k in range(self.world.robot.n_bodies):
            for i, j in BAR_PAIRS:
                bars.points += [_point(nodes[4 * k + i]), _point(nodes[4 * k + j])]
        cables = Marker(type=Marker.LINE_LIST, action=Marker.ADD, id=1, ns='hedra_sim/cables')
        cables.scale.x = 0.002
        tensions = snap['tensions']
        scale = max(max(tensions.values()), 1e-9)
        for name, pairs in self.segments:
            colour = tension_colour(tensions[name], scale)
            for a, b in pairs:
                cables.points += [_point(nodes[a]), _point(nodes[b])]
                cables.colors += [colour, colour]
        ee = Marker(type=Marker.SPHERE, action=Marker.ADD, id=2, ns='hedra_sim/ee')
        ee.pose.position = _point(snap['ee_position'])
        ee.pose.orientation.w = 1.0
        ee.scale.x = ee.scale.y = ee.scale.z = 0.02
        ee.color = ColorRGBA(r=0.2, g=0.9, b=0.2, a=1.0)
        out = MarkerArray()
        for marker in (bars, cables, ee):
            marker.header.frame_id = FRAME
            marker.header.stamp = stamp
            out.markers.append(marker)
        return out

    def publish_markers(self):
        """Publish ``/hedra/sim/markers``."""
        self.marker_pub.publish(self.markers())

    def start(self):
        """Spin this node on its own executor in a background thread."""
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self)

        def spin():
            try:
                self._executor.spin()
            except (KeyboardInterrupt, ExternalShutdownException):
                pass

        self._thread = threading.Thread(target=spin, name='hedra-sim-ros', daemon=True)
        self._thread.start()

    def stop(self):
        """Stop spinning, destroy the node and shut rclpy down."""
        if self._executor is not None:
            self._executor.shutdown(timeout_sec=1.0)
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.destroy_node()
        if self._owns_context:
            rclpy.try_shutdown()
