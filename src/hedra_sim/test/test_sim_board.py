"""
The simulated board: the driver's board logic over motors that wind the MuJoCo cables.

In-process tests drive :class:`hedra_driver.board.BoardLogic` with encoded frames on a
simulated clock (deterministic, independent of machine load); one test runs the
``hedra-sim-board`` executable on a real pty.
"""

import math
import os
import sys
import time

import pytest

pytest.importorskip('hedra_driver.board')

from conftest import shape_goal  # noqa: E402
from hedra_common.board_process import BoardProcess  # noqa: E402
from hedra_driver import protocol as p  # noqa: E402
from hedra_driver.board import BoardLogic  # noqa: E402
from hedra_ik.kinematics import quat_to_matrix, rotation_angle  # noqa: E402
from hedra_sim.sim_board import CableMotorPlant, SimRobot, tension_per_amp  # noqa: E402
import numpy as np  # noqa: E402


class Host:
    """Talks to a BoardLogic through encoded frames, on a simulated clock."""

    def __init__(self, world, loop_hz=500):
        self.world = world
        self.logic = BoardLogic(world.plants, loop_hz=loop_hz, tick_hook=world.tick, now=0.0)
        self.now = 0.0
        self.seq = 0

    def send(self, msg):
        self.seq = (self.seq + 1) % 256
        replies = []
        for frame in p.FrameParser().feed(p.encode(msg, self.seq)):
            wire = self.logic.handle(frame, self.now)
            replies += [p.decode(f) for f in p.FrameParser(2048).feed(wire)]
        assert len(replies) == 1
        return replies[0]

    def run(self, seconds, period=0.1):
        """Advance the clock, polling STATUS every ``period`` s (feeds the watchdog)."""
        status = None
        for _ in range(int(round(seconds / period))):
            self.now += period
            status = self.send(p.GetStatus())
        return status

    def start(self, targets, ki=0.05):
        n = len(self.world.plants)
        assert isinstance(self.send(p.SetGains(p.ALL_MOTORS, 0.01, ki, 0.0, 1.0)), p.Ack)
        assert isinstance(self.send(p.Enable(p.mask_of(range(n)))), p.Ack)
        return self.send(p.SetTargets(tuple(targets)))


def _targets(world, actuator_rest_lengths):
    cal = world.calibration.by_name()
    targets = [0] * len(world.plants)
    for name, l0 in actuator_rest_lengths.items():
        targets[cal[name].motor] = cal[name].length_to_counts(l0)
    return targets


@pytest.fixture(scope='module')
def paper_world():
    """Return a paper_sim simulated robot (45 motors)."""
    return SimRobot('paper_sim')


def test_one_motor_per_actuator(paper_world):
    assert len(paper_world.plants) == 45
    assert all(isinstance(pl, CableMotorPlant) for pl in paper_world.plants)
    assert paper_world.calibration.names == paper_world.robot.actuator_names
    proto = SimRobot('prototype')
    assert proto.calibration.names[:3] == ['a0', 'a1', 'a2']
    assert all(isinstance(pl, CableMotorPlant) for pl in proto.plants[:3])
    if 'gripper' in proto.calibration.names:  # hedra_gripper installed
        assert type(proto.plants[3]).__name__ == 'GripperPlant'


def test_reference_holds_after_boot(paper_world):
    """Counts 0 is the reference rest length: the upright robot stays upright."""
    world = SimRobot('prototype')
    host = Host(world)
    host.start([0] * len(world.plants))
    host.run(1.0)
    pos, rot = world.sim.ee_pose()
    ref = world.reference.ee_pose()
    assert np.linalg.norm(pos - ref['position']) < 1e-4
    assert rotation_angle(rot.T @ quat_to_matrix(ref['orientation_xyzw'])) < 1e-3


def test_counts_wind_rest_lengths_and_tension_makes_current(paper_world, paper_solver):
    world = SimRobot('paper_sim')
    host = Host(world)
    result = shape_goal(paper_solver, (45.0, 30.0, 0.0, 0.0))
    targets = _targets(world, result.actuator_rest_lengths)
    host.start(targets)
    status = host.run(2.0)
    cal = world.calibration.by_name()
    rest = world.sim.rest_lengths()
    tensions = world.sim.tendon_tensions()
    tpa = tension_per_amp(world.drive)
    driven = 0
    for name in world.robot.actuator_names:
        c = cal[name]
        plant = world.plants[c.motor]
        # Counts -> rest length through the driver's mapping (applied at the start of the
        # last tick, so within the motion of one 2 ms tick of a motor at rest: << 1 count).
        assert rest[name] == pytest.approx(c.counts_to_length(plant.position),
                                           abs=0.1 / c.counts_per_metre)
        # The board reports what the encoder counted; the target is reached.
        assert abs(status.motors[c.motor].position - targets[c.motor]) <= 2
        amps = status.motors[c.motor].current_ma / 1000.0
        if host.logic.motors[c.motor].duty != 0.0:
            # Holding against the tension: current = free + tension / tension_per_amp.
            assert amps == pytest.approx(c.free_current + tensions[name] / tpa, abs=0.01)
            driven += 1
        else:
            # Bridge off (loop exactly on target): the 156:1 gearbox holds the tension
            # and the motor draws nothing (the driver's DCMotorPlant semantics).
            assert amps == 0.0 and tensions[name] > 0.0
    assert driven >= 0.8 * len(world.robot.actuator_names)
    # Positive counts wind (shorten) the cable.
    name = world.robot.actuator_names[0]
    assert (rest[name] < cal[name].rest_length_at_zero) == (targets[cal[name].motor] > 0)


def test_paper_sim_board_reaches_the_ik_pose(paper_solver):
    world = SimRobot('paper_sim')
    host = Host(world)
    result = shape_goal(paper_solver, (60.0, 240.0, 20.0, 0.1))
    host.start(_targets(world, result.actuator_rest_lengths))
    host.run(2.5)
    pos, rot = world.sim.ee_pose()
    goal = result.ee_pose()
    assert np.linalg.norm(pos - goal['position']) < 2e-3
    assert rotation_angle(rot.T @ quat_to_matrix(goal['orientation_xyzw'])) < math.radians(1)
    # The motors hold with the bridge off (156:1 gearbox): disabling keeps the pose.
    host.send(p.Disable(p.mask_of(range(len(world.plants)))))
    host.run(0.5)
    pos2, _ = world.sim.ee_pose()
    assert np.linalg.norm(pos2 - pos) < 2e-4


def test_watchdog_stops_the_motors(paper_solver):
    world = SimRobot('prototype')
    host = Host(world)
    host.start([0] * len(world.plants))
    host.run(0.3)
    host.now += 1.0  # the host goes silent past the 250 ms watchdog
    host.logic.advance(host.now)
    status = host.send(p.GetStatus())
    assert status.board_flags & p.BOARD_WATCHDOG_TRIPPED
    assert all(not (m.state & p.STATE_ENABLED) for m in status.motors)


def test_executable_serves_the_protocol_on_a_pty():
    serial = pytest.importorskip('serial')
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [os.path.join(os.path.dirname(__file__), '..')] + sys.path)
    board = BoardProcess([sys.executable, '-m', 'hedra_sim.sim_board', '--profile',
                          'prototype', '--baud', '1000000', '--object', 'ball'],
                         start_timeout=60.0, env=env)
    try:
        port = serial.Serial(board.path, 1000000, timeout=0.5)
        parser = p.FrameParser(2048)

        def ask(msg, seq):
            port.write(p.encode(msg, seq))
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:
                for frame in parser.feed(port.read(port.in_waiting or 1)):
                    if frame.seq == seq:
                        return p.decode(frame)
            raise AssertionError(f'no reply to {msg}')

        hello = ask(p.HelloReq(), 1)
        assert isinstance(hello, p.Hello) and hello.motor_count >= 3
        status = ask(p.GetStatus(), 2)
        assert isinstance(status, p.Status) and len(status.motors) == hello.motor_count
        line = board.ask('stats', 'STATS ', timeout=10.0)
        assert 'rtf=' in line
        assert board.ask('object toy', 'OK', 'ERR', timeout=10.0).strip() == 'OK object toy'
        port.close()
    finally:
        code = board.stop()
    assert code == 0


def test_lagging_clock_gives_up_time_instead_of_running_ahead(monkeypatch):
    from hedra_sim import sim_board
    wall = [100.0]
    monkeypatch.setattr(sim_board.time, 'monotonic', lambda: wall[0])
    clock = sim_board.LaggingClock(max_lag=0.02)

    class Logic:
        time = 100.0

    clock.logic = Logic()
    readings = []
    for _ in range(10):  # the loop is stuck: wall time runs, the board's time does not
        wall[0] += 0.1
        readings.append(clock())
    assert readings == sorted(readings)  # monotonic
    assert readings[-1] <= Logic.time + 0.02 + 1e-12
    assert clock.dropped == pytest.approx(1.0 - 0.02)
    Logic.time = readings[-1]  # the loop caught up: time follows the wall clock again
    wall[0] += 0.01
    assert clock() == pytest.approx(readings[-1] + 0.01)


def test_gripper_and_object_commands():
    """The gripper (a generated prototype calibration has one) and the stdin commands."""
    from hedra_sim import sim_board
    args = sim_board.build_parser().parse_args(['--profile', 'prototype', '--gripper'])
    world = sim_board._build_world(args)
    gripper = sim_board.gripper_plant(world)
    assert gripper is not None and gripper.obj is None
    assert world.calibration.by_name()['gripper'].motor == len(world.robot.actuator_names)
    board = sim_board.make_board(world)
    try:
        assert sim_board.command(world, board, gripper, 'object ball') == 'OK object ball'
        assert gripper.obj.name == 'ball'
        assert sim_board.command(world, board, gripper, 'object cube').startswith('ERR ')
        assert sim_board.command(world, board, gripper, 'object nothing') == 'OK object nothing'
        assert gripper.obj is None
        assert sim_board.command(world, board, None, 'object ball').startswith('ERR ')
        nodes = sim_board.command(world, board, gripper, 'nodes').split()
        assert nodes[0] == 'NODES' and len(nodes) == 1 + 3 * 4 * world.robot.n_bodies
        tensions = sim_board.command(world, board, gripper, 'tensions').split()
        assert tensions[0] == 'TENSIONS' and all('=' in t for t in tensions[1:])
        assert len(sim_board.command(world, board, gripper, 'pose').split()) == 8
        assert sim_board.command(world, board, gripper, '   ') == ''
    finally:
        board.stop()


def test_full_speed_moves_stop_within_3_counts_of_their_targets(proto_solver):
    """
    From a held pose, full-speed moves to the next IK pose stop within 3 counts of it.

    A setpoint that stopped dead at the target, and an integral that wound up during the move,
    left them 10-25 counts past it.  (The first move after ENABLE starts with an empty
    integral: a tendon's pull may carry an unwinding motor load/kp past until it builds.)
    """
    world = SimRobot('prototype')
    host = Host(world)
    cal = world.calibration
    host.run(0.2)
    for act in cal.cable_actuators():
        speed = int(act.speed_to_counts(act.max_cable_speed))
        lo, hi = act.count_limits
        assert isinstance(host.send(p.SetLimits(act.motor, lo, hi, speed, 2000)), p.Ack)
    shapes = [(20.0, 30.0), (45.0, 30.0), (30.0, 200.0), (10.0, 100.0), (0.0, 0.0)]
    past, moved = [], []
    for k, (bend, direction) in enumerate(shapes):
        targets = _targets(world, shape_goal(proto_solver, (bend, direction, 0.0, 0.0))
                           .actuator_rest_lengths)
        start = [m.position for m in host.logic.motors]
        host.start(targets) if k == 0 else host.send(p.SetTargets(tuple(targets)))
        worst = {a.motor: 0 for a in cal.cable_actuators()}
        for step in range(300):
            host.now += 0.01
            host.send(p.GetStatus()) if step % 5 == 0 else host.logic.advance(host.now)
            for i in worst:
                way = 1 if targets[i] >= start[i] else -1
                worst[i] = max(worst[i], way * (host.logic.motors[i].position - targets[i]))
        assert all(abs(host.logic.motors[i].position - targets[i]) <= 2 for i in worst)
        if k:
            past.append(worst)
            moved.append(max(abs(targets[i] - start[i]) for i in worst))
    assert min(moved) > 50, f'real moves: {moved}'
    assert max(max(w.values()) for w in past) <= 3, f'counts past the target: {past}'
