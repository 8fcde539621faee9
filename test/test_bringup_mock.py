"""
hedra-bringup end to end on the mock board: start, serve a goal, stop cleanly.

Starts ``hedra-bringup --hardware mock --config prototype --enable`` as a process (it
starts ``hedra-mock-board`` as its child), publishes a bend goal on /hedra/goal_pose and
watches /hedra/joint_states - the driver's reading of the mock board's encoders - until
the actuators sit at the end of the path motion_node streamed; then SIGINT must stop it within a
few seconds with exit code 0 and no child left running.
"""

import os
import signal
import subprocess
import time

import pytest

rclpy = pytest.importorskip('rclpy')
from hedra_bringup import bringup  # noqa: E402
import hedra_bringup.graph  # noqa: E402,F401  (fails loudly when not built)
from conftest import spin_until  # noqa: E402
from graph_support import bend_goal, bringup_command, read_until  # noqa: E402
from graph_support import run_mock_bringup  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from hedra_common.qos import COMMAND_QOS  # noqa: E402
from hedra_msgs.msg import CableCommand  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

FORCE_DENSITY = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'src',
                             'hedra_ik', 'config', 'prototype_force_density.yaml')


def children(pid):
    """Return the pids of a process's children (Linux /proc)."""
    out = []
    for task in os.listdir(f'/proc/{pid}/task'):
        with open(f'/proc/{pid}/task/{task}/children', encoding='ascii') as stream:
            out += [int(p) for p in stream.read().split()]
    return out


def running(pid):
    """Tell whether a pid is a live (not zombie) process."""
    try:
        with open(f'/proc/{pid}/stat', encoding='ascii') as stream:
            return stream.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def test_bringup_serves_a_goal_on_the_mock_board_and_stops_cleanly(ros, tmp_path):
    context, executor = ros
    proc = run_mock_bringup(tmp_path, '--enable')
    node = None
    try:
        read_until(proc, 'hedra-bringup: running', 90.0)
        kids = children(proc.pid)
        assert kids, 'no board child process'
        node = rclpy.create_node('test_bringup_mock', context=context)
        executor.add_node(node)
        joints, commands = [], []
        node.create_subscription(JointState, '/hedra/joint_states', joints.append, 10)
        node.create_subscription(CableCommand, '/hedra/cable_command', commands.append,
                                 COMMAND_QOS)
        goal_pub = node.create_publisher(PoseStamped, '/hedra/goal_pose', COMMAND_QOS)
        assert spin_until(executor, lambda: joints and goal_pub.get_subscription_count(), 30)
        start = dict(zip(joints[-1].name, joints[-1].position))
        goal = bend_goal(0.0055)
        state = {'next': 0.0}

        def at_target():
            now = time.monotonic()
            if now >= state['next']:  # resend: robust to a goal lost during discovery
                goal.header.stamp = node.get_clock().now().to_msg()
                goal_pub.publish(goal)
                state['next'] = now + 1.0
            if not commands or not joints:
                return False
            cmd = commands[-1]
            if cmd.status != CableCommand.OK or not cmd.message.startswith('MoveTo settling'):
                return False  # motion_node ramps along its plan, then settles on its end
            have = dict(zip(joints[-1].name, joints[-1].position))
            return all(abs(have[n] - v) < 5e-4
                       for n, v in zip(cmd.actuator_names, cmd.actuator_rest_lengths))

        assert spin_until(executor, at_target, 90.0), (
            commands[-1:], joints[-1:], proc.stdout and 'see output')
        target = dict(zip(commands[-1].actuator_names, commands[-1].actuator_rest_lengths))
        final = dict(zip(joints[-1].name, joints[-1].position))
        assert abs(final['a1'] - start['a1']) > 4e-3  # the bend winds a1 in by ~5.5 mm
        assert final['a1'] == pytest.approx(target['a1'], abs=5e-4)
        assert final['a1'] < start['a1']
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        out = read_until(proc, 'hedra-bringup: stopped', 15.0)
        code = proc.wait(timeout=15.0)
        took = time.monotonic() - t0
        assert code == 0, out
        assert took < 10.0
        assert 'could not send DISABLE' not in out, out  # DISABLE reached the board
        time.sleep(0.5)
        assert not [k for k in kids if running(k)], 'board child still running'
    finally:
        if node is not None:
            node.destroy_node()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_bringup_refuses_a_bad_config_with_exit_code_2(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('ik_node:\n  ros__parameters: {profile: paper_sim}\n')
    proc = subprocess.run(bringup_command() + ['--hardware', 'mock', '--config', str(bad)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert 'driver_node' in proc.stderr


def test_bringup_fails_with_exit_code_1_without_a_board(tmp_path):
    proc = subprocess.run(
        bringup_command() + ['--hardware', 'real', '--config', 'prototype', '--port',
                             str(tmp_path / 'no_such_port')],
        capture_output=True, text=True, timeout=90)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'configure failed' in proc.stderr


def test_bringup_set_of_the_wrong_type_fails_the_start(tmp_path):
    proc = run_mock_bringup(tmp_path, '--set', 'driver_node.cycle_rate=fast')
    try:
        out = read_until(proc, 'could not start', 60.0)
        assert proc.wait(timeout=15.0) == bringup.EXIT_FAILURE
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert 'cycle_rate' in out


def test_bringup_runs_the_events_executor_with_an_override(ros, tmp_path):
    context, executor = ros
    profile = os.path.normpath(FORCE_DENSITY)
    proc = run_mock_bringup(tmp_path, '--executor', 'events', '--set',
                            f'ik_node.profile={profile}')
    node = None
    try:
        out = read_until(proc, 'hedra-bringup: running', 90.0)
        assert 'executor events' in out
        node = rclpy.create_node('test_bringup_override', context=context)
        executor.add_node(node)
        client = node.create_client(GetParameters, '/ik_node/get_parameters')
        assert client.wait_for_service(timeout_sec=20.0)
        future = client.call_async(GetParameters.Request(names=['profile']))
        assert spin_until(executor, future.done, 10.0)
        assert future.result().values[0].string_value == profile
        os.killpg(proc.pid, signal.SIGINT)
        read_until(proc, 'hedra-bringup: stopped', 15.0)
        assert proc.wait(timeout=15.0) == bringup.EXIT_OK
    finally:
        if node is not None:
            node.destroy_node()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
