"""
``hedra-bringup-sim-board``: hedra_sim's simulated robot with the gripper and an object.

``hedra-sim-board`` (hedra_sim) gives paper_sim no gripper motor and has no way to put an
object between the jaws.  This executable builds the same thing from hedra_sim's public
pieces - :class:`hedra_sim.sim_board.SimRobot` (MuJoCo robot, one cable motor per actuator),
:func:`hedra_sim.sim_board.make_board` (the driver's MockBoard, protocol v1 on a pty, on
hedra_sim's clock that gives up time when the machine cannot keep up) and hedra_sim's ROS
ground truth (:class:`hedra_sim.sim_ros.SimPublisher`) - from a calibration that names a
``gripper`` actuator (``config/paper_sim_calibration.yaml``: motor 45), for which SimRobot
creates hedra_gripper's :class:`GripperPlant`.  The gripper is that plant (motor, spool,
linkage, spring, object), not a MuJoCo body; the arm's physics does not feel it (paper_sim's
payload is 0).

Prints ``PTY <path>`` first, serves until stdin closes (unless ``--no-stdin``) or SIGTERM.
Stdin takes the mock board's fault commands, ``stats``, ``pose``, ``nodes`` (``NODES`` and
the 4N node positions of the simulation, m), ``tensions`` (``TENSIONS name=N ...`` of every
cable tendon) and ``object ball|toy|nothing``.
"""

import argparse
import os
import signal
import sys
import threading

from hedra_driver.mapping import load_calibration
from hedra_driver.mock_board import apply_command
from hedra_ik.model import RobotModel
from hedra_sim.sim_board import drive_parameters, make_board, SimRobot

from hedra_bringup.config import resolve


def _say(lock, text):
    with lock:
        sys.stdout.write(text + '\n')
        sys.stdout.flush()


def build_parser():
    """Return the command line."""
    ap = argparse.ArgumentParser(prog='hedra-bringup-sim-board',
                                 description=__doc__.split('\n')[1])
    ap.add_argument('--profile', default='paper_sim', help='hedra_ik profile name or YAML')
    ap.add_argument('--calibration', default=None,
                    help='hedra.calibration/1 YAML (default: <profile>_calibration.yaml of '
                         'the bringup config)')
    ap.add_argument('--object', default='nothing', choices=('ball', 'toy', 'nothing'),
                    help='object between the jaws at start (hedra_gripper presets)')
    ap.add_argument('--baud', type=int, default=1000000, help='pacing rate, bit/s')
    ap.add_argument('--link', help='keep this symlink pointing at the pty')
    ap.add_argument('--loop-hz', type=int, default=500, help='board loop (physics) rate')
    ap.add_argument('--max-lag', type=float, default=0.02,
                    help='longest the physics may fall behind the wall clock before time is '
                         'given up (hedra_sim LaggingClock), s')
    ap.add_argument('--ros', action='store_true',
                    help='publish /hedra/sim/ee_pose and /hedra/sim/markers')
    ap.add_argument('--ros-rate', type=float, default=30.0, help='ee_pose rate, Hz')
    ap.add_argument('--marker-rate', type=float, default=2.0,
                    help='/hedra/sim/markers rate, Hz (hedra-sim-board: 10)')
    ap.add_argument('--no-stdin', action='store_true',
                    help='do not read commands from stdin (and do not exit on its EOF)')
    return ap


def gripper_plant(world):
    """Return the gripper plant of a SimRobot (None when its calibration has none)."""
    cal = world.calibration.by_name().get('gripper')
    if cal is None:
        return None
    plant = world.plants[cal.motor]
    return plant if hasattr(plant, 'place') else None


def main(argv=None):
    """Run the board until stdin closes, SIGTERM or the parent dies."""
    args = build_parser().parse_args(argv)
    name = RobotModel.from_profile(args.profile).name
    calibration = load_calibration(resolve(args.calibration or f'{name}_calibration.yaml'))
    world = SimRobot(args.profile, calibration, drive_parameters(name))
    gripper = gripper_plant(world)
    if gripper is not None:
        gripper.place(None if args.object == 'nothing' else args.object)
    out = threading.Lock()
    board = make_board(world, baud=args.baud, link=args.link, loop_hz=args.loop_hz,
                       max_lag=args.max_lag, on_pty=lambda path: _say(out, f'PTY {path}'))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    ros = None
    if args.ros:
        from hedra_sim.sim_ros import SimPublisher
        ros = SimPublisher(world, rate=args.ros_rate, marker_rate=args.marker_rate)
        ros.start()
    board.start()
    parent = os.getppid()

    def command(line):
        words = line.split()
        if not words:
            return ''
        if words[0] == 'stats':
            return (f'STATS sim_time={world.sim_time:.3f} ticks={world.ticks} '
                    f'rtf={world.real_time_factor():.3f} dropped={board.clock.dropped:.3f}')
        if words[0] == 'pose':
            snap = world.latest()
            return 'POSE ' + ' '.join(
                f'{v:.6f}' for v in list(snap['ee_position']) + list(snap['ee_orientation_xyzw']))
        if words[0] == 'nodes':  # ground truth for pictures: every node, then every tendon
            snap = world.latest()
            return 'NODES ' + ' '.join(f'{v:.6f}' for v in snap['nodes'].reshape(-1))
        if words[0] == 'tensions':
            snap = world.latest()
            return 'TENSIONS ' + ' '.join(f'{k}={v:.3f}' for k, v in snap['tensions'].items())
        if words[0] == 'object':
            if gripper is None:
                return 'ERR object: no gripper motor in the calibration'
            what = words[1] if len(words) > 1 else 'nothing'
            try:
                gripper.place(None if what == 'nothing' else what)
            except ValueError as exc:
                return f'ERR object: {exc}'
            return f'OK object {what}'
        return apply_command(board, line)

    def read_stdin():
        for line in sys.stdin:
            answer = command(line)
            if answer:
                _say(out, answer)
        stop.set()

    if not args.no_stdin:
        threading.Thread(target=read_stdin, daemon=True).start()
    try:
        while not stop.wait(0.1):
            if os.getppid() != parent:
                break
    finally:
        board.stop()
        if ros is not None:
            ros.stop()
    return 0


if __name__ == '__main__':
    sys.exit(main())
