"""
``hedra view`` in a real headless Chromium: the page loads, shows the robot, follows a pose.

ik_node (profile prototype) runs as a process and publishes its markers for two goals; the
page is served by ``hedra view`` (another process) and opened by Debian's Chromium over the
DevTools protocol.  The screenshots are checked against the page's background: the bars
(red) must cover a good area, and after the second goal (a bend the other way) they must
have moved.
"""

import io
import os
import signal
import socket
import subprocess
import time

import numpy as np
import pytest

pytest.importorskip('rclpy')
import rclpy  # noqa: E402
from conftest import spin_until  # noqa: E402
from headless_browser import chromium_path, HeadlessChromium  # noqa: E402
from graph_support import bend_goal, hedra_command, read_until  # noqa: E402

pytestmark = pytest.mark.skipif(chromium_path() is None,
                                reason='no chromium (Debian package; scripts/apt_deps.sh '
                                       'installs it)')
SHOTS = os.environ.get('HEDRA_VIEW_SHOTS')  # a folder to keep the screenshots in


def free_port():
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        return sock.getsockname()[1]


def ik_node_command():
    from ament_index_python.packages import get_package_prefix
    return [os.path.join(get_package_prefix('hedra_ik'), 'lib', 'hedra_ik', 'ik_node'),
            '--ros-args', '-p', 'profile:=prototype']


def red_pixels(png):
    """Return the (row, col) of the bars' red pixels of a screenshot."""
    from PIL import Image
    image = np.asarray(Image.open(io.BytesIO(png)).convert('RGB')).astype(int)
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    mask = (r > 140) & (g < 110) & (b < 110) & (r - g > 60)
    return np.argwhere(mask), image


def test_view_shows_the_robot_in_headless_chromium_and_follows_a_pose(ros, tmp_path):
    from hedra_common.qos import COMMAND_QOS
    from geometry_msgs.msg import PoseStamped
    from visualization_msgs.msg import MarkerArray
    context, executor = ros
    port = free_port()
    view = subprocess.Popen(hedra_command() + ['view', '--port', str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    ik = subprocess.Popen(ik_node_command(), stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL, start_new_session=True)
    browser = None
    node = rclpy.create_node('test_live_view', context=context)
    executor.add_node(node)
    try:
        read_until(view, 'hedra view: serving', 60.0)
        markers = []
        node.create_subscription(MarkerArray, '/hedra/ik_markers', markers.append, 1)
        goal_pub = node.create_publisher(PoseStamped, '/hedra/goal_pose', COMMAND_QOS)
        est_pub = node.create_publisher(PoseStamped, '/hedra/ee_pose_estimate', 10)
        assert spin_until(executor, lambda: goal_pub.get_subscription_count() >= 2, 60), (
            'ik_node and hedra view did not both subscribe to /hedra/goal_pose')

        def send(goal):
            markers.clear()
            for _ in range(30):
                goal.header.stamp = node.get_clock().now().to_msg()
                goal_pub.publish(goal)
                est_pub.publish(goal)
                if spin_until(executor, lambda: bool(markers), 1.0):
                    break
            assert markers and markers[-1].markers, 'ik_node published no markers'

        browser = HeadlessChromium(1200, 900)
        send(bend_goal(0.012, 0))
        browser.open(f'http://127.0.0.1:{port}/')

        def robot_drawn():
            spin_until(executor, lambda: False, 0.5)
            shot = browser.screenshot()
            return shot if len(red_pixels(shot)[0]) > 400 else None

        first = None
        deadline = time.monotonic() + 90
        while first is None and time.monotonic() < deadline:
            first = robot_drawn()
        assert first is not None, 'the page never showed the robot\'s red bars'
        assert browser.evaluate('document.querySelector("canvas") !== null')
        red_a, image = red_pixels(first)
        background = np.median(image.reshape(-1, 3), axis=0)
        assert background.min() > 200 or background.max() < 60  # a plain light/dark page
        assert len(first) > 10_000  # a real PNG, not an empty frame

        send(bend_goal(0.012, 1))  # bend toward another actuator: the bars must move
        moved = None
        deadline = time.monotonic() + 60
        mask_a = {tuple(p) for p in red_a}
        while moved is None and time.monotonic() < deadline:
            spin_until(executor, lambda: False, 0.5)
            shot = browser.screenshot()
            red_b, _ = red_pixels(shot)
            changed = len(mask_a.symmetric_difference(tuple(p) for p in red_b))
            if len(red_b) > 400 and changed > 0.2 * len(mask_a):
                moved = shot
        if SHOTS:
            os.makedirs(SHOTS, exist_ok=True)
            for name, data in (('view_first.png', first), ('view_moved.png', moved or shot)):
                with open(os.path.join(SHOTS, name), 'wb') as stream:
                    stream.write(data)
        assert moved is not None, 'the bars did not move after the second goal'
    finally:
        node.destroy_node()
        if browser is not None:
            browser.close()
        for proc in (view, ik):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
