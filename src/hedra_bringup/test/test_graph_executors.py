"""
HedraGraph's executor choice on the mock board: goal in, SET_TARGETS and joint states out.

Each test starts the graph as ``hedra-bringup --hardware mock --config prototype`` builds it
(hedra-mock-board on a pty, the config's calibration), with the IK switched to the
force-density QP by an override of ik_node's ``profile`` (the bringup's default, the
underactuated IK, builds its reach atlas first), on each executor: ``multi``, ``handover``,
``events`` and ``single``.  A peer node in a context of its own publishes a bend goal; the
driver's ``SerialLink.on_write`` hook records the SET_TARGETS frames and the thread that
wrote them; the joint states must reach the commanded rest lengths, and a grasp goal must
succeed (the gripper's action server stays on a multi-threaded executor).  A last test counts the
callbacks :class:`HandOverExecutor` hands out for two subscriptions of one mutually exclusive
group (gripper_node's pattern) when its workers begin 2 ms late (rclpy's own
MultiThreadedExecutor delivered 0 and 2 of the 100 messages in 10 s in that rig: it hands
the waiting one out again and again).
"""

import threading
import time

import pytest

rclpy = pytest.importorskip('rclpy')
from action_msgs.msg import GoalStatus  # noqa: E402
from conftest import force_density_profile, spin_until  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from hedra_bringup.config import ConfigError  # noqa: E402
from hedra_bringup.graph import EXECUTORS, HandOverExecutor, HedraGraph  # noqa: E402
from hedra_common.qos import COMMAND_QOS  # noqa: E402
from hedra_driver import protocol  # noqa: E402
from hedra_msgs.action import Grasp  # noqa: E402
from hedra_msgs.msg import CableCommand  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402


def bend_goal(wind_in):
    """
    Return a PoseStamped the prototype holds with actuator a1 wound in by ``wind_in`` m.

    motion_node (the prototype's planner, whatever ik_node solves) moves the arm to
    ``/hedra/goal_pose``: the forward-statics equilibrium of the reference rest lengths with
    a1 shortened, followed from upright, is a pose it reaches.
    """
    from hedra_ik.pose_estimate import PoseEstimator
    estimator = PoseEstimator('prototype')
    est = estimator.estimate(estimator.uik.reference_l0 + [0.0, -wind_in, 0.0])
    assert est.ok, est.message
    msg = PoseStamped()
    msg.header.frame_id = 'hedra_base'
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (
        float(v) for v in est.ee_position)
    (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
     msg.pose.orientation.w) = (float(v) for v in est.ee_quat)
    return msg


def test_graph_refuses_an_unknown_executor_and_override_node():
    with pytest.raises(ConfigError, match='executor'):
        HedraGraph('prototype', 'mock', executor='threads')
    with pytest.raises(ConfigError, match='nobody_node'):
        HedraGraph('prototype', 'mock', overrides={'nobody_node': {'x': 1}})


def test_overrides_reach_the_parameters_the_graph_reads():
    graph = HedraGraph('prototype', 'mock', overrides={'driver_node': {'baud': 57600},
                                                       'ik_node': {'profile': 'paper_sim'}})
    assert graph.baud == 57600
    assert graph.profile_name == 'paper_sim'
    assert graph.context is None  # nothing runs before start()


LOADED_LINK = {'reply_timeout': 0.5, 'retries': 4, 'watchdog_ms': 3000}


@pytest.mark.parametrize('kind', EXECUTORS)
def test_graph_serves_a_goal_and_a_grasp_on_each_executor(kind, peer, tmp_path):
    node, executor = peer
    fd = force_density_profile()
    # The driver's link and watchdog bounds for a busy test machine (the config's are a
    # real USB board's): with the machine's cores taken, the mock board or the driver went
    # unscheduled for over the config's 3 x 40 ms and the link was declared lost.
    graph = HedraGraph('prototype', 'mock', executor=kind, enable=True, log_dir=str(tmp_path),
                       overrides={'ik_node': {'profile': fd}, 'driver_node': LOADED_LINK})
    writes = []
    try:
        graph.start()
        from hedra_ik.solver import IKSolver
        assert type(graph.nodes['ik_node'].solver) is IKSolver  # the override took
        if kind in ('multi', 'handover'):
            assert graph.io_executor is None
            expected = {'multi': MultiThreadedExecutor, 'handover': HandOverExecutor}[kind]
            assert type(graph.executor) is expected
        else:
            expected = {'events': 'EventsExecutor', 'single': 'SingleThreadedExecutor'}[kind]
            assert type(graph.io_executor).__name__ == expected
            assert type(graph.executor) is HandOverExecutor
            assert graph.nodes['gripper_node'] in graph.executor.get_nodes()
            assert graph.nodes['driver_node'] not in graph.executor.get_nodes()

        def hook(wire, t):
            if wire[3] == protocol.SET_TARGETS:
                writes.append((t, threading.current_thread().name))
        graph.nodes['driver_node'].link.on_write = hook

        joints, commands = [], []
        node.create_subscription(JointState, '/hedra/joint_states', joints.append, 10)
        node.create_subscription(CableCommand, '/hedra/cable_command', commands.append,
                                 COMMAND_QOS)
        goal_pub = node.create_publisher(PoseStamped, '/hedra/goal_pose', COMMAND_QOS)
        assert spin_until(executor, lambda: joints and goal_pub.get_subscription_count(), 30)
        start = dict(zip(joints[-1].name, joints[-1].position))
        goal = bend_goal(0.0055)
        state = {'next': 0.0, 'sent': None}

        def at_target():
            now = time.monotonic()
            if now >= state['next']:  # resend: robust to a goal lost during discovery
                goal.header.stamp = node.get_clock().now().to_msg()
                state['sent'] = time.monotonic()
                goal_pub.publish(goal)
                state['next'] = now + 1.0
            if not commands or not joints or commands[-1].status != CableCommand.OK:
                return False
            if not commands[-1].message.startswith('MoveTo settling'):
                return False  # still ramping along the plan
            have = dict(zip(joints[-1].name, joints[-1].position))
            cmd = commands[-1]
            return all(abs(have[n] - v) < 5e-4
                       for n, v in zip(cmd.actuator_names, cmd.actuator_rest_lengths))

        assert spin_until(executor, at_target, 30.0), (commands[-1:], joints[-1:])
        target = dict(zip(commands[-1].actuator_names, commands[-1].actuator_rest_lengths))
        assert max(abs(target[n] - start[n]) for n in target) > 2e-3  # the goal moved them
        assert writes, 'no SET_TARGETS written'
        threads = {name for _, name in writes}
        if kind in ('multi', 'handover'):
            assert 'hedra-graph-io' not in threads
        else:
            assert threads == {'hedra-graph-io'}, threads

        client = ActionClient(node, Grasp, '/hedra/gripper/grasp')
        assert client.wait_for_server(timeout_sec=10.0)
        sent = client.send_goal_async(Grasp.Goal(position=0.02, max_effort=0.0))
        assert spin_until(executor, sent.done, 10.0) and sent.result().accepted
        result = sent.result().get_result_async()
        assert spin_until(executor, result.done, 40.0)
        assert result.result().status == GoalStatus.STATUS_SUCCEEDED, result.result().result
        assert result.result().result.reached_goal
        assert result.result().result.position == pytest.approx(0.02, abs=0.003)
        assert graph.healthy() == (True, '')
    finally:
        graph.stop()
    assert graph.board is not None and not graph.board.alive()
    assert graph._spin_thread is not None and not graph._spin_thread.is_alive()
    if graph._io_thread is not None:
        assert not graph._io_thread.is_alive()


def test_hand_over_executor_hands_out_each_callback_about_once(peer):
    from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
    from std_msgs.msg import Empty
    node, executor = peer
    context = rclpy.Context()
    rclpy.init(context=context)
    sub_node = rclpy.create_node('test_hand_over', context=context)
    group = MutuallyExclusiveCallbackGroup()
    topics = ('/test_hand_over/a', '/test_hand_over/b')
    got = []
    for topic in topics:
        sub_node.create_subscription(Empty, topic, lambda _, t=topic: got.append(t), 10,
                                     callback_group=group)
    pubs = [node.create_publisher(Empty, t, 10) for t in topics]
    spinner = HandOverExecutor(num_threads=2, context=context)
    spinner.add_node(sub_node)
    made = []
    make_handler, submit = spinner._make_handler, spinner._executor.submit

    def counted(*args):
        made.append(1)
        return make_handler(*args)

    def late(fn, *args):  # a worker slow to begin, as on the loaded VM (GIL, scheduling)
        def run():
            time.sleep(0.002)
            return fn(*args)
        return submit(run)
    spinner._make_handler, spinner._executor.submit = counted, late
    thread = threading.Thread(target=spinner.spin, daemon=True)
    try:
        thread.start()
        assert spin_until(executor, lambda: all(p.get_subscription_count() for p in pubs), 10)

        def warm():  # until both subscriptions receive (discovery complete on both sides)
            for p in pubs:
                p.publish(Empty())
            return set(topics) <= set(got)
        assert spin_until(executor, warm, 10.0)
        spin_until(executor, lambda: False, 0.3)
        got.clear()
        made.clear()
        for _ in range(50):
            for p in pubs:  # both ready at once: the second must wait for the group
                p.publish(Empty())
            spin_until(executor, lambda: False, 0.02)
        assert spin_until(executor, lambda: len(got) >= 100, 10.0), len(got)
    finally:
        spinner.shutdown(timeout_sec=2.0)
        thread.join(timeout=5.0)
        sub_node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert len(made) <= 1.2 * len(got), (len(made), len(got))


def test_stop_takes_the_outcome_of_the_last_handlers(capsys):
    """A handler that hit a destroyed node is expected on the way out; others are reported."""
    from types import SimpleNamespace
    from rclpy.exceptions import InvalidHandle
    from rclpy.task import Future
    from hedra_bringup.graph import _collect_handlers
    destroyed, failed, fine = Future(), Future(), Future()
    destroyed.set_exception(InvalidHandle('cannot use Destroyable because destruction was '
                                          'requested'))
    failed.set_exception(ValueError('a real bug'))
    fine.set_result(None)
    _collect_handlers(SimpleNamespace(_futures=[destroyed, failed, fine]), timeout=0.1)
    assert destroyed._exception_fetched and failed._exception_fetched
    err = capsys.readouterr().err
    assert 'ValueError: a real bug' in err
    assert 'Destroyable' not in err
