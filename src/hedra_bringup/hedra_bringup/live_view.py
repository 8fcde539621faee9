"""
``hedra view``: the robot live in a web browser (viser: three.js over a WebSocket).

What the page shows, each as a node of the scene tree that can be hidden there:

- ``/robot/commanded``: bars and cables of the IK's configuration (``/hedra/ik_markers``),
  cables coloured by tension (blue low, yellow high), as the IK publishes them;
- ``/robot/estimate``: the configuration the encoders say the robot holds
  (``/hedra/estimate_markers``, forward statics);
- ``/robot/ground_truth``: the simulated robot (``/hedra/sim/markers``, simulation only);
- ``/goal`` (green), ``/pose_estimate`` (blue) and ``/ground_truth_pose`` (grey): the
  end-effector goal (``/hedra/goal_pose``), its estimate (``/hedra/ee_pose_estimate``) and
  the simulation's (``/hedra/sim/ee_pose``), each a small frame and sphere.

:class:`LiveScene` (plain Python, no rclpy) owns the viser server and turns marker and pose
data into scene nodes; :class:`ViewNode` feeds it from the graph.  The server listens on
``--host`` (127.0.0.1 by default: this computer only; 0.0.0.0 for the LAN) and ``--port``.
"""

import threading

import numpy as np

LAYERS = {'/hedra/ik_markers': 'commanded', '/hedra/estimate_markers': 'estimate',
          '/hedra/sim/markers': 'ground_truth'}
POSES = {'/hedra/goal_pose': ('goal', (40, 170, 60)),
         '/hedra/ee_pose_estimate': ('pose_estimate', (40, 90, 220)),
         '/hedra/sim/ee_pose': ('ground_truth_pose', (120, 120, 120))}
LEGEND = """**HEDRA live**

- bars: red (commanded), grey (simulation)
- cables: blue (low) to yellow (high tension)
- goal: green; pose estimate: blue; ground truth: grey
"""
LINE_LIST = 5  # visualization_msgs/Marker.LINE_LIST


def line_segments(marker):
    """
    Return ``(points (N, 2, 3) float32, colors (N, 2, 3) uint8)`` of a LINE_LIST marker.

    ``marker`` has the fields of visualization_msgs/Marker (``points``, ``colors``,
    ``color``, ``pose.position``); per-point colours win over the marker's colour.
    Returns None for other marker types or an empty list.
    """
    if marker.type != LINE_LIST or len(marker.points) < 2:
        return None
    count = len(marker.points) // 2 * 2
    offset = marker.pose.position
    pts = np.array([(p.x + offset.x, p.y + offset.y, p.z + offset.z)
                    for p in marker.points[:count]], dtype=np.float32).reshape(-1, 2, 3)
    if len(marker.colors) >= count:
        rgb = [(c.r, c.g, c.b) for c in marker.colors[:count]]
    else:
        rgb = [(marker.color.r, marker.color.g, marker.color.b)] * count
    colors = (np.clip(np.array(rgb, dtype=np.float32), 0, 1) * 255).astype(np.uint8)
    return pts, colors.reshape(-1, 2, 3)


def framing(points, margin=1.15):
    """
    Return ``(camera position, look-at point)`` that fit ``points`` (K, 3) in the view.

    Looks at the middle of their bounding box from the front-right, slightly above, at a
    distance ``margin`` times the box's size (a 50 degree field of view then frames it).
    """
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = (lo + hi) / 2
    size = max(float(np.linalg.norm(hi - lo)), 0.05)
    direction = np.array([1.0, -1.2, 0.45])
    direction /= np.linalg.norm(direction)
    return centre + direction * size * margin, centre


class LiveScene:
    """The viser server and the robot's scene nodes (thread-safe updates)."""

    def __init__(self, host='127.0.0.1', port=8080):
        """Start serving the page on ``host``:``port``."""
        import viser
        self.server = viser.ViserServer(host=host, port=port, label='HEDRA', verbose=False)
        self.host, self.port = host, self.server.get_port()
        self._lock = threading.Lock()
        self._framed = False
        self.updates = 0
        scene = self.server.scene
        scene.set_up_direction('+z')
        scene.add_grid('/floor', width=1.0, height=1.0, cell_size=0.05,
                       plane='xy', position=(0.0, 0.0, 0.0))
        self.server.gui.add_markdown(LEGEND)
        self.server.on_client_connect(self._frame_client)
        self._camera = None

    @property
    def url(self):
        """Return the page's address."""
        host = '127.0.0.1' if self.host in ('0.0.0.0', '') else self.host
        return f'http://{host}:{self.port}/'

    def show_markers(self, layer, markers):
        """Draw the LINE_LIST markers of one layer (replacing what it drew before)."""
        drawn = []
        with self._lock:
            for marker in markers:
                seg = line_segments(marker)
                if seg is None:
                    continue
                points, colors = seg
                name = f'/robot/{layer}/{marker.ns or "lines"}_{marker.id}'.replace('//', '/')
                width = max(float(marker.scale.x), 0.001)
                self.server.scene.add_line_segments(name, points, colors, thickness=width)
                drawn.append(points.reshape(-1, 3))
            self.updates += 1
            if drawn and not self._framed:
                self._camera = framing(np.concatenate(drawn))
                self._framed = True
                position, look_at = self._camera
                self.server.initial_camera.position = tuple(float(v) for v in position)
                self.server.initial_camera.look_at = tuple(float(v) for v in look_at)
                for client in self.server.get_clients().values():
                    self._frame_client(client)

    def show_pose(self, name, position, quat_xyzw, color):
        """Draw an end-effector pose: a small frame and sphere."""
        x, y, z, w = quat_xyzw
        with self._lock:
            self.server.scene.add_frame(f'/{name}', wxyz=(w, x, y, z), position=position,
                                        axes_length=0.04, axes_radius=0.002)
            self.server.scene.add_icosphere(f'/{name}/dot', radius=0.008, color=color)
            self.updates += 1

    def _frame_client(self, client):
        if self._camera is None:
            return
        position, look_at = self._camera
        client.camera.position = tuple(float(v) for v in position)
        client.camera.look_at = tuple(float(v) for v in look_at)
        client.camera.up_direction = (0.0, 0.0, 1.0)

    def clients(self):
        """Return how many browsers are connected."""
        return len(self.server.get_clients())

    def close(self):
        """Stop serving."""
        self.server.stop()


def make_view_node(scene, context=None):
    """Return a node that feeds ``scene`` from the graph's markers and poses."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from visualization_msgs.msg import MarkerArray

    class ViewNode(Node):
        """Subscribes to the robot's markers and poses and draws them."""

        def __init__(self):
            super().__init__('hedra_view', context=context)
            for topic, layer in LAYERS.items():
                self.create_subscription(
                    MarkerArray, topic,
                    lambda msg, layer=layer: scene.show_markers(layer, msg.markers), 1)
            for topic, (name, color) in POSES.items():
                self.create_subscription(
                    PoseStamped, topic,
                    lambda msg, name=name, color=color: scene.show_pose(
                        name, _position(msg), _quat(msg), color), 10)

    return ViewNode()


def _position(msg):
    p = msg.pose.position
    return (p.x, p.y, p.z)


def _quat(msg):
    q = msg.pose.orientation
    return (q.x, q.y, q.z, q.w)


def view_main(args):
    """``hedra view``: serve until Ctrl-C; return the exit code."""
    import sys

    import threading

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from hedra_common.executors import stop_on_signals
    try:
        scene = LiveScene(args.host, args.port)
    except OSError as exc:
        print(f'hedra view: cannot listen on {args.host}:{args.port}: {exc}', file=sys.stderr)
        return 1
    context = Context()
    # Ctrl-C and SIGTERM end the loop between spins (see hedra_common.executors).
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = make_view_node(scene, context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    print(f'hedra view: serving {scene.url} (Ctrl-C stops)', flush=True)
    try:
        with stop_on_signals(threading.Event()) as stop:
            while not stop.is_set():
                executor.spin_once(timeout_sec=0.2)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        scene.close()
    return 0
