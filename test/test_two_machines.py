"""
The graph split over two "machines": two network namespaces joined by a veth pair.

Namespace ``ws`` (the workstation) runs estimate_node and motion_node (the planner side);
namespace ``robot`` runs the mock board and driver_node.  They share nothing but the veth
link: DDS runs with its default discovery (multicast on the subnet, not localhost-only) and
the UDPv4 transport only (Fast DDS would otherwise carry data between processes of one
host through shared memory, past the network).  From the workstation, ``hedra enable``
enables the robot's motors and a goal on /hedra/goal_pose must move the mock board's motor;
``hedra status`` run on the robot side confirms the encoder moved.  Needs root and
iproute2; skips, saying why, where namespaces cannot be made.
"""

import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip('rclpy')
from graph_support import hedra_command  # noqa: E402

SUFFIX = str(os.getpid())
WS, ROBOT = f'hedra_ws_{SUFFIX}', f'hedra_robot_{SUFFIX}'
VETH_WS, VETH_ROBOT = f'hw{SUFFIX}'[:15], f'hr{SUFFIX}'[:15]
SUBNET = '10.213.7'


def ip(*args):
    return subprocess.run(['ip'] + list(args), capture_output=True, text=True, timeout=30)


@pytest.fixture
def namespaces():
    """Two namespaces joined by a veth pair; removed afterwards."""
    if shutil.which('ip') is None:
        pytest.skip('no iproute2 "ip" command (scripts/apt_deps.sh installs it)')
    if os.geteuid() != 0:
        pytest.skip('network namespaces need root')
    made = ip('netns', 'add', WS)
    if made.returncode != 0:
        pytest.skip(f'cannot create a network namespace here: {made.stderr.strip()}')
    try:
        steps = [('netns', 'add', ROBOT),
                 ('link', 'add', VETH_WS, 'type', 'veth', 'peer', 'name', VETH_ROBOT),
                 ('link', 'set', VETH_WS, 'netns', WS),
                 ('link', 'set', VETH_ROBOT, 'netns', ROBOT)]
        for ns, dev, host in ((WS, VETH_WS, 1), (ROBOT, VETH_ROBOT, 2)):
            steps += [('-n', ns, 'addr', 'add', f'{SUBNET}.{host}/24', 'dev', dev),
                      ('-n', ns, 'link', 'set', 'lo', 'up'),
                      ('-n', ns, 'link', 'set', dev, 'up'),
                      ('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)]
        for step in steps:
            out = ip(*step)
            if out.returncode != 0:
                pytest.skip(f'cannot set up the namespaces (ip {" ".join(step)}): '
                            f'{out.stderr.strip()}')
        yield WS, ROBOT
    finally:
        ip('netns', 'del', WS)
        ip('netns', 'del', ROBOT)


def ns_env():
    env = dict(os.environ)
    env.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)  # test.sh sets LOCALHOST: not here
    env.pop('ROS_LOCALHOST_ONLY', None)
    env.pop('ROS_STATIC_PEERS', None)
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
    env['PYTHONUNBUFFERED'] = '1'
    return env


def in_ns(ns, cmd, **kw):
    """Popen ``cmd`` inside namespace ``ns``."""
    return subprocess.Popen(['ip', 'netns', 'exec', ns] + [str(c) for c in cmd],
                            env=ns_env(), start_new_session=True, **kw)


def run_in_ns(ns, cmd, timeout=120):
    return subprocess.run(['ip', 'netns', 'exec', ns] + [str(c) for c in cmd], env=ns_env(),
                          capture_output=True, text=True, timeout=timeout)


def executable(package, name):
    from ament_index_python.packages import get_package_prefix
    return os.path.join(get_package_prefix(package), 'lib', package, name)


def config(name):
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory('hedra_bringup'), 'config', name)


GOAL_SCRIPT = textwrap.dedent('''
    """Publish a bend goal until the joint states sit at the end of the streamed path."""
    import sys
    import time
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from hedra_common.qos import COMMAND_QOS
    from hedra_ik.kinematics import matrix_to_quat
    from hedra_ik.underactuated import UnderactuatedIK
    from hedra_msgs.msg import CableCommand
    from sensor_msgs.msg import JointState

    uik = UnderactuatedIK('prototype')
    config = uik.equilibrium(uik.reference_l0 + [0.0, -0.0055, 0.0], uik.ik.reference.config)
    rclpy.init()
    node = rclpy.create_node('workstation_planner')
    goal = PoseStamped()
    goal.header.frame_id = 'hedra_base'
    p, q = config.ee_position, matrix_to_quat(config.ee_rotation)
    goal.pose.position.x, goal.pose.position.y, goal.pose.position.z = map(float, p)
    (goal.pose.orientation.x, goal.pose.orientation.y, goal.pose.orientation.z,
     goal.pose.orientation.w) = map(float, q)
    commands, joints = [], []
    node.create_subscription(CableCommand, '/hedra/cable_command', commands.append,
                             COMMAND_QOS)
    node.create_subscription(JointState, '/hedra/joint_states', joints.append, 10)
    pub = node.create_publisher(PoseStamped, '/hedra/goal_pose', COMMAND_QOS)
    deadline = time.monotonic() + 90
    next_send = 0.0
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() > next_send and pub.get_subscription_count():
            goal.header.stamp = node.get_clock().now().to_msg()
            pub.publish(goal)
            next_send = time.monotonic() + 1.0
        if commands and joints and commands[-1].status == CableCommand.OK and \
                commands[-1].message.startswith('MoveTo settling'):  # the path's end
            target = dict(zip(commands[-1].actuator_names, commands[-1].actuator_rest_lengths))
            have = dict(zip(joints[-1].name, joints[-1].position))
            if all(abs(have.get(n, 1e9) - v) < 5e-4 for n, v in target.items()):
                print(f'ARRIVED a1 {have["a1"]:.6f} target {target["a1"]:.6f}', flush=True)
                sys.exit(0)
    print(f'NOT ARRIVED: {len(commands)} commands, {len(joints)} joint states', flush=True)
    sys.exit(1)
''')


def a1_counts(status_text):
    for line in status_text.splitlines():
        fields = line.split()
        if fields[:1] == ['a1']:
            return int(fields[2])
    raise AssertionError(f'no a1 row in:\n{status_text}')


def test_a_goal_on_the_workstation_moves_the_board_on_the_robot(namespaces, tmp_path):
    ws, robot = namespaces
    procs = []
    try:
        board = in_ns(robot, [executable('hedra_driver', 'hedra-mock-board'), '--baud',
                              '115200', '--motors', '4'],
                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        procs.append(board)
        line = board.stdout.readline()
        match = re.match(r'PTY (\S+)', line)
        assert match, f'mock board printed {line!r}'
        params = config('prototype.yaml')  # the bringup config as a ROS parameters file
        procs.append(in_ns(robot, [
            executable('hedra_driver', 'driver_node'), '--ros-args', '--params-file', params,
            '-p', f'port:={match.group(1)}', '-p', 'autostart:=true',
            '-p', f'calibration_file:={config("prototype_calibration.yaml")}'],
            stdout=subprocess.DEVNULL, stderr=open(tmp_path / 'driver.log', 'w')))
        procs.append(in_ns(ws, [executable('hedra_ik', 'estimate_node'), '--ros-args',
                                '--params-file', params], stdout=subprocess.DEVNULL,
                           stderr=open(tmp_path / 'estimate.log', 'w')))
        procs.append(in_ns(ws, [executable('hedra_ik', 'motion_node'), '--ros-args',
                                '--params-file', params, '-p',
                                f'calibration_file:={config("prototype_calibration.yaml")}'],
                           stdout=subprocess.DEVNULL, stderr=open(tmp_path / 'motion.log', 'w')))

        # The robot side sees its own board; the workstation reaches it only over the veth.
        before = run_in_ns(robot, hedra_command() + ['status', '--once', '--timeout', '60'])
        assert before.returncode == 0, before.stderr + (tmp_path / 'driver.log').read_text()
        assert 'link CONNECTED' in before.stdout
        # Control: this test's own namespace has no link to the robot's, so with the same
        # settings it must not see the board (nothing passes around the network).
        alone = subprocess.run(hedra_command() + ['status', '--once', '--timeout', '4'],
                               env=ns_env(), capture_output=True, text=True, timeout=60)
        assert alone.returncode == 1, alone.stdout
        enable = run_in_ns(ws, hedra_command() + ['enable', '--timeout', '60'])
        assert enable.returncode == 0, enable.stderr
        seen = run_in_ns(ws, hedra_command() + ['status', '--once', '--timeout', '30'])
        assert seen.returncode == 0 and 'state ENABLED' in seen.stdout, seen.stderr

        script = tmp_path / 'planner.py'
        script.write_text(GOAL_SCRIPT)
        planner = run_in_ns(ws, [sys.executable, str(script)], timeout=150)
        assert planner.returncode == 0, (planner.stdout + planner.stderr[-2000:]
                                         + (tmp_path / 'motion.log').read_text()[-2000:])
        assert 'ARRIVED' in planner.stdout

        after = run_in_ns(robot, hedra_command() + ['status', '--once', '--timeout', '30'])
        assert after.returncode == 0, after.stderr
        moved = a1_counts(after.stdout) - a1_counts(before.stdout)
        assert abs(moved) > 50, (before.stdout, after.stdout)  # 5.5 mm of cable: many counts
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                    proc.wait(timeout=15)
                except (subprocess.TimeoutExpired, ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
