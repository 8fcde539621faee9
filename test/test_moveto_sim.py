"""
MoveTo end to end on the simulated prototype, over DDS.

One graph for the module (honest: every scenario is a goal to the same running robot, each
from wherever the previous one left it): ``hedra-sim-board`` (MuJoCo prototype behind the
serial protocol, on a pty, its own process) and, in this process, hedra-bringup's graph
(driver_node, estimate_node, motion_node, ik_node, gripper_node) plus this test's client
node.  Goals are poses the prototype can hold: forward-statics equilibria of actuator rest
lengths followed from the upright pose (the branch the robot is on), computed here.  Ground
truth is the simulation's ``/hedra/sim/ee_pose``.
"""

import math
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('hedra_sim.sim_board')
from geometry_msgs.msg import PointStamped, PoseStamped  # noqa: E402
from hedra_bringup.graph import HedraGraph  # noqa: E402
from hedra_ik.kinematics import matrix_to_quat, quat_to_matrix  # noqa: E402
from hedra_ik.moveto import path_deviation  # noqa: E402
from hedra_ik.pose_estimate import PoseEstimator  # noqa: E402
from hedra_msgs.action import MoveTo  # noqa: E402
from hedra_msgs.msg import BoardStatus, CableCommand  # noqa: E402
from hedra_sim.closed_loop import estimate_params, MOTION_PARAMS  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE)
ALL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE)
ACTUATORS = ('a0', 'a1', 'a2')
SIM_TOL_M = 5e-3          # ground truth against the model's goal (the demo's tolerance)
SIM_TOL_RAD = math.radians(2.0)
MAX_SPEED = 0.03          # m/s, the prototype calibration's max_cable_speed
BIG = (-0.027, 0.0135, 0.0135)  # a0 wound in, a1 a2 paid out: a bend of more than 40 deg
SMALL = (-0.01, 0.005, 0.005)
POINT = (-0.02, 0.01, 0.01)
# The driver's reply timeout is raised from 0.04 s (a 4-motor STATUS takes ~5 ms) to 0.25 s
# with 4 retries, and the board's watchdog from 250 ms to 2 s: the graph, the planner, the
# simulation and every other test of a busy 2-core machine share the CPU (seen: the graph's
# process without a reply for 667 ms at a load average of 13), and starving must not count
# as a lost link here.
LOADED_MACHINE = {'reply_timeout': 0.25, 'retries': 4, 'watchdog_ms': 2000}
LOADED_MACHINE_MOTION = {'state_timeout': 2.0, 'estimate_timeout': 2.0}  # likewise
# The simulation's motor currents measure the model's tensions: REACHED waits until they
# match the estimate's, and for the damping model's bodies (the simulation's damping) to
# arrive too; a lasting mismatch relocates the estimate (hedra_sim.closed_loop's values).
AT_REST = MOTION_PARAMS
BRANCH_CHECK = estimate_params('prototype')
CHANGES = ((0.0, 0.0, 0.0), BIG, SMALL, POINT)


def tilt_of(quat):
    """Return the angle (rad) between the end-effector z axis and the base's."""
    return math.acos(max(-1.0, min(1.0, quat_to_matrix(quat)[2, 2])))


class Client(Node):
    """The test's planner: MoveTo client, e-stop and goal topics, recorders."""

    def __init__(self, context):
        super().__init__('test_moveto_client', context=context)
        self.move = ActionClient(self, MoveTo, '/hedra/move_to')
        self.estop = self.create_publisher(Bool, '/hedra/estop', 10)
        self.goal_point = self.create_publisher(PointStamped, '/hedra/goal_point', COMMAND_QOS)
        self.truth, self.commands, self.joints, self.estimates = [], [], [], []
        self.status = []
        self.create_subscription(BoardStatus, '/hedra/board_status', self._keep(self.status),
                                 10)
        self.create_subscription(PoseStamped, '/hedra/sim/ee_pose', self._keep(self.truth), 50)
        self.create_subscription(CableCommand, '/hedra/cable_command',
                                 self._keep(self.commands), ALL_QOS)
        self.create_subscription(JointState, '/hedra/joint_states', self._keep(self.joints), 50)
        self.create_subscription(PoseStamped, '/hedra/ee_pose_estimate',
                                 self._keep(self.estimates), 50)

    @staticmethod
    def _keep(store):
        return lambda msg: store.append((time.monotonic(), msg))

    def destroy_node(self):
        self.move.destroy()
        super().destroy_node()


def wait_future(future, timeout):
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    assert done.wait(timeout), f'no answer within {timeout} s'
    return future.result()


def wait_for(predicate, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError(f'{what}: not within {timeout} s')


def commands_for(client, *positions):
    """Return the CableCommands streamed for goals at ``positions`` (their ``goal`` field)."""
    out = []
    for _, cmd in list(client.commands):
        p = cmd.goal.pose.position
        if any(np.allclose((p.x, p.y, p.z), q, atol=1e-9) for q in positions):
            out.append(cmd)
    return out


def stamp_of(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def joint_state_after(client, stamp, timeout=20.0):
    """Return the first joint state stamped at or after ``stamp`` (the driver's clock)."""
    found = []

    def seen():
        found[:] = [m for _, m in list(client.joints) if stamp_of(m) >= stamp][:1]
        return bool(found)
    wait_for(seen, timeout, f'a joint state stamped after {stamp:.3f}')
    return found[0]


def lengths_of(joint_state):
    values = dict(zip(joint_state.name, joint_state.position))
    return np.array([values[a] for a in ACTUATORS])


@pytest.fixture(scope='module')
def robot(tmp_path_factory):
    """Start the graph on the simulated prototype with the motors enabled."""
    holder = {}

    def client(context):
        holder['client'] = Client(context)
        return holder['client']
    goals = Goals()
    for change in CHANGES:  # before the graph runs: this process also runs the driver
        goals.get(change)
    graph = HedraGraph('prototype', 'sim', enable=True, extra_nodes=[client],
                       log_dir=str(tmp_path_factory.mktemp('moveto_sim')),
                       overrides={'driver_node': LOADED_MACHINE,
                                  'motion_node': {**LOADED_MACHINE_MOTION, **AT_REST},
                                  'estimate_node': BRANCH_CHECK})
    graph.start()
    try:
        c = holder['client']
        assert c.move.wait_for_server(timeout_sec=30.0)
        wait_for(lambda: c.truth and c.estimates and c.joints, 60.0, 'sim pose and estimate')
        yield graph, c, goals
    finally:
        graph.stop()


class Goals:
    """Poses the prototype holds at rest lengths reference + change (its branch from upright)."""

    def __init__(self):
        self.estimator = PoseEstimator('prototype')
        self.known = {}

    def get(self, change):
        """Return (position, quaternion, rest lengths) of the reference l0 + ``change``."""
        if change not in self.known:
            self.estimator.reset()
            l0 = self.estimator.uik.reference_l0 + np.asarray(change, dtype=float)
            est = self.estimator.estimate(l0)
            assert est.ok, est.message
            self.known[change] = (np.array(est.ee_position), np.array(est.ee_quat), l0)
        return self.known[change]


def reachable(goals, change):
    """Return (position, quaternion, rest lengths) of the reference l0 + ``change``."""
    return goals.get(change)


def goal_msg(position, quat, mode=MoveTo.Goal.MODE_POSITION_TILT, speed_scale=0.0):
    goal = MoveTo.Goal(mode=mode, speed_scale=speed_scale)
    goal.target.header.frame_id = 'hedra_base'
    p, q = goal.target.pose.position, goal.target.pose.orientation
    p.x, p.y, p.z = (float(v) for v in position)
    q.x, q.y, q.z, q.w = (float(v) for v in quat)
    return goal


def send(client, goal, feedback=None):
    handle = wait_future(client.move.send_goal_async(goal, feedback_callback=feedback), 20.0)
    assert handle.accepted
    return handle


def result_of(handle, timeout=120.0):
    return wait_future(handle.get_result_async(), timeout).result


def go(client, goal, timeout=120.0):
    return result_of(send(client, goal), timeout)


def ensure_enabled(graph, client):
    """Enable the motors again if the driver came back from a lost link in IDLE."""
    def state():
        return client.status[-1][1].driver_state if client.status else ''
    wait_for(lambda: state() in ('IDLE', 'ENABLED'), 30.0, 'driver IDLE or ENABLED')
    if state() == 'IDLE':  # a reconnect ends in IDLE: only an operator re-enables
        ok, message = graph.set_enabled(True)
        assert ok, message
        wait_for(lambda: state() == 'ENABLED', 30.0, 'driver ENABLED')


def home(robot):
    graph, client, estimator = robot
    ensure_enabled(graph, client)
    position, quat, _ = reachable(estimator, (0.0, 0.0, 0.0))
    result = go(client, goal_msg(position, quat, MoveTo.Goal.MODE_POSE))
    assert result.code == MoveTo.Result.REACHED, result.message


def moving_past(fraction):
    """Return (feedback callback, event set once the path is ``fraction`` done)."""
    passed = threading.Event()

    def feedback(msg):
        fb = msg.feedback
        if fb.phase == MoveTo.Feedback.PHASE_MOVING and fb.path_fraction >= fraction:
            passed.set()
    return feedback, passed


def moveto_speeds(messages, lengths=lambda c: np.array(c.actuator_rest_lengths), window=0.2):
    """Return actuator speeds (m/s) over every ``window`` s of the messages' stamps."""
    out = [0.0]
    j = 0
    for a in messages:
        while j < len(messages) and stamp_of(messages[j]) < stamp_of(a) + window:
            j += 1
        if j == len(messages):
            break
        b = messages[j]
        change = np.abs(lengths(b) - lengths(a))
        out.append(float(np.max(change)) / (stamp_of(b) - stamp_of(a)))
    return out


def test_a_tilt_of_more_than_40_degrees_is_reached_on_its_branch(robot):
    graph, client, estimator = robot
    home(robot)
    position, quat, _ = reachable(estimator, BIG)
    assert tilt_of(quat) >= math.radians(40.0)
    t0 = time.monotonic()
    result = go(client, goal_msg(position, quat))
    t_result = client.get_clock().now().nanoseconds * 1e-9
    assert result.code == MoveTo.Result.REACHED, result.message
    speeds = moveto_speeds(commands_for(client, position))
    assert max(speeds) <= 0.3 * MAX_SPEED * 1.2, max(speeds)  # the default speed scale
    assert result.position_error <= 1e-3 and result.angle_error <= math.radians(0.5)

    def truth_error(sample=None):
        pose = (sample or client.truth[-1])[1].pose
        p, q = pose.position, pose.orientation
        z = quat_to_matrix((q.x, q.y, q.z, q.w))[:, 2] @ quat_to_matrix(quat)[:, 2]
        return (float(np.linalg.norm(np.array([p.x, p.y, p.z]) - position)),
                math.acos(min(1.0, float(z))))

    # REACHED means the robot is there: the estimate follows the encoders, the bodies lag
    # the motors (~2 s on this bend, 65 mm short when the motors stop), and REACHED waits
    # for the measured tensions to match the estimate's. The first ground truth stamped
    # after it (the simulation stamps each pose when it publishes it):
    def after():
        return [sample for sample in list(client.truth) if stamp_of(sample[1]) >= t_result]
    wait_for(after, 10.0, 'ground truth')
    first = after()[0]
    error = truth_error(first)
    fp, tp = result.final_pose.pose.position, first[1].pose.position
    behind = float(np.linalg.norm([fp.x - tp.x, fp.y - tp.y, fp.z - tp.z]))
    print(f'at REACHED the ground truth is {error[0] * 1e3:.2f} mm from the goal, '
          f'{behind * 1e3:.2f} mm from the final estimate')
    assert error[0] <= SIM_TOL_M and error[1] <= SIM_TOL_RAD, \
        f'REACHED with the ground truth {error[0] * 1e3:.1f} mm, ' \
        f'{math.degrees(error[1]):.2f} deg from the goal'
    assert behind <= 1e-3, f'REACHED with the bodies {behind * 1e3:.1f} mm from the estimate'
    inside = {}  # and it stays there

    def settled():
        err = truth_error()
        if err[0] > SIM_TOL_M or err[1] > SIM_TOL_RAD:
            inside.clear()
            return False
        inside.setdefault('since', time.monotonic())
        return time.monotonic() - inside['since'] >= 0.5
    wait_for(settled, 20.0, f'ground truth within tolerance (error {truth_error()})')
    # No branch jump: the robot went along the planned path (predicted by every command).
    # The other equilibrium these rest lengths hold lies ~90 mm from the goal (reached at
    # the full cable speed); the bodies lag the quasi-static plan by up to ~4 cm while the
    # bend moves fastest (measured 26-41 mm on the loaded VM).
    planned = [(c.predicted_ee_pose.position.x, c.predicted_ee_pose.position.y,
                c.predicted_ee_pose.position.z) for c in commands_for(client, position)]
    assert len(planned) >= 20
    trail = [(m.pose.position.x, m.pose.position.y, m.pose.position.z)
             for t, m in client.truth if t >= t0]
    worst = max(path_deviation(planned, point) for point in trail)
    print(f'ground truth at most {worst * 1e3:.1f} mm from the planned path')
    assert worst <= 50e-3, f'ground truth left the planned path by {worst * 1e3:.1f} mm'


def test_cancel_holds_where_the_actuators_are(robot):
    graph, client, estimator = robot
    home(robot)
    position, quat, target = reachable(estimator, BIG)
    feedback, passed = moving_past(0.3)
    handle = send(client, goal_msg(position, quat, speed_scale=0.3), feedback)
    assert passed.wait(60.0), 'the move never got 30 % along'
    wait_future(handle.cancel_goal_async(), 10.0)
    result = result_of(handle)
    assert result.code == MoveTo.Result.CANCELED, result.message
    wait_for(lambda: client.commands[-1][1].message.startswith('hold'), 10.0,
             'the hold command')
    hold_time, hold = client.commands[-1]
    held = np.array(hold.actuator_rest_lengths)
    assert np.max(np.abs(held - target)) > 3e-3  # stopped short of the goal
    time.sleep(1.5)
    assert client.commands[-1][0] == hold_time, 'commands after the hold'
    final = lengths_of(client.joints[-1][1])
    assert np.max(np.abs(final - held)) <= 1e-3, (final, held)


def test_a_new_goal_preempts_and_starts_from_where_the_robot_is(robot):
    graph, client, estimator = robot
    home(robot)
    first = reachable(estimator, BIG)
    second = reachable(estimator, (0.0, 0.0, 0.0))  # back home, from part way
    feedback, passed = moving_past(0.3)
    started = client.get_clock().now().nanoseconds * 1e-9
    handle = send(client, goal_msg(*first[:2], speed_scale=0.3), feedback)
    assert passed.wait(60.0), 'the move never got 30 % along'
    result = go(client, goal_msg(*second[:2]))
    assert result.code == MoveTo.Result.REACHED, result.message
    old = result_of(handle, 10.0)
    assert old.code == MoveTo.Result.ABORTED and 'preempted' in old.message
    streamed = [(stamp_of(c), np.array(c.actuator_rest_lengths), c.message)
                for c in commands_for(client, first[0], second[0]) if stamp_of(c) >= started]
    # The preemption's hold commands the encoders' rest lengths, where the motors already are
    # (they lag the stream): a step back by the lag, not a move; the rest is judged.
    pairs = [(a, b) for a, b in zip(streamed, streamed[1:]) if not b[2].startswith('hold')]
    steps = [np.max(np.abs(b[1] - a[1])) for a, b in pairs]
    gaps = [b[0] - a[0] for a, b in pairs]
    # Ramped all the way, also across the preemption (planned from where the robot was).
    assert max(s - MAX_SPEED * g for s, g in zip(steps, gaps)) <= 1e-3, max(steps)


def test_estop_mid_move_aborts_and_nothing_moves_after(robot):
    graph, client, estimator = robot
    home(robot)
    position, quat, target = reachable(estimator, BIG)
    feedback, passed = moving_past(0.3)
    handle = send(client, goal_msg(position, quat, speed_scale=0.3), feedback)
    try:
        assert passed.wait(60.0), 'the move never got 30 % along'
        pressed = client.get_clock().now().nanoseconds * 1e-9
        client.estop.publish(Bool(data=True))
        result = result_of(handle, 10.0)
        assert result.code == MoveTo.Result.ABORTED and 'e-stop' in result.message
        at_stop = lengths_of(joint_state_after(client, pressed + 0.2))
        after = lengths_of(joint_state_after(client, pressed + 1.2))
        late = [stamp_of(c) - pressed for _, c in list(client.commands)
                if stamp_of(c) > pressed]
        assert not late or max(late) <= 0.1, f'commands {max(late):.3f} s after the e-stop'
        status = client.status[-1][1]
        assert status.driver_state == 'ESTOP' and not any(status.enabled), status
        # The disabled motors do not drive: no actuator gets closer to the goal's rest length
        # (the simulated motors coast, and the cables' tension may back-drive them).
        closer = np.abs(at_stop - target) - np.abs(after - target)
        assert np.max(closer) <= 5e-4, (at_stop, after, target)
    finally:
        client.estop.publish(Bool(data=False))
        time.sleep(0.2)
        ok, message = graph.call('/driver_node/clear_fault', Trigger.Request(), Trigger), ''
        assert ok is not None and ok.success, ok
        enabled, message = graph.set_enabled(True)
        assert enabled, message


def test_unreachable_and_invalid_goals_move_nothing(robot):
    graph, client, estimator = robot
    position, quat, _ = reachable(estimator, SMALL)
    before = lengths_of(client.joints[-1][1])
    bad = goal_msg((math.nan, 0.0, 0.25), (0.0, 0.0, 0.0, 1.0))
    result = go(client, bad)
    assert result.code == MoveTo.Result.INVALID_GOAL and 'non-finite' in result.message
    twisted = quat_to_matrix(quat) @ quat_to_matrix((0.0, 0.0, math.sin(0.2), math.cos(0.2)))
    result = go(client, goal_msg(position, matrix_to_quat(twisted), MoveTo.Goal.MODE_POSE))
    assert result.code == MoveTo.Result.UNREACHABLE, result.message
    assert result.has_nearest_reachable_pose
    time.sleep(0.5)
    assert not commands_for(client, position, (math.nan, 0.0, 0.25)), 'a refused goal moved'
    assert np.max(np.abs(lengths_of(client.joints[-1][1]) - before)) <= 5e-4


def test_a_topic_goal_is_ramped_not_stepped(robot):
    graph, client, estimator = robot
    home(robot)
    position, _, target = reachable(estimator, POINT)
    start = lengths_of(client.joints[-1][1])
    t0 = time.monotonic()
    started = client.get_clock().now().nanoseconds * 1e-9
    point = PointStamped()
    point.header.frame_id = 'hedra_base'
    point.point.x, point.point.y, point.point.z = (float(v) for v in position)
    client.goal_point.publish(point)

    def arrived():
        if not client.estimates or client.estimates[-1][0] < t0:
            return False
        p = client.estimates[-1][1].pose.position
        return np.linalg.norm(np.array([p.x, p.y, p.z]) - position) <= 1e-3
    wait_for(arrived, 60.0, 'the estimate at the goal point')
    # A step would run the motors at the driver's limit (the calibration's 0.03 m/s); the
    # ramp holds them to the plan's speed (the default scale 0.3 of it).  Judged on the
    # encoders (joint states, by their stamps): the command topic keeps only the newest
    # message, so a slow subscriber here may not see every command.
    joints = [m for _, m in list(client.joints) if stamp_of(m) >= started]
    # (over 0.5 s: a joint state repeats the board's newest STATUS under a new stamp)
    speeds = moveto_speeds(joints, lengths=lengths_of, window=0.5)
    moved = np.max(np.abs(lengths_of(joints[-1]) - start))
    assert moved >= 2e-3  # it did move (a position goal: the rest lengths need not be
    # those of ``target``; seen 3.3 to 5.3 mm)
    assert max(speeds) <= 0.6 * MAX_SPEED, max(speeds)  # the plan: 0.3; a step: 1.0
    took = stamp_of(joints[-1]) - stamp_of(joints[0])
    assert took >= moved / (0.3 * MAX_SPEED) * 0.8
