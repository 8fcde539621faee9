"""
The ``hedra`` operator command over DDS against a running graph (hedra-bringup, mock board).

One graph (``hedra-bringup --hardware mock --config prototype``: ik_node, driver_node and
gripper_node; the mock board as its child) serves the module; every verb runs as its own
process, as from a second terminal, on this test's ROS_DOMAIN_ID.  ``hedra move`` runs
against a small MoveTo server written here.
"""

import os
import pty
import select
import signal
import subprocess
import threading
import time

import pytest

rclpy = pytest.importorskip('rclpy')
import hedra_bringup.graph  # noqa: E402,F401  (fails loudly when not built)
from graph_support import bend_goal, hedra_command, read_until  # noqa: E402
from graph_support import run_mock_bringup  # noqa: E402


def hedra(*args, timeout=60, domain=None):
    """Run ``hedra ARGS`` (on ROS domain ``domain`` if given); return the CompletedProcess."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain)) if domain is not None else None
    return subprocess.run(hedra_command() + [str(a) for a in args], capture_output=True,
                          text=True, timeout=timeout, env=env)


# The hand-written MoveTo server runs on a domain of its own: the module's hedra-bringup
# (its graph fixture) serves /hedra/move_to itself (motion_node).
PEER_DOMAIN = 100 + os.getpid() % 100


def one_line(text):
    """The stderr of a failed verb is exactly one line."""
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, text
    return lines[0]


LOADED_LINK = {'reply_timeout': 0.25, 'retries': 4, 'watchdog_ms': 2000}


@pytest.fixture(scope='module')
def bringup(tmp_path_factory):
    """A running hedra-bringup on the mock board (motors disabled)."""
    # The driver's reply timeout and the board's watchdog for a busy test machine (the
    # config's 40 ms and 250 ms are a real USB board's): with both cores taken, the enabled
    # board once stopped on its watchdog and the driver latched FAULT for the tests after.
    proc = run_mock_bringup(tmp_path_factory.mktemp('hedra_cli'),
                            *[a for k, v in LOADED_LINK.items()
                              for a in ('--set', f'driver_node.{k}={v}')])
    try:
        read_until(proc, 'hedra-bringup: running', 90.0)
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


@pytest.fixture
def graph(bringup):
    """The module's graph, left as the next test expects it: e-stop released, IDLE."""
    yield bringup
    # One failed test must not fail the others for it (a latched e-stop refuses enable).
    if 'state IDLE' not in hedra('status', '--once', '--timeout', 20).stdout:
        for args in (('estop', '--release'), ('clear-fault',), ('disable',)):
            hedra(*args)


def status_once():
    out = hedra('status', '--once', '--timeout', 20)
    assert out.returncode == 0, out.stderr
    return out.stdout


# --------------------------------------------------------------- without a graph


def test_help_lists_every_verb_in_plain_text():
    out = hedra('--help')
    assert out.returncode == 0
    for verb in ('run', 'estop', 'enable', 'disable', 'clear-fault', 'home', 'status', 'echo',
                 'move', 'record', 'view'):
        assert f'hedra {verb}' in out.stdout
    assert '``' not in out.stdout and ':class:' not in out.stdout


def test_a_bad_command_line_exits_2():
    out = hedra('move', '0', '0')
    assert out.returncode == 2
    out = hedra('move', '0', '0', '0.2', '--speed', '1.5')
    assert out.returncode == 2 and "must be in (0, 1]" in out.stderr


def test_run_starts_an_executable_of_a_package_and_names_what_is_missing():
    out = hedra('run', 'hedra_driver', 'hedra-mock-board', '--help')
    assert out.returncode == 0, out.stderr
    assert 'usage:' in out.stdout
    out = hedra('run', 'hedra_driver', 'no_such_node')
    assert out.returncode == 1
    line = one_line(out.stderr)
    assert "no executable 'no_such_node'" in line and 'driver_node' in line
    out = hedra('run', 'no_such_package', 'x')
    assert out.returncode == 1
    assert 'no package' in one_line(out.stderr)


def test_a_verb_without_its_peer_exits_1_with_a_one_line_hint():
    for args in (('enable', '--node', 'no_such_driver', '--timeout', '1'),
                 ('clear-fault', '--node', 'no_such_driver', '--timeout', '1'),
                 ('echo', '/hedra/no_such_topic', '--timeout', '1'),
                 ('move', '0', '0', '0.2', '--action', '/hedra/no_such_action',
                  '--timeout', '1')):
        out = hedra(*args)
        assert out.returncode == 1, (args, out.stdout, out.stderr)
        line = one_line(out.stderr)
        assert line.startswith(f'hedra {args[0]}: ') and 'ROS_DOMAIN_ID' in line, line


# --------------------------------------------------------------- against the graph


def test_status_once_shows_link_state_and_every_motor(graph):
    text = status_once()
    assert 'link CONNECTED' in text and 'state IDLE' in text, text
    for motor in ('a0', 'a1', 'a2'):
        assert any(row.split()[:1] == [motor] for row in text.splitlines()), text
    assert 'position' in text and 'current' in text and 'faults' in text


def test_status_into_a_closed_pipe_stops_quietly(graph):
    """`hedra status --once | head -1`: a reader that went away is no traceback."""
    proc = subprocess.Popen(hedra_command() + ['status', '--once', '--timeout', '20'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # every write now fails with EPIPE
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0 and 'Traceback' not in err, err


CLEAR = '\x1b[H\x1b[2J'  # what the live table writes before each redraw


class LiveStatus:
    """``hedra status`` in a real pseudo-terminal: its own session, the pty its terminal."""

    def __init__(self):
        self.pid, self.fd = pty.fork()
        if self.pid == 0:  # the child: exec at once (no Python code of the test runs here)
            cmd = hedra_command() + ['status', '--timeout', '30']
            os.execvpe(cmd[0], cmd, dict(os.environ, TERM='xterm'))
        self.text = ''
        self.status = None

    def read(self, timeout=0.2):
        """Read what the terminal shows (reading also keeps the child from blocking)."""
        ready, _, _ = select.select([self.fd], [], [], timeout)
        if ready:
            try:
                self.text += os.read(self.fd, 65536).decode(errors='replace')
            except OSError:  # EIO: the child closed the terminal
                return False
        return True

    def frames(self):
        """Return the complete tables drawn so far (the last one may still be arriving)."""
        return [f.replace('\r\n', '\n') for f in self.text.split(CLEAR)[1:-1]]

    def wait_for(self, predicate, timeout, what):
        """Read until ``predicate(frames)``; AssertionError naming ``what`` on timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate(self.frames()):
                return self.frames()
            if not self.read() or self.exited():
                break
        raise AssertionError(f'live status: no {what} within {timeout} s; terminal showed:\n'
                             f'{self.text[-3000:]}')

    def exited(self):
        """Return True once the child has exited (its status in ``self.status``)."""
        if self.status is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.status = status
        return self.status is not None

    def close(self):
        """Kill the child if it is still running; close the terminal."""
        if not self.exited():
            os.kill(self.pid, signal.SIGKILL)
            os.waitpid(self.pid, 0)
        os.close(self.fd)


def motors_enabled(frame):
    """Return the 'enabled' column of a0..a2 in one drawn table."""
    return [row.split()[1] for row in frame.splitlines() if row.split()[:1] in
            (['a0'], ['a1'], ['a2'])]


def test_status_live_table_redraws_in_a_terminal_and_ctrl_c_ends_it(graph):
    live = LiveStatus()
    try:
        # Redrawn in place as statuses come: several complete tables of the idle board.
        frames = live.wait_for(lambda f: len(f) >= 3, 60.0, 'three redraws')
        for frame in frames[:3]:
            assert '/hedra/board_status (Ctrl-C ends)' in frame, frame
            assert 'link CONNECTED' in frame and 'state IDLE' in frame, frame
            assert motors_enabled(frame) == ['no', 'no', 'no'], frame
        # At most 5 redraws a second although the driver publishes at 50 Hz (a busy machine
        # only draws fewer): count them over 3 s of the terminal's own clock.
        seen, start = len(live.frames()), time.monotonic()
        while time.monotonic() - start < 3.0:
            live.read()
        drawn = len(live.frames()) - seen
        assert 1 <= drawn <= 3.0 / 0.2 + 2, f'{drawn} redraws in 3 s'
        # A change on the graph shows in a later table, and so does its undoing.
        out = hedra('estop')
        assert out.returncode == 0, out.stderr
        live.wait_for(lambda f: any('state ESTOP' in x and 'e-stop' in x for x in f), 30.0,
                      'ESTOP table')
        for args in (('estop', '--release'), ('clear-fault',)):
            out = hedra(*args)
            assert out.returncode == 0, (args, out.stderr)
        seen = len(live.frames())
        live.wait_for(lambda f: any('state IDLE' in x for x in f[seen:]), 30.0,
                      'IDLE table after clear-fault')
        # Ctrl-C typed on the terminal: SIGINT from the line discipline, a clean exit 0.
        os.write(live.fd, b'\x03')
        deadline = time.monotonic() + 30.0
        while not live.exited() and time.monotonic() < deadline:
            live.read()
        assert live.exited(), f'still running 30 s after Ctrl-C:\n{live.text[-2000:]}'
        while select.select([live.fd], [], [], 0.0)[0] and live.read(0.0):
            pass  # whatever it wrote on the way out
        assert os.WIFEXITED(live.status) and os.WEXITSTATUS(live.status) == 0, live.status
        tail = live.text.split(CLEAR)[-1]
        assert 'Traceback' not in live.text and 'Error' not in tail, tail[-2000:]
    finally:
        live.close()
    assert 'state IDLE' in status_once()  # the graph as the next test expects it


def test_enable_estop_release_clear_fault_home_disable(graph):
    out = hedra('enable')
    assert out.returncode == 0, out.stderr
    assert 'state ENABLED' in status_once()

    out = hedra('estop')
    assert out.returncode == 0, out.stderr
    assert 'driver ESTOP' in out.stdout
    text = status_once()
    assert 'state ESTOP' in text, text
    enabled = [row.split()[1] for row in text.splitlines()
               if row.split()[:1] in (['a0'], ['a1'], ['a2'])]
    assert enabled == ['no', 'no', 'no'], text

    out = hedra('enable')  # refused while the e-stop is latched
    assert out.returncode == 1
    assert one_line(out.stderr).startswith('hedra enable: refused: ')

    out = hedra('estop', '--release')
    assert out.returncode == 0, out.stderr
    out = hedra('clear-fault')
    assert out.returncode == 0, out.stderr
    assert 'state IDLE' in status_once()

    out = hedra('home')
    assert out.returncode == 0, out.stderr
    out = hedra('enable')
    assert out.returncode == 0, out.stderr
    out = hedra('home')  # refused unless IDLE
    assert out.returncode == 1 and 'refused' in out.stderr
    out = hedra('disable')
    assert out.returncode == 0, out.stderr
    assert 'state IDLE' in status_once()


def test_echo_prints_messages_of_a_topic_found_on_the_graph(graph):
    out = hedra('echo', '/hedra/joint_states', '-n', '2', '--timeout', '20')
    assert out.returncode == 0, out.stderr
    assert out.stdout.count('\n---') == 2
    assert 'name:' in out.stdout and 'a0' in out.stdout and 'position:' in out.stdout


# --------------------------------------------------------------- a lost e-stop message


class EstopPeer:
    """A driver stand-in: BoardStatus at 20 Hz; ignores the first /hedra/estop it gets."""

    def __init__(self):
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from hedra_common.qos import ESTOP_QOS
        from hedra_msgs.msg import BoardStatus
        from std_msgs.msg import Bool
        self.context = Context()
        rclpy.init(context=self.context, domain_id=PEER_DOMAIN)
        self.node = rclpy.create_node('estop_peer', context=self.context)
        self.received, self.pressed = [], False
        self.node.create_subscription(Bool, '/hedra/estop', self.on_estop, ESTOP_QOS)
        pub = self.node.create_publisher(BoardStatus, '/hedra/board_status', 10)

        def publish():
            msg = BoardStatus(link_state=BoardStatus.LINK_CONNECTED)
            msg.driver_state = 'ESTOP' if self.pressed else 'IDLE'
            msg.fault_reason = 'e-stop pressed' if self.pressed else ''
            pub.publish(msg)
        self.node.create_timer(0.05, publish)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def on_estop(self, msg):
        self.received.append(msg.data)
        if len(self.received) > 1:  # the first one is lost on the way
            self.pressed = msg.data

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def test_estop_is_published_again_until_the_driver_shows_it():
    # A volatile message can be lost for good (a reader that matched the writer late): the
    # e-stop is a level, so hedra estop repeats it until a board status shows it.
    peer = EstopPeer()
    try:
        out = hedra('estop', '--timeout', 30, domain=PEER_DOMAIN)
        assert out.returncode == 0, out.stderr
        assert 'driver ESTOP' in out.stdout
        assert peer.pressed and peer.received[:2] == [True, True], peer.received
        out = hedra('estop', '--release', '--timeout', 30, domain=PEER_DOMAIN)
        assert out.returncode == 0, out.stderr
        assert not peer.pressed and peer.received[-1] is False, peer.received
    finally:
        peer.close()


# --------------------------------------------------------------- move


MoveTo = None
try:
    from hedra_msgs.action import MoveTo
except ImportError:
    pass


class MoveToPeer:
    """A MoveTo server: feedback in 5 steps, then REACHED, or UNREACHABLE below z = 0."""

    def __init__(self):
        from rclpy.action import ActionServer
        from rclpy.context import Context
        from rclpy.executors import MultiThreadedExecutor
        self.context = Context()
        rclpy.init(context=self.context, domain_id=PEER_DOMAIN)
        self.node = rclpy.create_node('move_to_peer', context=self.context)
        self.goals = []
        self.server = ActionServer(self.node, MoveTo, '/hedra/move_to', self.execute)
        self.executor = MultiThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def execute(self, handle):
        goal = handle.request
        self.goals.append(goal)
        result = MoveTo.Result()
        if goal.target.pose.position.z < 0:
            handle.succeed()
            result.code = MoveTo.Result.UNREACHABLE
            result.message = 'below the base'
            return result
        for step in range(1, 6):
            fb = MoveTo.Feedback()
            fb.phase = MoveTo.Feedback.PHASE_MOVING
            fb.path_fraction = step / 5
            fb.remaining_distance = 0.01 * (5 - step)
            handle.publish_feedback(fb)
            time.sleep(0.1)
        handle.succeed()
        result.code = MoveTo.Result.REACHED
        result.final_pose = goal.target
        result.position_error = 0.0004
        result.elapsed = 0.5
        return result

    def close(self):
        self.executor.shutdown()
        self.server.destroy()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.mark.skipif(MoveTo is None, reason='hedra_msgs has no MoveTo action in this build')
def test_move_sends_the_goal_shows_progress_and_exits_by_the_result():
    peer = MoveToPeer()
    try:
        out = hedra('move', '0.01', '-0.02', '0.25', '--rpy', '0', '0', '90', '--mode',
                    'position_tilt', '--speed', '0.5', '--position-tolerance', '0.002',
                    domain=PEER_DOMAIN)
        assert out.returncode == 0, out.stderr
        assert out.stdout.startswith('hedra move: REACHED: position error 0.40 mm')
        assert '100%' in out.stderr  # the progress bar reached its end
        goal = peer.goals[-1]
        assert goal.target.header.frame_id == 'hedra_base'
        assert (goal.target.pose.position.x, goal.target.pose.position.y,
                goal.target.pose.position.z) == (0.01, -0.02, 0.25)
        assert goal.target.pose.orientation.z == pytest.approx(2 ** -0.5)
        assert goal.target.pose.orientation.w == pytest.approx(2 ** -0.5)
        assert goal.mode == MoveTo.Goal.MODE_POSITION_TILT
        assert goal.speed_scale == 0.5 and goal.position_tolerance == 0.002

        out = hedra('move', '0', '0', '-0.1', domain=PEER_DOMAIN)
        assert out.returncode == 1
        last = out.stderr.replace('\r', '\n').strip().splitlines()[-1]
        assert last.startswith('hedra move: UNREACHABLE: '), out.stderr
        assert '(below the base)' in last
    finally:
        peer.close()


# --------------------------------------------------------------- record


def test_record_writes_an_mcap_that_an_independent_reader_opens(graph, ros, tmp_path):
    from conftest import spin_until
    from geometry_msgs.msg import PoseStamped
    from hedra_msgs.msg import CableCommand
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from hedra_common.qos import COMMAND_QOS

    context, executor = ros
    path = tmp_path / 'run.mcap'
    enabled = hedra('enable')  # motion_node moves (and commands) only an enabled driver
    assert enabled.returncode == 0, enabled.stderr
    proc = subprocess.Popen(hedra_command() + ['record', '-o', str(path), '--duration', '20'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    node = rclpy.create_node('test_record_peer', context=context)
    executor.add_node(node)
    commands = []
    node.create_subscription(CableCommand, '/hedra/cable_command', commands.append,
                             COMMAND_QOS)
    goal_pub = node.create_publisher(PoseStamped, '/hedra/goal_pose', COMMAND_QOS)
    try:
        assert spin_until(executor, lambda: goal_pub.get_subscription_count() >= 3, 30), (
            'ik_node, motion_node and the recorder did not all subscribe to /hedra/goal_pose')
        time.sleep(2.0)  # the recorder looks for new topics every 0.5 s
        goal = bend_goal(0.004)
        for _ in range(3):
            goal.header.stamp = node.get_clock().now().to_msg()
            goal_pub.publish(goal)
            spin_until(executor, lambda: False, 1.0)
        # motion_node plans first (seconds on a loaded machine), then streams the path
        assert spin_until(executor, lambda: bool(commands), 12.0), 'no CableCommand for the goal'
        _, err = proc.communicate(timeout=60)
    finally:
        hedra('disable')
        node.destroy_node()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert 'messages on' in err

    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        decoded = {}
        for schema, channel, message, msg in reader.iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append((schema.name, message, msg))
    assert header.profile == 'ros2'
    types = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    expected = {'/hedra/joint_states': 'sensor_msgs/msg/JointState',
                '/hedra/board_status': 'hedra_msgs/msg/BoardStatus',
                '/hedra/cable_command': 'hedra_msgs/msg/CableCommand',
                '/hedra/goal_pose': 'geometry_msgs/msg/PoseStamped',
                '/hedra/ik_markers': 'visualization_msgs/msg/MarkerArray',
                '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}
    for topic, type_name in expected.items():
        assert types.get(topic) == type_name, (topic, types)
        assert decoded.get(topic), f'no message on {topic}'
    assert all(t.startswith(('/hedra/', '/diagnostics')) for t in types)
    for ch in summary.channels.values():
        assert ch.message_encoding == 'cdr'
        assert 'offered_qos_profiles' in ch.metadata
        assert summary.schemas[ch.schema_id].encoding == 'ros2msg'
    counts = summary.statistics.channel_message_counts
    for cid, ch in summary.channels.items():
        assert counts.get(cid, 0) == len(decoded.get(ch.topic, ())), ch.topic
    # The driver publishes its status and joint states at tens of Hz: ~10 s of them.
    assert len(decoded['/hedra/joint_states']) > 50
    assert len(decoded['/hedra/goal_pose']) == 3
    stamps = [m.log_time for _, m, _ in decoded['/hedra/joint_states']]
    assert stamps == sorted(stamps)
    # One message's fields, decoded from the file's own schema, against what DDS gave us.
    _, _, recorded = decoded['/hedra/cable_command'][-1]
    live = commands[-1]
    assert recorded.status == live.status == CableCommand.OK
    assert list(recorded.actuator_names) == list(live.actuator_names) == ['a0', 'a1', 'a2']
    assert list(recorded.actuator_rest_lengths) == pytest.approx(
        list(live.actuator_rest_lengths), abs=1e-12)
    assert recorded.goal.header.frame_id == 'hedra_base'
    _, _, joints = decoded['/hedra/joint_states'][-1]
    assert list(joints.name)[:3] == ['a0', 'a1', 'a2'] and len(joints.position) >= 3
    markers = decoded['/hedra/ik_markers'][-1][2]
    assert markers.markers and any(len(m.points) > 0 for m in markers.markers)


def test_record_stopped_by_sigterm_closes_a_whole_bag(graph, tmp_path):
    # systemd, `timeout` and a launch system stop a recorder with SIGTERM: the bag must still
    # end in its summary, like after Ctrl-C (SIGTERM used to end the process on the spot).
    from mcap.reader import make_reader
    path = tmp_path / 'stopped.mcap'
    proc = subprocess.Popen(hedra_command() + ['record', '-o', str(path), '/hedra/board_status'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        assert line.startswith('hedra record: writing'), line
        time.sleep(4.0)  # 50 Hz board status: a few seconds of it
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert 'Traceback' not in err and '/hedra/board_status: ' in err, err
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None, 'no summary: the bag was cut off'
    assert summary.statistics.message_count > 10
