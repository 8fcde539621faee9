"""
Closed loop over rclpy: goal -> motion_node -> driver_node -> hedra-sim-board -> physics.

:func:`run_closed_loop` starts four processes (the simulated board on a pty with
``--ros``, the driver's ``driver_node``, hedra_ik's ``estimate_node`` and ``motion_node``:
the goal is planned and ramped along the branch), enables the driver through
``/driver_node/enable``, publishes a goal on ``/hedra/goal_pose`` (again every 2 s) and
watches the physics' ground truth on ``/hedra/sim/ee_pose``.  Used by the closed-loop test
and by ``bench/sim_bench.py``; needs hedra_ik, hedra_driver and hedra_msgs.
"""

import math
import os
import pathlib
import signal
import subprocess
import sys
import time

from geometry_msgs.msg import PoseStamped
from hedra_common.board_process import BoardProcess
from hedra_common.qos import COMMAND_QOS
from hedra_ik.kinematics import matrix_to_quat, quat_to_matrix, rotation_angle
from hedra_ik.kinematics import shape_configuration
from hedra_ik.model import RobotModel
from hedra_ik.solver import IKSolver
from hedra_msgs.msg import CableCommand
from hedra_sim.mjcf import DEFAULT_DAMPING_RATIO, HedraSim
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import SetBool

TOL_M = 5e-3
TOL_RAD = math.radians(2.0)
BAUD = 1000000
# Integral action so the position loops hold the cable tensions without a steady error
# (the driver's default is a P loop, kp 0.01 duty/count); a reply timeout of 0.2 s (default
# 0.04 s) with 4 retries and a board watchdog of 2 s (default 250 ms) because four processes
# (the planner's child a fifth) share two loaded cores here: under make test the 45-motor
# board stopped on its watchdog 1.4 s after enabling.
DRIVER_PARAMS = {'ki': 0.05, 'i_limit': 1.0, 'reply_timeout': 0.2, 'retries': 4,
                 'watchdog_ms': 2000}
# The simulated motor currents measure the model's cable tensions: motion_node judges
# arrival on them too (the bodies at rest, not only the encoders' estimate), and
# estimate_node relocates its estimate when they show another equilibrium. At soft poses
# the bodies creep to rest for up to ~10 s after the motors stop (the simulation's damping,
# tuned at upright, overdamps them): estimate_node's damping model (:func:`twin_damping`)
# follows them, motion_node waits for it, up to ``settle_timeout``. The settling
# correction's gain is low enough not to wind up behind the board's position loop, which
# slows its setpoint near a loaded target: at 2 /s a1 ended 0.28 mm past its end next to
# a fold 0.12 mm away (a branch jump); 0.5 /s did not overshoot.
MOTION_PARAMS = {'tension_tolerance': 0.5, 'settle_time': 0.6, 'settle_gain': 0.5,
                 'settle_timeout': 20.0}
ESTIMATE_PARAMS = {'branch_residual': 1.0}


def twin_damping(profile):
    """
    Return estimate_node's damping-model parameters for the simulated robot of ``profile``.

    The simulation's own: its body damping as hedra-sim-board sets it (tuned in the upright
    pose, :meth:`hedra_sim.mjcf.HedraSim.tune_body_damping`) and its cables' damping ratio.
    """
    robot = RobotModel.from_profile(profile)
    sim = HedraSim(robot)
    ref = IKSolver(robot).reference
    sim.set_rest_lengths(robot.as_built_rest_lengths, dict(ref.actuator_rest_lengths))
    sim.set_reference_pose()
    sim.tune_body_damping(1.0)  # as hedra_sim.sim_board.SimRobot does
    damping = np.asarray(sim.model.dof_damping, dtype=float).reshape(-1, 6)
    return {'body_damping': [float(v) for v in damping[:, 0]],
            'body_angular_damping': [float(v) for v in damping[:, 3]],
            'cable_damping_ratio': float(DEFAULT_DAMPING_RATIO)}


def estimate_params(profile):
    """Return every estimate_node parameter the closed loop on ``profile`` sets."""
    return {**ESTIMATE_PARAMS, **twin_damping(profile)}


def _env():
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [os.path.join(os.path.dirname(os.path.abspath(__file__)), '..')] + sys.path)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def _spawn(code, args, log_path):
    with open(log_path, 'w+b') as log:
        return subprocess.Popen([sys.executable, '-c', code] + args, stdin=subprocess.PIPE,
                                stdout=log, stderr=subprocess.STDOUT, env=_env(),
                                start_new_session=True)


def _stop(proc):
    if isinstance(proc, BoardProcess):
        proc.stop()
        return
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout=10)
        except (subprocess.TimeoutExpired, ProcessLookupError):
            proc.kill()
            proc.wait()


def shape_goal(profile, bend_deg, direction_deg, twist_deg=0.0, contraction=0.0):
    """Return (position, quaternion xyzw) of a constant-curvature shape (degrees)."""
    model = RobotModel.from_profile(profile)
    config = shape_configuration(model, math.radians(bend_deg), math.radians(direction_deg),
                                 math.radians(twist_deg), contraction)
    return config.ee_position, matrix_to_quat(config.ee_rotation)


def start_processes(workdir, profile, driver_params=DRIVER_PARAMS, board_args=()):
    """
    Start hedra-sim-board (``--ros``), driver_node, estimate_node, motion_node; return them.

    The board comes first in the returned list.

    Logs go to ``workdir/{board,driver,estimate,motion}.log``; the board's pty is linked at
    ``workdir/board`` and its calibration written to ``workdir/calibration.yaml``.
    """
    workdir = pathlib.Path(workdir)
    link = str(workdir / 'board')
    calibration = str(workdir / 'calibration.yaml')
    with open(workdir / 'board.log', 'w+b') as board_log:
        board = BoardProcess(
            [sys.executable, '-m', 'hedra_sim.sim_board', '--profile', profile, '--baud',
             str(BAUD), '--link', link, '--write-calibration', calibration, '--ros']
            + list(board_args), start_timeout=90.0, env=_env(), stderr=board_log,
            new_session=True)
    procs = [board]
    try:
        args = ['--ros-args', '-p', f'port:={link}', '-p', f'baud:={BAUD}',
                '-p', f'calibration_file:={calibration}', '-p', 'autostart:=true']
        for key, value in driver_params.items():
            args += ['-p', f'{key}:={value}']
        procs.append(_spawn('from hedra_driver.driver_node import main; main()', args,
                            workdir / 'driver.log'))
        procs.append(_spawn('from hedra_ik.estimate_node import main; main()',
                            ['--ros-args', '-p', f'profile:={profile}']
                            + _ros_params(estimate_params(profile)), workdir / 'estimate.log'))
        procs.append(_spawn('from hedra_ik.motion_node import main; main()',
                            ['--ros-args', '-p', f'profile:={profile}', '-p',
                             f'calibration_file:={calibration}'] + _ros_params(MOTION_PARAMS),
                            workdir / 'motion.log'))
    except Exception:
        stop_processes(procs)
        raise
    return procs


def _ros_params(params):
    return [arg for key, value in params.items() for arg in ('-p', f'{key}:={value}')]


def stop_processes(procs):
    """Stop the processes (SIGINT to each one's session, then kill), newest first."""
    for proc in reversed(procs):
        _stop(proc)


def _enable(node, executor, deadline):
    enable = node.create_client(SetBool, '/driver_node/enable')
    if not enable.wait_for_service(timeout_sec=max(0.1, deadline - time.monotonic())):
        raise RuntimeError('driver_node ~/enable did not appear')
    while True:
        future = enable.call_async(SetBool.Request(data=True))
        executor.spin_until_future_complete(future, timeout_sec=5.0)
        reply = future.result()
        if reply is not None and reply.success:
            return enable
        if time.monotonic() > deadline:
            raise RuntimeError(f'driver_node refused to enable: {reply}')
        time.sleep(0.5)


def _goal_message(goal):
    msg = PoseStamped()
    msg.header.frame_id = 'hedra_base'
    position, quat = goal
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
    (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
     msg.pose.orientation.w) = (float(v) for v in quat)
    return msg


def _pose_error(pose, position, goal_rot):
    p = np.array([pose.pose.position.x, pose.pose.position.y, pose.pose.position.z])
    q = pose.pose.orientation
    rot = quat_to_matrix([q.x, q.y, q.z, q.w])
    return float(np.linalg.norm(p - position)), rotation_angle(rot.T @ goal_rot)


def watch_goal(context, goal, hold=2.0, timeout=60.0, tol_m=TOL_M, tol_rad=TOL_RAD):
    """
    Enable the driver, send ``goal`` (again every 2 s) and watch ``/hedra/sim/ee_pose``.

    Reached means: the ground truth came within tolerance and stayed there for ``hold`` s
    (every sample); it stops then, or at ``timeout``.

    :param goal: (position (3,), quaternion xyzw) in hedra_base
    :return: dict: ``reached``, ``reach_time`` s, ``errors`` [(t s, m, rad)], ``commands``
        (CableCommand statuses seen), ``held`` (largest (m, rad) from reaching on),
        ``held_for`` s, ``final`` (last (m, rad)), ``reenabled`` (times the driver had to
        be enabled again, after a link loss)
    """
    node = rclpy.create_node('hedra_sim_closed_loop', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        poses, commands = [], []
        node.create_subscription(PoseStamped, '/hedra/sim/ee_pose', poses.append, 10)
        node.create_subscription(CableCommand, '/hedra/cable_command',
                                 lambda m: commands.append(m.status), COMMAND_QOS)
        goal_pub = node.create_publisher(PoseStamped, '/hedra/goal_pose', COMMAND_QOS)
        deadline = time.monotonic() + timeout
        enable = _enable(node, executor, deadline)
        reenabled = []
        while goal_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        msg = _goal_message(goal)
        position, goal_rot = np.asarray(goal[0]), quat_to_matrix(goal[1])
        start = time.monotonic()
        errors, reached, next_goal = [], None, 0.0
        while time.monotonic() < deadline:
            now = time.monotonic()
            if now >= next_goal:  # the same goal again: robust to a lost first message
                # After a link loss the driver stays disabled until ~/enable (its safety
                # rule): enable again, as an operator would, and count it.
                future = enable.call_async(SetBool.Request(data=True))
                future.add_done_callback(
                    lambda f: reenabled.append(1) if f.result() is not None and
                    f.result().success and f.result().message != 'already enabled' else None)
                msg.header.stamp = node.get_clock().now().to_msg()
                goal_pub.publish(msg)
                next_goal = now + 2.0
            executor.spin_once(timeout_sec=0.05)
            while poses:
                errors.append((now - start,) + _pose_error(poses.pop(0), position, goal_rot))
                inside = errors[-1][1] <= tol_m and errors[-1][2] <= tol_rad
                if not inside:
                    reached = None  # left the tolerance: it has not reached it for good
                elif reached is None:
                    reached = errors[-1][0]
            if reached is not None and now - start - reached >= hold:
                break
        else:
            reached = None  # timed out before staying within tolerance for ``hold`` s
        held = [e for e in errors if reached is not None and e[0] >= reached]
        return {'reached': reached is not None, 'reach_time': reached, 'errors': errors,
                'commands': commands,
                'held': (max(e[1] for e in held), max(e[2] for e in held)) if held else None,
                'held_for': held[-1][0] - held[0][0] if held else 0.0,
                'reenabled': len(reenabled),
                'final': errors[-1][1:] if errors else None}
    finally:
        executor.shutdown()
        node.destroy_node()


def run_closed_loop(context, workdir, profile, goal, hold=2.0, timeout=60.0,
                    driver_params=DRIVER_PARAMS):
    """Start the processes, :func:`watch_goal`, stop them; return its dict."""
    procs = start_processes(workdir, profile, driver_params)
    try:
        return watch_goal(context, goal, hold, timeout)
    finally:
        stop_processes(procs)


def logs(workdir):
    """Return the tails of the processes' logs in ``workdir``."""
    out = []
    for name in ('board.log', 'driver.log', 'estimate.log', 'motion.log'):
        path = pathlib.Path(workdir) / name
        if path.exists():
            out.append(f'--- {name}\n' + path.read_text(errors='replace')[-3000:])
    return '\n'.join(out)
